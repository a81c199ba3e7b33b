"""The transfer matrix of Tables 2-4: networks trained with N agents run a team of M, with action noise.

For each trained team size N and each of its runs (one per seed: N
networks), 1000 episodes are played by teams of M agents assembled by
`agents.teams.assign_networks` (or cyclically, as the authors' loader does);
each agent acts uniformly at random with probability `noise` and greedily on
its own network otherwise. A run's success is the fraction of its episodes
that reach the goal; a cell's success is the mean over runs, with a 95 %
percentile-bootstrap interval over runs (`training.stats.bootstrap_interval`).

The authors' protocol beside ours (docs/assumptions.md): cyclic teams,
episodes capped at 200 steps, and a cell reported as the mean of its 50 best
seeds out of 100 (`estimate_cells` with `top`). The summaries down (cells
trained > running), up (trained < running), diagonal and down - up come with
a seed bootstrap that resamples each trained size's seeds and recomputes
every cell, the top-k selection included (`summarise`).

Vectorised: all episodes of all runs of one cell step together in one
batched env, and every network of every run is evaluated in one batched
matmul (all agents see the same state, so each network's Q-values are
computed once per env).
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from agents.dqn import NetShape, init_params, q_values, sampled_actions
from agents.policy import Networks, load_networks
from agents.rollout import run_episodes
from agents.teams import assign_networks
from sim.atomic import write_files
from sim.batched import BatchedBoxPushing
from sim.kernel import with_agent_index
from sim.regions import N_ACTIONS
from sim.scenario import Scenario, load_scenario
from training.config import capped
from training.rundir import arena_mismatch, runs_scenario, trained_config
from training.stats import (
    BOOTSTRAP_RESAMPLES,
    bootstrap_interval,
    bootstrap_resamples,
    percentile_interval,
    top_seeds,
)

TRANSFER_COLUMNS = ("train_agents", "run_agents", "noise", "physics", "success", "ci_low", "ci_high",
                    "episodes", "networks")
# transfer_top{K}.csv: the cells over the K seeds kept, their std (over those K, numpy's population
# std as the authors report it) and K.
SELECTED_COLUMNS = TRANSFER_COLUMNS + ("std", "selected")
SUMMARY_FILE = "transfer_summary.md"
# transfer_summary.csv: the summary's numbers, for the docs' generated figures (training/reports/docs_blocks.py).
SUMMARY_CSV = "transfer_summary.csv"
# Every seed's success in every cell: what a top-k selection ranks, so it can be recomputed.
PER_SEED_FILE = "transfer_per_seed.csv"
PER_SEED_COLUMNS = ("train_agents", "run_agents", "noise", "physics", "seed", "success")
SUMMARY_COLUMNS = ("selection", "physics", "noise", "part", "success", "ci_low", "ci_high", "cells")
# Seed of the summaries' and the top-k cells' bootstrap; trained size N resamples its seeds with
# [BOOTSTRAP_SEED, N], so a cell's interval does not depend on which other cells were played.
BOOTSTRAP_SEED = 0


@dataclass(frozen=True)
class EvalOptions:
    """How a transfer team is assembled and perturbed; every default is the project's reading
    of Sec. 4.4 (SPEC.md), each alternative a reading that `boxpush ablate` tests."""

    # uniform: a noisy agent takes a uniformly random action (it may be the greedy one) [assumed];
    # non_greedy: a uniformly random action other than its greedy one.
    noise: str = "uniform"
    # per_episode: a fresh team assignment every episode [assumed]; per_seed: one per seed;
    # cyclic: member k runs network k mod N, no draw (the authors' loader, `cyclic_networks`).
    assignment: str = "per_episode"
    # M > N: the new members copy a trained network [paper]; fresh: freshly initialised networks;
    # explore: they act uniformly at random every step (extras that keep exploring, one of the
    # authors' possible fillings, AUTHORS_CODE.md).
    extra_members: str = "copy"
    # own: each member runs the network assigned to it; same: every member runs one trained
    # network (a homogeneous team), picked as the assignment is.
    members: str = "own"
    # greedy: each member takes its network's largest output [paper]; sampled: it draws its action
    # from their softmax (agents.dqn.sampled_actions: a distilled network's outputs are logits).
    actions: str = "greedy"
    # Steps after which an evaluation episode ends, failed (the authors test with 200); None: the
    # scenario's own episode.max_steps (500 [paper]). Laid over the scenario (`capped`).
    max_steps: int | None = None

    def __post_init__(self) -> None:
        for name, allowed in EVAL_CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"eval.{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        steps = self.max_steps
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise ValueError(f"eval.max_steps: expected an integer >= 1, or none for the scenario's "
                             f"own, got {steps!r}")


EVAL_CHOICES = {"noise": ("uniform", "non_greedy"), "assignment": ("per_episode", "per_seed", "cyclic"),
                "extra_members": ("copy", "fresh", "explore"), "members": ("own", "same"),
                "actions": ("greedy", "sampled")}


def cyclic_networks(n_trained: int, run_agents: int) -> np.ndarray:
    """(M,) network of each member as the authors' loader assigns them: member k runs network
    k mod N, so M > N repeats the N networks in order (3 -> 6: 0, 1, 2, 0, 1, 2) and M <= N
    takes the first M."""
    return np.arange(run_agents) % n_trained


def non_greedy_noise(actions: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Each agent, with probability `noise`, takes one of the N_ACTIONS - 1 actions other than
    its greedy one, uniformly (EvalOptions.noise = non_greedy)."""
    other = (actions + 1 + rng.integers(0, N_ACTIONS - 1, size=actions.shape)) % N_ACTIONS
    return np.where(rng.random(actions.shape) < noise, other, actions)


