"""The transfer matrix of Tables 2-4: networks trained with N agents run a team of M, with action noise.

For each trained team size N and each of its runs (one per seed: N
networks), 1000 episodes are played by teams of M agents assembled by
`agents.teams.assign_networks`; each agent acts uniformly at random with
probability `noise` and greedily on its own network otherwise. A run's
success is the fraction of its episodes that reach the goal; a cell's
success is the mean over runs, with a 95 % percentile-bootstrap interval
over runs (`training.stats.bootstrap_interval`).

Vectorised: all episodes of all runs of one cell step together in one
batched env, and every network of every run is evaluated in one batched
matmul (all agents see the same state, so each network's Q-values are
computed once per env).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from agents.dqn import NetShape, greedy_actions, init_params
from agents.policy import Networks, load_networks
from agents.rollout import run_episodes
from agents.teams import assign_networks
from sim.atomic import write_files
from sim.batched import BatchedBoxPushing
from sim.kernel import observation_size
from sim.regions import N_ACTIONS
from sim.scenario import Scenario, load_scenario
from training.config import TrainConfig
from training.run_config import read_train_config
from training.stats import bootstrap_interval

TRANSFER_COLUMNS = ("train_agents", "run_agents", "noise", "physics", "success", "ci_low", "ci_high",
                    "episodes", "networks")


@dataclass(frozen=True)
class EvalOptions:
    """How a transfer team is assembled and perturbed; every default is the project's reading
    of Sec. 4.4 (SPEC.md), each alternative a reading that `boxpush ablate` tests."""

    # uniform: a noisy agent takes a uniformly random action (it may be the greedy one) [assumed];
    # non_greedy: a uniformly random action other than its greedy one.
    noise: str = "uniform"
    # per_episode: a fresh team assignment every episode [assumed]; per_seed: one per seed.
    assignment: str = "per_episode"
    # M > N: the new members copy a trained network [paper]; fresh: freshly initialised networks.
    extra_members: str = "copy"
    # own: each member runs the network assigned to it; same: every member runs one trained
    # network (a homogeneous team), picked as the assignment is.
    members: str = "own"

    def __post_init__(self) -> None:
        for name, allowed in EVAL_CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"eval.{name}: expected one of {allowed}, got {getattr(self, name)!r}")


EVAL_CHOICES = {"noise": ("uniform", "non_greedy"), "assignment": ("per_episode", "per_seed"),
                "extra_members": ("copy", "fresh"), "members": ("own", "same")}


def non_greedy_noise(actions: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Each agent, with probability `noise`, takes one of the N_ACTIONS - 1 actions other than
    its greedy one, uniformly (EvalOptions.noise = non_greedy)."""
    other = (actions + 1 + rng.integers(0, N_ACTIONS - 1, size=actions.shape)) % N_ACTIONS
    return np.where(rng.random(actions.shape) < noise, other, actions)


def team_members(n_trained: int, run_agents: int, episodes: int, options: EvalOptions,
                 rng: np.random.Generator) -> np.ndarray:
    """(episodes, M) network of each member of one run's teams: an index into its N trained
    networks, or N + j for its j-th fresh network (extra_members = fresh)."""
    draws = 1 if options.assignment == "per_seed" else episodes
    if options.members == "same":
        members = np.repeat(assign_networks(n_trained, 1, draws, rng), run_agents, axis=1)
    else:
        members = assign_networks(n_trained, run_agents, draws, rng)
        if options.extra_members == "fresh" and run_agents > n_trained:
            # The first N of an assignment for M > N are the N trained networks; the rest are new.
            fresh = n_trained + np.arange(run_agents - n_trained)
            members = np.concatenate([members[:, :n_trained], np.broadcast_to(fresh, (draws, fresh.size))],
                                     axis=1)
    return np.repeat(members, episodes, axis=0) if draws == 1 else members


