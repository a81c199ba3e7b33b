"""The whole learner update as one Numba kernel: `DQNConfig.update_kernel = "numba"`.

`fused_update` does for every learner, in one call and one pass over it:
the target net's forward pass on s' and the TD target y (eq. 3), the online
forward pass on s, the loss mean_b (y - Q(s, a))^2 (eq. 2), its gradient by
hand (eq. 4) and one Adam step: the steps of `agents.dqn`'s `td_targets`,
`td_loss_and_gradient` and `adam_step`, in float32, in place on numpy views
of the StackedDQN tensors (`tensor.numpy()` shares memory). It covers
double_dqn=False (eq. 3's max) and a dueling network of 16 hidden units and 6
actions, those sizes being compile-time constants here, on any number of inputs
(the paper's 9, or more with the sensor's extra readings and the agent's index);
tied groups (parameter sharing) take one step with their learners' mean
gradient. agents.net_shape.fused_kernel_refusal names the rest, which
update_kernel "auto" (the default) trains with torch and "numba" refuses.

torch (agents.dqn) stays the reference: the kernel sums in another order, so
the two agree to rounding, not to the bit (ATOL below; tests/test_numba_learner.py).
A run trained with the kernel is bit-reproducible on its own (same seed, same
bits) but is not the same run as with torch, so config.json records the kernel
and a resume with the other is refused. Timings: bench/numba_learner.py.
"""

from __future__ import annotations

import numpy as np
import torch
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from agents import net_shape
from agents.net_shape import FUSED_HIDDEN, NetShape
from sim import regions
from sim.jit_cache import invalidate_stale
from sim.kernel import agent_index_feature
from sim.regions import N_ACTIONS

# The hidden and output sizes as literals, not read from NetShape: Numba freezes globals into
# the compiled (and cached) kernel, and the cache is invalidated by this file's changes only.
# Constant sizes let LLVM unroll and vectorize the loops over units (an earlier, sample-by-sample
# version of this kernel went from 18.6 to 10.6 us per learner with them); the number of inputs
# is a constant too, one compiled kernel per width (`inputs_token`).
HIDDEN, N_OUT = 16, N_ACTIONS + 1  # N_OUT: V and the advantages
assert HIDDEN == FUSED_HIDDEN, "agents.net_shape.FUSED_HIDDEN must be the hidden size compiled here"
assert {name: start for name, (start, _) in NetShape(9, HIDDEN, N_ACTIONS).offsets.items()} == {
    "w1": 0, "b1": 9 * HIDDEN, "w2": 10 * HIDDEN, "b2": 10 * HIDDEN + HIDDEN * N_OUT}

# Parameter agreement asserted by tests/test_numba_learner.py (G = 12, 20 updates). The two
# sum in different orders, so they differ by rounding (about 6e-8 there); Adam divides a
# gradient by its own root mean square, which blows rounding up where a gradient is near 0
# (up to 4e-7 seen after one update). A wrong term would move a step by O(lr) = 1e-3.
ATOL = 1e-5
FLOAT32_TINY = np.float32(np.finfo(np.float32).tiny)  # the smallest normal float32, 1.2e-38
FLOATS_PER_LINE = 16  # float32 values in a 64-byte cache line


def network_inputs(n_params: int) -> int:
    """The inputs D of a network whose flat rows [W1 (D x H), b1 (H), W2 (H x O), b2 (O)] are
    n_params wide."""
    return (n_params - HIDDEN - HIDDEN * N_OUT - N_OUT) // HIDDEN


def inputs_token(n_inputs: int) -> tuple[int, ...]:
    """A network's number of inputs as Numba compiles it: the length of a tuple is part of the
    tuple's type, so each kernel is compiled (and cached) once per width with it as a constant,
    which lets LLVM unroll the loops over inputs (a width read at run time cost 50 % more)."""
    return (0,) * n_inputs


@intrinsic
def prefetch(typingctx, array, flat_index):
    """Ask the CPU to bring element `flat_index` of the C-contiguous `array` into its caches
    (llvm.prefetch: a read, kept in every level); no effect on any value."""
    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, value=args[0]).data
        byte_pointer = ir.IntType(8).as_pointer()
        int32 = ir.IntType(32)
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_pointer, int32, int32, int32]),
            "llvm.prefetch.p0")
        address = builder.bitcast(builder.gep(data, [args[1]]), byte_pointer)
        builder.call(function, [address, int32(0), int32(3), int32(1)])  # read, keep, data cache
        return context.get_dummy_value()
    return types.void(array, flat_index), codegen


