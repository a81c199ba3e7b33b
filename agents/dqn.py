"""G independent dueling DQNs (Sec. 3.1, Fig. 5) with stacked parameters, one update for all.

Learner g owns row g of every tensor here: its online and target
parameters, its Adam moments and step count. Nothing mixes rows, so one
update over G learners equals G separate updates (tests/test_dqn.py), and a
learner's bits do not depend on which other learners share the batch.

The network, per learner: 9 -> 16 ReLU -> 7 outputs, column 0 is V(s) and
columns 1..6 are A(s, a); Q = V + A - mean(A) [paper: dueling DQN]. The
parameters of one learner live in one flat row of P numbers,
[W1 (D x H), b1 (H), W2 (H x 7), b2 (7)], so Adam, target copies,
gathers and checkpoints are single tensor operations. W is stored
(in, out): `x @ W1`, the transpose of `nn.Linear.weight`.

The forward and backward passes are written by hand (no autograd): for a
two-layer net they are six batched matmuls, and skipping the autograd
graph is most of the speed-up over one `nn.Module` per agent.
tests/test_learner_math.py checks them against autograd, finite differences,
plain SGD and torch.optim.Adam.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch

from agents.dqn_config import DQNConfig, epsilon  # noqa: F401  (the learner's config and schedule)
from agents.net_shape import NetShape, resolve_update_kernel  # noqa: F401  (NetShape: re-exported)
from sim.kernel import with_agent_index

# The authors' code's initializers (TF1: random_normal_initializer(0, 0.3), constant_initializer(0.1)).
AUTHORS_WEIGHT_STD = 0.3
AUTHORS_BIAS = 0.1


def init_params(shape: NetShape, generator: torch.Generator, n: int, init: str = "torch") -> torch.Tensor:
    """[n, P] initial parameters.

    torch: as `nn.Linear` draws them, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases;
    glorot: keras' Dense defaults (the paper's keras-rl), weights U(-sqrt(6/(fan_in+fan_out)), +..)
    and zero biases; authors: the authors' code, weights N(0, 0.3^2) and biases 0.1, whatever the
    fan-in. Each draws tensor after tensor from `generator`.
    """
    flat = torch.empty(n, shape.n_params)
    for name, view in shape.views(flat).items():
        fan_in = shape.obs_size if name in ("w1", "b1") else shape.hidden
        is_bias = name.startswith("b")
        if init == "torch":
            bound = 1.0 / math.sqrt(fan_in)
            view.uniform_(-bound, bound, generator=generator)
        elif init == "authors":
            if is_bias:
                view.fill_(AUTHORS_BIAS)
            else:
                view.normal_(0.0, AUTHORS_WEIGHT_STD, generator=generator)
        elif is_bias:
            view.zero_()
        else:
            fan_out = shape.hidden if name == "w1" else shape.n_out
            bound = math.sqrt(6.0 / (fan_in + fan_out))
            view.uniform_(-bound, bound, generator=generator)
    return flat


class Forward(NamedTuple):
    """What one forward pass computes, kept for the backward pass."""

    pre: torch.Tensor  # [G, B, H] hidden pre-activations
    hidden: torch.Tensor  # [G, B, H] ReLU(pre)
    q: torch.Tensor  # [G, B, A]


def forward(shape: NetShape, params: torch.Tensor, obs: torch.Tensor,
            views: dict[str, torch.Tensor] | None = None) -> Forward:
    """The one forward pass: obs [G, B, D] under params [G, P] -> Forward (Q is [G, B, A]).

    Hidden layer: ReLU(obs W1 + b1); head: out = hidden W2 + b2, column 0 V(s),
    columns 1..A the advantages; Q = V + A - mean(A) [paper: dueling DQN].
    """
    p = shape.views(params) if views is None else views
    pre = torch.baddbmm(p["b1"].unsqueeze(1), obs, p["w1"])  # [G, B, H]
    hidden = pre.clamp(min=0.0)
    out = torch.baddbmm(p["b2"].unsqueeze(1), hidden, p["w2"])  # [G, B, 1 + A]
    adv = out[..., 1:]
    return Forward(pre, hidden, adv - adv.mean(-1, keepdim=True) + out[..., :1])


def q_values(shape: NetShape, params: torch.Tensor, obs: torch.Tensor,
             views: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
    """Q [G, B, A] of obs [G, B, D] under params [G, P]."""
    return forward(shape, params, obs, views).q


def greedy_actions(shape: NetShape, params: torch.Tensor, obs: torch.Tensor,
                   views: dict[str, torch.Tensor] | None = None) -> torch.Tensor:
    """argmax_a Q(s, a) [G, B] of each of G networks for its obs [G, B, D] (ties: lowest action).

    The one greedy rule of the project: the trainer's epsilon-greedy actions
    and the greedy team policies call it, the transfer evaluation takes the
    same argmax of the q_values it also samples from (a run
    trained with update_kernel "numba" acts by the kernel's forward pass, the
    same rule to rounding: agents.numba_update.greedy).
    """
    return q_values(shape, params, obs, views).argmax(-1)


def sampled_actions(q: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Actions [...] drawn from the softmax over the last axis of Q [..., A]: a distilled
    network's outputs are the logits of the planner's choice (training.distill's cross-entropy),
    so an agent plays the planner's distribution of choices, not its most likely one. One uniform
    of `rng` per action drawn, inverted through the softmax's cumulative sum in float64 (the same
    draws, the same actions)."""
    cumulative = torch.softmax(q.double(), -1).cumsum(-1)
    uniform = torch.from_numpy(rng.random(cumulative.shape[:-1]))
    return (cumulative < uniform.unsqueeze(-1)).sum(-1).clamp(max=q.shape[-1] - 1)


