"""Independent Q-learning (Sec. 3.2) for many runs, of one or several team sizes, trained together.

`train_grid(config, [(N, seed), ...], out_dir)` trains one run per
(team size, seed) in one lockstep; `train_runs(config, seeds, out_dir)` is
the seeds of one team size. Run r has its own env row, its own
`np.random.Generator` (exploration and minibatch indices) and
`torch.Generator` (initial weights), both seeded with its seed, its own step
and episode counters, and N_r learners (consecutive rows of one
`StackedDQN`, whatever the team sizes). Per step, in this order (one method
of `_Lockstep` each; `plan` first draws each run's random numbers):

1. act: epsilon from the run's step count; each agent acts greedily on its own
   Q-network or, with probability epsilon, at random;
2. step: one batched env step for all runs;
3. store: every agent stores (s, a_i, r, s', terminal) in its replay memory;
   s' is the pose the step reached, terminal is contact or success only,
   so a 500-step truncation bootstraps (SPEC.md);
4. learn: each agent updates on its own minibatch of 32 (once the run has
   taken `learning_starts` steps); with `parameter_sharing` the N agents
   are one network, updated with the mean gradient of their N minibatches;
5. sync: every `target_update_every` steps of the run, or with target_update_unit "updates"
   right after every `target_update_every`-th learning call of the run, target <- online;
6. bookkeep: at an episode end, the metrics row, recordings, checkpoints.

Steps 1-5 run as one compiled call (`training.compiled_lockstep`) wherever it
covers the config, up to the next episode end that needs step 6 here (a
checkpoint, a run's last episode, a team pool's next team; the other ends come
back as events whose metrics rows `compiled_steps` writes), with the same bits
as these methods (`loop="python"`, the reference the tests watch).

A run that has played its episodes stops acting and learning and is
dropped from the stacks. Since no arithmetic mixes runs, a seed trained
with others, of its team size or another, gives the same bits as that seed
alone (tests/test_trainer.py). One stack pays the per-operation cost of a
lockstep once for all its runs: that is what makes the grid cheap.

Run directory `OUT/n{N}_s{seed}/`:
- `config.json`: the resolved config, seed and team size;
- `metrics.csv`: one row per episode (`episode, return, success, contact,
  steps, epsilon, loss, distance_0..distance_{N-1}`), where `distance_i`
  is agent i's hierarchical distance (Fig. 11) between consecutive actions,
  summed over the episode, and `loss` the mean TD loss of its updates;
- `checkpoint.pt`: everything needed to continue the run exactly, taken at
  the run's episode boundaries every `checkpoint_every` episodes and at the
  end (the env is at its start pose there, so no env state is needed);
- `networks.pt`: the final online networks (see `agents.policy`);
- `recordings/episode_NNNNN.npz`: with `record_every` K > 0, every K-th
  episode as a `render.recording.Recording` (`boxpush render --recording`).
`OUT/learning_curve_n{N}.png` is drawn at the end. Every file is written
atomically (sim.atomic).
"""

from __future__ import annotations

import csv
import io
import math
import time
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from tqdm import tqdm

from agents.dqn import NetShape, RunReplay, StackedDQN, epsilon, init_params
from agents.dqn_config import learning_calls, learns_at
from agents.policy import NETWORKS_FILE as NETWORKS
from agents.policy import NETWORKS_KIND, load_networks
from render.recording import Recorder
from sim.atomic import remove_stale_temps, write_bytes
from sim.batched import BatchedBoxPushing, batch_step
from sim.kernel import agent_observation_size, with_agent_index
from sim.regions import N_ACTIONS, region_distance
from training.compiled_lockstep import CompiledLockstep
from training.compiled_lockstep import refusal as compiled_refusal
from training.config import CONFIG_VERSION, LOOPS, TrainConfig
from training.run_lock import run_dir_lock
from training.rundir import CONFIG, METRICS, check_run_config, run_config_bytes, run_dir, torch_bytes
from training.stats import read_metrics

CHECKPOINT = "checkpoint.pt"
RECORDINGS = "recordings"
CHECKPOINT_KIND = "boxpush-train-checkpoint"


def metric_columns(n_agents: int, pool: bool = False) -> list[str]:
    """metrics.csv's header; a team pool's runs add `members`, the bit mask of the agents who played."""
    return (["episode", "return", "success", "contact", "steps", "epsilon", "loss"]
            + [f"distance_{i}" for i in range(n_agents)] + (["members"] if pool else []))


# metrics.csv's float columns (return, epsilon, loss); the others are integers.
FLOAT_METRICS = (1, 5, 6)


