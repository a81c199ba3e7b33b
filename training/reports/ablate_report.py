"""DIR/REPORT.md of `boxpush ablate`: every variant's row beside the paper's, its difference from
the baseline, the train x eval interaction table, one heatmap figure per variant, and DIR/notes.md
(the analysis a person writes after reading the numbers) when present."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from sim.atomic import write_text
from training.reports.claims import claims_section
from training.reports.figures import plot_sweep_curves, plot_transfer_heatmaps
from training.studies.ablate import ALPHA, PRIMARY_NOISE, PRIMARY_PART, AblationResults, Plan
from training.studies.transfer import load_paper_results, paper_table, triangle_means
from training.timings import machine


def paper_triangles(noise: float, sizes: list[int]) -> tuple[float, float, float] | None:
    """(diagonal, down, up) of the paper's table at `noise` over the cells of `sizes`, as
    fractions, or None (no table at that noise)."""
    table = _paper_matrix(noise, sizes)
    if table is None:
        return None
    down, diagonal, up = triangle_means(table / 100)
    return diagonal, down, up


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


def _points(value: str) -> str:
    return f"{100 * float(value):+.1f}"


def _interval(row: dict | None, signed: bool = False, survivors: set | None = None) -> str:
    """A summary or difference row as "value [low, high]" in points ("" for none). A difference
    whose interval excludes 0 is in bold where it survives the multiple-comparison correction
    (`survivors`: its (variant, noise, part)), else marked with a dagger."""
    if row is None:
        return ""
    value = row.get("difference", row.get("success"))
    if value in ("", "nan") or row["ci_low"] in ("", "nan"):
        return ""
    fmt = _points if signed else _pct
    text = f"{fmt(value)} [{fmt(row['ci_low'])}, {fmt(row['ci_high'])}]"
    if row.get("verdict") != "finding":
        return text
    return f"**{text}**" if (row["variant"], float(row["noise"]), row["part"]) in survivors else f"{text} †"


def comparison_lines(comparisons: list[dict]) -> list[str]:
    """The REPORT section that says how many differences survive the correction, and which."""
    lines = ["", "## Many comparisons, corrected", "",
             f"A difference is a finding only after correction for the number made "
             f"(`multiple_comparisons.csv`). Each difference's two-sided p-value is read from its "
             f"paired bootstrap resamples (twice the smaller share at or beyond 0, with +1: "
             f"`training.stats.bootstrap_p_value`). The **declared** family is each variant declared "
             f"before results, its {PRIMARY_PART} at {100 * PRIMARY_NOISE:.0f} % noise minus its reference's "
             f"(the question the study was declared for), corrected by **Holm** (family-wise error "
             f"at {ALPHA}); every other difference (other parts and noise levels, variants added "
             f"after results) is **exploratory**, corrected by **Benjamini-Hochberg** (false-discovery "
             f"rate at {ALPHA}). In the tables above, bold: survives; †: its interval excludes 0 "
             f"but it does not survive.", "",
             "| family | method | differences | p < 0.05, uncorrected | survive the correction |",
             "|---|---|---|---|---|"]
    for family in ("declared", "exploratory"):
        rows = [r for r in comparisons if r["family"] == family]
        if not rows:
            continue
        raw = sum(float(r["p_value"]) < ALPHA for r in rows)
        lines.append(f"| {family} | {rows[0]['method']} | {len(rows)} | {raw} | "
                     f"{sum(r['survives'] == 'true' for r in rows)} |")
    declared = [r for r in comparisons if r["family"] == "declared"]
    kept = [r for r in comparisons if r["family"] == "exploratory" and r["survives"] == "true"
            and float(r["noise"]) == PRIMARY_NOISE]
    for title, rows in ((f"The declared family ({PRIMARY_PART} at {100 * PRIMARY_NOISE:.0f} %, points):", declared),
                        (f"The exploratory differences at {100 * PRIMARY_NOISE:.0f} % noise that survive (the other "
                         "noise levels' are in the csv):", kept)):
        if rows:
            lines += ["", title, "", "| variant | reference | part | difference | p | adjusted p | survives |",
                      "|---|---|---|---|---|---|---|"]
            lines += [f"| {r['variant']} | {r['reference']} | {r['part']} | {_points(r['difference'])} | "
                      f"{r['p_value']} | {r['adjusted_p']} | {'**yes**' if r['survives'] == 'true' else 'no'} |"
                      for r in rows]
    return lines


def amendment_lines(study) -> list[str]:
    """The REPORT section listing the study file's amendments (what changed after it was declared)."""
    lines = ["", "## Amendments to the declaration", ""]
    if not study.amendments:
        return lines + ["None: every line of the study file stands as it was declared, before any result."]
    seen = sum(a.results_seen for a in study.amendments)
    lines += [f"{len(study.amendments)} amendment(s) to the study file after it was declared, "
              f"{seen} of them after results had been seen (the study file's `amendments`):", "",
              "| commit | date | what changed | why | results seen |", "|---|---|---|---|---|"]
    lines += [f"| {a.commit} | {a.date} | {a.change} | {a.why} | {'yes' if a.results_seen else 'no'} |"
              for a in study.amendments]
    return lines


def report_study(plan: Plan, tabulated: AblationResults) -> Path:
    """The study's figures and REPORT.md: each train variant trained here gets its sweep's learning
    curves (runs/<variant>/learning_curve_n{N}.png), then the REPORT."""
    for variant in plan.study.variants:
        if variant.kind == "train" and plan.selected(variant) and variant.name not in plan.networks:
            plot_sweep_curves(plan.runs_dir(variant.name), list(plan.study.team_sizes), list(plan.seeds))
    return write_ablation_report(plan, tabulated)


