"""BoxPushingEnv: the paper's box-pushing task as a PettingZoo ParallelEnv.

## Description
n agents push a 60 x 150 px box past a circular obstacle to a goal line
(Ji & Jin, IDETC 2019, Sec. 4). Every agent picks one of six push regions
each step; the box moves by the summed pushes.

## Action space
`Discrete(6)` per agent: 0..5 mean a1..a6 (sim.regions.PUSH_REGIONS).

## Observation space
`Box(9,)` float32, the same for every agent: s1..s8 sector bits of the
150 px box sensor and s9 = theta / 180 - 1 (eq. 5). A scenario whose
`sensor.angle_encoding` is "sincos" replaces s9 by (sin theta, cos theta):
`Box(10,)`; with `sensor.observe_velocity` three numbers in (-1, 1) follow:
the box's velocity (box frame) and spin, tanh-scaled (sim.kernel); then
with `sensor.observe_motion`, `observe_team_size` and `observe_pose` the
last step's motion (3), the team size (1), the box's pose and its nearest
obstacle (7; 10 with `sensor.pose_obstacles = 2`, the second nearest too), and
with `observe_agent_index` the agent's own index (1).

## Scenario
`scenario="paper"` (default, sim/scenarios/paper.toml: SPEC.md's reading), the
name of another file there (an overlay such as "momentum_viscous"), a path to
a .toml file, or a `sim.Scenario`. Under a momentum model the box's velocity
carries into the next step and ground friction slows it (docs/momentum.md);
the velocity is part of the state but hidden from the agents unless the
scenario observes it.

## Reward
Shared by all agents, eq. (10): 0.6 R_dis + 0.1 R_rot + 0.1 R_col + 0.2 R_goal.

## Episode end
Terminated on success (a corner reaches the goal line with no collision in
the episode) or on contact with the obstacle or a wall (unless the
scenario's `contact.on_contact` is "continue"); truncated after
`episode.max_steps` (500) steps.

## State space
`Box(3,)` float64: the box pose (x [px], y [px], theta [deg] in [0, 360)),
the whole state under momentum "none" (with momentum the box also carries
`box_velocity()`). x and y are unbounded: with `on_contact="continue"` the
kinematic box passes through walls.

## Info (per agent)
Flat numbers, so tensor-based clients (TorchRL) take every value:
`box_pose` (x, y, theta_deg), `contact`, `success`, the unweighted terms of
eqs. (6)-(9) `reward_dis`, `reward_rot`, `reward_col`, `reward_goal`, and
`region` (1..6, the region the agent pushed from; -1 before the first step).

## Speed
A step is the batched core's compiled step (sim.kernel.step_batch) on one
env, called on arrays the env keeps, so the env and the batch agree step for
step.

## Version history
v0: first release.
"""

from __future__ import annotations

import warnings

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sim.batched import REWARD_TERMS, BatchedBoxPushing, validate_team_size
from sim.kernel import N_OUT, agent_observation_size, observation_size, pose_size, with_agent_index
from sim.regions import N_ACTIONS
from sim.scenario import Scenario

# Info keys of the unweighted reward terms, in REWARD_TERMS' order (eqs. 6-9).
INFO_REWARD_KEYS = ("reward_dis", "reward_rot", "reward_col", "reward_goal")
# `region` before the first step: no agent has pushed yet.
NO_REGION = -1


def observation_space_of(scenario: Scenario) -> spaces.Box:
    """Sector bits in {0, 1}, the angle, velocity and motion terms in [-1, 1]; a team size or
    agent index (over 12) in [0, inf): a team above 12 reads above 1; the pose's centre in
    [0, 1] of the arena inside it, the heading and the obstacle's offset in [-1, 1] (unbounded:
    a box through a wall leaves the arena), its radius over the height in [0, inf)."""
    sensor = scenario.sensor
    low = [0.0] * 8 + [-1.0] * (agent_observation_size(scenario) - 8)
    high = [1.0] * len(low)
    team_at = observation_size(scenario) - pose_size(sensor) - 1
    if sensor.observe_team_size:
        low[team_at], high[team_at] = 0.0, np.inf
    if sensor.observe_pose:
        start = team_at + 1
        end, obstacles = start + pose_size(sensor), sensor.pose_obstacles
        low[start:end] = [-np.inf] * 2 + [-1.0] * 2 + [-np.inf, -np.inf, 0.0] * obstacles
        high[start:end] = [np.inf] * 2 + [1.0] * 2 + [np.inf] * 3 * obstacles
    if sensor.observe_agent_index:
        low[-1], high[-1] = 0.0, np.inf
    return spaces.Box(low=np.array(low, dtype=np.float32), high=np.array(high, dtype=np.float32),
                      dtype=np.float32)


