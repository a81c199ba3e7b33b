"""Results are never lost, overwritten or silently skipped; bad input is refused before
any work, in one line (rc 2; rc 1 where the system refuses, rc 130 on Ctrl-C).

One test per case of docs/reliability.md. Each asserts the exit code, that stderr is one line naming the flag
or file, and that every result file keeps its bytes. "Before any work" is shown by making the work
itself fail the test (`no_work`): a check that ran after it would never be reached.
"""

from __future__ import annotations

import errno
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from sim.batched import BatchedBoxPushing
from sim.env import BoxPushingEnv
from sim.scenario import load_scenario
from training.cli import main
from training.run_lock import run_dir_lock
from training.rundir import config_differences

ROOT = Path(__file__).resolve().parents[1]
TINY_TRAIN = ["--agents", "2", "--episodes", "4", "--checkpoint-every", "2", "--buffer-size", "200",
              "--no-progress"]


def snapshot(directory: Path) -> dict[str, bytes]:
    """Every file below `directory`, by relative path."""
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*"))
            if p.is_file()}


def refused(capsys, argv: list[str], rc: int = 2) -> str:
    """Run `boxpush argv`; assert its exit code and a one-line message on stderr (beside the
    progress bar of work that had started), which is returned."""
    assert main(argv) == rc
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line and not line.startswith("transfer:")]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"boxpush {argv[0]}: ")
    return lines[0]


@pytest.fixture
def sweep_copy(tiny_sweep, tmp_path) -> Path:
    """A writable copy of the finished 2- and 3-agent sweep, with transfer results in it."""
    work = tmp_path / "sweep"
    shutil.copytree(tiny_sweep, work)
    (work / "transfer.csv").write_text("train_agents,run_agents\n2,2\n")
    (work / "transfer.md").write_text("the paper table\n")
    return work


@pytest.fixture
def no_work(monkeypatch):
    """Any transfer cell or training step makes the test fail: checks must come first."""
    def forbidden(*args, **kwargs):
        raise AssertionError("work started before the arguments were checked")

    for consumer in ("evaluation", "ablate", "scaling"):  # every study that plays cells
        monkeypatch.setattr(f"training.studies.{consumer}.evaluate_cell", forbidden)
    monkeypatch.setattr("training.trainer._Lockstep", forbidden)
    monkeypatch.setattr("training.sweep.run_local", forbidden)


# -- results are never replaced silently ------------------------------------------------------

def test_evaluate_refuses_an_out_holding_results_unless_force(sweep_copy, capsys, no_work):
    before = snapshot(sweep_copy)
    line = refused(capsys, ["evaluate", str(sweep_copy), "--out", str(sweep_copy), "--episodes", "2"])
    assert "--out" in line and "transfer.csv, transfer.md" in line and "--force" in line
    assert snapshot(sweep_copy) == before


def test_evaluate_force_replaces_the_results(sweep_copy, capsys):
    assert main(["evaluate", str(sweep_copy), "--out", str(sweep_copy), "--episodes", "2",
                 "--run-agents", "2", "--noise", "0", "--force"]) == 0
    assert (sweep_copy / "transfer.csv").read_text().startswith("train_agents,run_agents,noise")


def test_report_refuses_an_existing_report_unless_force(sweep_copy, tmp_path, capsys):
    line = refused(capsys, ["report", str(sweep_copy), "--no-media"])  # the fixture's is no transfer.csv
    assert f"{sweep_copy / 'transfer.csv'}: column(s) ['noise'," in line
    (sweep_copy / "transfer.csv").unlink()
    out = tmp_path / "report"
    out.mkdir()
    (out / "REPORT.md").write_text("the committed report\n")
    line = refused(capsys, ["report", str(sweep_copy), "--out", str(out), "--no-media"])
    assert "--out" in line and "REPORT.md" in line and "--force" in line
    assert (out / "REPORT.md").read_text() == "the committed report\n"
    assert not (out / "figures").exists()  # nothing drawn before the refusal
    assert main(["report", str(sweep_copy), "--out", str(out), "--no-media", "--force"]) == 0
    assert (out / "REPORT.md").read_text().startswith("# boxpush results: kinematic")