@njit(cache=True, fastmath=False, error_model="numpy")
def prefetch_minibatch(data, action_table, run, agent, indices, j):
    """Prefetch learner j's minibatch rows of the replay tables (`fused_update`): the rows lie at
    random in a replay of megabytes, and waiting for them was 24 % of an update (perf, 22 Dec:
    the loads of `load_inputs`); asked for one learner ahead, they arrive during its predecessor's
    arithmetic."""
    width, n_agents, capacity = data.shape[2], action_table.shape[2], data.shape[1]
    for b in range(indices.shape[1]):
        row = run * capacity + indices[j, b]
        for column in range(0, width, FLOATS_PER_LINE):  # every cache line the row touches
            prefetch(data, row * width + column)
        prefetch(data, row * width + width - 1)
        prefetch(action_table, row * n_agents + agent)


@njit(cache=True, fastmath=False, error_model="numpy")
def forward_lanes(x_t, net, g, batch, pre_t, hidden_t, out_t, inputs):
    """The forward pass (agents.dqn.forward) of a whole minibatch under learner g's row of `net`.

    x_t [D, B] (the minibatch transposed; D = len(inputs), `inputs_token`) -> pre_t, hidden_t [H, B] and out_t
    [O, B] (row 0 V, rows 1..A the advantages). The batch is the innermost
    loop: its samples are independent, so LLVM vectorizes over them without
    fastmath, and each sum still adds its terms in order.
    """
    zero = np.float32(0.0)
    d = len(inputs)
    b1 = d * HIDDEN
    w2 = b1 + HIDDEN
    b2 = w2 + HIDDEN * N_OUT
    for h in range(HIDDEN):
        bias = net[g, b1 + h]
        for b in range(batch):
            acc = zero
            for i in range(d):
                acc += x_t[i, b] * net[g, i * HIDDEN + h]
            acc += bias
            pre_t[h, b] = acc
            hidden_t[h, b] = max(acc, zero)
    for o in range(N_OUT):
        bias = net[g, b2 + o]
        for b in range(batch):
            acc = zero
            for h in range(HIDDEN):
                acc += hidden_t[h, b] * net[g, w2 + h * N_OUT + o]
            out_t[o, b] = acc + bias


@njit(cache=True, fastmath=False, error_model="numpy")
def advantage_means(out_t, means):
    """means [B] <- mean_a A(s_b, a) of each column b of `forward_lanes`' output: a sample's
    advantages summed in order from 0, the batch innermost so that the samples share lanes."""
    for b in range(means.shape[0]):
        means[b] = np.float32(0.0)
    for o in range(1, N_OUT):
        for b in range(means.shape[0]):
            means[b] += out_t[o, b]
    for b in range(means.shape[0]):
        means[b] /= np.float32(N_ACTIONS)


@njit(cache=True, fastmath=False, error_model="numpy")
def load_inputs(x_t, data, run, indices, j, first_column, index_value):
    """x_t [D, B] <- learner j's minibatch of observations (columns first_column.. of table row
    `run`, transitions indices[j] [B]) and, where the network reads one more input, its agent's index."""
    width, capacity = data.shape[2], data.shape[1]
    d_table = (width - 2) // 2
    flat = data.reshape(-1)  # one index an element: Numba wraps each signed index on its own
    for b in range(indices.shape[1]):
        start = np.uint64((run * capacity + indices[j, b]) * width + first_column)
        for i in range(d_table):
            x_t[i, b] = flat[start + np.uint64(i)]
    if x_t.shape[0] > d_table:
        for b in range(indices.shape[1]):
            x_t[d_table, b] = index_value


