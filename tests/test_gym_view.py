import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim


@pytest.mark.parametrize("render_mode", [None, "rgb_array", "human"])
def test_check_env_passes(render_mode):
    env = gym.make(sim.ENV_ID, n_agents=4, render_mode=render_mode)
    check_env(env.unwrapped)  # with a render mode it renders too
    assert env.action_space == gym.spaces.MultiDiscrete([6] * 4)


def test_one_step_by_hand():
    # a2 + a3 + a4 from the start pose: 10 px along +x (no turn) and 5 px along +y -> (130, 245, 0).
    team = gym.make(sim.ENV_ID, n_agents=3).unwrapped
    obs, info = team.reset(seed=0)
    np.testing.assert_array_equal(obs, [0, 0, 0, 1, 1, 0, 0, 0, -1])
    assert "is_success" not in info
    obs, rew, term, trunc, info = team.step(np.array([1, 2, 3]))
    assert info["box_pose"] == (130.0, 245.0, 0.0)
    # eq. (6): D 380 -> hypot(370, 5); eq. (7): the goal direction turned by atan(5 / 370).
    r_dis = (380.0 - np.hypot(370.0, 5.0)) * 2.5
    alpha = np.degrees(np.arctan2(5.0, 370.0))
    r_rot = np.cos(np.radians(alpha)) - 0.98
    assert info["reward_dis"] == pytest.approx(r_dis) and info["reward_rot"] == pytest.approx(r_rot)
    assert rew == pytest.approx(0.6 * r_dis + 0.1 * r_rot)  # eq. (10)
    assert obs[8] == pytest.approx(alpha / 180.0 - 1.0, abs=1e-6)  # eq. (5)
    assert not term and not trunc and "is_success" not in info  # only on an episode's last step


def test_wrong_action_shape():
    team = gym.make(sim.ENV_ID, n_agents=3).unwrapped
    team.reset()
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        team.step(np.array([1, 2]))


def test_the_scenario_reaches_the_team_and_unknown_keywords_are_named():
    team = gym.make(sim.ENV_ID, n_agents=2, scenario="angle_sincos").unwrapped
    assert team.observation_space.shape == (10,)
    obs, _ = team.reset()
    np.testing.assert_allclose(obs[8:], [0.0, 1.0], atol=1e-7)  # sin, cos of alpha = 0
    # The old layout keywords are scenario fields now: a TypeError that names the keyword.
    with pytest.raises(TypeError, match="on_contact"):
        sim.BoxPushTeamEnv(on_contact="continue")


def test_is_success_on_the_last_step_only():
    team = gym.make(sim.ENV_ID, n_agents=4).unwrapped
    team.reset(options={"box_pose": (460.0, 240.0, 0.0)})
    _, rew, term, _, info = team.step(np.array([1, 2, 1, 2]))  # 20 px: a corner crosses x = 500
    assert term and info["is_success"] and info["success"]
    assert rew == pytest.approx(0.6 * 50 + 0.1 * 0.02 + 0.2 * 900)
