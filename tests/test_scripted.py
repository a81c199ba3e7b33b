import numpy as np
import pytest

from agents.scripted import ScriptedTeam, team_compositions
from sim import BatchedBoxPushing


def run_episode(n_agents, **kwargs):
    env = BatchedBoxPushing(1, n_agents, autoreset=False, **kwargs)
    policy = ScriptedTeam(env.layout, n_agents)
    env.reset()
    total, contact = 0.0, False
    for _ in range(env.layout.max_steps):
        out = env.step(policy(env.poses))
        total += out.reward[0]
        contact |= out.contact[0]
        if out.terminated[0] or out.truncated[0]:
            return out, total, contact
    raise AssertionError("unreachable: the env truncates at max_steps")


def test_four_agents_solve_the_default_layout():
    out, total, contact = run_episode(4)
    assert out.success[0] and not contact
    assert out.steps[0] <= 100
    assert 650 <= total <= 750  # ~700 in Fig. 10 [paper]


@pytest.mark.parametrize("n_agents", [2, 3, 5, 6])
def test_other_team_sizes_also_solve_it(n_agents):
    out, _, contact = run_episode(n_agents)
    assert out.success[0] and not contact


def test_mirrored_layout_passes_below():
    out, _, contact = run_episode(4, obstacle_y=300.0)  # more room below the obstacle
    assert out.success[0] and not contact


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
    policy = ScriptedTeam(env.layout, 4)
    actions = policy(np.array([[400.0, 240.0, 0.0], [400.0, 240.0, 20.0], [400.0, 240.0, 340.0]]))
    assert np.isin(actions, [1, 2]).all()  # a2 or a3 only
    net_turn = 10.0 * ((actions == 2).sum(axis=1) - (actions == 1).sum(axis=1))  # [deg], counter-clockwise
    np.testing.assert_array_equal(net_turn, [0.0, -20.0, 20.0])