@njit(cache=True, fastmath=False, error_model="numpy")
def fused_update(data, action_table, runs, agents, indices, index_feature, rows, tied, inputs,
                 params, target, exp_avg, exp_avg_sq, adam_steps, loss_out,
                 gamma, learning_rate, beta1, beta2, eps):
    """One TD step and Adam step for each of L learners, in place; the loss before the step into loss_out.

    Learner j's network is row rows[j] of params, target, exp_avg, exp_avg_sq [G, P] (float32,
    NetShape's flat layout) and adam_steps [G] (int64, incremented); its minibatch is the
    transitions indices[j] [B] of table row runs[j], with agent agents[j]'s actions, read where
    they lie (`replay_table`, `batch_table`): data [R, C, 2D + 2] float32 rows (s, s', r,
    terminal) and action_table [R, C, N] int64; the indices are in range, as Numba does not
    check. The networks have len(inputs) inputs (`inputs_token`); one of D + 1 reads
    index_feature[j] (its agent's index, sim.kernel.agent_index_feature) after the D of the
    table. Rows g // tied are tied groups
    (parameter sharing), rows ascending so that a group's learners are consecutive: the
    group takes one step with the mean of its learners' gradients, and every row of the
    group is that step's result (with tied 1 each learner its own step). loss_out [L] float32.
    gamma and eps are float32 (torch multiplies float32 tensors by them in float32);
    learning_rate, beta1 and beta2 are float64, as agents.dqn.adam_step computes the bias
    corrections in float64 and then casts them. double_dqn=False only: the target is eq. (3)'s max.
    """
    n_learners, batch = indices.shape
    d, n_params = len(inputs), params.shape[1]
    b1 = d * HIDDEN
    w2 = b1 + HIDDEN
    b2 = w2 + HIDDEN * N_OUT
    d_table = (data.shape[2] - 2) // 2
    zero, one = np.float32(0.0), np.float32(1.0)
    n_actions_f = np.float32(N_ACTIONS)
    d_loss_scale = np.float32(-2.0 / batch)
    keep1, keep2 = np.float32(1.0 - beta1), np.float32(1.0 - beta2)  # lerp weight, addcmul value
    beta2_f = np.float32(beta2)

    # Scratch, made once per call. The forward pass wants the batch innermost
    # ([., B]: vectorized over samples); the gradient sums over the batch, so it
    # wants the outputs innermost ([B, .] and the accumulators: vectorized over
    # outputs, with every sum still in order b = 0..B-1).
    x_t = np.empty((d, batch), dtype=np.float32)
    pre_t = np.empty((HIDDEN, batch), dtype=np.float32)
    hidden_t = np.empty((HIDDEN, batch), dtype=np.float32)
    out_t = np.empty((N_OUT, batch), dtype=np.float32)
    d_out_t = np.empty((N_OUT, batch), dtype=np.float32)
    d_pre_t = np.empty((HIDDEN, batch), dtype=np.float32)
    hidden_bh = np.empty((batch, HIDDEN), dtype=np.float32)
    d_pre_bh = np.empty((batch, HIDDEN), dtype=np.float32)
    targets = np.empty(batch, dtype=np.float32)
    adv_means = np.empty(batch, dtype=np.float32)
    d_means = np.empty(batch, dtype=np.float32)
    taken = np.empty(batch, dtype=np.int64)
    acc_oh = np.empty((N_OUT, HIDDEN), dtype=np.float32)  # dW2's sums, by output
    acc_ih = np.empty((d + 1, HIDDEN), dtype=np.float32)  # dW1's by input, then db1's
    grad = np.empty(n_params, dtype=np.float32)  # one learner's gradient
    group_grad = np.empty(n_params, dtype=np.float32)  # its tied group's sum, then mean

    j = 0
    if n_learners > 0:
        prefetch_minibatch(data, action_table, runs[0], agents[0], indices, 0)
    while j < n_learners:
        group = rows[j] // tied
        count = 0
        while j < n_learners and rows[j] // tied == group:
            g, run, agent = rows[j], runs[j], agents[j]
            if j + 1 < n_learners:
                prefetch_minibatch(data, action_table, runs[j + 1], agents[j + 1], indices, j + 1)
            # Eq. (3): y = r + gamma (1 - terminal) max_a' Q_target(s', a'); a terminal s' has no future.
            load_inputs(x_t, data, run, indices, j, d_table, index_feature[j])
            forward_lanes(x_t, target, g, batch, pre_t, hidden_t, out_t, inputs)
            # Sample by sample as torch computes them, the batch innermost (lanes): targets holds
            # max_a' Q_target(s', a') until the last pass makes it y.
            advantage_means(out_t, adv_means)
            for b in range(batch):
                targets[b] = (out_t[1, b] - adv_means[b]) + out_t[0, b]  # Q = (A - mean A) + V, torch's order
            for o in range(2, N_OUT):
                for b in range(batch):
                    targets[b] = max(targets[b], (out_t[o, b] - adv_means[b]) + out_t[0, b])
            for b in range(batch):
                row = indices[j, b]
                reward, terminal = data[run, row, 2 * d_table], data[run, row, 2 * d_table + 1]
                targets[b] = reward + gamma * (one - terminal) * targets[b]

            # Online forward pass on s and the loss of eq. (2), mean_b (y - Q(s, a))^2.
            load_inputs(x_t, data, run, indices, j, 0, index_feature[j])
            forward_lanes(x_t, params, g, batch, pre_t, hidden_t, out_t, inputs)
            advantage_means(out_t, adv_means)
            loss = zero
            for b in range(batch):
                taken[b] = action_table[run, indices[j, b], agent]
                td_error = targets[b] - ((out_t[1 + taken[b], b] - adv_means[b]) + out_t[0, b])
                loss += td_error * td_error
                # Eq. (4): dL/dQ(s, a) = -2 (y - Q) / B on the taken action only; through
                # Q = V + A - mean(A): dV = dQ_a, dA_j = [j = a] dQ_a - dQ_a / A.
                d_out_t[0, b] = td_error * d_loss_scale
                d_means[b] = d_out_t[0, b] / n_actions_f
            for a in range(N_ACTIONS):
                for b in range(batch):
                    d_out_t[1 + a, b] = (d_out_t[0, b] if a == taken[b] else zero) - d_means[b]
            loss_out[j] = loss / np.float32(batch)

            # Eq. (4) through the head into the hidden layer: d_pre = d_out W2^T, zero where the ReLU was off.
            for h in range(HIDDEN):
                for b in range(batch):
                    d_pre_t[h, b] = zero
                for o in range(N_OUT):
                    w = params[g, w2 + h * N_OUT + o]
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
            # Every unit's sum runs over b in order; all units advance together a sample at a
            # time, so the sums are independent chains (one unit at a time waited on each add).
            for o in range(N_OUT):
                for h in range(HIDDEN):
                    acc_oh[o, h] = zero
            for b in range(batch):
                for o in range(N_OUT):
                    dv = d_out_t[o, b]
                    for h in range(HIDDEN):
                        acc_oh[o, h] += hidden_bh[b, h] * dv
            for o in range(N_OUT):
                bias_sum = zero
                for b in range(batch):
                    bias_sum += d_out_t[o, b]
                grad[b2 + o] = bias_sum
                for h in range(HIDDEN):
                    grad[w2 + h * N_OUT + o] = acc_oh[o, h]
            for i in range(d + 1):  # rows 0..D-1: dW1, row D: db1
                for h in range(HIDDEN):
                    acc_ih[i, h] = zero
            for b in range(batch):
                for h in range(HIDDEN):
                    acc_ih[d, h] += d_pre_bh[b, h]
                for i in range(d):
                    x = x_t[i, b]
                    for h in range(HIDDEN):
                        acc_ih[i, h] += x * d_pre_bh[b, h]
            for h in range(HIDDEN):
                grad[b1 + h] = acc_ih[d, h]
            for i in range(d):
                for h in range(HIDDEN):
                    grad[i * HIDDEN + h] = acc_ih[i, h]
            for k in range(n_params):  # a tied group's gradients summed in learner order
                group_grad[k] = grad[k] if count == 0 else group_grad[k] + grad[k]
            count += 1
            j += 1
        if count > 1:  # their mean (StackedDQN's tied update)
            for k in range(n_params):
                group_grad[k] /= np.float32(count)

        # Adam as torch.optim.Adam (agents.dqn.adam_step): bias corrections in float64 per learner.
        g = group * tied  # the group's first row (with tied 1, the learner's own)
        adam_steps[g] += 1
        step = np.float64(adam_steps[g])
        step_size = np.float32(learning_rate / (1.0 - beta1 ** step))
        bias2_sqrt = np.float32(np.sqrt(1.0 - beta2 ** step))
        for k in range(n_params):
            m = exp_avg[g, k] + keep1 * (group_grad[k] - exp_avg[g, k])  # lerp_(grad, 1 - beta1)
            v = exp_avg_sq[g, k] * beta2_f + keep2 * group_grad[k] * group_grad[k]  # mul_(beta2).addcmul_
            params[g, k] -= (m * step_size) / (np.sqrt(v) / bias2_sqrt + eps)
            # Moments that decay into the subnormal range are stored as 0 (flush to zero): a
            # parameter whose gradient stays 0 (a dead ReLU unit) has its v shrink by beta2 a step
            # and spend some 16,000 steps there, where each multiply costs about 100 cycles (23 % of
            # the kernel late in a grid run). Its step is below 1e-30 either way.
            exp_avg[g, k] = m if abs(m) >= FLOAT32_TINY else zero
            exp_avg_sq[g, k] = v if v >= FLOAT32_TINY else zero
        for member in range(g + 1, g + tied):  # the group's other rows: the same network
            params[member] = params[g]
            exp_avg[member] = exp_avg[g]
            exp_avg_sq[member] = exp_avg_sq[g]
            adam_steps[member] = adam_steps[g]


