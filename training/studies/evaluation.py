"""`boxpush evaluate`'s work: a sweep directory's networks played into the transfer tables of
Tables 2-4 (training.studies.transfer), checked before the first episode, timed and written; and
`boxpush scripted`'s, a planner's success summarised (agents.planners)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from agents.planners import make_planner
from agents.policy import load_networks
from agents.rollout import run_episodes
from sim.batched import BatchedBoxPushing
from sim.scenario import load_scenario
from training.config import capped
from training.rundir import RUN_NAME, arena_mismatch, check_networks, discover_runs, trained_config
from training.studies.transfer import (
    EvalOptions,
    evaluate_cell,
    load_paper_results,
    top_file,
    write_evaluation,
)
from training.timings import read_timings, record_timing

# Most episodes per network set that `evaluate` plays at once [assumed]: all of a cell's
# episodes step in one batch, so this bounds its memory (100x the paper's 1000).
MAX_EVALUATE_EPISODES = 100_000
TRANSFER_FILES = ("transfer.csv", "transfer.md", "transfer_summary.md", "transfer_per_seed.csv")
TOP_FILES = "transfer_top*.csv"  # a top-k selection's table, one per k (training.studies.transfer.top_file)
MAX_SCRIPTED_EPISODES = 100_000  # all episodes step in one batched env [assumed]


@dataclass(frozen=True)
class Evaluation:
    """What `boxpush evaluate` plays: every trained size of a sweep directory at each run size and
    noise, `episodes` per seed and cell; `top` keeps each cell's `top` best seeds as well."""
    run_sizes: list[int]
    noises: list[float]
    physics: str
    episodes: int
    seed: int
    options: EvalOptions
    top: int | None
    select: str  # the --select text, kept in timings.json
    scenario: str | None  # None: the world the runs were trained in


def refuse_results(out: Path, names: tuple[str, ...], force: bool, flag: str = "--out") -> None:
    """A ValueError if `out` holds one of the result files `names` and `force` is off."""
    held = [name for name in names if (out / name).exists()]
    if held and not force:
        raise ValueError(f"{flag}: {out} already holds {', '.join(held)}; pass --force to replace "
                         f"{'them' if len(held) > 1 else 'it'}, or choose another {flag}")


def check_observation(runs: dict[int, list[Path]], scenario) -> None:
    """A ValueError unless every run's networks take the observation `scenario` gives."""
    for paths in runs.values():
        for run in paths:
            problem = load_networks(run).observation_mismatch(scenario, f"{run}'s networks")
            if problem:
                raise ValueError(f"--scenario: {problem}")


def check_max_steps(max_steps: int | None) -> None:
    """A ValueError unless a scenario takes `max_steps` as its episode cap (its own rule)."""
    if max_steps is not None:
        try:
            capped(load_scenario(None), max_steps)
        except ValueError as err:
            raise ValueError(f"--max-steps: expected a step count a scenario takes ({err})") from None