def metrics_lines(rows: list[list]) -> str:
    """metrics.csv's lines of `rows`: floats by repr (which reads back to the same float)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for row in rows:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue()


def metrics_rows(text: str, where: str) -> list[list]:
    """The rows of a metrics.csv text (a checkpoint's copy), with their int and float types."""
    try:
        return [[float(v) if i in FLOAT_METRICS else int(v) for i, v in enumerate(line.split(","))]
                for line in text.splitlines()[1:]]
    except ValueError:
        raise ValueError(f"{where}: its metrics are not a metrics.csv text; it is corrupt") from None


def load_checkpoint(path: Path, config: TrainConfig, seed: int) -> dict:
    """A checkpoint of this config and seed, or a ValueError saying why not."""
    try:
        state = torch.load(path, weights_only=True)
    except Exception as err:  # a truncated or foreign file: torch raises many kinds
        raise ValueError(f"checkpoint {path}: cannot be read ({type(err).__name__}: {err}); "
                         "it is corrupt or not a boxpush checkpoint") from None
    if not isinstance(state, dict) or state.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"checkpoint {path}: not a boxpush training checkpoint")
    if state.get("version") != CONFIG_VERSION:
        raise ValueError(f"checkpoint {path}: version {state.get('version')!r}, expected {CONFIG_VERSION}")
    missing = [key for key in ("n_agents", "seed", "config", "episode", "steps", "net", "replay", "rng",
                               "torch_rng", "metrics") if key not in state]
    if missing:
        raise ValueError(f"checkpoint {path}: field(s) {missing} missing; it is corrupt")
    if state["n_agents"] != config.agents:
        raise ValueError(f"checkpoint {path}: trained with team size {state['n_agents']}, "
                         f"but --agents is {config.agents}")
    if state["seed"] != seed:
        raise ValueError(f"checkpoint {path}: seed {state['seed']}, expected {seed}")
    saved, wanted = state["config"], config.learning_dict()
    try:  # a checkpoint from before scenarios reads as the scenario its env settings describe
        saved = TrainConfig.from_dict(saved).learning_dict()
    except (ValueError, TypeError, AttributeError):
        pass  # named key by key below
    if saved != wanted:
        diff = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        detail = ", ".join(f"{k}: checkpoint {saved.get(k)!r} vs now {wanted.get(k)!r}" for k in diff)
        raise ValueError(f"checkpoint {path}: the config differs from the run's ({detail}); "
                         "resume with the same settings or use another --out")
    return state


def initial_networks(directory: Path, n_agents: int, seed: int, shape: NetShape) -> torch.Tensor:
    """[n_agents, P] the networks a run of n_agents and `seed` starts from (init_from): those of
    the run n{n_agents}_s{seed} in `directory`; a ValueError naming init_from where they are
    missing, unreadable, or of another team size or shape."""
    path = run_dir(directory, n_agents, seed) / NETWORKS
    if not path.exists():
        raise ValueError(f"init_from: {path} does not exist (expected the finished run of {n_agents} "
                         f"agents and seed {seed} there)")
    try:
        nets = load_networks(path)
    except ValueError as err:
        raise ValueError(f"init_from: {err}") from None
    if nets.n_agents != n_agents or nets.shape != shape:
        raise ValueError(f"init_from: {path} holds {nets.n_agents} networks of {nets.shape.obs_size} "
                         f"inputs and {nets.shape.hidden} hidden units, but this run trains {n_agents} "
                         f"of {shape.obs_size} and {shape.hidden} (the sensor's inputs, dqn.hidden)")
    return nets.params.float()


@dataclass
class RunResult:
    seed: int
    run_dir: Path
    metrics: dict[str, np.ndarray]


class _Run:
    """The host-side state of one run; its learners and replay live in the shared stacks."""

    def __init__(self, config: TrainConfig, seed: int, directory: Path) -> None:
        self.config = config  # config.agents is this run's team size
        self.n = config.agents
        self.seed = seed
        self.dir = directory
        self.rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator().manual_seed(seed)
        self.steps = 0  # env steps taken by this run, all episodes
        self.episode = 0  # episodes finished
        self.rows: list[list] = []
        self._csv = ""  # metrics.csv's text of rows[:self._csv_rows]: each row is formatted once
        self._csv_rows = 0

    def metrics_text(self, pool: bool) -> str:
        """metrics.csv of the rows so far (header included)."""
        if not self._csv:
            self._csv = ",".join(metric_columns(self.n, pool)) + "\n"
        self._csv += metrics_lines(self.rows[self._csv_rows:])
        self._csv_rows = len(self.rows)
        return self._csv

    def set_metrics(self, metrics: str | list[list], where: str) -> None:
        """The rows of a checkpoint: metrics.csv's text, or (checkpoints before 14 Dec 2026) a list."""
        if isinstance(metrics, str):
            self.rows, self._csv = metrics_rows(metrics, where), metrics
        else:
            self.rows, self._csv = metrics, ""
        self._csv_rows = len(self.rows) if self._csv else 0


def metrics_row(episode: int, ret: float, success: bool, contact: bool, steps: int, eps: float,
                loss_sum: float, loss_n: int, distance: np.ndarray) -> list:
    """One metrics.csv row: the episode's numbers, its mean TD loss (nan without an update) and
    each agent's distance."""
    loss = loss_sum / loss_n if loss_n else math.nan
    return [episode, ret, int(success), int(contact), steps, eps, loss, *(int(d) for d in distance)]


class _EpisodeAccumulators:
    """What the current episode of each live run has gathered so far (row k: live run k)."""

    def __init__(self, k: int, n: int) -> None:
        self.ret = np.zeros(k)
        self.steps = np.zeros(k, dtype=np.int64)
        self.contact = np.zeros(k, dtype=bool)
        self.distance = np.zeros((k, n), dtype=np.int64)
        self.last = np.zeros((k, n), dtype=np.int64)
        self.loss_sum = np.zeros(k)
        self.loss_n = np.zeros(k, dtype=np.int64)

    def record(self, actions: np.ndarray, reward: np.ndarray, contact: np.ndarray,
               playing: np.ndarray | None = None) -> None:
        """One step of every live run; `playing` [K, n] masks the agents who sit out (team pool)."""
        # Fig. 11: each agent's distance between its consecutive push regions.
        moved = region_distance(actions, self.last)
        if playing is not None:
            moved = np.where(playing, moved, 0)
        self.distance += np.where(self.steps[:, None] > 0, moved, 0)
        self.last = actions.copy()
        self.ret += reward
        self.steps += 1
        self.contact |= contact

    def row(self, k: int, n: int, episode: int, success: bool, eps: float) -> list:
        """Live run k's metrics row; it has n agents (the columns past n are a smaller team's padding)."""
        return metrics_row(episode, float(self.ret[k]), success, bool(self.contact[k]), int(self.steps[k]),
                           eps, float(self.loss_sum[k]), int(self.loss_n[k]), self.distance[k, :n])

    def reset(self, k: int) -> None:
        for name in ("ret", "steps", "contact", "distance", "last", "loss_sum", "loss_n"):
            getattr(self, name)[k] = 0

    def keep(self, rows: np.ndarray) -> None:
        for name in ("ret", "steps", "contact", "distance", "last", "loss_sum", "loss_n"):
            setattr(self, name, getattr(self, name)[rows])


