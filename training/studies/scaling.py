"""`boxpush scale STUDY --out DIR`: the scaling study, one recipe for every team size (studies/scaling.toml).

A scaling study declares arenas (a varied training scenario, its held-out layouts, the arena's
learner settings and test protocol) and recipes (learner settings and the team sizes trained).
Every runnable recipe trains in every arena (a sweep: finished runs skipped, exact resume) and
is tested at every run size of `run_sizes` and every noise level in its training scenario, and
at `held_out_noise` in each held-out layout; every cell over all seeds, with its 95 % seed
bootstrap (training.studies.transfer.estimate_cells). DIR holds:
- `runs/<arena>/<recipe>/n{N}_s{seed}/`: the runs;
- `tables/<arena>/<recipe>/<layout>/`: transfer.csv and transfer.md of the cells (`layout`
  "train" or a held-out scenario) and cells.json (with each seed's success), reused when
  present (a killed study resumes);
- `scaling.csv`: one row per cell (SCALING_COLUMNS);
- `summary.csv`: per recipe and arena at `goal.noise`, the diagonal, down, up, the worst cell
  over the run sizes (of the train size whose worst cell is best: the one team a designer would
  pick) and held-out success (the mean of every held-out cell), each with its interval, and
  whether the goal is met ("met", "missed" or "unresolved" by the interval);
- `REPORT.md` and `figures/`: heat maps of train x run success per recipe and arena, success
  against run size, and each stage's wall time (the `timings.json` that training adds to
  `runs/<arena>/<recipe>/` and each table to its directory, with the load averages around it).
A recipe with `status = "not_implemented"` is listed with its hypothesis and no numbers. A recipe
of `kind = "sb3_ppo"` trains SB3's PPO with one policy shared by the agents (training.ppo, the
interop extra) and is tested by the same cells; `runs_of = "RECIPE"` plays an earlier sb3_ppo
or distill recipe's runs (the same training settings) its own way: an sb3_ppo policy greedily
instead of sampled, distilled networks by a recipe's `eval` (EvalOptions laid over the arena's,
e.g. `{ actions = "sampled" }`: each agent draws from the softmax of its network's outputs).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from sim.atomic import write_bytes, write_text
from sim.batched import BatchedBoxPushing
from sim.scenario import Scenario, load_scenario
from training.config import config_from_settings, parse_seeds
from training.distill import check_world, distill_grid, distill_settings
from training.marl import SLOTS, marl_grid, marl_settings
from training.ppo import load_policy, play_policies, ppo_settings, train_ppo_grid
from training.stats import bootstrap_interval, percentile_interval
from training.studies.ablate import eval_options
from training.studies.studyfile import (
    Amendment,
    checked_keys,
    named_table,
    parse_amendments,
    read_study_file,
)
from training.studies.transfer import (
    TransferCell,
    csv_table,
    estimate_cells,
    evaluate_cell,
    summary_parts,
    write_transfer,
)
from training.sweep import sweep
from training.timings import read_timings, record_timing

STUDY_KEYS = (
    "name",
    "description",
    "run_sizes",
    "noises",
    "seeds",
    "eval_episodes",
    "held_out_noise",
    "goal",
    "arena",
    "recipe",
    "amendments",
)
ARENA_KEYS = ("name", "train", "held_out", "settings", "eval")
RECIPE_KEYS = ("name", "hypothesis", "train_sizes", "settings", "scenario_changes", "kind", "status",
               "runs_of", "seeds", "init_from", "arenas", "arena_seeds", "eval")
RECIPE_KINDS = ("dqn", "sb3_ppo", "distill", "torchrl")
SCALING_COLUMNS = (
    "recipe",
    "arena",
    "layout",
    "train_agents",
    "run_agents",
    "noise",
    "success",
    "ci_low",
    "ci_high",
    "networks",
)
SUMMARY_COLUMNS = ("recipe", "arena", "noise", "part", "success", "ci_low", "ci_high", "cells")
PARTS = ("diagonal", "down", "up", "worst", "held_out")
TRAIN_LAYOUT = "train"
TRAIN_TIMING, TABLE_TIMING = "scale train", "scale table"  # timings.json commands of the two stages


@dataclass(frozen=True)
class Arena:
    name: str
    train: str  # the varied scenario the recipes train and are first tested in
    held_out: tuple[str, ...]
    settings: dict = field(default_factory=dict)  # learner settings of this arena (under a recipe's)
    eval: dict = field(default_factory=dict)  # EvalOptions of its test protocol


@dataclass(frozen=True)
class Recipe:
    name: str
    hypothesis: str
    train_sizes: tuple[int, ...]
    settings: dict = field(default_factory=dict)
    kind: str = "dqn"
    status: str = "declared"
    # Scenario fields laid over the arena's training and held-out scenarios (an input, e.g.
    # sensor.observe_motion): the recipe's networks see the same observation in every layout.
    scenario_changes: dict = field(default_factory=dict)
    # Another recipe whose runs this one plays (the same training, its own evaluation: e.g. one
    # PPO policy sampled and greedy); "": its own runs.
    runs_of: str = ""
    # The seeds this recipe trains, where fewer than the study's (its runs cost more); (): the study's.
    seeds: tuple[int, ...] = ()
    # An earlier recipe whose runs (same arena, train size and seed) start this DQN recipe's
    # networks (TrainConfig.init_from: RL fine-tuning); "": fresh weights.
    init_from: str = ""
    # The arenas this recipe trains and is tested in, where not all of the study's; (): all.
    arenas: tuple[str, ...] = ()
    # (arena, seeds) where the recipe trains other seeds in an arena than `seeds` (fewer, for time).
    arena_seeds: tuple[tuple[str, tuple[int, ...]], ...] = ()
    # EvalOptions laid over each arena's `eval` where this recipe's cells are played (e.g. a
    # distill recipe that plays another's runs with sampled actions); {}: the arena's.
    eval: dict = field(default_factory=dict)

    @property
    def runnable(self) -> bool:
        return self.status == "declared"

    def eval_in(self, arena: Arena, where: str):
        """The EvalOptions this recipe's cells are played with in `arena`: its `eval` over the
        arena's; a ValueError naming `where` and the option."""
        return eval_options({**arena.eval, **self.eval}, where)

    def runs_in(self, arena: str) -> bool:
        """Whether this recipe runs in `arena` (declared, and one of its arenas)."""
        return self.runnable and (not self.arenas or arena in self.arenas)

    @property
    def runs_name(self) -> str:
        """The directory name of the runs this recipe plays (runs/ARENA/NAME)."""
        return self.runs_of or self.name

    def ppo(self):
        """The PPOSettings of an sb3_ppo recipe (training.ppo)."""
        return ppo_settings(self.settings, f"recipe {self.name}: settings")

    def distill(self):
        """The DistillSettings of a distill recipe (training.distill)."""
        return distill_settings(self.settings, f"recipe {self.name}: settings")

    def marl(self):
        """The MarlSettings of a torchrl recipe (training.marl)."""
        return marl_settings(self.settings, f"recipe {self.name}: settings")

    def world(self, scenario: str):
        """The scenario `scenario` as this recipe's networks see it (its scenario_changes)."""
        base = load_scenario(scenario)
        if not self.scenario_changes:
            return base
        # Named after the runs it trains: a recipe that plays another's runs sees their world.
        return base.overlay(self.scenario_changes, name=f"{base.name}+{self.runs_name}")


