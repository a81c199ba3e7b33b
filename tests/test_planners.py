"""The planners, the anchors of the scaling study (agents.planners, training.studies.anchors): the
search team's forward model is the env's own step, its field finds the way around obstacles,
and both teams' success at fixed seeds is pinned (a regression that fails if the forward model,
the field or the search breaks)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from agents.planners import DistanceField, SearchTeam, candidate_compositions, make_planner
from agents.rollout import run_episodes
from sim.batched import BatchedBoxPushing
from sim.kernel import obstacle_discs
from sim.scenario import load_scenario
from training.cli import main
from training.stats import wilson_interval
from training.studies.anchors import arena_layouts, check_planners, planner_cell
from training.studies.scaling import load_scaling


def successes(scenario: str, n_agents: int, planner: str, noise: float, episodes: int) -> int:
    env = BatchedBoxPushing(episodes, n_agents, scenario=scenario)
    stats = run_episodes(env, make_planner(planner, env, noise, 0), noise=noise, rng=np.random.default_rng(0))
    return int(stats.success.sum())


@pytest.mark.parametrize("scenario, n_agents, planner, noise, episodes, won", [
    ("authors_2019", 4, "search", 0.0, 10, 10),  # without noise the search never fails the funnel
    ("authors_2019", 4, "search", 0.1, 20, 18),
    ("paper", 12, "search", 0.1, 20, 20),
    ("authors_2019", 4, "field", 0.1, 20, 13),  # the greedy field team misses the funnel's bends
])
def test_the_planners_success_at_fixed_seeds(scenario, n_agents, planner, noise, episodes, won):
    assert successes(scenario, n_agents, planner, noise, episodes) == won


def test_the_candidates_are_every_composition_of_a_small_team_and_the_splits_of_a_large_one():
    small = candidate_compositions(4)
    assert len(small) == 126 and (small.sum(axis=1) == 4).all()  # C(4 + 5, 5)
    large = candidate_compositions(12)
    assert len(large) == 6 + 15 * 11 and (large.sum(axis=1) == 12).all()
    assert ((large > 0).sum(axis=1) <= 2).all() and len(np.unique(large, axis=0)) == len(large)


def test_the_field_goes_around_the_obstacle_and_is_zero_past_the_success_line():
    scenario = load_scenario("paper")
    field = DistanceField(scenario)
    dist = field.fields(obstacle_discs(scenario)[None])
    at = lambda x, y: float(field.lookup(dist, np.array([0]), np.array([x]), np.array([y]))[0])  # noqa: E731
    assert at(scenario.goal.success_x + 1, 240) == 0.0
    assert at(300, 240) == np.inf  # the obstacle's centre: the box cannot be there
    # From the start, straight at the goal would run through the obstacle: the way round is longer.
    start = at(scenario.start.x, scenario.start.y)
    assert start > scenario.goal.success_x - scenario.start.x + 20
    assert at(scenario.start.x + 50, scenario.start.y) < start  # nearer the goal, less to go


def test_the_search_plans_in_each_envs_own_layout():
    env = BatchedBoxPushing(4, 4, scenario="paper_varied")
    team = SearchTeam(env, noise=0.1, samples=2)
    env.reset(layout_seeds=0, episodes=np.arange(4))
    team.act(None, env.poses)
    fields = team._fields
    assert fields.shape[0] == 4 and not np.array_equal(fields[0], fields[1])  # two layouts, two fields
    with pytest.raises(ValueError, match="planner search: its forward model is the kinematic step"):
        SearchTeam(BatchedBoxPushing(2, 4, scenario="momentum_viscous"))


def test_wilson_intervals_are_the_known_ones():
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    with pytest.raises(ValueError, match="trials"):
        wilson_interval(0, 0)


def test_an_anchor_cell_and_the_layouts_of_an_arena():
    cell = planner_cell("field", load_scenario("paper"), 4, 0.1, 20, 0)
    assert cell["success"] == "1.0000" and float(cell["ci_low"]) == pytest.approx(0.8389, abs=1e-4)
    study = load_scaling("studies/scaling.toml")
    assert arena_layouts(study.arenas[0]) == ("paper", "paper_varied", "heldout_paper_obstacle_off_90",
                                              "heldout_paper_two_obstacles")


def test_an_unknown_planner_is_one_line(capsys):
    with pytest.raises(ValueError, match="--planners: expected some of field, search, got 'field,nope'"):
        check_planners("field,nope")
    assert main(["anchors", "studies/scaling.toml", "--out", "/tmp/unused", "--planners", "nope"]) == 2
    assert "--planners: expected some of field, search" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["scripted", "--planner", "nope"])
    assert stop.value.code == 2


def test_render_plays_the_search_team_like_a_trained_one(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    trace = tmp_path / "search.png"
    argv = ["render", "--policy", "search", "--agents", "3", "--noise", "0.1", "--trace", str(trace)]
    assert main(argv) == 0
    assert trace.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "episode: 3 agents" in capsys.readouterr().out
    run = "assets/pretrained/kinematic/n4_s0"  # a run and a planner at once: refused
    assert main(["render", "--policy", "search", run, "--trace", str(trace)]) == 2


def test_evaluate_plays_a_planner_like_a_sweep(tmp_path, capsys):
    """`boxpush evaluate --planner`: every run size and noise level, Wilson intervals, the same
    success as the anchors' cell of the same seed."""
    argv = ["evaluate", "--planner", "field", "--run-agents", "2,3", "--noise", "0,0.1", "--episodes", "12",
            "--scenario", "paper", "--out", str(tmp_path)]
    assert main(argv) == 0
    rows = list(csv.DictReader((tmp_path / "anchors.csv").read_text().splitlines()))
    cells = [(r["run_agents"], r["noise"]) for r in rows]
    assert cells == [("2", "0.0"), ("2", "0.1"), ("3", "0.0"), ("3", "0.1")]
    cell = planner_cell("field", load_scenario("paper"), 3, 0.1, 12, 0)
    assert rows[3]["success"] == cell["success"] and rows[3]["ci_low"] == cell["ci_low"]
    assert "planner field in paper" in capsys.readouterr().out
    assert main(["evaluate", "--run-agents", "2", "--out", str(tmp_path)]) == 2  # neither runs nor planner
    assert "sweep_dir: expected a sweep directory or --planner NAME" in capsys.readouterr().err