def _prepare_run(run: _Run, resume: bool) -> dict | None:
    """Check a run dir before anything is written (its lock held); the checkpoint to resume from."""
    config, seed, d = run.config, run.seed, run.dir
    remove_stale_temps(d)  # under the lock, the temp files a killed writer left are stale
    remove_stale_temps(d / RECORDINGS)
    ours = [d / name for name in (CHECKPOINT, NETWORKS, METRICS, CONFIG) if (d / name).exists()]
    if not resume:
        if ours:
            raise ValueError(f"out: run directory {d} already holds {ours[0].name}; pass --resume "
                             "to continue it, or choose another --out")
        return None
    if (d / CHECKPOINT).exists():
        if (d / CONFIG).exists():  # the checkpoint holds its own copy, checked as it loads
            check_run_config(d / CONFIG, config, seed)
        return load_checkpoint(d / CHECKPOINT, config, seed)
    if (d / NETWORKS).exists() or (d / METRICS).exists():
        raise ValueError(f"resume: {d} has results but no {CHECKPOINT}; cannot continue it exactly")
    if (d / CONFIG).exists():
        check_run_config(d / CONFIG, config, seed)
    return None  # killed before its first checkpoint: start it afresh


class _StepPlan(NamedTuple):
    """The random numbers and switches of one lockstep, per live run k."""

    eps: np.ndarray  # [K] epsilon from each run's step count [paper: 1.0 -> 0.005 over 100,000 steps]
    learn: np.ndarray  # [K] bool: the run's agents update after this step
    draws: np.ndarray  # run after run: 2N exploration numbers, then N * B minibatch numbers if learning
    start: np.ndarray  # [K] where each run's numbers begin in `draws`


class _StepOutcome(NamedTuple):
    """One env step, cut to the live runs (row k: live run k)."""

    out: object  # the batched env's StepOutput, every env row
    reward: np.ndarray
    terminated: np.ndarray  # stored as terminal, no bootstrap: contact or success (and truncation
    # with truncation_terminal)
    ended: np.ndarray  # terminated or truncated: the episode is over
    recorded: dict  # {env row: Recording} of recorded episodes that ended now


