"""The `sb3_ppo` recipe of the scaling study: Stable-Baselines3 PPO, one policy shared by the agents.

The baseline people reach for: every agent of every box is one SB3 env, and one PPO
policy acts for all of them, as SuperSuit's PettingZoo-to-vector path sets it up
(`pettingzoo_env_to_vec_env_v1`, then `concat_vec_envs_v1`; examples/supersuit_sb3.py). Here
the boxes of a run step together in one BatchedBoxPushing behind SB3's VecEnv interface
(`TeamVecEnv`): the same envs, observations, shared reward and episode ends as SuperSuit's
path (tests/test_ppo.py compares them step by step), twice as fast under the same PPO
(bench/ppo_envs.py), seeded (SuperSuit's vector env has no seed()), and with SB3's
`TimeLimit.truncated` on a timeout, which SuperSuit's path does not set (so SB3 would take a
timeout there for a terminal state and not bootstrap it; docs/assumptions.md).

A run is trained in one call and written at its end (`policy.pt`, `ppo_config.json`,
`metrics.csv`, all or none): a killed run restarts from its first step, which costs one run's
time (1-3 minutes here), and a finished one is skipped. The evaluation needs no SB3: `policy.pt`
holds the actor's weights, and `action_logits` computes SB3's action distribution with torch.

Every agent of a box observes the same state (the paper's 9 sensor values of the box, Sec. 3.2),
so a shared policy gives every agent the same distribution: sampled, the agents of a team
spread over the regions as the distribution says; greedy, the whole team pushes one region.
The study evaluates both (`eval_policy`), declared in studies/scaling.toml before results.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces

from agents.rollout import run_episodes
from sim.atomic import write_files
from sim.batched import BatchedBoxPushing
from sim.env import observation_space_of
from sim.regions import N_ACTIONS
from sim.scenario import Scenario, scenario_from_dict
from training.config import capped, settings_table
from training.sweep import start_worker

POLICY_FILE = "policy.pt"
# A run's settings: not config.json, which every DQN tool reads as a TrainConfig.
SETTINGS_FILE = "ppo_config.json"
POLICY_FORMAT = 1  # policy.pt's layout; a file of another format is refused, naming both
METRICS_COLUMNS = ("timesteps", "episodes", "success_rate", "mean_return")
EVAL_POLICIES = ("sampled", "greedy")
# Layout seeds of the training boxes (sim.layouts): box b of seed s draws its episodes from
# TRAIN_LAYOUT_BASE * (s + 1) + b, apart from the evaluation's layout seed 0 and its neighbours.
TRAIN_LAYOUT_BASE = 100_000


@dataclass(frozen=True)
class PPOSettings:
    """A PPO run's settings: SB3's defaults but for the rollout shape, which fits many envs
    (CleanRL's ppo.py: 128 steps per env, the rollout in 4 minibatches, 4 epochs)."""

    # Box steps of a run (SB3's total_timesteps is this times the team size: it counts a step of
    # every agent); 262,144 = 32 rollouts of 64 boxes x 128 steps.
    box_steps: int = 262_144
    boxes: int = 64  # boxes stepped together; the run has boxes x agents SB3 envs
    n_steps: int = 128  # steps per env and rollout
    minibatches: int = 4  # the rollout cut into this many minibatches per epoch
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ent_coef: float = 0.0
    eval_policy: str = "sampled"  # how a trained policy acts in the transfer tables (EVAL_POLICIES)

    def __post_init__(self) -> None:
        for name in ("box_steps", "boxes", "n_steps", "minibatches", "n_epochs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"sb3_ppo.{name}: expected an integer >= 1, got {value!r}")
        for name, low, high in (("learning_rate", 0.0, 1.0), ("gamma", 0.0, 1.0), ("ent_coef", 0.0, 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ValueError(f"sb3_ppo.{name}: expected a number in [{low}, {high}], got {value!r}")
        if self.box_steps % (self.boxes * self.n_steps):
            raise ValueError(f"sb3_ppo.box_steps: expected a multiple of boxes x n_steps "
                             f"({self.boxes} x {self.n_steps}: whole rollouts), got {self.box_steps}")
        if self.boxes * self.n_steps < 2 * self.minibatches:
            raise ValueError(f"sb3_ppo.minibatches: expected at most boxes x n_steps / 2 "
                             f"({self.boxes * self.n_steps // 2}: minibatches of 2 or more), "
                             f"got {self.minibatches}")
        if self.eval_policy not in EVAL_POLICIES:
            raise ValueError(f"sb3_ppo.eval_policy: expected one of {EVAL_POLICIES}, "
                             f"got {self.eval_policy!r}")

    def training(self) -> dict:
        """The settings that make a run (all but eval_policy): two recipes that differ only in
        how they evaluate play the same runs."""
        return {k: v for k, v in asdict(self).items() if k != "eval_policy"}


def ppo_settings(settings: dict, where: str) -> PPOSettings:
    """PPOSettings from a recipe's settings table; a ValueError naming `where` and the key."""
    return settings_table(PPOSettings, settings, where, "sb3_ppo setting(s)")


@functools.cache  # one class: every TeamVecEnv is an instance of the same type
def _vec_env_class():
    from stable_baselines3.common.vec_env import VecEnv

    class TeamVecEnv(VecEnv):
        """`boxes` boxes of `n_agents` agents as boxes x n_agents SB3 envs, box-major (env
        b * n + i is agent i of box b), as SuperSuit's concatenated copies order them. Each
        agent observes its box's state and receives its box's shared reward; an episode ends
        for all agents of a box at once, and the box starts its next one (autoreset), with
        SB3's `terminal_observation` and `TimeLimit.truncated` in the ending step's infos."""

        def __init__(self, boxes: int, n_agents: int, scenario: Scenario) -> None:
            self.env = BatchedBoxPushing(boxes, n_agents, scenario=scenario)
            self.n_agents = n_agents
            self.render_mode = None  # SB3's VecEnv asks its envs for one; these draw nothing
            super().__init__(boxes * n_agents, observation_space_of(self.env.scenario),
                             spaces.Discrete(N_ACTIONS))
            self.layout_seed = 0
            self.episode_returns = np.zeros(boxes)
            self.finished: list[tuple[bool, float]] = []  # (success, return) of each ended episode
            self._actions: np.ndarray | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            self.layout_seed = TRAIN_LAYOUT_BASE * (0 if seed is None else seed + 1)
            return [seed] * self.num_envs

        def reset(self) -> np.ndarray:
            boxes = self.env.n_envs
            obs = self.env.reset(layout_seeds=self.layout_seed + np.arange(boxes), episodes=0)
            self.episode_returns[:] = 0.0
            return np.repeat(obs, self.n_agents, axis=0)

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.asarray(actions).reshape(self.env.n_envs, self.n_agents)

        def step_wait(self):
            out = self.env.step(self._actions)
            n = self.n_agents
            self.episode_returns += out.reward
            ended = out.terminated | out.truncated
            infos = [{} for _ in range(self.num_envs)]
            for b in np.flatnonzero(ended):
                self.finished.append((bool(out.success[b]), float(self.episode_returns[b])))
                self.episode_returns[b] = 0.0
                timeout = bool(out.truncated[b] and not out.terminated[b])
                for i in range(b * n, (b + 1) * n):
                    infos[i] = {"terminal_observation": out.final_obs[b], "TimeLimit.truncated": timeout,
                                "is_success": bool(out.success[b])}
            return (np.repeat(out.obs, n, axis=0), np.repeat(out.reward, n).astype(np.float32),
                    np.repeat(ended, n), infos)

        def close(self) -> None:
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))

        def set_attr(self, attr_name, value, indices=None) -> None:
            setattr(self, attr_name, value)

        def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
            raise AttributeError(f"TeamVecEnv: no per-env method {method_name!r}")

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(list(self._get_indices(indices)))

    return TeamVecEnv


def team_vec_env(boxes: int, n_agents: int, scenario: Scenario):
    """A TeamVecEnv (SB3's VecEnv) of `boxes` boxes of `n_agents` agents in `scenario`."""
    return _vec_env_class()(boxes, n_agents, scenario)


def build_ppo(settings: PPOSettings, env, seed: int | None):
    """SB3's PPO with its MlpPolicy (64 x 64 tanh actor and critic) on `env`; seed None for an
    env that cannot be seeded (SuperSuit's vector env has no seed(): bench/ppo_envs.py)."""
    from stable_baselines3 import PPO

    rollout = settings.n_steps * env.num_envs
    return PPO("MlpPolicy", env, n_steps=settings.n_steps, batch_size=rollout // settings.minibatches,
               n_epochs=settings.n_epochs, learning_rate=settings.learning_rate, gamma=settings.gamma,
               ent_coef=settings.ent_coef, seed=seed, device="cpu", verbose=0)


def _metrics_callback(env, rows: list[dict]):
    from stable_baselines3.common.callbacks import BaseCallback

    class Metrics(BaseCallback):
        """A metrics row per rollout: the episodes that ended in it, their success rate and mean
        return."""

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            ended, env.finished[:] = list(env.finished), []
            done = (rows[-1]["episodes"] if rows else 0) + len(ended)
            rate = float(np.mean([s for s, _ in ended])) if ended else math.nan
            rows.append({"timesteps": self.num_timesteps, "episodes": done,
                         "success_rate": f"{rate:.4f}",
                         "mean_return": f"{np.mean([r for _, r in ended]):.2f}" if ended else "nan"})

    return Metrics()


def run_config(settings: PPOSettings, scenario: Scenario, n_agents: int, seed: int) -> dict:
    """What ppo_config.json records of a run: enough to tell a finished run of other settings."""
    return {"kind": "sb3_ppo", "format": POLICY_FORMAT, "n_agents": n_agents, "seed": seed,
            "settings": settings.training(), "scenario": scenario.to_dict(), "scenario_name": scenario.name}


def train_ppo(settings: PPOSettings, scenario: Scenario, n_agents: int, seed: int, out: Path) -> Path:
    """Train one run into `out` (policy.pt, ppo_config.json, metrics.csv, written together at the
    end); a finished run of the same settings is kept, one of other settings refused."""
    out = Path(out)
    wanted = run_config(settings, scenario, n_agents, seed)
    if (out / POLICY_FILE).is_file():
        try:
            found = json.loads((out / SETTINGS_FILE).read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{out / SETTINGS_FILE}: a finished sb3_ppo run's settings cannot be read "
                             f"({type(err).__name__}: {err}); remove the run to train it again") from None
        if found != wanted:
            differing = sorted(k for k in wanted if found.get(k) != wanted[k])
            raise ValueError(f"{out}: a finished sb3_ppo run of other settings ({differing}); "
                             "train elsewhere or remove it")
        return out
    torch.set_num_threads(1)  # a small MLP: a second thread only contends for the cores
    env = team_vec_env(settings.boxes, n_agents, scenario)
    model = build_ppo(settings, env, seed)
    rows: list[dict] = []
    model.learn(settings.box_steps * n_agents, callback=_metrics_callback(env, rows))
    buffer = io.BytesIO()
    torch.save({"format": POLICY_FORMAT, "n_agents": n_agents, "obs_size": env.env.obs_size,
                "actor": actor_weights(model.policy)}, buffer)
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=METRICS_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    out.mkdir(parents=True, exist_ok=True)
    # write_files renames in the reverse order of its entries: policy.pt, whose presence means
    # finished, is renamed last.
    write_files({out / POLICY_FILE: buffer.getvalue(),
                 out / SETTINGS_FILE: (json.dumps(wanted, indent=1) + "\n").encode(),
                 out / "metrics.csv": table.getvalue().encode()})
    return out


def actor_weights(policy) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """[(weight, bias)] of the actor's layers, input first: SB3's MlpPolicy's policy_net
    (Linear, Tanh, Linear, Tanh) then its action_net."""
    layers = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    return [(m.weight.detach().clone(), m.bias.detach().clone()) for m in [*layers, policy.action_net]]


def load_policy(run: Path) -> dict:
    """A run's policy.pt, checked: a ValueError naming the file for a missing, corrupt or
    other-format one."""
    path = Path(run) / POLICY_FILE
    if not path.is_file():
        raise ValueError(f"{path}: no trained sb3_ppo policy (train the run first)")
    try:
        data = torch.load(path, weights_only=True)
    except Exception as err:  # torch raises several types for a truncated or foreign file
        raise ValueError(f"{path}: cannot be read as an sb3_ppo policy "
                         f"({type(err).__name__}: {err})") from None
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: policy format {got!r}, expected {POLICY_FORMAT}")
    return data


def action_logits(actor: list[tuple[torch.Tensor, torch.Tensor]], obs: torch.Tensor) -> torch.Tensor:
    """(rows, N_ACTIONS) logits of SB3's categorical policy: tanh hidden layers, linear output."""
    x = obs
    for weight, bias in actor[:-1]:
        x = torch.tanh(torch.nn.functional.linear(x, weight, bias))
    return torch.nn.functional.linear(x, *actor[-1])


def policy_actions(logits: np.ndarray, run_agents: int, policy: str, rng: np.random.Generator) -> np.ndarray:
    """(rows, M) actions of M members sharing one policy: each draws its own action from the
    softmax of its row's logits (sampled), or every member takes the most likely one (greedy)."""
    if policy == "greedy":
        return np.repeat(logits.argmax(axis=1)[:, None], run_agents, axis=1)
    shifted = np.exp(logits - logits.max(axis=1, keepdims=True))
    cdf = np.cumsum(shifted / shifted.sum(axis=1, keepdims=True), axis=1)
    u = rng.random((logits.shape[0], run_agents))
    return np.minimum((u[:, :, None] > cdf[:, None, :]).sum(axis=2), N_ACTIONS - 1)


def play_policies(actors: list, run_agents: int, noise: float, episodes: int, rng: np.random.Generator,
                  scenario: Scenario, policy: str, max_steps: int | None = None,
                  layout_seed: int = 0) -> np.ndarray:
    """(runs * episodes,) success of `episodes` episodes per run with teams of `run_agents`
    sharing the run's policy, each member acting at random with probability `noise`, in the
    layouts of (`layout_seed`, e), as training.studies.transfer.play_transfer plays the DQN recipes."""
    torch.set_num_threads(1)
    n_runs = len(actors)
    envs = np.arange(n_runs * episodes)

    def keep(rows: np.ndarray) -> None:
        nonlocal envs
        envs = envs[rows]

    def team(obs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        run_of = envs // episodes
        logits = np.empty((len(envs), N_ACTIONS), dtype=np.float32)
        x = torch.from_numpy(obs)
        for r in np.unique(run_of):
            sel = np.flatnonzero(run_of == r)
            logits[sel] = action_logits(actors[r], x[sel]).numpy()
        return policy_actions(logits, run_agents, policy, rng)

    env = BatchedBoxPushing(n_runs * episodes, run_agents, scenario=capped(scenario, max_steps))
    with torch.no_grad():
        stats = run_episodes(env, team, noise=noise, rng=rng, compact=True, on_keep=keep,
                             layout_seed=layout_seed, layout_episodes=np.arange(n_runs * episodes) % episodes)
    return stats.success


def _train_job(args: tuple) -> tuple[int, int, float]:
    settings, scenario_data, scenario_name, n_agents, seed, out = args
    started = time.perf_counter()
    train_ppo(settings, scenario_from_dict(scenario_data, scenario_name), n_agents, seed, Path(out))
    return n_agents, seed, time.perf_counter() - started


def train_ppo_grid(settings: PPOSettings, scenario: Scenario, sizes: list[int], seeds: list[int],
                   runs: Path, workers: int, log=print) -> int:
    """Train every unfinished run n{N}_s{seed} of `sizes` x `seeds` into `runs`, on `workers`
    processes; the number of runs trained."""
    todo = [(n, s) for n in sizes for s in seeds if not (runs / f"n{n}_s{s}" / POLICY_FILE).is_file()]
    for n, s in [(n, s) for n in sizes for s in seeds if (n, s) not in todo]:
        train_ppo(settings, scenario, n, s, runs / f"n{n}_s{s}")  # refuses a run of other settings
    jobs = [(settings, scenario.to_dict(), scenario.name, n, s, str(runs / f"n{n}_s{s}")) for n, s in todo]
    if not jobs:
        return 0
    log(f"sb3_ppo: training {len(jobs)} run(s) of {settings.box_steps:,} box steps on {workers} worker(s)")
    if workers == 1:
        for job in jobs:
            n, s, wall = _train_job(job)
            log(f"sb3_ppo: n{n}_s{s} trained in {wall:.0f} s")
        return len(jobs)

    with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=start_worker,
                             initargs=(os.getpid(),)) as pool:
        for i, (n, s, wall) in enumerate(pool.map(_train_job, jobs), 1):
            log(f"sb3_ppo: n{n}_s{s} trained in {wall:.0f} s ({i}/{len(jobs)})")
    return len(jobs)
