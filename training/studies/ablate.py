"""`boxpush ablate STUDY --out DIR`: a declared study of the readings that could explain the
differences from the paper's Tables 2-4.

A study file (TOML) declares variants, each with a name, a
one-line hypothesis and a kind:
- `train`: `settings` override TrainConfig / DQNConfig fields (any flag of
  `boxpush train`); the variant trains as a sweep (team sizes x seeds,
  finished runs skipped, exact resume, Ray when asked), and its transfer
  tables are played in the env it was trained in, with its own `eval`
  options if it gives some (the authors' protocol for the authors' reading);
- `eval`: `eval` overrides `training.studies.transfer.EvalOptions` (how a team is
  assembled and perturbed), laid over its train variant's; the variant
  reuses the networks of the train variant it names in `based_on`.
A variant with `status = "not_implemented"` is declared with its
hypothesis and gets a row without numbers. `added_after_results = true`
marks a variant declared after results were seen.

DIR holds:
- `runs/<variant>/n{N}_s{seed}/`: each train variant's runs (or the sweep
  directory `--networks VARIANT=PATH` names, whose runs must have the
  variant's settings);
- `tables/<train variant>/<eval variant or "default">/`: transfer.csv,
  transfer.md and meta.json (what they were played with); an existing
  table whose meta.json matches is reused, so a killed study resumes;
  `tables/<train variant>/training.json`: its training summary, read back
  where the networks come without their metrics (assets/pretrained/);
- `ablations.csv`: one row per variant (ABLATION_COLUMNS);
- `intervals.csv`: per variant and noise level, the diagonal, down, up and down - up with
  their 95 % seed-bootstrap intervals (INTERVAL_COLUMNS, `training.studies.transfer.summarise`);
- `differences.csv`: each variant's diagonal, down, up and down - up minus its reference's (the
  baseline, or an eval variant's train variant), with a paired seed-bootstrap interval and a
  verdict, "finding" only where the interval excludes 0 (DIFFERENCE_COLUMNS);
- `interactions.csv` (unless --no-interactions): every eval variant on every train variant's networks
  at `interaction_noise`;
- `REPORT.md` and `figures/`: the tables beside the paper's, heatmaps,
  each variant's difference from the baseline, and DIR/notes.md (the
  analysis, written by a person after the numbers) when present.
Every file is written atomically (sim.atomic).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from functools import partial
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from agents.policy import NETWORKS_FILE
from sim.atomic import check_writable_dir, write_bytes, write_text
from training.config import TrainConfig, config_from_settings, parse_seeds, settings_table
from training.rundir import check_finished_runs, discover_runs, read_run_config, run_dir
from training.stats import (
    benjamini_hochberg_adjusted,
    bootstrap_p_value,
    holm_adjusted,
    percentile_interval,
    read_metrics,
)
from training.studies.studyfile import NAME, Amendment, parse_amendments, read_study_file
from training.studies.transfer import (
    EvalOptions,
    TransferCell,
    estimate_cells,
    evaluate_cell,
    load_paper_results,
    read_transfer,
    summarise,
    summary_parts,
    triangle_means,
    write_transfer,
)
from training.sweep import plan_jobs, start_worker, sweep
from training.trainer import train_grid

ABLATION_COLUMNS = (
    "variant", "kind", "based_on", "hypothesis", "seeds", "episodes", "train_success", "success_return",
    "diag_0", "down_0", "up_0", "diag_10", "down_10", "up_10", "diag_30", "down_30", "up_30",
    "diag_50", "down_50", "up_50", "greedy_seeds", "wall_s",
    # beyond the list: convergence, status and provenance of the row
    "final_epsilon", "eval_episodes", "status", "added_after_results",
)
INTERACTION_COLUMNS = ("train_variant", "eval_variant", "noise", "diag", "down", "up", "greedy_seeds")
INTERVAL_COLUMNS = ("variant", "noise", "part", "success", "ci_low", "ci_high", "cells", "seeds")
INTERACTION_INTERVAL_COLUMNS = ("train_variant", "eval_variant", "noise", "part", "success", "ci_low", "ci_high",
                                "cells", "seeds")
DIFFERENCE_COLUMNS = ("variant", "reference", "noise", "part", "difference", "ci_low", "ci_high", "verdict")
COMPARISON_COLUMNS = ("variant", "reference", "noise", "part", "difference", "p_value", "family", "method",
                      "adjusted_p", "survives")
# The declared family: each variant declared before results, its down - up at 10 % random actions
# minus its reference's, the question the study was declared to answer (a lower triangle, p. 9,
# Table 2). Holm keeps the chance of any false finding among them at ALPHA; every other difference
# (other parts and noise levels, variants added after results) is exploratory, and
# Benjamini-Hochberg keeps the expected share of false findings among its survivors at ALPHA.
PRIMARY_NOISE, PRIMARY_PART = 0.1, "down - up"
ALPHA = 0.05
# What a table's meta.json records about its networks besides their bytes: where they lay and the
# settings their variant declared (whose spelling changes: `momentum = "viscous"` became `scenario =
# "momentum_viscous"`). A stored table is reused wherever its networks lie and however the study
# spells their settings, but only for the same networks: the SHA-256 of their files (the networks
# themselves are checked against the variant's settings by `training.rundir.check_finished_runs`).
PROVENANCE_KEYS = ("runs", "settings", "networks_sha256")
KINDS = ("train", "eval")
STATUSES = ("declared", "not_implemented")
VARIANT_KEYS = ("name", "kind", "hypothesis", "based_on", "settings", "eval", "status",
                "added_after_results", "reference")
STUDY_KEYS = ("name", "description", "team_sizes", "noises", "eval_episodes", "interaction_noise",
              "interaction_evals", "amendments",
              "variant")
BASELINE = "baseline"  # the variant the differences are taken from, when the study has it
DEFAULT_EVAL = "default"  # the tables directory of a train variant's own (default) evaluation
LAST = 200  # training episodes summarised per run, as `boxpush report` does
GREEDY_SUCCEEDS = 0.5  # a seed's greedy team "succeeds" above this success fraction [assumed]
PAPER_NOISES = (0.1, 0.3, 0.5)


@dataclass(frozen=True)
class Variant:
    """One reading of the paper: what it changes and why it might explain a difference."""

    name: str
    kind: str  # train | eval
    hypothesis: str
    based_on: str = ""  # eval variants: the train variant whose networks they run
    settings: dict = field(default_factory=dict)  # TrainConfig / DQNConfig fields (train)
    eval: dict = field(default_factory=dict)  # EvalOptions fields (eval)
    status: str = "declared"
    added_after_results: bool = False
    # The variant whose tables its differences are taken from: an eval variant's train variant by
    # default, a train variant's the study's "baseline" when it declares one.
    reference: str = ""

    @property
    def runnable(self) -> bool:
        return self.status == "declared"


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    variants: tuple[Variant, ...]
    team_sizes: tuple[int, ...] = (3, 4, 5, 6)
    noises: tuple[float, ...] = (0.0, 0.1, 0.3, 0.5)
    eval_episodes: int = 1000  # per seed and cell [paper: 1000 per trained network]
    interaction_noise: float = 0.1
    # The eval variants the interaction table crosses with every train variant (empty: all of them).
    interaction_evals: tuple[str, ...] = ()
    amendments: tuple[Amendment, ...] = ()

    def variant(self, name: str) -> Variant:
        return next(v for v in self.variants if v.name == name)


def parse_study(data: dict, where: str = "study") -> Study:
    """A checked Study; every error names the variant and the key."""
    unknown = sorted(set(data) - set(STUDY_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; expected some of {list(STUDY_KEYS)}")
    raw = data.get("variant")
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"{where}: expected a non-empty list 'variant' ([[variant]] in TOML)")
    variants = [parse_variant(item, f"{where}: variant {i + 1}") for i, item in enumerate(raw)]
    names = [v.name for v in variants]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"{where}: variant name(s) {repeated} repeat")
    trains = {v.name for v in variants if v.kind == "train"}
    for v in variants:
        if v.reference and v.reference not in trains | {t.name for t in variants if t.kind == "eval"}:
            raise ValueError(f"{where}: variant {v.name!r}: reference {v.reference!r} is no variant of the "
                             f"study (expected one of {sorted(names)})")
        if v.kind == "eval" and v.based_on not in trains:
            raise ValueError(f"{where}: variant {v.name!r}: based_on {v.based_on!r} is no train variant "
                             f"of the study (expected one of {sorted(trains)})")
        if v.kind == "eval" and v.runnable and not next(t for t in variants if t.name == v.based_on).runnable:
            raise ValueError(f"{where}: variant {v.name!r}: based_on {v.based_on!r} is not implemented")
    sizes = data.get("team_sizes", [3, 4, 5, 6])
    if (not isinstance(sizes, list) or not sizes
            or any(isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64 for n in sizes)):
        raise ValueError(f"{where}: team_sizes: expected a list of team sizes in 1..64, got {sizes!r}")
    noises = data.get("noises", [0.0, 0.1, 0.3, 0.5])
    if (not isinstance(noises, list) or not noises or any(
            isinstance(p, bool) or not isinstance(p, (int, float)) or not 0 <= p <= 1 for p in noises)):
        raise ValueError(f"{where}: noises: expected a list of probabilities in [0, 1], got {noises!r}")
    episodes = data.get("eval_episodes", 1000)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes <= 100_000:
        raise ValueError(f"{where}: eval_episodes: expected an integer in 1..100000, got {episodes!r}")
    inter = data.get("interaction_noise", 0.1)
    if isinstance(inter, bool) or not isinstance(inter, (int, float)) or not 0 <= inter <= 1:
        raise ValueError(f"{where}: interaction_noise: expected a probability in [0, 1], got {inter!r}")
    crossed = data.get("interaction_evals", [])
    evals = {v.name for v in variants if v.kind == "eval"}
    if not isinstance(crossed, list) or any(name not in evals for name in crossed):
        raise ValueError(f"{where}: interaction_evals: expected a list of eval variants of the study "
                         f"(some of {sorted(evals)}), got {crossed!r}")
    for key in ("name", "description"):
        if not isinstance(data.get(key, ""), str):
            raise ValueError(f"{where}: {key}: expected a string, got {data[key]!r}")
    return Study(data.get("name", ""), data.get("description", ""), tuple(variants),
                 tuple(sorted(sizes)), tuple(float(p) for p in sorted(noises)), episodes, float(inter),
                 tuple(crossed), parse_amendments(data.get("amendments"), where))


def parse_variant(item: object, where: str) -> Variant:
    if not isinstance(item, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(item).__name__}")
    unknown = sorted(set(item) - set(VARIANT_KEYS))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; expected some of {list(VARIANT_KEYS)}")
    name = item.get("name")
    if not isinstance(name, str) or not NAME.match(name):
        raise ValueError(f"{where}: name: expected lower-case letters, digits, '_' or '-' "
                         f"(a directory name), got {name!r}")
    where = f"{where.split(': variant')[0]}: variant {name!r}"
    kind = item.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{where}: kind: expected one of {KINDS}, got {kind!r}")
    hypothesis = item.get("hypothesis")
    if not isinstance(hypothesis, str) or not hypothesis.strip() or "\n" in hypothesis.strip():
        raise ValueError(f"{where}: hypothesis: expected one non-empty line, got {hypothesis!r}")
    status = item.get("status", "declared")
    if status not in STATUSES:
        raise ValueError(f"{where}: status: expected one of {STATUSES}, got {status!r}")
    after = item.get("added_after_results", False)
    if not isinstance(after, bool):
        raise ValueError(f"{where}: added_after_results: expected true or false, got {after!r}")
    settings, options = item.get("settings", {}), item.get("eval", {})
    for key, value in (("settings", settings), ("eval", options)):
        if not isinstance(value, dict):
            raise ValueError(f"{where}: {key}: expected a mapping, got {value!r}")
    based_on = item.get("based_on", "")
    reference = item.get("reference", "")
    if not isinstance(reference, str) or reference == name:
        raise ValueError(f"{where}: reference: expected the name of another variant, got {reference!r}")
    if kind == "train":
        if based_on:
            raise ValueError(f"{where}: a train variant takes settings (and eval options for its own "
                             "tables), not based_on")
        if status == "declared":
            train_config(Variant(name, kind, hypothesis, settings=settings), 4, 5000, where)
            eval_options(options, where)
    else:
        if settings:
            raise ValueError(f"{where}: an eval variant takes eval options and based_on, not settings")
        if not isinstance(based_on, str) or not based_on:
            raise ValueError(f"{where}: based_on: expected the name of the train variant whose "
                             "networks it runs")
        if status == "declared":
            eval_options(options, where)
    return Variant(name, kind, hypothesis.strip(), based_on, dict(settings), dict(options), status, after,
                   reference)


def train_config(variant: Variant, agents: int, episodes: int, where: str = "") -> TrainConfig:
    """The variant's TrainConfig: the study's defaults with its settings (training.config)."""
    return config_from_settings(variant.settings, agents, episodes, where or variant.name)


def eval_options(options: dict, where: str):
    """EvalOptions from a study's eval table; a ValueError naming `where` and the option."""
    return settings_table(EvalOptions, options, f"{where}: eval", "option(s)")


