"""The trainer: run-dir layout, determinism, seeds together = alone, exact resume, bad input."""

import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.net_shape import NetShape
from agents.policy import GreedyTeam, load_networks, load_policy
from agents.rollout import run_episodes
from sim.batched import BatchedBoxPushing
from training.cli import main as cli_main
from training.config import TrainConfig, parse_seeds
from training.rundir import run_dir
from training.stats import read_metrics
from training.trainer import metric_columns, train_grid, train_runs

ROOT = Path(__file__).resolve().parents[1]
# Small enough to be quick, long enough that learning starts, targets sync,
# replays wrap (buffer 300) and runs finish at different steps.
TINY = dict(agents=3, episodes=12, checkpoint_every=4)
TINY_DQN = dict(buffer_size=300, eps_decay_steps=2000)


def tiny_config(**overrides) -> TrainConfig:
    from agents.dqn import DQNConfig

    dqn = DQNConfig(**{**TINY_DQN, **overrides.pop("dqn", {})})
    return TrainConfig(**{**TINY, **overrides}, dqn=dqn)


def weights(path: Path) -> torch.Tensor:
    return torch.load(path / "networks.pt", weights_only=True)["params"]


def test_run_dir_layout_and_metrics(tmp_path):
    config = tiny_config()
    results = train_runs(config, [0], tmp_path, progress=False)
    d = run_dir(tmp_path, 3, 0)
    assert d == tmp_path / "n3_s0" and results[0].run_dir == d
    assert {p.name for p in d.iterdir()} == {"metrics.csv", "config.json", "networks.pt", "checkpoint.pt"}
    assert not (tmp_path / "learning_curve_n3.png").exists()  # the trainer draws nothing
    header = (d / "metrics.csv").read_text().splitlines()[0].split(",")
    assert header == metric_columns(3)
    m = read_metrics(d / "metrics.csv")
    assert m["episode"].tolist() == list(range(12))
    assert set(np.unique(m["success"])) <= {0, 1} and set(np.unique(m["contact"])) <= {0, 1}
    assert ((m["steps"] >= 1) & (m["steps"] <= 500)).all()
    assert (np.diff(m["epsilon"]) < 0).all()  # epsilon anneals with the run's steps
    # The distance of an agent is at most 3 per step after its first.
    for i in range(3):
        assert (m[f"distance_{i}"] <= 3 * (m["steps"] - 1)).all()
    # 12 episodes of an untrained team all fail; the metrics of a team that succeeds are
    # checked in tests/test_trainer_steps.py (test_metrics_rows_of_a_team_that_succeeds).
    # Every episode ends in exactly one way: success, contact or truncation at 500 steps.
    assert (m["success"] + m["contact"] + (m["steps"] == 500) == 1).all()
    params = weights(d)
    assert params.shape[0] == 3 and torch.isfinite(params).all()


def test_same_seed_same_bits_and_seeds_together_equal_alone(tmp_path):
    config = tiny_config()
    train_runs(config, [0, 1, 2], tmp_path / "together", progress=False)
    train_runs(config, [1], tmp_path / "alone", progress=False)
    train_runs(config, [1], tmp_path / "again", progress=False)
    a, b, c = (run_dir(tmp_path / x, 3, 1) for x in ("together", "alone", "again"))
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert (b / "metrics.csv").read_bytes() == (c / "metrics.csv").read_bytes()
    assert torch.equal(weights(a), weights(b)) and torch.equal(weights(b), weights(c))
    # Different seeds really differ.
    other = run_dir(tmp_path / "together", 3, 0)
    assert (other / "metrics.csv").read_bytes() != (a / "metrics.csv").read_bytes()


def test_a_grid_of_team_sizes_in_one_stack_equals_each_run_alone(tmp_path):
    # The sweep trains every team size of a job as one stack (padding the smaller teams'
    # agent columns); each run must keep the bits it has alone, metrics and networks.
    config = tiny_config(episodes=6)
    grid = [(4, 1), (2, 0), (3, 1)]
    train_grid(config, grid, tmp_path / "grid", progress=False)
    for n, seed in grid:
        train_runs(replace(config, agents=n), [seed], tmp_path / "alone", progress=False)
        a, b = run_dir(tmp_path / "grid", n, seed), run_dir(tmp_path / "alone", n, seed)
        assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes(), (n, seed)
        assert torch.equal(weights(a), weights(b)) and weights(a).shape[0] == n


