"""Independent Q-learning (Sec. 3.2) for R seeds of one team size, trained together.

`train_runs(config, seeds, out_dir)` trains one run per seed. Run r has its
own env row, its own `np.random.Generator` (exploration and minibatch
indices) and `torch.Generator` (initial weights), both seeded with its
seed, its own step and episode counters, and N learners (agent i is
learner r * N + i of one `StackedDQN`). Per step, in this order (one
method of `_Lockstep` each; `plan` first draws each run's random numbers):

1. act: epsilon from the run's step count; each agent acts greedily on its own
   Q-network or, with probability epsilon, at random;
2. step: one batched env step for all runs;
3. store: every agent stores (s, a_i, r, s', terminal) in its replay memory;
   s' is the pose the step reached, terminal is contact or success only,
   so a 500-step truncation bootstraps (SPEC.md);
4. learn: each agent updates on its own minibatch of 32 (once the run has
   taken `learning_starts` steps); with `parameter_sharing` the N agents
   are one network, updated with the mean gradient of their N minibatches;
5. sync: every `target_update_every` steps of the run, target <- online;
6. bookkeep: at an episode end, the metrics row, recordings, checkpoints.

A run that has played its episodes stops acting and learning and is
dropped from the stacks. Since no arithmetic mixes runs, a seed trained
with others gives the same bits as that seed alone.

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
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from agents.dqn import NetShape, RunReplay, StackedDQN, epsilon, init_params
from agents.policy import NETWORKS_FILE as NETWORKS
from agents.policy import NETWORKS_KIND
from sim.atomic import remove_stale_temps, write_bytes
from sim.batched import BatchedBoxPushing
from sim.regions import N_ACTIONS, region_distance
from training.config import CONFIG_VERSION, TrainConfig
from training.run_config import check_run_config
from training.run_lock import run_dir_locks
from training.stats import read_metrics

CHECKPOINT = "checkpoint.pt"
RECORDINGS = "recordings"
METRICS = "metrics.csv"
CONFIG = "config.json"
CHECKPOINT_KIND = "boxpush-train-checkpoint"


def run_dir(out_dir: Path | str, n_agents: int, seed: int) -> Path:
    return Path(out_dir) / f"n{n_agents}_s{seed}"


def metric_columns(n_agents: int) -> list[str]:
    return (["episode", "return", "success", "contact", "steps", "epsilon", "loss"]
            + [f"distance_{i}" for i in range(n_agents)])


def torch_bytes(obj: object) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def metrics_bytes(rows: list[list], n_agents: int) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(metric_columns(n_agents))
    for row in rows:
        writer.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue().encode()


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
    if saved != wanted:
        diff = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        detail = ", ".join(f"{k}: checkpoint {saved.get(k)!r} vs now {wanted.get(k)!r}" for k in diff)
        raise ValueError(f"checkpoint {path}: the config differs from the run's ({detail}); "
                         "resume with the same settings or use another --out")
    return state


@dataclass
class RunResult:
    seed: int
    run_dir: Path
    metrics: dict[str, np.ndarray]


class _Run:
    """The host-side state of one run; its learners and replay live in the shared stacks."""

    def __init__(self, seed: int, directory: Path) -> None:
        self.seed = seed
        self.dir = directory
        self.rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator().manual_seed(seed)
        self.steps = 0  # env steps taken by this run, all episodes
        self.episode = 0  # episodes finished
        self.rows: list[list] = []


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

    def record(self, actions: np.ndarray, reward: np.ndarray, contact: np.ndarray) -> None:
        # Fig. 11: each agent's distance between its consecutive push regions.
        self.distance += np.where(self.steps[:, None] > 0, region_distance(actions, self.last), 0)
        self.last = actions.copy()
        self.ret += reward
        self.steps += 1
        self.contact |= contact

    def row(self, k: int, episode: int, success: bool, eps: float) -> list:
        loss = float(self.loss_sum[k] / self.loss_n[k]) if self.loss_n[k] else math.nan
        return [episode, float(self.ret[k]), int(success), int(self.contact[k]), int(self.steps[k]), eps,
                loss, *(int(d) for d in self.distance[k])]

    def reset(self, k: int) -> None:
        for name in ("ret", "steps", "contact", "distance", "last", "loss_sum", "loss_n"):
            getattr(self, name)[k] = 0

    def keep(self, rows: np.ndarray) -> None:
        for name in ("ret", "steps", "contact", "distance", "last", "loss_sum", "loss_n"):
            setattr(self, name, getattr(self, name)[rows])


def _prepare_dirs(config: TrainConfig, seeds: list[int], out_dir: Path, resume: bool) -> list[dict | None]:
    """Check every run dir before anything is written; the checkpoints to resume from."""
    states: list[dict | None] = []
    for seed in seeds:
        d = run_dir(out_dir, config.agents, seed)
        ours = [d / name for name in (CHECKPOINT, NETWORKS, METRICS, CONFIG) if (d / name).exists()]
        if not resume:
            if ours:
                raise ValueError(f"out: run directory {d} already holds {ours[0].name}; pass --resume "
                                 "to continue it, or choose another --out")
            states.append(None)
        elif (d / CHECKPOINT).exists():
            if (d / CONFIG).exists():  # the checkpoint holds its own copy, checked as it loads
                check_run_config(d / CONFIG, config, seed)
            states.append(load_checkpoint(d / CHECKPOINT, config, seed))
        elif (d / NETWORKS).exists() or (d / METRICS).exists():
            raise ValueError(f"resume: {d} has results but no {CHECKPOINT}; cannot continue it exactly")
        else:
            if (d / CONFIG).exists():
                check_run_config(d / CONFIG, config, seed)
            states.append(None)  # killed before its first checkpoint: start it afresh
    return states


class _StepPlan(NamedTuple):
    """The random numbers and switches of one lockstep, per live run k."""

    eps: np.ndarray  # [K] epsilon from each run's step count [paper: 1.0 -> 0.005 over 100,000 steps]
    learn: np.ndarray  # [K] bool: the run's agents update after this step
    draws: list[np.ndarray]  # per run: 2N exploration numbers, then N * B minibatch numbers if learning


class _StepOutcome(NamedTuple):
    """One env step, cut to the live runs (row k: live run k)."""

    out: object  # the batched env's StepOutput, every env row
    reward: np.ndarray
    terminated: np.ndarray  # stored as terminal, no bootstrap: contact or success (and truncation
    # with truncation_terminal)
    ended: np.ndarray  # terminated or truncated: the episode is over
    recorded: dict  # {env row: Recording} of recorded episodes that ended now


class _Lockstep:
    """Every live run of one team size, stepped together: act -> step -> store -> learn -> sync -> bookkeep.

    Run k's N agents are learners k*N .. k*N+N-1 of one StackedDQN and its
    replay is row k of one RunReplay; `env_rows[k]` is its row in the batched
    env. Finished runs are dropped from every stack, so the others keep
    their bits (no arithmetic mixes runs).
    """

    def __init__(self, config: TrainConfig, runs: list[_Run], states: list[dict | None]) -> None:
        cfg, n = config.dqn, config.agents
        self.config, self.cfg, self.n = config, cfg, n
        self.runs = runs
        self.env = BatchedBoxPushing(len(runs), n, **config.env_options())
        self.shape = NetShape(obs_size=self.env.obs_size, hidden=cfg.hidden, n_actions=N_ACTIONS)
        # Initial weights draw from each run's own torch generator, run after run.
        # With parameter_sharing the N agents of a run are one network: one draw, N tied copies.
        draws = 1 if config.parameter_sharing else n
        params = torch.cat([init_params(self.shape, run.torch_gen, draws, cfg.init).expand(n, -1)
                            for run in runs])
        self.net = StackedDQN(cfg, self.shape, params, tied=n if config.parameter_sharing else 1)
        self.replay = RunReplay(len(runs), n, cfg.buffer_size, self.shape.obs_size)
        for k, (run, state) in enumerate(zip(runs, states)):
            run.dir.mkdir(parents=True, exist_ok=True)
            if state is None:
                info = {"version": CONFIG_VERSION, "seed": run.seed, "n_agents": n,
                        "config": config.learning_dict(), "checkpoint_every": config.checkpoint_every}
                write_bytes(run.dir / CONFIG, (json.dumps(info, indent=2) + "\n").encode())
            else:
                self._resume(k, run, state)

        self.env.reset()
        active = np.array([k for k, run in enumerate(runs) if run.episode < config.episodes], dtype=np.int64)
        self.env_rows = active  # env row of each live run
        self.obs = np.repeat(self.env.observe()[:1], len(runs), axis=0)[active]  # all start at the start pose
        self.net.keep(_learner_rows(active, n))
        self.replay.keep(active)
        self.live = [runs[k] for k in active]
        self.t = np.array([run.steps for run in self.live], dtype=np.int64)  # env steps of each live run
        self.ep = _EpisodeAccumulators(len(self.live), n)
        # Every env row steps each lockstep; the rows of finished runs keep their
        # last actions, and what they do is ignored.
        self.all_actions = np.zeros((len(runs), n), dtype=np.int64)
        self.recorder = _EpisodeRecorder(self.env, config.record_every)
        for k, run in enumerate(self.live):
            self.recorder.maybe_begin(int(self.env_rows[k]), run.episode)
        self.steps_done = 0  # env steps of all runs in this call

    def _resume(self, k: int, run: _Run, state: dict) -> None:
        """Run k continues exactly from its checkpoint."""
        where = f"checkpoint {run.dir / CHECKPOINT}"
        self.net.load(_learner_rows(np.array([k]), self.n), state["net"], where)
        self.replay.load(k, state["replay"], where)
        run.rng.bit_generator.state = state["rng"]
        run.torch_gen.set_state(state["torch_rng"])
        run.steps, run.episode, run.rows = state["steps"], state["episode"], state["metrics"]
        write_bytes(run.dir / METRICS, metrics_bytes(run.rows, self.n))
        if run.episode >= self.config.episodes:  # killed after its last checkpoint
            _write_networks(run, state["net"]["params"], self.shape, self.config)

    def plan(self) -> _StepPlan:
        """Epsilon, who learns, and each run's random numbers for this lockstep, in one draw per run."""
        cfg, t = self.cfg, self.t
        # Updates happen after this step for runs with t + 1 >= learning_starts.
        learn = (t + 1 >= cfg.learning_starts) & ((t + 1) % cfg.train_every == 0)
        batch_n = self.n * cfg.batch_size
        draws = [run.rng.random(2 * self.n + (batch_n if learn[k] else 0)) for k, run in enumerate(self.live)]
        return _StepPlan(epsilon(cfg, t), learn, draws)

    def act(self, plan: _StepPlan) -> np.ndarray:
        """1. Epsilon-greedy actions [K, N]: each agent greedy on its own Q-network, or at random."""
        n = self.n
        x = torch.from_numpy(self.obs).repeat_interleave(n, dim=0).unsqueeze(1)  # [K*N, 1, D]
        greedy = self.net.greedy(x).view(len(self.live), n).numpy()
        u = np.stack([d[:2 * n] for d in plan.draws])
        explore = u[:, :n] < plan.eps[:, None]
        return np.where(explore, (u[:, n:] * N_ACTIONS).astype(np.int64), greedy)

    def step(self, actions: np.ndarray) -> _StepOutcome:
        """2. One step of every env."""
        self.all_actions[self.env_rows] = actions
        out = self.env.step(self.all_actions)
        recorded = self.recorder.add(self.all_actions, out)
        rows = self.env_rows
        terminated, truncated = out.terminated[rows], out.truncated[rows]
        ended = terminated | truncated
        # truncation_terminal: a 500-step truncation stored as terminal, so it does not bootstrap.
        stored_terminal = ended if self.config.truncation_terminal else terminated
        return _StepOutcome(out, out.reward[rows], stored_terminal, ended, recorded)

    def store(self, actions: np.ndarray, step: _StepOutcome) -> None:
        """3. (s, a_i, r, s', terminal) into every agent's memory.

        s' is the observation the step reached (`final_obs`: the env has
        already reset the rows that ended), terminal only on contact or
        success, so a 500-step truncation bootstraps (SPEC.md).
        """
        out, rows = step.out, self.env_rows
        self.replay.add(np.arange(len(self.live)), self.obs, actions, step.reward, out.final_obs[rows],
                        step.terminated)
        self.obs = out.obs[rows]
        self.ep.record(actions, step.reward, out.contact[rows])
        self.t += 1
        self.steps_done += len(self.live)

    def learn(self, plan: _StepPlan) -> None:
        """4. One minibatch of 32 per agent, uniform over its own memory, and one TD step (eq. 2-4)."""
        if not plan.learn.any():
            return
        n, b = self.n, self.cfg.batch_size
        which = np.flatnonzero(plan.learn)
        idx = np.stack([(plan.draws[k][2 * n:] * self.replay.size[k]).astype(np.int64) for k in which])
        batch = self.replay.sample(which, idx.reshape(len(which), n, b))
        rows = None if plan.learn.all() else _learner_rows(which, n)
        loss = self.net.update(*batch, rows=rows).view(len(which), n).mean(1).numpy()
        self.ep.loss_sum[which] += loss
        self.ep.loss_n[which] += 1

    def sync(self) -> None:
        """5. Target <- online for the runs at a multiple of `target_update_every` steps [paper: 5]."""
        due = self.t % self.cfg.target_update_every == 0
        if due.all():
            self.net.sync_target()
        elif due.any():
            self.net.sync_target(_learner_rows(np.flatnonzero(due), self.n))

    def bookkeep(self, plan: _StepPlan, step: _StepOutcome, bar) -> None:
        """6. Episode ends: a metrics row, recordings, checkpoints, final networks; drop finished runs."""
        if not step.ended.any():
            return
        config, n = self.config, self.n
        finished = []
        for k in np.flatnonzero(step.ended):
            run, env_row = self.live[k], int(self.env_rows[k])
            rows = _learner_rows(np.array([k]), n)
            # Before anything of this episode is saved, so the last checkpoint predates a divergence.
            _check_finite(run, self.net.params[rows], self.ep.loss_sum[k], int(self.ep.loss_n[k]))
            run.rows.append(self.ep.row(k, run.episode, bool(step.out.success[env_row]), float(plan.eps[k])))
            if env_row in step.recorded:
                step.recorded[env_row].save(run.dir / RECORDINGS / f"episode_{run.episode:05d}.npz")
            self.ep.reset(k)
            run.episode += 1
            self.recorder.maybe_begin(env_row, run.episode if run.episode < config.episodes else -1)
            run.steps = int(self.t[k])
            if run.episode % config.checkpoint_every == 0 or run.episode == config.episodes:
                _save_checkpoint(run, self.net, self.replay, k, rows, config)
            if run.episode == config.episodes:
                _write_networks(run, self.net.params[rows], self.shape, config)
                finished.append(k)
            if bar is not None:
                bar.update(1)
        if finished:
            keep = np.array([k for k in range(len(self.live)) if k not in finished], dtype=np.int64)
            self.net.keep(_learner_rows(keep, n))
            self.replay.keep(keep)
            self.ep.keep(keep)
            self.env_rows, self.obs, self.t = self.env_rows[keep], self.obs[keep], self.t[keep]
            self.live = [self.live[k] for k in keep]


