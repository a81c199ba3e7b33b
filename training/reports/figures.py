"""The paper's figures from a sweep directory: Fig. 10, Fig. 11, training success, Tables 2-4 as heatmaps.

A sweep directory holds one run per team size and seed, `n{N}_s{seed}/`,
each with a `metrics.csv` (training.trainer). Every figure is a PNG.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

from agents.policy import NETWORKS_FILE
from training.rundir import run_dir

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.atomic import atomic_path  # noqa: E402
from training.stats import WINDOW, read_metrics, successful_return_curve, windowed  # noqa: E402


def curve_window(episodes: int) -> int:
    """Episodes per point: the paper's 100 [Figs. 10-11], fewer for runs under 1000 episodes,
    so a short run still gives about 10 points."""
    return max(1, min(WINDOW, episodes // 10))


def _curves(runs: list[Path], extract) -> np.ndarray:
    """(seeds, windows) array of one windowed curve per run, cut to the shortest run."""
    curves = [extract(read_metrics(run / "metrics.csv")) for run in runs]
    length = min(len(c) for c in curves)
    return np.array([c[:length] for c in curves])


def _band(ax, curves: np.ndarray, label: str, color, window: int = WINDOW) -> None:
    x = (np.arange(curves.shape[1]) + 1) * window
    with warnings.catch_warnings():  # windows where no seed succeeded stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean, sd = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
    ax.plot(x, mean, color=color, label=label)
    ax.fill_between(x, mean - sd, mean + sd, color=color, alpha=0.2, linewidth=0)


def plot_learning_curves(runs_by_size: dict[int, list[Path]], out: str | Path) -> Path:
    """Fig. 10: cumulative reward of successful episodes per 100 episodes, mean +- sd over seeds.

    The one Fig. 10 plotter: `boxpush report` and the trainer's
    learning_curve_n{N}.png. Runs under 1000 episodes get `curve_window` points.
    """
    episodes = min(len(read_metrics(run / "metrics.csv")["episode"])
                   for runs in runs_by_size.values() for run in runs)
    window = curve_window(episodes)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (n, runs) in enumerate(runs_by_size.items()):
        curves = _curves(runs, lambda m: successful_return_curve(m, window))
        _band(ax, curves, f"{n} agents ({len(runs)} seeds)", f"C{i}", window)
    ax.axhline(700, color="grey", linestyle=":", label="paper: ~700")
    ax.set(xlabel="episode", ylabel="cumulative reward of successful episodes",
           title=f"Fig. 10: learning curves, per {window} episodes (band: +- 1 sd over seeds)")
    ax.legend(fontsize=8)
    return save_figure(fig, out)


def plot_success_rates(runs_by_size: dict[int, list[Path]], out: str | Path) -> Path:
    """Training success per 100 episodes, mean +- sd over seeds (not in the paper)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (n, runs) in enumerate(runs_by_size.items()):
        _band(ax, _curves(runs, lambda m: windowed(m["success"])), f"{n} agents", f"C{i}")
    ax.set(xlabel="episode", ylabel="success rate", ylim=(-0.02, 1.02),
           title="Success rate during training (epsilon-greedy)")
    ax.legend(fontsize=8)
    return save_figure(fig, out)


def plot_agent_distances(runs_by_size: dict[int, list[Path]], out: str | Path) -> Path:
    """Fig. 11: each agent's hierarchical distance per episode, averaged over 100 episodes."""
    sizes = list(runs_by_size)
    fig, axes = plt.subplots(1, len(sizes), figsize=(3.2 * len(sizes), 3.2), sharey=True,
                             squeeze=False)
    for ax, n in zip(axes[0], sizes):
        for agent in range(n):
            curves = _curves(runs_by_size[n], lambda m, a=agent: windowed(m[f"distance_{a}"]))
            x = (np.arange(curves.shape[1]) + 1) * WINDOW
            ax.plot(x, curves.mean(axis=0), label=f"agent {agent}", linewidth=1)
        ax.set(title=f"{n} agents", xlabel="episode")
        ax.legend(fontsize=6)
    axes[0, 0].set_ylabel("hierarchical distance per episode")
    fig.suptitle("Fig. 11: per-agent hierarchical distance (mean over seeds)", fontsize=10)
    return save_figure(fig, out)


def plot_transfer_heatmaps(ours: dict[float, np.ndarray], paper: dict[float, np.ndarray],
                           sizes: list[int], out: str | Path) -> Path:
    """Tables 2-4 as heatmaps, ours beside the paper's; success in percent."""
    noises = sorted(ours)
    fig, axes = plt.subplots(len(noises), 2, figsize=(7, 3.1 * len(noises)), squeeze=False)
    for row, noise in enumerate(noises):
        for col, (name, table) in enumerate((("ours", ours[noise]), ("paper", paper.get(noise)))):
            ax = axes[row, col]
            if table is None:
                ax.axis("off")
                ax.set_title(f"{name}, noise {noise:.0%}: no value")
                continue
            ax.imshow(table, vmin=0, vmax=100, cmap="viridis")
            for i in range(len(sizes)):
                for j in range(len(sizes)):
                    value = table[i, j]
                    text = "-" if np.isnan(value) else f"{value:.1f}"
                    ax.text(j, i, text, ha="center", va="center", fontsize=8,
                            color="white" if np.isnan(value) or value < 60 else "black")
            ax.set(xticks=range(len(sizes)), yticks=range(len(sizes)), xticklabels=sizes,
                   yticklabels=sizes, xlabel="running team size", ylabel="trained team size",
                   title=f"{name}, noise {noise:.0%}")
    return save_figure(fig, out)


def save_figure(fig, out: str | Path) -> Path:
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(out)


def plot_sweep_curves(out_dir: Path, team_sizes: list[int], seeds: list[int]) -> None:
    """`OUT/learning_curve_n{N}.png` of every team size with a finished run, from all its finished seeds."""
    for n in sorted(team_sizes):
        dirs = [run_dir(out_dir, n, s) for s in seeds if (run_dir(out_dir, n, s) / NETWORKS_FILE).exists()]
        if dirs:
            plot_learning_curves({n: dirs}, out_dir / f"learning_curve_n{n}.png")
