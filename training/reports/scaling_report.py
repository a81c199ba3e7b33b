"""REPORT.md of `boxpush scale`: the recipes' summary beside the goal, wall times, hypotheses,
amendments and figures, from what training.studies.scaling tabulated."""

from __future__ import annotations

import csv
from pathlib import Path

from sim.atomic import write_text
from training.reports.ablate_report import amendment_lines
from training.reports.claims import claims_section
from training.reports.scaling_figures import plot_by_run_size, plot_heatmap
from training.studies.scaling import PARTS, ScalingResults, ScalingStudy, stage_walls


def write_scaling_report(study: ScalingStudy, out: Path, results: ScalingResults) -> Path:
    """REPORT.md: the summary table, the declared recipes, and per recipe and arena a heat map of
    train x run success and a figure of success against run size (figures/)."""
    cells_rows, summaries, verdicts, wall = results.cells, results.summaries, results.verdicts, results.wall_s
    lines = [
        f"# {study.name}: one recipe for every team size",
        "",
        study.description,
        "",
        f"{len(study.seeds)} seeds per recipe and arena (fewer where a recipe declares its own: "
        f"{seed_note(study)}), {study.eval_episodes} test episodes per seed "
        f"and cell, run sizes {study.run_sizes[0]}-{study.run_sizes[-1]}; wall time of this call "
        f"{wall:.0f} s. Success (%) with its 95 % seed-bootstrap interval; the goal: "
        f"{study.goal}.",
        "",
        f"The columns, at {100 * study.goal.get('noise', 0.1):.0f} % noise: **diagonal**, the mean over the "
        "cells whose run size is a train size of the recipe; **down**, over the cells run with fewer "
        "agents than trained; **up**, with more; **worst cell**, the lowest success over run sizes "
        f"{study.run_sizes[0]}-{study.run_sizes[-1]} of the train size whose lowest is highest (the "
        "one team a designer would pick; its interval resamples seeds and takes that minimum and "
        "maximum again in each resample); **held out**, the mean over every held-out layout and run "
        "size; **goal**: met where the worst cell's and the held-out interval's low ends clear the "
        "goal, missed where either high end falls short of it, else unresolved.",
        "",
        "| recipe | arena | diagonal | down | up | worst cell | held out | goal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (recipe, arena), verdict in verdicts.items():
        found = {r["part"]: r for r in summaries if r["recipe"] == recipe and r["arena"] == arena}
        cells = [
            f"{100 * float(found[p]['success']):.1f} [{100 * float(found[p]['ci_low']):.1f}, "
            f"{100 * float(found[p]['ci_high']):.1f}]"
            if p in found
            else "-"
            for p in PARTS
        ]
        lines.append(f"| {recipe} | {arena} | " + " | ".join(cells) + f" | {verdict} |")
    lines += ["", "## Wall time", "",
              "Seconds on this machine, summed over the calls that trained or played (a killed and "
              "resumed stage counts each part); the highest 1-minute load average seen says whether "
              "the stage shared the machine (2 cores here: above 2, it did).", "",
              "| recipe | arena | training | tables | highest load |", "|---|---|---|---|---|"]
    total = 0.0
    for (recipe, arena), wall in stage_walls(study, out, verdicts).items():
        total += wall["train"] + wall["tables"]
        lines.append(f"| {recipe} | {arena} | {wall['train']:.0f} s | {wall['tables']:.0f} s | "
                     f"{wall['load']:.1f} |")
    lines += ["", f"All stages: {total:.0f} s ({total / 3600:.2f} h).",
              "", "## Recipes and their hypotheses", ""]
    for recipe in study.recipes:
        note = (" (not implemented yet: no numbers)" if not recipe.runnable
                else f" (in {', '.join(recipe.arenas)} only)" if recipe.arenas else "")
        lines.append(f"- **{recipe.name}**{note}, trained at {list(recipe.train_sizes)}: {recipe.hypothesis}")
    lines += amendment_lines(study)
    lines += goal_gap_lines(study, summaries, cells_rows, verdicts)
    lines += anchor_lines(out)
    lines += planner_gap_lines(study, out, cells_rows)
    lines += ["", "## Figures", ""]
    for recipe, arena in verdicts:
        rows = [r for r in cells_rows if r["recipe"] == recipe and r["arena"] == arena]
        heat = plot_heatmap(rows, study, out / "figures" / f"heatmap_{arena}_{recipe}.png")
        curve = plot_by_run_size(rows, study, out / "figures" / f"by_size_{arena}_{recipe}.png")
        lines += [
            f"![{recipe} in {arena}](figures/{heat.name}) ![{recipe} in {arena}](figures/{curve.name})",
            "",
        ]
    return write_text(out / "REPORT.md", claims_section(out, "\n".join(lines) + "\n"))


def seed_note(study: ScalingStudy) -> str:
    """Which recipes train other seeds than the study, and how many, with each arena where they
    differ again (arena_seeds); "none"."""
    own = [f"{r.name} {len(r.seeds or study.seeds)}"
           + "".join(f" ({arena} {len(seeds)})" for arena, seeds in r.arena_seeds)
           for r in study.recipes if (r.seeds or r.arena_seeds) and r.runnable]
    return ", ".join(own) or "none"


def planner_gap_lines(study: ScalingStudy, out: Path, cells_rows: list[dict]) -> list[str]:
    """Per arena, the search planner's success at each run size in the training layouts beside
    every recipe's (its train size whose worst cell is best), in points from the planner's."""
    path = out / "anchors"
    rows = [r for f in sorted(path.glob("*/anchors.csv"))
            for r in csv.DictReader(f.read_text().splitlines()) if r["planner"] == "search"]
    noise = float(study.goal.get("noise", 0.1))
    lines = []
    for arena in study.arenas:
        planner = {int(r["run_agents"]): float(r["success"]) for r in rows
                   if r["arena"] == arena.name and r["layout"] == arena.train and float(r["noise"]) == noise}
        if not planner:
            continue
        sizes = [m for m in study.run_sizes if m in planner]
        if not lines:
            lines += ["", "## The learned teams against the search planner", "",
                      f"Success (%) at {100 * noise:.0f} % noise in each arena's training layouts at every "
                      "run size: the search planner's (300 episodes), then each recipe's (its train size "
                      "whose worst cell is best, the mean over its seeds) as points from the planner's.",
                      ""]
        lines += [f"**{arena.name}**", "", "| team | " + " | ".join(map(str, sizes)) + " |",
                  "|---" * (len(sizes) + 1) + "|",
                  "| search planner | " + " | ".join(f"{100 * planner[m]:.0f}" for m in sizes) + " |"]
        for recipe in study.recipes:
            got = [r for r in cells_rows if float(r["noise"]) == noise
                   and (r["recipe"], r["arena"], r["layout"]) == (recipe.name, arena.name, "train")]
            if not got:
                continue
            best = best_train_cells(got)
            lines.append(f"| {recipe.name} | " + " | ".join(
                f"{100 * (best[m] - planner[m]):+.0f}" if m in best else "-" for m in sizes) + " |")
        lines.append("")
    return lines


def best_train_cells(rows: list[dict]) -> dict[int, float]:
    """{run size: success} of the train size whose lowest cell is highest, among scaling.csv
    `rows` of one recipe, arena, layout and noise (the worst cell's train size)."""
    by_train: dict[int, dict[int, float]] = {}
    for r in rows:
        by_train.setdefault(int(r["train_agents"]), {})[int(r["run_agents"])] = float(r["success"])
    return max(by_train.values(), key=lambda cells: min(cells.values()))


def goal_gap_lines(study: ScalingStudy, summaries: list[dict], cells_rows: list[dict],
                   verdicts: dict) -> list[str]:
    """Per recipe and arena, how far each part of the goal is, in points, and where it is lost:
    the run size of the worst cell and the held-out layout of lowest mean success."""
    noise = float(study.goal.get("noise", 0.1))
    every, held = 100 * float(study.goal["every_run_size"]), 100 * float(study.goal["held_out"])
    lines = ["", "## How far each recipe is from the goal", "",
             f"Points short of the goal (the mean's distance to {every:.0f} % and {held:.0f} %; "
             "negative: above it), the run size where the worst cell lies, and the held-out layout "
             "of lowest mean success (over its run sizes and train sizes).", "",
             f"| recipe | arena | worst cell | at | short of {every:.0f} | held out | short of "
             f"{held:.0f} | weakest held-out layout |", "|---|---|---|---|---|---|---|---|"]
    for recipe, arena in verdicts:
        found = {r["part"]: r for r in summaries if (r["recipe"], r["arena"]) == (recipe, arena)}
        if "worst" not in found or "held_out" not in found:
            continue
        worst, held_out = (100 * float(found[p]["success"]) for p in ("worst", "held_out"))
        train = best_train_cells([r for r in cells_rows if float(r["noise"]) == noise and
                                  (r["recipe"], r["arena"], r["layout"]) == (recipe, arena, "train")])
        layouts: dict[str, list[float]] = {}
        for r in cells_rows:
            if (r["recipe"], r["arena"]) == (recipe, arena) and r["layout"] != "train":
                layouts.setdefault(r["layout"], []).append(float(r["success"]))
        weakest = min(layouts, key=lambda name: sum(layouts[name]) / len(layouts[name]))
        weakest_mean = 100 * sum(layouts[weakest]) / len(layouts[weakest])
        lines.append(f"| {recipe} | {arena} | {worst:.1f} | {min(train, key=train.get)} | "
                     f"{every - worst:+.1f} | {held_out:.1f} | {held - held_out:+.1f} | "
                     f"{weakest} ({weakest_mean:.1f}) |")
    return lines


def anchor_lines(out: Path) -> list[str]:
    """The planners' section, from out/anchors/*/anchors.csv (`boxpush anchors`) where present:
    per arena, each layout's success of each planner at every run size, and its worst cell."""
    files = sorted((out / "anchors").glob("*/anchors.csv"))
    if not files:
        return []
    rows = [r for path in files for r in csv.DictReader(path.read_text().splitlines())]
    sizes = sorted({int(r["run_agents"]) for r in rows})
    lines = ["", "## Anchors: the planners", "",
             "The centralized planners of `boxpush anchors` (agents.planners): **field**, the scripted "
             "greedy field team (it reads the nominal obstacle, not a varied layout's); **search**, a "
             "lookahead over every candidate team composition under the action noise, the env's own "
             "step as its model. Success (%) at every run size, at the goal's noise, each cell's "
             "episodes independent (a 95 % Wilson interval; no seeds); **worst**: the lowest cell "
             "with its interval.", ""]
    for arena in dict.fromkeys(r["arena"] for r in rows):
        lines += [f"**{arena}**", "",
                  "| layout | planner | episodes | " + " | ".join(map(str, sizes)) + " | worst |",
                  "|---" * (len(sizes) + 4) + "|"]
        for layout in dict.fromkeys(r["layout"] for r in rows if r["arena"] == arena):
            for planner in dict.fromkeys(r["planner"] for r in rows):
                got = {int(r["run_agents"]): r for r in rows
                       if (r["arena"], r["layout"], r["planner"]) == (arena, layout, planner)}
                if not got:
                    continue
                worst = min(got.values(), key=lambda r: float(r["success"]))
                lines.append(f"| {layout} | {planner} | {next(iter(got.values()))['episodes']} | "
                             + " | ".join(f"{100 * float(got[m]['success']):.0f}" if m in got else "-"
                                          for m in sizes)
                             + f" | {100 * float(worst['success']):.1f} [{100 * float(worst['ci_low']):.1f}, "
                             f"{100 * float(worst['ci_high']):.1f}] |")
        lines.append("")
    return lines
