"""Planner distillation: behaviour cloning of the search planner into per-agent networks, then
DAgger rounds on the learner's own states (Ross, Gordon & Bagnell 2011), over a pool of team sizes.

Each run trains `pool_agents` networks (12 for the pool 2-12), each its own parameters, all of
one shape (agents.dqn's dueling network: its argmax is the action, so a distilled run is played,
rendered and evaluated like a trained DQN run). At execution each agent runs its network on its
own input, the team's observation with its index (sensor.observe_agent_index); which composition
the planner would choose is a function of what that input holds (the pose, the nearest obstacle,
the team size: sensor.observe_pose and observe_team_size), and the agent's part of it a function
of its index: the planner puts agent 0 on the lowest region (agents.scripted.counts_to_actions).

Round 0 plays the planner's own moves; every later round plays the learner's (each team of m
drawn from the networks, as the transfer evaluation draws them). In every round, at every step,
the planner labels the state the env is in with its joint choice, each agent's input with its
own part of it, and the round's labels join the aggregate; after each round every network
trains on the whole aggregate (cross-entropy of its Q values as logits, its own minibatches).
Both play under the action noise the evaluation uses (each agent a random region with
probability `noise`), which is also the noise the planner plans under.

Training layouts: episode 10**6 onwards of the run's seed (sim.layouts), so that no training
layout is one of the evaluation's (episodes 0..eval_episodes-1 of seed 0).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from agents.dqn import NetShape, cross_entropy_and_gradient, greedy_actions, init_params
from agents.planners import SearchTeam
from agents.rollout import noisy_actions
from sim.atomic import write_text
from sim.batched import BatchedBoxPushing
from sim.kernel import agent_observation_size, with_agent_index
from sim.scenario import Scenario, load_scenario
from training.config import settings_table
from training.rundir import write_networks
from training.sweep import train_seed_runs

# The sections of a scenario that make its layouts (second_layouts may differ in these alone).
LAYOUT_SECTIONS = ("name", "description", "obstacle", "variation", "start")
FIRST_EPISODE = 10**6  # the training layouts' first episode index: none of the evaluation's
DISTILL_FILE = "distill.json"  # the settings, the aggregate's size and each round's agreement


@dataclass(frozen=True)
class DistillSettings:
    """A distillation run's settings (a scaling recipe's `settings` table)."""

    pool_min: int = 2  # the smallest team of the pool; the largest is pool_agents
    pool_agents: int = 12  # networks trained, the largest team
    rounds: int = 3  # DAgger rounds after the planner's own round 0 (Ross et al.: a few)
    envs: int = 8  # boxes per team size and round
    steps: int = 100  # steps each round plays per team size (episodes restart)
    hidden: int = 64  # hidden units of each network (the DQN's 16 cannot hold the planner's choice)
    train_steps: int = 1000  # gradient steps of every network after each round
    batch: int = 512
    lr: float = 3e-3
    noise: float = 0.1  # the action noise the rounds play and the planner plans under
    # Noise draws per candidate move of the labelling planner: fewer than the anchor's 32
    # (agents.planners.SAMPLES), for time; the anchors in docs/results/scaling/anchors use 32.
    planner_samples: int = 16
    # The half-widths [px] of the obstacle's place in the training layouts, instead of the
    # arena's training scenario's (variation.obstacle_x, obstacle_y); 0: the arena's. A wider
    # range shows the one obstacle in more places relative to the box, never two obstacles.
    train_obstacle_x: float = 0.0
    train_obstacle_y: float = 0.0
    # A scenario (sim/scenarios) whose layouts half of each round's boxes play, the other half
    # the arena's training layouts: other obstacles (two, say) in the same arena, read with the
    # recipe's sensor; "": the arena's layouts alone.
    second_layouts: str = ""

    def __post_init__(self) -> None:
        for name in ("pool_min", "pool_agents", "envs", "steps", "hidden", "train_steps", "batch",
                     "planner_samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"distill settings: {name}: expected an integer >= 1, got {value!r}")
        if isinstance(self.rounds, bool) or not isinstance(self.rounds, int) or self.rounds < 0:
            raise ValueError(f"distill settings: rounds: expected an integer >= 0, got {self.rounds!r}")
        if not 2 <= self.pool_min <= self.pool_agents <= 12:
            raise ValueError(f"distill settings: pool_min, pool_agents: expected 2 <= pool_min <= "
                             f"pool_agents <= 12 (the planner's sizes), got {self.pool_min}, "
                             f"{self.pool_agents}")
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ValueError(f"distill settings: lr: expected a number > 0, got {self.lr!r}")
        for name in ("train_obstacle_x", "train_obstacle_y"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                raise ValueError(f"distill settings: {name}: expected a number of px >= 0, got {value!r}")
        if not isinstance(self.second_layouts, str):
            raise ValueError(f"distill settings: second_layouts: expected a scenario name, got "
                             f"{self.second_layouts!r}")
        if self.second_layouts and self.envs < 2:
            raise ValueError(f"distill settings: envs: expected >= 2 with second_layouts (half of the "
                             f"boxes play each), got {self.envs}")
        if not (isinstance(self.noise, (int, float)) and 0.0 <= self.noise <= 1.0):
            raise ValueError(f"distill settings: noise: expected a probability in [0, 1], got {self.noise!r}")

    @property
    def pool(self) -> range:
        return range(self.pool_min, self.pool_agents + 1)

    def training_world(self, scenario: Scenario) -> Scenario:
        """`scenario` with the obstacle's training range of these settings (where one is set)."""
        wider = {name: float(value) for name, value in (("obstacle_x", self.train_obstacle_x),
                                                          ("obstacle_y", self.train_obstacle_y)) if value}
        if not wider:
            return scenario
        return scenario.overlay({"variation": wider}, name=f"{scenario.name}+obstacle_range")

    def worlds(self, scenario: Scenario) -> list[tuple[Scenario, int]]:
        """(scenario, boxes) that each round plays per team size: the training world
        (`training_world`) with every box, or with second_layouts half of them there and half in
        that scenario, read with this training world's sensor; a ValueError naming the section
        where the second scenario's task differs from the training world's."""
        world = self.training_world(scenario)
        if not self.second_layouts:
            return [(world, self.envs)]
        ours = world.to_dict()
        try:
            second = load_scenario(self.second_layouts).overlay({"sensor": ours["sensor"]},
                                                                name=f"{self.second_layouts}+sensor")
        except ValueError as err:
            raise ValueError(f"distill settings: second_layouts: {err}") from None
        theirs = second.to_dict()
        for section in sorted(set(ours) | set(theirs)):
            if section not in LAYOUT_SECTIONS and ours.get(section) != theirs.get(section):
                raise ValueError(f"distill settings: second_layouts: {self.second_layouts!r}'s {section} "
                                 f"differs from the training scenario {world.name!r}'s (expected the same "
                                 "arena and task in other layouts)")
        half = self.envs // 2
        return [(world, self.envs - half), (second, half)]