class _Lockstep:
    """Every live run of one stack, stepped together: act -> step -> store -> learn -> sync -> bookkeep.

    The runs may have different team sizes (a whole grid in one stack): run
    k's n_k agents are the consecutive learners first[k] .. first[k] + n_k - 1
    of one StackedDQN, its replay is row k of one RunReplay, and `env_rows[k]`
    is its row in one batched env of n_max agent columns, where a smaller
    team's extra columns sit out. Finished runs are dropped from every stack,
    so the others keep their bits (no arithmetic mixes runs).
    """

    def __init__(self, base: TrainConfig, runs: list[_Run], states: list[dict | None],
                 loop: str = "auto") -> None:
        cfg = base.resolved_dqn()  # update_kernel "auto" resolved, as config.json records it
        self.base, self.cfg = base, cfg
        sizes = np.array([run.n for run in runs], dtype=np.int64)
        self.n_max = int(sizes.max())
        mixed = bool((sizes != self.n_max).any())
        self.env = BatchedBoxPushing(len(runs), self.n_max, physics=base.physics, scenario=base.scenario,
                                     team_sizes=sizes if mixed else None)
        # With sensor.observe_agent_index each network reads the team's observation and its agent's index.
        self.agent_index = base.scenario.sensor.observe_agent_index
        self.shape = NetShape(obs_size=agent_observation_size(base.scenario), hidden=cfg.hidden,
                              n_actions=N_ACTIONS)
        # Initial weights draw from each run's own torch generator, run after run.
        # With parameter_sharing the N agents of a run are one network: one draw, N tied copies
        # (train_grid gives such a stack one team size).
        # With init_from each run starts from the networks of its team size and seed there (a
        # relative path read from the runs' --out directory, run.dir.parent).
        sharing = base.parameter_sharing
        params = torch.cat([initial_networks(run.dir.parent / base.init_from, run.n, run.seed, self.shape)
                            if base.init_from
                            else init_params(self.shape, run.torch_gen, 1 if sharing else run.n, cfg.init)
                            .expand(run.n, -1) for run in runs])
        self.net = StackedDQN(cfg, self.shape, params, tied=self.n_max if sharing else 1)
        # A team pool's member keeps its own memory of the episodes it plays: one replay row per
        # learner. Otherwise the agents of a run share one row of (s, r, s'), each its own action.
        # With pool_slot_index a member's index is its slot in the episode's team, so its memory
        # keeps each transition's inputs with that index.
        self.pool = base.team_pool_min > 0
        self.slot_index = base.pool_slot_index
        self.replay = (RunReplay(int(sizes.sum()), 1, cfg.buffer_size, self.env.obs_size + self.slot_index)
                       if self.pool
                       else RunReplay(len(runs), self.n_max, cfg.buffer_size, self.env.obs_size, sizes))
        self._set_layout(sizes)
        for k, (run, state) in enumerate(zip(runs, states)):
            run.dir.mkdir(parents=True, exist_ok=True)
            if state is None:
                write_bytes(run.dir / CONFIG, run_config_bytes(run.config, run.seed, run.n))
            else:
                self._resume(k, run, state)

        # Episode e of a run plays the layout of (its seed, e) (sim.layouts): a resumed run the same.
        self.env.reset(layout_seeds=[run.seed for run in runs], episodes=[run.episode for run in runs])
        active = np.array([k for k, run in enumerate(runs) if run.episode < base.episodes], dtype=np.int64)
        self.env_rows = active  # env row of each live run
        self.obs = self.env.observe()[active]
        self.net.keep(self._learners(active))
        self.replay.keep(self._learners(active).numpy() if self.pool else active)
        self.live = [runs[k] for k in active]
        self._set_layout(sizes[active])
        # Who plays each live run's episode: its whole team, or with a team pool a drawn team.
        self.playing = np.arange(self.n_max)[None, :] < self.sizes[:, None]  # [K, n_max]
        self.slot = np.broadcast_to(np.arange(self.n_max), self.playing.shape).copy()  # [K, n_max]
        if self.pool:
            self.env.set_active(self.env.team_mask(sizes))
            for k in range(len(self.live)):
                self._draw_team(k)
        self.t = np.array([run.steps for run in self.live], dtype=np.int64)  # env steps of each live run
        self.ep = _EpisodeAccumulators(len(self.live), self.n_max)
        # Every env row steps each lockstep; the rows of finished runs keep their
        # last actions, and what they do is ignored.
        self.all_actions = np.zeros((len(runs), self.n_max), dtype=np.int64)
        self.recorder = _EpisodeRecorder(self.env, base.record_every)
        for k, run in enumerate(self.live):
            self.recorder.maybe_begin(int(self.env_rows[k]), run.episode)
        self.steps_done = 0  # env steps of all runs in this call
        why_not = compiled_refusal(self) if loop != "python" else None
        if loop == "compiled" and why_not:
            raise ValueError(f"loop: {why_not}")
        self.compiled = CompiledLockstep(self) if loop != "python" and not why_not else None

    def compiled_steps(self, bar) -> tuple[_StepPlan, _StepOutcome]:
        """Steps 1-5 by the compiled lockstep, up to the first episode end `bookkeep` must see:
        the last step's plan (its epsilon and learn flags) and outcome; the ends passed on the
        way have their metrics rows here (the bookkeeping of an end without a checkpoint)."""
        eps, learned, out, final_obs, passed = self.compiled.steps()
        for end in passed:
            run = self.live[end.k]
            _check_finite(run, self.net.params[self._learners(np.array([end.k]))], end.loss_sum, end.loss_n)
            run.rows.append(metrics_row(run.episode, end.ret, end.success, end.contact, end.steps, end.eps,
                                        end.loss_sum, end.loss_n, end.distance[:run.n]))
            run.episode += 1
            if bar is not None:
                bar.update(1)
        step = batch_step(out, final_obs, self.env.next_observations(out, final_obs))  # as env.step
        self.obs = step.obs[self.env_rows]  # a drawn layout's first observation where an episode ended
        none = np.zeros(0)
        return _StepPlan(eps, learned[-1], none, none), self._outcome(step, {})

    def _set_layout(self, sizes: np.ndarray) -> None:
        """Where each run's learners sit in the stack, for team sizes `sizes` [K] of the runs in order."""
        self.sizes = sizes
        self.first = np.cumsum(sizes) - sizes  # [K] each run's first learner
        self.learner_run = np.repeat(np.arange(sizes.size), sizes)  # [G] the run of each learner
        self.learner_agent = np.arange(self.learner_run.size) - self.first[self.learner_run]  # [G]
        self._learner_team = sizes[self.learner_run]  # [G] the team size of each learner's run
        # Team sizes, each with the runs that have it, for per-run means over agents.
        self.size_groups = [(int(n), np.flatnonzero(sizes == n)) for n in np.unique(sizes)]
        if sizes.size:  # the lockstep where every run learns, laid out once
            self._loss_groups = self._loss_layout(np.arange(sizes.size))
            self._loss_runs = np.concatenate([ks for _, ks, _ in self._loss_groups[1]])

    def _learners(self, ks: np.ndarray) -> torch.Tensor:
        """The learner rows of runs `ks` (in that order), each run's agents in order."""
        counts = self.sizes[ks]
        starts = np.repeat(self.first[ks] - (np.cumsum(counts) - counts), counts)
        return torch.from_numpy(starts + np.arange(int(counts.sum())))

    def _resume(self, k: int, run: _Run, state: dict) -> None:
        """Run k continues exactly from its checkpoint."""
        where = f"checkpoint {run.dir / CHECKPOINT}"
        learners = self._learners(np.array([k]))
        self.net.load(learners, state["net"], where)
        if not self.pool:
            self.replay.load(k, state["replay"], where)
        elif not isinstance(state["replay"], list) or len(state["replay"]) != run.n:
            raise ValueError(f"{where}: replay is not one memory per member of the pool of {run.n}")
        else:
            for g, member_state in zip(learners.tolist(), state["replay"]):
                self.replay.load(g, member_state, where)
        run.rng.bit_generator.state = state["rng"]
        run.torch_gen.set_state(state["torch_rng"])
        run.steps, run.episode = state["steps"], state["episode"]
        run.set_metrics(state["metrics"], where)
        write_bytes(run.dir / METRICS, run.metrics_text(self.pool).encode())
        if run.episode >= self.base.episodes:  # killed after its last checkpoint
            _write_networks(run, state["net"]["params"], self.shape)

    def _draw_team(self, k: int) -> None:
        """Team pool: who of live run k's pool plays its next episode, m ~ U{K..N} members drawn at
        random from the run's own generator (so a resumed run draws the same teams)."""
        run = self.live[k]
        m = int(run.rng.integers(self.base.team_pool_min, run.n + 1))
        drawn = run.rng.permutation(run.n)[:m]
        self.playing[k] = False
        self.playing[k, drawn] = True
        self.slot[k, drawn] = np.arange(m)  # each member's place in this team (pool_slot_index)
        mask = self.env.active.copy()
        mask[self.env_rows[k]] = self.playing[k]
        self.env.set_active(mask)
        if self.env.scenario.sensor.observe_team_size:  # the episode's first state, as this team sees it
            self.obs[k] = self.env.observe(self.env_rows[k:k + 1])[0]

    def _index_read(self, learners: np.ndarray) -> np.ndarray:
        """The agent index learners `learners` [L] read: their slot in their team's episode
        (pool_slot_index), else their agent's number in the run."""
        agent = self.learner_agent[learners]
        return self.slot[self.learner_run[learners], agent] if self.slot_index else agent

    def _replay_state(self, k: int, learners: torch.Tensor) -> object:
        """Live run k's memory for its checkpoint: one state, or one per member of a pool."""
        return [self.replay.state(g) for g in learners.tolist()] if self.pool else self.replay.state(k)

    def plan(self) -> _StepPlan:
        """Epsilon, who learns, and each run's random numbers for this lockstep, in one draw per run."""
        cfg, t = self.cfg, self.t
        # Updates happen after this step, the run's step number t + 1.
        learn = learns_at(cfg, t + 1)
        counts = 2 * self.sizes + np.where(learn, self.sizes * cfg.batch_size, 0)
        draws = np.concatenate([run.rng.random(m) for run, m in zip(self.live, counts.tolist())])
        return _StepPlan(epsilon(cfg, t), learn, draws, np.cumsum(counts) - counts)

    def _per_agent(self, plan: _StepPlan, offset: int, pad: float) -> np.ndarray:
        """[K, n_max]: run k's numbers offset * n_k .. (offset + 1) * n_k - 1, `pad` past a smaller team."""
        at = plan.start[self.learner_run] + offset * self._learner_team + self.learner_agent  # [G]
        if self.size_groups[0][0] == self.n_max:  # one team size: no padding
            return plan.draws[at].reshape(len(self.live), self.n_max)
        out = np.full((len(self.live), self.n_max), pad)
        out[self.learner_run, self.learner_agent] = plan.draws[at]
        return out

    def act(self, plan: _StepPlan) -> np.ndarray:
        """1. Epsilon-greedy actions [K, n_max]: each agent greedy on its own Q-network, or at random."""
        x = self.obs[self.learner_run]  # [G, D]: each learner its run's
        if self.agent_index:
            x = with_agent_index(x, self._index_read(np.arange(self.learner_run.size)))
        x = torch.from_numpy(x).unsqueeze(1)  # [G, 1, D]
        greedy = np.zeros((len(self.live), self.n_max), dtype=np.int64)
        greedy[self.learner_run, self.learner_agent] = self.net.greedy(x).view(-1).numpy()
        # A smaller team's padding never explores (u = 1) and is ignored by the env.
        explore = self._per_agent(plan, 0, 1.0) < plan.eps[:, None]
        random_action = (self._per_agent(plan, 1, 0.0) * N_ACTIONS).astype(np.int64)
        return np.where(explore, random_action, greedy)

    def step(self, actions: np.ndarray) -> _StepOutcome:
        """2. One step of every env."""
        self.all_actions[self.env_rows] = actions
        out = self.env.step(self.all_actions)
        return self._outcome(out, self.recorder.add(self.all_actions, out))

    def _outcome(self, out, recorded: dict) -> _StepOutcome:
        """The env step `out` (a BatchStep of every env row) cut to the live runs."""
        rows = self.env_rows
        terminated, truncated = out.terminated[rows], out.truncated[rows]
        ended = terminated | truncated
        # truncation_terminal: a 500-step truncation stored as terminal, so it does not bootstrap.
        stored_terminal = ended if self.base.truncation_terminal else terminated
        return _StepOutcome(out, out.reward[rows], stored_terminal, ended, recorded)

    def store(self, actions: np.ndarray, step: _StepOutcome) -> None:
        """3. (s, a_i, r, s', terminal) into every agent's memory.

        s' is the observation the step reached (`final_obs`: the env has
        already reset the rows that ended), terminal only on contact or
        success, so a 500-step truncation bootstraps (SPEC.md).
        """
        out, rows = step.out, self.env_rows
        if self.pool:  # each member who played stores the step in its own memory
            learners = np.flatnonzero(self.playing[self.learner_run, self.learner_agent])
            k = self.learner_run[learners]
            obs, next_obs = self.obs[k], out.final_obs[rows][k]
            if self.slot_index:  # s and s' of one episode, both with this episode's slot
                index = self._index_read(learners)
                obs, next_obs = with_agent_index(obs, index), with_agent_index(next_obs, index)
            self.replay.add(learners, obs, actions[k, self.learner_agent[learners]][:, None],
                            step.reward[k], next_obs, step.terminated[k])
        else:
            self.replay.add(np.arange(len(self.live)), self.obs, actions, step.reward, out.final_obs[rows],
                            step.terminated)
        self.obs = out.obs[rows]
        self.ep.record(actions, step.reward, out.contact[rows], self.playing if self.pool else None)
        self.t += 1
        self.steps_done += len(self.live)

    def learn(self, plan: _StepPlan) -> None:
        """4. One minibatch of 32 per agent, uniform over its own memory, and one TD step (eq. 2-4)."""
        if not plan.learn.any():
            return
        if self.pool:
            self._learn_pool(plan)
            return
        b = self.cfg.batch_size
        everyone = bool(plan.learn.all())
        which = None if everyone else np.flatnonzero(plan.learn)
        rows = None if everyone else self._learners(which)
        learners = np.arange(self.learner_run.size) if everyone else rows.numpy()
        runs = self.learner_run[learners]
        # Learner g's B numbers follow its run's 2N exploration numbers, agent after agent.
        at = plan.start[runs] + 2 * self._learner_team[learners] + self.learner_agent[learners] * b
        idx = (plan.draws[at[:, None] + np.arange(b)] * self.replay.size[runs][:, None]).astype(np.int64)
        loss = self.net.update_from_replay(self.replay, runs, self.learner_agent[learners], idx, rows,
                                           self.learner_agent[learners] if self.agent_index else None)
        # Each run's loss is the mean over its agents: the losses ordered by team size, then one
        # [runs, n] view per team size (the same torch mean, so the same bits, as run by run).
        order, groups = self._loss_groups if everyone else self._loss_layout(which)
        ordered = loss.index_select(0, order)
        per_run = torch.cat([ordered[a:a + ks.size * n].view(ks.size, n).mean(1) for n, ks, a in groups])
        ks = self._loss_runs if everyone else np.concatenate([ks for _, ks, _ in groups])
        self.ep.loss_sum[ks] += per_run.numpy()
        self.ep.loss_n[ks] += 1

    def _loss_layout(self, which: np.ndarray) -> tuple[torch.Tensor, list[tuple[int, np.ndarray, int]]]:
        """For the learners of runs `which` (in order, as `update` returns their losses): their
        order by team size, and per team size n (its runs ks, where they begin in that order)."""
        position = np.zeros(self.sizes.size, dtype=np.int64)  # where run k's learners start in the loss
        position[which] = np.cumsum(self.sizes[which]) - self.sizes[which]
        learning = np.zeros(self.sizes.size, dtype=bool)
        learning[which] = True
        order, groups, at = [], [], 0
        for n, ks in self.size_groups:
            ks = ks[learning[ks]]
            if ks.size:
                order.append((position[ks][:, None] + np.arange(n)).ravel())
                groups.append((n, ks, at))
                at += ks.size * n
        return torch.from_numpy(np.concatenate(order)), groups

    def _learn_pool(self, plan: _StepPlan) -> None:
        """4. with a team pool: the members who played this step update on their own memories."""
        b = self.cfg.batch_size
        learners, indices = [], []
        for k in np.flatnonzero(plan.learn):
            n = int(self.sizes[k])
            for i in np.flatnonzero(self.playing[k, :n]):
                g = int(self.first[k] + i)
                first = plan.start[k] + 2 * n + i * b
                draws = plan.draws[first:first + b]
                indices.append((draws * self.replay.size[g]).astype(np.int64))
                learners.append(g)
        rows = np.array(learners, dtype=np.int64)
        loss = self.net.update_from_replay(self.replay, rows, np.zeros_like(rows), np.stack(indices),
                                           torch.from_numpy(rows),
                                           self.learner_agent[rows] if self.agent_index and not self.slot_index
                                           else None  # a slot index is in the memory
                                           ).numpy().astype(np.float64)
        runs = self.learner_run[rows]
        k_live = len(self.live)
        counts = np.bincount(runs, minlength=k_live)
        updated = counts > 0
        self.ep.loss_sum[updated] += (np.bincount(runs, weights=loss, minlength=k_live)[updated]
                                      / counts[updated])
        self.ep.loss_n[updated] += 1

    def sync(self) -> None:
        """5. Target <- online for the runs at a multiple of `target_update_every` steps [paper: 5]
        or, with target_update_unit "updates", for the runs whose learning call of this step made
        their count of learning calls a multiple of it [the authors' code: 200]."""
        cfg, t = self.cfg, self.t  # t: the steps of each run, this one included
        if cfg.target_update_unit == "steps":
            due = t % cfg.target_update_every == 0
        else:  # the count follows from the steps, so a resumed run syncs where it would have
            due = learns_at(cfg, t) & (learning_calls(cfg, t) % cfg.target_update_every == 0)
        if due.all():
            self.net.sync_target()
        elif due.any():
            self.net.sync_target(self._learners(np.flatnonzero(due)))

    def bookkeep(self, plan: _StepPlan, step: _StepOutcome, bar) -> None:
        """6. Episode ends: a metrics row, recordings, checkpoints, final networks; drop finished runs."""
        if not step.ended.any():
            return
        episodes = self.base.episodes
        finished = []
        for k in np.flatnonzero(step.ended):
            run, env_row = self.live[k], int(self.env_rows[k])
            rows = self._learners(np.array([k]))
            # Before anything of this episode is saved, so the last checkpoint predates a divergence.
            _check_finite(run, self.net.params[rows], self.ep.loss_sum[k], int(self.ep.loss_n[k]))
            row = self.ep.row(k, run.n, run.episode, bool(step.out.success[env_row]), float(plan.eps[k]))
            if self.pool:  # bit i: agent i played
                row.append(sum(1 << int(i) for i in np.flatnonzero(self.playing[k])))
            run.rows.append(row)
            if env_row in step.recorded:
                step.recorded[env_row].save(run.dir / RECORDINGS / f"episode_{run.episode:05d}.npz")
            self.ep.reset(k)
            run.episode += 1
            self.recorder.maybe_begin(env_row, run.episode if run.episode < episodes else -1)
            run.steps = int(self.t[k])
            if run.episode % run.config.checkpoint_every == 0 or run.episode == episodes:
                _save_checkpoint(run, self.net, self._replay_state(k, rows), rows, self.pool)
            if run.episode == episodes:
                _write_networks(run, self.net.params[rows], self.shape)
                finished.append(k)
            elif self.pool:  # after the checkpoint, so a resumed run draws this team again
                self._draw_team(k)
            if bar is not None:
                bar.update(1)
        if finished:
            keep = np.array([k for k in range(len(self.live)) if k not in finished], dtype=np.int64)
            self.net.keep(self._learners(keep))
            self.replay.keep(self._learners(keep).numpy() if self.pool else keep)
            self.playing, self.slot = self.playing[keep], self.slot[keep]
            self.ep.keep(keep)
            self.env_rows, self.obs, self.t = self.env_rows[keep], self.obs[keep], self.t[keep]
            self.live = [self.live[k] for k in keep]
            self._set_layout(self.sizes[keep])