class PickledElsewhere:
    """An object torch.load(weights_only=True) must not rebuild."""


def test_policy_loading_and_team_assembly(tmp_path):
    train_runs(tiny_config(), [0], tmp_path, progress=False)
    d = run_dir(tmp_path, 3, 0)
    nets = load_networks(d)
    assert nets.n_agents == 3 and nets.params.shape == (3, nets.shape.n_params)
    assert torch.equal(load_networks(d / "networks.pt").params, nets.params)  # the file itself, too
    # A file that unpickles arbitrary objects is refused by name, never executed into a policy.
    torch.save({"kind": "boxpush-networks", "payload": PickledElsewhere()}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match=r"^networks .*foreign\.pt: cannot be read \(UnpicklingError"):
        load_networks(tmp_path / "foreign.pt")
    for name, content in (("other.pt", {"kind": "another-tool"}), ("tensor.pt", torch.zeros(3))):
        torch.save(content, tmp_path / name)
        with pytest.raises(ValueError, match=rf"^networks .*{name}: not a boxpush networks file$"):
            load_networks(tmp_path / name)
    # Every size and the seed come from the file, none from the defaults.
    shape = NetShape(obs_size=11, hidden=8, n_actions=4)
    torch.save({"kind": "boxpush-networks", "obs_size": 11, "hidden": 8, "n_actions": 4, "n_agents": 2,
                "params": torch.zeros(2, shape.n_params), "angle_encoding": "paper", "seed": 7},
               tmp_path / "small.pt")
    small = load_networks(tmp_path / "small.pt")
    assert (small.shape, small.seed, small.params.shape) == (shape, 7, (2, shape.n_params))
    env = BatchedBoxPushing(8, 5)
    obs = env.reset()
    team = GreedyTeam(nets, [0, 1, 2, 2, 0])
    actions = team(obs, env.poses)
    assert actions.shape == (8, 5) and actions.dtype == np.int64
    np.testing.assert_array_equal(actions[:, 3], actions[:, 2])  # the same network, the same action
    policy = load_policy(d)
    stats = run_episodes(BatchedBoxPushing(4, 3), policy)
    assert stats.steps.shape == (4,)
    with pytest.raises(ValueError, match=r"^members: expected indices in 0\.\.2, got \[0, 3\]$"):
        GreedyTeam(nets, [0, 3])
    # Observations as float64 (a list, or numpy's default) act as their float32 values do.
    np.testing.assert_array_equal(team(obs.astype(np.float64).tolist()), actions)
    with pytest.raises(ValueError, match=r"^obs: expected \(B, 9\), got \(8, 5\)$"):
        team(obs[:, :5])
    with pytest.raises(ValueError, match="run_dir"):
        load_networks(tmp_path / "missing")


def test_existing_run_dir_is_never_overwritten(tmp_path):
    config = tiny_config(episodes=4)
    train_runs(config, [0], tmp_path, progress=False)
    before = (run_dir(tmp_path, 3, 0) / "metrics.csv").read_bytes()
    with pytest.raises(ValueError, match="--resume"):
        train_runs(config, [0], tmp_path, progress=False)
    assert (run_dir(tmp_path, 3, 0) / "metrics.csv").read_bytes() == before
    # Resuming a finished run changes nothing.
    train_runs(config, [0], tmp_path, progress=False, resume=True)
    assert (run_dir(tmp_path, 3, 0) / "metrics.csv").read_bytes() == before


def test_resume_refuses_other_config_team_size_and_corrupt_file(tmp_path):
    config = tiny_config(episodes=4)
    train_runs(config, [0], tmp_path, progress=False)
    d = run_dir(tmp_path, 3, 0)
    files = {p.name: p.read_bytes() for p in d.iterdir()}
    with pytest.raises(ValueError, match="learning_rate"):
        train_runs(tiny_config(episodes=4, dqn={"learning_rate": 0.01}), [0], tmp_path, progress=False,
                   resume=True)
    with pytest.raises(ValueError, match="no run of 4 agents"):
        train_runs(tiny_config(episodes=4, agents=4), [0], tmp_path, progress=False, resume=True)
    # A checkpoint of 3 agents placed where a 4-agent run is expected.
    (tmp_path / "n4_s0").mkdir()
    (tmp_path / "n4_s0" / "checkpoint.pt").write_bytes(files["checkpoint.pt"])
    with pytest.raises(ValueError, match="team size 3"):
        train_runs(tiny_config(episodes=4, agents=4), [0], tmp_path, progress=False, resume=True)
    (d / "checkpoint.pt").write_bytes(files["checkpoint.pt"][:500])
    with pytest.raises(ValueError, match="corrupt"):
        train_runs(config, [0], tmp_path, progress=False, resume=True)
    remaining = {p.name: p.read_bytes() for p in d.iterdir()}
    files["checkpoint.pt"] = files["checkpoint.pt"][:500]
    assert remaining == files  # nothing was overwritten