@dataclass(frozen=True)
class ScalingStudy:
    name: str
    description: str
    arenas: tuple[Arena, ...]
    recipes: tuple[Recipe, ...]
    run_sizes: tuple[int, ...]
    noises: tuple[float, ...]
    seeds: tuple[int, ...]
    eval_episodes: int
    held_out_noise: float
    goal: dict
    amendments: tuple[Amendment, ...] = ()

    def recipe_seeds(self, recipe: Recipe, arena: str) -> tuple[int, ...]:
        """The seeds `recipe` trains and is tested over in `arena`: its own there (arena_seeds),
        else its own, else the study's."""
        return dict(recipe.arena_seeds).get(arena) or recipe.seeds or self.seeds

    def config(self, recipe: Recipe, arena: Arena, agents: int, where: str = ""):
        """The TrainConfig of a recipe in an arena: the arena's settings, the recipe's over them,
        in the arena's training scenario (with the recipe's scenario_changes)."""
        settings = {**arena.settings, **recipe.settings, "scenario": recipe.world(arena.train)}
        return config_from_settings(settings, agents, 5000, where or f"recipe {recipe.name} in {arena.name}")


def _sizes(value: object, where: str) -> tuple[int, ...]:
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 64 for v in value)
    ):
        raise ValueError(f"{where}: expected a list of team sizes in 1..64, got {value!r}")
    return tuple(value)