def train_runs(config: TrainConfig, seeds: list[int], out_dir: Path | str, progress: bool = True,
               resume: bool = False, loop: str = "auto") -> list[RunResult]:
    """Train one run per seed of `config.agents` agents together; see the module docstring."""
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    out_dir = Path(out_dir)
    if resume and not any(run_dir(out_dir, config.agents, seed).exists() for seed in seeds):
        found = sorted(p.name for p in out_dir.glob("n*_s*")) if out_dir.exists() else []
        raise ValueError(f"resume: no run of {config.agents} agents for these seeds in {out_dir} "
                         f"(found {found or 'nothing'})")
    return train_grid(config, [(config.agents, seed) for seed in seeds], out_dir, progress, resume, loop=loop)


def train_grid(base: TrainConfig, runs: list[tuple[int, int]], out_dir: Path | str, progress: bool = True,
               resume: bool = False, refused: dict | None = None, loop: str = "auto") -> list[RunResult]:
    """Train runs (team size, seed) of any team sizes together, in one lockstep; `base` sets all but
    the team size. With `resume`, runs that have started continue exactly and the others start.
    `loop` steps the lockstep compiled (training.compiled_lockstep: "compiled", or "auto" where it
    covers the config) or in Python ("python", the reference): the same bits either way.

    Every run has its own env row, generators and learners, so a run's bits are
    the same whatever else shares the stack: a grid in one process equals its
    runs one by one. With parameter_sharing each team size is its own stack
    (its tied groups must have one size). Returns the results of the runs trained, in `runs`' order.

    A run that cannot start (its dir in use, results without a checkpoint, another config)
    raises a ValueError before anything is written, or, given a dict `refused`, is left out
    with its one-line reason in refused[(team size, seed)] while the others train (a sweep job).
    """
    torch.set_num_threads(1)  # tiny matmuls: a second thread only adds overhead
    if base.pool_slot_index and not base.scenario.sensor.observe_agent_index:
        raise ValueError("pool_slot_index: expected a world whose agents read their index "
                         "(sensor.observe_agent_index = true), the slot they are told")
    if loop not in LOOPS:
        raise ValueError(f"loop: expected one of {', '.join(LOOPS)}, got {loop!r}")
    if not runs:
        raise ValueError("runs: expected at least one (team size, seed)")
    if len(set(runs)) != len(runs):
        raise ValueError(f"runs: each (team size, seed) at most once, got {sorted(runs)}")
    out_dir = Path(out_dir)
    candidates = [_Run(replace(base, agents=n), seed, run_dir(out_dir, n, seed)) for n, seed in runs]
    # One writer per run dir (a second train or resume is refused), for as long as it trains.
    with ExitStack() as locks:
        the_runs, states = [], []
        for run in candidates:
            held = ExitStack()
            try:
                held.enter_context(run_dir_lock(run.dir))
                states.append(_prepare_run(run, resume))
            except ValueError as err:
                held.close()
                if refused is None:
                    raise
                refused[(run.n, run.seed)] = str(err)
                continue
            locks.enter_context(held)
            the_runs.append(run)
        if not the_runs:
            return []
        sizes = sorted({run.n for run in the_runs})
        stacks = ([[k for k, run in enumerate(the_runs) if run.n == n] for n in sizes]
                  if base.parameter_sharing else [list(range(len(the_runs)))])
        teams = [_Lockstep(base, [the_runs[k] for k in ks], [states[k] for k in ks], loop) for ks in stacks]
        resumed_at = [run.steps for run in the_runs]  # env steps taken before this call
        bar = _progress_bar(the_runs, base, progress)
        started, last_shown = time.perf_counter(), 0.0
        while any(team.live for team in teams):
            for team in teams:
                if not team.live:
                    continue
                if team.compiled is not None:  # steps 1-5, up to the next episode end to keep
                    plan, step = team.compiled_steps(bar)
                else:
                    plan = team.plan()
                    actions = team.act(plan)
                    step = team.step(actions)
                    team.store(actions, step)
                    team.learn(plan)
                    team.sync()
                team.bookkeep(plan, step, bar)
            if bar is not None and time.perf_counter() - last_shown > 0.5:
                last_shown = time.perf_counter()
                steps_done = sum(team.steps_done for team in teams)
                bar.set_postfix_str(_postfix(the_runs, base.dqn, steps_done / (last_shown - started)))
        wall = time.perf_counter() - started
        steps_done = sum(team.steps_done for team in teams)
        if bar is not None:
            bar.set_postfix_str(_postfix(the_runs, base.dqn, steps_done / max(wall, 1e-9)))
            bar.close()
    results = [RunResult(run.seed, run.dir, read_metrics(run.dir / METRICS)) for run in the_runs]
    for n in sorted({run.n for run in the_runs}):
        mine = [k for k, run in enumerate(the_runs) if run.n == n]
        steps = sum(the_runs[k].steps - resumed_at[k] for k in mine)
        print(summary_line([results[k] for k in mine], n, wall, steps), flush=True)
    return results