def load_study(path: str | Path) -> Study:
    path = Path(path)
    return parse_study(read_study_file(path), f"study {path}")


# --- running ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Plan:
    study: Study
    out: Path
    seeds: tuple[int, ...]
    episodes: int  # training episodes, unless a variant's settings set its own
    workers: int = 1
    ray_address: str | None = None
    networks: dict = field(default_factory=dict)  # {train variant: existing sweep dir}
    only: tuple[str, ...] = ()  # variants to run (all runnable ones when empty)
    interactions: bool = True
    force: bool = False  # replay a stored table played with other settings, replacing it
    # The learner update of every train variant: "auto" (the default: the fused kernel where it
    # applies) or "torch", with which the committed study's runs were trained.
    update_kernel: str = "auto"

    def runs_dir(self, name: str) -> Path:
        return Path(self.networks[name]) if name in self.networks else self.out / "runs" / name

    def selected(self, variant: Variant) -> bool:
        return variant.runnable and (not self.only or variant.name in self.only)


def train_variant(plan: Plan, variant: Variant, log=print) -> float:
    """Sweep the variant's grid (finished runs skipped, started ones resumed); its wall time [s]."""
    base = train_config(variant, plan.study.team_sizes[0], plan.episodes)
    if "update_kernel" not in variant.settings.get("dqn", {}) and "update_kernel" not in variant.settings:
        base = replace(base, dqn=replace(base.dqn, update_kernel=plan.update_kernel))
    out = plan.runs_dir(variant.name)
    started = time.perf_counter()
    if variant.name in plan.networks:  # committed networks: check they are this variant's, train nothing
        check_finished_runs(out, base, list(plan.study.team_sizes), list(plan.seeds), f"variant {variant.name!r}")
        return 0.0
    out.mkdir(parents=True, exist_ok=True)
    if plan.workers == 1 and not plan.ray_address:  # in this process: no worker start-up
        jobs, finished = plan_jobs(base, list(plan.study.team_sizes), list(plan.seeds), out)
        if finished:
            log(f"ablate: {variant.name}: {len(finished)} runs already finished, skipped")
        for job in jobs:
            train_grid(job.config, list(job.runs), out, progress=False, resume=job.resume)
    else:
        outcomes = sweep(base, list(plan.study.team_sizes), list(plan.seeds), out, workers=plan.workers,
                         ray_address=plan.ray_address, log=lambda m: log(f"ablate: {variant.name}: {m}"))
        failed = [o for o in outcomes if o.error is not None]
        if failed:
            raise RuntimeError(f"variant {variant.name!r}: {len(failed)} training job(s) failed:\n"
                               + "\n".join(o.error for o in failed))
    return time.perf_counter() - started


