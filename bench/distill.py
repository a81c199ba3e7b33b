"""Where a distillation run's time goes: the search planner's labels against the networks' fit.

Run: .venv/bin/python bench/distill.py [--recipe distill_dagger_wide] [--steps 20] [--fit-steps 50]

One round of a scaling recipe's distillation (training.distill, the paper's arena), timed in its
two parts on one thread, as a run does: the planner labelling the boxes of every team size 2-12
(`--steps` of the recipe's steps per size, scaled up to a whole round), and `--fit-steps` of the
recipe's Adam steps on an aggregate of a run's size (scaled up to its train_steps). A run is
rounds + 1 such rounds. Run it alone: the figures are wall times.
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from agents.dqn import NetShape, init_params
from agents.planners import SearchTeam
from sim.batched import BatchedBoxPushing
from sim.kernel import agent_observation_size
from training.distill import fit
from training.studies.scaling import load_scaling

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", default="distill_dagger_wide")
    parser.add_argument("--steps", type=int, default=20, help="planner steps timed per team size")
    parser.add_argument("--fit-steps", type=int, default=50, help="Adam steps timed")
    args = parser.parse_args()
    torch.set_num_threads(1)
    study = load_scaling(ROOT / "studies/scaling.toml")
    recipe = next(r for r in study.recipes if r.name == args.recipe)
    settings = recipe.distill()
    arena = next(a for a in study.arenas if a.name == "paper")
    worlds = settings.worlds(recipe.world(arena.train))
    labels = 0
    started = time.perf_counter()
    for m in settings.pool:
        for world, boxes in worlds:
            env = BatchedBoxPushing(boxes, m, scenario=world)
            obs = env.reset(layout_seeds=0, episodes=np.arange(boxes))
            planner = SearchTeam(env, noise=settings.noise, samples=settings.planner_samples, seed=0)
            for _ in range(args.steps):
                obs = env.step(planner.act(obs, env.poses)).obs
                labels += boxes * m
    label_s = (time.perf_counter() - started) * settings.steps / args.steps
    round_labels = labels * settings.steps // args.steps  # a whole round's, from the steps timed
    rounds = settings.rounds + 1
    world = worlds[0][0]
    shape = NetShape(obs_size=agent_observation_size(world), hidden=settings.hidden)
    gen = torch.Generator().manual_seed(0)
    params = init_params(shape, gen, settings.pool_agents)
    optimizer = torch.optim.Adam([params], lr=settings.lr)
    run_labels = round_labels * rounds  # a run's whole aggregate
    x = torch.randn(run_labels, shape.obs_size)
    y = torch.randint(0, shape.n_actions, (run_labels,))
    timed = replace(settings, train_steps=args.fit_steps)
    started = time.perf_counter()
    fit(shape, params, optimizer, x, y, timed, gen)
    fit_s = (time.perf_counter() - started) * settings.train_steps / args.fit_steps
    machine = platform.processor() or platform.machine()
    print(f"{args.recipe} ({machine}, torch {torch.__version__}, 1 thread): "
          f"hidden {settings.hidden}, {settings.train_steps} Adam steps a round, {rounds} rounds")
    print(f"  planner labels: {label_s:7.1f} s a round ({round_labels} agent labels)")
    print(f"  fit:            {fit_s:7.1f} s a round ({settings.train_steps} steps of "
          f"{settings.pool_agents} x {settings.batch}, an aggregate of {run_labels})")
    print(f"  a run: about {rounds * (label_s + fit_s) / 60:.1f} min, the fit "
          f"{fit_s / (label_s + fit_s):.0%} of it (the learner's own play in rounds 1+ not counted)")


if __name__ == "__main__":
    main()
