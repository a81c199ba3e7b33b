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
                 rng: np.random.Generator | None = None, compact: bool = False,
                 on_keep: Callable[[np.ndarray], None] | None = None, layout_seed: int = 0,
                 layout_episodes: np.ndarray | None = None) -> EpisodeStats:
    """One episode per env of `env` (which must auto-reset), from its start pose; in a scenario
    with a [variation], env b plays the layout of episode layout_episodes[b] (default b) of
    `layout_seed` (sim.layouts).

    With `compact`, once half the envs of the batch have finished, the batch
    keeps only the running ones (`env.keep`), so the cost follows the summed
    episode lengths rather than the longest episode times B. The policy then
    sees the kept rows only; `on_keep(rows)` tells it which rows of the
    previous batch were kept, in order, for a policy whose actions depend on
    which env a row is. Compacting changes how many random numbers each step
    draws, so a seed gives other (equally valid) noise than without it.
    """
    if not env.autoreset:
        raise ValueError("env: run_episodes needs an env built with autoreset=True")
    rng = rng if rng is not None else np.random.default_rng(0)
    n = env.n_envs
    obs = env.reset(layout_seeds=layout_seed,
                    episodes=np.arange(n) if layout_episodes is None else layout_episodes)
    returns = np.zeros(n)
    success = np.zeros(n, dtype=bool)
    contact = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    running = np.ones(n, dtype=bool)
    rows = np.arange(n)  # the original env of each row of the (compacted) batch
    last = env.poses.copy()
    poses = [last.copy()]
    while running.any():
        actions = noisy_actions(policy(obs, env.poses), noise, rng)
        out = env.step(actions)
        live = running[rows]
        returns[rows] += np.where(live, out.reward, 0.0)
        contact[rows] |= live & out.contact
        success[rows] |= live & out.success
        steps[rows] += live
        last[rows] = np.where(live[:, None], out.poses, last[rows])
        poses.append(last.copy())
        running[rows] = live & ~(out.terminated | out.truncated)
        obs = out.obs
        if compact and running.any() and 2 * running[rows].sum() <= rows.size:
            kept = np.flatnonzero(running[rows])
            env.keep(kept)
            rows, obs = rows[kept], obs[kept]
            if on_keep is not None:
                on_keep(kept)
    return EpisodeStats(returns, success, contact, steps, np.array(poses))
