"""The whole learner update as one Numba kernel, against `StackedDQN.update` (torch), issue 12.

    .venv/bin/python bench/numba_learner.py            # G = 6, 60, 90, 180; 200 updates a batch, best of 5
    .venv/bin/python bench/numba_learner.py --quick    # 100 updates a batch, best of 3

`fused_update` does for every learner g, in one call and one pass over g:
the target net's forward pass on s' and the TD target y (eq. 3), the online
forward pass on s, the loss mean_b (y - Q(s, a))^2 (eq. 2), its gradient by
hand (eq. 4) and one Adam step: the steps of `agents.dqn`'s `td_targets`,
`td_loss_and_gradient` and `adam_step`, in float32, in place on numpy views
of the StackedDQN tensors (`tensor.numpy()` shares memory). It covers the
default learner only: double_dqn=False (eq. 3's max), tied=1 (no parameter
sharing), rows=None (every learner updated) and the paper's 9 -> 16 -> 7
network, whose sizes are compile-time constants here.

The bench checks that from the same parameters and Adam state the kernel and
torch agree after 1 and 100 updates (with a target sync every 5 updates, as
in training), then times both single-threaded, interleaved batch by batch so
that a load on the machine falls on both alike. Both are timed on the same
pre-sampled minibatches (sampling excluded); the Numba figure includes
making the numpy views of the tensors in every call, as a drop-in `update`
would. Compile time is the first call in a fresh process with an empty
cache; the cache load is the first call in a second fresh process.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
import torch
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.dqn import DQNConfig, NetShape, RunReplay, StackedDQN, init_params  # noqa: E402

# The network's sizes as literals, not read from NetShape: Numba freezes globals into
# the compiled (and cached) kernel, and the cache is invalidated by this file's changes
# only. Constant sizes let LLVM unroll and vectorize the short loops (an earlier,
# sample-by-sample version of this kernel went from 18.6 to 10.6 us per learner with them).
OBS_SIZE, HIDDEN, N_OUT = 9, 16, 7  # N_OUT: V and 6 advantages
N_ACTIONS = N_OUT - 1
B1 = OBS_SIZE * HIDDEN  # offsets in a flat row [W1 (D x H), b1 (H), W2 (H x O), b2 (O)]; W1 at 0
W2 = B1 + HIDDEN
B2 = W2 + HIDDEN * N_OUT
N_PARAMS = B2 + N_OUT
KERNEL_SHAPE = NetShape(OBS_SIZE, HIDDEN, N_ACTIONS)
assert {name: start for name, (start, _) in KERNEL_SHAPE.offsets.items()} == {
    "w1": 0, "b1": B1, "w2": W2, "b2": B2} and KERNEL_SHAPE.n_params == N_PARAMS

N_AGENTS = 6  # agents per run, as bench/learner.py's stacks
POOL = 8  # distinct minibatches the timing cycles through
# Relative differences are taken against max(|torch value|, REL_FLOOR): parameters
# are O(0.1), and one that sits near 0 would otherwise turn rounding into a huge ratio.
REL_FLOOR = 1e-3
# Parameter agreement asserted by tests/test_numba_learner.py (G = 12, 20 updates). The two
# sum in different orders, so they differ by rounding (about 6e-8 there); Adam divides a
# gradient by its own root mean square, which blows rounding up where a gradient is near 0
# (up to 4e-7 seen after one update). A wrong term would move a step by O(lr) = 1e-3.
ATOL = 1e-5


@njit(cache=True, fastmath=False)
def forward_lanes(x_t, net, g, batch, pre_t, hidden_t, out_t):
    """The forward pass (agents.dqn.forward) of a whole minibatch under learner g's row of `net`.

    x_t [D, B] (the minibatch transposed) -> pre_t, hidden_t [H, B] and out_t
    [O, B] (row 0 V, rows 1..A the advantages). The batch is the innermost
    loop: its samples are independent, so LLVM vectorizes over them without
    fastmath, and each sum still adds its terms in order.
    """
    zero = np.float32(0.0)
    for h in range(HIDDEN):
        for b in range(batch):
            pre_t[h, b] = zero
        for i in range(OBS_SIZE):
            w = net[g, i * HIDDEN + h]
            for b in range(batch):
                pre_t[h, b] += x_t[i, b] * w
        bias = net[g, B1 + h]
        for b in range(batch):
            pre_t[h, b] += bias
            hidden_t[h, b] = max(pre_t[h, b], zero)
    for o in range(N_OUT):
        for b in range(batch):
            out_t[o, b] = zero
        for h in range(HIDDEN):
            w = net[g, W2 + h * N_OUT + o]
            for b in range(batch):
                out_t[o, b] += hidden_t[h, b] * w
        bias = net[g, B2 + o]
        for b in range(batch):
            out_t[o, b] += bias


@njit(cache=True, fastmath=False)
def fused_update(obs, actions, rewards, next_obs, terminal,
                 params, target, exp_avg, exp_avg_sq, adam_steps, loss_out,
                 gamma, learning_rate, beta1, beta2, eps):
    """One TD step and Adam step for each of G learners, in place; the loss before the step into loss_out.

    obs, next_obs [G, B, D] float32; actions [G, B] int64; rewards, terminal
    [G, B] float32; params, target, exp_avg, exp_avg_sq [G, P] float32 in
    NetShape's flat layout; adam_steps [G] int64, incremented; loss_out [G]
    float32. gamma and eps are float32 (torch multiplies float32 tensors by
    them in float32); learning_rate, beta1 and beta2 are float64, as
    agents.dqn.adam_step computes the bias corrections in float64 and then
    casts them. double_dqn=False only: the target is eq. (3)'s max.
    """
    n_learners, batch, _ = obs.shape
    zero, one = np.float32(0.0), np.float32(1.0)
    n_actions_f = np.float32(N_ACTIONS)
    d_loss_scale = np.float32(-2.0 / batch)
    keep1, keep2 = np.float32(1.0 - beta1), np.float32(1.0 - beta2)  # lerp weight, addcmul value
    beta2_f = np.float32(beta2)

    # Scratch, made once per call. The forward pass wants the batch innermost
    # ([., B]: vectorized over samples); the gradient sums over the batch, so it
    # wants the outputs innermost ([B, .] and the accumulators: vectorized over
    # outputs, with every sum still in order b = 0..B-1).
    x_t = np.empty((OBS_SIZE, batch), dtype=np.float32)
    pre_t = np.empty((HIDDEN, batch), dtype=np.float32)
    hidden_t = np.empty((HIDDEN, batch), dtype=np.float32)
    out_t = np.empty((N_OUT, batch), dtype=np.float32)
    d_out_t = np.empty((N_OUT, batch), dtype=np.float32)
    d_pre_t = np.empty((HIDDEN, batch), dtype=np.float32)
    hidden_bh = np.empty((batch, HIDDEN), dtype=np.float32)
    d_pre_bh = np.empty((batch, HIDDEN), dtype=np.float32)
    targets = np.empty(batch, dtype=np.float32)
    acc_h = np.empty(HIDDEN, dtype=np.float32)
    grad = np.empty(N_PARAMS, dtype=np.float32)

    for g in range(n_learners):
        # Eq. (3): y = r + gamma (1 - terminal) max_a' Q_target(s', a'); a terminal s' has no future.
        for i in range(OBS_SIZE):
            for b in range(batch):
                x_t[i, b] = next_obs[g, b, i]
        forward_lanes(x_t, target, g, batch, pre_t, hidden_t, out_t)
        for b in range(batch):
            adv_sum = zero
            for o in range(1, N_OUT):
                adv_sum += out_t[o, b]
            adv_mean = adv_sum / n_actions_f
            best = (out_t[1, b] - adv_mean) + out_t[0, b]  # Q = (A - mean A) + V, torch's order
            for o in range(2, N_OUT):
                best = max(best, (out_t[o, b] - adv_mean) + out_t[0, b])
            targets[b] = rewards[g, b] + gamma * (one - terminal[g, b]) * best

        # Online forward pass on s and the loss of eq. (2), mean_b (y - Q(s, a))^2.
        for i in range(OBS_SIZE):
            for b in range(batch):
                x_t[i, b] = obs[g, b, i]
        forward_lanes(x_t, params, g, batch, pre_t, hidden_t, out_t)
        loss = zero
        for b in range(batch):
            adv_sum = zero
            for o in range(1, N_OUT):
                adv_sum += out_t[o, b]
            adv_mean = adv_sum / n_actions_f
            taken = actions[g, b]
            td_error = targets[b] - ((out_t[1 + taken, b] - adv_mean) + out_t[0, b])
            loss += td_error * td_error
            # Eq. (4): dL/dQ(s, a) = -2 (y - Q) / B on the taken action only; through
            # Q = V + A - mean(A): dV = dQ_a, dA_j = [j = a] dQ_a - dQ_a / A.
            d_q = td_error * d_loss_scale
            d_mean = d_q / n_actions_f
            d_out_t[0, b] = d_q
            for j in range(N_ACTIONS):
                d_out_t[1 + j, b] = (d_q if j == taken else zero) - d_mean
        loss_out[g] = loss / np.float32(batch)

        # Eq. (4) through the head into the hidden layer: d_pre = d_out W2^T, zero where the ReLU was off.
        for h in range(HIDDEN):
            for b in range(batch):
                d_pre_t[h, b] = zero
            for o in range(N_OUT):
                w = params[g, W2 + h * N_OUT + o]
                for b in range(batch):
                    d_pre_t[h, b] += d_out_t[o, b] * w
            for b in range(batch):
                if pre_t[h, b] <= zero:
                    d_pre_t[h, b] = zero
        for b in range(batch):
            for h in range(HIDDEN):
                hidden_bh[b, h] = hidden_t[h, b]
                d_pre_bh[b, h] = d_pre_t[h, b]
        # The parameter gradient, sums over the batch: dW2 = hidden^T d_out, db2 = sum_b d_out,
        # dW1 = x^T d_pre, db1 = sum_b d_pre.
        for o in range(N_OUT):
            bias_sum = zero
            for h in range(HIDDEN):
                acc_h[h] = zero
            for b in range(batch):
                d = d_out_t[o, b]
                bias_sum += d
                for h in range(HIDDEN):
                    acc_h[h] += hidden_bh[b, h] * d
            grad[B2 + o] = bias_sum
            for h in range(HIDDEN):
                grad[W2 + h * N_OUT + o] = acc_h[h]
        for h in range(HIDDEN):
            acc_h[h] = zero
        for b in range(batch):
            for h in range(HIDDEN):
                acc_h[h] += d_pre_bh[b, h]
        for h in range(HIDDEN):
            grad[B1 + h] = acc_h[h]
        for i in range(OBS_SIZE):
            for h in range(HIDDEN):
                acc_h[h] = zero
            for b in range(batch):
                x = x_t[i, b]
                for h in range(HIDDEN):
                    acc_h[h] += x * d_pre_bh[b, h]
            for h in range(HIDDEN):
                grad[i * HIDDEN + h] = acc_h[h]

        # Adam as torch.optim.Adam (agents.dqn.adam_step): bias corrections in float64 per learner.
        adam_steps[g] += 1
        step = np.float64(adam_steps[g])
        step_size = np.float32(learning_rate / (1.0 - beta1 ** step))
        bias2_sqrt = np.float32(np.sqrt(1.0 - beta2 ** step))
        for k in range(N_PARAMS):
            m = exp_avg[g, k] + keep1 * (grad[k] - exp_avg[g, k])  # lerp_(grad, 1 - beta1)
            v = exp_avg_sq[g, k] * beta2_f + keep2 * grad[k] * grad[k]  # mul_(beta2).addcmul_
            exp_avg[g, k] = m
            exp_avg_sq[g, k] = v
            params[g, k] -= (m * step_size) / (np.sqrt(v) / bias2_sqrt + eps)


def kernel_args(net: StackedDQN, batch: tuple[torch.Tensor, ...], loss: np.ndarray) -> tuple:
    """`fused_update`'s arguments for `net` and a minibatch (obs, actions, rewards, next_obs, terminal)."""
    if net.config.double_dqn or net.tied != 1 or net.shape != KERNEL_SHAPE:
        raise ValueError(f"fused_update: double_dqn=False, tied=1 and {KERNEL_SHAPE} only")
    cfg = net.config
    return (*(x.numpy() for x in batch), net.params.numpy(), net.target.numpy(), net.exp_avg.numpy(),
            net.exp_avg_sq.numpy(), net.adam_steps.numpy(), loss, np.float32(cfg.gamma),
            float(cfg.learning_rate), float(cfg.adam_beta1), float(cfg.adam_beta2), np.float32(cfg.adam_eps))


