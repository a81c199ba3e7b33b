"""The transfer evaluator against teams assembled and run one by one."""

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.policy import GreedyTeam, load_networks
from agents.rollout import run_episodes
from sim import BatchedBoxPushing, load_scenario
from sim.kernel import box_vertices
from training.cli import main
from training.rundir import runs_scenario
from training.studies.transfer import evaluate_cell, play_transfer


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


# --- the world the runs are played in --------------------------------------------------------


def test_a_team_that_touches_and_then_crosses_the_line_has_not_succeeded():
    """Contact that continues: n4_s1's team touches the obstacle (step 15), goes on and crosses
    the goal line (step 46); success needs no contact earlier in the episode, so it scores 0 in
    both worlds."""
    run = PRETRAINED / "n4_s1"
    env = BatchedBoxPushing(1, 4, scenario="contact_continue", autoreset=False)
    team = GreedyTeam(load_networks(run), np.arange(4))
    obs, touched, crossed = env.reset(), [], []
    for _ in range(60):
        out = env.step(team(obs, env.poses))
        obs = out.obs
        touched.append(out.contact[0])
        crossed.append(box_vertices(env.scenario, out.poses[0])[:, 0].max() >= env.scenario.goal.success_x)
        assert not out.success[0] and not out.terminated[0]
    assert touched.index(True) < crossed.index(True)
    for world in ("paper", "contact_continue"):
        cell = evaluate_cell([run], 4, 0.0, "kinematic", 3, scenario=load_scenario(world))
        assert cell.per_run == (0.0,)


def test_runs_are_played_in_their_recorded_scenario_and_mixed_worlds_are_refused(tmp_path):
    # The pretrained runs' config.json predate scenarios ("on_contact": "terminate"): the paper's.
    assert runs_scenario(MIXED) == load_scenario("paper")
    other = tmp_path / "n3_s3"
    shutil.copytree(MIXED[1], other)
    config = other / "config.json"
    config.write_text(config.read_text().replace('"on_contact": "terminate"', '"on_contact": "continue"'))
    assert runs_scenario([other]) == load_scenario("contact_continue")
    with pytest.raises(ValueError, match=r"runs: .*n3_s3 was trained in scenario 'contact_continue', "
                                         r"but .*n3_s0 in 'paper' \(another world\)"):
        evaluate_cell([MIXED[0], other], 3, 0.0, "kinematic", 2)
    # Played in a world they were not trained in, on request: the same networks, another reading.
    assert evaluate_cell([MIXED[0], other], 3, 0.0, "kinematic", 2, scenario=load_scenario("paper")).per_run \
        == (1.0, 0.0)


def test_a_scenario_the_networks_cannot_observe_is_refused():
    with pytest.raises(ValueError, match=r"scenario: 'angle_sincos' observes 10 numbers \(angle sincos, "
                                         r"agent index False\), but the networks take 9 \(angle paper, "
                                         r"agent index False\)"):
        evaluate_cell(MIXED, 3, 0.0, "kinematic", 2, scenario=load_scenario("angle_sincos"))


def test_evaluate_command_takes_a_scenario(sweep_dir, tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["evaluate", str(sweep_dir), "--run-agents", "2", "--noise", "0", "--episodes", "2",
                 "--scenario", "obstacle_off_60", "--out", str(out)]) == 0
    assert (out / "transfer.csv").exists()
    capsys.readouterr()
    assert main(["evaluate", str(sweep_dir), "--run-agents", "2", "--noise", "0", "--episodes", "2",
                 "--scenario", "observe_velocity", "--out", str(tmp_path / "bad")]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not line.startswith("transfer:")]
    assert len(err) == 1 and "'observe_velocity' observes 12 numbers" in err[0]
    assert not (tmp_path / "bad" / "transfer.csv").exists()
