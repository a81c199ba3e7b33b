"""Per team size of a sweep directory: whether its runs annealed, from their metrics.csv.

    .venv/bin/python scripts/final_epsilon.py runs/momentum-coulomb > final_epsilon.md

A markdown table: episodes, env steps per run (min-max over seeds), the epsilon of the last
episode (min-max; annealed when it is eps_end, 0.005 [paper]), the episode at which it reached
eps_end, and the training success over the last 200 episodes (mean over seeds, and the lowest seed),
beside the success over the 200 episodes before them (has learning levelled off?).
"""

from __future__ import annotations

import sys

import numpy as np

from agents.dqn_config import DQNConfig
from training.rundir import discover_runs
from training.stats import read_metrics

LAST = 200  # episodes of the training success [paper: the tables' networks are the final ones]


def main(sweep_dir: str) -> int:
    eps_end = DQNConfig().eps_end
    print(f"Final epsilon per team size, `{sweep_dir}` (annealed: epsilon {eps_end:g}).\n")
    print("| agents | runs | episodes | env steps per run | final epsilon | eps_end reached at episode "
          f"| success, last {LAST} (lowest seed) | success, the {LAST} before |")
    print("|---|---|---|---|---|---|---|---|")
    for n, runs in discover_runs(sweep_dir).items():
        metrics = [read_metrics(run / "metrics.csv") for run in runs]
        steps = [int(m["steps"].sum()) for m in metrics]
        final = [float(m["epsilon"][-1]) for m in metrics]
        reached = [int(np.argmax(m["epsilon"] <= eps_end + 1e-9)) if (m["epsilon"] <= eps_end + 1e-9).any()
                   else None for m in metrics]
        last = [100 * m["success"][-LAST:].mean() for m in metrics]
        before = [100 * m["success"][-2 * LAST:-LAST].mean() for m in metrics]
        at = "never" if None in reached else f"{min(reached)}-{max(reached)}"
        print(f"| {n} | {len(runs)} | {len(metrics[0]['episode'])} | {min(steps)}-{max(steps)} | "
              f"{min(final):.3f}-{max(final):.3f} | {at} | {np.mean(last):.1f} ({min(last):.1f}) | "
              f"{np.mean(before):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
