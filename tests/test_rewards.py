"""Eq. (10) on hand-computed steps."""

import numpy as np
import pytest

from sim import BatchedBoxPushing, BoxPushingEnv
from sim.scenario import load_scenario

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
    # A contact step (a2 a3 into the obstacle) and a plain one, in a batch of two.
    env = BatchedBoxPushing(2, 4, autoreset=False)
    env.reset(np.array([[250.0, 240.0, 0.0], [120.0, 240.0, 0.0]]))
    out = env.step(np.array([[1, 2, 1, 2], [1, 1, 0, 5]]))
    w = np.array([0.6, 0.1, 0.1, 0.2])
    np.testing.assert_allclose(out.reward, out.reward_terms @ w, rtol=0, atol=1e-12)
    assert out.reward_terms[0, 2] == -900.0 and out.reward_terms[0, 3] == 0.0
    assert out.reward_terms[1, 2] == 0.0 and out.reward_terms[1, 3] == 0.0


def test_the_weights_and_terms_are_the_scenarios():
    # Every constant of eqs. (6)-(10) is a scenario field.
    scenario = load_scenario("paper").overlay({"reward": {
        "distance_coef": 1.0, "rotation_offset": 0.5, "collision": -10.0, "goal": 7.0,
        "weight_distance": 1.0, "weight_rotation": 2.0, "weight_collision": 3.0, "weight_goal": 4.0}})
    env = BatchedBoxPushing(2, 4, scenario=scenario, autoreset=False)
    env.reset(np.array([[250.0, 240.0, 0.0], [460.0, 240.0, 0.0]]))
    out = env.step(np.array([[1, 2, 1, 2]] * 2))  # 20 px ahead: into the obstacle / to the goal
    np.testing.assert_allclose(out.reward_terms, [[20.0, 0.5, -10.0, 0.0], [20.0, 0.5, 0.0, 7.0]], atol=1e-12)
    np.testing.assert_allclose(out.reward, [20.0 + 1.0 - 30.0, 20.0 + 1.0 + 28.0], atol=1e-12)


def test_success_needs_a_contact_free_episode():
    # contact_continue: a box that touched the obstacle earlier does not succeed at the goal
    # line (SPEC.md: "without a collision in that step or before").
    env = BoxPushingEnv(n_agents=4, scenario="contact_continue")
    env.reset(options={"box_pose": (250.0, 160.0, 0.0)})  # top end at 235: clips the obstacle
    _, _, _, _, infos = env.step(FORWARD_4)
    assert infos["agent_0"]["contact"]
    # a1: 20 px down, out of the obstacle (a contact still: the step starts inside it).
    _, _, _, _, infos = env.step({"agent_0": 0, "agent_1": 0, "agent_2": 0, "agent_3": 0})
    assert infos["agent_0"]["contact"] and infos["agent_0"]["box_pose"] == (270.0, 140.0, 0.0)
    for _ in range(20):
        _, rewards, term, trunc, infos = env.step(FORWARD_4)
        assert not infos["agent_0"]["contact"]  # top end at 215, under the obstacle (y >= 225)
        if infos["agent_0"]["box_pose"][0] + 30 >= 500:
            break
    assert infos["agent_0"]["box_pose"][0] + 30 >= 500  # past the goal line
    assert not infos["agent_0"]["success"] and infos["agent_0"]["reward_goal"] == 0.0
    assert not any(term.values())
    # The same path without the contact succeeds.
    env.reset(options={"box_pose": (250.0, 140.0, 0.0)})
    for _ in range(20):
        _, _, term, _, infos = env.step(FORWARD_4)
        if any(term.values()):
            break
    assert infos["agent_0"]["success"] and infos["agent_0"]["reward_goal"] == 900.0
