"""The paper's training grid: team sizes x seeds, on local worker processes or a Ray cluster.

The unfinished runs are dealt into one job per worker, by seed: with W
workers, job j holds seeds j, j + W, ... of every team size, so each job has
every team size and about the same number of locksteps (the longest run
sets a job's length). A job trains all its runs, of every team size, as one
stack in one single-threaded process (`training.trainer.train_grid`):
the per-operation cost of a lockstep is paid once per job, not once per team
size. Jobs run on `workers` local processes, or as Ray tasks when a Ray
address is given (`local` starts an in-process cluster). A run whose `networks.pt` exists is
finished and skipped; a run with a checkpoint is resumed exactly, so a
killed sweep picks up where it stopped. Every run that has a `config.json`
must have been started with the requested settings, finished or not, or
the sweep is refused before any work, naming the run and the differing
fields. A job that fails is reported with its error and the others go on;
the sweep then exits non-zero. A local worker exits within a second of its
parent's death (however the parent died), so no orphan trains on. At the
end, `OUT/learning_curve_n{N}.png` is drawn per team size from all its seeds.
"""

from __future__ import annotations

import json
import os
import threading
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, replace
from multiprocessing import get_context
from pathlib import Path

import numba
from tqdm import tqdm

from agents.policy import NETWORKS_FILE
from sim.scenario import Scenario, scenario_from_dict
from training.config import TrainConfig
from training.rundir import CONFIG, check_run_config, run_dir
from training.trainer import train_grid

PARENT_POLL_S = 0.5  # how often a local worker checks that the sweep that started it lives
PROGRESS_POLL_S = 2.0  # how often the sweep's progress bar reads its runs' metrics.csv


@dataclass(frozen=True)
class SweepJob:
    """Unfinished runs (team size, seed), trained as one stack; `config` sets all but the team size."""

    config: TrainConfig
    runs: tuple[tuple[int, int], ...]
    out_dir: str
    resume: bool  # some of these runs have started: continue them exactly


@dataclass(frozen=True)
class JobOutcome:
    runs: tuple[tuple[int, int], ...]  # the job's runs
    failed: dict[tuple[int, int], str]  # {run: its one-line error}: refused runs, or all of a failed job
    wall_s: float

    @property
    def error(self) -> str | None:
        """The failures, one line per run; None when every run of the job finished."""
        if not self.failed:
            return None
        return "\n".join(f"n{n}_s{seed}: {text}" for (n, seed), text in sorted(self.failed.items()))


def describe_runs(runs: tuple[tuple[int, int], ...]) -> str:
    """'n3 s0,2 | n4 s0,2': the runs of a job, by team size."""
    sizes = sorted({n for n, _ in runs})
    return " | ".join(f"n{n} s" + ",".join(str(s) for m, s in runs if m == n) for n in sizes)


def plan_jobs(base: TrainConfig, team_sizes: list[int], seeds: list[int], out_dir: Path, workers: int = 1
              ) -> tuple[list[SweepJob], list[tuple[int, int]]]:
    """At most `workers` jobs for the runs left to do (module docstring), and the (team size, seed)
    runs already finished. A ValueError, before any job, for a run (finished or not) whose
    config.json says it was started with other settings."""
    todo, finished = [], []
    for seed in seeds:
        for n in sorted(team_sizes):
            done = (run_dir(out_dir, n, seed) / NETWORKS_FILE).exists()
            if (run_dir(out_dir, n, seed) / CONFIG).exists():
                check_run_config(run_dir(out_dir, n, seed) / CONFIG, replace(base, agents=n), seed, done)
            if done:
                finished.append((n, seed))
            else:
                todo.append((n, seed))
    # By seed while there are seeds enough for every worker, else run by run.
    seed_rank = {seed: i for i, seed in enumerate(dict.fromkeys(s for _, s in todo))}
    by_seed = len(seed_rank) >= workers
    dealt: list[list[tuple[int, int]]] = [[] for _ in range(workers)]
    for i, (n, seed) in enumerate(todo):
        dealt[(seed_rank[seed] if by_seed else i) % workers].append((n, seed))
    jobs = [SweepJob(base, tuple(runs), str(out_dir), any(run_dir(out_dir, *r).exists() for r in runs))
            for runs in dealt if runs]
    return jobs, finished


