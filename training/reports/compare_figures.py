"""`boxpush compare`'s figure: both backends' box paths of the same actions, and their divergence."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.atomic import atomic_path  # noqa: E402
from sim.kernel import box_vertices  # noqa: E402
from sim.scenario import Scenario  # noqa: E402
from training.studies.compare import Replay  # noqa: E402


def plot_comparison(path: Path, scenario: Scenario, panels: list[tuple[str, dict[str, Replay], int]],
         divergences: list[tuple[str, dict]]) -> None:
    """PNG: each panel overlays both backends' box paths of one episode; the last, divergence."""
    colours = {"kinematic": "tab:blue", "pymunk": "tab:orange"}
    styles = {"kinematic": {"lw": 3.0, "alpha": 0.6}, "pymunk": {"lw": 1.2, "ls": "--"}}
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(5.2 * (len(panels) + 1), 4.4))
    for ax, (title, runs, episode) in zip(axes, panels):
        for spot in scenario.obstacles:
            ax.add_patch(plt.Circle((spot.x, spot.y), spot.radius, color="tab:red"))
        ax.axvline(scenario.goal.success_x, color="tab:green", lw=1, ls="--")
        for physics, run in runs.items():
            last = int(run.end_step[episode])
            path_xy = run.poses[: last + 1, episode]
            ax.plot(path_xy[:, 0], path_xy[:, 1], color=colours[physics], label=physics,
                    **styles[physics])
            every = max(1, last // 8)
            for pose in path_xy[::every].tolist() + [path_xy[-1].tolist()]:
                corners = box_vertices(scenario, np.array(pose))
                ax.fill(corners[:, 0], corners[:, 1], fill=False, ec=colours[physics], lw=0.6,
                        alpha=0.6)
        w, h = scenario.arena.width, scenario.arena.height
        for x0, y0, x1, y1 in scenario.arena.walls:
            ax.plot([x0, x1], [y0, y1], color="k", lw=1.5)
        ax.set_xlim(-80, w + 80)
        ax.set_ylim(-80, h + 80)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8, loc="lower right")
    ax = axes[-1]
    for name, div in divergences:
        series = np.array([np.nan if v is None else v for v in div["per_step_position_px"]])
        ax.semilogy(np.maximum(series, 1e-16), label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("mean position divergence [px]")
    ax.set_title("kinematic vs pymunk, same actions", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