def numba_update(net: StackedDQN, obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
                 next_obs: torch.Tensor, terminal: torch.Tensor) -> torch.Tensor:
    """`net.update(obs, actions, rewards, next_obs, terminal)` by `fused_update`; the loss [G]."""
    loss = np.empty(net.params.shape[0], dtype=np.float32)
    fused_update(*kernel_args(net, (obs, actions, rewards, next_obs, terminal), loss))
    return torch.from_numpy(loss)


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

    def net(self) -> StackedDQN:
        return StackedDQN(self.config, self.shape, self.init)

    def minibatch(self) -> tuple[torch.Tensor, ...]:
        """obs, actions, rewards, next_obs, terminal [G, B, ...] as the trainer samples them."""
        idx = self.rng.integers(0, self.config.buffer_size, (self.g, self.config.batch_size))
        return self.replay.sample(np.repeat(np.arange(self.n_runs), self.n_agents),
                                  np.tile(np.arange(self.n_agents), self.n_runs), idx)


def compare(setup: Setup, updates: int) -> dict[str, float]:
    """Torch and the kernel from the same start, `updates` updates on the same minibatches
    (target sync every `target_update_every`): how far their parameters and losses end apart."""
    by_torch, by_numba = setup.net(), setup.net()
    for step in range(updates):
        batch = setup.minibatch()
        loss_torch, loss_numba = by_torch.update(*batch), numba_update(by_numba, *batch)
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
    """Best seconds per update call of torch and of the kernel, batches of `updates` alternating."""
    pool = [setup.minibatch() for _ in range(POOL)]
    by_torch, by_numba = setup.net(), setup.net()
    numba_update(by_numba, *pool[0])  # compiled (or loaded) before any timing
    best = {"torch": np.inf, "numba": np.inf}
    for _ in range(repeats):
        for name, net, step in (("torch", by_torch, StackedDQN.update), ("numba", by_numba, numba_update)):
            start = time.perf_counter()
            for k in range(updates):
                step(net, *pool[k % POOL])
            best[name] = min(best[name], (time.perf_counter() - start) / updates)
    return best["torch"], best["numba"]


def first_call_seconds() -> float:
    """Wall time of the kernel's first call in this process (compiling it, or loading it from the cache)."""
    setup = Setup(6)
    args = kernel_args(setup.net(), setup.minibatch(), np.empty(setup.g, dtype=np.float32))
    start = time.perf_counter()
    fused_update(*args)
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
