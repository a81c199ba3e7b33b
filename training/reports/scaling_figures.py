"""The scaling study's figures (training.studies.scaling): a heat map of train x run success and success
against run size, per recipe and arena, at each noise level of the training layout."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from training.reports.figures import save_figure  # noqa: E402


def _grid(rows: list[dict], noise: float) -> tuple[list[int], list[int], dict]:
    chosen = [r for r in rows if r["layout"] == "train" and r["noise"] == noise]
    trains = sorted({r["train_agents"] for r in chosen})
    runs = sorted({r["run_agents"] for r in chosen})
    return trains, runs, {(r["train_agents"], r["run_agents"]): 100 * float(r["success"]) for r in chosen}


def plot_heatmap(rows: list[dict], study, out: Path) -> Path:
    """Train x run success (%) of one recipe in one arena, one panel per noise level."""
    fig, axes = plt.subplots(1, len(study.noises), figsize=(3.6 * len(study.noises), 2.8), squeeze=False)
    for ax, noise in zip(axes[0], study.noises):
        trains, runs, value = _grid(rows, noise)
        table = [[value.get((n, m), float("nan")) for m in runs] for n in trains]
        ax.imshow(table, vmin=0, vmax=100, cmap="viridis", aspect="auto")
        for i in range(len(trains)):
            for j in range(len(runs)):
                ax.text(j, i, f"{table[i][j]:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if table[i][j] < 60 else "black")
        ax.set(xticks=range(len(runs)), xticklabels=runs, yticks=range(len(trains)), yticklabels=trains,
               xlabel="running team size", ylabel="trained team size", title=f"noise {noise:.0%}")
    return save_figure(fig, out)


def plot_by_run_size(rows: list[dict], study, out: Path) -> Path:
    """Success (%) against run size, one line per train size, with its interval, at the goal's noise."""
    noise = float(study.goal.get("noise", 0.1))
    chosen = [r for r in rows if r["layout"] == "train" and r["noise"] == noise]
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for n in sorted({r["train_agents"] for r in chosen}):
        line = sorted((r for r in chosen if r["train_agents"] == n), key=lambda r: r["run_agents"])
        sizes = [r["run_agents"] for r in line]
        ax.plot(sizes, [100 * float(r["success"]) for r in line], marker="o", label=f"trained {n}")
        ax.fill_between(sizes, [100 * float(r["ci_low"]) for r in line],
                        [100 * float(r["ci_high"]) for r in line], alpha=0.15)
    goal = 100 * float(study.goal.get("every_run_size", 0.9))
    ax.axhline(goal, color="grey", linestyle="--", linewidth=1, label=f"goal {goal:.0f} %")
    ax.set(xlabel="running team size", ylabel="success (%)", ylim=(0, 100), title=f"noise {noise:.0%}")
    ax.legend(fontsize=7)
    return save_figure(fig, out)
