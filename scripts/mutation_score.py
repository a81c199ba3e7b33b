"""Killed / total per package from `mutmut results --all true` output (one `name: status` per line)."""

from __future__ import annotations

import sys
from collections import Counter, defaultdict


def main(path: str) -> None:
    counts: dict[str, Counter] = defaultdict(Counter)
    for line in open(path):
        name, sep, status = line.strip().rpartition(": ")
        if not sep or "__mutmut_" not in name:
            continue
        module = name.split(".x")[0].split(".xǁ")[0]
        package = module.split(".")[0] if not module.startswith("training.trainer") else "training.trainer"
        counts[package][status] += 1
    for package, c in sorted(counts.items()):
        total = sum(c.values())
        detail = ", ".join(f"{status} {n}" for status, n in sorted(c.items()))
        print(f"{package}: killed {c['killed']} / {total} ({detail})")


if __name__ == "__main__":
    main(sys.argv[1])