def distill_settings(settings: dict, where: str) -> DistillSettings:
    """DistillSettings from a settings table; a ValueError naming `where` and the key."""
    return settings_table(DistillSettings, settings, where)


def check_world(scenario: Scenario, where: str) -> None:
    """A team of the pool 2-12 (distilled or TorchRL) reads its index, the team size and the pose:
    a ValueError naming the sensor field otherwise (the planner's choice, and a role in a team of
    any size, is not a function of the 9-number state)."""
    sensor = scenario.sensor
    for name in ("observe_agent_index", "observe_team_size", "observe_pose"):
        if not getattr(sensor, name):
            raise ValueError(f"{where}: sensor.{name}: expected true (an agent of the pool acts on its "
                             "own index, the team size and the pose the planner reads)")
    if scenario.momentum.model != "none":
        raise ValueError(f"{where}: momentum.model: expected 'none' (the planner's forward model), got "
                         f"{scenario.momentum.model!r}")


def team_inputs(obs: np.ndarray, n_agents: int) -> np.ndarray:
    """(M, B, D + 1) each of the M agents' own input: the team's observation (B, D) and its index."""
    stacked = np.broadcast_to(obs, (n_agents,) + obs.shape)
    return with_agent_index(stacked, np.arange(n_agents)[:, None])


def learner_actions(shape: NetShape, params: torch.Tensor, members: np.ndarray,
                    inputs: np.ndarray) -> np.ndarray:
    """(B, M) each agent's greedy action: agent j on network members[j] and its own input
    inputs[j] (M, B, D) alone."""
    with torch.no_grad():
        acts = greedy_actions(shape, params[torch.from_numpy(members)], torch.from_numpy(inputs))
    return acts.T.numpy().astype(np.int64)


