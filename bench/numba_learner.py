"""The learner update as one Numba kernel (agents.numba_update) against the torch one.

    .venv/bin/python bench/numba_learner.py            # G = 6, 60, 90, 180; 200 updates a batch, best of 5
    .venv/bin/python bench/numba_learner.py --quick    # 100 updates a batch, best of 3

`agents.numba_update.fused_update` (update_kernel "numba") does the whole
update of every learner in one call; see that module.

The bench checks that from the same parameters and Adam state the kernel and
torch agree after 1 and 100 updates (with a target sync every 5 updates, as
in training), then times both single-threaded, interleaved batch by batch so
that a load on the machine falls on both alike. Both are timed on the same
minibatch indices into a full replay, sampling included, as the trainer calls
them (`StackedDQN.update_from_replay`: torch gathers the minibatch, then
updates; the kernel reads it from the replay where it lies); the Numba figure
includes making the numpy views of the tensors in every call. Compile time is
the first call in a fresh process with an empty cache; the cache load is the
first call in a second fresh process.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.dqn import DQNConfig, NetShape, RunReplay, StackedDQN, init_params  # noqa: E402

N_AGENTS = 6  # agents per run, as bench/learner.py's stacks
POOL = 8  # distinct minibatches the timing cycles through
# Relative differences are taken against max(|torch value|, REL_FLOOR): parameters
# are O(0.1), and one that sits near 0 would otherwise turn rounding into a huge ratio.
REL_FLOOR = 1e-3


class Setup:
    """G = R runs x n agents of learners and a full replay of their runs, as bench/learner.py builds them."""

    def __init__(self, g: int, seed: int = 0) -> None:
        self.config, self.shape = DQNConfig(), NetShape()
        self.n_runs = max(1, g // N_AGENTS)
        self.n_agents = g // self.n_runs
        self.g = self.n_runs * self.n_agents
        self.init = init_params(self.shape, torch.Generator().manual_seed(seed), self.g)
        cap = self.config.buffer_size
        self.replay = RunReplay(self.n_runs, self.n_agents, cap, self.shape.obs_size)
        rng = np.random.default_rng(seed)
        runs = np.arange(self.n_runs)
        for _ in range(cap):
            self.replay.add(runs, rng.random((self.n_runs, 9), dtype=np.float32),
                            rng.integers(0, 6, (self.n_runs, self.n_agents)), rng.normal(size=self.n_runs),
                            rng.random((self.n_runs, 9), dtype=np.float32), rng.random(self.n_runs) < 0.1)
        self.rng = np.random.default_rng(seed + 1)

    def net(self, kernel: str = "torch") -> StackedDQN:
        return StackedDQN(replace(self.config, update_kernel=kernel), self.shape, self.init)

    def minibatch(self) -> tuple[torch.Tensor, ...]:
        """obs, actions, rewards, next_obs, terminal [G, B, ...] as the trainer samples them."""
        idx = self.rng.integers(0, self.config.buffer_size, (self.g, self.config.batch_size))
        return self.replay.sample(np.repeat(np.arange(self.n_runs), self.n_agents),
                                  np.tile(np.arange(self.n_agents), self.n_runs), idx)


def compare(setup: Setup, updates: int) -> dict[str, float]:
    """Torch and the kernel from the same start, `updates` updates on the same minibatches
    (target sync every `target_update_every`): how far their parameters and losses end apart."""
    by_torch, by_numba = setup.net(), setup.net("numba")
    for step in range(updates):
        batch = setup.minibatch()
        loss_torch, loss_numba = by_torch.update(*batch), by_numba.update(*batch)
        if (step + 1) % setup.config.target_update_every == 0:
            by_torch.sync_target()
            by_numba.sync_target()
    assert torch.equal(by_torch.adam_steps, by_numba.adam_steps)
    a, b = by_numba.params.numpy(), by_torch.params.numpy()
    diff = np.abs(a - b)
    return {"abs": float(diff.max()), "rel": float((diff / np.maximum(np.abs(b), REL_FLOOR)).max()),
            "loss_abs": float((loss_torch - loss_numba).abs().max()),
            "bits": bool(np.array_equal(a, b) and torch.equal(by_torch.exp_avg, by_numba.exp_avg)
                         and torch.equal(by_torch.exp_avg_sq, by_numba.exp_avg_sq))}


def time_interleaved(setup: Setup, updates: int, repeats: int) -> tuple[float, float]:
    """Best seconds per update call of torch and of the kernel, batches of `updates` alternating.

    Each call is `update_from_replay`, as the trainer makes it: torch samples (gathers) the
    minibatch, then updates; the kernel reads the minibatch from the replay itself.
    """
    runs = np.repeat(np.arange(setup.n_runs), setup.n_agents)
    agents = np.tile(np.arange(setup.n_agents), setup.n_runs)
    pool = [setup.rng.integers(0, setup.config.buffer_size, (setup.g, setup.config.batch_size))
            for _ in range(POOL)]
    by_torch, by_numba = setup.net(), setup.net("numba")
    by_numba.update_from_replay(setup.replay, runs, agents, pool[0])  # compiled (or loaded) before timing
    best = {"torch": np.inf, "numba": np.inf}
    for _ in range(repeats):
        for name, net in (("torch", by_torch), ("numba", by_numba)):
            start = time.perf_counter()
            for k in range(updates):
                net.update_from_replay(setup.replay, runs, agents, pool[k % POOL])
            best[name] = min(best[name], (time.perf_counter() - start) / updates)
    return best["torch"], best["numba"]


def first_call_seconds() -> float:
    """Wall time of the kernel's first call in this process (compiling it, or loading it from the cache)."""
    setup = Setup(6)
    net, batch = setup.net("numba"), setup.minibatch()
    start = time.perf_counter()
    net.update(*batch)
    return time.perf_counter() - start