def parse_scaling(data: dict, where: str = "study") -> ScalingStudy:
    """A checked ScalingStudy; every error names the arena, the recipe and the key."""
    checked_keys(data, STUDY_KEYS, where)
    arenas = []
    for i, item in enumerate(data.get("arena", [])):
        name = named_table(item, ARENA_KEYS, "arena", i, where)
        for scenario in [item.get("train", ""), *item.get("held_out", [])]:
            try:
                load_scenario(scenario)
            except ValueError as err:
                raise ValueError(f"{where}: arena {name}: {err}") from None
        arenas.append(
            Arena(
                name,
                item["train"],
                tuple(item.get("held_out", [])),
                dict(item.get("settings", {})),
                dict(item.get("eval", {})),
            )
        )
        eval_options(arenas[-1].eval, f"{where}: arena {name}")
    recipes = []
    for i, item in enumerate(data.get("recipe", [])):
        name = named_table(item, RECIPE_KEYS, "recipe", i, where)
        if not isinstance(item.get("hypothesis"), str) or not item["hypothesis"].strip():
            raise ValueError(
                f"{where}: recipe {name}: hypothesis: expected a sentence, declared before results"
            )
        status = item.get("status", "declared")
        if status not in ("declared", "not_implemented"):
            raise ValueError(
                f"{where}: recipe {name}: status: expected 'declared' or 'not_implemented', got {status!r}"
            )
        if item.get("kind", "dqn") not in RECIPE_KINDS:
            raise ValueError(
                f"{where}: recipe {name}: kind: expected one of {RECIPE_KINDS}, got {item.get('kind')!r}"
            )
        recipes.append(
            Recipe(
                name,
                item["hypothesis"],
                _sizes(item.get("train_sizes"), f"{where}: recipe {name}: train_sizes"),
                dict(item.get("settings", {})),
                item.get("kind", "dqn"),
                status,
                dict(item.get("scenario_changes", {})),
                str(item.get("runs_of", "")),
                tuple(parse_seeds(str(item["seeds"]))) if "seeds" in item else (),
                str(item.get("init_from", "")),
                _recipe_arenas(item.get("arenas"), [a.name for a in arenas],
                               f"{where}: recipe {name}: arenas"),
                _arena_seeds(item.get("arena_seeds"), item.get("arenas") or [a.name for a in arenas],
                             f"{where}: recipe {name}: arena_seeds"),
                dict(item.get("eval", {})),
            )
        )
        for arena in arenas:
            recipes[-1].eval_in(arena, f"{where}: recipe {name} in arena {arena.name}")
        _check_runs_of(recipes, where)
        _check_init_from(recipes, where)
        for scenario in [a["train"] for a in data.get("arena", []) if recipes[-1].runnable]:
            try:
                recipes[-1].world(scenario)
            except ValueError as err:
                raise ValueError(f"{where}: recipe {name}: scenario_changes: {err}") from None
    if not arenas or not recipes:
        raise ValueError(f"{where}: expected at least one [[arena]] and one [[recipe]]")
    for names, kind in (([a.name for a in arenas], "arena"), ([r.name for r in recipes], "recipe")):
        if len(set(names)) != len(names):
            raise ValueError(f"{where}: {kind} names must be unique, got {names}")
    noises = data.get("noises", [0.0, 0.1, 0.3, 0.5])
    goal = data.get("goal", {})
    if (
        not isinstance(noises, list)
        or not noises
        or not all(isinstance(p, (int, float)) and 0.0 <= p <= 1.0 for p in noises)
    ):
        raise ValueError(f"{where}: noises: expected probabilities in [0, 1], got {noises!r}")
    if goal.get("noise", 0.1) not in noises:
        raise ValueError(
            f"{where}: goal.noise: expected one of the noises {noises}, got {goal.get('noise')!r}"
        )
    episodes = data.get("eval_episodes", 500)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"{where}: eval_episodes: expected an integer >= 1, got {episodes!r}")
    study = ScalingStudy(
        name=str(data.get("name", "scaling")),
        description=str(data.get("description", "")).strip(),
        arenas=tuple(arenas),
        recipes=tuple(recipes),
        run_sizes=_sizes(data.get("run_sizes", list(range(2, 13))), f"{where}: run_sizes"),
        noises=tuple(float(p) for p in noises),
        seeds=tuple(parse_seeds(str(data.get("seeds", "0-9")))),
        eval_episodes=episodes,
        held_out_noise=float(data.get("held_out_noise", 0.1)),
        goal=dict(goal),
        amendments=parse_amendments(data.get("amendments"), where),
    )
    for recipe in study.recipes:  # every runnable recipe's settings are valid in every arena
        if recipe.runnable and recipe.kind == "sb3_ppo":
            _check_ppo(recipe, list(study.arenas), where)
        elif recipe.runnable and recipe.kind in ("distill", "torchrl"):
            _check_pool_recipe(recipe, list(study.arenas), where)
        elif recipe.runnable:
            for arena in study.arenas:
                study.config(
                    recipe, arena, recipe.train_sizes[0], f"{where}: recipe {recipe.name} in {arena.name}"
                )
    return study


