"""Do two grids' networks play the same? Transfer success of both, cell by cell, with intervals.

    .venv/bin/python studies/notebooks/network_equivalence.py OLD_DIR NEW_DIR [--noise 0.1] [--episodes 200]

OLD_DIR and NEW_DIR hold n{N}_s{seed}/networks.pt runs (e.g. the committed
assets/pretrained/kinematic of an earlier commit and a regenerated sweep). Every cell (trained
size x running size) is played by both with the same evaluation seed and episodes, each in the
world its runs were trained in. Per cell: both successes, their difference and a 95 % bootstrap
interval of the difference that resamples each grid's seeds on its own (the seeds are the
independent units); then the same for the summaries (diagonal, scaling down, scaling up,
down - up). A difference is called one only where its interval excludes 0. Markdown on stdout.
"""

from __future__ import annotations

import argparse

import numpy as np

from training.rundir import discover_runs
from training.studies.transfer import evaluate_cell

BOOTSTRAP = 10_000


def difference_interval(a: np.ndarray, b: np.ndarray, rng: np.random.Generator
                        ) -> tuple[float, float, float]:
    """(mean(b) - mean(a), 2.5 %, 97.5 %) over seed resamples of each side; a and b are
    (seeds, ...) arrays whose last axes are averaged."""
    ia = rng.integers(0, len(a), size=(BOOTSTRAP, len(a)))
    ib = rng.integers(0, len(b), size=(BOOTSTRAP, len(b)))
    diffs = b[ib].mean(axis=1) - a[ia].mean(axis=1)
    diffs = diffs.reshape(BOOTSTRAP, -1).mean(axis=1)
    return float(b.mean() - a.mean()), float(np.percentile(diffs, 2.5)), float(np.percentile(diffs, 97.5))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--episodes", type=int, default=200, help="per network set (seed) and cell")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed")
    args = parser.parse_args()
    grids = {name: discover_runs(path, needs="networks.pt") for name, path in (("old", args.old),
                                                                                ("new", args.new))}
    sizes = sorted(set(grids["old"]) & set(grids["new"]))
    # per[name][(n, m)] = (seeds,) success of each seed's networks
    per = {name: {(n, m): np.array(evaluate_cell(grid[n], m, args.noise, "kinematic", args.episodes,
                                                 seed=args.seed).per_run)
                  for n in sizes for m in sizes}
           for name, grid in grids.items()}
    rng = np.random.default_rng(0)
    print(f"Transfer success at {args.noise:.0%} noise, {args.episodes} episodes per seed and cell, "
          f"evaluation seed {args.seed}: old = `{args.old}`, new = `{args.new}`. Difference new - old "
          "with a 95 % bootstrap interval over each grid's seeds.\n")
    print("| trained | running | old % | new % | new - old [95 % interval] |")
    print("|---|---|---|---|---|")
    found = 0
    for n in sizes:
        for m in sizes:
            a, b = per["old"][(n, m)], per["new"][(n, m)]
            d, lo, hi = difference_interval(a, b, rng)
            found += not lo <= 0.0 <= hi
            print(f"| {n} | {m} | {100 * a.mean():.1f} | {100 * b.mean():.1f} | "
                  f"{100 * d:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] |")
    print(f"\n{found} of {len(sizes) ** 2} cells differ (interval excludes 0).\n")
    groups = {"diagonal": [(n, n) for n in sizes],
              "scaling down": [(n, m) for n in sizes for m in sizes if m < n],
              "scaling up": [(n, m) for n in sizes for m in sizes if m > n]}
    print("| summary | old % | new % | new - old [95 % interval] |")
    print("|---|---|---|---|")
    summaries = {}
    for name, cells in groups.items():
        # Seeds of one size are independent; a summary averages its cells per seed index, so
        # each size's seeds are resampled with its cells.
        a = np.stack([np.stack([per["old"][c] for c in cells if c[0] == n]).mean(axis=0)
                      for n in sizes if any(c[0] == n for c in cells)], axis=1)
        b = np.stack([np.stack([per["new"][c] for c in cells if c[0] == n]).mean(axis=0)
                      for n in sizes if any(c[0] == n for c in cells)], axis=1)
        summaries[name] = (a, b)
        d, lo, hi = difference_interval(a, b, rng)
        print(f"| {name} | {100 * a.mean():.1f} | {100 * b.mean():.1f} | "
              f"{100 * d:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] |")
    (da, db), (ua, ub) = summaries["scaling down"], summaries["scaling up"]
    a = da.mean(axis=1) - ua.mean(axis=1)  # (seeds,)
    b = db.mean(axis=1) - ub.mean(axis=1)
    d, lo, hi = difference_interval(a, b, rng)
    print(f"| down - up | {100 * a.mean():+.1f} | {100 * b.mean():+.1f} | "
          f"{100 * d:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}] |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