def td_targets(shape: NetShape, target_params: torch.Tensor, rewards: torch.Tensor,
               next_obs: torch.Tensor, terminal: torch.Tensor, gamma: float,
               target_views: dict[str, torch.Tensor] | None = None,
               online_params: torch.Tensor | None = None) -> torch.Tensor:
    """y = r + gamma * max_a' Q_target(s', a') [G, B], eq. (3); a terminal s' has no future.

    Terminal means contact or success; a 500-step truncation is stored with
    terminal = 0 and so bootstraps (SPEC.md). With `online_params` (double
    DQN), a' = argmax Q_online(s', .) and y = r + gamma * Q_target(s', a').
    """
    target_q = q_values(shape, target_params, next_obs, target_views)
    if online_params is None:
        next_q = target_q.amax(-1)
    else:
        chosen = q_values(shape, online_params, next_obs).argmax(-1, keepdim=True)
        next_q = target_q.gather(-1, chosen).squeeze(-1)
    return rewards + gamma * (1.0 - terminal) * next_q


def td_loss_and_gradient(shape: NetShape, params: torch.Tensor, obs: torch.Tensor,
                         actions: torch.Tensor, targets: torch.Tensor,
                         views: dict[str, torch.Tensor] | None = None
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """Loss [G] of eq. (2), mean_b (y - Q(s, a))^2, and its gradient [G, P] in the flat layout.

    The backward pass by hand (eq. 4): six batched matmuls for the two layers.
    """
    p = shape.views(params) if views is None else views
    fwd = forward(shape, params, obs, p)
    chosen = (actions.unsqueeze(-1) == torch.arange(shape.n_actions)).to(fwd.q.dtype)  # one-hot [G, B, A]
    td_error = targets - (fwd.q * chosen).sum(-1)
    loss = td_error.square().mean(-1)

    # dL/dQ(s, a) = -2 (y - Q) / B on the taken action only.
    d_q_taken = td_error * (-2.0 / obs.shape[1])  # [G, B]
    d_q = chosen * d_q_taken.unsqueeze(-1)
    # Q = V + A - mean(A): dV = sum_a dQ_a, dA_j = dQ_j - mean_a dQ_a, and
    # mean_a dQ_a is dQ(s, a_taken) / A (one nonzero per row).
    d_q_taken = d_q_taken.unsqueeze(-1)
    d_out = torch.cat([d_q_taken, d_q - d_q_taken / shape.n_actions], dim=-1)  # [G, B, 1 + A]
    return loss, flat_gradient(params, obs, fwd, p, d_out)


def cross_entropy_and_gradient(shape: NetShape, params: torch.Tensor, obs: torch.Tensor,
                               labels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The cross-entropy of the Q values as logits against labels [G, B], the mean over all G x B
    rows (torch.nn.functional.cross_entropy of the rows stacked), and its gradient [G, P].

    Behaviour cloning's loss (training.distill), by hand as the TD loss is: autograd's ReLU
    backward (a `where` over the hidden layer) took more time than the matmuls.
    """
    p = shape.views(params)
    fwd = forward(shape, params, obs, p)
    log_p = torch.log_softmax(fwd.q, dim=-1)
    loss = -log_p.gather(-1, labels.unsqueeze(-1)).mean()
    chosen = (labels.unsqueeze(-1) == torch.arange(shape.n_actions)).to(fwd.q.dtype)  # one-hot [G, B, A]
    d_q = (log_p.exp() - chosen) / labels.numel()
    # Q = V + A - mean(A): dV = sum_a dQ_a, dA_j = dQ_j - mean_a dQ_a (both sums vanish here but
    # for rounding: the softmax and the one-hot each sum to 1).
    d_out = torch.cat([d_q.sum(-1, keepdim=True), d_q - d_q.mean(-1, keepdim=True)], dim=-1)
    return loss, flat_gradient(params, obs, fwd, p, d_out)


def flat_gradient(params: torch.Tensor, obs: torch.Tensor, fwd: Forward, p: dict[str, torch.Tensor],
                  d_out: torch.Tensor) -> torch.Tensor:
    """The gradient [G, P] in the flat layout from dL/d(out) [G, B, 1 + A] of the forward pass
    `fwd` of obs under params (views p): back through the head, the ReLU and the hidden layer."""
    g_w2 = torch.bmm(fwd.hidden.transpose(1, 2), d_out)
    g_b2 = d_out.sum(1)
    # Through the ReLU: zero where pre <= 0, as masked_fill_(pre <= 0, 0) to the bit, and a
    # twentieth of its time on one thread (masked_fill_ took a third of a step).
    d_pre = torch.ops.aten.threshold_backward(torch.bmm(d_out, p["w2"].transpose(1, 2)), fwd.pre, 0.0)
    g_w1 = torch.bmm(obs.transpose(1, 2), d_pre)
    g_b1 = d_pre.sum(1)
    # One flat row per learner, in the parameter layout. (bmm with out= a
    # strided view falls back to a slow per-matrix loop; cat does not.)
    n_g = params.shape[0]
    return torch.cat([g_w1.view(n_g, -1), g_b1, g_w2.view(n_g, -1), g_b2], dim=1)


def adam_step(config: DQNConfig, params: torch.Tensor, grad: torch.Tensor, exp_avg: torch.Tensor,
              exp_avg_sq: torch.Tensor, steps: torch.Tensor) -> None:
    """One Adam step in place, as torch.optim.Adam (no weight decay, no amsgrad), per learner.

    `steps` [G] int64 counts each learner's steps including this one; the
    bias corrections are computed per learner in float64 on the host, as
    torch.optim.Adam does, then cast to the parameters' dtype.
    """
    exp_avg.lerp_(grad, 1.0 - config.adam_beta1)
    exp_avg_sq.mul_(config.adam_beta2).addcmul_(grad, grad, value=1.0 - config.adam_beta2)
    steps_np = steps.numpy().astype(np.float64)
    step_size = torch.from_numpy(
        (config.learning_rate / (1.0 - config.adam_beta1 ** steps_np)).astype(np.float32)).unsqueeze(1)
    bias2_sqrt = torch.from_numpy(
        np.sqrt(1.0 - config.adam_beta2 ** steps_np).astype(np.float32)).unsqueeze(1)
    denom = (exp_avg_sq.sqrt() / bias2_sqrt).add_(config.adam_eps)
    params.addcdiv_(exp_avg * step_size, denom, value=-1.0)


def check_tensor(where: str, name: str, value: object, expected: torch.Tensor) -> torch.Tensor:
    """`value` if it is a tensor of `expected`'s shape and dtype; else a ValueError naming both."""
    if not isinstance(value, torch.Tensor) or value.shape != expected.shape or value.dtype != expected.dtype:
        got = (f"{tuple(value.shape)} {value.dtype}" if isinstance(value, torch.Tensor)
               else type(value).__name__)
        raise ValueError(f"{where}: {name} is {got}, expected {tuple(expected.shape)} {expected.dtype}")
    return value


class StackedDQN:
    """Online nets, target nets and Adam state of G learners, as [G, P] tensors."""

    STATE = ("params", "target", "exp_avg", "exp_avg_sq", "adam_steps")

    def __init__(self, config: DQNConfig, shape: NetShape, params: torch.Tensor, tied: int = 1) -> None:
        # tied > 1: consecutive groups of `tied` learners are one network (parameter sharing):
        # they start equal and every update applies the group's mean gradient to each, so they
        # stay equal; the mean over N minibatches of B is the gradient of one minibatch of N * B.
        # An update of some learners of a group (a team pool's members who played) applies the
        # mean over those learners' minibatches to every learner of the group.
        if tied < 1 or params.shape[0] % tied:
            raise ValueError(f"tied: expected a divisor of the {params.shape[0]} learners, got {tied!r}")
        self.tied = tied
        self.config = config
        self.shape = shape
        self.params = params.contiguous().clone()
        self.target = self.params.clone()
        self.exp_avg = torch.zeros_like(self.params)
        self.exp_avg_sq = torch.zeros_like(self.params)
        self.adam_steps = torch.zeros(self.params.shape[0], dtype=torch.int64)
        # update_kernel "auto" (the default) is the fused kernel where it computes this learner,
        # torch otherwise (agents.net_shape.resolve_update_kernel); "numba" it cannot is refused.
        self.kernel = resolve_update_kernel(config, shape)
        self._kernel = None  # kernel "numba": the module agents.numba_update
        if self.kernel == "numba":
            try:
                from agents import numba_update
            except ImportError:
                raise ValueError("dqn.update_kernel: 'numba' needs numba, a dependency of boxpush "
                                 "that is not installed (pip install -e .)") from None
            self._kernel = numba_update
        self._refresh()

    def _refresh(self) -> None:
        """Views of the full stack, made once per change of G, not per step."""
        self._views = self.shape.views(self.params)
        self._target_views = self.shape.views(self.target)

    # --- state, for checkpoints and for dropping learners whose run has finished ---
    def state(self, rows: slice | torch.Tensor = slice(None)) -> dict[str, torch.Tensor]:
        return {name: getattr(self, name)[rows].clone() for name in self.STATE}

    def load(self, rows: torch.Tensor, state: dict, where: str) -> None:
        """Set learners `rows` from `state` (a `state(rows)` of a checkpoint), checking every tensor."""
        for name in self.STATE:
            expected = getattr(self, name)[rows]
            getattr(self, name)[rows] = check_tensor(where, f"net.{name}", state.get(name), expected)

    def keep(self, rows: torch.Tensor) -> None:
        """Keep only learners `rows` (an index tensor), in that order."""
        for name in self.STATE:
            setattr(self, name, getattr(self, name)[rows].contiguous())
        self._refresh()

    # --- acting ---
    def greedy(self, obs: torch.Tensor) -> torch.Tensor:
        """Greedy actions [G, B] of each learner for its obs [G, B, D] (ties: lowest index); with
        the numba kernel, of the kernel's own forward pass (equal to torch's to rounding)."""
        if self._kernel is not None:
            return self._kernel.greedy(self.params, obs)
        return greedy_actions(self.shape, self.params, obs, self._views)

    # --- learning ---
    def update(self, obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
               next_obs: torch.Tensor, terminal: torch.Tensor,
               rows: torch.Tensor | None = None) -> torch.Tensor:
        """One TD step per learner on its own minibatch; returns the loss [G'] before the step.

        obs, next_obs [G', B, D]; actions [G', B] int64; rewards, terminal [G', B]
        float32. `rows` picks the learners updated (all when None); the others
        are left exactly as they were, except that with tied groups a picked
        learner's whole group takes the step (the mean over its picked learners).
        """
        if self._kernel is not None:
            return self._update_by_kernel(self._kernel.batch_table(obs, actions, rewards, next_obs, terminal),
                                          rows)
        if self.tied > 1 and rows is not None and not self._whole_groups(rows):
            return self._update_tied_members(obs, actions, rewards, next_obs, terminal, rows)
        full = rows is None
        pick = (lambda name: getattr(self, name)) if full else (lambda name: getattr(self, name)[rows])
        params, exp_avg, exp_avg_sq = pick("params"), pick("exp_avg"), pick("exp_avg_sq")
        targets = td_targets(self.shape, pick("target"), rewards, next_obs, terminal, self.config.gamma,
                             self._target_views if full else None,
                             params if self.config.double_dqn else None)
        loss, grad = td_loss_and_gradient(self.shape, params, obs, actions, targets,
                                          self._views if full else None)
        if self.tied > 1:  # every learner of a tied group gets the group's mean gradient
            g, t = grad.shape[0] // self.tied, self.tied
            grad = grad.view(g, t, -1).mean(1, keepdim=True).expand(g, t, grad.shape[1]).reshape(grad.shape)
        steps = pick("adam_steps") + 1
        adam_step(self.config, params, grad, exp_avg, exp_avg_sq, steps)
        if full:
            self.adam_steps = steps
        else:  # the picked rows were copies: write them back
            self.params[rows], self.exp_avg[rows], self.exp_avg_sq[rows] = params, exp_avg, exp_avg_sq
            self.adam_steps[rows] = steps
        return loss

    def _whole_groups(self, rows: torch.Tensor) -> bool:
        """Whether `rows` are whole tied groups, each in order (as a run's learners are picked)."""
        if rows.numel() % self.tied:
            return False
        groups = rows.view(-1, self.tied)
        return bool((groups == groups[:, :1] // self.tied * self.tied + torch.arange(self.tied)).all())

    def _update_tied_members(self, obs: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
                             next_obs: torch.Tensor, terminal: torch.Tensor,
                             rows: torch.Tensor) -> torch.Tensor:
        """`update` of some members of tied groups (`rows` ascending): each group's gradient is
        the mean over its picked members' minibatches, and Adam steps every member of the group
        with it, so the group stays one network."""
        if bool((rows[1:] <= rows[:-1]).any()):
            raise ValueError("rows: expected ascending learner rows for a tied update")
        params = self.params[rows]
        targets = td_targets(self.shape, self.target[rows], rewards, next_obs, terminal, self.config.gamma,
                             None, params if self.config.double_dqn else None)
        loss, grad = td_loss_and_gradient(self.shape, params, obs, actions, targets, None)
        group_of = rows // self.tied
        groups, picked = torch.unique_consecutive(group_of, return_counts=True)
        # The mean over the picked members of each group, summed in row order (deterministic).
        total = torch.zeros(groups.numel(), grad.shape[1], dtype=grad.dtype)
        total.index_add_(0, torch.repeat_interleave(torch.arange(groups.numel()), picked), grad)
        mean = total / picked.unsqueeze(1).to(grad.dtype)
        members = (groups.unsqueeze(1) * self.tied + torch.arange(self.tied)).reshape(-1)
        group_grad = mean.repeat_interleave(self.tied, dim=0)
        params, exp_avg, exp_avg_sq = self.params[members], self.exp_avg[members], self.exp_avg_sq[members]
        steps = self.adam_steps[members] + 1
        adam_step(self.config, params, group_grad, exp_avg, exp_avg_sq, steps)
        self.params[members], self.exp_avg[members], self.exp_avg_sq[members] = params, exp_avg, exp_avg_sq
        self.adam_steps[members] = steps
        return loss

    def update_from_replay(self, replay: RunReplay, runs: np.ndarray, agents: np.ndarray,
                           indices: np.ndarray, rows: torch.Tensor | None = None,
                           agent_index: np.ndarray | None = None) -> torch.Tensor:
        """`update` on the minibatches `replay.sample(runs, agents, indices)`: learner i (row
        rows[i], or i) draws agent agents[i]'s transitions indices[i] [B] of run row runs[i].
        With `agent_index` [G'] (sensor.observe_agent_index) learner i's s and s' carry
        agent_index[i] (sim.kernel.with_agent_index). The numba kernel reads the transitions
        from the replay itself, and the index as one more input (the same values)."""
        if self._kernel is not None:
            return self._update_by_kernel(self._kernel.replay_table(replay, runs, agents, indices), rows,
                                          agent_index)
        if agent_index is None:
            return self.update(*replay.sample(runs, agents, indices), rows=rows)
        obs, actions, rewards, next_obs, terminal = replay.sample(runs, agents, indices)
        index = np.asarray(agent_index)[:, None]
        obs, next_obs = (torch.from_numpy(with_agent_index(x.numpy(), index)) for x in (obs, next_obs))
        return self.update(obs, actions, rewards, next_obs, terminal, rows=rows)

    def _update_by_kernel(self, table: tuple[np.ndarray, ...], rows: torch.Tensor | None,
                          agent_index: np.ndarray | None = None) -> torch.Tensor:
        """`update` by agents.numba_update.fused_step on the minibatches `table` describes, in
        place on the picked rows (all when None; ascending where tied > 1: the kernel takes a
        tied group's step once, with its picked learners' mean gradient)."""
        picked = np.arange(self.params.shape[0]) if rows is None else rows.numpy()
        if self.tied > 1 and (picked[1:] <= picked[:-1]).any():
            raise ValueError("rows: expected ascending learner rows for a tied update")
        return self._kernel.fused_step(self.config, self.params, self.target, self.exp_avg, self.exp_avg_sq,
                                       self.adam_steps, table, picked, self.tied, agent_index)

    def sync_target(self, rows: torch.Tensor | None = None) -> None:
        """Copy the online nets of `rows` (all when None) to their target nets [paper: every 5 steps]."""
        if rows is None:
            self.target.copy_(self.params)
        else:
            self.target[rows] = self.params[rows]


class RunReplay:
    """Replay memories of the agents of R runs: a ring buffer of `capacity` per agent.

    The agents of one run see the same state, reward and next state, so
    those are stored once per run, in one row [s (D), s' (D), r, terminal];
    each agent's memory is that sequence with its own action. Every agent
    samples its own minibatch indices. Runs may have different team sizes
    (`team_sizes`, at most `n_agents`): a smaller team's action columns
    past its size are padding, never sampled nor saved.
    """

    FIELDS = ("data", "actions")

    def __init__(self, n_runs: int, n_agents: int, capacity: int, obs_size: int,
                 team_sizes: np.ndarray | None = None) -> None:
        self.capacity = capacity
        self.obs_size = obs_size
        self.data = torch.zeros(n_runs, capacity, 2 * obs_size + 2)
        self.actions = torch.zeros(n_runs, capacity, n_agents, dtype=torch.int64)
        self.cursor = np.zeros(n_runs, dtype=np.int64)  # next slot to write
        self.size = np.zeros(n_runs, dtype=np.int64)  # transitions held
        self.team_sizes = (np.full(n_runs, n_agents, dtype=np.int64) if team_sizes is None
                           else np.asarray(team_sizes, dtype=np.int64).copy())

    @property
    def obs(self) -> torch.Tensor:
        return self.data[..., :self.obs_size]

    @property
    def next_obs(self) -> torch.Tensor:
        return self.data[..., self.obs_size:2 * self.obs_size]

    @property
    def rewards(self) -> torch.Tensor:
        return self.data[..., -2]

    @property
    def terminal(self) -> torch.Tensor:
        return self.data[..., -1]

    def add(self, runs: np.ndarray, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_obs: np.ndarray, terminal: np.ndarray) -> None:
        """One transition for each of `runs` (row indices into this replay)."""
        slot = self.cursor[runs]
        row = np.concatenate([obs, next_obs, rewards[:, None], terminal[:, None]], axis=1, dtype=np.float32)
        r, s = torch.from_numpy(runs), torch.from_numpy(slot)
        self.data[r, s] = torch.from_numpy(row)
        self.actions[r, s] = torch.from_numpy(actions)
        self.cursor[runs] = (slot + 1) % self.capacity
        self.size[runs] = np.minimum(self.size[runs] + 1, self.capacity)

    def sample(self, runs: np.ndarray, agents: np.ndarray, indices: np.ndarray) -> tuple[torch.Tensor, ...]:
        """Minibatches of G' agents: agent `agents[g]` of run row `runs[g]` draws `indices[g]` [B].

        Returns obs, actions, rewards, next_obs, terminal, [G', B, ...], in the order given.
        """
        g, b = indices.shape
        d, n = self.obs_size, self.actions.shape[2]
        flat = torch.from_numpy((runs[:, None] * self.capacity + indices).ravel())
        rows = self.data.view(-1, 2 * d + 2).index_select(0, flat).view(g, b, 2 * d + 2)
        agent = torch.from_numpy(np.repeat(agents, b))
        acts = self.actions.view(-1).index_select(0, flat * n + agent).view(g, b)
        return rows[..., :d], acts, rows[..., 2 * d], rows[..., d:2 * d], rows[..., 2 * d + 1]

    def _run_fields(self, run: int) -> dict[str, torch.Tensor]:
        """Run `run`'s memory without the padding of a smaller team."""
        return {"data": self.data[run], "actions": self.actions[run, :, :int(self.team_sizes[run])]}

    def state(self, run: int) -> dict:
        out = {name: value.clone() for name, value in self._run_fields(run).items()}
        out["cursor"], out["size"] = int(self.cursor[run]), int(self.size[run])
        return out

    def load(self, run: int, state: dict, where: str) -> None:
        """Set run `run`'s memory from `state` (a `state(run)` of a checkpoint), checking every tensor."""
        for name, expected in self._run_fields(run).items():
            expected.copy_(check_tensor(where, f"replay.{name}", state.get(name), expected))
        self.cursor[run], self.size[run] = state["cursor"], state["size"]

    def keep(self, runs: np.ndarray) -> None:
        idx = torch.from_numpy(runs)
        for name in self.FIELDS:
            setattr(self, name, getattr(self, name)[idx].contiguous())
        self.cursor, self.size, self.team_sizes = self.cursor[runs], self.size[runs], self.team_sizes[runs]