def write_ablation_report(plan: Plan, tabulated: AblationResults) -> Path:
    study, out = plan.study, plan.out
    results, interactions, intervals = tabulated.variants, tabulated.interactions, tabulated.intervals
    differences, comparisons = tabulated.differences, tabulated.comparisons
    sizes = list(study.team_sizes)
    rows = [row for _, row in results.values()]
    lines = [f"# Ablation study: {study.name or 'unnamed'}", "", study.description.strip(), "",
             f"Seeds {list(plan.seeds)} per train variant, {plan.episodes} training episodes per run "
             f"unless the row says otherwise, {study.eval_episodes} evaluation episodes per seed and "
             f"cell, team sizes {sizes}. Written {time.strftime('%Y-%m-%d %H:%M')} on {machine()}. "
             "Success in percent; down = mean over cells trained > running (scaling down), "
             "up = trained < running; down - up >= 30 points would be the paper's lower triangle. "
             "Brackets: 95 % seed-bootstrap intervals (each trained size's seeds resampled, every "
             "cell recomputed); a difference from a variant's reference is paired over seeds and "
             "in bold, a finding, only where its interval excludes 0 and it survives the "
             "multiple-comparison correction (see below); the rest are unresolved. "
             "greedy_seeds: runs (team size x seed) whose same-size team at noise 0 succeeds; train "
             "success, success return and final epsilon: the mean over a variant's runs of the last 200 "
             "training episodes' success, of the return of the successful ones among them and of the "
             "exploration rate at the end of training; episodes: training episodes per run.", ""]
    networks = {name: path for name, path in plan.networks.items()}
    if networks:
        lines += ["Networks reused, not trained here: "
                  + ", ".join(f"`{n}` from `{p}`" for n, p in networks.items()) + ".", ""]
    summary = {(r["variant"], float(r["noise"]), r["part"]): r for r in intervals}
    diffs = {(r["variant"], float(r["noise"]), r["part"]): r for r in differences}
    references = {r["variant"]: r["reference"] for r in differences}
    survivors = {(r["variant"], float(r["noise"]), r["part"]) for r in comparisons if r["survives"] == "true"}
    lines += ["## The table (noise 10 %)", "",
              "| variant | kind | based on | diag_10 | down_10 | up_10 | down - up | down - up minus the "
              "reference's | greedy_seeds | train success | success return | final epsilon | episodes |",
              "|---" * 13 + "|"]
    paper10 = paper_triangles(0.1, sizes)
    lines.append(f"| **paper** | | | {100 * paper10[0]:.1f} | {100 * paper10[1]:.1f} | "
                 f"{100 * paper10[2]:.1f} | {100 * (paper10[1] - paper10[2]):+.1f} | | | | ~700 | | 5000 |")
    for row in rows:
        if row["status"] != "declared" or row["diag_10"] == "":
            note = "not implemented" if row["status"] == "not_implemented" else "not run"
            lines.append(f"| {row['variant']} | {row['kind']} | {row['based_on']} | {note} |"
                         + " |" * 9)
            continue
        mark = " (added after results)" if row["added_after_results"] == "true" else ""
        name = row["variant"]
        gap = _interval(summary.get((name, 0.1, "down - up")), signed=True) or _gap(row, "10")
        versus = _interval(diffs.get((name, 0.1, "down - up")), signed=True, survivors=survivors)
        versus = f"{versus} ({references[name]})" if versus else ""
        lines.append(f"| {name}{mark} | {row['kind']} | {row['based_on']} | "
                     f"{_interval(summary.get((name, 0.1, 'diagonal'))) or _pct(row['diag_10'])} | "
                     f"{_interval(summary.get((name, 0.1, 'down'))) or _pct(row['down_10'])} | "
                     f"{_interval(summary.get((name, 0.1, 'up'))) or _pct(row['up_10'])} | {gap} | "
                     f"{versus} | "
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
    if differences:
        noises = [n for n in study.noises if any(float(r["noise"]) == n for r in differences)]
        lines += ["", "## Difference from the reference (points, 95 % paired seed-bootstrap interval)", "",
                  "Each variant minus its reference (the baseline, or the train variant an eval variant "
                  "runs); bold: a finding (the interval excludes 0 and the difference survives the "
                  "correction below); †: the interval excludes 0, the correction does not keep it; the "
                  "rest unresolved.", "",
                  "| variant | reference | " + " | ".join(f"{p} {round(100 * n)}" for n in noises
                                                        for p in ("diag", "down - up")) + " |",
                  "|---" * (2 + 2 * len(noises)) + "|"]
        for name, reference in references.items():
            lines.append(f"| {name} | {reference} | " + " | ".join(
                _interval(diffs.get((name, n, part)), signed=True, survivors=survivors)
                for n in noises for part in ("diagonal", "down - up")) + " |")
        lines += comparison_lines(comparisons)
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
    lines += amendment_lines(study)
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
    return write_text(out / "REPORT.md", claims_section(out, "\n".join(lines) + "\n"))


def _paper_matrix(noise: float, sizes: list[int]) -> np.ndarray | None:
    table = paper_table(load_paper_results(), noise)
    if table is None:
        return None
    return np.array([[table.get((n, m), np.nan) for m in sizes] for n in sizes])