@njit(cache=True, fastmath=False, error_model="numpy")
def greedy_kernel(obs, params, actions, inputs):
    """argmax_a Q(s, a) (ties: the lowest action) of each learner g for its obs [G, B, D], into
    actions [G, B] (D = len(inputs), `inputs_token`): agents.dqn.greedy_actions by the
    kernel's own forward pass (`forward_lanes`), so the actions a numba run takes are those of
    its own Q."""
    n_learners, batch = obs.shape[0], obs.shape[1]
    d = len(inputs)
    x_t = np.empty((d, batch), dtype=np.float32)
    pre_t = np.empty((HIDDEN, batch), dtype=np.float32)
    hidden_t = np.empty((HIDDEN, batch), dtype=np.float32)
    out_t = np.empty((N_OUT, batch), dtype=np.float32)
    adv_means = np.empty(batch, dtype=np.float32)
    for g in range(n_learners):
        for b in range(batch):
            for i in range(d):
                x_t[i, b] = obs[g, b, i]
        forward_lanes(x_t, params, g, batch, pre_t, hidden_t, out_t, inputs)
        advantage_means(out_t, adv_means)
        for b in range(batch):  # Q = (A - mean A) + V, torch's order
            best, best_q = 0, (out_t[1, b] - adv_means[b]) + out_t[0, b]
            for a in range(1, N_ACTIONS):
                q = (out_t[1 + a, b] - adv_means[b]) + out_t[0, b]
                if q > best_q:
                    best, best_q = a, q
            actions[g, b] = best


