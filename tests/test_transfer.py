"""The transfer evaluator against teams assembled and run one by one."""

import csv
from pathlib import Path

import numpy as np
import pytest

from agents.policy import GreedyTeam, load_networks
from agents.rollout import run_episodes
from sim import BatchedBoxPushing
from training.cli import main
from training.transfer import evaluate_cell, play_transfer


@pytest.fixture(scope="module")
def sweep_dir(tiny_sweep):
    return tiny_sweep


PRETRAINED = Path(__file__).resolve().parents[1] / "assets" / "pretrained" / "kinematic"
# Greedy at noise 0, seed 0's three networks reach the goal and seed 3's do not
# (docs/results/kinematic: 9 of its 10 seeds succeed); the env is deterministic.
MIXED = [PRETRAINED / "n3_s0", PRETRAINED / "n3_s3"]


@pytest.mark.parametrize(("run_agents", "noise"), [(3, 0.0), (4, 0.0), (3, 0.3), (2, 0.1)])
def test_batched_teams_match_teams_run_alone(run_agents, noise):
    """Each episode of the batched evaluation replayed alone, with its members and its noise draws."""
    nets = [load_networks(run) for run in MIXED]
    episodes = 6
    members, success = play_transfer(nets, run_agents, noise, "kinematic", episodes,
                                     np.random.default_rng(5))
    assert members.shape == (2 * episodes, run_agents)
    if noise == 0.0 and run_agents == 3:
        # Same team size: every member order is the same multiset of networks.
        assert success.tolist() == [True] * episodes + [False] * episodes
    if noise == 0.0:
        for episode in range(2 * episodes):
            team = GreedyTeam(nets[episode // episodes], members[episode])
            alone = run_episodes(BatchedBoxPushing(1, run_agents), team)
            assert alone.success[0] == success[episode], episode


def test_cell_statistics():
    cell = evaluate_cell(MIXED, 3, 0.0, "kinematic", 10)
    assert (cell.train_agents, cell.run_agents, cell.networks, cell.episodes) == (3, 3, 2, 10)
    assert cell.per_run == (1.0, 0.0) and cell.success == 0.5
    assert (cell.ci_low, cell.ci_high) == (0.0, 1.0)  # bootstrap over two networks: {0, 0.5, 1}
    noisy = evaluate_cell(MIXED, 3, 0.3, "kinematic", 40)
    assert noisy == evaluate_cell(MIXED, 3, 0.3, "kinematic", 40)  # seeded
    assert noisy != evaluate_cell(MIXED, 3, 0.3, "kinematic", 40, seed=1)
    # 30 % random actions cost seed 0 some successes and rarely rescue seed 3.
    assert 0.5 < noisy.per_run[0] < 1.0 and noisy.per_run[1] < 0.5


def test_evaluate_command_writes_the_tables(sweep_dir, tmp_path, capsys):
    out = tmp_path / "eval"
    code = main(["evaluate", str(sweep_dir), "--run-agents", "2,3", "--noise", "0,0.5",
                 "--episodes", "5", "--out", str(out)])
    assert code == 0
    with (out / "transfer.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == ["train_agents", "run_agents", "noise", "physics", "success", "ci_low",
                             "ci_high", "episodes", "networks"]
    assert len(rows) == 2 * 2 * 2
    assert {(r["train_agents"], r["run_agents"]) for r in rows} == {
        ("2", "2"), ("2", "3"), ("3", "2"), ("3", "3")}
    assert all(0.0 <= float(r["success"]) <= 1.0 for r in rows)
    md = (out / "transfer.md").read_text()
    assert "**noise 50%, kinematic**" in md and "| trained \\ running | 2 | 3 |" in md


@pytest.mark.parametrize(("args", "match"), [(["--noise", "0,1.5"], "noise"),
                                             (["--run-agents", "x"], "run-agents"),
                                             (["--episodes", "0"], "episodes")])
def test_evaluate_bad_input(sweep_dir, tmp_path, args, match, capsys):
    assert main(["evaluate", str(sweep_dir), "--out", str(tmp_path / "e"), *args]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "e" / "transfer.csv").exists()


def test_evaluate_needs_finished_runs(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path), "--out", str(tmp_path / "e")]) == 2
    assert "no finished runs" in capsys.readouterr().err
