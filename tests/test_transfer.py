"""The transfer evaluator against teams assembled and run one by one."""

import csv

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


@pytest.mark.parametrize("run_agents", [2, 3, 4])
def test_batched_teams_match_teams_run_alone(sweep_dir, run_agents):
    nets = [load_networks(sweep_dir / f"n3_s{s}") for s in (0, 1)]
    members, success = play_transfer(nets, run_agents, 0.0, "kinematic", 6,
                                     np.random.default_rng(5))
    assert members.shape == (12, run_agents)
    for episode in range(12):
        net = nets[episode // 6]
        team = GreedyTeam(net, members[episode])
        alone = run_episodes(BatchedBoxPushing(1, run_agents), team)
        assert alone.success[0] == success[episode]


def test_cell_statistics(sweep_dir):
    runs = [sweep_dir / "n2_s0", sweep_dir / "n2_s1"]
    cell = evaluate_cell(runs, 3, 0.3, "kinematic", 20)
    assert (cell.train_agents, cell.run_agents, cell.networks, cell.episodes) == (2, 3, 2, 20)
    assert cell.success == pytest.approx(np.mean(cell.per_run))
    assert cell.ci_low <= cell.success <= cell.ci_high
    assert evaluate_cell(runs, 3, 0.3, "kinematic", 20) == cell  # seeded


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
