"""Recorded rollouts: a team's episodes as `render.recording.Recording`s.

They live in training/, not render/: recording a rollout runs a policy
(agents.rollout's noise) and reads a run directory, while render/ only
draws what was recorded (render imports sim alone). `boxpush render`
(training.cli.render) and `boxpush report` (training.reports.report) record
with these; the trainer records its own episodes with `render.recording.Recorder`.
"""

from __future__ import annotations

import os

import numpy as np

from agents.policy import load_policy
from agents.rollout import TeamPolicy, noisy_actions
from render.recording import Recorder, Recording
from sim.batched import BatchedBoxPushing
from sim.scenario import Scenario
from training.rundir import trained_config


def record_episodes(env: BatchedBoxPushing, policy: TeamPolicy, noise: float = 0.0,
                    rng: np.random.Generator | None = None, meta: dict | None = None
                    ) -> list[Recording]:
    """One recorded episode per env of `env` (auto-reset), from its start pose, in env order.

    The loop of `agents.rollout.run_episodes`: the same policy, noise and
    rng calls, so the same seed gives the same episodes.
    """
    if not env.autoreset:
        raise ValueError("env: record_episodes needs an env built with autoreset=True")
    rng = rng if rng is not None else np.random.default_rng(0)
    obs = env.reset()
    recorder = Recorder(env, meta=meta)
    recorder.start()
    done: dict[int, Recording] = {}
    while len(done) < env.n_envs:
        actions = noisy_actions(policy(obs, env.poses), noise, rng)
        out = env.step(actions)
        for rec in recorder.add(actions, out):
            env_index = rec.meta["env"]
            done.setdefault(env_index, rec)
            # The env keeps running (auto-reset); its next episode is not wanted.
            recorder.stop(env_index)
        obs = out.obs
    return [done[e] for e in range(env.n_envs)]


def trained_world(run_dir: str | os.PathLike) -> tuple[str, Scenario]:
    """(physics, scenario) a run was trained with, from its config.json; the paper's kinematic
    world for a run without one."""
    config = trained_config(run_dir)
    return config.physics, config.scenario


def record_run(run_dir: str | os.PathLike, episodes: int = 1, noise: float = 0.0,
               seed: int = 0) -> list[Recording]:
    """`episodes` recorded episodes of a run's team (its final networks, greedy unless `noise`)
    in the world it was trained in, in one batched env; the noise draws from `seed`."""
    policy = load_policy(run_dir)
    physics, scenario = trained_world(run_dir)
    meta = {"policy": str(run_dir), "noise": noise, "seed": seed, "physics": physics,
            "scenario": scenario.name}
    env = BatchedBoxPushing(episodes, policy.n_agents, physics=physics, scenario=scenario)
    return record_episodes(env, policy, noise, np.random.default_rng(seed), meta=meta)