class _EpisodeRecorder:
    """Records every K-th episode of each run (`record_every`), for `boxpush render --recording`.

    It only reads the step outputs, so recording changes no result. Episode
    e of a run is recorded when e % K == 0; a resumed run re-records its
    episodes since the checkpoint, to the same bits.
    """

    def __init__(self, env: BatchedBoxPushing, every: int) -> None:
        self.every = every
        self.recorder = Recorder(env, envs=[]) if every else None

    def maybe_begin(self, env_row: int, episode: int) -> None:
        """Record the episode `env_row` starts now if it is a K-th one (-1: none follows)."""
        if self.recorder is None:
            return
        if episode >= 0 and episode % self.every == 0:
            self.recorder.begin(env_row, self.recorder.env.episode_scenario(env_row).start_pose)
        else:
            self.recorder.stop(env_row)

    def add(self, actions: np.ndarray, out) -> dict:
        """{env row: Recording} of the recorded episodes that ended in this step."""
        if self.recorder is None:
            return {}
        return {rec.meta["env"]: rec for rec in self.recorder.add(actions, out)}


def _check_finite(run: _Run, params: torch.Tensor, loss_sum: float, updates: int) -> None:
    """A ValueError if the episode run.episode just played left a non-finite TD loss or weight
    (a divergence, e.g. a learning rate far too large); nothing of it is saved then."""
    bad_loss = updates > 0 and not math.isfinite(loss_sum)
    bad_agents = (~torch.isfinite(params).all(dim=1)).nonzero().flatten().tolist()
    if not (bad_loss or bad_agents):
        return
    what = ", ".join(([f"the mean TD loss is {float(loss_sum / updates)!r}"] if bad_loss else [])
                     + ([f"agent(s) {bad_agents} have non-finite weights"] if bad_agents else []))
    kept = (f"its last {CHECKPOINT} and the metrics.csv rows up to it are kept"
            if (run.dir / CHECKPOINT).exists() else "it had no checkpoint yet")
    raise ValueError(f"{run.dir}: training diverged in episode {run.episode} ({what}); the run stopped "
                     f"before saving it, {kept}; lower --learning-rate and train into another --out")


