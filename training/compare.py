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

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.rollout import TeamPolicy, noisy_actions, run_episodes
from agents.scripted import ScriptedTeam
from sim.atomic import atomic_path, check_writable_dir, write_text
from sim.batched import BatchedBoxPushing
from sim.kernel import box_vertices, clearance
from sim.scenario import Scenario, load_scenario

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


def plot(path: Path, scenario: Scenario, panels: list[tuple[str, dict[str, Replay], int]],
         divergences: list[tuple[str, dict]]) -> None:
    """PNG: each panel overlays both backends' box paths of one episode; the last, divergence."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"kinematic": "tab:blue", "pymunk": "tab:orange"}
    styles = {"kinematic": {"lw": 3.0, "alpha": 0.6}, "pymunk": {"lw": 1.2, "ls": "--"}}
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(5.2 * (len(panels) + 1), 4.4))
    for ax, (title, runs, episode) in zip(axes, panels):
        for spot in scenario.obstacles:
            ax.add_patch(plt.Circle((spot.x, spot.y), spot.radius, color="tab:red"))
        ax.axvline(scenario.goal.success_x, color="tab:green", lw=1, ls="--")
        for physics, run in runs.items():
            last = int(run.end_step[episode])
            path_xy = run.poses[: last + 1, episode]
            ax.plot(path_xy[:, 0], path_xy[:, 1], color=colours[physics], label=physics,
                    **styles[physics])
            every = max(1, last // 8)
            for pose in path_xy[::every].tolist() + [path_xy[-1].tolist()]:
                corners = box_vertices(scenario, np.array(pose))
                ax.fill(corners[:, 0], corners[:, 1], fill=False, ec=colours[physics], lw=0.6,
                        alpha=0.6)
        w, h = scenario.arena.width, scenario.arena.height
        for x0, y0, x1, y1 in scenario.arena.walls:
            ax.plot([x0, x1], [y0, y1], color="k", lw=1.5)
        ax.set_xlim(-80, w + 80)
        ax.set_ylim(-80, h + 80)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8, loc="lower right")
    ax = axes[-1]
    for name, div in divergences:
        series = np.array([np.nan if v is None else v for v in div["per_step_position_px"]])
        ax.semilogy(np.maximum(series, 1e-16), label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("mean position divergence [px]")
    ax.set_title("kinematic vs pymunk, same actions", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def recorded_scenario(run_dir: str | None) -> Scenario:
    """The scenario the run at `run_dir` was trained in (its config.json), else the paper's."""
    if run_dir is None or not (Path(run_dir) / "config.json").exists():
        return load_scenario("paper")
    from training.run_config import read_train_config

    return read_train_config(Path(run_dir) / "config.json").scenario


def write_json(path: Path, data: dict) -> None:
    write_text(path, json.dumps(data, indent=1))


def compare_main(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    if args.episodes < 1 or args.random_episodes < 1:
        raise ValueError(f"episodes/random_episodes: expected >= 1, got "
                         f"{args.episodes}/{args.random_episodes}")
    out_dir = check_writable_dir(args.out, "--out")
    scenario = load_scenario(args.scenario) if args.scenario else recorded_scenario(args.run_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    policies = {"scripted": (args.agents, lambda world: ScriptedTeam(world, args.agents).act)}
    if args.run_dir is not None:
        from agents.policy import load_policy

        trained = load_policy(args.run_dir)
        policies["trained"] = (trained.n_agents, lambda world: trained)
    momentum = scenario.momentum.model
    report: dict = {"agents": args.agents, "seed": args.seed, "scenario": scenario.name,
                    "momentum": momentum, "sequences": {}, "success": {}}
    panels, series = [], []
    for name, (n_agents, make) in policies.items():
        actions = record_actions(make(scenario), n_agents, 1, scenario=scenario)
        div, runs = compare_sequence(actions, with_contact(scenario, "terminate"))
        report["sequences"][f"{name} episode"] = div
        panels.append((f"{name} episode ({n_agents} agents), same actions", runs, 0))
        series.append((f"{name} episode", div))
    rng = np.random.default_rng(args.seed)
    random_actions = rng.integers(0, 6, size=(scenario.episode.max_steps, args.random_episodes, args.agents))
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
        report["success"][name] = success_rates(make, n_agents, args.episodes, args.seed, scenario)
    write_json(out_dir / "compare.json", report)
    plot(out_dir / "compare.png", scenario, panels, series)
    print_report(report, args.episodes)
    print(f"wrote {out_dir / 'compare.json'} and {out_dir / 'compare.png'} "
          f"[{time.perf_counter() - started:.1f} s]")
    return 0


def print_report(report: dict, episodes: int) -> None:
    for key, div in report["sequences"].items():
        print(f"{key} ({div['episodes']} episodes, {div['steps_compared']} steps on both):")
        at = div["max_position_at"]
        print(f"  pose divergence: max {div['max_position_px']:.3g} px (step {at['step']}, "
              f"episode {at['episode']}), max {div['max_angle_deg']:.3g} deg, "
              f"mean {div['mean_position_px']:.3g} px")
        print(f"  agreement: contact {div['contact_agreement_per_step']:.1%} of steps, "
              f"{div['contact_agreement_per_episode']:.1%} of episodes; success "
              f"{div['success_agreement']:.1%}; outcome and length {div['outcome_agreement']:.1%}")
        print("  outcomes: " + "; ".join(
            f"{b} " + ", ".join(f"{o} {n}" for o, n in c.items() if n)
            for b, c in div["outcomes"].items()))
        for b, gap in div["running_goal_gap_px"].items():
            if gap is not None:
                print(f"  {b}: an episode still running when the sequence ends is "
                      f"{gap:.3g} px short of the goal line")
    for name, rates in report["success"].items():
        print(f"{name} success rate over {episodes} episodes, by random-action rate:")
        print("  " + " " * 10 + "".join(f"{noise:>8}" for noise in rates[BACKENDS[0]]))
        for physics, row in rates.items():
            print(f"  {physics:<10}" + "".join(f"{v:>8.1%}" for v in row.values()))


def add_compare_parser(commands: argparse._SubParsersAction) -> None:
    """Register `boxpush compare`."""
    cmd = commands.add_parser("compare", help="kinematic vs pymunk on the same action sequences",
                              description=__doc__)
    cmd.add_argument("--agents", type=int, default=4, help="team size (default 4)")
    cmd.add_argument("--episodes", type=int, default=1000,
                     help="episodes per backend and noise level for the success rates (default 1000)")
    cmd.add_argument("--random-episodes", type=int, default=200,
                     help="random action sequences replayed on both backends (default 200)")
    cmd.add_argument("--seed", type=int, default=0, help="seed of the random actions and noise")
    cmd.add_argument("--scenario", default=None, metavar="NAME|PATH",
                     help="the world on both backends (docs/scenarios.md; default: the --run's, "
                          "else paper)")
    cmd.add_argument("--run", dest="run_dir", default=None, metavar="DIR",
                     help="a trained run directory (agents.policy.load_policy) to compare too")
    cmd.add_argument("--out", default="runs/compare", help="folder for compare.json/png")
    cmd.set_defaults(run=compare_main)
