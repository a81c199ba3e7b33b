import numpy as np
import pytest

from agents.scripted import ScriptedTeam, team_compositions
from sim import BatchedBoxPushing
from training.cli import main


def run_episode(n_agents, poses=None, **kwargs):
    env = BatchedBoxPushing(1, n_agents, autoreset=False, **kwargs)
    policy = ScriptedTeam(env.scenario, n_agents)
    env.reset()
    total, contact = 0.0, False
    for _ in range(env.scenario.episode.max_steps):
        out = env.step(policy(env.poses))
        total += out.reward[0]
        contact |= out.contact[0]
        if poses is not None:
            poses.append(out.poses[0])
        if out.terminated[0] or out.truncated[0]:
            return out, total, contact
    raise AssertionError("unreachable: the env truncates at max_steps")


def test_four_agents_solve_the_paper_scenario():
    out, total, contact = run_episode(4)
    assert out.success[0] and not contact
    assert out.steps[0] <= 100
    assert 650 <= total <= 750  # ~700 in Fig. 10 [paper]


@pytest.mark.parametrize("n_agents", [2, 3, 5, 6])
def test_other_team_sizes_also_solve_it(n_agents):
    out, _, contact = run_episode(n_agents)
    assert out.success[0] and not contact


def test_an_obstacle_off_the_line_is_passed_on_the_roomier_side():
    poses = []
    out, _, contact = run_episode(4, poses, scenario="obstacle_off_60")  # obstacle at y = 300
    assert out.success[0] and not contact
    poses = np.array(poses)
    level = poses[np.argmin(np.abs(poses[:, 0] - 300.0))]  # the box centre level with the obstacle
    assert level[1] < 300.0 - 75.0  # it passes below, where there is more room


@pytest.mark.parametrize("scenario", ["obstacle_off_40", "obstacle_off_80", "walls_not_sensed",
                                      "angle_sincos", "agent_bodies"])
def test_the_scripted_team_solves_the_shipped_overlays(scenario):
    out, _, contact = run_episode(4, scenario=scenario)
    assert out.success[0] and not contact


def test_scripted_command_plays_the_named_scenario(capsys):
    assert main(["scripted", "--episodes", "3", "--scenario", "obstacle_off_60"]) == 0
    line = capsys.readouterr().out
    assert "scenario obstacle_off_60" in line and "success 100.0%, contact 0.0%" in line


def test_compositions_cover_every_multiset():
    comps = team_compositions(4)
    assert len(comps) == 126  # C(4 + 5, 5)
    assert (comps.sum(axis=1) == 4).all()
    assert len({tuple(c) for c in comps}) == 126
    with pytest.raises(ValueError, match="n_agents"):
        team_compositions(0)


def test_past_the_obstacle_the_team_turns_the_box_back_to_the_goal_axis():
    """At (400, 240) with the box x axis turned by theta, the team pushes only from the back face
    (a2, a3: +x) and its net turn undoes theta: a2 turns 10 deg clockwise, a3 10 deg counter-clockwise."""
    env = BatchedBoxPushing(3, 4)
    policy = ScriptedTeam(env.scenario, 4)
    actions = policy(np.array([[400.0, 240.0, 0.0], [400.0, 240.0, 20.0], [400.0, 240.0, 340.0]]))
    assert np.isin(actions, [1, 2]).all()  # a2 or a3 only
    net_turn = 10.0 * ((actions == 2).sum(axis=1) - (actions == 1).sum(axis=1))  # [deg], counter-clockwise
    np.testing.assert_array_equal(net_turn, [0.0, -20.0, 20.0])
