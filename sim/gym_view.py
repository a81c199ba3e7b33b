"""The team as one Gymnasium agent: `MultiDiscrete([6] * n)` actions, registered as boxpush/BoxPush-v0.

Useful for single-agent baselines on the same task (Stable-Baselines3,
Gymnasium's wrappers): one policy picks every agent's region. Observation,
reward, episode end and frames are those of BoxPushingEnv, which the view
drives; its keyword arguments are BoxPushingEnv's (team size, physics,
scenario, render mode) and an unknown one is
a TypeError naming it, so clients that probe keywords (SB3's
`make_vec_env` passes `render_mode` and falls back on a TypeError) learn it.

## Info
`box_pose`, `contact`, `success`, the unweighted reward terms `reward_dis`,
`reward_rot`, `reward_col`, `reward_goal`, and on the step that ends an
episode `is_success` (SB3's `rollout/success_rate` reads it).
"""

from __future__ import annotations

import inspect

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sim.env import INFO_REWARD_KEYS, BoxPushingEnv
from sim.regions import N_ACTIONS

ENV_ID = "boxpush/BoxPush-v0"

# BoxPushingEnv's own parameters: every keyword the view takes.
_ENV_PARAMETERS = set(inspect.signature(BoxPushingEnv).parameters)


class BoxPushTeamEnv(gym.Env):
    metadata = {"render_modes": BoxPushingEnv.metadata["render_modes"],
                "render_fps": BoxPushingEnv.metadata["render_fps"]}

    def __init__(self, render_mode: str | None = None, **env_kwargs: object) -> None:
        unknown = sorted(set(env_kwargs) - _ENV_PARAMETERS)
        if unknown:
            raise TypeError(f"BoxPushTeamEnv: unknown keyword argument(s) {unknown}; expected "
                            f"render_mode or one of {sorted(_ENV_PARAMETERS - {'render_mode'})}")
        self.team = BoxPushingEnv(render_mode=render_mode, **env_kwargs)
        self.render_mode = render_mode
        self.n_agents = len(self.team.possible_agents)
        self.action_space = spaces.MultiDiscrete([N_ACTIONS] * self.n_agents)
        self.observation_space = self.team.observation_space(self.team.possible_agents[0])

    def _view_info(self, agent_info: dict) -> dict:
        # The team's info minus `region`: the view's action already says every agent's region.
        return {key: agent_info[key] for key in ("box_pose", "contact", "success", *INFO_REWARD_KEYS)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        observations, infos = self.team.reset(seed=seed, options=options)
        first = self.team.possible_agents[0]
        return observations[first], self._view_info(infos[first])

    def step(self, action):
        action = np.asarray(action)
        if action.shape != (self.n_agents,):
            raise ValueError(f"action: expected shape ({self.n_agents},), one region per "
                             f"agent, got {action.shape}")
        observations, rewards, terminations, truncations, infos = self.team.step(
            dict(zip(self.team.possible_agents, action)))
        first = self.team.possible_agents[0]
        terminated, truncated = terminations[first], truncations[first]
        info = self._view_info(infos[first])
        if terminated or truncated:
            info["is_success"] = info["success"]
        return observations[first], rewards[first], terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The team env's frame: (H, W, 3) uint8 in "rgb_array" mode, a window in "human"."""
        return self.team.render()

    def close(self) -> None:
        self.team.close()


def register_envs() -> None:
    """Register boxpush/BoxPush-v0 once."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="sim.gym_view:BoxPushTeamEnv")