def _arena_seeds(value: object, arenas: list[str], where: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """A recipe's arena_seeds table {arena: "0-4"} as sorted (arena, seeds) pairs; a ValueError
    naming the field where an arena is not one the recipe runs in or its seeds do not parse."""
    if value is None:
        return ()
    if not isinstance(value, dict) or not value:
        raise ValueError(f"{where}: expected a table of arena = seeds, got {value!r}")
    pairs = []
    for arena, seeds in sorted(value.items()):
        if arena not in arenas:
            raise ValueError(f"{where}: expected arenas the recipe runs in, one of {arenas}, got {arena!r}")
        try:
            pairs.append((arena, tuple(parse_seeds(str(seeds)))))
        except ValueError as err:
            raise ValueError(f"{where}: {arena}: {err}") from None
    return tuple(pairs)


def _check_runs_of(recipes: list[Recipe], where: str) -> None:
    """The last recipe's runs_of names an earlier recipe of its kind (sb3_ppo or distill) with runs
    of its own and the same train sizes, seeds, arenas, scenario changes and training settings."""
    recipe = recipes[-1]
    if not recipe.runs_of:
        return
    earlier = {r.name: r for r in recipes[:-1]}
    source = earlier.get(recipe.runs_of)
    here = f"{where}: recipe {recipe.name}: runs_of"
    if source is None:
        raise ValueError(f"{here}: expected an earlier recipe, one of {sorted(earlier)}, "
                         f"got {recipe.runs_of!r}")
    if recipe.kind not in ("sb3_ppo", "distill") or source.kind != recipe.kind:
        raise ValueError(f"{here}: expected two sb3_ppo or two distill recipes (got {recipe.kind!r} and "
                         f"{source.kind!r}); a DQN or torchrl recipe's runs are played by their own recipe")
    if source.runs_of:
        raise ValueError(f"{here}: {source.name!r} plays {source.runs_of!r}'s runs; name {source.runs_of!r}")
    try:
        def trained_as(r: Recipe) -> tuple:
            settings = r.ppo().training() if r.kind == "sb3_ppo" else r.distill()
            return r.train_sizes, r.seeds, r.arenas, r.arena_seeds, r.scenario_changes, settings

        trained, mine = trained_as(source), trained_as(recipe)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    if mine != trained:
        raise ValueError(f"{here} {recipe.runs_of!r}: expected the same train_sizes, seeds, arenas, "
                         "scenario_changes and training settings as that recipe")


def _recipe_arenas(value: object, names: list[str], where: str) -> tuple[str, ...]:
    """A recipe's `arenas`: absent (every arena), or a list of the study's arena names."""
    if value is None:
        return ()
    if not isinstance(value, list) or not value or any(v not in names for v in value):
        raise ValueError(f"{where}: expected a list of the arenas {names}, got {value!r}")
    return tuple(value)


def _check_init_from(recipes: list[Recipe], where: str) -> None:
    """The last recipe's init_from names an earlier recipe with networks of the same train sizes,
    seeds and arenas, and the last recipe is a DQN recipe (the networks it fine-tunes)."""
    recipe = recipes[-1]
    if not recipe.init_from:
        return
    here = f"{where}: recipe {recipe.name}: init_from"
    earlier = {r.name: r for r in recipes[:-1] if r.kind != "sb3_ppo" and not r.runs_of}
    source = earlier.get(recipe.init_from)
    if source is None:
        raise ValueError(f"{here}: expected an earlier recipe with networks, one of {sorted(earlier)}, "
                         f"got {recipe.init_from!r}")
    if recipe.kind != "dqn":
        raise ValueError(f"{here}: expected a DQN recipe (kind 'dqn') to fine-tune the networks, got "
                         f"kind {recipe.kind!r}")
    if ((recipe.train_sizes, recipe.seeds, recipe.arenas, recipe.arena_seeds)
            != (source.train_sizes, source.seeds, source.arenas, source.arena_seeds)):
        raise ValueError(f"{here} {source.name!r}: expected its train_sizes {list(source.train_sizes)}, "
                         f"seeds and arenas (each run starts from the same size, seed and arena there)")


def _check_ppo(recipe: Recipe, arenas: list[Arena], where: str) -> None:
    """An sb3_ppo recipe's settings, and the test protocols and worlds of the arenas it plays in:
    one shared policy takes uniform noise and plays every member itself (the assignment of
    members to networks means nothing for it); its input is the team's one observation, so no
    agent index. The arenas' learner settings are the DQN learner's: PPO keeps its own."""
    here = f"{where}: recipe {recipe.name}"
    try:
        recipe.ppo()
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    for arena in arenas:
        options = recipe.eval_in(arena, f"{where}: arena {arena.name}")
        # actions: the policy's own eval_policy (sampled or greedy) picks them, not EvalOptions.
        for name, allowed in (("noise", "uniform"), ("extra_members", "copy"), ("members", "own"),
                              ("actions", "greedy")):
            if getattr(options, name) != allowed:
                raise ValueError(f"{here}: arena {arena.name}'s eval.{name} {getattr(options, name)!r}: "
                                 f"an sb3_ppo recipe is played with {name} {allowed!r} only")
        if recipe.world(arena.train).sensor.observe_agent_index:
            raise ValueError(f"{here}: sensor.observe_agent_index in arena {arena.name}: one shared PPO "
                             "policy reads the team's one observation, without an index")


def _check_pool_recipe(recipe: Recipe, arenas: list[Arena], where: str) -> None:
    """A distill or torchrl recipe's settings, its one train size (the pool's largest team: every
    network plays every size of the pool) and the world it learns in (its index, the team size,
    the pose)."""
    here = f"{where}: recipe {recipe.name}"
    try:
        settings = recipe.distill() if recipe.kind == "distill" else recipe.marl()
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    networks = settings.pool_agents if recipe.kind == "distill" else SLOTS
    if recipe.train_sizes != (networks,):
        raise ValueError(f"{here}: train_sizes: expected [{networks}] (the networks of one pool of team "
                         f"sizes), got {list(recipe.train_sizes)}")
    for arena in arenas:
        check_world(recipe.world(arena.train), f"{here} in arena {arena.name}")
        if recipe.kind == "distill" and recipe.runs_in(arena.name):  # another arena's layouts may not fit
            try:
                settings.worlds(recipe.world(arena.train))
            except ValueError as err:
                raise ValueError(f"{here} in arena {arena.name}: {err}") from None


def load_scaling(path: str | Path) -> ScalingStudy:
    path = Path(path)
    return parse_scaling(read_study_file(path), f"study {path}")


# --- running -----------------------------------------------------------------------------------


def train_recipe(
    study: ScalingStudy, recipe: Recipe, arena: Arena, runs: Path, workers: int, log=print,
    ray_address: str | None = None,
) -> None:
    """Sweep the recipe's train sizes x seeds in the arena (finished runs skipped, started resumed)
    with the sweep's runner: `workers` local processes, or Ray tasks at `ray_address` (the same
    bits); a call that trained anything adds its wall time to runs/timings.json ("scale train")."""
    runs.mkdir(parents=True, exist_ok=True)
    started, load = time.perf_counter(), os.getloadavg()[0]
    if recipe.kind == "sb3_ppo":
        trained = train_ppo_grid(recipe.ppo(), recipe.world(arena.train), list(recipe.train_sizes),
                                 list(study.recipe_seeds(recipe, arena.name)), runs, workers,
                                 log=lambda m: log(f"scale: {arena.name}/{recipe.name}: {m}"))
        if trained:
            record_timing(runs, TRAIN_TIMING, time.perf_counter() - started, runs=trained,
                          load_1min_start=round(load, 2), load_1min_end=round(os.getloadavg()[0], 2))
        return
    if recipe.kind in ("distill", "torchrl"):
        grid, settings = ((distill_grid, recipe.distill()) if recipe.kind == "distill"
                          else (marl_grid, recipe.marl()))
        trained = grid(settings, recipe.world(arena.train), list(study.recipe_seeds(recipe, arena.name)),
                       runs, workers, log=lambda m: log(f"scale: {arena.name}/{recipe.name}: {m}"))
        if trained:
            record_timing(runs, TRAIN_TIMING, time.perf_counter() - started, runs=trained,
                          load_1min_start=round(load, 2), load_1min_end=round(os.getloadavg()[0], 2))
        return
    base = study.config(recipe, arena, recipe.train_sizes[0])
    if recipe.init_from:  # that recipe's runs in this arena (trained before: the file's order),
        base = replace(base, init_from=f"../{recipe.init_from}")  # beside these, wherever --out is
    outcomes = sweep(
        base,
        list(recipe.train_sizes),
        list(study.recipe_seeds(recipe, arena.name)),
        runs,
        workers=workers,
        ray_address=ray_address,
        log=lambda m: log(f"scale: {arena.name}/{recipe.name}: {m}"),
    )
    failed = [o for o in outcomes if o.error is not None]
    if failed:
        raise RuntimeError(
            f"recipe {recipe.name!r} in {arena.name!r}: {len(failed)} training job(s) failed:\n"
            + "\n".join(o.error for o in failed)
        )
    if outcomes:  # the load averages say whether the call had the machine to itself
        trained = sum(len(o.runs) for o in outcomes)
        record_timing(runs, TRAIN_TIMING, time.perf_counter() - started, runs=trained,
                      load_1min_start=round(load, 2), load_1min_end=round(os.getloadavg()[0], 2))


def table_cells(
    study: ScalingStudy, recipe: Recipe, arena: Arena, runs: Path, layout: str, out: Path, progress
) -> list:
    """The cells of one layout ("train": every run size and noise; a held-out scenario: every run
    size at held_out_noise), read from out/cells.json (the cells with each seed's success) when it
    is there, else played and written with out/transfer.csv and transfer.md."""
    path = out / "cells.json"
    if path.is_file():
        stored = [TransferCell(**{**c, "per_run": tuple(c["per_run"])}) for c in json.loads(path.read_text())]
        if {c.networks for c in stored} == {len(study.recipe_seeds(recipe, arena.name))}:
            return stored
        progress(f"{arena.name}/{recipe.name} {layout}: {path} holds other seeds than the recipe's "
                 f"{len(study.recipe_seeds(recipe, arena.name))}; playing its cells again")
    started, load = time.perf_counter(), os.getloadavg()[0]
    options = recipe.eval_in(arena, f"recipe {recipe.name} in arena {arena.name}")
    scenario = recipe.world(arena.train if layout == TRAIN_LAYOUT else layout)
    noises = study.noises if layout == TRAIN_LAYOUT else (study.held_out_noise,)
    cells: list[TransferCell] = []
    for n in recipe.train_sizes:
        seeds = [runs / f"n{n}_s{s}" for s in study.recipe_seeds(recipe, arena.name)]
        for m in study.run_sizes:
            for noise in noises:
                if recipe.kind == "sb3_ppo":  # one shared policy: no assignment of members to play
                    cell = evaluate_ppo_cell(seeds, m, noise, study.eval_episodes, recipe.ppo().eval_policy,
                                             scenario, options.max_steps)
                else:
                    cell = evaluate_cell(seeds, m, noise, "kinematic", study.eval_episodes, options=options,
                                         scenario=scenario)
                cells.append(cell)
                progress(f"{arena.name}/{recipe.name} {layout}: train {n} -> run {m}, noise {noise:.0%}")
    write_transfer(cells, out)
    record_timing(out, TABLE_TIMING, time.perf_counter() - started, cells=len(cells),
                  load_1min_start=round(load, 2), load_1min_end=round(os.getloadavg()[0], 2))
    write_text(path, json.dumps([asdict(c) for c in cells]) + "\n")  # last: its presence means done
    return cells


def worst_cell(estimates: list, noise: float) -> tuple[float, np.ndarray]:
    """(success, its resamples) of the worst run size of the best train size at `noise`: each train
    size's minimum over run sizes (resampled with its seeds), then the maximum over train sizes."""
    by_size: dict[int, list] = {}
    for e in estimates:
        if e.cell.noise == noise:
            by_size.setdefault(e.cell.train_agents, []).append(e)
    worst = {
        n: (min(e.success for e in es), np.min(np.array([e.resampled for e in es]), axis=0))
        for n, es in by_size.items()
    }
    best = max(worst, key=lambda n: worst[n][0])
    return worst[best][0], np.max(np.array([r for _, r in worst.values()]), axis=0)


def summary_rows(
    recipe: str, arena: str, train_estimates: list, held_estimates: list, noise: float
) -> list[dict]:
    """SUMMARY_COLUMNS rows of one recipe in one arena at `noise`."""
    parts = summary_parts(train_estimates)
    values: dict[str, tuple[float, np.ndarray | None, int]] = {  # a part without cells: no row
        part: parts["kinematic", noise, part] for part in ("diagonal", "down", "up")
        if parts["kinematic", noise, part][2]
    }
    worst, worst_r = worst_cell(train_estimates, noise)
    values["worst"] = (worst, worst_r, len({e.cell.run_agents for e in train_estimates}))
    if held_estimates:
        values["held_out"] = (
            float(np.mean([e.success for e in held_estimates])),
            np.array([e.resampled for e in held_estimates]).mean(axis=0),
            len(held_estimates),
        )
    rows = []
    for part in PARTS:
        if part not in values:
            continue
        value, resampled, cells = values[part]
        low, high = (math.nan, math.nan) if resampled is None else map(float, percentile_interval(resampled))
        rows.append(
            {
                "recipe": recipe,
                "arena": arena,
                "noise": noise,
                "part": part,
                "success": f"{value:.4f}",
                "ci_low": f"{low:.4f}",
                "ci_high": f"{high:.4f}",
                "cells": cells,
            }
        )
    return rows


def goal_verdict(rows: list[dict], goal: dict) -> str:
    """met where the worst cell's and the held-out success's interval lows clear the goal, missed
    where either high end falls short of it, unresolved otherwise."""
    wanted = {"worst": goal.get("every_run_size", 0.9), "held_out": goal.get("held_out", 0.8)}
    found = {r["part"]: r for r in rows if r["part"] in wanted}
    if any(float(found[p]["ci_high"]) < wanted[p] for p in found):
        return "missed"
    if len(found) == len(wanted) and all(float(found[p]["ci_low"]) >= wanted[p] for p in found):
        return "met"
    return "unresolved"


def chosen(recipes: tuple[str, ...], arena: str, recipe: str) -> bool:
    """Whether `recipe` runs in `arena` when `recipes` are named (none: every recipe): by its
    name, in every arena, or as ARENA/RECIPE, in that arena only."""
    return not recipes or recipe in recipes or f"{arena}/{recipe}" in recipes


@dataclass(frozen=True)
class ScalingResults:
    """What `run_scaling` tabulated (also written as scaling.csv and summary.csv)."""
    cells: list[dict]  # the rows of scaling.csv
    summaries: list[dict]  # the rows of summary.csv, without the goal column
    verdicts: dict  # {(recipe, arena): goal verdict}
    wall_s: float


def pick(study: ScalingStudy, recipes: str, arenas: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The comma-separated --recipes (RECIPE or ARENA/RECIPE) and --arenas checked against the study."""
    names = {"recipes": [r.name for r in study.recipes] + [f"{a.name}/{r.name}" for a in study.arenas
                                                             for r in study.recipes],
             "arenas": [a.name for a in study.arenas]}
    picked = {}
    for key, text in (("recipes", recipes), ("arenas", arenas)):
        given = tuple(v for v in text.split(",") if v)
        unknown = sorted(set(given) - set(names[key]))
        if unknown:
            expected = [n for n in names[key] if "/" not in n]
            raise ValueError(f"--{key}: unknown {unknown}; expected some of {expected}"
                             + (" (or ARENA/RECIPE)" if key == "recipes" else ""))
        picked[key] = given
    return picked["recipes"], picked["arenas"]


def run_scaling(
    study: ScalingStudy,
    out: Path,
    workers: int = 1,
    recipes: tuple[str, ...] = (),
    arenas: tuple[str, ...] = (),
    log=print,
    ray_address: str | None = None,
) -> ScalingResults:
    """Train and test the study's runnable recipes (those named, or all) in its arenas (those
    named, or all); writes scaling.csv and summary.csv. A name ARENA/RECIPE picks that recipe in
    that arena only. With `ray_address` ("local" or a cluster's address) the DQN recipes train as
    Ray tasks, through the sweep's runner, to the same networks as local workers."""
    if ray_address:  # refused before any work: the other kinds train in their own local pools
        local = sorted({r.name for a in study.arenas if not arenas or a.name in arenas for r in study.recipes
                        if r.runs_in(a.name) and r.kind != "dqn" and chosen(recipes, a.name, r.name)})
        if local:
            raise ValueError(f"--ray-address: the sb3_ppo, distill and torchrl recipe(s) {local} train on "
                             "local workers only (--workers); pick DQN recipes with --recipes")
    started = time.perf_counter()
    cells_rows, summaries, verdicts = [], [], {}
    goal_noise = float(study.goal.get("noise", 0.1))
    for arena in study.arenas:
        if arenas and arena.name not in arenas:
            continue
        for recipe in study.recipes:
            if not recipe.runs_in(arena.name) or not chosen(recipes, arena.name, recipe.name):
                continue
            runs = out / "runs" / arena.name / recipe.runs_name
            train_recipe(study, recipe, arena, runs, workers, log, ray_address)
            tables = out / "tables" / arena.name / recipe.name
            layouts = {
                layout: table_cells(study, recipe, arena, runs, layout, tables / layout, log)
                for layout in (TRAIN_LAYOUT, *arena.held_out)
            }
            for layout, cells in layouts.items():
                for estimate in estimate_cells(cells, None):
                    c = estimate.cell
                    low, high = map(float, np.quantile(estimate.resampled, [0.025, 0.975]))
                    cells_rows.append(
                        {
                            "recipe": recipe.name,
                            "arena": arena.name,
                            "layout": layout,
                            "train_agents": c.train_agents,
                            "run_agents": c.run_agents,
                            "noise": c.noise,
                            "success": f"{estimate.success:.4f}",
                            "ci_low": f"{low:.4f}",
                            "ci_high": f"{high:.4f}",
                            "networks": c.networks,
                        }
                    )
            held = [e for layout in arena.held_out for e in estimate_cells(layouts[layout], None)]
            rows = summary_rows(
                recipe.name, arena.name, estimate_cells(layouts[TRAIN_LAYOUT], None), held, goal_noise
            )
            summaries += rows
            verdicts[recipe.name, arena.name] = goal_verdict(rows, study.goal)

    write_bytes(out / "scaling.csv", csv_table(SCALING_COLUMNS, cells_rows))
    write_bytes(
        out / "summary.csv",
        csv_table(
            SUMMARY_COLUMNS + ("goal",), [r | {"goal": verdicts[r["recipe"], r["arena"]]} for r in summaries]
        ),
    )
    return ScalingResults(cells_rows, summaries, verdicts, time.perf_counter() - started)


def stage_walls(study: ScalingStudy, out: Path, pairs) -> dict[tuple[str, str], dict]:
    """{(recipe, arena): training s, tables s, the highest load average} from the timings.json
    files train_recipe and table_cells keep."""
    walls = {}
    for recipe, arena in pairs:
        layouts = [TRAIN_LAYOUT, *next(a for a in study.arenas if a.name == arena).held_out]
        train = read_timings(out / "runs" / arena / recipe)
        tables = [e for layout in layouts for e in read_timings(out / "tables" / arena / recipe / layout)]
        entries = train + tables
        walls[recipe, arena] = {
            "train": sum(e["wall_s"] for e in train if e["command"] == TRAIN_TIMING),
            "tables": sum(e["wall_s"] for e in tables if e["command"] == TABLE_TIMING),
            "load": max([max(e.get("load_1min_start", 0), e.get("load_1min_end", 0)) for e in entries],
                        default=0.0),
        }
    return walls


def evaluate_ppo_cell(runs: list[Path], run_agents: int, noise: float, episodes: int, policy: str,
                      scenario: Scenario, max_steps: int | None = None, seed: int = 0):
    """The TransferCell of teams of `run_agents` sharing each run's policy (one run per seed), as
    training.studies.transfer.evaluate_cell makes a DQN recipe's: its random numbers seeded by (seed,
    trained size, run size, noise), the layouts by `seed`."""
    loaded = [load_policy(run) for run in runs]
    n_trained = loaded[0]["n_agents"]
    sizes = {str(run): p["n_agents"] for run, p in zip(runs, loaded)}
    if len(set(sizes.values())) > 1:
        raise ValueError(f"runs: expected sb3_ppo runs of one team size, got {sizes}")
    observed = BatchedBoxPushing(1, run_agents, scenario=scenario).obs_size
    for run, p in zip(runs, loaded):
        if p["obs_size"] != observed:
            raise ValueError(f"{run}: its policy reads {p['obs_size']} inputs, scenario {scenario.name!r} "
                             f"observes {observed}; play it in the world it was trained in")
    rng = np.random.default_rng([seed, n_trained, run_agents, round(noise * 1000)])
    success = play_policies([p["actor"] for p in loaded], run_agents, noise, episodes, rng, scenario,
                            policy, max_steps, layout_seed=seed)
    per_run = success.reshape(len(runs), episodes).mean(axis=1)
    mean, low, high = bootstrap_interval(per_run)
    return TransferCell(n_trained, run_agents, noise, "kinematic", mean, low, high, episodes, len(runs),
                        tuple(float(v) for v in per_run))
