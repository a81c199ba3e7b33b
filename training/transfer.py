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

from agents.dqn import NetShape, greedy_actions
from agents.policy import Networks, load_networks
from agents.rollout import run_episodes
from agents.teams import assign_networks
from sim.atomic import write_files
from sim.batched import BatchedBoxPushing
from training.stats import bootstrap_interval

TRANSFER_COLUMNS = ("train_agents", "run_agents", "noise", "physics", "success", "ci_low", "ci_high",
                    "episodes", "networks")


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
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Play `episodes` episodes per run with teams of `run_agents` drawn from its networks.

    Returns (members (runs * episodes, M): the network of each member, as an
    index into that run's networks; success (runs * episodes,) bool).
    """
    shape: NetShape = nets[0].shape
    n_trained, encoding = nets[0].n_agents, nets[0].angle_encoding
    if any((n.n_agents, n.shape, n.angle_encoding) != (n_trained, shape, encoding) for n in nets):
        raise ValueError("runs: expected runs of one team size and observation")
    n_runs = len(nets)
    members = np.concatenate([assign_networks(n_trained, run_agents, episodes, rng)
                              for _ in range(n_runs)])
    # Index among all runs' networks, stacked run after run, of each member of each env.
    network_of = members + (np.arange(n_runs * episodes) // episodes)[:, None] * n_trained
    stacked = torch.cat([n.params for n in nets])  # (runs * N, P)
    envs = np.arange(n_runs * episodes)  # env of each row of the (compacted) batch

    def keep(rows: np.ndarray) -> None:
        nonlocal envs
        envs = envs[rows]

    def team(obs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        # The greedy action (rows, N) of each of the N networks of each row's run,
        # one batched pass per run, then each member's action from its own network.
        run_of = envs // episodes
        x = torch.from_numpy(obs)
        greedy = np.empty((len(envs), n_trained), dtype=np.int64)
        for r in np.unique(run_of):
            sel = np.flatnonzero(run_of == r)
            xr = x[sel].unsqueeze(0).expand(n_trained, -1, -1)
            greedy[sel] = greedy_actions(shape, stacked[r * n_trained:(r + 1) * n_trained], xr).T.numpy()
        local = network_of[envs] - (run_of * n_trained)[:, None]
        return np.take_along_axis(greedy, local, axis=1)

    env = BatchedBoxPushing(n_runs * episodes, run_agents, physics=physics, angle_encoding=encoding)
    with torch.no_grad():
        stats = run_episodes(env, team, noise=noise, rng=rng, compact=True, on_keep=keep)
    return members, stats.success


def evaluate_cell(runs: list[Path], run_agents: int, noise: float, physics: str, episodes: int,
                  seed: int = 0) -> TransferCell:
    """Success of teams of `run_agents` drawn from each run's networks (one run per seed)."""
    nets = [load_networks(run) for run in runs]
    n_trained = nets[0].n_agents
    rng = np.random.default_rng([seed, n_trained, run_agents, round(noise * 1000)])
    _, success = play_transfer(nets, run_agents, noise, physics, episodes, rng)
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