def test_sweep_refuses_finished_runs_trained_with_other_settings(sweep_copy, capsys, no_work):
    before = snapshot(sweep_copy)
    # The fixture's runs have 8 episodes and buffer 300; ask for 6 and 200.
    line = refused(capsys, ["sweep", "--agents", "2,3", "--seeds", "0,1", "--episodes", "6",
                            "--buffer-size", "300", "--out", str(sweep_copy), "--workers", "1"])
    assert "config.json" in line and "n2_s0" in line  # the first run planned: seed 0, smallest team
    assert "episodes (run 8 vs now 6)" in line
    assert snapshot(sweep_copy) == before


def test_sweep_refuses_unfinished_runs_with_other_settings_before_any_job(sweep_copy, capsys, no_work):
    for name in ("networks.pt", "checkpoint.pt", "metrics.csv"):  # n2_s1 as if killed early
        (sweep_copy / "n2_s1" / name).unlink()
    before = snapshot(sweep_copy)
    line = refused(capsys, ["sweep", "--agents", "2", "--seeds", "0,1", "--episodes", "8",
                            "--buffer-size", "300", "--learning-rate", "0.01", "--out", str(sweep_copy)])
    assert "n2_s0" in line and "dqn.learning_rate (run 0.001 vs now 0.01)" in line
    assert snapshot(sweep_copy) == before


ONE_VARIANT_STUDY = """
name = "one"
team_sizes = [2]
noises = [0.0]
eval_episodes = 2

[[variant]]
name = "baseline"
kind = "train"
hypothesis = "SPEC as today."
"""


def test_ablate_refuses_to_replay_a_table_played_with_other_settings(tmp_path, capsys):
    study, out = tmp_path / "one.toml", tmp_path / "study"
    study.write_text(ONE_VARIANT_STUDY)
    args = ["ablate", str(study), "--out", str(out), "--seeds", "0", "--episodes", "2",
            "--no-interactions"]
    assert main(args) == 0
    capsys.readouterr()
    table = out / "tables" / "baseline" / "default"
    before = snapshot(table)
    line = refused(capsys, [*args, "--eval-episodes", "3"])
    assert f"{table / 'meta.json'}: " in line and "eval_episodes (table 2 vs now 3)" in line
    assert "--force" in line
    assert snapshot(table) == before
    assert main([*args, "--eval-episodes", "3", "--force"]) == 0
    assert '"eval_episodes": 3' in (table / "meta.json").read_text()


def test_config_differences_name_nested_fields():
    saved = {"episodes": 8, "physics": "kinematic", "dqn": {"gamma": 0.99, "hidden": 16}}
    wanted = {"episodes": 8, "physics": "pymunk", "dqn": {"gamma": 0.9, "hidden": 16}, "agents": 3}
    assert config_differences(saved, wanted) == [
        "agents (run None vs now 3)", "dqn.gamma (run 0.99 vs now 0.9)",
        "physics (run 'kinematic' vs now 'pymunk')"]
    assert config_differences(saved, saved) == []


# -- every argument and path is checked before any work ---------------------------------------

def test_evaluate_out_that_is_a_file_is_refused_before_work(sweep_copy, tmp_path, capsys, no_work):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    before = snapshot(sweep_copy)
    line = refused(capsys, ["evaluate", str(sweep_copy), "--out", str(blocker)])
    assert "--out" in line and str(blocker) in line
    assert blocker.read_text() == "not a directory" and snapshot(sweep_copy) == before


def test_a_broken_timings_json_is_refused_before_work(sweep_copy, tmp_path, capsys, no_work):
    out = tmp_path / "e"
    out.mkdir()
    (out / "timings.json").write_text("[{")
    line = refused(capsys, ["evaluate", str(sweep_copy), "--out", str(out)])
    assert f"{out / 'timings.json'} is not valid JSON" in line
    line = refused(capsys, ["sweep", "--agents", "2", "--seeds", "0", "--out", str(out)])
    assert f"{out / 'timings.json'} is not valid JSON" in line
    assert snapshot(out) == {"timings.json": b"[{"}