def table_meta(plan: Plan, train: Variant, options: dict, noises: tuple[float, ...]) -> dict:
    """What a table is played with; a stored table is reused only if its meta.json is this."""
    runs = plan.runs_dir(train.name)  # relative to DIR when inside it, so DIR can move
    return {"train_variant": train.name, "settings": train.settings, "eval": options,
            "runs": str(runs.relative_to(plan.out)) if runs.is_relative_to(plan.out) else str(runs),
            "networks_sha256": networks_digest(runs, plan.study.team_sizes, plan.seeds),
            "seeds": list(plan.seeds),
            "team_sizes": list(plan.study.team_sizes), "noises": list(noises),
            "eval_episodes": plan.study.eval_episodes, "episodes": plan.episodes}


def networks_digest(runs: Path, team_sizes, seeds) -> str:
    """SHA-256 over the networks.pt bytes of every (team size, seed) run in `runs`, in that order
    (a missing file counts as empty): which networks a table was played with, wherever they lie."""
    digest = hashlib.sha256()
    for n in team_sizes:
        for seed in seeds:
            path = run_dir(runs, n, seed) / NETWORKS_FILE
            digest.update(path.read_bytes() if path.is_file() else b"")
    return digest.hexdigest()


def same_table(saved: dict, meta: dict) -> list[str]:
    """The settings in which a stored table's meta `saved` differs from `meta`: every key but the
    provenance, and the networks' digest where the stored table records one."""
    keys = [k for k in meta if k not in PROVENANCE_KEYS]
    if "networks_sha256" in saved:
        keys.append("networks_sha256")
    return [k for k in keys if saved.get(k) != meta[k]]


