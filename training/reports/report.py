"""`boxpush report DIR`: DIR/REPORT.md, our numbers beside the paper's.

DIR is a sweep directory (`n{N}_s{seed}/` runs) that also holds
`transfer.csv` from `boxpush evaluate DIR --out DIR`, and optionally
`cross_*/transfer.csv`: the same networks run on the other dynamics
(`boxpush evaluate DIR --physics pymunk --out DIR/cross_pymunk`). The report
draws every figure into DIR/figures/, renders a greedy episode of seed 0
per team size and a failure gallery, and writes the tables with the
paper's value and our difference cell by cell. `notes.md` in DIR, if
present, is included as the analysis section: where the numbers differ
from the paper, the likely causes are a person's reading, not a script's.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from render.animation import recording_frames, write_animation, write_image
from render.gallery import gallery_image
from render.trace import trace_image
from sim.atomic import write_text
from training.config import PHYSICS
from training.reports.claims import claims_section
from training.reports.figures import (
    plot_agent_distances,
    plot_learning_curves,
    plot_success_rates,
    plot_transfer_heatmaps,
)
from training.rundir import discover_runs, read_run_config, read_train_config
from training.stats import (
    WINDOW,
    episodes_to_convergence,
    read_metrics,
    successful_return_curve,
)
from training.studies.recordings import record_run
from training.studies.transfer import load_paper_results, paper_table, read_transfer, triangle_means
from training.timings import machine, read_timings

LAST = 200  # episodes at the end of training summarised per run


def matrix(rows: list[dict], noise: float, sizes: list[int], physics: str | None = None) -> np.ndarray:
    """(trained, running) success in percent at `noise`; NaN where not evaluated."""
    table = np.full((len(sizes), len(sizes)), np.nan)
    for row in rows:
        if row["noise"] == noise and (physics is None or row["physics"] == physics):
            if row["train_agents"] in sizes and row["run_agents"] in sizes:
                table[sizes.index(row["train_agents"]), sizes.index(row["run_agents"])] = (
                    100 * row["success"])
    return table


def training_summary(runs_by_size: dict[int, list[Path]], paper: dict) -> list[str]:
    """The training table: success and return at the end, convergence against the paper's."""
    lines = [f"| team size | seeds | episodes | success, last {LAST} (mean +- sd over seeds) | "
             f"return of successful episodes, last {LAST} | episodes to convergence | paper |",
             "|---|---|---|---|---|---|---|"]
    for n, runs in runs_by_size.items():
        metrics = [read_metrics(run / "metrics.csv") for run in runs]
        success = np.array([m["success"][-LAST:].mean() for m in metrics])
        won = np.concatenate([m["return"][-LAST:][m["success"][-LAST:] > 0] for m in metrics])
        curves = [successful_return_curve(m) for m in metrics]
        length = min(len(c) for c in curves)
        with np.errstate(invalid="ignore"):
            mean_curve = np.nanmean(np.array([c[:length] for c in curves]), axis=0) if length else []
        converged = episodes_to_convergence(np.asarray(mean_curve)) if length else None
        paper_conv = paper["episodes_to_convergence"].get(str(n), "-")
        returns = f"{won.mean():.0f} (paper ~700)" if won.size else "no success"
        settled = "not settled" if converged is None else str(converged)
        lines.append(f"| {n} | {len(runs)} | {len(metrics[0]['episode'])} | "
                     f"{100 * success.mean():.1f} % +- {100 * success.std():.1f} | {returns} | "
                     f"{settled} | {paper_conv} |")
    return lines


