"""`boxpush compare`: the same action sequences on the kinematic and the pymunk backend.

Three kinds of sequence are recorded, then replayed open loop on both
backends: the scripted team's episode (and a trained run's greedy episode
with `--run`), chosen closed loop on the kinematic backend, and uniformly
random actions, replayed with the episode ending on contact (the paper's
rule) and with `on_contact="continue"`, where the two models part ways.
For each it reports the per-step pose divergence (steps where both
episodes still run), how often the backends agree on contact (per step) and
on the episode's outcome, and it writes `compare.json` and `compare.png`
(both box paths overlaid). Then it runs each policy closed loop on each
backend at 0/10/30/50 % random actions and gives the success rates.

With `--momentum viscous|coulomb` every env uses that ground friction, and a
fourth kind of sequence checks the backends in free space: random 20-step
sequences (the first 20 steps of the random ones) whose kinematic path
touches nothing and keeps `FREE_CLEARANCE` from the obstacle and the walls
after every step.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.policy import load_policy
from agents.rollout import TeamPolicy, noisy_actions, run_episodes
from agents.scripted import ScriptedTeam
from sim.atomic import write_text
from sim.batched import BatchedBoxPushing
from sim.kernel import box_vertices, clearance
from sim.scenario import Scenario, load_scenario
from training.rundir import trained_config

BACKENDS = ("kinematic", "pymunk")
NOISE_LEVELS = (0.0, 0.1, 0.3, 0.5)
OUTCOMES = ("running", "success", "contact", "truncated")
FREE_STEPS = 20  # steps of the free-space sequences
FREE_CLEARANCE = 5.0  # [px] they keep at every step from the obstacle and the walls [assumed]


@dataclass(frozen=True)
class Replay:
    """One backend's run of a fixed action sequence (T, B, n), one episode per env."""

    poses: np.ndarray  # (T + 1, B, 3); rows past an env's end repeat its last pose
    contact: np.ndarray  # (T, B) bool
    alive: np.ndarray  # (T, B) bool, step t belongs to the env's first episode
    outcome: np.ndarray  # (B,) index into OUTCOMES
    end_step: np.ndarray  # (B,) steps in the episode (T when still running)


def record_actions(policy: TeamPolicy, n_agents: int, n_envs: int, physics: str = "kinematic",
                   noise: float = 0.0, seed: int = 0, scenario: Scenario | None = None) -> np.ndarray:
    """(T, B, n) the actions `policy` takes closed loop, until every env's episode ends."""
    env = BatchedBoxPushing(n_envs, n_agents, physics=physics, scenario=scenario)
    rng = np.random.default_rng(seed)
    obs, running, rows = env.reset(), np.ones(n_envs, dtype=bool), []
    while running.any():
        actions = noisy_actions(policy(obs, env.poses), noise, rng)
        out = env.step(actions)
        rows.append(actions)
        running &= ~(out.terminated | out.truncated)
        obs = out.obs
    return np.array(rows)


def replay(physics: str, actions: np.ndarray, scenario: Scenario | None = None) -> Replay:
    """Run `actions` (T, B, n) open loop on one backend."""
    n_steps, n_envs, n_agents = actions.shape
    env = BatchedBoxPushing(n_envs, n_agents, physics=physics, scenario=scenario)
    env.reset()
    poses = [env.poses.copy()]
    contact = np.zeros((n_steps, n_envs), dtype=bool)
    alive = np.zeros_like(contact)
    outcome = np.zeros(n_envs, dtype=np.int64)
    end_step = np.full(n_envs, n_steps)
    running = np.ones(n_envs, dtype=bool)
    for t in range(n_steps):
        out = env.step(actions[t])
        alive[t] = running
        contact[t] = out.contact & running
        poses.append(np.where(running[:, None], out.poses, poses[-1]))
        ended = running & (out.terminated | out.truncated)
        kind = np.where(out.success, 1, np.where(out.truncated, 3, 2))
        outcome[ended] = kind[ended]
        end_step[ended] = t + 1
        running &= ~ended
    return Replay(np.array(poses), contact, alive, outcome, end_step)


def goal_gap(scenario: Scenario, run: Replay) -> float | None:
    running = run.outcome == 0
    if not running.any():
        return None
    reach = box_vertices(scenario, run.poses[-1, running])[..., 0].max(axis=-1)
    return float((scenario.goal.success_x - reach).max())


def divergence(a: Replay, b: Replay, scenario: Scenario) -> dict:
    """Pose divergence and agreement of two replays of one action sequence."""
    both = a.alive & b.alive  # (T, B)
    steps_both = np.vstack([np.ones((1, both.shape[1]), dtype=bool), both])  # + reset pose
    dpos = np.linalg.norm(a.poses[..., :2] - b.poses[..., :2], axis=-1)  # (T + 1, B)
    dang = np.abs((a.poses[..., 2] - b.poses[..., 2] + 180.0) % 360.0 - 180.0)
    dpos, dang = np.where(steps_both, dpos, np.nan), np.where(steps_both, dang, np.nan)
    worst = np.unravel_index(np.nanargmax(dpos), dpos.shape)
    return {
        "episodes": int(both.shape[1]),
        "steps_compared": int(both.sum()),
        "max_position_px": float(np.nanmax(dpos)),
        "max_position_at": {"step": int(worst[0]), "episode": int(worst[1])},
        "max_angle_deg": float(np.nanmax(dang)),
        "mean_position_px": float(np.nanmean(dpos)),
        # Per step, mean over the episodes still running on both backends.
        "per_step_position_px": [float(np.nanmean(row)) if np.isfinite(row).any() else None
                                 for row in dpos],
        "contact_agreement_per_step": float((a.contact == b.contact)[both].mean()),
        "contact_agreement_per_episode": float(
            (a.contact.any(axis=0) == b.contact.any(axis=0)).mean()),
        "success_agreement": float(((a.outcome == 1) == (b.outcome == 1)).mean()),
        "outcome_agreement": float(((a.outcome == b.outcome) & (a.end_step == b.end_step)).mean()),
        "outcomes": {name: {o: int((r.outcome == i).sum()) for i, o in enumerate(OUTCOMES)}
                     for name, r in zip(BACKENDS, (a, b))},
        # [px] how far the box of an episode still running at the end of the
        # sequence is from the goal line, worst episode (None if none runs).
        "running_goal_gap_px": {name: goal_gap(scenario, r) for name, r in zip(BACKENDS, (a, b))},
    }