def test_cli_flags_and_errors(tmp_path, capsys):
    assert parse_seeds("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(ValueError, match="seeds"):
        parse_seeds("3-1")
    with pytest.raises(SystemExit):
        cli_main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # help lines wrap
    for flag in ("--learning-rate", "--gamma", "--buffer-size", "--batch-size", "--eps-decay-steps",
                 "--target-update-every", "--agents", "--episodes", "--physics", "--seeds", "--resume",
                 "--checkpoint-every", "--out"):
        assert flag in text
    assert "(default 0.99)" in text and "(default 2000)" in text and "(default 100000)" in text
    assert cli_main(["train", "--agents", "0", "--out", str(tmp_path)]) == 2
    assert "agents" in capsys.readouterr().err
    assert cli_main(["train", "--gamma", "2", "--out", str(tmp_path)]) == 2
    assert "dqn.gamma" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def _train_cmd(out: Path, *extra: str) -> list[str]:
    # 300 episodes: long enough (some 3 s with the compiled lockstep) for the kill to land mid-run.
    return [sys.executable, str(ROOT / "train.py"), "--agents", "3", "--episodes", "300", "--seeds", "0-1",
            "--checkpoint-every", "3", "--buffer-size", "300", "--eps-decay-steps", "3000",
            "--no-progress", "--out", str(out), *extra]


@pytest.mark.slow  # kills and resumes real processes (about 10 s): CI runs it with the slow checks
def test_sigkill_then_resume_equals_uninterrupted_run(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    full = tmp_path / "full"
    subprocess.run(_train_cmd(full), check=True, env=env, capture_output=True, timeout=300)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(_train_cmd(killed), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # Wait until a checkpoint exists, then kill at a pseudo-random moment after it.
    deadline = time.monotonic() + 120
    while not (killed / "n3_s0" / "checkpoint.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(np.random.default_rng(int(time.time())).uniform(0.0, 0.8))
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (killed / "n3_s1" / "networks.pt").exists() or not (killed / "n3_s0" / "networks.pt").exists()
    subprocess.run(_train_cmd(killed, "--resume"), check=True, env=env, capture_output=True, timeout=300)
    for seed in (0, 1):
        a, b = run_dir(full, 3, seed), run_dir(killed, 3, seed)
        assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
        assert torch.equal(weights(a), weights(b))


@pytest.mark.parametrize("scenario,episodes", [("paper", 6), ("contact_continue", 2)])
def test_replay_marks_only_contact_and_success_terminal(tmp_path, scenario, episodes):
    # When a contact continues, the random early episodes run into the 500-step truncation.
    config = tiny_config(episodes=episodes, scenario=scenario, dqn={"buffer_size": 2000})
    on_contact = config.scenario.contact.on_contact
    train_runs(config, [3], tmp_path, progress=False)
    d = run_dir(tmp_path, 3, 3)
    m = read_metrics(d / "metrics.csv")
    state = torch.load(d / "checkpoint.pt", weights_only=True)
    replay = state["replay"]
    total = int(m["steps"].sum())
    assert replay["size"] == total == state["steps"]
    terminal = replay["data"][:total, -1]
    ends = np.cumsum(m["steps"]).astype(int) - 1
    ended_by_termination = (m["success"] > 0) | ((m["contact"] > 0) & (on_contact == "terminate"))
    if on_contact == "continue":
        assert (m["steps"] == 500).any()  # the case under test really occurs
    expected = np.zeros(total)
    expected[ends[ended_by_termination]] = 1.0  # a truncated episode (500 steps) stays 0: it bootstraps
    np.testing.assert_array_equal(terminal.numpy(), expected)
    # Rewards stored per step sum to the episode returns.
    rewards = replay["data"][:total, -2].double().numpy()
    np.testing.assert_allclose(np.add.reduceat(rewards, np.r_[0, ends[:-1] + 1]), m["return"], rtol=1e-5)