def evaluate_table(plan: Plan, train: Variant, eval_name: str, options: dict,
                   noises: tuple[float, ...], log=print, pool=None) -> tuple[list, float]:
    """The transfer cells of `train`'s runs played with `options`: read back when stored with the
    same meta, else played and stored (transfer.csv, transfer.md, meta.json); (cells, wall [s]).
    With `pool` (an executor) the cells are played in its processes: a cell's random numbers
    depend only on the cell, so the table has the same bits."""
    directory = plan.out / "tables" / train.name / eval_name
    meta = table_meta(plan, train, options, noises)
    stored = read_table(directory, meta)
    if stored is not None:
        return stored
    refuse_other_table(directory, meta, plan.force)
    runs = discover_runs(plan.runs_dir(train.name), needs="networks.pt")
    wanted = {n: [p for p in runs.get(n, []) if int(p.name.split("_s")[1]) in plan.seeds]
              for n in plan.study.team_sizes}
    missing = [n for n, paths in wanted.items() if len(paths) != len(plan.seeds)]
    if missing:
        raise ValueError(f"variant {train.name!r}: team size(s) {missing} lack finished runs for seeds "
                         f"{list(plan.seeds)} in {plan.runs_dir(train.name)}")
    opts = eval_options(options, f"variant {eval_name!r}")
    started = time.perf_counter()
    physics = train_config(train, plan.study.team_sizes[0], plan.episodes).physics  # as trained
    jobs = [(wanted[n], m, p, physics, plan.study.eval_episodes)
            for n in plan.study.team_sizes for m in plan.study.team_sizes for p in noises]
    cells = list((map if pool is None else pool.map)(partial(_evaluate_cell_job, options=opts), jobs))
    wall = time.perf_counter() - started
    directory.mkdir(parents=True, exist_ok=True)
    write_transfer(cells, directory, load_paper_results())  # the files boxpush evaluate writes
    write_text(directory / "meta.json", json.dumps({**meta, "wall_s": wall,
                                                    "per_run": [list(c.per_run) for c in cells]},
                                                   indent=2) + "\n")
    log(f"ablate: {eval_name} on {train.name}: {len(cells)} cells in {wall:.0f} s")
    return cells, wall


