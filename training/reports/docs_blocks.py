"""The docs' generated blocks, from the committed data and code: every number the blocks of the
results digest (docs/results/README.md) state is read from a file under docs/results/ (CSV, JSON,
or the training table `boxpush report` wrote), with the machine and date of its measurement where
the file records them; docs/package.md's module list is read from the modules' own docstrings.

    .venv/bin/python -m training.reports.docs_blocks           # rewrite the blocks in place
    .venv/bin/python -m training.reports.docs_blocks --check   # exit 1, naming the block, if one is stale

A block is the text between `<!-- generated: NAME -->` and `<!-- end generated: NAME -->`;
tests/test_docs_blocks.py fails when a block differs from what this script writes, so a figure
cannot be typed by hand nor a module go unlisted. Edit this script (or the data), never a block.
"""

from __future__ import annotations

import argparse
import ast
import csv
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

from sim.atomic import write_text
from training.reports.ablate_report import paper_triangles
from training.studies.scaling import load_scaling

RESULTS = ROOT / "docs" / "results"
README = RESULTS / "README.md"  # the results digest, linked from the front page
SIZES = [3, 4, 5, 6]
NOISE = 0.1  # the noise level the headline tables report (the paper's Table 2)
PARTS = ("diagonal", "down", "up", "down - up")


