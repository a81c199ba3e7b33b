"""B independent box-pushing envs x n agents, stepped as arrays.

This is the one place that orders a step: validate actions, count agents
per region, advance the dynamics, then derive contact, success, reward and
observation from the poses (the adapter of sim.sensors and sim.rewards).
`BoxPushingEnv`, the Gymnasium view, the trainer and the evaluator all run
on it, so they agree step for step.
"""

from __future__ import annotations

import importlib.util
import os
from typing import NamedTuple

import numpy as np

from sim.dynamics import ON_CONTACT, ground_friction, make_dynamics, validate_momentum
from sim.geometry import reached_goal
from sim.layout import Layout
from sim.regions import N_ACTIONS, action_counts
from sim.rewards import goal_polar, reward_terms, total_reward
from sim.scalar_step import ScalarBoxPushing, supports
from sim.sensors import observation_size, observe


class BatchStep(NamedTuple):
    obs: np.ndarray  # (B, D) float32; the reset observation where an env auto-reset
    reward: np.ndarray  # (B,) shared reward, eq. (10)
    terminated: np.ndarray  # (B,) bool: success, or contact when on_contact="terminate"
    truncated: np.ndarray  # (B,) bool: max_steps reached without termination
    final_obs: np.ndarray  # (B, D) observation of the pose the step reached
    poses: np.ndarray  # (B, 3) pose the step reached
    contact: np.ndarray  # (B,) bool: obstacle or wall touched during the step
    obstacle_contact: np.ndarray  # (B,) bool
    wall_contact: np.ndarray  # (B,) bool
    success: np.ndarray  # (B,) bool
    reward_terms: np.ndarray  # (B, 4) unweighted R_dis, R_rot, R_col, R_goal
    steps: np.ndarray  # (B,) steps taken in the episode, this one included


# Batches of at most this many envs step row by row on Python floats (sim.scalar_step) where
# that covers the settings: the same bits, and cheaper up to here (10 envs, random actions:
# about 185 against 225 us a step; each row costs 12 us, so the two meet near 20).
ROWS_MAX_ENVS = 16

# Largest team [assumed]: ten times the paper's largest (6); a step's swept contact test and
# pymunk substeps grow with the summed pushes, so this bounds one step's time and memory.
MAX_TEAM_SIZE = 64


# observe_velocity appends the box's velocity: vx, vy in the box frame and the spin.
VELOCITY_SIZE = 3


def velocity_scale(layout: Layout, momentum: str) -> np.ndarray:
    """(3,) the velocity [px/s, px/s, deg/s] that four pushes (four corner pushes) give a box at rest
    under `momentum` [assumed]: the unit of the observed velocity; 1 under "none" (always at rest)."""
    if momentum == "none":
        return np.ones(3)
    gain = ground_friction(layout, momentum).gain  # [1/s], sim.dynamics
    # push_rotation 0: the box never turns, its spin stays 0; any positive unit keeps 0 / unit = 0.
    spin_unit = layout.push_rotation if layout.push_rotation > 0 else 1.0
    return 4.0 * gain * np.array([layout.push_distance, layout.push_distance, spin_unit])