def first_call_in_fresh_process(cache_dir: str) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    return float(subprocess.run([sys.executable, __file__, "--first-call"], check=True, env=env,
                                capture_output=True, text=True).stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--first-call", action="store_true",
                        help="print the first call's seconds of the cached kernel and exit (a fresh process)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.first_call:
        print(first_call_seconds())
        return
    updates, repeats = (100, 3) if args.quick else (200, 5)

    with tempfile.TemporaryDirectory() as cache_dir:  # an empty cache: the first process compiles
        compile_s = first_call_in_fresh_process(cache_dir)
        load_s = first_call_in_fresh_process(cache_dir)
    print(f"torch {torch.__version__}, 1 thread; numba {numba.__version__}; first call in a fresh process: "
          f"{compile_s:.2f} s compiling (empty cache), {load_s:.3f} s loading from the cache")

    print("agreement with torch, params (rel: |diff| / max(|torch|, 1e-3)):")
    for g in (6, 60, 90, 180):
        for n in (1, 100):
            c = compare(Setup(g), n)
            print(f"  G={g:>3} after {n:>3} updates: max abs {c['abs']:.2e}, max rel {c['rel']:.2e}, "
                  f"loss max abs {c['loss_abs']:.2e}, bit-identical {c['bits']}", flush=True)

    print(f"interleaved batches of {updates} updates, best of {repeats}")
    print(f"{'G':>5} {'torch us/update':>16} {'numba us/update':>16} {'torch us/learner':>17} "
          f"{'numba us/learner':>17} {'torch/numba':>12}")
    for g in (6, 60, 90, 180):
        setup = Setup(g)
        t_torch, t_numba = time_interleaved(setup, updates, repeats)
        print(f"{setup.g:>5} {t_torch * 1e6:>16.1f} {t_numba * 1e6:>16.1f} {t_torch / setup.g * 1e6:>17.2f} "
              f"{t_numba / setup.g * 1e6:>17.2f} {t_torch / t_numba:>11.2f}x", flush=True)


if __name__ == "__main__":
    main()