def rows(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def pct(value: str | float, signed: bool = False) -> str:
    return f"{100 * float(value):+.1f}" if signed else f"{100 * float(value):.1f}"


def interval(row: dict, signed: bool = False) -> str:
    value = row.get("success", row.get("difference"))
    return f"{pct(value, signed)} [{pct(row['ci_low'], signed)}, {pct(row['ci_high'], signed)}]"


def verdict(gap: dict) -> str:
    """What down - up's interval says of the paper's lower triangle (down above up)."""
    if float(gap["ci_low"]) > 0:
        return "down > up"
    if float(gap["ci_high"]) < 0:
        return "up > down"
    return "unresolved"


def selections(path: Path) -> list[str]:
    """The selections of a transfer_summary.csv in its order: "all N seeds", then "top K of N"."""
    return list(dict.fromkeys(r["selection"] for r in rows(path)))


def summary(path: Path, selection: str | None = None) -> dict[str, dict]:
    """{part: row} at NOISE from a transfer_summary.csv (its first selection unless named; "top":
    its top-k selection)."""
    found = [r for r in rows(path) if float(r["noise"]) == NOISE]
    chosen = {None: found[0]["selection"], "top": selections(path)[-1]}.get(selection, selection)
    return {r["part"]: r for r in found if r["selection"] == chosen}


def study_parts(path: Path, variant: str) -> dict[str, dict]:
    """{part: row} at NOISE of one variant of a study's intervals.csv."""
    return {r["part"]: r for r in rows(path) if r["variant"] == variant and float(r["noise"]) == NOISE}


def transfer_block() -> str:
    paper = paper_triangles(NOISE, SIZES)
    lines = [f"Transfer to other team sizes at {100 * NOISE:.0f} % noise (Tables 2-4): mean success (%) of the "
             "cells trained == running (diagonal), trained > running (down) and trained < running "
             "(up), each with a 95 % seed-bootstrap interval (each trained size's seeds resampled, "
             "every cell recomputed). The paper's lower triangle is down - up far above 0.", "",
             "| reading, networks | evaluation | diagonal | down | up | down - up | down - up says |",
             "|---|---|---|---|---|---|---|",
             f"| paper (p. 9, Table 2) | 1000 episodes per network | {100 * paper[0]:.1f} | "
             f"{100 * paper[1]:.1f} | {100 * paper[2]:.1f} | {100 * (paper[1] - paper[2]):+.1f} | |"]
    authors = RESULTS / "authors_2019" / "eval_authors" / "transfer_summary.csv"
    named = selections(authors) if authors.exists() else ["all seeds", "top k"]
    authors_seeds, authors_top = named[0], "the best " + named[-1].removeprefix("top ")
    entries = [
        ("SPEC reading, kinematic, 10 seeds (`assets/pretrained/kinematic`)", "1000 episodes, evaluation seed 0",
         RESULTS / "kinematic" / "transfer_summary.csv", None),
        ("the same networks", "1000 episodes, evaluation seed 1",
         RESULTS / "kinematic" / "eval_seed1" / "transfer_summary.csv", None),
        (f"authors' reading, {authors_seeds} (`assets/pretrained/authors_2019`)",
         "their way: cyclic copies, 201 steps, 500 episodes", authors, None),
        (f"the same, {authors_top} seeds per cell", "their way", authors, "top"),
        ("the same networks", "their way, the extra members untrained",
         RESULTS / "authors_2019" / "eval_authors_fresh" / "transfer_summary.csv", None),
        (f"the same, {authors_top} seeds per cell", "their way, the extra members untrained",
         RESULTS / "authors_2019" / "eval_authors_fresh" / "transfer_summary.csv", "top"),
        ("the same networks", "ours: a random assignment per episode, 500 steps",
         RESULTS / "authors_2019" / "eval_ours" / "transfer_summary.csv", None),
    ]
    for name, evaluation, path, selection in entries:
        if not path.exists():
            lines.append(f"| {name} | {evaluation} | not played: `{path.relative_to(ROOT)}` is missing | | | | |")
            continue
        s = summary(path, selection)
        lines.append(f"| {name} | {evaluation} | " + " | ".join(interval(s[p], p == "down - up") for p in PARTS)
                     + f" | {verdict(s['down - up'])} |")
    study = RESULTS / "ablations" / "intervals.csv"
    for variant, name in (("momentum_viscous", "momentum, viscous"), ("momentum_coulomb", "momentum, Coulomb"),
                          ("parameter_sharing", "parameter sharing"), ("team_pool", "a team-size pool")):
        grid = RESULTS / variant / "transfer_summary.csv"  # the variant's own 10-seed grid, where it has one
        if grid.exists():
            s = summary(grid)
            lines.append(f"| {name}, 10 seeds (`assets/pretrained/ablations/{variant}`) | 1000 episodes | "
                         + " | ".join(interval(s[p], p == "down - up") for p in PARTS)
                         + f" | {verdict(s['down - up'])} |")
        s = study_parts(study, variant)
        if s:
            lines.append(f"| {name}, 5 seeds (the study) | 100 episodes | "
                         + " | ".join(interval(s[p], p == "down - up") for p in PARTS)
                         + f" | {verdict(s['down - up'])} |")
    return "\n".join(lines)


def study_block(directory: Path, title: str) -> str:
    """Each variant's down - up at NOISE and its difference from the variant's reference, marked
    by whether it survives the study's multiple-comparison correction (multiple_comparisons.csv)."""
    diffs = {(r["variant"], r["part"]): r for r in rows(directory / "differences.csv")
             if float(r["noise"]) == NOISE}
    corrected = {(r["variant"], r["part"]): r for r in rows(directory / "multiple_comparisons.csv")
                 if float(r["noise"]) == NOISE}
    table = rows(directory / "ablations.csv")
    lines = [f"{title}: down - up at {100 * NOISE:.0f} % noise per variant with its 95 % seed-bootstrap "
             "interval, and its difference from the variant's reference (paired over seeds); "
             "**bold** where the difference survives the correction for the study's many comparisons "
             "(Holm for each declared variant's down - up, Benjamini-Hochberg for the rest: a finding), "
             "† where its interval excludes 0 but the correction does not keep it; the rest unresolved.", "",
             "| variant | seeds | diagonal | down - up | diagonal minus the reference's | down - up minus the "
             "reference's |", "|---|---|---|---|---|---|"]
    excluding = findings = 0
    for row in table:
        s = study_parts(directory / "intervals.csv", row["variant"])
        if not s:
            continue
        cells = []
        for part in ("diagonal", "down - up"):
            d = diffs.get((row["variant"], part))
            if d is None:
                cells.append("")
                continue
            text = f"{interval(d, True)} ({d['reference']})"
            survives = corrected[row["variant"], part]["survives"] == "true"
            excluding += d["verdict"] == "finding"
            findings += survives
            cells.append(f"**{text}**" if survives else f"{text} †" if d["verdict"] == "finding" else text)
        lines.append(f"| {row['variant']} | {row['seeds']} | {interval(s['diagonal'])} | "
                     f"{interval(s['down - up'], True)} | " + " | ".join(cells) + " |")
    lines += ["", f"{excluding} of the differences above exclude 0; {findings} survive the correction."]
    return "\n".join(lines)


def training_block() -> str:
    """Last-200 training success per team size: the kinematic grid's (its REPORT.md's table, which
    `boxpush report` wrote from the runs' metrics.csv) and the authors' reading's (training.csv)."""
    report = (RESULTS / "kinematic" / "REPORT.md").read_text()
    found = re.findall(r"^\| ([3-6]) \| (\d+) \| (\d+) \| ([\d.]+) % \+- ([\d.]+) \| (\d+) \(paper ~700\) \| "
                       r"(\d+) \| (\d+) \|$", report, flags=re.M)
    lines = ["| team size | SPEC reading: last-200 success (mean +- sd, 10 seeds) | successful return | "
             "episodes to converge (paper) | authors' reading: last-200 success | successful return |",
             "|---|---|---|---|---|---|"]
    authors = rows(RESULTS / "authors_2019" / "training.csv")
    for n, _, _, mean, sd, ret, conv, paper in found:
        mine = [r for r in authors if r["team_size"] == n]
        success = sum(float(r["last200_success"]) for r in mine) / len(mine)
        returns = [float(r["success_return"]) for r in mine if r["success_return"]]
        lines.append(f"| {n} | {mean} % +- {sd} | {ret} | {conv} ({paper}) | {100 * success:.1f} % "
                     f"({len(mine)} seeds) | {sum(returns) / len(returns):.0f} |")
    return "\n".join(lines)


def timing_rows(path: Path, label: str) -> list[str]:
    out = []
    for t in json.loads(path.read_text()):
        what = f"{t['command']}"
        if "episodes" in t:
            what += f", {t['episodes']} episodes"
        if "cells" in t:
            what += f", {t['cells']} cells"
        out.append(f"| {label} | {what} | {t['wall_s']:.0f} s | {t['machine']}, {t['finished'][:10]} |")
    return out


def performance_block() -> str:
    lines = ["| what | figure | measured on | command |", "|---|---|---|---|"]
    bench = RESULTS / "bench"
    env_file, learner_file = bench / "env.json", bench / "learner.json"
    if env_file.exists():
        e = json.loads(env_file.read_text())
        where = f"{e['machine']}, {e['cpu'].split(',')[0]}, {e['date']}, load {e['load_1min']}"
        cmd = "`.venv/bin/python bench/env.py --json`"
        repeats = e["repeats"]

        def figure(name: str, unit: str) -> str:
            """The best of the repeats, and their median where the file has it (from 22 Dec)."""
            best = f"{e[name]:,.0f} {unit}"
            if f"{name}_median" in e:
                best += f" (median of {repeats}: {e[f'{name}_median']:,.0f})"
            return best

        lines += [f"| single env (PettingZoo API), 4 agents, random actions, best of {repeats} | "
                  f"{figure('single_env_steps_per_s', 'steps/s')} | {where} | {cmd} |"]
        lines += [f"| batched env, B = {b} | {figure(f'batched_{b}_box_steps_per_s', 'box-steps/s')} | "
                  f"{where} | {cmd} |" for b in (1, 100, 1000)]
        if "batched_1000_one_thread_box_steps_per_s" in e:
            lines += [f"| batched env, B = 1000, one thread (of {e['threads']} above) | "
                      f"{figure('batched_1000_one_thread_box_steps_per_s', 'box-steps/s')} | {where} | {cmd} |"]
    if learner_file.exists():
        m = json.loads(learner_file.read_text())
        where = f"{m['machine']}, {m['date']}, load {m['load_1min']}"
        cmd = f"`.venv/bin/python bench/learner.py{' --quick' if m['quick'] else ''} --json`"
        lines += [f"| one learner update, stacked vs naive, G = 6 / 60 / 240 | {m['update_ratio_g6']:.0f}x / "
                  f"{m['update_ratio_g60']:.0f}x / {m['update_ratio_g240']:.0f}x cheaper | {where} | {cmd} |",
                  f"| train.py end to end, 10 seeds x 6 agents x {m['end_to_end_episodes']} episodes, the defaults "
                  f"({m['default_kernel']} kernel, compiled lockstep) | {m['end_to_end_default_wall_s']:.1f} s, "
                  f"{m['end_to_end_default_ratio']:.0f}x cheaper per agent update than the naive design | {where} | "
                  f"{cmd} |",
                  f"| the same, `--loop python` | {m['end_to_end_python_loop_wall_s']:.1f} s, "
                  f"{m['end_to_end_python_loop_ratio']:.0f}x | {where} | {cmd} |",
                  f"| the same, `--update-kernel torch` | {m['end_to_end_torch_wall_s']:.1f} s, "
                  f"{m['end_to_end_torch_ratio']:.0f}x | {where} | {cmd} |",
                  f"| one run, `train.py --agents 4 --seed 0 --episodes {m['single_run_episodes']}` (the main job's "
                  f"shape), the defaults / `--loop python` | {m['single_run_default_steps_per_s']:,} / "
                  f"{m['single_run_python_loop_steps_per_s']:,} env steps/s | {where} | {cmd} |"]
    lines += ["", "Wall times of the committed results (their timings.json):", "",
              "| result | what | wall | machine, date |", "|---|---|---|---|"]
    lines += timing_rows(RESULTS / "kinematic" / "timings.json", "kinematic grid")
    lines += timing_rows(RESULTS / "pymunk" / "timings.json", "pymunk grid")
    lines += timing_rows(RESULTS / "authors_2019" / "timings.json", "authors' reading")
    for ev in ("eval_authors", "eval_ours", "eval_authors_fresh"):
        lines += timing_rows(RESULTS / "authors_2019" / ev / "timings.json", f"authors' reading, {ev}")
    return "\n".join(lines)


def cells_of(path: Path) -> dict[tuple[int, int, float], dict]:
    return {(int(r["train_agents"]), int(r["run_agents"]), float(r["noise"])): r for r in rows(path)}


def momentum_block() -> str:
    """docs/momentum.md's cross-dynamics table: each grid's networks in their own world and in the
    others, from the committed transfer.csv files; a diagonal cell with its seed interval, down
    and up with their seed-bootstrap intervals where the table's transfer_summary.csv exists
    (`bash scripts/regenerate.sh momentum-M` writes it), else their point value."""
    tables = [("none", "none (own)", RESULTS / "kinematic"),
              ("none", "viscous", RESULTS / "momentum-viscous" / "none_networks_with_viscous"),
              ("none", "coulomb", RESULTS / "momentum-coulomb" / "none_networks_with_coulomb"),
              ("viscous", "viscous (own)", RESULTS / "momentum-viscous"),
              ("viscous", "none", RESULTS / "momentum-viscous" / "cross_none"),
              ("coulomb", "coulomb (own)", RESULTS / "momentum-coulomb"),
              ("coulomb", "none", RESULTS / "momentum-coulomb" / "cross_none")]
    lines = ["| networks trained with | run with | episodes per network | noise | diagonal 3 / 4 / 5 / 6 "
             "(cell interval) | down | up | down - up |", "|---|---|---|---|---|---|---|---|"]
    for trained, run, directory in tables:
        cells = cells_of(directory / "transfer.csv")
        summary_file = directory / "transfer_summary.csv"
        summaries = ({(float(r["noise"]), r["part"]): r for r in rows(summary_file)}
                     if summary_file.exists() else {})
        episodes = sorted({int(c["episodes"]) for c in cells.values()})
        for noise in sorted({k[2] for k in cells}):
            diagonal = " / ".join(f"{pct(cells[n, n, noise]['success'])} ({100 * float(cells[n, n, noise]['ci_low']):.0f}-"
                                  f"{100 * float(cells[n, n, noise]['ci_high']):.0f})" for n in SIZES)
            parts = []
            for part, test in (("down", lambda n, m: n > m), ("up", lambda n, m: n < m)):
                if (noise, part) in summaries:
                    parts.append(interval(summaries[noise, part]))
                else:
                    values = [float(c["success"]) for (n, m, p), c in cells.items() if p == noise and test(n, m)]
                    parts.append(pct(sum(values) / len(values)))
            gap = interval(summaries[noise, "down - up"], True) if (noise, "down - up") in summaries else "no interval"
            lines.append(f"| {trained} | {run} | {'/'.join(map(str, episodes))} | {100 * noise:.0f} % | {diagonal} | "
                         f"{parts[0]} | {parts[1]} | {gap} |")
    return "\n".join(lines)


def scaling_block() -> str:
    """The scaling study's measures per recipe and arena at its goal's noise (summary.csv of
    docs/results/scaling, written by `boxpush scale`), with the stages' wall times (timings.json)."""
    directory = RESULTS / "scaling"
    summary = rows(directory / "summary.csv")
    pairs = list(dict.fromkeys((r["recipe"], r["arena"]) for r in summary))
    plays_others = {r.name for r in load_scaling(ROOT / "studies/scaling.toml").recipes if r.runs_of}
    found = {(r["recipe"], r["arena"], r["part"]): r for r in summary}
    lines = [f"The scaling study (`studies/scaling.toml`, docs/results/scaling) at "
             f"{100 * float(summary[0]['noise']):.0f} % noise: success (%) with its 95 % seed-bootstrap "
             "interval; the worst cell over run sizes 2-12 of the best train size; held out: the mean "
             "over the held-out layouts and run sizes.", "",
             "| recipe | arena | diagonal | down | up | worst cell | held out | goal (>= 90 % every size, "
             ">= 80 % held out) | training + tables |", "|---|---|---|---|---|---|---|---|---|"]
    for recipe, arena in pairs:
        parts = ("diagonal", "down", "up", "worst", "held_out")
        # A recipe trained at the largest run size has no "up" cells: no row, a dash.
        cells = [interval(found[recipe, arena, part]) if (recipe, arena, part) in found else "-"
                 for part in parts]
        walls = [e for path in sorted((directory / "tables" / arena / recipe).glob("*/timings.json"))
                 for e in json.loads(path.read_text())]
        # A recipe that plays another's runs (runs_of) has tables and no training of its own.
        trained = ROOT / "assets/pretrained/scaling" / arena / recipe / "timings.json"
        train = [] if recipe in plays_others else json.loads(trained.read_text())
        wall = sum(e["wall_s"] for e in train + walls if e["command"] in ("scale train", "scale table"))
        goal = found[recipe, arena, "worst"]["goal"]
        lines.append(f"| {recipe} | {arena} | " + " | ".join(cells) + f" | {goal} | {wall / 60:.0f} min |")
    return "\n".join(lines)


def factors_notes_block() -> str:
    """docs/results/authors_factors/notes.md's table: per variant of the factor study at NOISE, the
    diagonal, down, up and down - up (intervals.csv), and for every train variant down - up with
    untrained extra members (interaction_intervals.csv, the same seed bootstrap as the study's)."""
    directory = RESULTS / "authors_factors"
    extras = {r["train_variant"]: r for r in rows(directory / "interaction_intervals.csv")
              if r["eval_variant"] == "authors_extra_fresh" and float(r["noise"]) == NOISE
              and r["part"] == "down - up"}
    lines = ["| variant | kind | diagonal | down | up | down - up | down - up, extras untrained |",
             "|---|---|---|---|---|---|---|"]
    for row in rows(directory / "ablations.csv"):
        s = study_parts(directory / "intervals.csv", row["variant"])
        if not s:
            continue
        untrained = interval(extras[row["variant"]], True) if row["variant"] in extras else ""
        lines.append(f"| {row['variant']} | {row['kind']} | {interval(s['diagonal'])} | "
                     f"{interval(s['down'])} | {interval(s['up'])} | {interval(s['down - up'], True)} | "
                     f"{untrained} |")
    diagonal, down, up = paper_triangles(NOISE, SIZES)
    lines.append(f"| paper | | {pct(diagonal)} | {pct(down)} | {pct(up)} | {pct(down - up, True)} | |")
    return "\n".join(lines)


PACKAGES = ("sim", "agents", "render", "training")


def modules_block() -> str:
    """Every module of the four packages, and the top-level scripts, with the first line of its
    docstring (a module without one is listed as such, for its author to fix)."""
    paths = [p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))]
    paths += [ROOT / "train.py"] + [p for folder in ("bench", "scripts", "studies/notebooks", "tests/mutation")
                                    for p in sorted((ROOT / folder).glob("*.py"))]
    lines = ["| module | what it is (its docstring's first line) |", "|---|---|"]
    for path in paths:
        doc = ast.get_docstring(ast.parse(path.read_text())) or "(no docstring)"
        first = " ".join(doc.split("\n\n")[0].split())
        lines.append(f"| `{path.relative_to(ROOT)}` | {first.replace('|', '/')} |")
    return "\n".join(lines)