def _evaluate_cell_job(job: tuple, options) -> object:
    """evaluate_cell(*job, options=options), here or in a pool's process (picklable: top level)."""
    return evaluate_cell(*job, options=options)


def refuse_other_table(directory: Path, meta: dict, force: bool) -> None:
    """A ValueError naming the differing fields if `directory` holds a table played with other
    settings, unless `force`: a result is never replaced silently."""
    path = directory / "meta.json"
    if force or not (path.exists() and (directory / "transfer.csv").exists()):
        return
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError:
        saved = {}
    saved = saved if isinstance(saved, dict) else {}
    differing = [f"{key} (table {saved.get(key)!r} vs now {meta[key]!r})" for key in same_table(saved, meta)]
    raise ValueError(f"{path}: this table was played with other settings: {', '.join(differing)}; "
                     "pass --force to replay and replace it, or choose another --out")


def read_table(directory: Path, meta: dict) -> tuple[list, float] | None:
    """The stored cells of a table played with `meta`, or None if there is none (or another)."""
    path = directory / "meta.json"
    if not (path.exists() and (directory / "transfer.csv").exists()):
        return None
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None  # written atomically, so only a foreign file: replay it
    if same_table(saved, meta):
        return None
    rows = read_transfer(directory / "transfer.csv")
    per_run = saved.get("per_run", [])
    if len(per_run) != len(rows):
        return None
    cells = [TransferCell(r["train_agents"], r["run_agents"], r["noise"], r["physics"], r["success"],
                          r["ci_low"], r["ci_high"], r["episodes"], r["networks"], tuple(runs))
             for r, runs in zip(rows, per_run)]
    return cells, float(saved.get("wall_s", 0.0))


def triangles(cells: list, noise: float) -> tuple[float, float, float]:
    """(diagonal, down, up) mean success at `noise` of a table's cells, as fractions: cells trained
    == running, trained > running (scaling down), trained < running; NaN where a part has no cell."""
    sizes = sorted({c.train_agents for c in cells} | {c.run_agents for c in cells})
    table = np.full((len(sizes), len(sizes)), np.nan)
    for c in cells:
        if math.isclose(c.noise, noise):
            table[sizes.index(c.train_agents), sizes.index(c.run_agents)] = c.success
    down, diagonal, up = triangle_means(table)
    return diagonal, down, up


def greedy_seeds(cells: list) -> tuple[int, int]:
    """(runs whose same-size team at noise 0 succeeds in most episodes, runs) over team sizes x seeds."""
    diagonal = [c for c in cells if c.noise == 0.0 and c.train_agents == c.run_agents]
    per_run = [v for c in diagonal for v in c.per_run]
    return sum(v > GREEDY_SUCCEEDS for v in per_run), len(per_run)


TRAINING_FILE = "training.json"  # tables/<train variant>/: its training summary, kept with its tables


