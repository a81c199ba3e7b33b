"""The paper's training grid: team sizes x seeds, on local worker processes or a Ray cluster.

One job trains every unfinished seed of one team size together
(`training.trainer.train_runs`), single-threaded. Jobs run on `workers`
local processes, or as Ray tasks when a Ray address is given (`local`
starts an in-process cluster). A run whose `networks.pt` exists is
finished and skipped; a run with a checkpoint is resumed exactly, so a
killed sweep picks up where it stopped. Every run that has a `config.json`
must have been started with the requested settings, finished or not, or
the sweep is refused before any work, naming the run and the differing
fields. A job that fails is reported with its error and the others go on;
the sweep then exits non-zero. A local worker exits within a second of its
parent's death (however the parent died), so no orphan trains on.
"""

from __future__ import annotations

import os
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path

from agents.policy import NETWORKS_FILE
from training.config import TrainConfig
from training.run_config import check_run_config
from training.trainer import CONFIG, run_dir, train_runs

PARENT_POLL_S = 0.5  # how often a local worker checks that the sweep that started it lives


@dataclass(frozen=True)
class SweepJob:
    """The unfinished seeds of one team size."""

    config: TrainConfig
    seeds: tuple[int, ...]
    out_dir: str
    resume: bool  # some of these runs have started: continue them exactly


@dataclass(frozen=True)
class JobOutcome:
    agents: int
    seeds: tuple[int, ...]
    error: str | None  # None on success
    wall_s: float


def plan_jobs(base: TrainConfig, team_sizes: list[int], seeds: list[int], out_dir: Path
              ) -> tuple[list[SweepJob], list[tuple[int, int]]]:
    """Jobs for the runs left to do, largest team first (the longest jobs start first),
    and the (team size, seed) runs already finished. A ValueError, before any job, for a run
    (finished or not) whose config.json says it was started with other settings."""
    jobs, finished = [], []
    for n in sorted(team_sizes, reverse=True):
        config = replace(base, agents=n)
        todo = []
        for seed in seeds:
            if (run_dir(out_dir, n, seed) / CONFIG).exists():
                check_run_config(run_dir(out_dir, n, seed) / CONFIG, config, seed)
            if (run_dir(out_dir, n, seed) / NETWORKS_FILE).exists():
                finished.append((n, seed))
            else:
                todo.append(seed)
        if todo:
            started = any(run_dir(out_dir, n, seed).exists() for seed in todo)
            jobs.append(SweepJob(config, tuple(todo), str(out_dir), started))
    return jobs, finished


def run_job(job: SweepJob) -> JobOutcome:
    """Train one job in this process; any error comes back as text, never as an exception."""
    os.environ["OMP_NUM_THREADS"] = "1"
    started = time.perf_counter()
    try:
        train_runs(job.config, list(job.seeds), job.out_dir, progress=False, resume=job.resume)
        error = None
    except (ValueError, OSError) as err:  # a refused run or a refusing system: its one line
        error = str(err)
    except Exception:  # a bug: reported with where it happened; the sweep goes on with the others
        error = traceback.format_exc(limit=4)
    return JobOutcome(job.config.agents, job.seeds, error, time.perf_counter() - started)


def exit_with_parent(parent_pid: int) -> None:
    """In a worker: a daemon thread that ends this process once `parent_pid` is gone.

    A killed sweep's workers are re-parented; without this they would train
    on unsupervised and then block forever writing their result to the dead
    parent. Exiting abruptly is safe: every file is written atomically, the
    run lock dies with the process, and a resumed sweep continues the runs.
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def run_local(jobs: list[SweepJob], workers: int, report) -> list[JobOutcome]:
    """Jobs on `workers` spawned processes; `report(outcome)` as each finishes."""
    outcomes = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                             initializer=exit_with_parent, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(run_job, job) for job in jobs]
        for future in as_completed(futures):
            outcomes.append(future.result())
            report(outcomes[-1])
    return outcomes


def run_ray(jobs: list[SweepJob], address: str, workers: int, report) -> list[JobOutcome]:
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
            done, _ = ray.wait(list(pending), num_returns=1)
            pending.pop(done[0])
            outcomes.append(ray.get(done[0]))
            report(outcomes[-1])
        return outcomes
    finally:
        ray.shutdown()


def sweep(base: TrainConfig, team_sizes: list[int], seeds: list[int], out_dir: Path | str,
          workers: int = 2, ray_address: str | None = None, log=print) -> list[JobOutcome]:
    """Train the grid; returns one outcome per job run (finished runs are skipped)."""
    if workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs, finished = plan_jobs(base, team_sizes, seeds, out_dir)
    if finished:
        log(f"sweep: {len(finished)} runs already finished, skipped")
    if not jobs:
        return []
    log(f"sweep: {len(jobs)} jobs ({sum(len(j.seeds) for j in jobs)} runs of {base.episodes} "
        f"episodes, {base.physics}) on {'Ray at ' + ray_address if ray_address else f'{workers} workers'}")

    def report(outcome: JobOutcome) -> None:
        status = "done" if outcome.error is None else "FAILED: " + outcome.error
        log(f"sweep: {outcome.agents} agents, seeds {list(outcome.seeds)}: {status} "
            f"[{outcome.wall_s:.0f} s]")

    if ray_address:
        return run_ray(jobs, ray_address, workers, report)
    return run_local(jobs, workers, report)
