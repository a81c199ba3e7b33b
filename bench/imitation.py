"""How closely a distilled team imitates the search planner, per team size, against the planner's
agreement with itself.

Run: .venv/bin/python bench/imitation.py RUN_DIR [--scenario S] [--sizes 2,4,8,12] [--steps 60]

The distilled networks of RUN_DIR (training.distill) play `--boxes` boxes of the scenario (default:
the run's own training scenario; a file or a shipped name, read with the run's sensor) for
`--steps` steps at each team size, under the action noise the planner plans under. At every state
they visit, two search planners with other noise seeds label each agent's part of their joint
choice (agents.planners.SearchTeam, the labels' `planner_samples`). Printed per size: the share of
agent labels where the networks' action equals the first planner's (the learner's agreement,
distill.json's `agreement`), and where the two planners agree. Where the planner picks label i
with probability p_i at a state, the two agree with probability sum p_i^2 <= max p_i, the
agreement of a learner that always plays the planner's most frequent label: a learner below the
planner's own line underfits its labels rather than meeting their noise. Layouts: those of seed
97, none of a run's training layouts (its own seed's) or evaluation layouts (seed 0).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.planners import SearchTeam
from agents.policy import load_networks
from agents.rollout import noisy_actions
from sim.batched import BatchedBoxPushing
from sim.scenario import load_scenario
from training.distill import DISTILL_FILE, learner_actions, team_inputs
from training.rundir import runs_scenario

LAYOUT_SEED = 97


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a distilled run's directory (networks.pt, distill.json)")
    parser.add_argument("--scenario", default=None, help="default: the run's training scenario")
    parser.add_argument("--sizes", default="2,4,8,12")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--boxes", type=int, default=8)
    args = parser.parse_args()
    nets = load_networks(args.run)
    world = runs_scenario([Path(args.run)])
    if args.scenario:
        world = load_scenario(args.scenario).overlay({"sensor": world.to_dict()["sensor"]},
                                                     name=f"{args.scenario}+sensor")
    settings = json.loads((Path(args.run) / DISTILL_FILE).read_text())["settings"]
    noise, samples = settings["noise"], settings["planner_samples"]
    rng = np.random.default_rng(0)
    print(f"{args.run} in {world.name}: {args.boxes} boxes x {args.steps} steps per size, noise {noise}, "
          f"{samples} noise draws per candidate")
    for m in (int(v) for v in args.sizes.split(",")):
        env = BatchedBoxPushing(args.boxes, m, scenario=world)
        obs = env.reset(layout_seeds=LAYOUT_SEED, episodes=np.arange(args.boxes))
        first = SearchTeam(env, noise=noise, samples=samples, seed=1)
        second = SearchTeam(env, noise=noise, samples=samples, seed=2)
        members = np.arange(m)
        learner = itself = seen = 0
        for _ in range(args.steps):
            label, again = first.act(obs, env.poses), second.act(obs, env.poses)
            acts = learner_actions(nets.shape, nets.params, members, team_inputs(obs, m))
            learner += int((acts == label).sum())
            itself += int((label == again).sum())
            seen += label.size
            obs = env.step(noisy_actions(acts, noise, rng)).obs
        print(f"  {m:2d} agents: learner agrees with the planner {learner / seen:.3f}, the planner with "
              f"itself {itself / seen:.3f} ({seen} agent labels)")


if __name__ == "__main__":
    main()