def test_evaluate_bad_run_agents_is_refused_before_work(sweep_copy, tmp_path, capsys, no_work):
    line = refused(capsys, ["evaluate", str(sweep_copy), "--run-agents", "3,4,5,0",
                            "--out", str(tmp_path / "e")])
    assert "--run-agents" in line and "n_run" not in line
    assert not (tmp_path / "e").exists()


def test_evaluate_refuses_a_run_whose_name_disagrees_with_its_networks(sweep_copy, tmp_path, capsys,
                                                                        no_work):
    shutil.copytree(sweep_copy / "n3_s0", sweep_copy / "n4_s0")  # 3-agent networks named n4
    line = refused(capsys, ["evaluate", str(sweep_copy), "--out", str(tmp_path / "e")])
    assert "n4_s0/networks.pt" in line and "holds 3 agents' networks" in line
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize("command", ["evaluate", "render"])
def test_a_run_config_with_an_unknown_setting_is_refused_before_work(command, sweep_copy, tmp_path, capsys,
                                                                    no_work):
    path = sweep_copy / "n2_s1" / "config.json"
    path.write_text(path.read_text().replace('"physics"', '"fysics"'))
    before = snapshot(sweep_copy)
    argv = (["evaluate", str(sweep_copy), "--out", str(tmp_path / "e")] if command == "evaluate" else
            ["render", str(sweep_copy / "n2_s1"), "--trace", str(tmp_path / "t.png")])
    line = refused(capsys, argv)
    assert f"{path}: field 'config': unknown setting(s) ['fysics']" in line
    assert snapshot(sweep_copy) == before and list(tmp_path.iterdir()) == [sweep_copy]


@pytest.mark.parametrize("argv", [
    ["train", *TINY_TRAIN, "--out", "{file}"],
    ["train", *TINY_TRAIN, "--out", "{file}/sub"],
    ["sweep", "--agents", "2", "--seeds", "0", "--out", "{file}"],
    ["evaluate", "{sweep}", "--out", "{file}/sub"],
    ["report", "{sweep}", "--out", "{file}", "--force"],
    ["render", "--policy", "scripted", "--trace", "{file}/trace.png"],
    ["compare", "--out", "{file}"],
], ids=["train", "train-below", "sweep", "evaluate", "report", "render", "compare"])
def test_a_file_in_the_way_of_out_is_one_line(argv, sweep_copy, tmp_path, capsys, no_work):
    blocker = tmp_path / "a_file"
    blocker.write_text("in the way")
    before = snapshot(sweep_copy)
    argv = [a.format(file=blocker, sweep=sweep_copy) for a in argv]
    line = refused(capsys, argv)
    assert str(blocker) in line and "a file" in line and "--" in line
    assert blocker.read_text() == "in the way" and snapshot(sweep_copy) == before


def test_read_only_out_is_one_line(capsys, no_work):
    # A process's /proc directory refuses new files even to root, so this runs under any user.
    line = refused(capsys, ["train", *TINY_TRAIN, "--out", "/proc/1/boxpush-runs"])
    assert "--out" in line and "cannot write in /proc/1" in line


def test_full_disk_is_one_line_and_leaves_the_old_results(sweep_copy, monkeypatch, capsys):
    def disk_full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("sim.atomic.os.fsync", disk_full)
    before = snapshot(sweep_copy)
    line = refused(capsys, ["evaluate", str(sweep_copy), "--out", str(sweep_copy), "--episodes", "2",
                            "--run-agents", "2", "--noise", "0", "--force"], rc=1)
    assert "No space left on device" in line
    assert snapshot(sweep_copy) == before  # no half-written file, no temp file left


def test_report_on_a_missing_dir_or_a_file(tmp_path, capsys):
    line = refused(capsys, ["report", str(tmp_path / "missing")])
    assert line.endswith(f"dir: {tmp_path / 'missing'} does not exist")
    (tmp_path / "f").write_text("x")
    assert "is a file" in refused(capsys, ["report", str(tmp_path / "f")])
    assert snapshot(tmp_path) == {"f": b"x"}


