"""Killed / total per module from `mutmut results --all true` output (one `name: status` per
line), as Markdown: a table of the scores, then the surviving mutants by name.

    .venv/bin/python tests/mutation/mutation_score.py RESULTS.txt > docs/mutation/scores.md
"""

from __future__ import annotations

import sys
from collections import Counter, defaultdict


def module_of(name: str) -> str:
    """`agents.dqn.xǁStackedDQNǁload__mutmut_11` -> `agents.dqn`."""
    return name.split(".xǁ")[0].split(".x_")[0]


def main(path: str) -> None:
    counts: dict[str, Counter] = defaultdict(Counter)
    survivors: dict[str, list[str]] = defaultdict(list)
    for line in open(path, encoding="utf-8"):
        name, sep, status = line.strip().rpartition(": ")
        if not sep or "__mutmut_" not in name:
            continue
        module = module_of(name)
        counts[module][status] += 1
        if status == "survived":
            survivors[module].append(name)
    print("| module | mutants | checked | killed | survived | other | killed of checked |")
    print("|---|---|---|---|---|---|---|")
    for module, c in sorted(counts.items()):
        total = sum(c.values())
        checked = total - c["not checked"]
        other = checked - c["killed"] - c["survived"]
        share = f"{100 * c['killed'] / checked:.1f} %" if checked else "-"
        print(f"| {module} | {total} | {checked} | {c['killed']} | {c['survived']} | {other} | {share} |")
    print("\nSurvivors (each explained, or killed by a later test, in docs/mutation/survivors.md):\n")
    for module, names in sorted(survivors.items()):
        print(f"- {module}: " + ", ".join(f"`{n.split('__mutmut_')[0].rsplit('.', 1)[-1]}__mutmut_"
                                          f"{n.split('__mutmut_')[1]}`" for n in names))


if __name__ == "__main__":
    main(sys.argv[1])