def with_contact(scenario: Scenario, on_contact: str) -> Scenario:
    """`scenario` where a contact does `on_contact` ("terminate" or "continue")."""
    if scenario.contact.on_contact == on_contact:
        return scenario
    return scenario.overlay({"contact": {"on_contact": on_contact}}, name=f"{scenario.name}+{on_contact}")


def compare_sequence(actions: np.ndarray, scenario: Scenario) -> tuple[dict, dict[str, Replay]]:
    runs = {physics: replay(physics, actions, scenario) for physics in BACKENDS}
    return divergence(*runs.values(), scenario), runs


def free_space_sequences(actions: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The first FREE_STEPS steps of the sequences `actions` (T, B, n) whose kinematic path
    touches nothing and ends every step FREE_CLEARANCE from the obstacle and the walls:
    (FREE_STEPS, B', n)."""
    head = actions[:FREE_STEPS]
    kinematic = replay("kinematic", head, with_contact(scenario, "continue"))
    clear = ((clearance(scenario, kinematic.poses) > FREE_CLEARANCE).all(axis=0)
             & ~kinematic.contact.any(axis=0))
    if not clear.any():
        raise ValueError(f"--random-episodes: none of the {head.shape[1]} random sequences stays "
                         f"{FREE_CLEARANCE} px clear for {FREE_STEPS} steps; pass more")
    return head[:, clear]


def success_rates(make_policy, n_agents: int, episodes: int, seed: int, scenario: Scenario) -> dict:
    """{physics: {noise: success rate}} of one policy run closed loop on each backend."""
    rates = {}
    for physics in BACKENDS:
        env = BatchedBoxPushing(episodes, n_agents, physics=physics, scenario=scenario)
        policy = make_policy(env.scenario)
        rates[physics] = {}
        for noise in NOISE_LEVELS:
            stats = run_episodes(env, policy, noise=noise, rng=np.random.default_rng(seed))
            rates[physics][f"{noise:.0%}"] = float(stats.success.mean())
    return rates


def recorded_scenario(run_dir: str | None) -> Scenario:
    """The scenario the run at `run_dir` was trained in (its config.json), else the paper's."""
    return trained_config(run_dir).scenario if run_dir is not None else load_scenario("paper")


def write_json(path: Path, data: dict) -> None:
    write_text(path, json.dumps(data, indent=1))


def compare_backends(agents: int, episodes: int, random_episodes: int, seed: int, scenario_name: str | None,
                     run: str | None, out_dir: Path) -> tuple[dict, Scenario, list, list]:
    """Replay the scripted (and a trained run's) episode and random action sequences on both
    backends, and both backends' success rates; writes out_dir/compare.json and returns (that
    report, the scenario, the figure's panels, its divergence series)."""
    if episodes < 1 or random_episodes < 1:
        raise ValueError(f"episodes/random_episodes: expected >= 1, got {episodes}/{random_episodes}")
    scenario = load_scenario(scenario_name) if scenario_name else recorded_scenario(run)
    out_dir.mkdir(parents=True, exist_ok=True)
    policies = {"scripted": (agents, lambda world: ScriptedTeam(world, agents).act)}
    if run is not None:
        trained = load_policy(run)
        policies["trained"] = (trained.n_agents, lambda world: trained)
    momentum = scenario.momentum.model
    report: dict = {"agents": agents, "seed": seed, "scenario": scenario.name,
                    "momentum": momentum, "sequences": {}, "success": {}}
    panels, series = [], []
    for name, (n_agents, make) in policies.items():
        actions = record_actions(make(scenario), n_agents, 1, scenario=scenario)
        div, runs = compare_sequence(actions, with_contact(scenario, "terminate"))
        report["sequences"][f"{name} episode"] = div
        panels.append((f"{name} episode ({n_agents} agents), same actions", runs, 0))
        series.append((f"{name} episode", div))
    rng = np.random.default_rng(seed)
    random_actions = rng.integers(0, 6, size=(scenario.episode.max_steps, random_episodes, agents))
    if momentum != "none":
        free = free_space_sequences(random_actions, scenario)
        div, _ = compare_sequence(free, with_contact(scenario, "continue"))
        report["sequences"][f"random {FREE_STEPS}-step sequences in free space"] = div
    for on_contact in ("terminate", "continue"):
        div, runs = compare_sequence(random_actions, with_contact(scenario, on_contact))
        key = f"random actions, on_contact={on_contact}"
        report["sequences"][key] = div
        series.append((key, div))
        if on_contact == "continue":
            episode = div["max_position_at"]["episode"]
            panels.append((f"random actions, continue: episode {episode} (largest divergence)",
                           runs, episode))
    for name, (n_agents, make) in policies.items():
        report["success"][name] = success_rates(make, n_agents, episodes, seed, scenario)
    write_json(out_dir / "compare.json", report)
    return report, scenario, panels, series