def _save_checkpoint(run: _Run, net: StackedDQN, replay_state: object, rows: torch.Tensor,
                     pool: bool) -> None:
    config = run.config
    state = {
        "kind": CHECKPOINT_KIND, "version": CONFIG_VERSION, "seed": run.seed, "n_agents": config.agents,
        "config": config.learning_dict(), "episode": run.episode, "steps": run.steps,
        "net": net.state(rows), "replay": replay_state,
        "rng": run.rng.bit_generator.state, "torch_rng": run.torch_gen.get_state(),
        "metrics": run.metrics_text(pool),  # metrics.csv's text, the file written next
    }
    # The checkpoint first: metrics.csv and networks.pt are then never ahead of it, and
    # a resume rewrites them from it, so a kill between the writes loses nothing.
    write_bytes(run.dir / CHECKPOINT, torch_bytes(state))
    write_bytes(run.dir / METRICS, state["metrics"].encode())


def _write_networks(run: _Run, params: torch.Tensor, shape: NetShape) -> None:
    """The final online networks of a run that has played all its episodes (agents.policy reads them)."""
    config = run.config
    data = {"kind": NETWORKS_KIND, "version": CONFIG_VERSION, "n_agents": config.agents, "seed": run.seed,
            "obs_size": shape.obs_size, "hidden": shape.hidden, "n_actions": shape.n_actions,
            "angle_encoding": config.scenario.sensor.angle_encoding, "params": params.clone()}
    if config.scenario.sensor.observe_agent_index:  # only then, so other networks files keep their bytes
        data["agent_index"] = True
    if config.pool_slot_index:  # member j of any team of the pool reads j, as it trained
        data["team_sizes"] = [config.team_pool_min, config.agents]
    write_bytes(run.dir / NETWORKS, torch_bytes(data))