@pytest.mark.parametrize(("argv", "flag"), [
    (["train", "--agents", "100000000"], "agents"),
    (["train", "--seeds", "0-100000000000"], "seeds"),
    (["train", "--seed", "100000000000000000000000"], "seed"),
    (["sweep", "--agents", "3,100000000"], "--agents"),
    (["sweep", "--seeds", "0-100000000000"], "seeds"),
    (["evaluate", "{sweep}", "--episodes", "1000000000"], "--episodes"),
    (["scripted", "--episodes", "1000000000"], "--episodes"),
    (["train", "--learning-rate", "1e300"], "learning_rate"),
    (["train", "--buffer-size", "100000000000"], "dqn.buffer_size"),
    (["train", "--hidden", "100000000"], "dqn.hidden"),
    (["train", "--batch-size", "100000000"], "dqn.batch_size"),
    (["train", "--episodes", "100000000000000000000"], "episodes"),
], ids=["train-agents", "train-seeds", "train-seed", "sweep-agents", "sweep-seeds", "evaluate-episodes",
        "scripted-episodes", "learning-rate-1e300", "buffer-size", "hidden", "batch-size", "episodes"])
def test_huge_values_are_refused_before_any_allocation(argv, flag, sweep_copy, tmp_path, capsys, no_work):
    argv = [a.format(sweep=sweep_copy) for a in argv]
    if argv[0] != "scripted":
        argv += ["--out", str(tmp_path / "out")]
    line = refused(capsys, argv)
    assert flag in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv", [
    ["train", *TINY_TRAIN, "--out", "{tmp}/out"],
    ["sweep", "--agents", "2", "--seeds", "0", "--episodes", "2", "--out", "{tmp}/out"],
    ["evaluate", "{sweep}", "--episodes", "2", "--out", "{tmp}/out"],
    ["render", "--policy", "scripted", "--trace", "{tmp}/out/t.png"],
    ["render", "{sweep}/n2_s0", "--trace", "{tmp}/out/t.png"],
    ["compare", "--out", "{tmp}/out"],
    ["scripted", "--episodes", "2"],
], ids=["train", "sweep", "evaluate", "render-scripted", "render-run", "compare", "scripted"])
def test_a_bad_scenario_name_is_one_line_before_any_work(argv, sweep_copy, tmp_path, capsys, no_work):
    before = snapshot(sweep_copy)
    argv = [a.format(tmp=tmp_path, sweep=sweep_copy) for a in argv] + ["--scenario", "no_such_world"]
    line = refused(capsys, argv)
    assert "scenario: 'no_such_world' is neither a file nor one of ['paper'," in line
    assert "momentum_viscous" in line  # the shipped names, to choose from
    assert not (tmp_path / "out").exists() and snapshot(sweep_copy) == before


def test_a_bad_scenario_file_names_its_section_and_field(tmp_path, capsys, no_work):
    world = tmp_path / "world.toml"
    world.write_text('based_on = "paper"\n[pushes]\ndistance = -1.0\n')
    line = refused(capsys, ["scripted", "--episodes", "2", "--scenario", str(world)])
    assert "scenario pushes.distance: expected a number in [0, 100], got -1.0" in line
    world.write_text('based_on = "paper"\n[box]\nwidht = 50.0\n')
    line = refused(capsys, ["train", *TINY_TRAIN, "--scenario", str(world), "--out", str(tmp_path / "out")])
    assert "scenario [box]: unknown setting(s) ['widht']" in line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("args", "flag"), [
    (["--scale", "0"], "--scale"), (["--scale", "-1"], "--scale"), (["--scale", "1000"], "--scale"),
    (["--agents", "0"], "--agents"), (["--noise", "2"], "--noise"), (["--fps", "0"], "--fps"),
    (["--recordings", "{tmp}/missing", "--failures", "{tmp}/f.png"], "--recordings"),
])
def test_render_flags_are_checked(args, flag, tmp_path, capsys):
    argv = ["render", "--policy", "scripted", "--trace", str(tmp_path / "t.png"),
            *(a.format(tmp=tmp_path) for a in args)]
    line = refused(capsys, argv)
    assert flag in line
    assert list(tmp_path.iterdir()) == []


