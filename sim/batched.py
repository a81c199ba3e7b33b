"""B independent box-pushing envs x n agents, stepped as arrays.

The one place that orders a step: check the actions, then the compiled step
of sim.kernel (the kinematic backend's motion and contact, or the pymunk
backend's, then success, reward, observation and episode end for both).
`BoxPushingEnv`, the Gymnasium view, the trainer and the evaluator all run
on it, so they agree step for step.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import NamedTuple

import numba
import numpy as np

from sim import kernel
from sim.kernel import N_OUT, World, finish_batch, motions_into, observe_batch, step_batch, step_batch_threads
from sim.layouts import draw_layouts
from sim.regions import N_ACTIONS, action_counts
from sim.scenario import Scenario, Variation, load_scenario

PHYSICS = ("kinematic", "pymunk")
# Largest team [assumed]: ten times the paper's largest (6); a step's swept contact test and
# pymunk substeps grow with the summed pushes, so this bounds one step's time and memory.
MAX_TEAM_SIZE = 64
# Boxes from which a kinematic step runs on all of Numba's threads (numba.set_num_threads; a
# pool's workers run on one): 100 boxes stepped on two threads took 0.52 us each against 0.93 on
# one, and a step of 16 takes some 15 us, about what a parallel region costs to start.
THREADED_MIN_BOXES = 64
# Columns of BatchStep.reward_terms, in the order of eq. (10).
REWARD_TERMS = ("distance", "rotation", "collision", "goal")


class BatchStep(NamedTuple):
    obs: np.ndarray  # (B, D) float32; the reset observation where an env auto-reset
    reward: np.ndarray  # (B,) shared reward, eq. (10)
    terminated: np.ndarray  # (B,) bool: success, or contact when the contact terminates
    truncated: np.ndarray  # (B,) bool: max_steps reached without termination
    final_obs: np.ndarray  # (B, D) observation of the pose the step reached
    poses: np.ndarray  # (B, 3) pose the step reached
    contact: np.ndarray  # (B,) bool: obstacle or wall touched during the step
    obstacle_contact: np.ndarray  # (B,) bool
    wall_contact: np.ndarray  # (B,) bool
    success: np.ndarray  # (B,) bool
    reward_terms: np.ndarray  # (B, 4) unweighted R_dis, R_rot, R_col, R_goal
    steps: np.ndarray  # (B,) steps taken in the episode, this one included


def episode_ended(out: np.ndarray) -> np.ndarray:
    """(B,) bool: the episodes a step's output out (B, N_OUT) ended, terminated or truncated."""
    return (out[:, kernel.OUT_TERMINATED] != 0.0) | (out[:, kernel.OUT_TRUNCATED] != 0.0)


def batch_step(out: np.ndarray, final_obs: np.ndarray, obs: np.ndarray) -> BatchStep:
    """The BatchStep of a step's output columns out (B, N_OUT) (sim.kernel), the observations
    of the poses reached, final_obs (B, D), and the next observations, obs (B, D)."""
    flags = out[:, kernel.OUT_OBSTACLE:kernel.OUT_TRUNCATED + 1] != 0.0  # obstacle, wall, success,
    terminated, truncated = flags[:, 3], flags[:, 4]  # terminated, truncated
    return BatchStep(obs, out[:, kernel.OUT_REWARD], terminated, truncated, final_obs,
                     out[:, kernel.OUT_X:kernel.OUT_THETA + 1], flags[:, 0] | flags[:, 1], flags[:, 0],
                     flags[:, 1], flags[:, 2], out[:, kernel.OUT_DIS:kernel.OUT_GOAL + 1],
                     out[:, kernel.OUT_STEPS].astype(np.int64))


def validate_team_size(n_agents: object) -> int:
    """Team sizes are integers in 1..MAX_TEAM_SIZE."""
    if (isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer))
            or not 1 <= n_agents <= MAX_TEAM_SIZE):
        raise ValueError(f"n_agents: expected an integer in 1..{MAX_TEAM_SIZE}, got {n_agents!r}")
    return int(n_agents)


_WORLDS: dict[int, World] = {}


def world_of(scenario: Scenario) -> World:
    """The compiled constants of `scenario`, made once per scenario object."""
    world = _WORLDS.get(id(scenario))
    if world is None or world.scenario is not scenario:
        world = World(scenario)
        _WORLDS[id(scenario)] = world
    return world


