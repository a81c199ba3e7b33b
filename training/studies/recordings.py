"""Recorded rollouts: a team's episodes as `render.recording.Recording`s.

They live in training/, not render/: recording a rollout runs a policy
(agents.rollout's noise) and reads a run directory, while render/ only
draws what was recorded (render imports sim alone). `boxpush render`
(training.cli.render) and `boxpush report` (training.reports.report) record
with these; the trainer records its own episodes with `render.recording.Recorder`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from agents.planners import make_planner
from agents.policy import GreedyTeam, load_networks, load_policy
from agents.rollout import TeamPolicy, noisy_actions
from render.recording import Recorder, Recording
from sim.atomic import is_temp_file
from sim.batched import BatchedBoxPushing
from sim.scenario import Scenario, load_scenario
from training.rundir import RUN_NAME, trained_config

DEFAULT_AGENTS = 4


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


def team_policy(policy_name: str | None, run_dir: str | None, agents: int | None, scenario):
    """(make, team size) of the run directory's team or a planner (`scripted`, the field team,
    which plays `scenario`; `search`, agents.planners), where make(env, noise, seed) gives the
    team policy for the envs it plays (the search plans in them, under their noise)."""
    if policy_name in ("scripted", "search"):
        if run_dir is not None:
            raise ValueError(f"run_dir: give either a run directory ({run_dir!r}) "
                             f"or --policy {policy_name}, not both")
        n_agents = DEFAULT_AGENTS if agents is None else agents
        planner = "field" if policy_name == "scripted" else policy_name
        return (lambda env, noise, seed: make_planner(planner, env, noise, seed)), n_agents
    if run_dir is None:
        raise ValueError("expected a run directory, or --policy scripted")
    if not Path(run_dir).is_dir():
        raise ValueError(f"run_dir: {run_dir!r} is not a directory")
    networks = load_networks(run_dir)
    # A run's team acts as trained: its own size, on the observation it learnt from; networks
    # trained as a pool of team sizes play any size of it (members 0..m-1).
    n_agents = networks.n_agents
    named = RUN_NAME.match(Path(run_dir).resolve().name)
    if named and int(named[1]) != n_agents:
        raise ValueError(f"run_dir: {run_dir} holds {n_agents} agents' networks, but its name "
                         f"says {named[1]}")
    if agents is not None and agents != n_agents:
        if networks.team_sizes is None:
            raise ValueError(f"--agents: the run {run_dir} has {n_agents} agents, got {agents}; "
                             "a run renders its own team")
        networks.check_team_size(agents, "--agents")
        n_agents = agents
    policy = GreedyTeam(networks, range(n_agents))
    return (lambda env, noise, seed: policy), n_agents


def rollout_world(run_dir: str | None, policy_name: str | None, physics_name: str | None,
                  scenario_name: str | None) -> tuple[str, Scenario]:
    """(physics, scenario) of the rollout: those a run was trained with (its config.json; the
    paper's kinematic world for the scripted team), or the ones a flag gives."""
    physics, scenario = "kinematic", load_scenario("paper")
    if run_dir is not None and policy_name is None:
        physics, scenario = trained_world(run_dir)
    if physics_name is not None:
        physics = physics_name
    if scenario_name is not None:
        scenario = load_scenario(scenario_name)
    return physics, scenario


def load_recordings(directory: str | Path) -> list[Recording]:
    """Every recording (.npz) in `directory`; a ValueError naming --recordings when there is none."""
    # Hidden temp files of writes a killed run left are no recordings (sim.atomic).
    files = sorted(f for f in Path(directory).glob("*.npz") if not is_temp_file(f))
    if not files:
        raise ValueError(f"--recordings: no .npz recordings in {str(directory)!r}")
    return [Recording.load(f) for f in files]


def rollouts(make, n_agents: int, episodes: int, physics: str, scenario: Scenario, noise: float,
             seed: int, meta: dict) -> list[Recording]:
    """`episodes` recorded episodes of the team `make` gives (`team_policy`), stepped together in
    one batched env."""
    env = BatchedBoxPushing(episodes, n_agents, physics=physics, scenario=scenario)
    return record_episodes(env, make(env, noise, seed), noise, np.random.default_rng(seed), meta=meta)
