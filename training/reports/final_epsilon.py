"""Per team size of a sweep directory: whether its runs annealed, from their metrics.csv.

    .venv/bin/python -m training.reports.final_epsilon runs/momentum-coulomb > final_epsilon.md

A markdown table: episodes, env steps per run (min-max over seeds), the epsilon of the last
episode (min-max; annealed when it is eps_end, 0.005 [paper]), the episode at which it reached
eps_end, and the training success over the last 200 episodes (mean over seeds, and the lowest seed),
beside the success over the 200 episodes before them (has learning levelled off?).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agents.dqn_config import DQNConfig
from training.rundir import discover_runs
from training.stats import read_metrics

LAST = 200  # episodes of the training success [paper: the tables' networks are the final ones]


def final_epsilon_table(sweep_dir: str | Path) -> str:
    """The markdown table of the module docstring, one row per team size of `sweep_dir`."""
    eps_end = DQNConfig().eps_end
    lines = [f"Final epsilon per team size, `{sweep_dir}` (annealed: epsilon {eps_end:g}).", "",
             "| agents | runs | episodes | env steps per run | final epsilon | eps_end reached at episode "
             f"| success, last {LAST} (lowest seed) | success, the {LAST} before |",
             "|---|---|---|---|---|---|---|---|"]
    for n, runs in discover_runs(sweep_dir).items():
        metrics = [read_metrics(run / "metrics.csv") for run in runs]
        steps = [int(m["steps"].sum()) for m in metrics]
        final = [float(m["epsilon"][-1]) for m in metrics]
        reached = [int(np.argmax(m["epsilon"] <= eps_end + 1e-9)) if (m["epsilon"] <= eps_end + 1e-9).any()
                   else None for m in metrics]
        last = [100 * m["success"][-LAST:].mean() for m in metrics]
        before = [100 * m["success"][-2 * LAST:-LAST].mean() for m in metrics]
        at = "never" if None in reached else f"{min(reached)}-{max(reached)}"
        lines.append(f"| {n} | {len(runs)} | {len(metrics[0]['episode'])} | {min(steps)}-{max(steps)} | "
                     f"{min(final):.3f}-{max(final):.3f} | {at} | {np.mean(last):.1f} ({min(last):.1f}) | "
                     f"{np.mean(before):.1f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m training.reports.final_epsilon SWEEP_DIR")
    print(final_epsilon_table(sys.argv[1]), end="")
