"""Env throughput: steps/s of BoxPushingEnv and box-steps/s of the batched env.

Run: .venv/bin/python bench/env.py [--physics kinematic|pymunk] [--repeats 3]
With pymunk, --substeps sets layout.pymunk_substeps (default: the layout's).
Actions are uniformly random (the trainer's regime while epsilon is high:
many contacts and auto-resets). Each figure is the best of --repeats runs.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from sim import BatchedBoxPushing, BoxPushingEnv


def single_env_steps_per_s(physics: str, n_steps: int, seed: int = 0, **overrides) -> float:
    env = BoxPushingEnv(n_agents=4, physics=physics, **overrides)
    actions = np.random.default_rng(seed).integers(0, 6, size=(n_steps, 4))
    names = env.possible_agents
    env.reset(seed=seed)
    started = time.perf_counter()
    for row in actions:
        if not env.agents:
            env.reset()
        env.step(dict(zip(names, row.tolist())))
    return n_steps / (time.perf_counter() - started)


def batched_box_steps_per_s(physics: str, n_envs: int, n_steps: int, seed: int = 0,
                            **overrides) -> float:
    env = BatchedBoxPushing(n_envs, 4, physics=physics, **overrides)
    actions = np.random.default_rng(seed).integers(0, 6, size=(n_steps, n_envs, 4))
    env.reset()
    started = time.perf_counter()
    for row in actions:
        env.step(row)
    return n_steps * n_envs / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--physics", default="kinematic")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--substeps", type=int, default=None, help="pymunk substeps per step")
    args = parser.parse_args()
    overrides = {} if args.substeps is None else {"pymunk_substeps": args.substeps}
    config = ""
    if args.physics == "pymunk":
        from sim.layout import Layout

        lay = Layout(**overrides)
        config = f", {lay.pymunk_substeps} substeps of {lay.pymunk_dt:.4g} s"
    print(f"# {args.physics}{config}, 4 agents, random actions, best of {args.repeats}; "
          f"{platform.processor() or platform.machine()}, numpy {np.__version__}")
    best = max(single_env_steps_per_s(args.physics, 20_000, **overrides)
               for _ in range(args.repeats))
    print(f"single env (PettingZoo API): {best:>12,.0f} steps/s")
    for n_envs, n_steps in ((1, 5_000), (100, 1_000), (1000, 300)):
        best = max(batched_box_steps_per_s(args.physics, n_envs, n_steps, **overrides)
                   for _ in range(args.repeats))
        print(f"batched, B = {n_envs:>4}:         {best:>12,.0f} box-steps/s "
              f"({1e6 / best:.2f} us each)")


if __name__ == "__main__":
    main()