def run_job(job: SweepJob) -> JobOutcome:
    """Train one job in this process; any error comes back as text, never as an exception."""
    os.environ["OMP_NUM_THREADS"] = "1"
    started = time.perf_counter()
    refused: dict[tuple[int, int], str] = {}  # runs that cannot start; the others train
    try:
        train_grid(job.config, list(job.runs), job.out_dir, progress=False, resume=job.resume,
                   refused=refused)
        failed = refused
    except (ValueError, OSError) as err:  # a refusing system or a refused config: its one line
        failed = {run: refused.get(run, str(err)) for run in job.runs}
    except Exception:  # a bug: reported with where it happened; the sweep goes on with the others
        text = traceback.format_exc(limit=4)
        failed = {run: refused.get(run, text) for run in job.runs}
    return JobOutcome(job.runs, failed, time.perf_counter() - started)


def _seed_job(args: tuple) -> tuple[int, float]:
    train, settings, scenario_data, scenario_name, seed, out = args
    started = time.perf_counter()
    train(settings, scenario_from_dict(scenario_data, scenario_name), seed, Path(out))
    return seed, time.perf_counter() - started


def train_seed_runs(train, record: str, settings, scenario: Scenario, seeds: list[int], runs: Path,
                    n_networks: int, workers: int, log=print, what: str = "") -> int:
    """Train every seed whose run runs/n{n_networks}_s{seed} has no networks.pt yet with
    train(settings, scenario, seed, out) (a module-level function: the workers import it), on
    `workers` processes; the number of runs trained. A finished run must hold `record` (a JSON
    file) of the same settings. A run killed before its networks.pt trains again from its start
    (such runs take minutes and keep no checkpoint)."""
    out = [runs / f"n{n_networks}_s{s}" for s in seeds]
    todo = [(s, d) for s, d in zip(seeds, out) if not (d / NETWORKS_FILE).is_file()]
    for d in [d for d in out if (d / NETWORKS_FILE).is_file()]:
        check_recorded_settings(d / record, asdict(settings), asdict(type(settings)()))
    jobs = [(train, settings, scenario.to_dict(), scenario.name, s, str(d)) for s, d in todo]
    if not jobs:
        return 0
    log(f"{what}: {len(jobs)} run(s) on {workers} worker(s)")
    successes = []
    with tqdm(total=len(jobs), unit="run", desc=what, dynamic_ncols=True) as bar:
        for seed, wall in map_jobs(_seed_job, jobs, workers):
            finished = json.loads((runs / f"n{n_networks}_s{seed}" / record).read_text())
            successes.append(finished["success"])
            bar.set_postfix_str(f"s{seed} {wall:.0f} s, success at the end of training {successes[-1]:.0%}, "
                                f"mean so far {sum(successes) / len(successes):.0%}")
            bar.update()
            log(f"{what}: n{n_networks}_s{seed} trained in {wall:.0f} s, its last stretch's success "
                f"{successes[-1]:.0%}")
    return len(jobs)


def check_recorded_settings(path: Path, wanted: dict, defaults: dict) -> None:
    """A ValueError unless the JSON record at `path` holds `wanted` as its "settings"; a setting
    it lacks reads as its value in `defaults` (a setting added after the record was written)."""
    try:
        saved = {**defaults, **json.loads(path.read_text())["settings"]}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: not a finished run's record ({type(err).__name__}); remove "
                         f"{path.parent} to train it again") from None
    if saved != wanted:
        changed = sorted(k for k in saved.keys() | wanted.keys() if saved.get(k) != wanted.get(k))
        raise ValueError(f"{path.parent}: trained with other settings ({', '.join(changed)}); "
                         "use another --out")


def map_jobs(function, jobs: list, workers: int):
    """function(job) of each job, in order, on `workers` spawned processes (1: in this one)."""
    if workers == 1:
        yield from map(function, jobs)
        return
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=start_worker,
                             initargs=(os.getpid(),)) as pool:
        yield from pool.map(function, jobs)