BLOCKS = {
    "transfer": transfer_block,
    "study": lambda: study_block(RESULTS / "ablations", "The study of the paper's readings "
                                 "(`studies/paper_readings.toml`, docs/results/ablations)"),
    "authors-factors": lambda: study_block(RESULTS / "authors_factors", "The factor study of the authors' "
                                           "code (`studies/authors_factors.toml`, docs/results/authors_factors)"),
    "scaling": scaling_block,
    "training": training_block,
    "performance": performance_block,
}
PACKAGE_DOC = ROOT / "docs" / "package.md"
PACKAGE_BLOCKS = {"modules": modules_block}
MOMENTUM_DOC = ROOT / "docs" / "momentum.md"
MOMENTUM_BLOCKS = {"momentum-transfer": momentum_block}
FACTORS_NOTES = RESULTS / "authors_factors" / "notes.md"
FACTORS_NOTES_BLOCKS = {"factors-table": factors_notes_block}
FILES = {README: BLOCKS, PACKAGE_DOC: PACKAGE_BLOCKS, MOMENTUM_DOC: MOMENTUM_BLOCKS,
         FACTORS_NOTES: FACTORS_NOTES_BLOCKS}


def block_pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- generated: {re.escape(name)} -->\n)(.*?)(<!-- end generated: {re.escape(name)} -->)",
                      flags=re.S)


def render(text: str, blocks: dict = BLOCKS, where: str = "docs/results/README.md") -> str:
    """`text` with every generated block of `blocks` rewritten from the data; a ValueError for a
    block that the text lacks."""
    for name, make in blocks.items():
        pattern = block_pattern(name)
        if not pattern.search(text):
            raise ValueError(f"{where}: no block '<!-- generated: {name} -->' ... "
                             f"'<!-- end generated: {name} -->'")
        body = make()
        text = pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(3), text)
    return text


def stale_blocks(text: str, blocks: dict = BLOCKS) -> list[str]:
    """The names of the blocks of `text` that differ from what `render` writes."""
    fresh = render(text, blocks)
    return [name for name in blocks
            if block_pattern(name).search(text).group(2) != block_pattern(name).search(fresh).group(2)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a generated block is stale")
    args = parser.parse_args()
    stale = []
    for path, blocks in FILES.items():
        text = path.read_text()
        if args.check:
            stale += [f"{path.relative_to(ROOT)}: {name}" for name in stale_blocks(text, blocks)]
        else:
            write_text(path, render(text, blocks, str(path.relative_to(ROOT))))
    if stale:
        print(f"stale generated block(s) {stale}: run .venv/bin/python -m training.reports.docs_blocks", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