def greedy(params: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
    """`StackedDQN.greedy` by `greedy_kernel`: actions [G, B] for obs [G, B, D]."""
    actions = np.empty(obs.shape[:2], dtype=np.int64)
    greedy_kernel(obs.numpy(), params.numpy(), actions, inputs_token(obs.shape[2]))
    return torch.from_numpy(actions)


def replay_table(replay, runs: np.ndarray, agents: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, ...]:
    """The minibatches `replay.sample(runs, agents, indices)` as `fused_update` reads them: from
    the replay's own tensors (numpy views), no copy."""
    return (replay.data.numpy(), replay.actions.numpy(), np.asarray(runs, dtype=np.int64),
            np.asarray(agents, dtype=np.int64), np.asarray(indices, dtype=np.int64))


def batch_table(obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor, next_obs: torch.Tensor,
                terminal: torch.Tensor) -> tuple[np.ndarray, ...]:
    """Given minibatches (obs, next_obs [G, B, D], actions, rewards, terminal [G, B]) as a table
    of G rows of B transitions each, learner g reading its row in order."""
    g, b, _ = obs.shape
    data = torch.cat([obs, next_obs, rewards.unsqueeze(-1), terminal.unsqueeze(-1)], dim=-1).numpy()
    return (data, actions.unsqueeze(-1).numpy(), np.arange(g, dtype=np.int64), np.zeros(g, dtype=np.int64),
            np.tile(np.arange(b, dtype=np.int64), (g, 1)))


def fused_step(config, params: torch.Tensor, target: torch.Tensor, exp_avg: torch.Tensor,
               exp_avg_sq: torch.Tensor, adam_steps: torch.Tensor, table: tuple[np.ndarray, ...],
               rows: np.ndarray, tied: int, agent_index: np.ndarray | None = None) -> torch.Tensor:
    """`StackedDQN.update` of learners `rows` (ascending where tied > 1) of the stack whose
    state these [G, .] tensors are, in place, by `fused_update` on the minibatches of `table`
    (`replay_table` or `batch_table`), with `agent_index` [L] the index each network reads
    (sensor.observe_agent_index); the loss [L]."""
    rows = np.asarray(rows, dtype=np.int64)
    table_inputs = (table[0].shape[2] - 2) // 2
    expected = table_inputs + (agent_index is not None)
    net_inputs = network_inputs(params.shape[1])
    if net_inputs != expected:
        raise ValueError(f"agent_index: a network of {net_inputs} inputs reads {table_inputs} observations"
                         f"{' and the agent index' if agent_index is not None else ''}")
    feature = (np.zeros(rows.size, dtype=np.float32) if agent_index is None
               else agent_index_feature(agent_index))
    loss = np.empty(rows.size, dtype=np.float32)
    fused_update(*table, feature, rows, tied, inputs_token(net_inputs), params.numpy(), target.numpy(),
                 exp_avg.numpy(), exp_avg_sq.numpy(), adam_steps.numpy(), loss, np.float32(config.gamma),
                 float(config.learning_rate), float(config.adam_beta1), float(config.adam_beta2),
                 np.float32(config.adam_eps))
    return torch.from_numpy(loss)


invalidate_stale(globals(), [net_shape, regions])  # their constants are frozen into the update