def parse_action(agent: str, action: object) -> int:
    """One agent's action as an int in 0..5, or a ValueError naming the agent."""
    if isinstance(action, np.ndarray) and action.shape == ():
        action = action.item()
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)):
        raise ValueError(f"actions[{agent!r}]: expected an integer in 0..{N_ACTIONS - 1} "
                         f"(a1..a6), got {action!r}")
    if not 0 <= action < N_ACTIONS:
        raise ValueError(f"actions[{agent!r}]: expected an integer in 0..{N_ACTIONS - 1} "
                         f"(a1..a6), got {action}")
    return int(action)


class BoxPushingEnv(ParallelEnv):
    metadata = {"name": "boxpush_v0", "render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        n_agents: int = 4,
        physics: str = "kinematic",
        scenario: str | Scenario | dict | None = None,
        render_mode: str | None = None,
    ) -> None:
        n_agents = validate_team_size(n_agents)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        self._renderer = None  # sim.scene.SceneRenderer, made by the first render()
        self._rendered_layout: tuple[int, int] | None = None  # (seed, episode) the renderer draws
        self._regions: list[int] | None = None  # each agent's region (1..6) in the last step
        self._return = 0.0  # shared reward so far in the episode, for the status line
        self._window = None  # sim.window.Window, opened by the first render() in "human" mode
        self.core = BatchedBoxPushing(1, n_agents, physics=physics, scenario=scenario, autoreset=False)
        self.scenario = self.core.scenario
        # The arrays a step fills (BatchedBoxPushing.advance): one env's actions, observation and
        # the kernel's output row, kept so that a step allocates nothing but its return values.
        self._actions = np.zeros((1, n_agents), dtype=np.int64)
        self._obs = np.zeros((1, self.core.obs_size), dtype=np.float32)
        self._out = np.zeros((1, N_OUT))
        # The box pose and the steps taken in the episode, as Python values.
        self._pose = tuple(self.core.poses[0].tolist())
        self._steps = 0
        # The layouts of a scenario with a [variation]: episode e since reset(seed=s) plays the
        # layout of (s, e) (sim.layouts); without a seed ever given, s = 0.
        self._layout_seed, self._episode = 0, -1
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self._agent_set = frozenset(self.possible_agents)
        self.agents: list[str] = []
        # One space object per agent, the same on every call, as PettingZoo expects; held by
        # the instance (not a functools.cache on the method, which would keep every env alive).
        self._observation_spaces = {agent: observation_space_of(self.scenario)
                                    for agent in self.possible_agents}
        self._action_spaces = {agent: spaces.Discrete(N_ACTIONS) for agent in self.possible_agents}
        self.state_space = spaces.Box(low=np.array([-np.inf, -np.inf, 0.0]),
                                      high=np.array([np.inf, np.inf, 360.0]), dtype=np.float64)
        self._started = False
        self._closed = False

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._action_spaces[agent]

    def _per_agent(self, value: object) -> dict:
        return dict.fromkeys(self.possible_agents, value)

    def _info(self, box_pose: tuple[float, float, float], contact: bool, success: bool,
              terms: tuple[float, ...], regions: list[int]) -> dict:
        shared = {"box_pose": box_pose, "contact": contact, "success": success,
                  **dict(zip(INFO_REWARD_KEYS, terms))}
        return {agent: {**shared, "region": region}
                for agent, region in zip(self.possible_agents, regions)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        # The paper's task has no randomness of its own; a scenario with a [variation] draws each
        # episode's layout from the seed and the episodes since (sim.layouts).
        # A closed env may be reset and used again, as Gymnasium's envs can (Gymnasium's async
        # vector env closes the env it probes its spaces on, and workers may get copies of it).
        self._closed = False
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options: expected a dict such as {{'box_pose': (x, y, theta_deg)}} "
                             f"or None, got {options!r}")
        options = options or {}
        unknown = sorted(set(options) - {"box_pose"}, key=str)
        if unknown:
            # PettingZoo's API test passes made-up options and expects them ignored.
            warnings.warn(f"options: ignoring unknown key(s) {unknown}; the only option is "
                          "'box_pose'", stacklevel=2)
        pose = options.get("box_pose")
        if pose is not None and np.shape(pose) != (3,):
            raise ValueError(f"options['box_pose']: expected (x, y, theta_deg), got {pose!r}")
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed: expected an integer >= 0 or None, got {seed!r}")
            self._layout_seed, self._episode = int(seed), -1
        self._episode += 1
        # which checks that the pose is three finite numbers
        obs = self.core.reset(pose, layout_seeds=self._layout_seed, episodes=self._episode)[0]
        self._pose, self._steps = tuple(self.core.poses[0].tolist()), 0
        self.agents = list(self.possible_agents)
        self._started = True
        self._regions, self._return = None, 0.0
        infos = self._info(self._pose, False, False, (0.0,) * len(REWARD_TERMS),
                           [NO_REGION] * len(self.possible_agents))
        return self._observations(obs), infos

    def _observations(self, obs: np.ndarray) -> dict:
        """Each agent's observation: the team's, with sensor.observe_agent_index its own index."""
        if self.scenario.sensor.observe_agent_index:
            rows = with_agent_index(np.tile(obs, (len(self.possible_agents), 1)),
                                    np.arange(len(self.possible_agents)))
            return dict(zip(self.agents, rows))
        return {agent: obs.copy() for agent in self.agents}

    def step(self, actions: dict):
        if self._closed:
            raise RuntimeError("step() after close(): call reset() first")
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset() first")
        if not isinstance(actions, dict):
            raise ValueError(f"actions: expected a dict agent -> action, got {type(actions).__name__}")
        # All agents act and end together, so a running episode's agents are all of them.
        if actions.keys() != self._agent_set:
            unknown = sorted(set(actions) - set(self.agents), key=str)
            if unknown:
                raise ValueError(f"actions: unknown agent(s) {unknown}; expected {self.agents}")
            missing = [agent for agent in self.agents if agent not in actions]
            raise ValueError(f"actions: missing agent(s) {missing}; every agent acts each step")
        joint = []
        for agent in self.possible_agents:
            action = actions[agent]
            # A plain int in range is the common case; parse_action converts or names the rest.
            joint.append(action if type(action) is int and 0 <= action < N_ACTIONS
                         else parse_action(agent, action))
        self._actions[0] = joint
        self.core.advance(self._actions, self._obs, self._out)
        (x, y, theta, r_dis, r_rot, r_col, r_goal, reward, obstacle, wall, success, terminated,
         truncated, steps) = self._out[0].tolist()
        terminated, truncated = terminated != 0.0, truncated != 0.0
        pose = (x, y, theta)
        self._pose, self._steps = pose, int(steps)
        self._regions = [a + 1 for a in joint]
        self._return += reward
        infos = self._info(pose, obstacle != 0.0 or wall != 0.0, success != 0.0,
                           (r_dis, r_rot, r_col, r_goal), self._regions)
        observations = self._observations(self._obs[0])
        rewards = self._per_agent(reward)
        terminations = self._per_agent(terminated)
        truncations = self._per_agent(truncated)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The box pose (x, y, theta_deg): the whole state under momentum "none"; with momentum
        the velocity the box carries is `box_velocity()`."""
        return np.array(self._pose)

    def box_velocity(self) -> np.ndarray:
        """(vx, vy [px/s], spin [deg/s]) the box carries into the next step; zero under "none"."""
        return self.core.velocities[0].copy()

    def render(self) -> np.ndarray | None:
        """The scene at the current pose: an (H, W, 3) uint8 frame, or shown in a window.

        Reads the state and never writes it: the agents stand at the regions
        they pushed from in the last step (none after reset), and the status
        strip gives the step, the team size and the reward so far.
        """
        if self.render_mode is None:
            warnings.warn("render() with render_mode=None draws nothing; pass "
                          "render_mode='rgb_array' or 'human'", stacklevel=2)
            return None
        from sim.scene import SceneRenderer, status_text  # pygame only when rendering

        # The scenario, or with a [variation] this episode's drawn layout.
        layout = None if self.scenario.variation.fixed else (self._layout_seed, self._episode)
        if self._renderer is None or self._rendered_layout != layout:
            self._renderer = SceneRenderer(self.core.episode_scenario(0))
            self._rendered_layout = layout
        status = status_text(self._steps, len(self.possible_agents), self._return)
        regions = None if self._regions is None else np.array(self._regions)
        frame = self._renderer.frame(np.array(self._pose), regions, status)
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            from sim.window import Window

            self._window = Window("boxpush", fps=self.metadata["render_fps"])
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None
        self._renderer = None
        self._closed = True

    def __getstate__(self) -> dict:
        # The renderer holds pygame fonts and the window a display, neither picklable; a copy
        # (pickle, deepcopy, cloudpickle by SuperSuit or an async vector env) rebuilds them on
        # its first render(). Everything the simulation needs is plain arrays and pymunk state.
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_window"] = None
        return state