def test_render_refuses_a_run_whose_name_disagrees_with_its_networks(tiny_sweep, tmp_path, capsys):
    shutil.copytree(tiny_sweep / "n3_s0", tmp_path / "n4_s0")
    line = refused(capsys, ["render", str(tmp_path / "n4_s0"), "--trace", str(tmp_path / "t.png")])
    assert "run_dir" in line and "holds 3 agents' networks" in line
    assert not (tmp_path / "t.png").exists()


# -- one writer per run directory -------------------------------------------------------------

def test_a_second_writer_of_a_run_is_refused(sweep_copy, capsys):
    before = snapshot(sweep_copy)
    with run_dir_lock(sweep_copy / "n2_s0"):  # another train or resume writes there
        line = refused(capsys, ["train", "--agents", "2", "--seeds", "0,1", "--episodes", "8",
                                "--buffer-size", "300", "--checkpoint-every", "4", "--out",
                                str(sweep_copy), "--resume", "--no-progress"])
    assert "n2_s0" in line and "in use" in line
    assert snapshot(sweep_copy) == before


def test_a_sweep_job_whose_run_is_in_use_fails_in_one_line_and_the_others_go_on(tmp_path):
    from agents.dqn import DQNConfig
    from training.config import TrainConfig
    from training.sweep import sweep

    config = TrainConfig(episodes=2, checkpoint_every=2, dqn=DQNConfig(buffer_size=200))
    logs = []
    with run_dir_lock(tmp_path / "n2_s0"):
        (outcome,) = sweep(config, [2, 3], [0], tmp_path, workers=1, log=logs.append)
    in_use = (f"out: run directory {tmp_path / 'n2_s0'} is in use by another boxpush "
              "train or resume; wait for it to finish, or choose another --out")
    assert outcome.failed == {(2, 0): in_use}  # the job's other run trained
    assert (tmp_path / "n3_s0" / "networks.pt").exists()
    assert list((tmp_path / "n2_s0").iterdir()) == []
    assert [line for line in logs if "FAILED" in line] == [
        f"sweep: n2 s0: FAILED: {in_use} [{outcome.wall_s:.0f} s]"]


def test_the_lock_dies_with_its_process(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from training.run_lock import run_dir_lock\n"
         f"with run_dir_lock({str(tmp_path / 'run')!r}):\n print('held', flush=True); time.sleep(60)"],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline() == "held\n"
    with pytest.raises(ValueError, match="in use"), run_dir_lock(tmp_path / "run"):
        pass
    holder.kill()  # SIGKILL: no cleanup code runs
    holder.wait()
    with run_dir_lock(tmp_path / "run"):
        pass
    assert list((tmp_path / "run").iterdir()) == []  # the lock adds no file to the run


# -- resume checks every file it reads --------------------------------------------------------

@pytest.mark.parametrize(("text", "expected"), [
    ("{not json", "not valid JSON"),
    ("[]", "expected a JSON object"),
    ('{"version": 1, "seed": 0, "n_agents": 2}', "field 'config' is missing"),
    ('{"version": 1, "seed": 5, "n_agents": 2, "config": {}}', "field 'seed' is 5, expected 0"),
])
@pytest.mark.parametrize("with_checkpoint", [True, False], ids=["checkpoint", "no-checkpoint"])
def test_resume_validates_config_json(text, expected, with_checkpoint, sweep_copy, capsys):
    run = sweep_copy / "n2_s0"
    if not with_checkpoint:  # killed before its first checkpoint
        for name in ("networks.pt", "checkpoint.pt", "metrics.csv"):
            (run / name).unlink()
    (run / "config.json").write_text(text)
    before = snapshot(sweep_copy)
    line = refused(capsys, ["train", "--agents", "2", "--seed", "0", "--episodes", "8",
                            "--buffer-size", "300", "--checkpoint-every", "4", "--out", str(sweep_copy),
                            "--resume", "--no-progress"])
    assert f"{run / 'config.json'}: " in line and expected in line
    assert snapshot(sweep_copy) == before