class BatchedBoxPushing:
    """B envs of up to n agents each in one scenario; actions (B, n) ints 0..5 meaning a1..a6.

    By default all n agents of every env push. `team_sizes` (B,) gives env b
    only its first team_sizes[b] agents, and `set_active` any (B, n) mask:
    an inactive agent sits out (pushes nothing, its action is ignored). The
    trainer steps every team size of a grid as one env this way, and the
    team-pool reading lets a member sit out an episode.

    With `autoreset`, an env that terminates or truncates is put back at the
    scenario's start pose within the same step: `obs` holds its new first
    observation and `final_obs` the one its episode ended on.

    A scenario with a [variation] draws each episode's layout (start pose and
    obstacle places, sim.layouts) from the env's layout seed and the episode's
    index, both given to `reset` per env and the index counted on by autoreset.

    With `sensor.observe_team_size` each env observes how many of its agents
    push; `set_active` changes it from then on, so the observation of an env
    whose team changes between episodes is `observe(envs)` after the change.
    """

    def __init__(self, n_envs: int, n_agents: int, physics: str = "kinematic",
                 scenario: str | Scenario | dict | None = None, autoreset: bool = True,
                 team_sizes: object = None) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs: expected an integer >= 1, got {n_envs!r}")
        if physics not in PHYSICS:
            raise ValueError(f"physics: expected one of {PHYSICS}, got {physics!r}")
        self.n_envs = int(n_envs)
        self.n_agents = validate_team_size(n_agents)
        self.scenario = load_scenario(scenario)
        self.physics = physics
        self.world = world_of(self.scenario)
        self.obs_size = self.world.obs_size
        self.autoreset = autoreset
        self.backend = None
        if physics == "pymunk" and not self.scenario.variation.fixed:
            raise ValueError("scenario variation: the pymunk backend builds its obstacles and start "
                             "once; expected a scenario without [variation] with physics 'pymunk'")
        if physics == "pymunk":
            from sim.pymunk_dynamics import PymunkDynamics  # pymunk only when asked for

            self.backend = PymunkDynamics(self.scenario, self.n_envs)
        # (B, N_STATE): pose, velocity, goal distance and angle, steps, touched (sim.kernel).
        self._state = np.tile(self.world.start_state, (self.n_envs, 1))
        self._state[:, kernel.TEAM] = self.n_agents
        # (B, C, 3) each env's obstacle discs in its episode's layout.
        self._discs = np.tile(self.world.circles, (self.n_envs, 1, 1))
        self._starts = np.tile(self.world.start, (self.n_envs, 1))  # (B, 3) each episode's start pose
        # Each env's layout seed and the index of its episode (sim.layouts).
        self.layout_seeds = np.zeros(self.n_envs, dtype=np.int64)
        self.episodes = np.zeros(self.n_envs, dtype=np.int64)
        self._layout_memo: dict = {}  # layouts drawn so far, by (seed, episode) (sim.layouts)
        self.done = np.zeros(self.n_envs, dtype=bool)
        self.active: np.ndarray | None = None  # (B, n) bool; None: every agent pushes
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
            self._state[:, kernel.TEAM] = self.n_agents
            return
        mask = np.asarray(mask)
        if mask.shape != (self.n_envs, self.n_agents) or mask.dtype != bool:
            raise ValueError(f"active: expected a ({self.n_envs}, {self.n_agents}) bool mask, "
                             f"got {mask.dtype} {mask.shape}")
        if not mask.any(axis=1).all():
            raise ValueError(f"active: env {int(np.flatnonzero(~mask.any(axis=1))[0])} has no active agent")
        self.active = mask.copy()
        self._state[:, kernel.TEAM] = mask.sum(axis=1)

    @property
    def poses(self) -> np.ndarray:
        """(B, 3) current poses: x [px], y [px], theta [deg] in [0, 360)."""
        return self._state[:, kernel.X:kernel.THETA + 1].copy()

    @property
    def velocities(self) -> np.ndarray:
        """(B, 3) world velocity the boxes carry into the next step: vx, vy [px/s], spin [deg/s]."""
        return self._state[:, kernel.VX:kernel.SPIN + 1].copy()

    @property
    def obstacle_discs(self) -> np.ndarray:
        """(B, C, 3) each env's obstacles in its episode's layout: x, y, radius [px]."""
        return self._discs.copy()

    def episode_scenario(self, env: int) -> Scenario:
        """The world of env `env`'s current episode: the scenario, or with a [variation] the
        scenario fixed at that episode's drawn start pose and obstacles (what a recording of
        the episode draws)."""
        if self.scenario.variation.fixed:
            return self.scenario
        x, y, theta = self._starts[env].tolist()
        obstacles = [{"x": float(d[0]), "y": float(d[1]), "radius": float(d[2])} for d in self._discs[env]]
        changes = {"start": {"x": x, "y": y, "theta": theta}, "obstacle": obstacles,
                   "variation": asdict(Variation())}  # the drawn layout, fixed
        return self.scenario.overlay(changes, name=self.scenario.name)

    @property
    def steps(self) -> np.ndarray:
        """(B,) steps taken in each env's episode."""
        return self._state[:, kernel.STEPS].astype(np.int64)

    def observe(self, envs: np.ndarray | None = None) -> np.ndarray:
        """(B, D) observation of the current poses, or (K, D) of the envs `envs` (indices)."""
        rows = np.arange(self.n_envs) if envs is None else np.asarray(envs, dtype=np.int64)
        obs = np.empty((rows.size, self.obs_size), dtype=np.float32)
        observe_batch(self.world.data, self._state[rows], self._discs[rows], obs)
        return obs

    def _index_per_env(self, name: str, values: object, default: np.ndarray) -> np.ndarray:
        given = default if values is None else np.asarray(values)
        if given.shape == ():
            given = np.full(self.n_envs, given)
        if (given.shape != (self.n_envs,) or not np.issubdtype(given.dtype, np.integer)
                or (given < 0).any()):
            raise ValueError(f"{name}: expected one integer >= 0 or {self.n_envs} of them, got "
                             f"{np.asarray(values).tolist()}")
        return given.astype(np.int64)

    def reset(self, poses: np.ndarray | None = None, layout_seeds: object = None,
              episodes: object = None) -> np.ndarray:
        """Start every env, at the scenario's start pose or at `poses` ((3,) or (B, 3)); with a
        [variation], in the layout of episode `episodes` (default 0) of `layout_seeds` (default
        env b seed b), one or one per env (`poses` then replaces the drawn start pose)."""
        self.layout_seeds = self._index_per_env("layout_seeds", layout_seeds, np.arange(self.n_envs))
        self.episodes = self._index_per_env("episodes", episodes, np.zeros(self.n_envs, dtype=np.int64))
        state = np.tile(self.world.start_state, (self.n_envs, 1))
        state[:, kernel.TEAM] = self._state[:, kernel.TEAM]  # the team pushing stays
        if not self.scenario.variation.fixed:
            starts, self._discs = draw_layouts(self.scenario, self.world, self.layout_seeds, self.episodes,
                                               self._layout_memo)
            state[:, kernel.X:kernel.THETA + 1] = starts
        else:
            self._discs = np.tile(self.world.circles, (self.n_envs, 1, 1))
        if poses is not None:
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
            state[:, kernel.X:kernel.THETA + 1] = poses
        self._starts = state[:, kernel.X:kernel.THETA + 1].copy()
        if self.backend is not None:
            self.backend.reset(state[:, kernel.X:kernel.THETA + 1].copy())
        self._state = state
        self.done[:] = False
        self._started = True
        obs = np.empty((self.n_envs, self.obs_size), dtype=np.float32)
        observe_batch(self.world.data, self._state, self._discs, obs)
        return obs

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
        if self.backend is not None:
            self.backend.keep(envs)
        self._state, self.done, self._discs = self._state[envs], self.done[envs], self._discs[envs]
        self.layout_seeds, self.episodes = self.layout_seeds[envs], self.episodes[envs]
        self._starts = self._starts[envs]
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
        if 0 <= actions.min() and actions.max() < N_ACTIONS:
            return actions  # two reductions: a third of the time of the mask below at B = 1000
        bad = (actions < 0) | (actions >= N_ACTIONS)
        if self.active is not None:  # a member who sits out has no action to check
            bad &= self.active
        if bad.any():
            env, agent = np.argwhere(bad)[0]
            raise ValueError(f"actions[env {env}, agent_{agent}]: expected an integer in "
                             f"0..{N_ACTIONS - 1} (a1..a6), got {actions[env, agent]}")
        return actions

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What sim.kernel.step_batch advances in place, for a caller that steps the kinematic env
        inside its own compiled loop (training.compiled_lockstep): world, state (B, N_STATE) and
        the obstacles' discs (B, C, 3)."""
        return self.world.data, self._state, self._discs

    def advance(self, actions: np.ndarray, final_obs: np.ndarray, out: np.ndarray) -> None:
        """The step of checked actions (B, n) int64 (negative: the agent sits out) into the
        caller's arrays: final_obs (B, D) float32 and out (B, N_OUT), the columns of sim.kernel.
        The single env steps this way on arrays it keeps; `step` checks and wraps it."""
        if self.backend is None:
            threads = numba.get_num_threads() if self.n_envs >= THREADED_MIN_BOXES else 1  # a call: 3 us
            if threads > 1:
                before = self._state.copy()  # where a box's error on a thread is stepped again from
                if not step_batch_threads(self.world.data, self._state, self._discs, actions, final_obs, out,
                                          self.autoreset, threads):
                    return
                self._state[:] = before  # the one-thread step raises the error and leaves its state
            step_batch(self.world.data, self._state, self._discs, actions, final_obs, out, self.autoreset)
            return
        moved = self.backend.step(action_counts(np.maximum(actions, 0), actions >= 0))
        motions_into(self._state, moved.poses)
        self._state[:, kernel.X:kernel.THETA + 1] = moved.poses
        self._state[:, kernel.VX:kernel.SPIN + 1] = self.backend.velocities
        contacts = np.column_stack([moved.obstacle_contact, moved.wall_contact])
        finish_batch(self.world.data, self._state, self._discs, contacts, final_obs, out, self.autoreset)
        if self.autoreset:
            ended = episode_ended(out)
            if ended.any():
                starts = np.tile(self.world.start, (int(ended.sum()), 1))
                self.backend.reset(starts, np.flatnonzero(ended))

    def _next_layouts(self, envs: np.ndarray) -> np.ndarray:
        """Put the auto-reset envs `envs` into their next episode's drawn layout; their first
        observations (K, D)."""
        self.episodes[envs] += 1
        starts, discs = draw_layouts(self.scenario, self.world, self.layout_seeds[envs],
                                     self.episodes[envs], self._layout_memo)
        state = self._state[envs]
        state[:, kernel.X:kernel.THETA + 1] = starts
        self._discs[envs], self._starts[envs] = discs, starts
        obs = np.empty((envs.size, self.obs_size), dtype=np.float32)
        observe_batch(self.world.data, state, discs, obs)  # and the goal terms and headings of the state
        self._state[envs] = state
        return obs

    def layouts_ahead(self, envs: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The start poses (K, count, 3) and discs (K, count, C, 3) of the next `count` drawn
        layouts of envs `envs`, for a caller that begins their episodes inside its own compiled
        loop (training.compiled_lockstep), then tells `layouts_begun`."""
        seeds = np.repeat(self.layout_seeds[envs], count)
        episodes = (self.episodes[envs][:, None] + 1 + np.arange(count)).ravel()
        starts, discs = draw_layouts(self.scenario, self.world, seeds, episodes, self._layout_memo)
        return (starts.reshape(envs.size, count, 3),
                discs.reshape((envs.size, count) + self.world.circles.shape))

    def layouts_begun(self, envs: np.ndarray, starts: np.ndarray, used: np.ndarray) -> None:
        """Envs `envs` began used[k] of their layouts ahead (`layouts_ahead`) in the caller's loop,
        which set their state and discs (as `_next_layouts`): count them as this env's own."""
        began = used > 0
        self.episodes[envs[began]] += used[began]
        self._starts[envs[began]] = starts[began, used[began] - 1]

    def step(self, actions: object) -> BatchStep:
        if not self._started:
            raise RuntimeError("step() before reset(): call reset() first")
        actions = self._check_actions(actions)
        if self.done.any():
            env = int(np.flatnonzero(self.done)[0])
            raise RuntimeError(f"step() on env {env} after its episode ended: call reset() first")
        n = self.n_envs
        if self.active is not None:
            actions = np.where(self.active, actions, -1)  # a member who sits out pushes nothing
        final_obs = np.empty((n, self.obs_size), dtype=np.float32)
        out = np.empty((n, N_OUT))
        self.advance(actions.astype(np.int64, copy=False), final_obs, out)
        if self.autoreset:
            obs = self.next_observations(out, final_obs)
        else:
            obs = final_obs
            self.done |= episode_ended(out)
        return batch_step(out, final_obs, obs)

    def next_observations(self, out: np.ndarray, final_obs: np.ndarray) -> np.ndarray:
        """After an autoreset step whose output is out (B, N_OUT): final_obs, with the first
        observation of the next episode where one ended (a drawn layout is put in place here)."""
        ended = episode_ended(out)
        if not ended.any():
            return final_obs
        obs = final_obs.copy()
        if not self.scenario.variation.fixed:
            obs[ended] = self._next_layouts(np.flatnonzero(ended))
        elif self.scenario.sensor.observe_team_size:  # the start, as each env's team sees it
            obs[ended] = self.observe(np.flatnonzero(ended))
        else:
            obs[ended] = self.world.start_obs
        return obs