def observed_velocity(poses: np.ndarray, velocities: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(B, 3) tanh of the box-frame velocity over `scale`, in (-1, 1): about linear up to the
    speed of four pushes, and bounded when Coulomb pushes keep accelerating the box."""
    rad = np.deg2rad(poses[:, 2])
    cos, sin = np.cos(rad), np.sin(rad)
    vx, vy = velocities[:, 0], velocities[:, 1]
    local = np.column_stack([cos * vx + sin * vy, -sin * vx + cos * vy, velocities[:, 2]])
    return np.tanh(local / scale)


def compiled_step_enabled() -> bool:
    """Whether the compiled step (sim.numba_step) may run: numba (an optional extra) is installed
    and the environment variable BOXPUSH_NUMBA is not 0 (0: the numpy step, the same bits, e.g.
    to time or check one against the other)."""
    switch = os.environ.get("BOXPUSH_NUMBA", "1")
    if switch not in ("0", "1"):
        raise ValueError(f"BOXPUSH_NUMBA: expected 0 (numpy step) or 1 (compiled where numba is "
                         f"installed), got {switch!r}")
    return switch == "1" and importlib.util.find_spec("numba") is not None


def validate_team_size(n_agents: object) -> int:
    """Team sizes are integers in 1..MAX_TEAM_SIZE."""
    if (isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer))
            or not 1 <= n_agents <= MAX_TEAM_SIZE):
        raise ValueError(f"n_agents: expected an integer in 1..{MAX_TEAM_SIZE}, got {n_agents!r}")
    return int(n_agents)


class BatchedBoxPushing:
    """B envs of up to n agents each; actions (B, n) ints 0..5 meaning a1..a6.

    By default all n agents of every env push. `team_sizes` (B,) gives env b
    only its first team_sizes[b] agents, and `set_active` any (B, n) mask:
    an inactive agent sits out (pushes nothing, its action is ignored). The
    trainer steps every team size of a grid as one env this way, and the
    team-pool reading lets a member sit out an episode.

    With `autoreset`, an env that terminates or truncates is put back at the
    layout's start pose within the same step: `obs` holds its new first
    observation and `final_obs` the one its episode ended on.
    """

    def __init__(
        self,
        n_envs: int,
        n_agents: int,
        physics: str = "kinematic",
        on_contact: str = "terminate",
        angle_encoding: str = "paper",
        autoreset: bool = True,
        momentum: str = "none",
        observe_velocity: bool = False,
        layout: Layout | None = None,
        team_sizes: object = None,
        **layout_overrides: object,
    ) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs: expected an integer >= 1, got {n_envs!r}")
        if on_contact not in ON_CONTACT:
            raise ValueError(f"on_contact: expected one of {ON_CONTACT}, got {on_contact!r}")
        if layout is not None and not isinstance(layout, Layout):
            raise ValueError(f"layout: expected a sim.Layout, got {layout!r}")
        self.n_envs = int(n_envs)
        self.n_agents = validate_team_size(n_agents)
        self.layout = (layout or Layout()).replace(**layout_overrides)
        self.physics = physics
        self.on_contact = on_contact
        self.angle_encoding = angle_encoding
        if not isinstance(observe_velocity, bool):
            raise ValueError(f"observe_velocity: expected True or False, got {observe_velocity!r}")
        self.momentum = validate_momentum(momentum)
        self.observe_velocity = observe_velocity
        self.obs_size = observation_size(angle_encoding) + (VELOCITY_SIZE if observe_velocity else 0)
        self.autoreset = autoreset
        self.dynamics = make_dynamics(physics, self.layout, self.n_envs, momentum)
        # The compiled step (sim.numba_step, the same bits) where numba is installed and it covers
        # the settings, its constants made at the first step (so an env that never steps, such as
        # BoxPushingEnv's core on its scalar path, never imports numba); else the row-by-row step
        # of a small batch (ROWS_MAX_ENVS), one scalar stepper per env (each keeps its last pose's
        # goal distance and angle); else None, None: the vectorised step.
        supported = supports(physics, momentum, self.layout, observe_velocity)
        self._compiled = supported and compiled_step_enabled()
        self._kernel = None  # sim.numba_step.StepConstants, once made
        self._rows = ([ScalarBoxPushing(self.layout, on_contact, angle_encoding) for _ in range(self.n_envs)]
                      if not self._compiled and supported and self.n_envs <= ROWS_MAX_ENVS else None)
        self._row_poses: list[tuple[float, float, float]] | None = None  # the rows' poses as tuples
        self._velocity_scale = velocity_scale(self.layout, momentum)
        self._start = np.asarray(self.layout.start_pose, dtype=np.float64)
        self._start_obs = self._observe(self._start[None], np.zeros((1, 3)))[0]
        self._start_goal = goal_polar(self.layout, self._start)
        # The vectorised step's goal_polar of the current poses: the next step's "before" (eq. 6-7).
        self._goal: tuple[np.ndarray, np.ndarray] | None = None
        self.steps = np.zeros(self.n_envs, dtype=np.int64)
        self.done = np.zeros(self.n_envs, dtype=bool)
        self.active: np.ndarray | None = None  # (B, n) bool; None: every agent pushes
        self._all_active = np.ones((self.n_envs, self.n_agents), dtype=bool)  # the compiled step's None
        if team_sizes is not None:
            self.set_active(self.team_mask(team_sizes))
        self._started = False

    def team_mask(self, team_sizes: object) -> np.ndarray:
        """(B, n) mask of the first team_sizes[b] agents of each env."""
        sizes = np.asarray(team_sizes)
        if (sizes.shape != (self.n_envs,) or not np.issubdtype(sizes.dtype, np.integer)
                or sizes.min() < 1 or sizes.max() > self.n_agents):
            raise ValueError(f"team_sizes: expected {self.n_envs} integers in 1..{self.n_agents}, "
                             f"got {sizes.tolist()}")
        return np.arange(self.n_agents)[None, :] < sizes[:, None]

    def set_active(self, mask: object) -> None:
        """Which agents push from now on: (B, n) bool, at least one per env; None for all."""
        if mask is None:
            self.active = None
            return
        mask = np.asarray(mask)
        if mask.shape != (self.n_envs, self.n_agents) or mask.dtype != bool:
            raise ValueError(f"active: expected a ({self.n_envs}, {self.n_agents}) bool mask, "
                             f"got {mask.dtype} {mask.shape}")
        if not mask.any(axis=1).all():
            raise ValueError(f"active: env {int(np.flatnonzero(~mask.any(axis=1))[0])} has no active agent")
        self.active = mask.copy()

    @property
    def poses(self) -> np.ndarray:
        """(B, 3) current poses."""
        return self.dynamics.poses

    def observe(self) -> np.ndarray:
        """(B, D) observation of the current poses."""
        return self._observe(self.dynamics.poses, self.dynamics.velocities)

    def _observe(self, poses: np.ndarray, velocities: np.ndarray, theta: np.ndarray | None = None
                 ) -> np.ndarray:
        """The paper's observation of `poses` (goal angles `theta` if known), and with
        observe_velocity the box's velocity."""
        obs = observe(self.layout, poses, self.angle_encoding, theta)
        if not self.observe_velocity:
            return obs
        seen = observed_velocity(poses, velocities, self._velocity_scale)
        return np.concatenate([obs, seen.astype(obs.dtype)], axis=1)

    def reset(self, poses: np.ndarray | None = None) -> np.ndarray:
        """Start every env, at the layout's start pose or at `poses` ((3,) or (B, 3))."""
        if poses is None:
            poses = np.tile(self._start, (self.n_envs, 1))
        else:
            try:
                poses = np.array(poses, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"box_pose: expected numbers (x, y, theta_deg), got {poses!r}") from None
            if poses.shape == (3,):
                poses = np.tile(poses, (self.n_envs, 1))
            if poses.shape != (self.n_envs, 3) or not np.isfinite(poses).all():
                raise ValueError(f"box_pose: expected finite (x, y, theta_deg) for each of "
                                 f"{self.n_envs} envs, got {poses.tolist()}")
            poses[:, 2] %= 360.0
        self.dynamics.reset(poses)
        self._row_poses = None
        self._goal = goal_polar(self.layout, self.dynamics.poses) if self._rows is None else None
        self.steps[:] = 0
        self.done[:] = False
        self._started = True
        return self.observe()

    def keep(self, envs: np.ndarray) -> None:
        """Go on with only the envs `envs` (indices, in that order), e.g. the ones still running."""
        given = np.asarray(envs)
        # Integers only (0.5 would truncate to 0) and each env once: a repeated index would
        # make two rows share one pymunk Space, which is then stepped twice per step.
        if (given.ndim != 1 or given.size == 0 or given.dtype == bool
                or not np.issubdtype(given.dtype, np.integer)):
            raise ValueError(f"envs: expected a non-empty sequence of integer indices in "
                             f"0..{self.n_envs - 1}, got {given.tolist()}")
        envs = given.astype(np.int64)
        if envs.min() < 0 or envs.max() >= self.n_envs:
            raise ValueError(f"envs: expected indices in 0..{self.n_envs - 1}, got {envs.tolist()}")
        if np.unique(envs).size != envs.size:
            raise ValueError(f"envs: expected each env at most once, got {envs.tolist()}")
        self.dynamics.keep(envs)
        if self._rows is not None:
            self._rows = [self._rows[e] for e in envs.tolist()]
            self._row_poses = None
        if self._goal is not None:
            self._goal = (self._goal[0][envs], self._goal[1][envs])
        self.steps, self.done = self.steps[envs], self.done[envs]
        self._all_active = self._all_active[envs]
        if self.active is not None:
            self.active = self.active[envs]
        self.n_envs = int(envs.size)

    def _check_actions(self, actions: object) -> np.ndarray:
        actions = np.asarray(actions)
        shape = (self.n_envs, self.n_agents)
        if actions.shape != shape:
            raise ValueError(f"actions: expected shape {shape} (envs, agents), got {actions.shape}")
        if not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions: expected integers 0..{N_ACTIONS - 1} (a1..a6), "
                             f"got dtype {actions.dtype}")
        bad = (actions < 0) | (actions >= N_ACTIONS)
        if self.active is not None:  # a member who sits out has no action to check
            bad &= self.active
        if bad.any():
            env, agent = np.argwhere(bad)[0]
            raise ValueError(f"actions[env {env}, agent_{agent}]: expected an integer in "
                             f"0..{N_ACTIONS - 1} (a1..a6), got {actions[env, agent]}")
        return actions

    def step(self, actions: object) -> BatchStep:
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        actions = self._check_actions(actions)
        if self.done.any():
            env = int(np.flatnonzero(self.done)[0])
            raise RuntimeError(f"step() on env {env} after its episode ended: call reset() first")
        layout = self.layout
        if self._compiled:
            from sim import numba_step

            if self._kernel is None:
                self._kernel = numba_step.StepConstants(layout, self.angle_encoding)
            poses, obstacle, wall, success, terms, final_obs, self._goal = numba_step.step(
                self._kernel, self.dynamics.poses, actions,
                self._all_active if self.active is None else self.active, self._goal)
            self.dynamics.poses = poses
            contact = obstacle | wall
        elif self._rows is not None:
            poses, obstacle, wall, success, terms, final_obs = self._step_rows(actions)
            contact = obstacle | wall
        else:
            moved = self.dynamics.step(action_counts(actions, self.active))
            poses, obstacle, wall = moved.poses, moved.obstacle_contact, moved.wall_contact
            contact = obstacle | wall
            # Success needs the goal line reached with no collision in the step;
            # with on_contact="terminate" an earlier collision already ended it.
            success = reached_goal(layout, poses) & ~contact
            goal = goal_polar(layout, poses)
            terms = reward_terms(layout, self._goal, goal, contact, success)
            final_obs = self._observe(poses, self.dynamics.velocities, goal[1])
            self._goal = goal
        self.steps += 1
        terminated = success | (contact & (self.on_contact == "terminate"))
        truncated = ~terminated & (self.steps >= layout.max_steps)
        steps = self.steps.copy()
        ended = terminated | truncated
        obs = final_obs
        if self.autoreset:
            if ended.any():
                envs = np.flatnonzero(ended)
                self.dynamics.reset(np.tile(self._start, (envs.size, 1)), envs)
                if self._goal is not None:
                    for now, start in zip(self._goal, self._start_goal):
                        now[envs] = start
                if self._row_poses is not None:
                    start = tuple(self._start.tolist())
                    for e in envs.tolist():
                        self._row_poses[e] = start
                self.steps[envs] = 0
                obs = final_obs.copy()
                obs[envs] = self._start_obs
        else:
            self.done |= ended
        return BatchStep(obs, total_reward(layout, terms), terminated, truncated, final_obs,
                         poses, contact, obstacle, wall, success, terms, steps)

    def _step_rows(self, actions: np.ndarray) -> tuple[np.ndarray, ...]:
        """The step of a small batch row by row (sim.scalar_step, the same bits): the poses
        reached, obstacle and wall contact, success, the reward terms and the observation."""
        if self._row_poses is None:
            self._row_poses = [tuple(pose) for pose in self.dynamics.poses.tolist()]
        acts, steps = actions.tolist(), self.steps.tolist()
        if self.active is not None:  # only the members who play push
            acts = [[a for a, on in zip(row, mask) if on] for row, mask in zip(acts, self.active.tolist())]
        outs = [row.step(pose, n, a) for row, pose, n, a in zip(self._rows, self._row_poses, steps, acts)]
        self._row_poses = [out.pose for out in outs]
        poses = np.array(self._row_poses)
        self.dynamics.poses = poses
        return (poses, np.array([out.obstacle_contact for out in outs]),
                np.array([out.wall_contact for out in outs]), np.array([out.success for out in outs]),
                np.array([out.reward_terms for out in outs]), np.stack([out.obs for out in outs]))