def evaluate_sweep(sweep_dir: str | Path, out: Path, plan: Evaluation, force: bool) -> str:
    """Check the sweep directory, its runs and `out` before the first episode, play every cell, write
    the tables into `out` and time them there; returns the line `boxpush evaluate` prints."""
    held_tops = tuple(sorted(p.name for p in out.glob(TOP_FILES))) if out.is_dir() else ()
    refuse_results(out, TRANSFER_FILES + held_tops, force)
    read_timings(out)  # a broken timings.json fails now, not after the evaluation
    if not Path(sweep_dir).is_dir():
        raise ValueError(f"sweep_dir: {str(sweep_dir)!r} is not a directory")
    runs = discover_runs(sweep_dir, needs="networks.pt")
    if not runs:
        raise ValueError(f"sweep_dir: no finished runs (n{{N}}_s{{seed}}/networks.pt) in {sweep_dir}")
    check_networks(runs)
    top = plan.top
    if top is not None:
        short = {n: len(paths) for n, paths in runs.items() if len(paths) < top}
        if short:
            raise ValueError(f"--select: top:{top} keeps {top} seeds of each trained size, but "
                             + ", ".join(f"size {n} has {k}" for n, k in short.items())
                             + f" in {sweep_dir}")
    scenario = None if plan.scenario is None else load_scenario(plan.scenario)  # None: the runs' own
    if scenario is not None:
        check_observation(runs, scenario)
    for paths in runs.values():  # refused before any cell is played
        nets = load_networks(paths[0])
        for m in plan.run_sizes:
            nets.check_team_size(m, "--run-agents")
        problems = [arena_mismatch(trained_config(run).scenario, scenario) for run in paths
                    if scenario is not None]
        if any(problems):
            raise ValueError(f"--scenario {next(p for p in problems if p)}")
    cells = []
    grid = [(n, m, p) for n in runs for m in plan.run_sizes for p in plan.noises]
    started = time.perf_counter()
    with tqdm(grid, unit="cell", desc="transfer") as bar:
        for n, m, p in bar:
            bar.set_postfix_str(f"train {n} -> run {m}, noise {p:.0%}")
            cells.append(evaluate_cell(runs[n], m, p, plan.physics, plan.episodes, seed=plan.seed,
                                       options=plan.options, scenario=scenario))
    options = plan.options
    cap = "the scenario's episode.max_steps" if options.max_steps is None else str(options.max_steps)
    protocol = (f"{plan.episodes} episodes per seed and cell on {plan.physics}, assignment "
                f"{options.assignment}, extra members {options.extra_members}, episodes capped at {cap} "
                f"steps, evaluation seed {plan.seed}"
                + ("" if scenario is None else f", scenario {scenario.name}")
                + ("" if options.actions == "greedy" else ", actions drawn from the softmax of the outputs")
                + ".")
    seeds = {n: [int(RUN_NAME.match(path.name)[2]) for path in paths] for n, paths in runs.items()}
    written = write_evaluation(cells, out, load_paper_results(), top, protocol, seeds)
    for stale in sorted(set(held_tops) - {path.name for path in written}):
        # Only under --force (refused otherwise): a table of another selection no longer matches.
        (out / stale).unlink()
    wall = time.perf_counter() - started
    record_timing(out, "evaluate", wall, physics=plan.physics, cells=len(cells),
                  episodes=plan.episodes, sweep_dir=str(sweep_dir), assignment=options.assignment,
                  extra_members=options.extra_members,
                  max_steps=options.max_steps, select=plan.select,
                  **({} if scenario is None else {"scenario": scenario.name}),
                  **({} if options.actions == "greedy" else {"actions": options.actions}))
    return (f"evaluate: {len(cells)} cells x {plan.episodes} episodes x up to "
            f"{max(len(v) for v in runs.values())} networks on {plan.physics} in {wall:.0f} s "
            f"-> {out / 'transfer.csv'}" + ("" if top is None else f", {out / top_file(top)}"))


def scripted_summary(agents: int, episodes: int, physics: str, scenario: str | None, noise: float,
                     seed: int, planner: str = "field") -> str:
    """`boxpush scripted`: a planner's episodes (agents.planners), all stepped in one batched env,
    summarised."""
    env = BatchedBoxPushing(episodes, agents, physics=physics, scenario=scenario)
    policy = make_planner(planner, env, noise, seed)
    started = time.perf_counter()
    stats = run_episodes(env, policy, noise=noise, rng=np.random.default_rng(seed))
    wall = time.perf_counter() - started
    won = stats.success
    mean_won = f"{stats.returns[won].mean():.1f}" if won.any() else "n/a"
    return (f"{'scripted' if planner == 'field' else planner + ' planner'} policy, {agents} agents, {physics}, scenario {env.scenario.name}, "
            f"noise {noise:.0%}, "
            f"{episodes} episodes: success {won.mean():.1%}, contact {stats.contact.mean():.1%}, "
            f"mean return {stats.returns.mean():.1f} (successful: {mean_won}), "
            f"mean steps {stats.steps.mean():.1f} [{wall:.2f} s]")