def distill_run(settings: DistillSettings, scenario: Scenario, seed: int, out: Path) -> dict:
    """Train one distilled run into `out` (networks.pt, config.json, distill.json); returns
    distill.json's record, each round's labels, loss, agreement with the planner and success."""
    check_world(scenario, f"distill run {out}")
    worlds = settings.worlds(scenario)
    scenario = worlds[0][0]  # the arena's training world: what config.json records
    torch.set_num_threads(1)
    rng = np.random.default_rng([seed, 7])
    gen = torch.Generator().manual_seed(seed)
    shape = NetShape(obs_size=agent_observation_size(scenario), hidden=settings.hidden)
    k = settings.pool_agents
    params = init_params(shape, gen, k)
    optimizer = torch.optim.Adam([params], lr=settings.lr)
    inputs: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    record = {"settings": asdict(settings), "seed": seed, "rounds": []}
    episode = FIRST_EPISODE
    started = time.perf_counter()
    for round_ in range(settings.rounds + 1):
        agree, seen, successes, episodes = 0, 0, 0, 0
        for m in settings.pool:
            for world, boxes in worlds:
                env = BatchedBoxPushing(boxes, m, scenario=world)
                obs = env.reset(layout_seeds=seed, episodes=episode + np.arange(boxes))
                episode += 10 * boxes * settings.steps  # room for every restart of this batch
                planner = SearchTeam(env, noise=settings.noise, samples=settings.planner_samples,
                                     seed=int(rng.integers(2**62)))
                members = rng.permutation(k)[:m]
                for _ in range(settings.steps):
                    x = team_inputs(obs, m)
                    target = planner.act(obs, env.poses)  # (B, M) the planner's part for each agent
                    if round_ == 0:
                        control = target
                    else:
                        control = learner_actions(shape, params, members, x)
                        agree += int((control == target).sum())
                        seen += control.size
                    inputs.append(x.reshape(-1, x.shape[-1]).copy())
                    labels.append(target.T.reshape(-1).copy())
                    out_step = env.step(noisy_actions(control, settings.noise, rng))
                    successes += int(out_step.success.sum())
                    episodes += int((out_step.terminated | out_step.truncated).sum())
                    obs = out_step.obs
        x_all = torch.from_numpy(np.concatenate(inputs))
        y_all = torch.from_numpy(np.concatenate(labels))
        loss = fit(shape, params, optimizer, x_all, y_all, settings, gen)
        entry = {"round": round_, "labels": int(len(y_all)), "loss": round(loss, 4),
                 "agreement": round(agree / seen, 4) if seen else None,
                 "success_per_episode": round(successes / max(episodes, 1), 4),
                 "wall_s": round(time.perf_counter() - started, 1)}
        record["rounds"].append(entry)
    record["success"] = record["rounds"][-1]["success_per_episode"]  # the last round's, under noise
    write_networks(out, scenario, seed, shape, params,
                   (settings.pool_min, settings.pool_agents))
    write_text(out / DISTILL_FILE, json.dumps(record, indent=1) + "\n")
    return record


def fit(shape: NetShape, params: torch.Tensor, optimizer, x: torch.Tensor, y: torch.Tensor,
        settings: DistillSettings, gen: torch.Generator) -> float:
    """`train_steps` Adam steps (torch.optim.Adam on the hand-written gradient) of every network
    on its own minibatches of (x, y), the cross-entropy of its Q values as logits; the last step's
    mean loss."""
    k, n = params.shape[0], len(y)
    loss = torch.tensor(0.0)
    for _ in range(settings.train_steps):
        rows = torch.randint(0, n, (k, min(settings.batch, n)), generator=gen)
        loss, params.grad = cross_entropy_and_gradient(shape, params, x[rows], y[rows])
        optimizer.step()
    return float(loss)


def distill_grid(settings: DistillSettings, scenario: Scenario, seeds: list[int], runs: Path, workers: int,
                 log=print) -> int:
    """Distil every seed not yet finished in runs/n{pool_agents}_s{seed} (training.sweep.train_seed_runs)."""
    return train_seed_runs(distill_run, DISTILL_FILE, settings, scenario, seeds, runs, settings.pool_agents,
                           workers, log, f"distill ({settings.rounds} DAgger rounds)")
