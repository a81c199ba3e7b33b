"""Eq. (10) on hand-computed steps."""

import numpy as np
import pytest

from sim import BoxPushingEnv
from sim.layout import Layout
from sim.rewards import goal_polar, reward_terms, total_reward

FORWARD_4 = {"agent_0": 1, "agent_1": 2, "agent_2": 1, "agent_3": 2}  # a2 a3 a2 a3: +20 px


def step_from(pose, actions=FORWARD_4):
    env = BoxPushingEnv(n_agents=len(actions))
    env.reset(options={"box_pose": pose})
    return env.step(actions)


def test_step_toward_the_goal():
    # (120, 240) -> (140, 240): D 380 -> 360, R_dis = 20 * 2.5 = 50; R_rot = cos 0 - 0.98.
    _, rewards, term, trunc, infos = step_from((120.0, 240.0, 0.0))
    assert rewards["agent_0"] == pytest.approx(0.6 * 50 + 0.1 * 0.02)
    expected = {"reward_dis": 50.0, "reward_rot": 0.02, "reward_col": 0.0, "reward_goal": 0.0}
    assert {key: infos["agent_0"][key] for key in expected} == pytest.approx(expected)
    assert not term["agent_0"] and not trunc["agent_0"]


def test_contact_step():
    # Front face 280 -> 300 runs into the obstacle (285..315): R_col = -900, terminated.
    _, rewards, term, _, infos = step_from((250.0, 240.0, 0.0))
    assert rewards["agent_3"] == pytest.approx(0.6 * 50 + 0.1 * 0.02 + 0.1 * -900)
    assert infos["agent_3"]["contact"] and not infos["agent_3"]["success"]
    assert all(term.values())


def test_success_step():
    # Front face 490 -> 510 crosses the goal line x = 500: R_goal = 900, terminated.
    _, rewards, term, _, infos = step_from((460.0, 240.0, 0.0))
    assert rewards["agent_1"] == pytest.approx(0.6 * 50 + 0.1 * 0.02 + 0.2 * 900)
    assert infos["agent_1"]["success"] and not infos["agent_1"]["contact"]
    assert all(term.values())


def test_rotation_step():
    # a2 a2: 10 px along +x and 20 deg clockwise; alpha 0 -> 340 deg.
    _, rewards, _, _, infos = step_from((120.0, 240.0, 0.0), {"agent_0": 1, "agent_1": 1})
    r_rot = np.cos(np.deg2rad(20.0)) - 0.98
    assert infos["agent_0"]["reward_rot"] == pytest.approx(r_rot)
    assert rewards["agent_0"] == pytest.approx(0.6 * 10 * 2.5 + 0.1 * r_rot)


def test_total_is_the_weighted_sum():
    lay = Layout()
    before = goal_polar(lay, np.array([[120.0, 240.0, 0.0]]))
    after = goal_polar(lay, np.array([[130.0, 250.0, 10.0]]))
    terms = reward_terms(lay, before, after, np.array([True]), np.array([False]))
    w = np.array([0.6, 0.1, 0.1, 0.2])
    assert total_reward(lay, terms)[0] == pytest.approx(terms[0] @ w)
    assert terms[0, 2] == -900.0 and terms[0, 3] == 0.0