def training_summary(plan: Plan, train: Variant) -> dict:
    """Mean training success and successful return over the last LAST episodes of each run, the
    largest final epsilon and the episodes (from metrics.csv / config.json), stored in
    tables/<variant>/training.json. Committed networks (assets/pretrained/) carry no metrics.csv:
    then the stored summary is read back, so a study replayed from a clean clone keeps its rows;
    blank where neither exists."""
    success, returns, eps, episodes = [], [], [], set()
    for n in plan.study.team_sizes:
        for seed in plan.seeds:
            d = run_dir(plan.runs_dir(train.name), n, seed)
            episodes.add(read_run_config(d / "config.json")["config"]["episodes"])
            if not (d / "metrics.csv").exists():
                continue
            m = read_metrics(d / "metrics.csv")
            won = m["success"][-LAST:] > 0
            success.append(won.mean())
            returns.extend(m["return"][-LAST:][won])
            eps.append(m["epsilon"][-1])
    stored = plan.out / "tables" / train.name / TRAINING_FILE
    summary = {"train_success": f"{np.mean(success):.4f}" if success else "",
               "success_return": f"{np.mean(returns):.1f}" if returns else "",
               "final_epsilon": f"{max(eps):.4f}" if eps else "",
               "episodes": "/".join(str(e) for e in sorted(episodes))}
    if len(success) == len(plan.study.team_sizes) * len(plan.seeds):  # every run's metrics: keep them
        stored.parent.mkdir(parents=True, exist_ok=True)
        write_text(stored, json.dumps({**summary, "seeds": list(plan.seeds)}, indent=2) + "\n")
    elif not success and stored.exists():
        saved = json.loads(stored.read_text())
        if saved.get("seeds") == list(plan.seeds) and saved.get("episodes") == summary["episodes"]:
            summary.update({k: saved[k] for k in ("train_success", "success_return", "final_epsilon")})
    return summary


def variant_row(plan: Plan, variant: Variant, cells: list | None, summary: dict, wall: float) -> dict:
    row = {key: "" for key in ABLATION_COLUMNS}
    row.update(variant=variant.name, kind=variant.kind, based_on=variant.based_on,
               hypothesis=variant.hypothesis, status=variant.status,
               added_after_results=str(variant.added_after_results).lower())
    if cells is None:
        return row
    row.update(summary, seeds=len(plan.seeds), wall_s=f"{wall:.0f}", eval_episodes=plan.study.eval_episodes)
    for noise in plan.study.noises:
        key = f"{round(100 * noise)}"
        if f"diag_{key}" not in row:
            continue
        for part, value in zip(("diag", "down", "up"), triangles(cells, noise)):
            row[f"{part}_{key}"] = "" if math.isnan(value) else f"{value:.4f}"
    if 0.0 in plan.study.noises:
        won, total = greedy_seeds(cells)
        row["greedy_seeds"] = f"{won}/{total}"
    return row


def csv_bytes(rows: list[dict], columns: tuple[str, ...]) -> bytes:
    buf = io.StringIO(newline="")
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode()


@dataclass(frozen=True)
class AblationResults:
    """What `run_study` tabulated, as the REPORT reads it (each also written as a csv)."""
    variants: dict  # {variant name: (its cells or None where not run, its ablations.csv row)}
    interactions: list[dict]
    intervals: list[dict]
    differences: list[dict]
    comparisons: list[dict]

    @property
    def tabulated(self) -> int:
        return sum(cells is not None for cells, _ in self.variants.values())


def run_study(plan: Plan, log=print) -> AblationResults:
    """Train, evaluate and tabulate every selected variant; writes the study's csv files."""
    study = plan.study
    results: dict[str, tuple[list | None, dict]] = {}
    train_walls: dict[str, float] = {}
    needed_trains = {v.name for v in study.variants if plan.selected(v) and v.kind == "train"}
    needed_trains |= {v.based_on for v in study.variants if plan.selected(v) and v.kind == "eval"}
    for variant in study.variants:  # train first, in the study's order
        if variant.kind == "train" and variant.name in needed_trains:
            log(f"ablate: training {variant.name}")
            train_walls[variant.name] = train_variant(plan, variant, log) + read_wall(plan, variant)
            if variant.name not in plan.networks:
                write_text(plan.runs_dir(variant.name) / "ablate_train.json",
                           json.dumps({"wall_s": train_walls[variant.name]}) + "\n")
    with ExitStack() as stack:
        # --workers > 1: the tables' cells are played in that many processes, too.
        if plan.workers > 1:
            pool = stack.enter_context(ProcessPoolExecutor(
                plan.workers, mp_context=get_context("spawn"), initializer=start_worker,
                initargs=(os.getpid(),)))
        else:
            pool = None
        for variant in study.variants:
            if not plan.selected(variant):
                results[variant.name] = (None, variant_row(plan, variant, None, {}, 0.0))
                continue
            train = variant if variant.kind == "train" else study.variant(variant.based_on)
            options = table_options(train, variant if variant.kind == "eval" else None)
            name = DEFAULT_EVAL if variant.kind == "train" else variant.name
            cells, wall = evaluate_table(plan, train, name, options, study.noises, log, pool)
            summary = training_summary(plan, train)
            own_train = train_walls.get(variant.name, 0.0) if variant.kind == "train" else 0.0
            results[variant.name] = (cells, variant_row(plan, variant, cells, summary, own_train + wall))
        interactions, interaction_intervals = run_interactions(plan, log, pool) if plan.interactions else ([], [])
    write_bytes(plan.out / "ablations.csv", csv_bytes([row for _, row in results.values()], ABLATION_COLUMNS))
    intervals = interval_rows(results)
    write_bytes(plan.out / "intervals.csv", csv_bytes(intervals, INTERVAL_COLUMNS))
    differences = difference_rows(study, results)
    write_bytes(plan.out / "differences.csv", csv_bytes(differences, DIFFERENCE_COLUMNS))
    comparisons = comparison_rows(study, differences)
    write_bytes(plan.out / "multiple_comparisons.csv", csv_bytes(comparisons, COMPARISON_COLUMNS))
    if plan.interactions:  # with --no-interactions no table is claimed
        write_bytes(plan.out / "interactions.csv", csv_bytes(interactions, INTERACTION_COLUMNS))
        write_bytes(plan.out / "interaction_intervals.csv",
                    csv_bytes(interaction_intervals, INTERACTION_INTERVAL_COLUMNS))

    return AblationResults(results, interactions, intervals, differences, comparisons)


