"""The trainer's lockstep (act -> step -> store -> learn -> sync) compiled: many steps per call.

`training.trainer._Lockstep` runs each step of its six as a handful of numpy and
torch calls: some 300 us of Python per lockstep whatever the number of runs, which
a grid of 20 runs shares and one run (`bash scripts/main.sh`) pays alone, 5-8 times
its arithmetic. `run_steps` does steps 1-5 of the same lockstep in one Numba call,
on the same arrays (numpy views of the trainer's tensors) and with the same kernels:
`sim.kernel.step_batch` for the env, `agents.numba_update.greedy_kernel` for the
greedy actions and `fused_update` for the learner (eqs. 2-4). It returns to Python
after the first step in which an episode ended that step 6 (bookkeep) must see: every
end with a team pool (the next team is drawn from the run's generator), else a run's
next checkpoint or last episode, or the end after its layouts drawn ahead. The ends it
passes on the way come back as events (the episode's return, success, steps, epsilon,
distances), from which the trainer writes their metrics rows, the run having begun its
next episode in the call (at the fixed start, or in the next drawn layout). A run
trains to the same bits either way (tests/test_compiled_lockstep.py compares them);
passing ends took a grid worker's 20 runs from some 7,700 calls per 400 episodes to
183, and halved its wall time.

Each run's random numbers are drawn ahead from its own generator, as many as the
steps of the call could use, and the generator is then put where the steps taken
left it (PCG64's `advance`: one 64-bit output per double), so a checkpoint holds
the same generator state as the Python lockstep's. The per-run means of the TD loss
over agents are taken afterwards by torch, as the Python lockstep takes them (the
same reduction, so the same float32 bits).

It covers the lockstep the default config trains and the learner readings of the fused
kernel: the numba update kernel, a kinematic env, independent or shared networks (a team
pool too), the sensor's extra inputs and the agent's index, and no recordings; `refusal`
names what it does not cover, and the trainer then steps in Python. The first observation
of the episode after the last step is put in place by the env after the call
(`BatchedBoxPushing.next_observations`), as `env.step` does.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from numba import njit

from agents import net_shape, numba_update
from agents.numba_update import fused_update, greedy_kernel, inputs_token, network_inputs
from sim import kernel, regions
from sim.jit_cache import invalidate_stale
from sim.kernel import (
    N_OUT,
    OUT_OBSTACLE,
    OUT_REWARD,
    OUT_SUCCESS,
    OUT_TERMINATED,
    OUT_TRUNCATED,
    OUT_WALL,
    TEAM_SIZE_UNIT,
    THETA,
    X,
    Y,
    observe_batch,
    step_batch,
)
from sim.regions import N_ACTIONS

FIRST_CHUNK = 16  # steps a first call draws numbers for; then twice the last call's steps
MAX_CHUNK = 1024
# Runs x steps of one call at most: the numbers drawn ahead (2 n + n B doubles a run and step)
# stay under some 100 MB for a stack of 200 runs of 6 agents (the authors' grid's workers).
MAX_RUN_STEPS = 1 << 16
LAYOUTS_AHEAD = 16  # drawn layouts a call may begin per run (each some 30 us of Python to draw)


def refusal(lockstep) -> str | None:
    """Why `lockstep` (a training.trainer._Lockstep) cannot be stepped by `run_steps`, or None."""
    base, env = lockstep.base, lockstep.env
    reasons = [
        (lockstep.cfg.update_kernel != "numba", f"update_kernel {lockstep.cfg.update_kernel!r} (numba only)"),
        (env.backend is not None, f"physics {base.physics!r} (kinematic only)"),
        (base.record_every != 0, "record_every > 0"),
        (not env.autoreset, "an env without autoreset"),
        (base.pool_slot_index, "pool_slot_index (its members read their slot, which the memory keeps)"),
    ]
    found = [why for refused, why in reasons if refused]
    return f"the compiled lockstep does not cover {', '.join(found)}" if found else None


def put_after_draws(bit_generator, state: dict, n: int) -> None:
    """Set a PCG64 to where `state` is after n doubles drawn: a double takes one 64-bit output,
    and leaves the half of a 32-bit draw kept for the next one (has_uint32, uinteger) as it
    was, which `advance` would drop (a team pool's `integers` reads it)."""
    bit_generator.state = state
    bit_generator.advance(n)
    after = bit_generator.state
    bit_generator.state = {**after, "has_uint32": state["has_uint32"], "uinteger": state["uinteger"]}


def draws_needed(cfg, t: np.ndarray, sizes: np.ndarray, n_steps: int) -> np.ndarray:
    """[K] the random numbers run k's next `n_steps` locksteps use, from its step count t[k]:
    2 n_k a step (explore or not, a random action) and n_k B more where it learns (plan())."""
    steps = t[:, None] + 1 + np.arange(n_steps)[None, :]  # each run's step numbers, counted from 1
    learning = (steps >= cfg.learning_starts) & (steps % cfg.train_every == 0)
    return sizes * (2 * n_steps + cfg.batch_size * learning.sum(axis=1))


@njit(cache=True, error_model="numpy")
def run_steps(n_steps, world, state, discs, active, all_actions, env_rows, sizes, first, pool, playing,
              obs, t, ret, ep_steps, contact, distance, last,
              data, replay_actions, cursor, size,
              params, target, exp_avg, exp_avg_sq, adam_steps, tied, index_unit, inputs,
              draws, used, loss_steps, pool_loss, learned, eps_out, final_obs, out,
              ends_left, start_obs, layout_starts, layout_discs, layouts_used,
              ev_run, ev_step, ev_ret, ev_success, ev_contact, ev_steps, ev_eps, ev_distance,
              eps_start, eps_end, eps_decay_starts, eps_decay_steps, learning_starts, train_every,
              batch, target_every, target_by_steps, learn_calls_offset, truncation_terminal,
              gamma, learning_rate, beta1, beta2, adam_eps):
    """Up to n_steps locksteps of the K live runs, stopping after the first in which an episode
    ended that the caller must see: run k's ends_left[k]-th end from here (its next checkpoint
    or its last episode; 1: the next). The steps taken and the episode ends passed before that
    step (events): each one's run, step, return, success, contact, steps, epsilon and
    distances into ev_* [E], its accumulators reset and its next episode begun: with drawn
    layouts (layout_starts [K, L, 3] not empty) in run k's next one, layouts_used[k] of them
    used, observed as `BatchedBoxPushing._next_layouts` does; else at the fixed start,
    observed (its team size in the state) where start_obs is empty, else start_obs [D].
    Arrays are the trainer's own, advanced in place: the env
    (world, state, discs, active [B, n] and all_actions [B, n] of every env row; final_obs and
    out its last step's output), each live run's obs [K, D], step count t, episode accumulators
    (ret, ep_steps, contact, distance, last), replay row (data, replay_actions, cursor, size)
    and learners first[k] .. first[k] + sizes[k] - 1 (params, target, Adam moments and steps
    [G, .] of len(inputs) inputs, agents.numba_update.inputs_token; rows g // tied one network,
    with parameter sharing). A network one input wider than the observation reads its agent's
    index over index_unit (sensor.observe_agent_index, sim.kernel.agent_index_feature) after
    it. With a team pool (`pool`), only the members who play (playing [K, n]) store, in
    their own replay row g (action column 0), and learn. draws [K, M] are run k's numbers in
    order, used[k] of them consumed; learned [n_steps, K] and loss_steps [n_steps, G] record
    each step's updates and losses, pool_loss [n_steps, K] a pool's mean over the members who
    learned (float64, as training.trainer._Lockstep._learn_pool); eps_out [K] the last step's
    epsilon."""
    n_runs, n_max = obs.shape[0], all_actions.shape[1]
    n_learners, d = params.shape[0], obs.shape[1]
    with_index = len(inputs) > d  # the network reads the agent's index too
    x = np.empty((n_learners, 1, len(inputs)), dtype=np.float32)
    greedy = np.empty((n_learners, 1), dtype=np.int64)
    actions = np.zeros((n_runs, n_max), dtype=np.int64)
    env_actions = np.empty_like(all_actions)
    indices = np.empty((n_learners, batch), dtype=np.int64)
    runs = np.empty(n_learners, dtype=np.int64)
    agents = np.empty(n_learners, dtype=np.int64)
    picked = np.empty(n_learners, dtype=np.int64)
    picked_run = np.empty(n_learners, dtype=np.int64)
    feature = np.empty(n_learners, dtype=np.float32)
    loss = np.empty(n_learners, dtype=np.float32)
    learns = np.empty(n_runs, dtype=np.bool_)
    ended_now = np.zeros(n_runs, dtype=np.bool_)
    n_events = 0
    for s in range(n_steps):
        # 1. act: epsilon from each run's step count (agents.dqn_config.epsilon); greedy on its own Q.
        for k in range(n_runs):
            frac = min(max(np.float64(t[k]) - eps_decay_starts, 0.0) / eps_decay_steps, 1.0)
            eps_out[k] = eps_start + frac * (eps_end - eps_start)
            for i in range(sizes[k]):
                x[first[k] + i, 0, :d] = obs[k]
                if with_index:
                    x[first[k] + i, 0, d] = np.float32(i) / index_unit
        greedy_kernel(x, params, greedy, inputs)
        for k in range(n_runs):
            n, at = sizes[k], used[k]
            for i in range(n_max):
                actions[k, i] = 0  # a smaller team's padding: greedy 0, never explores
            for i in range(n):
                if draws[k, at + i] < eps_out[k]:
                    actions[k, i] = np.int64(draws[k, at + n + i] * N_ACTIONS)
                else:
                    actions[k, i] = greedy[first[k] + i, 0]
            all_actions[env_rows[k]] = actions[k]
        # 2. step: every env row (a finished run's row repeats its last actions, ignored).
        for b in range(all_actions.shape[0]):
            for i in range(n_max):
                env_actions[b, i] = all_actions[b, i] if active[b, i] else -1
        step_batch(world, state, discs, env_actions, final_obs, out, True)
        # 3. store (s, a, r, s', terminal) in each run's replay row; 4. learn; 5. sync.
        n_picked, any_learns, any_ended = 0, False, False
        for k in range(n_runs):
            row = env_rows[k]
            terminated = out[row, OUT_TERMINATED] != 0.0
            ended = terminated or out[row, OUT_TRUNCATED] != 0.0
            ended_now[k] = ended
            any_ended = any_ended or ended
            stored_terminal = np.float32(1.0 if (ended if truncation_terminal else terminated) else 0.0)
            for i in range(sizes[k] if pool else 1):  # the run's row, or each playing member's
                if pool and not playing[k, i]:
                    continue
                r = first[k] + i if pool else k
                slot = cursor[r]
                data[r, slot, :d] = obs[k]
                data[r, slot, d:2 * d] = final_obs[row]
                data[r, slot, 2 * d] = np.float32(out[row, OUT_REWARD])
                data[r, slot, 2 * d + 1] = stored_terminal
                if pool:
                    replay_actions[r, slot, 0] = actions[k, i]
                else:
                    replay_actions[r, slot] = actions[k]
                cursor[r] = (slot + 1) % data.shape[1]
                size[r] = min(size[r] + 1, data.shape[1])
            obs[k] = final_obs[row]  # where the episode ended, the caller puts the next one's first
            for i in range(n_max):  # Fig. 11: the distance between consecutive push regions
                if ep_steps[k] > 0 and (not pool or playing[k, i]):
                    moved = abs(actions[k, i] - last[k, i])
                    distance[k, i] += min(moved, N_ACTIONS - moved)
                last[k, i] = actions[k, i]
            ret[k] += out[row, OUT_REWARD]
            ep_steps[k] += 1
            contact[k] = contact[k] or out[row, OUT_OBSTACLE] != 0.0 or out[row, OUT_WALL] != 0.0
            t[k] += 1
            learns[k] = t[k] >= learning_starts and t[k] % train_every == 0
            learned[s, k] = learns[k]
            if learns[k]:
                any_learns = True
                n = sizes[k]
                for i in range(n):  # learner i's minibatch follows the run's 2n exploration numbers
                    if pool and not playing[k, i]:
                        continue
                    g = first[k] + i
                    r = g if pool else k
                    picked[n_picked] = g
                    picked_run[n_picked] = k
                    runs[n_picked] = r
                    agents[n_picked] = 0 if pool else i
                    feature[n_picked] = np.float32(i) / index_unit
                    for j in range(batch):
                        indices[n_picked, j] = np.int64(draws[k, used[k] + 2 * n + i * batch + j] * size[r])
                    n_picked += 1
                used[k] += n * batch
            used[k] += 2 * sizes[k]
        if any_learns:  # the learning runs' learners, in place (ascending rows: whole tied groups)
            fused_update(data, replay_actions, runs[:n_picked], agents[:n_picked], indices[:n_picked],
                         feature[:n_picked], picked[:n_picked], tied, inputs, params, target, exp_avg,
                         exp_avg_sq, adam_steps, loss[:n_picked], gamma, learning_rate, beta1, beta2,
                         adam_eps)
            for j in range(n_picked):
                loss_steps[s, picked[j]] = loss[j]
            j = 0
            while pool and j < n_picked:  # each learning run's mean over its members who learned
                k, total, count = picked_run[j], 0.0, 0
                while j < n_picked and picked_run[j] == k:
                    total += np.float64(loss[j])
                    count += 1
                    j += 1
                pool_loss[s, k] = total / count
        for k in range(n_runs):  # 5. target <- online (trainer._Lockstep.sync)
            if target_by_steps:
                due = t[k] % target_every == 0
            else:
                calls = max(t[k] // train_every - learn_calls_offset, 0)
                due = learns[k] and calls % target_every == 0
            if due:
                for i in range(sizes[k]):
                    target[first[k] + i] = params[first[k] + i]
        if any_ended:
            stop = s == n_steps - 1
            for k in range(n_runs):
                stop = stop or (ended_now[k] and ends_left[k] <= 1)
            if stop:  # the caller's bookkeeping takes this step's ends
                return s + 1, n_events
            for k in range(n_runs):  # 6. the ends the caller need not see now: kept as events
                if not ended_now[k]:
                    continue
                ends_left[k] -= 1
                e = n_events
                n_events += 1
                ev_run[e], ev_step[e], ev_ret[e], ev_eps[e] = k, s, ret[k], eps_out[k]
                ev_success[e] = out[env_rows[k], OUT_SUCCESS] != 0.0
                ev_contact[e], ev_steps[e] = contact[k], ep_steps[k]
                for i in range(n_max):
                    ev_distance[e, i] = distance[k, i]
                    distance[k, i] = 0
                    last[k, i] = 0
                ret[k], ep_steps[k], contact[k] = 0.0, 0, False
                row = env_rows[k]
                if layout_starts.shape[1] > 0:  # the env's next drawn layout, as _next_layouts
                    j = layouts_used[k]
                    layouts_used[k] += 1
                    state[row, X] = layout_starts[k, j, 0]
                    state[row, Y] = layout_starts[k, j, 1]
                    state[row, THETA] = layout_starts[k, j, 2]
                    discs[row] = layout_discs[k, j]
                if start_obs.shape[0] == 0 or layout_starts.shape[1] > 0:
                    observe_batch(world, state[row:row + 1], discs[row:row + 1], obs[k:k + 1])
                else:
                    obs[k] = start_obs
    return n_steps, n_events


class EpisodeEnd(NamedTuple):
    """An episode end `run_steps` passed: live run k's metrics of it (trainer._EpisodeAccumulators)."""

    k: int
    ret: float
    success: bool
    contact: bool
    steps: int
    eps: float
    loss_sum: float
    loss_n: int
    distance: np.ndarray


class CompiledLockstep:
    """Steps 1-5 of a training.trainer._Lockstep by `run_steps`, many locksteps a call."""

    def __init__(self, lockstep) -> None:
        self.lockstep = lockstep
        self.chunk = FIRST_CHUNK

    def steps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, object, list[EpisodeEnd]]:
        """Locksteps up to and including the first in which an episode ended that the bookkeeping
        must see (or a chunk's worth): the last step's epsilon [K], which runs learned at each
        step taken [steps, K], the env's output of the last step for every env row (out [B,
        N_OUT], final_obs [B, D]), and the episode ends passed on the way, in order.

        Without a team pool an episode's end needs nothing of Python but its metrics row (and,
        with drawn layouts, the next layouts, drawn here ahead: LAYOUTS_AHEAD a run) until the
        run's next checkpoint or last episode, so the call goes on past such ends (a grid of 20
        runs ends an episode every other step); a pool's call stops at each end, where the
        pool draws its next team from the run's generator."""
        ls = self.lockstep
        cfg, env, base = ls.cfg, ls.env, ls.base
        k_runs = len(ls.live)
        passing = not ls.pool
        drawn = not env.scenario.variation.fixed
        if passing:
            ends_left = np.array([min(run.config.checkpoint_every - run.episode % run.config.checkpoint_every,
                                      base.episodes - run.episode) for run in ls.live], dtype=np.int64)
            if drawn:  # the end after the last layout drawn ahead is the bookkeeping's
                np.minimum(ends_left, LAYOUTS_AHEAD + 1, out=ends_left)
            n_steps = max(1, min(self.chunk, MAX_RUN_STEPS // k_runs))
        else:  # no episode can outlast the step cap: draw no more numbers than its steps use
            ends_left = np.ones(k_runs, dtype=np.int64)
            n_steps = int(min(self.chunk, (env.scenario.episode.max_steps - ls.ep.steps).min()))
        needed = draws_needed(cfg, ls.t, ls.sizes, n_steps)
        saved = [run.rng.bit_generator.state for run in ls.live]
        draws = np.zeros((k_runs, int(needed.max())))
        for k, run in enumerate(ls.live):
            draws[k, :needed[k]] = run.rng.random(int(needed[k]))
        used = np.zeros(k_runs, dtype=np.int64)
        n_learners = ls.net.params.shape[0]
        loss_steps = np.zeros((n_steps, n_learners), dtype=np.float32)
        pool_loss = np.zeros((n_steps, k_runs))
        learned = np.zeros((n_steps, k_runs), dtype=np.bool_)
        eps = np.empty(k_runs)
        final_obs = np.empty((env.n_envs, env.obs_size), dtype=np.float32)
        out = np.empty((env.n_envs, N_OUT))
        everyone = np.ones((env.n_envs, env.n_agents), dtype=np.bool_)
        active = env.active if env.active is not None else everyone
        net, replay = ls.net, ls.replay
        ahead = LAYOUTS_AHEAD if passing and drawn else 0
        layout_starts, layout_discs = env.layouts_ahead(ls.env_rows, ahead)
        layouts_used = np.zeros(k_runs, dtype=np.int64)
        start_obs = (env.world.start_obs if not env.scenario.sensor.observe_team_size
                     else np.zeros(0, dtype=np.float32))
        room = k_runs * n_steps if passing else 0  # at most one end a run and step
        events = (np.empty(room, dtype=np.int64), np.empty(room, dtype=np.int64), np.empty(room),
                  np.empty(room, dtype=np.bool_), np.empty(room, dtype=np.bool_),
                  np.empty(room, dtype=np.int64),
                  np.empty(room), np.empty((room, env.n_agents), dtype=np.int64))
        taken, n_events = run_steps(
            n_steps, *env.kernel_arrays(), active, ls.all_actions, ls.env_rows, ls.sizes, ls.first,
            ls.pool, ls.playing, ls.obs, ls.t, ls.ep.ret, ls.ep.steps, ls.ep.contact, ls.ep.distance,
            ls.ep.last, replay.data.numpy(), replay.actions.numpy(), replay.cursor, replay.size,
            net.params.numpy(), net.target.numpy(), net.exp_avg.numpy(), net.exp_avg_sq.numpy(),
            net.adam_steps.numpy(), net.tied, np.float32(TEAM_SIZE_UNIT),
            inputs_token(network_inputs(net.params.shape[1])), draws, used, loss_steps, pool_loss, learned,
            eps, final_obs, out, ends_left, start_obs, layout_starts, layout_discs, layouts_used, *events,
            float(cfg.eps_start), float(cfg.eps_end), float(cfg.eps_decay_starts), float(cfg.eps_decay_steps),
            cfg.learning_starts, cfg.train_every, cfg.batch_size, cfg.target_update_every,
            cfg.target_update_unit == "steps", (cfg.learning_starts - 1) // cfg.train_every,
            base.truncation_terminal, np.float32(cfg.gamma), float(cfg.learning_rate),
            float(cfg.adam_beta1), float(cfg.adam_beta2), np.float32(cfg.adam_eps))
        env.layouts_begun(ls.env_rows, layout_starts, layouts_used)
        for run, state, n in zip(ls.live, saved, used.tolist()):  # where the Python lockstep leaves it
            put_after_draws(run.rng.bit_generator, state, n)
        per_run = pool_loss[:taken] if ls.pool else self._mean_losses(loss_steps[:taken])
        ev_run, ev_step, ev_ret, ev_success, ev_contact, ev_steps, ev_eps, ev_distance = events
        passed, e = [], 0
        # Each step's losses into its episode's loss sum; a passed end closes its episode's sum.
        for s, (step_losses, runs) in enumerate(zip(per_run, learned[:taken])):
            ls.ep.loss_sum[runs] += step_losses[runs]
            ls.ep.loss_n[runs] += 1
            while e < n_events and ev_step[e] == s:  # an episode passed here: its loss, then the next's
                k = int(ev_run[e])
                passed.append(EpisodeEnd(k, float(ev_ret[e]), bool(ev_success[e]), bool(ev_contact[e]),
                                         int(ev_steps[e]), float(ev_eps[e]), float(ls.ep.loss_sum[k]),
                                         int(ls.ep.loss_n[k]), ev_distance[e].copy()))
                ls.ep.loss_sum[k], ls.ep.loss_n[k] = 0.0, 0
                e += 1
        ls.steps_done += taken * k_runs
        self.chunk = int(np.clip(2 * taken, FIRST_CHUNK, MAX_CHUNK))
        return eps, learned[:taken], out, final_obs, passed

    def _mean_losses(self, loss_steps: np.ndarray) -> np.ndarray:
        """[steps, K] each run's mean loss over its agents, step by step, by the torch reduction
        of _Lockstep.learn (over each team size's [runs, n] block: the same float32 bits)."""
        ls = self.lockstep
        per_run = np.zeros((loss_steps.shape[0], len(ls.live)), dtype=np.float32)
        losses = torch.from_numpy(loss_steps)
        for n, ks in ls.size_groups:
            rows = torch.from_numpy((ls.first[ks][:, None] + np.arange(n)).ravel())
            block = losses.index_select(1, rows).view(losses.shape[0], ks.size, n)
            per_run[:, ks] = block.mean(2).numpy()
        return per_run


# The step, the update and their constants are compiled into the lockstep.
invalidate_stale(globals(), [kernel, numba_update, net_shape, regions])
