"""Summaries of runs: windowed learning curves, convergence, and intervals over networks."""

from __future__ import annotations

import csv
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


def bootstrap_interval(values: np.ndarray, confidence: float = 0.95, n_resamples: int = 10_000,
                       seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high): the mean over networks and a percentile bootstrap interval.

    The networks (one per trained seed) are resampled with replacement, so
    the interval reflects how much success varies from one trained team to
    the next. One network gives a zero-width interval.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"values: expected a non-empty 1-d array, got shape {values.shape}")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(n_resamples, values.size))].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha])
    return float(values.mean()), float(low), float(high)
