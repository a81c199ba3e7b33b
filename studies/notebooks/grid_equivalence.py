"""Are two sweeps of the same grid statistically the same? (for a kernel that changes bits)

    .venv/bin/python studies/notebooks/grid_equivalence.py runs/kinematic-grid runs/kinematic-grid-numba

Per team size: the training success over the last 200 episodes and the mean return of the
successful ones among them, mean and standard deviation over the seeds of each sweep, and
whether the difference of the means lies within the seeds' spread (|difference| <= the larger
standard deviation), as a markdown table.
"""

from __future__ import annotations

import sys

import numpy as np

from training.rundir import discover_runs
from training.stats import read_metrics

LAST = 200  # episodes, as the training summaries and final_epsilon.py


def per_seed(sweep_dir: str) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """{team size: (success of each seed, success return of each seed)} over the last LAST episodes."""
    out = {}
    for n, runs in discover_runs(sweep_dir).items():
        success, returns = [], []
        for run in runs:
            m = read_metrics(run / "metrics.csv")
            won = m["success"][-LAST:] > 0
            success.append(won.mean())
            returns.append(m["return"][-LAST:][won].mean() if won.any() else np.nan)
        out[n] = (np.array(success), np.array(returns))
    return out


def main(a: str, b: str) -> int:
    first, second = per_seed(a), per_seed(b)
    print(f"Training over the last {LAST} episodes, mean +- sd over seeds: A = `{a}`, B = `{b}`.\n")
    print("| agents | seeds | success A | success B | within spread | success return A | success return B "
          "| within spread |")
    print("|---|---|---|---|---|---|---|---|")
    for n in sorted(set(first) & set(second)):
        cells = [str(n), f"{len(first[n][0])} / {len(second[n][0])}"]
        for k, scale in ((0, 100.0), (1, 1.0)):
            x, y = first[n][k] * scale, second[n][k] * scale
            mx, my, sx, sy = np.nanmean(x), np.nanmean(y), np.nanstd(x), np.nanstd(y)
            cells += [f"{mx:.1f} +- {sx:.1f}", f"{my:.1f} +- {sy:.1f}",
                      "yes" if abs(mx - my) <= max(sx, sy) else "no"]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: grid_equivalence.py SWEEP_A SWEEP_B")
    sys.exit(main(sys.argv[1], sys.argv[2]))