def start_worker(parent_pid: int) -> None:
    """In a pool's worker: one Numba thread, and a daemon thread that ends this process once
    `parent_pid` is gone.

    The workers share the cores, so a large batch's step runs on one thread in each
    (sim.batched.THREADED_MIN_BOXES). A killed sweep's workers are re-parented; without the
    watch they would train on unsupervised and then block forever writing their result to the
    dead parent. Exiting abruptly is safe: every file is written atomically, the run lock dies
    with the process, and a resumed sweep continues the runs.
    """
    numba.set_num_threads(1)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class SweepProgress:
    """A progress bar of the sweep's episodes, read from its runs' metrics.csv (rewritten at each
    checkpoint) by the parent while the workers train: episodes, runs finished, last-100 success."""

    def __init__(self, jobs: list[SweepJob], episodes: int, show: bool) -> None:
        self.dirs = [run_dir(job.out_dir, n, seed) for job in jobs for n, seed in job.runs]
        self.bar = None
        if show:
            self.bar = tqdm(total=len(self.dirs) * episodes, unit="ep", desc="sweep", dynamic_ncols=True)
        self.tick()

    def tick(self) -> None:
        if self.bar is None:
            return
        done, finished, recent = 0, 0, []
        for d in self.dirs:
            try:
                lines = (d / "metrics.csv").read_text().splitlines()[1:]
            except OSError:  # not written yet
                continue
            done += len(lines)
            finished += (d / NETWORKS_FILE).exists()
            recent.extend(line.split(",")[2] == "1" for line in lines[-100:])
        self.bar.n = done
        success = f"{sum(recent) / len(recent):.0%}" if recent else "-"
        self.bar.set_postfix_str(f"runs done {finished}/{len(self.dirs)}, "
                                 f"success(last 100 per run) {success}")

    def log(self, line: str, log) -> None:
        """A log line that does not break the bar."""
        if self.bar is not None and log is print:
            self.bar.write(line)
        else:
            log(line)

    def close(self) -> None:
        if self.bar is not None:
            self.tick()
            self.bar.close()


def run_local(jobs: list[SweepJob], workers: int, report, tick=lambda: None) -> list[JobOutcome]:
    """Jobs on `workers` spawned processes; `report(outcome)` as each finishes, `tick()` between."""
    outcomes = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=start_worker, initargs=(os.getpid(),)) as pool:
        pending = {pool.submit(run_job, job) for job in jobs}
        while pending:
            done, pending = wait(pending, timeout=PROGRESS_POLL_S, return_when=FIRST_COMPLETED)
            for future in done:
                outcomes.append(future.result())
                report(outcomes[-1])
            tick()
    return outcomes


def run_ray(jobs: list[SweepJob], address: str, workers: int, report, tick=lambda: None) -> list[JobOutcome]:
    """Jobs as Ray tasks, one CPU each; `local` starts an in-process cluster of `workers` CPUs."""
    try:
        import ray
    except ImportError:
        raise ValueError("ray-address: Ray is not installed; pip install -e '.[ray]'") from None
    if address == "local":
        ray.init(address="local", num_cpus=workers, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True)
    else:
        ray.init(address=address, ignore_reinit_error=True)
    try:
        task = ray.remote(num_cpus=1)(run_job)
        pending = {task.remote(job): job for job in jobs}
        outcomes = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1, timeout=PROGRESS_POLL_S)
            for ref in done:
                pending.pop(ref)
                outcomes.append(ray.get(ref))
                report(outcomes[-1])
            tick()
        return outcomes
    finally:
        ray.shutdown()


def sweep(base: TrainConfig, team_sizes: list[int], seeds: list[int], out_dir: Path | str,
          workers: int = 2, ray_address: str | None = None, log=print,
          progress: bool = False) -> list[JobOutcome]:
    """Train the grid; returns one outcome per job run (finished runs are skipped). With
    `progress`, a progress bar of the grid's episodes."""
    if workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs, finished = plan_jobs(base, team_sizes, seeds, out_dir, workers)
    if finished:
        log(f"sweep: {len(finished)} runs already finished, skipped")
    if not jobs:
        return []
    log(f"sweep: {len(jobs)} jobs ({sum(len(j.runs) for j in jobs)} runs of {base.episodes} "
        f"episodes, {base.physics}) on {'Ray at ' + ray_address if ray_address else f'{workers} workers'}")

    bar = SweepProgress(jobs, base.episodes, progress)

    def report(outcome: JobOutcome) -> None:
        done = tuple(run for run in outcome.runs if run not in outcome.failed)
        for run, text in sorted(outcome.failed.items()):
            bar.log(f"sweep: {describe_runs((run,))}: FAILED: {text} [{outcome.wall_s:.0f} s]", log)
        if done:
            bar.log(f"sweep: {describe_runs(done)}: done [{outcome.wall_s:.0f} s]", log)

    try:
        if ray_address:
            outcomes = run_ray(jobs, ray_address, workers, report, bar.tick)
        else:
            outcomes = run_local(jobs, workers, report, bar.tick)
    finally:
        bar.close()
    return outcomes