def table_options(train: Variant, ev: Variant | None) -> dict:
    """The EvalOptions fields a table of `train`'s networks is played with: the train variant's
    own, with those of the eval variant `ev` (if any) laid over them."""
    return {**train.eval, **(ev.eval if ev is not None else {})}


def interval_rows(results: dict) -> list[dict]:
    """Rows of intervals.csv: every tabulated variant's summaries over all its seeds."""
    rows = []
    for name, (cells, _) in results.items():
        if cells is None:
            continue
        for s in summarise(estimate_cells(cells, None)):
            rows.append({"variant": name, "noise": s.noise, "part": s.part, "success": f"{s.success:.4f}",
                         "ci_low": f"{s.ci_low:.4f}", "ci_high": f"{s.ci_high:.4f}", "cells": s.cells,
                         "seeds": cells[0].networks})
    return rows


def reference_of(study: Study, variant: Variant) -> str:
    """The variant `variant`'s differences are taken from ("" for none): its own `reference`, else
    an eval variant's train variant, else the study's "baseline" (when declared)."""
    if variant.reference:
        return variant.reference
    if variant.kind == "eval":
        return variant.based_on
    names = {v.name for v in study.variants}
    return BASELINE if BASELINE in names and variant.name != BASELINE else ""


def difference_rows(study: Study, results: dict) -> list[dict]:
    """Rows of differences.csv: each tabulated variant's diagonal, down, up and down - up minus its
    reference's, per noise level, with a 95 % seed-bootstrap interval. Both tables resample their
    seeds with the same draws (`training.studies.transfer.summary_parts`), so where the two have as many
    seeds per trained size the interval is a paired bootstrap: an eval variant and its train
    variant share networks, seed by seed, and two train variants share the seed of each run (its
    initial weights and first exploration). verdict: "finding" when the interval excludes 0, else
    "unresolved"."""
    parts = {name: summary_parts(estimate_cells(cells, None))
             for name, (cells, _) in results.items() if cells is not None}
    rows = []
    for variant in study.variants:
        reference = reference_of(study, variant)
        if variant.name not in parts or reference not in parts:
            continue
        for key, (value, resampled, _) in parts[variant.name].items():
            if key not in parts[reference]:
                continue
            ref_value, ref_resampled, _ = parts[reference][key]
            if resampled is None or ref_resampled is None:
                continue
            low, high = map(float, percentile_interval(resampled - ref_resampled))
            rows.append({"variant": variant.name, "reference": reference, "noise": key[1], "part": key[2],
                         "difference": f"{value - ref_value:.4f}", "ci_low": f"{low:.4f}",
                         "ci_high": f"{high:.4f}",
                         "verdict": "finding" if low > 0 or high < 0 else "unresolved",
                         "p_value": bootstrap_p_value(resampled - ref_resampled)})
    return rows


def comparison_rows(study: Study, differences: list[dict]) -> list[dict]:
    """Rows of multiple_comparisons.csv: every difference of `difference_rows` with its bootstrap
    p-value, its family (declared or exploratory, see PRIMARY_NOISE), the p-value adjusted within
    the family (Holm, Benjamini-Hochberg) and whether it survives at ALPHA."""
    declared = {v.name for v in study.variants if not v.added_after_results}
    families = {"declared": [], "exploratory": []}
    for row in differences:
        primary = (row["variant"] in declared and float(row["noise"]) == PRIMARY_NOISE
                   and row["part"] == PRIMARY_PART)
        families["declared" if primary else "exploratory"].append(row)
    out = []
    for family, method, adjust in (("declared", "holm", holm_adjusted),
                                   ("exploratory", "benjamini-hochberg", benjamini_hochberg_adjusted)):
        rows = families[family]
        for row, adjusted in zip(rows, adjust([row["p_value"] for row in rows])):
            out.append({**{k: row[k] for k in ("variant", "reference", "noise", "part", "difference")},
                        "p_value": f"{row['p_value']:.4f}", "family": family, "method": method,
                        "adjusted_p": f"{adjusted:.4f}", "survives": str(adjusted < ALPHA).lower()})
    return out