def team_members(n_trained: int, run_agents: int, episodes: int, options: EvalOptions,
                 rng: np.random.Generator) -> np.ndarray:
    """(episodes, M) network of each member of one run's teams: an index into its N trained
    networks, or N + j for its j-th fresh network (extra_members = fresh). A cyclic assignment
    draws nothing from `rng`."""
    draws = episodes if options.assignment == "per_episode" else 1

    def assigned(size: int) -> np.ndarray:  # (draws, size)
        if options.assignment == "cyclic":
            return cyclic_networks(n_trained, size)[None, :]
        return assign_networks(n_trained, size, draws, rng)

    if options.members == "same":
        members = np.repeat(assigned(1), run_agents, axis=1)
    else:
        members = assigned(run_agents)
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
                  scenario: Scenario | None = None, fresh_init: str = "torch",
                  layout_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Play `episodes` episodes per run with teams of `run_agents` drawn from its networks, in
    `scenario` (the world the runs were trained in; None: the paper's; its episodes cut at
    `options.max_steps` where set) on `physics`. Fresh members (extra_members = fresh) start
    from `fresh_init`, the initial weights the runs were trained from (agents.dqn.init_params).
    In a scenario with a [variation], episode e of every run plays the layout of
    (`layout_seed`, e): every run, team size and noise level meets the same layouts.

    Success is the env's own rule: the goal reached with no contact in the episode, or, in a
    scenario whose goal is tested before contact (goal.contact_voids_success = false), the goal
    reached in a step that may also touch.

    Returns (members (runs * episodes, M): the network of each member, as an
    index into that run's networks (N + j: its j-th fresh one); success
    (runs * episodes,) bool).
    """
    # The networks' matmuls are tiny: a second thread only adds its start and sync, which made a
    # table 4-6x slower on two busy cores (bench: the same cells, the same bits, 3.5 s vs 21.9 s).
    torch.set_num_threads(1)
    shape: NetShape = nets[0].shape
    n_trained, encoding, agent_index = nets[0].n_agents, nets[0].angle_encoding, nets[0].agent_index
    if any((n.n_agents, n.shape, n.angle_encoding, n.agent_index) != (n_trained, shape, encoding, agent_index)
           for n in nets):
        raise ValueError("runs: expected runs of one team size and observation")
    scenario = capped(load_scenario(scenario), options.max_steps)
    problem = nets[0].observation_mismatch(scenario)
    if problem:
        raise ValueError(f"scenario: {problem}")
    nets[0].check_team_size(run_agents)
    n_runs = len(nets)
    members = np.concatenate([team_members(n_trained, run_agents, episodes, options, rng)
                              for _ in range(n_runs)])
    n_fresh = int(members.max()) + 1 - n_trained if members.max() >= n_trained else 0
    k = n_trained + n_fresh  # networks per run: the trained ones, then the fresh ones
    fresh = [init_params(shape, torch.Generator().manual_seed(int(rng.integers(2**62))), n_fresh, fresh_init)
             for _ in range(n_runs)] if n_fresh else [torch.empty(0, shape.n_params)] * n_runs
    # Index among all runs' networks, stacked run after run, of each member of each env.
    network_of = members + (np.arange(n_runs * episodes) // episodes)[:, None] * k
    stacked = torch.cat([t for net, f in zip(nets, fresh) for t in (net.params, f)])  # (runs * k, P)
    envs = np.arange(n_runs * episodes)  # env of each row of the (compacted) batch

    def keep(rows: np.ndarray) -> None:
        nonlocal envs
        envs = envs[rows]

    def team(obs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        # The outputs of each of the k networks of each row's run, one batched pass per run; each
        # member's action from its own network's, greedy or drawn as options.actions says.
        run_of = envs // episodes
        local = network_of[envs] - (run_of * k)[:, None]
        if agent_index:  # member j reads its index j: each member's network on its own input
            actions = np.empty((len(envs), run_agents), dtype=np.int64)
            for r in np.unique(run_of):
                sel = np.flatnonzero(run_of == r)
                for j in range(run_agents):
                    xr = torch.from_numpy(with_agent_index(obs[sel], np.full(sel.size, j)))
                    q = q_values(shape, stacked[r * k:(r + 1) * k], xr.unsqueeze(0).expand(k, -1, -1))
                    mine = q[local[sel, j], np.arange(sel.size)]  # [rows, A]: member j's network
                    actions[sel, j] = (mine.argmax(-1) if options.actions == "greedy"
                                       else sampled_actions(mine, rng)).numpy()
        else:
            x = torch.from_numpy(obs)
            actions = np.empty((len(envs), run_agents), dtype=np.int64)
            for r in np.unique(run_of):
                sel = np.flatnonzero(run_of == r)
                q = q_values(shape, stacked[r * k:(r + 1) * k], x[sel].unsqueeze(0).expand(k, -1, -1))
                mine = q.transpose(0, 1)[np.arange(sel.size)[:, None], local[sel]]  # [rows, M, A]
                actions[sel] = (mine.argmax(-1) if options.actions == "greedy"
                                else sampled_actions(mine, rng)).numpy()
        if options.extra_members == "explore" and run_agents > n_trained:
            actions[:, n_trained:] = rng.integers(0, N_ACTIONS, size=(len(envs), run_agents - n_trained))
        return non_greedy_noise(actions, noise, rng) if options.noise == "non_greedy" else actions

    env = BatchedBoxPushing(n_runs * episodes, run_agents, physics=physics, scenario=scenario)
    uniform_noise = noise if options.noise == "uniform" else 0.0
    with torch.no_grad():
        stats = run_episodes(env, team, noise=uniform_noise, rng=rng, compact=True, on_keep=keep,
                             layout_seed=layout_seed, layout_episodes=np.arange(n_runs * episodes) % episodes)
    return members, stats.success


def run_init(runs: list[Path]) -> str:
    """The initial weights (DQNConfig.init) the runs were trained from; torch for a run without
    config.json; a ValueError naming the runs if they disagree."""
    found = {run: trained_config(run).dqn.init for run in runs}
    if len(set(found.values())) > 1:
        raise ValueError(f"runs: trained from other initial weights ({found}); evaluate runs of one "
                         "learner together")
    return found[runs[0]]


def evaluate_cell(runs: list[Path], run_agents: int, noise: float, physics: str, episodes: int,
                  seed: int = 0, options: EvalOptions = EvalOptions(),
                  scenario: Scenario | None = None) -> TransferCell:
    """Success of teams of `run_agents` drawn from each run's networks (one run per seed), in
    `scenario`, by default the world the runs were trained in (`training.rundir.runs_scenario`); another one
    plays them elsewhere (e.g. momentum networks in the paper's scenario)."""
    nets = [load_networks(run) for run in runs]
    n_trained = nets[0].n_agents
    rng = np.random.default_rng([seed, n_trained, run_agents, round(noise * 1000)])
    world = runs_scenario(runs) if scenario is None else scenario
    for run in runs if scenario is not None else ():
        problem = arena_mismatch(trained_config(run).scenario, world)
        if problem:
            raise ValueError(f"scenario {problem}")
    _, success = play_transfer(nets, run_agents, noise, physics, episodes, rng, options, world,
                               run_init(runs), layout_seed=seed)
    per_run = success.reshape(len(runs), episodes).mean(axis=1)
    mean, low, high = bootstrap_interval(per_run)
    return TransferCell(n_trained, run_agents, noise, physics, mean, low, high, episodes, len(runs),
                        tuple(float(v) for v in per_run))


def triangle_means(table: np.ndarray) -> tuple[float, float, float]:
    """Mean success of the cells trained > running (scaling down), the diagonal, trained < running,
    of a (trained, running) table in any unit (NaN: not played; a part with no cell is NaN); the
    one place the paper's triangles (Table 2, p. 9) are computed. Each mean is over the played
    cells in row order (trained size, then running size)."""
    def mean(part: np.ndarray) -> float:
        played = part[np.isfinite(part)]
        return float(np.mean(played)) if played.size else math.nan

    return (mean(table[np.tril_indices_from(table, -1)]), mean(np.diag(table)),
            mean(table[np.triu_indices_from(table, 1)]))


def read_transfer(path: Path) -> list[dict]:
    """Rows of a transfer.csv with numbers parsed; [] when the file is missing."""
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        reader = csv.DictReader(handle)
        missing = [key for key in TRANSFER_COLUMNS if key not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: column(s) {missing} missing; expected a transfer.csv of "
                             "boxpush evaluate")
        rows = list(reader)
    for line, row in enumerate(rows, start=2):
        try:
            for key in ("train_agents", "run_agents", "episodes", "networks"):
                row[key] = int(row[key])
            for key in ("noise", "success", "ci_low", "ci_high"):
                row[key] = float(row[key])
        except (TypeError, ValueError):
            raise ValueError(f"{path}: line {line}: column {key!r} is {row[key]!r}, "
                             "expected a number") from None
    return rows


def write_transfer(cells: list[TransferCell], out_dir: Path, paper: dict | None = None) -> None:
    """OUT/transfer.csv and OUT/transfer.md (the paper's layout), both or neither replaced."""
    write_files(transfer_files(cells, out_dir, paper))


def transfer_files(cells: list[TransferCell], out_dir: Path, paper: dict | None = None) -> dict[Path, bytes]:
    """{OUT/transfer.csv, OUT/transfer.md: their bytes}."""
    return {out_dir / "transfer.csv": csv_table(TRANSFER_COLUMNS, [cell.row() for cell in cells]),
            out_dir / "transfer.md": transfer_markdown(cells, paper).encode()}


def csv_table(columns: tuple[str, ...], rows: list[dict]) -> bytes:
    table = io.StringIO(newline="")
    writer = csv.DictWriter(table, fieldnames=columns)  # csv's own \r\n line ends
    writer.writeheader()
    writer.writerows(rows)
    return table.getvalue().encode()


def top_file(k: int) -> str:
    """The file of the cells over each one's k best seeds."""
    return f"transfer_top{k}.csv"


def per_seed_rows(cells: list[TransferCell], seeds: dict[int, list[int]]) -> list[dict]:
    """A row per cell and seed: `seeds[N]` names the runs of trained size N in the order of each
    cell's per_run."""
    rows = []
    for cell in cells:
        names = seeds[cell.train_agents]
        if len(names) != len(cell.per_run):
            raise ValueError(f"seeds: trained size {cell.train_agents} names {len(names)} seeds, its "
                             f"cells hold {len(cell.per_run)} runs")
        rows += [{"train_agents": cell.train_agents, "run_agents": cell.run_agents, "noise": cell.noise,
                  "physics": cell.physics, "seed": seed, "success": success}
                 for seed, success in zip(names, cell.per_run)]
    return rows


def write_evaluation(cells: list[TransferCell], out_dir: Path, paper: dict | None, top: int | None,
                     protocol: str, seeds: dict[int, list[int]]) -> list[Path]:
    """What `boxpush evaluate` writes, all or none replaced: transfer.csv and transfer.md; with
    `top`, transfer_top{top}.csv (the same cells over each one's `top` best seeds); and
    transfer_summary.md (down, up, diagonal, down - up with their intervals, over all seeds and
    over the top ones), headed by `protocol`, a line saying how the cells were played, and its
    numbers in transfer_summary.csv; transfer_per_seed.csv, each seed's success in each cell
    (`seeds`: {trained size: the seeds of its runs, in the cells' order})."""
    files = transfer_files(cells, out_dir, paper)
    files[out_dir / PER_SEED_FILE] = csv_table(PER_SEED_COLUMNS, per_seed_rows(cells, seeds))
    counts = {cell.networks for cell in cells}
    seeds = f" {counts.pop()}" if len(counts) == 1 else ""  # named where every size has as many
    selections = {f"all{seeds} seeds": estimate_cells(cells, None)}
    if top is not None:
        chosen = estimate_cells(cells, top)
        files[out_dir / top_file(top)] = csv_table(SELECTED_COLUMNS, [e.row() for e in chosen])
        selections[f"top {top}" + (f" of{seeds}" if seeds else "")] = chosen
    summaries = {label: summarise(estimates) for label, estimates in selections.items()}
    files[out_dir / SUMMARY_FILE] = summary_markdown(summaries, protocol).encode()
    files[out_dir / SUMMARY_CSV] = csv_table(SUMMARY_COLUMNS, summary_rows(summaries))
    return write_files(files)


def transfer_markdown(cells: list[TransferCell], paper: dict | None = None) -> str:
    """One table per noise level and physics: rows trained size, columns running size, success in %
    with its 95 % seed-bootstrap interval in whole points, and the paper's value beside ours where
    it has one."""
    lines = []
    for physics in sorted({c.physics for c in cells}):
        for noise in sorted({c.noise for c in cells}):
            chosen = [c for c in cells if c.physics == physics and c.noise == noise]
            trained = sorted({c.train_agents for c in chosen})
            running = sorted({c.run_agents for c in chosen})
            table = paper_table(paper, noise) if paper else None
            lines += [f"**noise {noise:.0%}, {physics}** (ours (its 95 % interval) [paper])", "",
                      "| trained \\ running | " + " | ".join(map(str, running)) + " |",
                      "|---" * (len(running) + 1) + "|"]
            for n in trained:
                cellmap = {c.run_agents: c for c in chosen if c.train_agents == n}
                entries = []
                for m in running:
                    cell = cellmap.get(m)
                    text = ("-" if cell is None else f"{100 * cell.success:.1f} "
                            f"({100 * cell.ci_low:.0f}-{100 * cell.ci_high:.0f})")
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
    path = Path(__file__).resolve().parents[2] / "assets" / "paper_results.json"
    return json.loads(path.read_text())


# --- seed selections and their bootstrap ------------------------------------------------------


@dataclass(frozen=True)
class CellEstimate:
    """A cell's success over the seeds a selection keeps, and that success recomputed in each of
    the bootstrap's seed resamples (the selection made again inside each)."""

    cell: TransferCell
    success: float  # mean over the kept seeds
    std: float  # over the kept seeds (ddof 0)
    selected: int  # seeds kept
    resampled: np.ndarray  # (BOOTSTRAP_RESAMPLES,) the success in each resample

    def interval(self) -> tuple[float, float]:
        low, high = percentile_interval(self.resampled)
        return float(low), float(high)

    def row(self) -> dict:
        low, high = self.interval()
        c = self.cell
        return {"train_agents": c.train_agents, "run_agents": c.run_agents, "noise": c.noise,
                "physics": c.physics, "success": self.success, "ci_low": low, "ci_high": high,
                "episodes": c.episodes, "networks": c.networks, "std": self.std, "selected": self.selected}


def ranking_levels(noises: list[float]) -> list[int]:
    """Columns of a cell's ascending noise levels that its seeds are ranked by: the levels above 0,
    lowest first, as the authors rank by 10 %, then 30 %, then 50 %; noise 0, which they did not
    play, ranks nothing unless it is the only level."""
    positive = [j for j, p in enumerate(noises) if p > 0]
    return positive or list(range(len(noises)))


def estimate_cells(cells: list[TransferCell], top: int | None,
                   n_resamples: int = BOOTSTRAP_RESAMPLES) -> list[CellEstimate]:
    """Every cell over all its seeds (`top` None) or over its `top` best (`training.stats.top_seeds`),
    in the order of `cells`.

    The seeds of one trained size N and running size M are ranked once, by
    their successes at that pair's noise levels (`ranking_levels`), and the
    same kept seeds give the cell at every noise level, as in the authors'
    table. The bootstrap resamples each trained size's seeds (one resample
    shared by all its cells, as they run the same networks) and selects again
    within each resample.
    """
    groups: dict[tuple, list[int]] = {}  # (physics, N, M): indices into cells
    for index, cell in enumerate(cells):
        groups.setdefault((cell.physics, cell.train_agents, cell.run_agents), []).append(index)
    found: list[CellEstimate | None] = [None] * len(cells)
    for (physics, n_trained, run_agents), indices in groups.items():
        indices = sorted(indices, key=lambda i: cells[i].noise)
        group = [cells[i] for i in indices]
        noises = [c.noise for c in group]
        if len(set(noises)) != len(noises) or len({len(c.per_run) for c in group}) != 1:
            raise ValueError(f"cells: trained {n_trained}, running {run_agents} on {physics}: expected one "
                             f"cell per noise level, each over the same seeds, got noises {noises}")
        by_level = np.array([c.per_run for c in group])  # (levels, seeds)
        n_seeds = by_level.shape[1]
        if top is not None and not 1 <= top <= n_seeds:
            raise ValueError(f"top: expected 1..{n_seeds} (the seeds of trained size {n_trained}), got {top}")
        rows = bootstrap_resamples(n_seeds, n_resamples, seed=[BOOTSTRAP_SEED, n_trained])
        if top is None:
            kept, resampled_kept = np.arange(n_seeds), rows
        else:
            rank_by = ranking_levels(noises)
            kept = top_seeds(by_level.T, rank_by, top)[0]
            resampled_kept = top_seeds(by_level.T, rank_by, top, rows)
        # Means along the last, contiguous axis: numpy sums a resample as it sums the point
        # estimate, so a table of one value gives an interval of exactly that value.
        success = by_level[:, kept].mean(axis=1)
        std = by_level[:, kept].std(axis=1)
        resampled = by_level[:, resampled_kept].mean(axis=2)  # (levels, resamples)
        for j, (index, cell) in enumerate(zip(indices, group)):
            found[index] = CellEstimate(cell, float(success[j]), float(std[j]), len(kept), resampled[j])
    return found


SUMMARY_PARTS = ("diagonal", "down", "up", "down - up")


@dataclass(frozen=True)
class Summary:
    """Mean success of one part of a table (one physics, one noise level) and its seed-bootstrap
    interval; NaN where the part has no cell."""

    physics: str
    noise: float
    part: str  # diagonal (trained == running), down (trained > running), up (trained < running), down - up
    success: float
    ci_low: float
    ci_high: float
    cells: int  # cells averaged (down - up: those of down and up together)


def summary_parts(estimates: list[CellEstimate]) -> dict[tuple[str, float, str], tuple[float, np.ndarray | None, int]]:
    """{(physics, noise, part): (mean success, its value in each seed resample or None, cells)} for
    the parts of SUMMARY_PARTS: the cells of the diagonal, of down and of up (each cell as its
    selection gives it), and down - up. Two selections over the same number of seeds per trained
    size share their resamples (BOOTSTRAP_SEED), so a difference of two parts' resamples is a
    paired bootstrap over seeds."""
    tests = {"diagonal": lambda n, m: n == m, "down": lambda n, m: n > m, "up": lambda n, m: n < m}
    out = {}
    for physics in sorted({e.cell.physics for e in estimates}):
        for noise in sorted({e.cell.noise for e in estimates}):
            chosen = [e for e in estimates if e.cell.physics == physics and e.cell.noise == noise]
            parts = {}
            for part, test in tests.items():
                inside = [e for e in chosen if test(e.cell.train_agents, e.cell.run_agents)]
                if inside:  # (resamples, cells): the mean along the contiguous axis, as the point's
                    resampled = np.ascontiguousarray(np.array([e.resampled for e in inside]).T).mean(axis=1)
                    value = float(np.array([e.success for e in inside]).mean())
                else:
                    resampled, value = None, math.nan
                parts[part] = (value, resampled, len(inside))
            (down, down_r, n_down), (up, up_r, n_up) = parts["down"], parts["up"]
            parts["down - up"] = (down - up, None if down_r is None or up_r is None else down_r - up_r,
                                  n_down + n_up)
            for part in SUMMARY_PARTS:
                out[physics, noise, part] = parts[part]
    return out


def summarise(estimates: list[CellEstimate]) -> list[Summary]:
    """Per physics and noise level: each part of `summary_parts` with its percentile interval."""
    out = []
    for (physics, noise, part), (value, resampled, count) in summary_parts(estimates).items():
        low, high = ((math.nan, math.nan) if resampled is None
                     else map(float, percentile_interval(resampled)))
        out.append(Summary(physics, noise, part, value, low, high, count))
    return out


def summary_rows(selections: dict[str, list[Summary]]) -> list[dict]:
    """Rows of transfer_summary.csv (SUMMARY_COLUMNS): one per seed selection, physics, noise and part."""
    return [{"selection": label, "physics": s.physics, "noise": s.noise, "part": s.part,
             "success": f"{s.success:.4f}", "ci_low": f"{s.ci_low:.4f}", "ci_high": f"{s.ci_high:.4f}",
             "cells": s.cells} for label, summaries in selections.items() for s in summaries]


def summary_markdown(selections: dict[str, list[Summary]], protocol: str) -> str:
    """One table per physics and noise level: a row per seed selection, a column per part (its
    cells counted in the header), success in % with its 95 % interval."""
    first = next(iter(selections.values()))
    lines = ["# Transfer summary", "", protocol, "",
             "Mean success (%) of the cells trained == running (diagonal), trained > running (down), "
             "trained < running (up), and down - up, each with a 95 % seed-bootstrap interval: "
             f"{BOOTSTRAP_RESAMPLES:,} resamples of each trained size's seeds, every cell (and a "
             "top-k selection) recomputed in each.", ""]
    for physics, noise in dict.fromkeys((s.physics, s.noise) for s in first):
        counts = {s.part: s.cells for s in first if s.physics == physics and s.noise == noise}
        header = [f"{part} ({counts[part]} cells)" for part in SUMMARY_PARTS]
        lines += [f"**noise {noise:.0%}, {physics}**", "", "| seeds | " + " | ".join(header) + " |",
                  "|---" * (len(SUMMARY_PARTS) + 1) + "|"]
        for label, summaries in selections.items():
            found = {s.part: s for s in summaries if s.physics == physics and s.noise == noise}
            lines.append(f"| {label} | " + " | ".join(summary_text(found[part]) for part in SUMMARY_PARTS)
                         + " |")
        lines.append("")
    return "\n".join(lines)


def summary_text(summary: Summary) -> str:
    if math.isnan(summary.success):
        return "-"
    return f"{100 * summary.success:.1f} [{100 * summary.ci_low:.1f}, {100 * summary.ci_high:.1f}]"
