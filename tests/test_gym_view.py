import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim


def test_check_env_passes():
    env = gym.make(sim.ENV_ID, n_agents=4)
    check_env(env.unwrapped)
    assert env.action_space == gym.spaces.MultiDiscrete([6] * 4)


def test_team_view_matches_parallel_env():
    team = gym.make(sim.ENV_ID, n_agents=3).unwrapped
    par = sim.BoxPushingEnv(n_agents=3)
    team.reset(seed=0)
    par.reset(seed=0)
    obs, rew, term, trunc, info = team.step(np.array([1, 2, 3]))
    pobs, prew, _, _, pinfo = par.step({"agent_0": 1, "agent_1": 2, "agent_2": 3})
    np.testing.assert_array_equal(obs, pobs["agent_0"])
    assert rew == prew["agent_0"] and info["box_pose"] == pinfo["agent_0"]["box_pose"]


def test_wrong_action_shape():
    team = gym.make(sim.ENV_ID, n_agents=3).unwrapped
    team.reset()
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        team.step(np.array([1, 2]))