def read_wall(plan: Plan, variant: Variant) -> float:
    """Training wall time [s] recorded by earlier calls of this study (a resumed study adds to it),
    also where the runs are given as --networks and their directory kept the record."""
    path = plan.runs_dir(variant.name) / "ablate_train.json"
    if not path.exists():
        return 0.0
    return float(json.loads(path.read_text()).get("wall_s", 0.0))


def run_interactions(plan: Plan, log=print, pool=None) -> tuple[list[dict], list[dict]]:
    """Every selected eval variant on the networks of every selected train variant, at one noise
    (cells played in `pool`'s processes when given): the rows of interactions.csv, and of
    interaction_intervals.csv (each pair's parts with their seed-bootstrap intervals)."""
    study, noise = plan.study, plan.study.interaction_noise
    trains = [v for v in study.variants if v.kind == "train" and plan.selected(v)]
    evals = [v for v in study.variants if v.kind == "eval" and plan.selected(v)
             and (not study.interaction_evals or v.name in study.interaction_evals)]
    noises = tuple(sorted({0.0, noise}))  # noise 0 too, for greedy_seeds
    rows, intervals = [], []
    for train in trains:
        for ev in [None, *evals]:
            name, options = (DEFAULT_EVAL if ev is None else ev.name), table_options(train, ev)
            # A variant's own table (played at every noise) is reused; the other pairs play only `noises`.
            own = (ev is None or ev.based_on == train.name) and noise in study.noises
            cells, _ = evaluate_table(plan, train, name, options, study.noises if own else noises, log, pool)
            diag, down, up = triangles(cells, noise)
            won, total = greedy_seeds(cells)
            rows.append({"train_variant": train.name, "eval_variant": name, "noise": noise,
                         "diag": f"{diag:.4f}", "down": f"{down:.4f}", "up": f"{up:.4f}",
                         "greedy_seeds": f"{won}/{total}"})
            intervals += [{"train_variant": train.name, "eval_variant": name, "noise": x.noise, "part": x.part,
                           "success": f"{x.success:.4f}", "ci_low": f"{x.ci_low:.4f}",
                           "ci_high": f"{x.ci_high:.4f}", "cells": x.cells, "seeds": cells[0].networks}
                          for x in summarise(estimate_cells(cells, None)) if x.noise == noise]
    return rows, intervals


# --- command line ----------------------------------------------------------------------------


def plan_from_flags(args: argparse.Namespace) -> Plan:
    """The checked plan of a command line: every flag, the study and --networks before any work."""
    study = load_study(args.study)
    if not 1 <= args.episodes <= 1_000_000:
        raise ValueError(f"--episodes: expected an integer in 1..1000000, got {args.episodes}")
    if args.eval_episodes is not None:
        if not 1 <= args.eval_episodes <= 100_000:
            raise ValueError(f"--eval-episodes: expected an integer in 1..100000, got {args.eval_episodes}")
        study = replace(study, eval_episodes=args.eval_episodes)
    if args.noises is not None:
        try:
            noises = sorted(float(p) for p in args.noises.split(","))
        except ValueError:
            noises = [-1.0]
        if not all(0.0 <= p <= 1.0 for p in noises):
            raise ValueError(f"--noises: expected probabilities in [0, 1] like '0,0.1', got {args.noises!r}")
        study = replace(study, noises=tuple(noises))
    if args.workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {args.workers}")
    seeds = tuple(parse_seeds(args.seeds))
    names = {v.name: v for v in study.variants}
    only = tuple(n for n in args.variants.split(",") if n.strip()) if args.variants else ()
    for name in only:
        if name not in names:
            raise ValueError(f"--variants: {name!r} is no variant of {args.study} "
                             f"(expected some of {sorted(names)})")
        if not names[name].runnable:
            raise ValueError(f"--variants: {name!r} is declared {names[name].status}")
    networks = {}
    for text in args.networks:
        name, sep, path = text.partition("=")
        if not sep or name not in names or names[name].kind != "train":
            raise ValueError(f"--networks: expected TRAIN_VARIANT=DIR with a train variant of the "
                             f"study, got {text!r}")
        if not Path(path).is_dir():
            raise ValueError(f"--networks: {path!r} is not a directory")
        networks[name] = path
    out = check_writable_dir(args.out, "--out")
    return Plan(study, Path(out), seeds, args.episodes, args.workers, args.ray_address, networks, only,
                not args.no_interactions, args.force, args.update_kernel)
