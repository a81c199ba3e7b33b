"""The deepest overlap of the pymunk box with the obstacle or a wall, at any substep of random steps.

Run: .venv/bin/python bench/overlap.py [--starts 3000] [--seed 0] [--near-wall-end]

Each start is a random pose clear of everything (the distribution of tests/test_pymunk.py's
tunnelling search: near the obstacle, the left wall, the top or bottom wall, or anywhere), or with
`--near-wall-end` one beside the floor's open end (x 530-600, y 30-60, heading 80-100 deg), where
the floor ends inside the box's extent. From it, 4 steps of 1-12 agents, half of them all on one
region (the fastest corner motion), in the paper's scenario with pymunk's continue mode. Printed:
the deepest overlap (`sim.pymunk_dynamics.penetration`, the kernel's separating-axis depth) over
every substep and over the poses at the ends of steps, and the start and pushes that reached the
deepest.
"""

from __future__ import annotations

import argparse

import numpy as np

from sim.kernel import clearance
from sim.pymunk_dynamics import PymunkDynamics, penetration
from sim.scenario import load_scenario

STEPS_PER_START = 4


def random_start(rng: np.random.Generator, near_wall_end: bool) -> np.ndarray:
    if near_wall_end:
        return np.array([rng.uniform(530, 600), rng.uniform(30, 60), rng.uniform(80, 100)])
    x, y = [(rng.uniform(180, 420), rng.uniform(120, 360)), (rng.uniform(30, 160), rng.uniform(30, 450)),
            (rng.uniform(30, 570), rng.choice([rng.uniform(30, 160), rng.uniform(320, 450)])),
            (rng.uniform(40, 560), rng.uniform(40, 440))][rng.integers(4)]
    return np.array([x, y, rng.uniform(0, 360)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=3000, help="random starts (those in contact are skipped)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--near-wall-end", action="store_true", help="start beside the floor's open end")
    args = parser.parse_args()
    scenario = load_scenario("paper")
    rng = np.random.default_rng(args.seed)
    deepest_substep = deepest_end = 0.0
    deepest_at, contacts, steps = None, 0, 0
    for _ in range(args.starts):
        start = random_start(rng, args.near_wall_end)
        if clearance(scenario, start[None])[0] <= 0:
            continue
        dynamics = PymunkDynamics(scenario, 1)
        dynamics.reset(start[None])
        for _ in range(STEPS_PER_START):
            team = rng.integers(1, 13)
            actions = rng.integers(0, 6, team) if rng.random() < 0.5 else np.full(team, rng.integers(0, 6))
            trace = [[]]
            out = dynamics.step(np.bincount(actions, minlength=6)[None], trace)
            steps += 1
            contacts += bool(out.obstacle_contact[0] | out.wall_contact[0])
            substeps = np.array(trace[0])
            substeps[:, 2] = np.rad2deg(substeps[:, 2])
            depth = penetration(scenario, substeps).max()
            deepest_end = max(deepest_end, penetration(scenario, out.poses)[0])
            if depth > deepest_substep:
                deepest_substep, deepest_at = depth, (start.round(3).tolist(), actions.tolist())
    where = f"; deepest from start {deepest_at[0]} with actions {deepest_at[1]}" if deepest_at else ""
    print(f"{steps} steps ({contacts} in contact): deepest overlap {deepest_substep:.3f} px at a substep, "
          f"{deepest_end:.3f} px at a step's end{where}")


if __name__ == "__main__":
    main()
