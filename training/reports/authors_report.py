"""docs/results/authors_2019/: the authors' reading trained and tested their way, beside the paper
and our SPEC reading. Every number is read from the files this script is given.

Run (after `boxpush evaluate` has written the evaluations, as scripts/authors_results.sh does):
  .venv/bin/python -m training.reports.authors_report RUNS --authors-eval DIR --ours-eval DIR --top K --out DOCS

RUNS without metrics.csv (the committed networks, assets/pretrained/authors_2019) keeps DOCS's
training.csv, so the REPORT is rebuilt from a clean clone after its evaluations are replayed.

- training.csv: per team size and seed, the greedy same-size team's success in one episode under
  the test's step cap, and the last 200 training episodes' success, final epsilon and mean
  return of the successful ones (metrics.csv);
- REPORT.md: Tables 2-4 side by side (paper | top-K seeds | all seeds | our SPEC reading, the
  committed docs/results/kinematic table), and the summaries with their 95 % seed-bootstrap
  intervals (the evaluations' transfer_summary.md).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from sim.atomic import write_text
from training.reports.claims import claims_section
from training.rundir import discover_runs
from training.stats import read_metrics
from training.studies.transfer import EvalOptions, evaluate_cell, load_paper_results, paper_table

LAST = 200  # training episodes summarised per run, as `boxpush report` does
TRAINING_COLUMNS = ("team_size", "seed", "greedy_success", "last200_success", "final_epsilon",
                    "success_return")
SPEC_TABLE = Path("docs/results/kinematic/transfer.csv")  # our SPEC reading, 10 seeds x 1000 episodes


def read_cells(path: Path) -> dict[tuple[int, int, float], float]:
    """{(trained, running, noise): success} of a transfer csv."""
    with path.open(newline="") as f:
        return {(int(r["train_agents"]), int(r["run_agents"]), float(r["noise"])): float(r["success"])
                for r in csv.DictReader(f)}


def training_rows(runs: Path, max_steps: int) -> list[dict]:
    rows = []
    options = EvalOptions(assignment="cyclic", max_steps=max_steps)
    for n, paths in sorted(discover_runs(runs, needs="networks.pt").items()):
        for path in paths:
            seed = int(path.name.split("_s")[1])
            greedy = evaluate_cell([path], n, 0.0, "kinematic", 1, options=options).success
            metrics = read_metrics(path / "metrics.csv")
            won = metrics["success"][-LAST:] > 0
            returns = metrics["return"][-LAST:][won]
            rows.append({"team_size": n, "seed": seed, "greedy_success": f"{greedy:.0f}",
                         "last200_success": f"{won.mean():.4f}",
                         "final_epsilon": f"{metrics['epsilon'][-1]:.4f}",
                         "success_return": f"{returns.mean():.1f}" if returns.size else ""})
    return rows


def side_by_side(noise: float, paper: dict, top: dict, everyone: dict, spec: dict, k: int) -> list[str]:
    table = paper_table(paper, noise)
    sizes = sorted({n for n, _, _ in everyone})
    lines = [f"**noise {noise:.0%}**: paper | top {k} | all | our SPEC reading", "",
             "| trained \\ running | " + " | ".join(map(str, sizes)) + " |", "|---" * (len(sizes) + 1) + "|"]
    for n in sizes:
        entries = []
        for m in sizes:
            key = (n, m, noise)
            values = [table.get((n, m)) if table else None, *(100 * d[key] if key in d else None
                                                              for d in (top, everyone, spec))]
            entries.append(" / ".join("-" if v is None or math.isnan(v) else f"{v:.0f}" for v in values))
        lines.append(f"| {n} | " + " | ".join(entries) + " |")
    return lines + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, help="the sweep directory of the authors' reading")
    parser.add_argument("--authors-eval", type=Path, required=True, help="its evaluation, the authors' way")
    parser.add_argument("--ours-eval", type=Path, required=True, help="its evaluation, our way")
    parser.add_argument("--top", type=int, required=True, help="K of the top-K selection evaluated")
    parser.add_argument("--also", action="append", default=[], metavar="TITLE=DIR",
                        help="another evaluation of the runs whose summary the report shows too")
    parser.add_argument("--max-steps", type=int, default=201, help="the test's step cap")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    args.out.mkdir(parents=True, exist_ok=True)
    if any(args.runs.glob("n*_s*/metrics.csv")):
        rows = training_rows(args.runs, args.max_steps)
        buf = io.StringIO(newline="")
        writer = csv.DictWriter(buf, fieldnames=TRAINING_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        write_text(args.out / "training.csv", buf.getvalue())
    else:  # the committed networks (assets/pretrained/) keep no metrics: read the committed table
        with (args.out / "training.csv").open(newline="") as f:
            rows = [{**r, "team_size": int(r["team_size"]), "seed": int(r["seed"])} for r in csv.DictReader(f)]

    paper = load_paper_results()
    everyone = read_cells(args.authors_eval / "transfer.csv")
    top = read_cells(args.authors_eval / f"transfer_top{args.top}.csv")
    spec = read_cells(SPEC_TABLE)
    seeds = sorted({r["seed"] for r in rows})
    config = json.loads((next(args.runs.glob("n*_s*")) / "config.json").read_text())
    lines = ["# The authors' reading: their arena, learner and test", "",
             f"Team sizes 3-6 x {len(seeds)} seeds x {config['config']['episodes']} episodes, scenario "
             f"`{config['scenario_name']}`, learner overlay `authors_2019`; tested their way (cyclic copies, "
             f"{args.max_steps}-step cap) and ours. Generated by `python -m training.reports.authors_report` "
             "from the files beside it.", "",
             "## Training", "",
             f"Greedy same-size teams that succeed (one episode, {args.max_steps}-step cap): "
             + ", ".join(f"N = {n}: {sum(r['greedy_success'] == '1' for r in rows if r['team_size'] == n)}"
                         f"/{sum(r['team_size'] == n for r in rows)}" for n in (3, 4, 5, 6)) + "; "
             f"last {LAST} training episodes' success "
             f"{100 * np.mean([float(r['last200_success']) for r in rows]):.1f} % (mean over runs). "
             "Per run: `training.csv`; learning curves (Fig. 10), per-agent distances (Fig. 11), traces "
             "and failures: [sweep/REPORT.md](sweep/REPORT.md).", "",
             "## Tables 2-4 side by side", "",
             f"Success (%) per cell: the paper | the authors' reading, mean of the top {args.top} seeds | "
             "all seeds | our SPEC reading (`docs/results/kinematic`, 10 seeds, our test).", "",
             f"The top {args.top}: for each (trained, running) pair of team sizes, its seeds ranked by their "
             "success in that pair's cell at 10 % noise, ties broken by 30 %, then 50 %, then the lower "
             f"seed; the same {args.top} seeds give the pair's cell at every noise level (the authors' "
             "`select_seed_based_on_csv.py`; `training.stats.top_seeds`). Every seed's success per cell "
             "is in `eval_authors/transfer_per_seed.csv`, so the selection can be recomputed.", ""]
    for noise in (0.1, 0.3, 0.5):
        lines += side_by_side(noise, paper, top, everyone, spec, args.top)
    lines += ["## Summaries with intervals", "", "### Tested the authors' way", ""]
    lines += (args.authors_eval / "transfer_summary.md").read_text().split("\n", 2)[2].splitlines()
    lines += ["", "### Tested our way", ""]
    lines += (args.ours_eval / "transfer_summary.md").read_text().split("\n", 2)[2].splitlines()
    for text in args.also:
        title, _, directory = text.partition("=")
        lines += ["", f"### {title}", ""]
        lines += (Path(directory) / "transfer_summary.md").read_text().split("\n", 2)[2].splitlines()
    write_text(args.out / "REPORT.md", claims_section(args.out, "\n".join(lines).rstrip() + "\n"))


if __name__ == "__main__":
    main()
