"""Env throughput: steps/s of BoxPushingEnv and box-steps/s of the batched env.

Run: .venv/bin/python bench/env.py [--physics kinematic|pymunk] [--scenario paper] [--repeats 3]
With pymunk, --substeps sets the scenario's pymunk.substeps (default: the scenario's).
--json prints the figures as one JSON object instead.
Actions are uniformly random (the trainer's regime while epsilon is high:
many contacts and auto-resets). Each figure is the best of --repeats runs, with
their median beside it (`..._median` in --json): this project's machines swing by 2x
within minutes, and a run of 1000 boxes lasts a tenth of a second. From
sim.batched.THREADED_MIN_BOXES boxes a step runs on all of Numba's threads; B = 1000
is also measured on one (a pool's worker's step).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numba
import numpy as np

from sim import BatchedBoxPushing, BoxPushingEnv, Scenario, load_scenario
from training.timings import measured_on


def single_env_steps_per_s(physics: str, scenario: Scenario, n_steps: int, seed: int = 0) -> float:
    env = BoxPushingEnv(n_agents=4, physics=physics, scenario=scenario)
    actions = np.random.default_rng(seed).integers(0, 6, size=(n_steps, 4))
    names = env.possible_agents
    env.reset(seed=seed)
    started = time.perf_counter()
    for row in actions:
        if not env.agents:
            env.reset()
        env.step(dict(zip(names, row.tolist())))
    return n_steps / (time.perf_counter() - started)


def batched_box_steps_per_s(physics: str, scenario: Scenario, n_envs: int, n_steps: int,
                            seed: int = 0) -> float:
    env = BatchedBoxPushing(n_envs, 4, physics=physics, scenario=scenario)
    actions = np.random.default_rng(seed).integers(0, 6, size=(n_steps, n_envs, 4))
    env.reset()
    started = time.perf_counter()
    for row in actions:
        env.step(row)
    return n_steps * n_envs / (time.perf_counter() - started)


def best_and_median(name: str, samples: list[float]) -> dict[str, float]:
    """{name: the best sample, name_median: their median}."""
    return {name: max(samples), f"{name}_median": statistics.median(samples)}


def cpu_model() -> str:
    """The processor's name (figures differ by 1.5x between this project's machines), else the
    architecture."""
    try:
        with open("/proc/cpuinfo") as info:
            return next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--physics", default="kinematic")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="paper", help="a scenario name or .toml path")
    parser.add_argument("--substeps", type=int, default=None, help="pymunk substeps per step")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if args.substeps is not None:
        scenario = scenario.overlay({"pymunk": {"substeps": args.substeps}}, name=scenario.name)
    config = ""
    if args.physics == "pymunk":
        config = f", {scenario.pymunk.substeps} substeps of {scenario.pymunk.dt:.4g} s"
    where = measured_on()  # before the timed work loads the machine
    BatchedBoxPushing(1, 4, physics=args.physics, scenario=scenario).reset()  # compiled before timing
    figures = best_and_median("single_env_steps_per_s", [
        single_env_steps_per_s(args.physics, scenario, 20_000) for _ in range(args.repeats)])
    for n_envs, n_steps in ((1, 5_000), (100, 1_000), (1000, 300)):
        figures |= best_and_median(f"batched_{n_envs}_box_steps_per_s", [
            batched_box_steps_per_s(args.physics, scenario, n_envs, n_steps) for _ in range(args.repeats)])
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    figures |= best_and_median("batched_1000_one_thread_box_steps_per_s", [
        batched_box_steps_per_s(args.physics, scenario, 1000, 300) for _ in range(args.repeats)])
    numba.set_num_threads(threads)
    machine = f"{cpu_model()}, numpy {np.__version__}, numba {numba.__version__}"
    if args.json:
        print(json.dumps({"physics": args.physics, "scenario": scenario.name, **where,
                          "cpu": machine, "threads": threads, "repeats": args.repeats, **figures}))
        return
    print(f"# {args.physics}{config}, scenario {scenario.name}, 4 agents, random actions, best of "
          f"{args.repeats} (and their median); {machine}")

    def median(name: str) -> str:
        return f"median {figures[f'{name}_median']:,.0f}"

    print(f"single env (PettingZoo API): {figures['single_env_steps_per_s']:>12,.0f} steps/s "
          f"({median('single_env_steps_per_s')})")
    for n_envs in (1, 100, 1000):
        name = f"batched_{n_envs}_box_steps_per_s"
        best = figures[name]
        print(f"batched, B = {n_envs:>4}:         {best:>12,.0f} box-steps/s ({1e6 / best:.2f} us each; "
              f"{median(name)})")
    best = figures["batched_1000_one_thread_box_steps_per_s"]
    print(f"batched, B = 1000, one thread: {best:>12,.0f} box-steps/s ({1e6 / best:.2f} us each; "
          f"{median('batched_1000_one_thread_box_steps_per_s')}; {threads} threads above)")


if __name__ == "__main__":
    main()
