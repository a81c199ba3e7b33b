"""The team as one Gymnasium agent: `MultiDiscrete([6] * n)` actions, registered as boxpush/BoxPush-v0.

Useful for single-agent baselines on the same task: one policy picks every
agent's region. Observation, reward and episode end are those of BoxPushingEnv.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.batched import BatchedBoxPushing
from sim.env import observation_space_for
from sim.regions import N_ACTIONS
from sim.rewards import REWARD_TERMS

ENV_ID = "boxpush/BoxPush-v0"


class BoxPushTeamEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, n_agents: int = 4, physics: str = "kinematic",
                 on_contact: str = "terminate", angle_encoding: str = "paper",
                 **layout_overrides: object) -> None:
        self.core = BatchedBoxPushing(1, n_agents, physics=physics, on_contact=on_contact,
                                      angle_encoding=angle_encoding, autoreset=False,
                                      **layout_overrides)
        self.action_space = spaces.MultiDiscrete([N_ACTIONS] * self.core.n_agents)
        self.observation_space = observation_space_for(self.core.obs_size)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        pose = (options or {}).get("box_pose")
        obs = self.core.reset(pose)[0]
        return obs, {"box_pose": tuple(float(v) for v in self.core.poses[0])}

    def step(self, action):
        action = np.asarray(action)
        if action.shape != (self.core.n_agents,):
            raise ValueError(f"action: expected shape ({self.core.n_agents},), one region per "
                             f"agent, got {action.shape}")
        out = self.core.step(action[None])
        info = {"box_pose": tuple(float(v) for v in out.poses[0]),
                "contact": bool(out.contact[0]), "success": bool(out.success[0]),
                "reward_terms": dict(zip(REWARD_TERMS, out.reward_terms[0].tolist()))}
        return (out.obs[0], float(out.reward[0]), bool(out.terminated[0]),
                bool(out.truncated[0]), info)


def register_envs() -> None:
    """Register boxpush/BoxPush-v0 once."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="sim.gym_view:BoxPushTeamEnv")