def transfer_section(rows: list[dict], sizes: list[int], paper: dict, physics: str) -> list[str]:
    """One table per noise level: ours, the paper's, and the difference, cell by cell."""
    lines = []
    for noise in sorted({r["noise"] for r in rows}):
        ours = matrix(rows, noise, sizes, physics)
        ref = paper_table(paper, noise)
        header = "| trained \\ running | " + " | ".join(map(str, sizes)) + " |"
        lines += [f"### Noise {noise:.0%}" + ("" if ref else " (not in the paper)"), "",
                  "Success in %: ours [paper] (ours - paper); 95 % bootstrap interval over seeds in the "
                  "CSV." if ref else "Success in %.", "", header, "|---" * (len(sizes) + 1) + "|"]
        for i, n in enumerate(sizes):
            cells = []
            for j, m in enumerate(sizes):
                value = ours[i, j]
                if np.isnan(value):
                    cells.append("-")
                elif ref and (n, m) in ref:
                    cells.append(f"{value:.1f} [{ref[(n, m)]:.1f}] ({value - ref[(n, m)]:+.1f})")
                else:
                    cells.append(f"{value:.1f}")
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def lower_triangle_section(rows: list[dict], sizes: list[int], paper: dict, physics: str) -> list[str]:
    """Does 'networks scale down but not up' reproduce? Triangle means, ours and the paper's."""
    lines = ["| noise | scaling down (trained > running): ours [paper] | same size | "
             "scaling up (trained < running) | reproduces? |", "|---|---|---|---|---|"]
    for noise in sorted({r["noise"] for r in rows}):
        down, same, up = triangle_means(matrix(rows, noise, sizes, physics))
        ref = paper_table(paper, noise)
        if ref:
            p = np.array([[ref.get((n, m), np.nan) for m in sizes] for n in sizes])
            p_down, p_same, p_up = triangle_means(p)
            ref_text = [f" [{p_down:.1f}]", f" [{p_same:.1f}]", f" [{p_up:.1f}]"]
        else:
            ref_text = ["", "", ""]
        # The paper's finding: teams trained larger work smaller, not the other way round.
        holds = down - up >= 30.0
        lines.append(f"| {noise:.0%} | {down:.1f}{ref_text[0]} | {same:.1f}{ref_text[1]} | "
                     f"{up:.1f}{ref_text[2]} | {'yes' if holds else 'no'} "
                     f"(down - up = {down - up:+.1f} points) |")
    return lines


def cross_section(directory: Path, sizes: list[int], own: list[dict]) -> list[str]:
    """Networks trained on this dynamics, run on the other: the diagonal and the triangles."""
    lines = []
    for cross_dir in sorted(directory.glob("cross_*")):
        rows = read_transfer(cross_dir / "transfer.csv")
        if not rows:
            continue
        physics = rows[0]["physics"]
        # The scenario an evaluate --scenario ran in, as its timings.json records it (before
        # scenarios: the momentum an evaluate --momentum ran with).
        ran = [t for t in read_timings(cross_dir) if t.get("command") == "evaluate"]
        for key in ("scenario", "momentum"):
            if ran and ran[-1].get(key) is not None:
                physics = f"{physics}, {key} {ran[-1][key]}"
                break
        lines += [f"Run on **{physics}** (`{cross_dir.name}/transfer.csv`), diagonal (same team size) "
                  "success in %, beside the same networks on their own dynamics:", "",
                  "| noise | " + " | ".join(f"{n} agents" for n in sizes) + " | scaling down | scaling up |",
                  "|---" * (len(sizes) + 3) + "|"]
        for noise in sorted({r["noise"] for r in rows}):
            theirs = matrix(rows, noise, sizes)
            home = matrix(own, noise, sizes)
            diag = " | ".join(f"{theirs[i, i]:.1f} (own {home[i, i]:.1f})" for i in range(len(sizes)))
            down, _, up = triangle_means(theirs)
            lines.append(f"| {noise:.0%} | {diag} | {down:.1f} | {up:.1f} |")
        lines.append("")
    return lines or ["No cross-dynamics evaluation in this directory (`cross_*/transfer.csv`).", ""]


