"""DIR/REPORT.md of `boxpush ablate`: every variant's row beside the paper's, its difference from
the baseline, the train x eval interaction table, one heatmap figure per variant, and DIR/notes.md
(the analysis a person writes after reading the numbers) when present."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from sim.atomic import write_text
from training.timings import machine
from training.transfer import load_paper_results, paper_table

BASELINE = "baseline"  # the variant the differences are taken from, when the study has it


def paper_triangles(noise: float, sizes: list[int]) -> tuple[float, float, float] | None:
    """(diagonal, down, up) of the paper's table at `noise` over the cells of `sizes`, as
    fractions, or None (no table at that noise)."""
    table = paper_table(load_paper_results(), noise)
    if table is None:
        return None
    parts = {"diag": [], "down": [], "up": []}
    for (n, m), value in table.items():
        if n not in sizes or m not in sizes:
            continue
        parts["diag" if n == m else "down" if n > m else "up"].append(value / 100)
    return tuple(float(np.mean(parts[k])) for k in ("diag", "down", "up"))


def _pct(text: str) -> str:
    return "" if text == "" else f"{100 * float(text):.1f}"


def _gap(row: dict, key: str) -> str:
    """down - up in points at noise `key` (the lower triangle's size), blank if not measured."""
    if row[f"down_{key}"] == "" or row[f"up_{key}"] == "":
        return ""
    return f"{100 * (float(row[f'down_{key}']) - float(row[f'up_{key}'])):+.1f}"


def _matrix(cells: list, noise: float, sizes: list[int]) -> np.ndarray:
    table = np.full((len(sizes), len(sizes)), np.nan)
    for c in cells:
        if math.isclose(c.noise, noise):
            table[sizes.index(c.train_agents), sizes.index(c.run_agents)] = 100 * c.success
    return table


def write_ablation_report(plan, results: dict, interactions: list[dict]) -> Path:
    from training.figures import plot_transfer_heatmaps

    study, out = plan.study, plan.out
    sizes = list(study.team_sizes)
    rows = [row for _, row in results.values()]
    lines = [f"# Ablation study: {study.name or 'unnamed'}", "", study.description.strip(), "",
             f"Seeds {list(plan.seeds)} per train variant, {plan.episodes} training episodes per run "
             f"unless the row says otherwise, {study.eval_episodes} evaluation episodes per seed and "
             f"cell, team sizes {sizes}. Written {time.strftime('%Y-%m-%d %H:%M')} on {machine()}. "
             "Success in percent; down = mean over cells trained > running (scaling down), "
             "up = trained < running; down - up >= 30 points would be the paper's lower triangle. "
             "greedy_seeds: runs (team size x seed) whose same-size team at noise 0 succeeds.", ""]
    networks = {name: path for name, path in plan.networks.items()}
    if networks:
        lines += ["Networks reused, not trained here: "
                  + ", ".join(f"`{n}` from `{p}`" for n, p in networks.items()) + ".", ""]
    lines += ["## The table (noise 10 %)", "",
              "| variant | kind | based on | diag_10 | down_10 | up_10 | down - up | greedy_seeds | "
              "train success | success return | final epsilon | episodes |", "|---" * 12 + "|"]
    paper10 = paper_triangles(0.1, sizes)
    lines.append(f"| **paper** | | | {100 * paper10[0]:.1f} | {100 * paper10[1]:.1f} | "
                 f"{100 * paper10[2]:.1f} | {100 * (paper10[1] - paper10[2]):+.1f} | | | ~700 | | 5000 |")
    for row in rows:
        if row["status"] != "declared" or row["diag_10"] == "":
            note = "not implemented" if row["status"] == "not_implemented" else "not run"
            lines.append(f"| {row['variant']} | {row['kind']} | {row['based_on']} | {note} |"
                         + " |" * 8)
            continue
        mark = " (added after results)" if row["added_after_results"] == "true" else ""
        lines.append(f"| {row['variant']}{mark} | {row['kind']} | {row['based_on']} | "
                     f"{_pct(row['diag_10'])} | "
                     f"{_pct(row['down_10'])} | {_pct(row['up_10'])} | {_gap(row, '10')} | "
                     f"{row['greedy_seeds']} | {_pct(row['train_success'])} | {row['success_return']} | "
                     f"{row['final_epsilon']} | {row['episodes']} |")
    lines += ["", "## Every noise level", "",
              "| variant | " + " | ".join(f"{p} {round(100 * n)}" for n in study.noises
                                        for p in ("diag", "down", "up")) + " |",
              "|---" * (1 + 3 * len(study.noises)) + "|"]
    paper = {n: paper_triangles(n, sizes) for n in study.noises}
    lines.append("| **paper** | " + " | ".join(
        "" if paper[n] is None else f"{100 * paper[n][i]:.1f}"
        for n in study.noises for i in range(3)) + " |")
    for row in rows:
        if row["diag_10"] == "" and row["diag_0"] == "":
            continue
        lines.append(f"| {row['variant']} | " + " | ".join(
            _pct(row.get(f"{p}_{round(100 * n)}", "")) for n in study.noises
            for p in ("diag", "down", "up")) + " |")
    base = next((row for row in rows if row["variant"] == BASELINE and row["diag_10"] != ""), None)
    if base is not None:
        lines += ["", "## Difference from the baseline (points)", "",
                  "| variant | " + " | ".join(f"{p} {round(100 * n)}" for n in study.noises
                                            for p in ("diag", "down", "up")) + " |",
                  "|---" * (1 + 3 * len(study.noises)) + "|"]
        for row in rows:
            if row["variant"] == BASELINE or row["diag_10"] == "":
                continue
            entries = []
            for n in study.noises:
                for p in ("diag", "down", "up"):
                    key = f"{p}_{round(100 * n)}"
                    ok = row.get(key, "") != "" and base.get(key, "") != ""
                    entries.append(f"{100 * (float(row[key]) - float(base[key])):+.1f}" if ok else "")
            lines.append(f"| {row['variant']} | " + " | ".join(entries) + " |")
    if interactions:
        evals = list(dict.fromkeys(r["eval_variant"] for r in interactions))
        noise = interactions[0]["noise"]
        lines += ["", f"## Readings interact: train variant x eval variant (noise {noise:.0%}, "
                  "diag / down / up, greedy_seeds)", "",
                  "| train \\ eval | " + " | ".join(evals) + " |", "|---" * (len(evals) + 1) + "|"]
        for train in dict.fromkeys(r["train_variant"] for r in interactions):
            got = {r["eval_variant"]: r for r in interactions if r["train_variant"] == train}
            lines.append(f"| {train} | " + " | ".join(
                f"{_pct(got[e]['diag'])} / {_pct(got[e]['down'])} / {_pct(got[e]['up'])}, "
                f"{got[e]['greedy_seeds']}" if e in got else "" for e in evals) + " |")
    lines += ["", "## Variants and their hypotheses", ""]
    for variant in study.variants:
        what = (f"settings {variant.settings}" if variant.kind == "train"
                else f"eval {variant.eval} on `{variant.based_on}`'s networks")
        ran = "ran" if results[variant.name][0] is not None else (
            "**not implemented**" if variant.status == "not_implemented" else "**not run**")
        after = ", added after results were seen" if variant.added_after_results else ""
        lines.append(f"- `{variant.name}` ({variant.kind}, {ran}{after}): {variant.hypothesis} "
                     f"[{what}]")
    lines += ["", "## Heatmaps", ""]
    paper_tables = {n: _paper_matrix(n, sizes) for n in study.noises}
    for name, (cells, _) in results.items():
        if cells is None:
            continue
        path = out / "figures" / f"transfer_{name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        plot_transfer_heatmaps({n: _matrix(cells, n, sizes) for n in study.noises},
                               {n: t for n, t in paper_tables.items() if t is not None}, sizes, path)
        lines += [f"**{name}**", "", f"![{name}](figures/{path.name})", ""]
    notes = out / "notes.md"
    lines += ["## Analysis", "", notes.read_text().strip() if notes.exists() else
              "_No analysis yet: DIR/notes.md is written by a person after reading the numbers._", ""]
    return write_text(out / "REPORT.md", "\n".join(lines) + "\n")


def _paper_matrix(noise: float, sizes: list[int]) -> np.ndarray | None:
    table = paper_table(load_paper_results(), noise)
    if table is None:
        return None
    return np.array([[table.get((n, m), np.nan) for m in sizes] for n in sizes])
