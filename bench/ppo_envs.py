"""The sb3_ppo recipe's PPO on two vector envs of the same agents: SuperSuit's PettingZoo-to-vector
path and training.ppo's TeamVecEnv (one BatchedBoxPushing), in one call.

Run: .venv/bin/python bench/ppo_envs.py [--box-steps 16384] [--agents 4] [--boxes 64]
(needs the interop extra). Both learn the recipe's PPO (training.ppo.build_ppo: 128 steps per
env, 4 minibatches, 4 epochs) for the same box steps (ours seeded 0; SuperSuit's env takes no
seed) in the paper's scenario (no [variation]: SuperSuit's copies have no layout seeds to give);
figures in agent-steps/s, SB3's
own count, with the 1-minute load average, since the two share whatever else runs.
"""

from __future__ import annotations

import argparse
import os
import time

import torch

import sim
from sim.scenario import load_scenario
from training.ppo import PPOSettings, build_ppo, team_vec_env


def supersuit_env(boxes: int, agents: int):
    import supersuit as ss

    agents_env = ss.pettingzoo_env_to_vec_env_v1(sim.parallel_env(n_agents=agents))
    return ss.concat_vec_envs_v1(agents_env, boxes, num_cpus=1, base_class="stable_baselines3")


def rate(env, settings: PPOSettings, agents: int, seed: int | None) -> float:
    model = build_ppo(settings, env, seed)
    started = time.perf_counter()
    model.learn(settings.box_steps * agents)
    return model.num_timesteps / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--box-steps", type=int, default=16384)
    parser.add_argument("--agents", type=int, default=4)
    parser.add_argument("--boxes", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(1)
    settings = PPOSettings(box_steps=args.box_steps, boxes=args.boxes)
    load = os.getloadavg()[0]
    ours = rate(team_vec_env(args.boxes, args.agents, load_scenario("paper")), settings, args.agents, 0)
    theirs = rate(supersuit_env(args.boxes, args.agents), settings, args.agents, None)
    print(f"PPO, {args.boxes} boxes x {args.agents} agents, {args.box_steps:,} box steps (load {load:.2f} "
          f"at the start, {os.getloadavg()[0]:.2f} at the end):")
    print(f"  TeamVecEnv (training.ppo):       {ours:10,.0f} agent-steps/s")
    print(f"  SuperSuit's vector path:         {theirs:10,.0f} agent-steps/s")
    print(f"  TeamVecEnv / SuperSuit:          {ours / theirs:10.1f}x")


if __name__ == "__main__":
    main()
