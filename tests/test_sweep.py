"""Sweep: skip finished runs, resume a killed sweep exactly, report a failing job, and Ray."""

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from agents.dqn import DQNConfig
from training.config import TrainConfig
from training.sweep import SweepJob, plan_jobs, run_job, sweep

TINY = TrainConfig(episodes=6, checkpoint_every=2, dqn=DQNConfig(buffer_size=200))


def snapshot(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.glob("n*_s*/*"))
            if p.name in ("metrics.csv", "networks.pt")}


def test_finished_runs_are_skipped(tmp_path):
    logs = []
    outcomes = sweep(TINY, [2, 3], [0, 1], tmp_path, workers=1, log=logs.append)
    assert [o.runs for o in outcomes] == [((2, 0), (3, 0), (2, 1), (3, 1))]  # one job, one stack
    assert all(o.error is None for o in outcomes)
    before = snapshot(tmp_path)
    assert len(before) == 8  # 2 sizes x 2 seeds x (metrics, networks)
    logs.clear()
    assert sweep(TINY, [2, 3], [0, 1], tmp_path, workers=1, log=logs.append) == []
    assert any("4 runs already finished" in line for line in logs)
    assert snapshot(tmp_path) == before
    # One more seed: only it is trained.
    jobs, finished = plan_jobs(TINY, [2, 3], [0, 1, 2], tmp_path, workers=2)
    assert [(j.runs, j.resume) for j in jobs] == [(((2, 2),), False), (((3, 2),), False)]  # run by run
    assert len(finished) == 4


def test_a_finished_run_of_the_other_kernel_is_read_back_under_auto(tmp_path):
    """update_kernel "auto" resolves when a run starts, and its rule has grown (shared networks
    train with the fused kernel since 17 Dec): a finished run that resolved otherwise is read
    back as it is, an unfinished one is refused, as is a finished one asked for with the other
    kernel by name."""
    shared = replace(TINY, parameter_sharing=True)
    sweep(replace(shared, dqn=replace(TINY.dqn, update_kernel="torch")), [2], [0], tmp_path / "a", workers=1)
    jobs, finished = plan_jobs(shared, [2], [0], tmp_path / "a", workers=1)
    assert jobs == [] and finished == [(2, 0)]
    with pytest.raises(ValueError, match="update_kernel"):
        plan_jobs(replace(shared, dqn=replace(TINY.dqn, update_kernel="numba")), [2], [0], tmp_path / "a")
    (tmp_path / "a" / "n2_s0" / "networks.pt").unlink()  # now an unfinished torch run
    with pytest.raises(ValueError, match="update_kernel.*--update-kernel torch"):
        plan_jobs(shared, [2], [0], tmp_path / "a", workers=1)


def test_jobs_are_dealt_by_seed_with_every_team_size():
    jobs, _ = plan_jobs(TINY, [3, 4, 5, 6], list(range(5)), Path("/nonexistent"), workers=2)
    assert [sorted({s for _, s in j.runs}) for j in jobs] == [[0, 2, 4], [1, 3]]
    assert all(sorted({n for n, _ in j.runs}) == [3, 4, 5, 6] for j in jobs)


@pytest.mark.slow  # kills and resumes real processes (about 10 s): CI runs it with the slow checks
def test_killed_sweep_resumes_to_the_same_results(tmp_path):
    config = replace(TINY, episodes=20, checkpoint_every=3)
    reference = tmp_path / "reference"
    sweep(config, [2], [0, 1], reference, workers=1, log=lambda _: None)
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "training.cli", "sweep", "--agents", "2", "--seeds", "0-1",
           "--episodes", "20", "--checkpoint-every", "3", "--buffer-size", "200",
           "--out", str(killed), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while not list(killed.glob("n2_s*/checkpoint.pt")) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker, at an arbitrary point
    proc.wait()
    assert not list(killed.glob("n2_s*/networks.pt")), "the sweep finished before it was killed"
    jobs, _ = plan_jobs(config, [2], [0, 1], killed)
    assert jobs[0].resume
    sweep(config, [2], [0, 1], killed, workers=1, log=lambda _: None)
    assert snapshot(killed) == snapshot(reference)


def test_failing_job_is_reported_and_others_go_on(tmp_path):
    (tmp_path / "n3_s0").mkdir()
    (tmp_path / "n3_s0" / "metrics.csv").write_text("garbage")  # results without a checkpoint
    logs = []
    (outcome,) = sweep(TINY, [2, 3], [0], tmp_path, workers=1, log=logs.append)
    assert list(outcome.failed) == [(3, 0)] and "no checkpoint.pt" in outcome.failed[(3, 0)]
    assert [line.split(":")[:2] for line in logs if "FAILED" in line] == [["sweep", " n3 s0"]]
    assert any(line.startswith("sweep: n2 s0: done") for line in logs)
    assert (tmp_path / "n2_s0" / "networks.pt").exists()


def test_run_job_never_raises(tmp_path):
    (tmp_path / "file").write_text("")  # the run dirs would go under a file: an OSError
    job = SweepJob(TINY, ((2, 0), (3, 0)), str(tmp_path / "file" / "out"), resume=False)
    outcome = run_job(job)
    assert set(outcome.failed) == {(2, 0), (3, 0)} and "Not a directory" in outcome.error


def test_ray_local_cluster(tmp_path):
    pytest.importorskip("ray")
    local = tmp_path / "local"
    sweep(TINY, [2, 3], [0], local, workers=1, log=lambda _: None)
    on_ray = tmp_path / "ray"
    outcomes = sweep(TINY, [2, 3], [0], on_ray, workers=2, ray_address="local", log=lambda _: None)
    assert all(o.error is None for o in outcomes)
    assert snapshot(on_ray) == snapshot(local)  # the same bits as on local workers


def test_the_progress_bar_counts_the_episodes_the_runs_have_written(tmp_path):
    from training.sweep import SweepProgress

    job = SweepJob(TINY, ((2, 0), (3, 0)), str(tmp_path), resume=False)
    (tmp_path / "n2_s0").mkdir()
    (tmp_path / "n2_s0" / "metrics.csv").write_text("episode,return,success\n0,1.0,1\n1,2.0,0\n2,3.0,1\n")
    (tmp_path / "n2_s0" / "networks.pt").write_bytes(b"")
    bar = SweepProgress([job], episodes=6, show=True)  # n3_s0 has written nothing yet
    assert (bar.bar.n, bar.bar.total) == (3, 12)
    assert "runs done 1/2" in bar.bar.postfix and "success(last 100 per run) 67%" in bar.bar.postfix
    bar.close()