def train_runs(config: TrainConfig, seeds: list[int], out_dir: Path | str, progress: bool = True,
               resume: bool = False) -> list[RunResult]:
    """Train one run per seed of `config.agents` agents together; see the module docstring."""
    torch.set_num_threads(1)  # tiny matmuls: a second thread only adds overhead
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    out_dir = Path(out_dir)
    dirs = [run_dir(out_dir, config.agents, seed) for seed in seeds]
    if resume and not any(d.exists() for d in dirs):  # checked before the locks create them
        found = sorted(p.name for p in out_dir.glob("n*_s*")) if out_dir.exists() else []
        raise ValueError(f"resume: no run of {config.agents} agents for these seeds in {out_dir} "
                         f"(found {found or 'nothing'})")
    # One writer per run dir (a second train or resume is refused); under the lock, the
    # temp files of writes a killed process left are stale and go.
    with run_dir_locks(dirs):
        for d in dirs:
            remove_stale_temps(d)
            remove_stale_temps(d / RECORDINGS)
        states = _prepare_dirs(config, seeds, out_dir, resume)
        runs = [_Run(seed, d) for seed, d in zip(seeds, dirs)]
        team = _Lockstep(config, runs, states)
        bar = _progress_bar(runs, config, progress)
        started, last_shown = time.perf_counter(), 0.0
        while team.live:
            plan = team.plan()
            actions = team.act(plan)
            step = team.step(actions)
            team.store(actions, step)
            team.learn(plan)
            team.sync()
            team.bookkeep(plan, step, bar)
            if bar is not None and time.perf_counter() - last_shown > 0.5:
                last_shown = time.perf_counter()
                bar.set_postfix_str(_postfix(runs, config.dqn, team.steps_done / (last_shown - started)))
        wall = time.perf_counter() - started
        if bar is not None:
            bar.set_postfix_str(_postfix(runs, config.dqn, team.steps_done / max(wall, 1e-9)))
            bar.close()
    results = [RunResult(run.seed, run.dir, read_metrics(run.dir / METRICS)) for run in runs]
    from training.figures import plot_learning_curves  # matplotlib only once a run has finished

    plot_learning_curves({config.agents: [run.dir for run in runs]},
                         out_dir / f"learning_curve_n{config.agents}.png")
    print(summary_line(results, config.agents, wall, team.steps_done), flush=True)
    return results