def test_stale_temp_files_are_ignored_by_readers_and_removed_on_resume(tmp_path, capsys):
    out = tmp_path / "runs"
    assert main(["train", *TINY_TRAIN, "--record-every", "2", "--out", str(out)]) == 0
    run = out / "n2_s0"
    # What a SIGKILL during atomic writes leaves: hidden temp files, empty or cut.
    (run / ".checkpoint.k1ll3d_0.pt").write_bytes(b"")
    (run / "recordings" / ".episode_00002.a8c_xz91.npz").write_bytes(b"")
    results = {k: v for k, v in snapshot(run).items() if "/." not in k and not k.startswith(".")}
    capsys.readouterr()
    assert main(["render", "--recordings", str(run / "recordings"),
                 "--failures", str(tmp_path / "f.png")]) == 0
    assert "failures of 2 episodes" in capsys.readouterr().out  # episodes 0 and 2, not the temp file
    assert main(["train", *TINY_TRAIN, "--record-every", "2", "--out", str(out), "--resume"]) == 0
    assert snapshot(run) == results  # temp files gone, every result byte for byte


# -- divergence ---------------------------------------------------------------------------------

def test_divergence_stops_with_a_checkpoint_from_before_it(tmp_path, capsys):
    out = tmp_path / "runs"
    line = refused(capsys, ["train", "--agents", "2", "--episodes", "6", "--checkpoint-every", "2",
                            "--learning-starts", "400", "--learning-rate", "1e10", "--no-progress",
                            "--out", str(out)])
    run = out / "n2_s0"
    assert str(run) in line and "diverged in episode" in line and "--learning-rate" in line
    diverged = int(line.split("diverged in episode ")[1].split()[0])
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert 0 < state["episode"] <= diverged  # the last checkpoint predates the divergence
    assert torch.isfinite(state["net"]["params"]).all()
    assert len((run / "metrics.csv").read_text().splitlines()) == 1 + state["episode"]
    assert not (run / "networks.pt").exists()


# -- Ctrl-C and sweep workers -----------------------------------------------------------------

