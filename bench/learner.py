"""Cost per agent update: the stacked learner against one nn.Module + Adam + deque per agent.

    .venv/bin/python bench/learner.py            # G = 6, 60, 240, train.py end to end, lockstep vs G
    .venv/bin/python bench/learner.py --quick    # fewer repeats
    .venv/bin/python bench/learner.py --quick --json   # the figures as one JSON object

Both designs run single-threaded (`torch.set_num_threads(1)`), sample a
minibatch of 32 from a full replay of 2000 per agent and take one Adam step
per agent. The stacked design is what `training.trainer` runs: learners of
R = G / 6 runs of 6 agents, indices from one generator per run. End to end
compares one env step of train.py with 10 seeds x 6 agents (acting, env,
storing, learning) against the naive design doing the same per step. The
stacked learner runs the default update kernel (update_kernel "auto": the
fused Numba kernel for these settings) in the default compiled lockstep
(training.compiled_lockstep); end to end also runs `--loop python` (the same
bits, stepped in Python) and --update-kernel torch, and the main job's shape,
one run of 4 agents, with both loops.
Figures from a shared machine are noisy; take the best of a few repeats.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import random
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.dqn import DQNConfig, NetShape, RunReplay, StackedDQN, init_params  # noqa: E402
from agents.naive import DuelingQ  # noqa: E402
from sim.batched import BatchedBoxPushing  # noqa: E402
from training.config import TrainConfig  # noqa: E402
from training.stats import read_metrics  # noqa: E402
from training.timings import measured_on  # noqa: E402
from training.trainer import train_grid  # noqa: E402

N_AGENTS = 6


class NaiveAgent:
    """The design to beat: a module, a target module, an Adam and a deque per agent."""

    def __init__(self, cfg: DQNConfig):
        self.cfg = cfg
        self.net, self.target = DuelingQ(), DuelingQ()
        self.target.load_state_dict(self.net.state_dict())
        self.optim = torch.optim.Adam(self.net.parameters(), lr=cfg.learning_rate)
        self.memory: deque = deque(maxlen=cfg.buffer_size)

    def act(self, obs: np.ndarray) -> int:
        with torch.no_grad():
            return int(self.net(torch.as_tensor(obs).unsqueeze(0)).argmax())

    def update(self) -> None:
        batch = random.sample(self.memory, self.cfg.batch_size)
        obs, act, rew, nxt, term = (torch.as_tensor(np.array(x)) for x in zip(*batch))
        with torch.no_grad():
            y = rew + self.cfg.gamma * (1 - term) * self.target(nxt).max(-1).values
        q = self.net(obs).gather(1, act[:, None])[:, 0]
        loss = ((y - q) ** 2).mean()
        self.optim.zero_grad()
        loss.backward()
        self.optim.step()


def fill(rng, n):
    return [(rng.random(9, dtype=np.float32), int(rng.integers(6)), np.float32(rng.normal()),
             rng.random(9, dtype=np.float32), np.float32(rng.random() < 0.1)) for _ in range(n)]


def naive_cost(g: int, updates: int) -> float:
    """Seconds per agent update of the naive design."""
    cfg = DQNConfig()
    rng = np.random.default_rng(0)
    agents = [NaiveAgent(cfg) for _ in range(g)]
    for a in agents:
        a.memory.extend(fill(rng, cfg.buffer_size))
    start = time.perf_counter()
    for _ in range(updates):
        for a in agents:
            a.update()
    return (time.perf_counter() - start) / (updates * g)


def naive_act_cost(g: int, steps: int) -> float:
    """Seconds per env step for g naive agents to choose actions."""
    agents = [NaiveAgent(DQNConfig()) for _ in range(g)]
    obs = np.zeros(9, dtype=np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        for a in agents:
            a.act(obs)
    return (time.perf_counter() - start) / steps


def stacked_cost(g: int, updates: int) -> float:
    """Seconds per agent update of the stacked learner, sampling included."""
    cfg, shape = DQNConfig(), NetShape()
    runs = max(1, g // N_AGENTS)
    n = g // runs
    net = StackedDQN(cfg, shape, init_params(shape, torch.Generator().manual_seed(0), runs * n))
    replay = RunReplay(runs, n, cfg.buffer_size, shape.obs_size)
    rng = np.random.default_rng(0)
    all_runs = np.arange(runs)
    for _ in range(cfg.buffer_size):
        replay.add(all_runs, rng.random((runs, 9), dtype=np.float32), rng.integers(0, 6, (runs, n)),
                   rng.normal(size=runs), rng.random((runs, 9), dtype=np.float32), rng.random(runs) < 0.1)
    gens = [np.random.default_rng(k) for k in range(runs)]
    start = time.perf_counter()
    for _ in range(updates):
        idx = np.concatenate([gens[k].integers(0, replay.size[k], (n, cfg.batch_size)) for k in range(runs)])
        net.update(*replay.sample(np.repeat(all_runs, n), np.tile(np.arange(n), runs), idx))
    return (time.perf_counter() - start) / (updates * runs * n)


def env_step_cost(b: int, steps: int) -> float:
    env = BatchedBoxPushing(b, N_AGENTS)
    env.reset()
    actions = np.random.default_rng(0).integers(0, 6, (steps, b, N_AGENTS))
    start = time.perf_counter()
    for t in range(steps):
        env.step(actions[t])
    return (time.perf_counter() - start) / steps


def end_to_end(episodes: int, flags: tuple[str, ...] = (), agents: int = N_AGENTS,
               seeds: int = 10) -> tuple[float, int]:
    """(wall [s], env steps) of `train.py --agents N --seeds 0-(R-1) --episodes E FLAGS` as a new
    process: interpreter start, imports, training, checkpoints and the learning-curve plot.
    No flags: the defaults (the fused update kernel, the compiled lockstep)."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([sys.executable, str(ROOT / "train.py"), "--agents", str(agents), "--seeds",
                        f"0-{seeds - 1}", "--episodes", str(episodes), "--out", out, "--no-progress", *flags],
                       check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        steps = sum(int(read_metrics(Path(out) / f"n{agents}_s{seed}" / "metrics.csv")["steps"].sum())
                    for seed in range(seeds))
    return wall, steps


