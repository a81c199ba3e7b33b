"""The planners as anchors of the scaling study: the scripted field team and the search team
(agents.planners) played at every run size of a scaling study, in each arena's fixed layout (the
base its training layout varies), its training layout and every held-out layout, at the goal's
noise, under each arena's test protocol (its step cap).

Each cell is `episodes` episodes of the planner, one batched env, the layouts those of layout
seed `seed` (as the study's tables play theirs); its success comes with a 95 % Wilson interval
(the episodes are independent draws; a planner has no seeds to resample). `anchors.csv` holds
one row per planner, arena, layout and run size (ANCHOR_COLUMNS); `timings.json` the wall time.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import tomllib
from tqdm import tqdm

from agents.planners import PLANNERS, make_planner
from agents.rollout import run_episodes
from sim.atomic import write_bytes
from sim.batched import BatchedBoxPushing
from sim.scenario import SCENARIO_DIR, load_scenario
from training.config import capped
from training.stats import wilson_interval
from training.studies.scaling import ScalingStudy
from training.studies.transfer import csv_table
from training.timings import record_timing

ANCHOR_COLUMNS = ("planner", "arena", "layout", "run_agents", "noise", "success", "ci_low", "ci_high",
                  "episodes")
ANCHORS_FILE = "anchors.csv"
MAX_EPISODES = 100_000  # a cell's episodes step in one batched env [assumed]


def check_planners(text: str) -> tuple[str, ...]:
    """--planners 'field,search' -> ('field', 'search'); a ValueError naming the flag."""
    names = tuple(n for n in text.split(",") if n)
    unknown = [n for n in names if n not in PLANNERS]
    if not names or unknown:
        raise ValueError(f"--planners: expected some of {', '.join(PLANNERS)}, got {text!r}")
    return names


def fixed_base(layout: str) -> str | None:
    """The scenario a varied layout draws its episodes around (its `based_on`, the arena's own
    fixed layout: `paper` for `paper_varied`), or None for a layout without a [variation]."""
    if load_scenario(layout).variation.fixed:
        return None
    path = SCENARIO_DIR / f"{layout}.toml"
    return tomllib.loads(path.read_text()).get("based_on") if path.is_file() else None


def arena_layouts(arena) -> tuple[str, ...]:
    """The layouts an arena's planners play: its fixed base, its training layout, its held-out ones."""
    base = fixed_base(arena.train)
    return (*([base] if base else []), arena.train, *arena.held_out)


def planner_cell(planner: str, scenario, run_agents: int, noise: float, episodes: int, seed: int) -> dict:
    """One cell: the planner's success over `episodes` episodes with its Wilson interval."""
    env = BatchedBoxPushing(episodes, run_agents, scenario=scenario)
    stats = run_episodes(env, make_planner(planner, env, noise, seed), noise=noise,
                         rng=np.random.default_rng([seed, run_agents, round(noise * 1000)]), layout_seed=seed)
    won = int(stats.success.sum())
    low, high = wilson_interval(won, episodes)
    return {"run_agents": run_agents, "noise": noise, "success": f"{won / episodes:.4f}",
            "ci_low": f"{low:.4f}", "ci_high": f"{high:.4f}", "episodes": episodes}


def run_anchors(study: ScalingStudy, planners: tuple[str, ...], episodes: int, out: Path, seed: int = 0,
                arenas: tuple[str, ...] = ()) -> Path:
    """Every planner at every run size in every (picked) arena's layouts; writes out/anchors.csv."""
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"--episodes: expected an integer in 1..{MAX_EPISODES}, got {episodes}")
    noise = float(study.goal.get("noise", 0.1))
    jobs = [(p, a, layout) for a in study.arenas if not arenas or a.name in arenas
            for layout in arena_layouts(a) for p in planners]
    rows, started = [], time.perf_counter()
    with tqdm(total=len(jobs) * len(study.run_sizes), unit="cell", desc="anchors") as bar:
        for planner, arena, layout in jobs:
            scenario = capped(load_scenario(layout), arena.eval.get("max_steps"))
            for m in study.run_sizes:
                bar.set_postfix_str(f"{planner} {arena.name}/{layout} {m} agents")
                cell = planner_cell(planner, scenario, m, noise, episodes, seed)
                rows.append({"planner": planner, "arena": arena.name, "layout": layout, **cell})
                bar.update()
    out.mkdir(parents=True, exist_ok=True)
    write_bytes(out / ANCHORS_FILE, csv_table(ANCHOR_COLUMNS, rows))
    record_timing(out, "anchors", time.perf_counter() - started, planners=list(planners), episodes=episodes,
                  cells=len(rows), seed=seed)
    return out / ANCHORS_FILE


def evaluate_planner(planner: str, scenario: str, run_sizes: list[int], noises: list[float], episodes: int,
                     out: Path, seed: int = 0, max_steps: int | None = None) -> str:
    """`boxpush evaluate --planner NAME`: the planner's team at every run size and noise level in
    `scenario`, as `evaluate` plays a sweep's networks; writes out/anchors.csv (ANCHOR_COLUMNS, the
    arena named by the scenario) and returns its table as text."""
    check_planners(planner)
    if not 1 <= episodes <= MAX_EPISODES:
        raise ValueError(f"--episodes: expected an integer in 1..{MAX_EPISODES}, got {episodes}")
    world = capped(load_scenario(scenario), max_steps)
    rows, started = [], time.perf_counter()
    with tqdm(total=len(run_sizes) * len(noises), unit="cell", desc=f"planner {planner}") as bar:
        for m in run_sizes:
            for noise in noises:
                bar.set_postfix_str(f"{m} agents, noise {noise:.0%}")
                cell = planner_cell(planner, world, m, noise, episodes, seed)
                rows.append({"planner": planner, "arena": world.name, "layout": world.name, **cell})
                bar.update()
    out.mkdir(parents=True, exist_ok=True)
    write_bytes(out / ANCHORS_FILE, csv_table(ANCHOR_COLUMNS, rows))
    record_timing(out, "evaluate --planner", time.perf_counter() - started, planner=planner, cells=len(rows),
                  episodes=episodes, seed=seed)
    lines = [f"planner {planner} in {world.name}, {episodes} episodes per cell (success %, 95 % Wilson):"]
    percent = {key: [100 * float(r[key]) for r in rows] for key in ("success", "ci_low", "ci_high")}
    lines += [f"  {r['run_agents']:>2} agents, noise {float(r['noise']):.0%}: {percent['success'][i]:.1f} "
              f"[{percent['ci_low'][i]:.1f}, {percent['ci_high'][i]:.1f}]" for i, r in enumerate(rows)]
    return "\n".join(lines + [f"wrote {out / ANCHORS_FILE}"])
