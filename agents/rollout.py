"""Run a team policy for one episode in each of B envs, with optional action noise."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sim.batched import BatchedBoxPushing
from sim.regions import N_ACTIONS

# A team policy maps (obs (B, D), poses (B, 3)) to actions (B, n).
TeamPolicy = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class EpisodeStats:
    """Per-env results of one episode each."""

    returns: np.ndarray  # (B,) summed shared reward
    success: np.ndarray  # (B,) bool
    contact: np.ndarray  # (B,) bool, the episode touched the obstacle or a wall
    steps: np.ndarray  # (B,) episode length
    trajectories: np.ndarray  # (T + 1, B, 3) poses; rows past an env's end repeat its last pose


def noisy_actions(actions: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Each agent independently takes a uniformly random action with probability `noise`."""
    if not 0.0 <= noise <= 1.0:
        raise ValueError(f"noise: expected a probability in [0, 1], got {noise!r}")
    random_actions = rng.integers(0, N_ACTIONS, size=actions.shape)
    return np.where(rng.random(actions.shape) < noise, random_actions, actions)


def run_episodes(env: BatchedBoxPushing, policy: TeamPolicy, noise: float = 0.0,
                 rng: np.random.Generator | None = None) -> EpisodeStats:
    """One episode per env of `env` (which must auto-reset), from its start pose."""
    if not env.autoreset:
        raise ValueError("env: run_episodes needs an env built with autoreset=True")
    rng = rng if rng is not None else np.random.default_rng(0)
    n = env.n_envs
    obs = env.reset()
    returns = np.zeros(n)
    success = np.zeros(n, dtype=bool)
    contact = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    running = np.ones(n, dtype=bool)
    poses = [env.poses.copy()]
    while running.any():
        actions = noisy_actions(policy(obs, env.poses), noise, rng)
        out = env.step(actions)
        returns += np.where(running, out.reward, 0.0)
        contact |= running & out.contact
        success |= running & out.success
        steps += running
        poses.append(np.where(running[:, None], out.poses, poses[-1]))
        running &= ~(out.terminated | out.truncated)
        obs = out.obs
    return EpisodeStats(returns, success, contact, steps, np.array(poses))