def _progress_bar(runs: list[_Run], config: TrainConfig, progress: bool):
    if not progress:
        return None

    sizes = sorted({run.n for run in runs})
    teams = f"n{sizes[0]}" if len(sizes) == 1 else f"n{sizes[0]}-{sizes[-1]}"
    return tqdm(total=len(runs) * config.episodes, initial=sum(r.episode for r in runs), unit="ep",
                desc=f"{teams} x {len(runs)} runs", dynamic_ncols=True)


def _postfix(runs: list[_Run], cfg, steps_per_s: float) -> str:
    recent = [row[2] for run in runs for row in run.rows[-100:]]
    success = f"{np.mean(recent):.0%}" if recent else "-"
    eps = np.mean([run.rows[-1][5] if run.rows else cfg.eps_start for run in runs])  # at episode ends
    return f"success(last 100) {success} eps {eps:.3f} {steps_per_s:,.0f} env steps/s"


def summary_line(results: list[RunResult], n: int, wall: float, steps: int) -> str:
    last = [r.metrics["success"][-200:].mean() for r in results]
    won = np.concatenate([r.metrics["return"][-200:][r.metrics["success"][-200:] > 0] for r in results])
    won_text = f"{won.mean():.1f}" if won.size else "n/a"
    return (f"trained {len(results)} run(s) of {n} agents: success over the last 200 episodes "
            f"{np.mean(last):.1%} (per seed {', '.join(f'{s:.0%}' for s in last)}), mean return of "
            f"successful episodes {won_text} [paper ~700]; {steps} env steps in {wall:.1f} s "
            f"({steps / max(wall, 1e-9):,.0f}/s)")