def test_ctrl_c_is_one_line_with_the_resume_command(tmp_path):
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "training.cli", "train", "--agents", "2", "--episodes", "2000",
           "--checkpoint-every", "2", "--buffer-size", "200", "--no-progress", "--out", str(out)]
    # A shell that starts pytest in the background (nohup ... &) hands SIGINT down ignored, and
    # Python then installs no KeyboardInterrupt handler: give the child the default disposition.
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # Generous: on a loaded machine the child's imports alone took over a minute.
    deadline = time.monotonic() + 300
    while not (out / "n2_s0" / "checkpoint.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130
    assert err.strip().splitlines() == [
        f"boxpush train: interrupted; resume with: boxpush train --agents 2 --episodes 2000 "
        f"--checkpoint-every 2 --buffer-size 200 --no-progress --out {out} --resume"]
    assert torch.load(out / "n2_s0" / "checkpoint.pt", weights_only=True)["episode"] >= 2


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sweep_workers_die_with_their_parent(tmp_path):
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "training.cli", "sweep", "--agents", "2", "--seeds", "0",
           "--episodes", "2000", "--checkpoint-every", "2", "--buffer-size", "200", "--out", str(out),
           "--workers", "1"]
    parent = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not (out / "n2_s0" / "checkpoint.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = _children(parent.pid)
    assert workers, "the sweep started no worker"
    parent.kill()  # only the parent: its workers are orphaned
    parent.wait()
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "an orphaned worker trains on"
    with run_dir_lock(out / "n2_s0"):  # its lock went with it
        pass
    frozen = snapshot(out / "n2_s0")
    time.sleep(1.0)
    assert snapshot(out / "n2_s0") == frozen  # nobody writes there any more


# -- the environment's inputs -------------------------------------------------------------------

@pytest.mark.parametrize("envs", [[0, 0], [0.5], [True, False], [], [[0, 1]], [3]])
def test_keep_rejects_repeats_non_integers_and_out_of_range(envs):
    env = BatchedBoxPushing(3, 2, physics="pymunk")
    env.reset()
    with pytest.raises(ValueError, match="envs: expected"):
        env.keep(np.array(envs) if envs else envs)
    assert env.n_envs == 3 and len(env.backend._scenes) == 3  # unchanged


def test_keep_still_reorders_distinct_envs():
    env = BatchedBoxPushing(3, 2)
    env.reset(np.array([[120.0, 240.0, 0.0], [130.0, 240.0, 0.0], [140.0, 240.0, 0.0]]))
    env.keep(np.array([2, 0]))
    np.testing.assert_array_equal(env.poses[:, 0], [140.0, 120.0])


@pytest.mark.parametrize(("options", "match"), [
    ([1], "options: expected a dict"),
    ({"box_pose": ("a", "b", "c")}, "box_pose: expected numbers"),
    ({"box_pose": (200.0, 240.0, float("inf"))}, "box_pose: expected finite"),
])
def test_reset_options_are_checked(options, match):
    env = BoxPushingEnv(n_agents=2)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


@pytest.mark.parametrize(("scenario", "match"), [
    ("x", "scenario: 'x' is neither a file nor one of"),
    (5, "scenario: expected a name, a .toml path or a table, got 5"),
])
def test_scenario_argument_must_be_a_scenario(scenario, match):
    with pytest.raises(ValueError, match=match):
        BatchedBoxPushing(1, 2, scenario=scenario)


@pytest.mark.parametrize(("changes", "field"), [
    ({"pushes": {"distance": 1e9}}, "pushes.distance"),
    ({"pymunk": {"max_move": 1e-6}}, "pymunk.max_move"),
    ({"pymunk": {"dt": 1e-9}}, "pymunk.dt"),
    ({"pymunk": {"dt": 0.001, "substeps": 5}}, "pymunk.dt"),  # a 5 ms step
    ({"episode": {"max_steps": 10**9}}, "episode.max_steps"),
    ({"arena": {"width": 1e5}}, "arena.width"),
    ({"contact": {"resolution": 0.001}}, "contact.resolution"),
    # 1141 substeps per push
    ({"pushes": {"distance": 100.0}, "pymunk": {"max_move": 0.1}}, "pymunk.max_move"),
    # Each within its range, but one push moves a corner 3938 px: 393,800 samples of 0.01 px.
    ({"box": {"length": 5000.0}, "arena": {"height": 6000.0}, "start": {"y": 3000.0},
      "obstacle": [{"x": 300.0, "y": 3000.0, "radius": 15.0}], "goal": {"y": 3000.0},
      "pushes": {"rotation": 90.0}, "contact": {"resolution": 0.01}}, "contact.resolution"),
])
def test_absurd_scenarios_are_refused(changes, field):
    with pytest.raises(ValueError, match=f"scenario {field}"):
        load_scenario("paper").overlay(changes)


PUSH_PATH = 100.0 + np.radians(10.0) * np.hypot(30, 75)  # [px] a corner's motion per 100 px push


@pytest.mark.parametrize(("physics", "changes"), [
    ("kinematic", {"contact": {"resolution": PUSH_PATH / 9_999}}),  # 10000 samples per push
    ("pymunk", {"pymunk": {"max_move": PUSH_PATH / 999}}),  # 1000 substeps per push
])
def test_the_costliest_accepted_push_steps_in_bounded_time(physics, changes):
    # At MAX_WORK_PER_PUSH with the largest team all pushing one corner through the obstacle.
    scenario = load_scenario("paper").overlay({"pushes": {"distance": 100.0}, **changes})
    env = BatchedBoxPushing(1, 64, scenario=scenario, physics=physics)
    env.reset(np.array([250.0, 240.0, 0.0]))
    started = time.perf_counter()
    env.step(np.full((1, 64), 1))
    assert time.perf_counter() - started < 10.0  # 0.5-0.7 s alone on the development machine


def test_pymunk_substeps_stay_within_the_bound_per_push():
    scenario = load_scenario("paper").overlay({"pushes": {"distance": 100.0},
                                              "pymunk": {"max_move": PUSH_PATH / 999}})
    env = BatchedBoxPushing(1, 2, scenario=scenario, physics="pymunk")
    env.reset(np.array([250.0, 240.0, 0.0]))
    trace = [[]]
    env.backend.step(np.array([[0, 2, 0, 0, 0, 0]]), trace)  # two pushes near the obstacle
    # Graded substeps: about path / max_move per push, never the unbounded count of a tiny max_move.
    assert 2 * 999 <= len(trace[0]) <= 1.2 * 2 * 1000
