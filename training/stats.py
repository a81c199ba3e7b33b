"""Summaries of runs: windowed learning curves, convergence, intervals over networks, and the
authors' top-k seed selection."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

WINDOW = 100  # episodes per point of Figs. 10-11 [paper: 5000 episodes -> 50 points]


def read_metrics(path: str | Path) -> dict[str, np.ndarray]:
    """metrics.csv -> {column: array}; a clear error for a missing or empty file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"metrics: no file at {path}")
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if len(rows) < 2:
        raise ValueError(f"metrics: {path} holds no episodes")
    try:
        body = np.array(rows[1:], dtype=np.float64).reshape(-1, len(rows[0]))
    except ValueError as err:
        raise ValueError(f"metrics: {path} is not a table of numbers ({err})") from None
    return {name: body[:, k] for k, name in enumerate(rows[0])}


def windowed(values: np.ndarray, window: int = WINDOW, where: np.ndarray | None = None) -> np.ndarray:
    """Mean of `values` over consecutive windows (of the episodes `where` holds); NaN if none."""
    n = len(values) // window
    v = values[: n * window].reshape(n, window)
    mask = np.ones_like(v, dtype=bool) if where is None else where[: n * window].reshape(n, window)
    counts = mask.sum(axis=1)
    sums = np.where(mask, v, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def successful_return_curve(metrics: dict[str, np.ndarray], window: int = WINDOW) -> np.ndarray:
    """Fig. 10: mean cumulative reward of the successful episodes in each window."""
    return windowed(metrics["return"], window, metrics["success"] > 0)


def episodes_to_convergence(curve: np.ndarray, window: int = WINDOW, tolerance: float = 0.05,
                            tail: int = 5) -> int | None:
    """Episodes until a windowed curve settles: the end of the first window from which every
    later window stays within `tolerance` of the final level (the mean of the last `tail`
    windows). None when the curve never settles or has no final level."""
    finite = np.isfinite(curve)
    if finite.sum() < tail or not finite[-tail:].all():
        return None
    final = curve[-tail:].mean()
    inside = finite & (np.abs(curve - final) <= tolerance * abs(final))
    outside = np.flatnonzero(~inside)
    first = 0 if outside.size == 0 else outside[-1] + 1
    return None if first >= len(curve) else int((first + 1) * window)


BOOTSTRAP_RESAMPLES = 10_000  # resamples of every seed bootstrap


def bootstrap_resamples(n_values: int, n_resamples: int, seed: int | list[int]) -> np.ndarray:
    """(n_resamples, n_values) indices drawn with replacement: the resamples of a percentile
    bootstrap, the same for the same `seed` (an int or a list of ints, as numpy seeds take)."""
    return np.random.default_rng(seed).integers(0, n_values, size=(n_resamples, n_values))


def percentile_interval(estimates: np.ndarray, confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) percentile interval of bootstrap `estimates` along their first axis (resamples)."""
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(estimates, [alpha, 1.0 - alpha], axis=0)
    return low, high


def bootstrap_interval(values: np.ndarray, confidence: float = 0.95,
                       n_resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high): the mean over networks and a percentile bootstrap interval.

    The networks (one per trained seed) are resampled with replacement, so
    the interval reflects how much success varies from one trained team to
    the next. One network gives a zero-width interval.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"values: expected a non-empty 1-d array, got shape {values.shape}")
    means = values[bootstrap_resamples(values.size, n_resamples, seed)].mean(axis=1)
    low, high = percentile_interval(means, confidence)
    return float(values.mean()), float(low), float(high)


def top_seeds(per_seed: np.ndarray, rank_by: list[int], k: int,
              rows: np.ndarray | None = None) -> np.ndarray:
    """Indices (R, k) of the k best seeds of each resample, the authors' seed selection.

    `per_seed` is (seeds, levels): one row per trained seed (in seed order),
    one column per noise level. Seeds rank by column rank_by[0], best
    first, ties by rank_by[1], and so on, full ties to the lower seed: the
    authors sort the rows of their seeds, read in seed order, with pandas'
    stable sort_values on (10 %, 30 %, 50 %) descending and keep head(k)
    (old_code/select_seed_based_on_csv.py). `rows` (R, seeds): the seeds of
    each bootstrap resample, among which the selection is made again (a
    seed drawn twice may be kept twice); None: the seeds as they are (R = 1).
    """
    rows = np.arange(len(per_seed))[None, :] if rows is None else rows
    if not 1 <= k <= rows.shape[1]:
        raise ValueError(f"k: expected 1..{rows.shape[1]} (the seeds there are), got {k}")
    # np.lexsort's last key sorts first; negated successes sort best first (exact for floats),
    # and the seed index, the first key, breaks full ties.
    keys = [rows] + [-per_seed[rows, column] for column in reversed(rank_by)]
    order = np.lexsort(keys, axis=-1)
    return np.take_along_axis(rows, order[:, :k], axis=1)


def bootstrap_p_value(resampled: np.ndarray) -> float:
    """Two-sided bootstrap p-value of "the difference is 0" from a difference's resamples: twice
    the smaller tail share of resamples at or beyond 0, with the +1 that keeps a p-value from a
    finite number of resamples above 0 (Davison & Hinkley 1997, eq. 4.11), capped at 1."""
    resampled = np.asarray(resampled, dtype=np.float64)
    tail = min(int((resampled <= 0).sum()), int((resampled >= 0).sum()))
    return min(1.0, 2.0 * (tail + 1) / (resampled.size + 1))


def holm_adjusted(p_values: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error): the i-th smallest p times (m - i),
    made non-decreasing in that order, capped at 1; in the order given."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


def benjamini_hochberg_adjusted(p_values: list[float]) -> list[float]:
    """Benjamini-Hochberg adjusted p-values (false discovery rate): the i-th smallest p times m / i,
    made non-increasing from the largest down, capped at 1; in the order given."""
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted, running = [0.0] * m, 1.0
    for rank in range(m - 1, -1, -1):
        i = order[rank]
        running = min(running, m * p_values[i] / (rank + 1))
        adjusted[i] = running
    return adjusted


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success fraction (Wilson 1927): unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or `trials` successes."""
    if trials < 1:
        raise ValueError(f"trials: expected at least 1, got {trials}")
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return max(0.0, centre - half), min(1.0, centre + half)