class _EpisodeRecorder:
    """Records every K-th episode of each run (`record_every`), for `boxpush render --recording`.

    It only reads the step outputs, so recording changes no result. Episode
    e of a run is recorded when e % K == 0; a resumed run re-records its
    episodes since the checkpoint, to the same bits.
    """

    def __init__(self, env: BatchedBoxPushing, every: int) -> None:
        from render.recording import Recorder  # numpy only; no pygame

        self.every = every
        self.recorder = Recorder(env, envs=[]) if every else None

    def maybe_begin(self, env_row: int, episode: int) -> None:
        """Record the episode `env_row` starts now if it is a K-th one (-1: none follows)."""
        if self.recorder is None:
            return
        if episode >= 0 and episode % self.every == 0:
            self.recorder.begin(env_row, self.recorder.env.layout.start_pose)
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


def _learner_rows(run_rows: np.ndarray, n: int) -> torch.Tensor:
    return torch.from_numpy((run_rows[:, None] * n + np.arange(n)).ravel())


def _save_checkpoint(run: _Run, net: StackedDQN, replay: RunReplay, k: int, rows: torch.Tensor,
                     config: TrainConfig) -> None:
    state = {
        "kind": CHECKPOINT_KIND, "version": CONFIG_VERSION, "seed": run.seed, "n_agents": config.agents,
        "config": config.learning_dict(), "episode": run.episode, "steps": run.steps,
        "net": net.state(rows), "replay": replay.state(k),
        "rng": run.rng.bit_generator.state, "torch_rng": run.torch_gen.get_state(),
        "metrics": run.rows,
    }
    # The checkpoint first: metrics.csv and networks.pt are then never ahead of it, and
    # a resume rewrites them from it, so a kill between the writes loses nothing.
    write_bytes(run.dir / CHECKPOINT, torch_bytes(state))
    write_bytes(run.dir / METRICS, metrics_bytes(run.rows, config.agents))


def _write_networks(run: _Run, params: torch.Tensor, shape: NetShape, config: TrainConfig) -> None:
    """The final online networks of a run that has played all its episodes (agents.policy reads them)."""
    data = {"kind": NETWORKS_KIND, "version": CONFIG_VERSION, "n_agents": config.agents, "seed": run.seed,
            "obs_size": shape.obs_size, "hidden": shape.hidden, "n_actions": shape.n_actions,
            "angle_encoding": config.angle_encoding, "params": params.clone()}
    write_bytes(run.dir / NETWORKS, torch_bytes(data))


def _progress_bar(runs: list[_Run], config: TrainConfig, progress: bool):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=len(runs) * config.episodes, initial=sum(r.episode for r in runs), unit="ep",
                desc=f"n{config.agents} x {len(runs)} seeds", dynamic_ncols=True)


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