def _train_wall(runs: list[tuple[int, int]], episodes: int) -> tuple[float, int]:
    """(wall [s], locksteps) of training `runs` (team size, seed) as one stack, as a sweep job does."""
    config = TrainConfig(episodes=episodes, checkpoint_every=10_000)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # its summary lines; the table is the output
            results = train_grid(config, runs, out, progress=False)
        wall = time.perf_counter() - start
    # Every live run steps in each lockstep, so there are as many as the longest run's steps.
    return wall, max(int(r.metrics["steps"].sum()) for r in results)


def lockstep_cost(runs: list[tuple[int, int]], episodes: int) -> float:
    """Seconds per lockstep of `runs` in one stack (G = their summed team sizes).

    A lockstep acts, steps, stores, learns and syncs every live run once. The
    fixed costs (start-up) cancel in the difference of a run of 2E episodes
    and one of E, whose first E episodes are the same bits.
    """
    short, long = _train_wall(runs, episodes), _train_wall(runs, 2 * episodes)
    return (long[0] - short[0]) / (long[1] - short[1])


# Stacks of the lockstep table: (label, runs). One sweep job of the grid on two workers
# holds 5 seeds x team sizes 3-6 (G = 90); one worker holding the whole grid, G = 180.
STACKS = (
    ("1 seed x 6 agents", [(6, 0)]),
    ("10 seeds x 6 agents", [(6, s) for s in range(10)]),
    ("5 seeds x 3-6 agents", [(n, s) for s in range(5) for n in (3, 4, 5, 6)]),
    ("10 seeds x 3-6 agents", [(n, s) for s in range(10) for n in (3, 4, 5, 6)]),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = parser.parse_args()
    torch.set_num_threads(1)
    figures = {**measured_on(), "quick": args.quick}
    say = (lambda *a, **k: None) if args.json else print
    repeats = 1 if args.quick else 3
    say(f"torch {torch.__version__}, {torch.get_num_threads()} thread; best of {repeats}")
    default_kernel = TrainConfig().resolved_dqn().update_kernel  # update_kernel auto, these settings
    figures["default_kernel"] = default_kernel
    say(f"stacked: the default update kernel, {default_kernel}")
    say(f"{'G':>5} {'naive us/update':>16} {'stacked us/update':>18} {'ratio':>7}")
    for g in (6, 60, 240):
        naive = min(naive_cost(g, max(2, 600 // g)) for _ in range(repeats))
        stacked = min(stacked_cost(g, max(20, 6000 // g)) for _ in range(repeats))
        figures[f"update_ratio_g{g}"] = round(naive / stacked, 1)
        say(f"{g:>5} {naive * 1e6:>16.1f} {stacked * 1e6:>18.2f} {naive / stacked:>6.0f}x", flush=True)

    g, runs = 60, 10
    episodes = 30 if args.quick else 200
    figures["end_to_end_episodes"] = episodes
    naive_step = (naive_cost(g, 10) * g + naive_act_cost(g, 50) + env_step_cost(runs, 200))
    # The default (the fused update, agents.numba_update, stepped by training.compiled_lockstep),
    # the same update stepped by the Python lockstep, then the torch update.
    for name, flags in (("default", ()), ("python_loop", ("--loop", "python")), ("torch", ("--update-kernel",
                                                                                          "torch"))):
        wall, steps = min((end_to_end(episodes, flags)
                           for _ in range(1 if args.quick else 2)), key=lambda x: x[0] / x[1])
        batched_steps = steps / runs  # batched env steps (every run steps together until it finishes)
        per_step = wall / batched_steps
        figures[f"end_to_end_{name}_wall_s"] = round(wall, 1)
        figures[f"end_to_end_{name}_ratio"] = round(naive_step / per_step, 1)
        say(f"end to end, train.py 10 seeds x 6 agents x {episodes} episodes, "
            f"{' '.join(flags) or f'the defaults ({default_kernel} kernel, compiled lockstep)'}, "
            f"process start included: {wall:.1f} s, {steps / wall:,.0f} env "
            f"steps/s ({per_step * 1e3:.2f} ms per batched step, {per_step / g * 1e6:.1f} us per agent "
            f"update incl. acting and env); naive design {naive_step * 1e3:.1f} ms per step "
            f"-> {naive_step / per_step:.0f}x cheaper per agent update end to end", flush=True)
    # The main job's shape (scripts/main.sh: one seed of 4 agents), where the Python lockstep's
    # fixed cost per step is paid by one run alone.
    single = 100 if args.quick else 300
    figures["single_run_episodes"] = single
    for name, flags in (("default", ()), ("python_loop", ("--loop", "python"))):
        wall, steps = min((end_to_end(single, flags, agents=4, seeds=1)
                           for _ in range(1 if args.quick else 2)), key=lambda x: x[0] / x[1])
        figures[f"single_run_{name}_wall_s"] = round(wall, 1)
        figures[f"single_run_{name}_steps_per_s"] = round(steps / wall)
        say(f"one run, train.py --agents 4 --seed 0 --episodes {single} {' '.join(flags)}: {wall:.1f} s, "
            f"{steps / wall:,.0f} env steps/s (process start included)", flush=True)
    if args.json:  # the lockstep table is a study of stack sizes, not a headline figure
        print(json.dumps(figures))
        return

    # How the cost of one lockstep grows with the learners stacked in one process: what a
    # worker gains by holding more runs (e.g. every team size of the grid) at once.
    print(f"{'stack':>22} {'G':>5} {'ms per lockstep':>16} {'us per learner':>15}")
    for label, runs in STACKS:
        g = sum(n for n, _ in runs)
        cost = min(lockstep_cost(runs, 10 if args.quick else 20) for _ in range(repeats if g < 180 else 1))
        print(f"{label:>22} {g:>5} {cost * 1e3:>16.2f} {cost / g * 1e6:>15.1f}", flush=True)


if __name__ == "__main__":
    main()
