"""Independent Q-learning (Sec. 3.2) for R seeds of one team size, trained together.

`train_runs(config, seeds, out_dir)` trains one run per seed. Run r has its
own env row, its own `np.random.Generator` (exploration and minibatch
indices) and `torch.Generator` (initial weights), both seeded with its
seed, its own step and episode counters, and N learners (agent i is
learner r * N + i of one `StackedDQN`). Per step, in this order:

1. epsilon from the run's step count; each agent acts greedily on its own
   Q-network or, with probability epsilon, at random;
2. one batched env step for all runs;
3. every agent stores (s, a_i, r, s', terminal) in its replay memory;
   s' is the pose the step reached, terminal is contact or success only,
   so a 500-step truncation bootstraps (SPEC.md);
4. each agent updates on its own minibatch of 32 (once the run has taken
   `learning_starts` steps);
5. every `target_update_every` steps of the run, target <- online.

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
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from agents.dqn import NetShape, RunReplay, StackedDQN, epsilon, init_params
from agents.policy import NETWORKS_FILE as NETWORKS
from agents.policy import NETWORKS_KIND
from sim.atomic import write_bytes
from sim.batched import BatchedBoxPushing
from sim.regions import N_ACTIONS, region_distance
from training.config import CONFIG_VERSION, TrainConfig
from training.stats import read_metrics, successful_return_curve, windowed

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
    if resume and not any(run_dir(out_dir, config.agents, seed).exists() for seed in seeds):
        found = sorted(p.name for p in out_dir.glob("n*_s*")) if out_dir.exists() else []
        raise ValueError(f"resume: no run of {config.agents} agents for these seeds in {out_dir} "
                         f"(found {found or 'nothing'})")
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
            states.append(load_checkpoint(d / CHECKPOINT, config, seed))
        elif (d / NETWORKS).exists() or (d / METRICS).exists():
            raise ValueError(f"resume: {d} has results but no {CHECKPOINT}; cannot continue it exactly")
        else:
            if (d / CONFIG).exists():
                saved = json.loads((d / CONFIG).read_text())
                if saved.get("config") != config.learning_dict():
                    raise ValueError(f"resume: {d / CONFIG} was written with another config")
            states.append(None)  # killed before its first checkpoint: start it afresh
    return states


def train_runs(config: TrainConfig, seeds: list[int], out_dir: Path | str, progress: bool = True,
               resume: bool = False) -> list[RunResult]:
    """Train one run per seed of `config.agents` agents together; see the module docstring."""
    torch.set_num_threads(1)  # tiny matmuls: a second thread only adds overhead
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    out_dir = Path(out_dir)
    cfg, n = config.dqn, config.agents
    states = _prepare_dirs(config, seeds, out_dir, resume)
    env = BatchedBoxPushing(len(seeds), n, physics=config.physics, on_contact=config.on_contact,
                            angle_encoding=config.angle_encoding)
    shape = NetShape(obs_size=env.obs_size, hidden=cfg.hidden, n_actions=N_ACTIONS)
    runs = [_Run(seed, run_dir(out_dir, n, seed)) for seed in seeds]
    params = torch.cat([init_params(shape, run.torch_gen, n) for run in runs])
    net = StackedDQN(cfg, shape, params)
    replay = RunReplay(len(runs), n, cfg.buffer_size, shape.obs_size)
    for k, (run, state) in enumerate(zip(runs, states)):
        run.dir.mkdir(parents=True, exist_ok=True)
        if state is None:
            info = {"version": CONFIG_VERSION, "seed": run.seed, "n_agents": n,
                    "config": config.learning_dict(), "checkpoint_every": config.checkpoint_every}
            write_bytes(run.dir / CONFIG, (json.dumps(info, indent=2) + "\n").encode())
            continue
        rows = torch.arange(k * n, (k + 1) * n)
        for name, value in state["net"].items():
            expected = getattr(net, name)[rows]
            if value.shape != expected.shape or value.dtype != expected.dtype:
                raise ValueError(f"checkpoint {run.dir / CHECKPOINT}: net.{name} is {tuple(value.shape)} "
                                 f"{value.dtype}, expected {tuple(expected.shape)} {expected.dtype}")
            getattr(net, name)[rows] = value
        replay.load(k, state["replay"])
        run.rng.bit_generator.state = state["rng"]
        run.torch_gen.set_state(state["torch_rng"])
        run.steps, run.episode, run.rows = state["steps"], state["episode"], state["metrics"]
        write_bytes(run.dir / METRICS, metrics_bytes(run.rows, n))
        if run.episode >= config.episodes:  # killed after its last checkpoint
            _write_networks(run, state["net"]["params"], shape, config)

    env.reset()
    obs = np.repeat(env.observe()[:1], len(runs), axis=0)  # every run starts at the start pose
    active = [k for k, run in enumerate(runs) if run.episode < config.episodes]
    env_rows = np.array(active, dtype=np.int64)  # env row of each active run
    keep_learners = torch.tensor([k * n + i for k in active for i in range(n)], dtype=torch.int64)
    net.keep(keep_learners)
    replay.keep(env_rows)
    obs = obs[env_rows]
    live = [runs[k] for k in active]

    bar = _progress_bar(runs, config, progress)
    started, steps_done, last_shown = time.perf_counter(), 0, 0.0
    all_actions = np.zeros((len(runs), n), dtype=np.int64)  # finished rows push a1, ignored
    # Per-step counters of the live runs, as arrays (row k is live[k]).
    t = np.array([run.steps for run in live], dtype=np.int64)  # env steps of each run
    ep = _EpisodeAccumulators(len(live), n)
    batch_n = n * cfg.batch_size
    recorder = _EpisodeRecorder(env, config.record_every)
    for k, run in enumerate(live):
        recorder.maybe_begin(int(env_rows[k]), run.episode)
    while live:
        k_runs = len(live)
        eps = epsilon(cfg, t)
        # Updates happen after this step for runs with t + 1 >= learning_starts, so
        # each run draws its exploration and minibatch numbers in one call.
        learn = (t + 1 >= cfg.learning_starts) & ((t + 1) % cfg.train_every == 0)
        draws = [run.rng.random(2 * n + (batch_n if learn[k] else 0)) for k, run in enumerate(live)]
        # 1. epsilon-greedy actions, each agent on its own network.
        x = torch.from_numpy(obs).repeat_interleave(n, dim=0).unsqueeze(1)  # [K*N, 1, D]
        actions = net.greedy(x).view(k_runs, n).numpy()
        u = np.stack([d[:2 * n] for d in draws])
        explore = u[:, :n] < eps[:, None]
        actions = np.where(explore, (u[:, n:] * N_ACTIONS).astype(np.int64), actions)
        # 2. one step of every env.
        all_actions[env_rows] = actions
        out = env.step(all_actions)
        recorded = recorder.add(all_actions, out)
        reward = out.reward[env_rows]
        terminated = out.terminated[env_rows]
        ended = terminated | out.truncated[env_rows]
        # 3. store; s' is the reached pose, terminal only on contact or success.
        replay.add(np.arange(k_runs), obs, actions, reward, out.final_obs[env_rows], terminated)
        obs = out.obs[env_rows]
        ep.record(actions, reward, out.contact[env_rows])
        t += 1
        # 4. one minibatch of 32 per agent, uniform over its memory.
        if learn.any():
            which = np.flatnonzero(learn)
            idx = np.stack([(draws[k][2 * n:] * replay.size[k]).astype(np.int64) for k in which])
            batch = replay.sample(which, idx.reshape(len(which), n, cfg.batch_size))
            rows = None if learn.all() else _learner_rows(which, n)
            loss = net.update(*batch, rows=rows).view(len(which), n).mean(1).numpy()
            ep.loss_sum[which] += loss
            ep.loss_n[which] += 1
        # 5. target <- online every `target_update_every` steps of a run.
        sync = t % cfg.target_update_every == 0
        if sync.all():
            net.sync_target()
        elif sync.any():
            net.sync_target(_learner_rows(np.flatnonzero(sync), n))
        steps_done += k_runs

        if ended.any():
            finished = []
            for k in np.flatnonzero(ended):
                run = live[k]
                run.rows.append(ep.row(k, run.episode, bool(out.success[env_rows[k]]), float(eps[k])))
                if int(env_rows[k]) in recorded:
                    recorded[int(env_rows[k])].save(run.dir / RECORDINGS / f"episode_{run.episode:05d}.npz")
                ep.reset(k)
                run.episode += 1
                recorder.maybe_begin(int(env_rows[k]), run.episode if run.episode < config.episodes else -1)
                run.steps = int(t[k])
                rows = _learner_rows(np.array([k]), n)
                if run.episode % config.checkpoint_every == 0 or run.episode == config.episodes:
                    _save_checkpoint(run, net, replay, k, rows, config)
                if run.episode == config.episodes:
                    _write_networks(run, net.params[rows], shape, config)
                    finished.append(k)
                if bar is not None:
                    bar.update(1)
            if finished:
                keep = np.array([k for k in range(k_runs) if k not in finished], dtype=np.int64)
                net.keep(_learner_rows(keep, n))
                replay.keep(keep)
                ep.keep(keep)
                env_rows, obs, t = env_rows[keep], obs[keep], t[keep]
                live = [live[k] for k in keep]
        if bar is not None and time.perf_counter() - last_shown > 0.5:
            last_shown = time.perf_counter()
            bar.set_postfix_str(_postfix(runs, cfg, steps_done / (last_shown - started)))
    wall = time.perf_counter() - started
    if bar is not None:
        bar.set_postfix_str(_postfix(runs, cfg, steps_done / max(wall, 1e-9)))
        bar.close()
    results = [RunResult(run.seed, run.dir, read_metrics(run.dir / METRICS)) for run in runs]
    plot_learning_curve(results, out_dir / f"learning_curve_n{n}.png", n)
    print(summary_line(results, n, wall, steps_done), flush=True)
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


def plot_learning_curve(results: list[RunResult], path: Path, n: int, window: int = 100) -> None:
    """Fig. 10: return of successful episodes per `window` episodes, and the success rate, over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = min(len(r.metrics["episode"]) for r in results)
    window = max(1, min(window, episodes // 10))  # short runs get smaller blocks
    blocks = episodes // window
    if blocks == 0:
        return
    ret = np.array([successful_return_curve(r.metrics, window)[:blocks] for r in results])
    succ = np.array([windowed(r.metrics["success"], window)[:blocks] for r in results])
    x = (np.arange(blocks) + 1) * window
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    with warnings.catch_warnings():  # blocks with no success in any seed stay gaps (NaN)
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_ret = np.nanmean(ret, axis=0)
    ax1.plot(x, mean_ret, marker=".")
    ax1.axhline(700, color="grey", ls="--", lw=1, label="paper ~700")
    ax1.set_ylabel("return of successful episodes")
    ax1.legend()
    ax2.plot(x, succ.mean(0) * 100, marker=".", color="C2")
    ax2.set_ylabel("success [%]")
    ax2.set_xlabel("episode")
    fig.suptitle(f"{n} agents, {len(results)} seed(s), per {window} episodes")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_bytes(path, buf.getvalue())
