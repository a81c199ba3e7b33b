"""The RL clients on boxpush: SB3 PPO on the team view, and TorchRL's rollout throughput.

Run: .venv/bin/python bench/clients.py [--timesteps 50000] [--rollout-steps 5000]
(needs the interop extra: pip install -e ".[interop]").

- SB3 PPO (defaults but `n_steps=256`, seed 0) on boxpush/BoxPush-v0 with 4
  envs (`make_vec_env`, the README's snippet) for --timesteps steps: wall
  time, SB3's training success rate over its last 100 episodes, and the
  final policy played greedily (deterministic=True) for one episode. The
  task has no randomness (every episode starts at the same pose), so one
  greedy episode is the policy's whole outcome.
- TorchRL: `PettingZooWrapper` over `sim.parallel_env(n_agents=4)`, random
  actions, `rollout(N, break_when_any_done=False)`: env steps/s, beside the
  plain PettingZoo env on the same number of random steps.
Torch runs on one thread (a small MLP; more threads contend for the cores).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch

import sim

N_AGENTS = 4


def sb3_ppo(timesteps: int, seed: int = 0) -> dict:
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    vec_env = make_vec_env(sim.ENV_ID, n_envs=4, seed=seed, env_kwargs={"n_agents": N_AGENTS})
    model = PPO("MlpPolicy", vec_env, n_steps=256, seed=seed, verbose=0)
    started = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    wall_s = time.perf_counter() - started
    # SB3 keeps the last 100 episodes' info["is_success"]; Monitor counts every episode.
    training_success = float(np.mean(model.ep_success_buffer)) if model.ep_success_buffer else float("nan")
    episodes = sum(len(lengths) for lengths in vec_env.env_method("get_episode_lengths"))

    env = sim.BoxPushTeamEnv(n_agents=N_AGENTS)
    obs, _ = env.reset(seed=seed)
    episode_return, steps = 0.0, 0
    for _ in range(env.team.scenario.episode.max_steps):  # the env truncates at max_steps
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        episode_return += reward
        steps += 1
        if terminated or truncated:
            break
    return {"wall_s": wall_s, "timesteps": model.num_timesteps, "training_success": training_success,
            "last_episodes": len(model.ep_success_buffer), "episodes": episodes,
            "greedy_success": info["is_success"], "greedy_contact": info["contact"],
            "greedy_steps": steps, "greedy_return": episode_return}


def torchrl_steps_per_s(n_steps: int) -> float:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(env=sim.parallel_env(n_agents=N_AGENTS), use_mask=False)
    env.set_seed(0)
    started = time.perf_counter()
    rollout = env.rollout(n_steps, break_when_any_done=False)
    elapsed = time.perf_counter() - started
    assert rollout.batch_size == (n_steps,)
    return n_steps / elapsed


def pettingzoo_steps_per_s(n_steps: int, seed: int = 0) -> float:
    env = sim.parallel_env(n_agents=N_AGENTS)
    actions = np.random.default_rng(seed).integers(0, 6, size=(n_steps, N_AGENTS))
    env.reset(seed=seed)
    started = time.perf_counter()
    for row in actions:
        if not env.agents:
            env.reset()
        env.step(dict(zip(env.possible_agents, row.tolist())))
    return n_steps / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=50_000, help="SB3 PPO training steps")
    parser.add_argument("--rollout-steps", type=int, default=5_000, help="TorchRL rollout length")
    args = parser.parse_args()
    torch.set_num_threads(1)
    import stable_baselines3
    import torchrl

    print(f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"stable-baselines3 {stable_baselines3.__version__}, torchrl {torchrl.__version__}")
    ppo = sb3_ppo(args.timesteps)
    print(f"SB3 PPO, 4 envs x {N_AGENTS} agents, {ppo['timesteps']} steps: {ppo['wall_s']:.1f} s "
          f"({ppo['timesteps'] / ppo['wall_s']:,.0f} steps/s); training success over the last "
          f"{ppo['last_episodes']} of {ppo['episodes']} episodes {ppo['training_success']:.0%}")
    print(f"  final greedy policy: success {ppo['greedy_success']}, contact {ppo['greedy_contact']}, "
          f"{ppo['greedy_steps']} steps, return {ppo['greedy_return']:.1f}")
    print(f"TorchRL PettingZooWrapper rollout, random actions: "
          f"{torchrl_steps_per_s(args.rollout_steps):,.0f} steps/s "
          f"(plain PettingZoo env: {pettingzoo_steps_per_s(args.rollout_steps):,.0f} steps/s)")


if __name__ == "__main__":
    main()