def render_section(directory: Path, out: Path, runs_by_size: dict[int, list[Path]]) -> list[str]:
    """A greedy episode of seed 0 per team size (GIF + trace) and a failure gallery: what
    `boxpush render RUN --out GIF --trace PNG --scale 0.5` and `boxpush render RUN --failures
    PNG --noise 0.3 --episodes 200` write, by the library calls of that command (no CLI here)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

    lines = []
    media = out / "figures"
    for n, runs in runs_by_size.items():
        run = runs[0]
        if not (run / "networks.pt").exists():
            continue
        gif, trace = media / f"episode_n{n}.gif", media / f"trace_n{n}.png"
        recording = record_run(run)[0]
        write_animation(gif, recording_frames(recording, 0.5), 20.0)
        write_image(trace, trace_image(recording, 5, 0.5))
        lines += [f"**{n} agents** (`{run.name}`, greedy): ![episode {n}](figures/{gif.name}) "
                  f"![trace {n}](figures/{trace.name})", ""]
    largest = max(runs_by_size)
    run = runs_by_size[largest][0]
    if (run / "networks.pt").exists():
        gallery = media / "failures.png"
        recordings = record_run(run, episodes=200, noise=0.3)
        write_image(gallery, gallery_image(recordings, scale=0.5, every=5))
        lines += [f"Failure gallery (Fig. 8): 200 episodes of `{run.name}` with 30 % random actions, "
                  "one trace per failure class (rules in docs/rendering.md):", "",
                  "![failures](figures/failures.png)", ""]
    return lines


def write_report(directory: str | Path, out: str | Path | None = None, media: bool = True) -> Path:
    """Write OUT/REPORT.md (OUT defaults to DIR) and its figures; returns the report's path."""
    directory = Path(directory)
    out = Path(out) if out is not None else directory
    runs_by_size = discover_runs(directory)
    if not runs_by_size:
        raise ValueError(f"dir: no runs (n{{N}}_s{{seed}}/metrics.csv) in {directory}")
    paper = load_paper_results()
    rows = read_transfer(directory / "transfer.csv")
    # The dynamics the runs were trained on, from the first run's resolved config.
    first_run = next(iter(runs_by_size.values()))[0]
    settings = read_run_config(first_run / "config.json")["config"]
    if not isinstance(settings, dict) or settings.get("physics") not in PHYSICS:
        raise ValueError(f"{first_run / 'config.json'}: field 'config.physics' is missing or not one of "
                         f"{PHYSICS}")
    physics = settings["physics"]
    sizes = sorted(set(runs_by_size) | {r["run_agents"] for r in rows})
    figures = out / "figures"
    plot_learning_curves(runs_by_size, figures / "fig10_learning_curves.png")
    plot_agent_distances(runs_by_size, figures / "fig11_agent_distances.png")
    plot_success_rates(runs_by_size, figures / "training_success.png")

    timings = read_timings(directory)
    # The scenario is named where the runs had another than the paper's (docs/scenarios.md).
    world = read_train_config(first_run / "config.json").scenario
    name = read_run_config(first_run / "config.json").get("scenario_name", world.name)
    title = physics if name == "paper" else f"{physics}, scenario {name}"
    lines = [f"# boxpush results: {title}", "",
             f"Written by `boxpush report` on {time.strftime('%Y-%m-%d')} from `{directory}`. "
             f"Machine: {machine()}.", ""]
    for entry in timings:
        lines.append(f"- `{entry['command']}`: {entry['wall_s']:.0f} s wall "
                     f"({entry.get('machine', '?')}; {entry.get('finished', '')})")
    lines += ["", "## Training (Figs. 10-11)", "",
              f"Windows of {WINDOW} episodes; bands are +- 1 sd over seeds. Episodes to convergence: "
              "the end of the first window from which the seed-mean return of successful episodes "
              "stays within 5 % of its final level (the mean of the last 5 windows).", ""]
    lines += training_summary(runs_by_size, paper)
    lines += ["", "![Fig. 10](figures/fig10_learning_curves.png)", "",
              "![training success](figures/training_success.png)", "",
              "![Fig. 11](figures/fig11_agent_distances.png)", ""]
    if rows:
        noises = sorted({r["noise"] for r in rows})
        ours = {p: matrix(rows, p, sizes, physics) for p in noises}
        ref = {p: np.array([[t[(n, m)] if (n, m) in t else np.nan for m in sizes] for n in sizes])
               for p in noises if (t := paper_table(paper, p))}
        plot_transfer_heatmaps(ours, ref, sizes, figures / "transfer_heatmaps.png")
        episodes, networks = rows[0]["episodes"], max(r["networks"] for r in rows)
        lines += ["## Transfer to other team sizes (Tables 2-4)", "",
                  f"{episodes} episodes per trained network set, {networks} sets (seeds) per trained "
                  "size; each agent acts at random with probability `noise`. Teams of M from N "
                  "networks as `agents/teams.py` says.", "",
                  "![transfer heatmaps](figures/transfer_heatmaps.png)", ""]
        lines += transfer_section(rows, sizes, paper, physics)
        lines += ["### Does the lower-triangle finding reproduce?", "",
                  "The paper finds that networks trained with more agents work in smaller teams, "
                  "not in larger ones. Mean success in % over the cells of each triangle; we call "
                  "it reproduced when scaling down beats scaling up by at least 30 points.", ""]
        lines += lower_triangle_section(rows, sizes, paper, physics) + [""]
        lines += ["## Across dynamics", ""] + cross_section(directory, sizes, rows)
    else:
        lines += ["No `transfer.csv` here: run `boxpush evaluate DIR --out DIR`.", ""]
    if media:
        lines += ["## Motion traces and failures (Figs. 8-9)", ""]
        lines += render_section(directory, out, runs_by_size)
    notes = directory / "notes.md"
    if notes.exists():
        lines += ["## Analysis", "", notes.read_text().strip(), ""]
    return write_text(out / "REPORT.md", claims_section(directory, "\n".join(lines) + "\n"))