@dataclass(frozen=True)
class TransferCell:
    train_agents: int
    run_agents: int
    noise: float
    physics: str
    success: float  # mean over runs, fraction in [0, 1]
    ci_low: float
    ci_high: float
    episodes: int  # per run
    networks: int  # runs (seeds), each a set of train_agents networks
    per_run: tuple[float, ...]

    def row(self) -> dict:
        return {name: getattr(self, name) for name in TRANSFER_COLUMNS}


def play_transfer(nets: list[Networks], run_agents: int, noise: float, physics: str, episodes: int,
                  rng: np.random.Generator, options: EvalOptions = EvalOptions(),
                  scenario: Scenario | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Play `episodes` episodes per run with teams of `run_agents` drawn from its networks, in
    `scenario` (the world the runs were trained in; None: the paper's) on `physics`.

    Success is the goal reached with no contact in the episode (the env's own rule).

    Returns (members (runs * episodes, M): the network of each member, as an
    index into that run's networks (N + j: its j-th fresh one); success
    (runs * episodes,) bool).
    """
    # The networks' matmuls are tiny: a second thread only adds its start and sync, which made a
    # table 4-6x slower on two busy cores (bench: the same cells, the same bits, 3.5 s vs 21.9 s).
    torch.set_num_threads(1)
    shape: NetShape = nets[0].shape
    n_trained, encoding = nets[0].n_agents, nets[0].angle_encoding
    if any((n.n_agents, n.shape, n.angle_encoding) != (n_trained, shape, encoding) for n in nets):
        raise ValueError("runs: expected runs of one team size and observation")
    scenario = load_scenario(scenario)
    if scenario.sensor.angle_encoding != encoding or observation_size(scenario) != shape.obs_size:
        raise ValueError(f"scenario: {scenario.name!r} observes {observation_size(scenario)} numbers "
                         f"(angle {scenario.sensor.angle_encoding}), but the networks take "
                         f"{shape.obs_size} (angle {encoding})")
    n_runs = len(nets)
    members = np.concatenate([team_members(n_trained, run_agents, episodes, options, rng)
                              for _ in range(n_runs)])
    n_fresh = int(members.max()) + 1 - n_trained if members.max() >= n_trained else 0
    k = n_trained + n_fresh  # networks per run: the trained ones, then the fresh ones
    fresh = [init_params(shape, torch.Generator().manual_seed(int(rng.integers(2**62))), n_fresh)
             for _ in range(n_runs)] if n_fresh else [torch.empty(0, shape.n_params)] * n_runs
    # Index among all runs' networks, stacked run after run, of each member of each env.
    network_of = members + (np.arange(n_runs * episodes) // episodes)[:, None] * k
    stacked = torch.cat([t for net, f in zip(nets, fresh) for t in (net.params, f)])  # (runs * k, P)
    envs = np.arange(n_runs * episodes)  # env of each row of the (compacted) batch

    def keep(rows: np.ndarray) -> None:
        nonlocal envs
        envs = envs[rows]

    def team(obs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        # The greedy action (rows, k) of each of the k networks of each row's run,
        # one batched pass per run, then each member's action from its own network.
        run_of = envs // episodes
        x = torch.from_numpy(obs)
        greedy = np.empty((len(envs), k), dtype=np.int64)
        for r in np.unique(run_of):
            sel = np.flatnonzero(run_of == r)
            xr = x[sel].unsqueeze(0).expand(k, -1, -1)
            greedy[sel] = greedy_actions(shape, stacked[r * k:(r + 1) * k], xr).T.numpy()
        local = network_of[envs] - (run_of * k)[:, None]
        actions = np.take_along_axis(greedy, local, axis=1)
        return non_greedy_noise(actions, noise, rng) if options.noise == "non_greedy" else actions

    env = BatchedBoxPushing(n_runs * episodes, run_agents, physics=physics, scenario=scenario)
    uniform_noise = noise if options.noise == "uniform" else 0.0
    with torch.no_grad():
        stats = run_episodes(env, team, noise=uniform_noise, rng=rng, compact=True, on_keep=keep)
    return members, stats.success & ~stats.contact


def run_scenario(runs: list[Path]) -> Scenario:
    """The scenario the runs were trained in, from their config.json (the paper's for a run
    without one); a ValueError naming the runs if they disagree."""
    found = {}
    for run in runs:
        path = run / "config.json"
        found[run] = read_train_config(path).scenario if path.exists() else TrainConfig().scenario
    first = found[runs[0]]
    for run, scenario in found.items():
        if scenario != first:
            raise ValueError(f"runs: {run} was trained in scenario {scenario.name!r}, but {runs[0]} in "
                             f"{first.name!r} (another world); evaluate runs of one scenario together")
    return first


def evaluate_cell(runs: list[Path], run_agents: int, noise: float, physics: str, episodes: int,
                  seed: int = 0, options: EvalOptions = EvalOptions(),
                  scenario: Scenario | None = None) -> TransferCell:
    """Success of teams of `run_agents` drawn from each run's networks (one run per seed), in
    `scenario`, by default the world the runs were trained in (`run_scenario`); another one
    plays them elsewhere (e.g. momentum networks in the paper's scenario)."""
    nets = [load_networks(run) for run in runs]
    n_trained = nets[0].n_agents
    rng = np.random.default_rng([seed, n_trained, run_agents, round(noise * 1000)])
    world = run_scenario(runs) if scenario is None else scenario
    _, success = play_transfer(nets, run_agents, noise, physics, episodes, rng, options, world)
    per_run = success.reshape(len(runs), episodes).mean(axis=1)
    mean, low, high = bootstrap_interval(per_run)
    return TransferCell(n_trained, run_agents, noise, physics, mean, low, high, episodes, len(runs),
                        tuple(float(v) for v in per_run))


def write_transfer(cells: list[TransferCell], out_dir: Path, paper: dict | None = None) -> None:
    """OUT/transfer.csv and OUT/transfer.md (the paper's layout), both or neither replaced."""
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=TRANSFER_COLUMNS)  # csv's own \r\n line ends
    writer.writeheader()
    for cell in cells:
        writer.writerow(cell.row())
    write_files({out_dir / "transfer.csv": table.getvalue().encode(),
                 out_dir / "transfer.md": transfer_markdown(cells, paper).encode()})


def transfer_markdown(cells: list[TransferCell], paper: dict | None = None) -> str:
    """One table per noise level and physics: rows trained size, columns running size, success in %,
    with the paper's value beside ours where it has one."""
    lines = []
    for physics in sorted({c.physics for c in cells}):
        for noise in sorted({c.noise for c in cells}):
            chosen = [c for c in cells if c.physics == physics and c.noise == noise]
            trained = sorted({c.train_agents for c in chosen})
            running = sorted({c.run_agents for c in chosen})
            table = paper_table(paper, noise) if paper else None
            lines += [f"**noise {noise:.0%}, {physics}** (ours [paper])", "",
                      "| trained \\ running | " + " | ".join(map(str, running)) + " |",
                      "|---" * (len(running) + 1) + "|"]
            for n in trained:
                cellmap = {c.run_agents: c for c in chosen if c.train_agents == n}
                entries = []
                for m in running:
                    cell = cellmap.get(m)
                    text = "-" if cell is None else f"{100 * cell.success:.1f}"
                    ref = table.get((n, m)) if table else None
                    entries.append(text if ref is None else f"{text} [{ref:.1f}]")
                lines.append(f"| {n} | " + " | ".join(entries) + " |")
            lines.append("")
    return "\n".join(lines)


def paper_table(paper: dict, noise: float) -> dict[tuple[int, int], float] | None:
    """{(trained, running): success %} of the paper at `noise`, or None where it has no table."""
    key = f"noise_{noise:g}"
    table = paper["success_percent"].get(key)
    if table is None:
        return None
    sizes = paper["success_percent"]["team_sizes"]
    return {(n, m): table[i][j] for i, n in enumerate(sizes) for j, m in enumerate(sizes)}


def load_paper_results() -> dict:
    """The paper's Tables 2-4 and Fig. 10 numbers, shipped in assets/."""
    path = Path(__file__).resolve().parent.parent / "assets" / "paper_results.json"
    return json.loads(path.read_text())
