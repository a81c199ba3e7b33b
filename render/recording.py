"""Recorded episodes: what the renderer reads, and how a rollout records them.

A `Recording` is one episode as arrays: the box poses before and after each
step, each agent's region (action + 1), the shared reward, the reward terms
and what the box touched. It is saved as one small `.npz` file (arrays plus
the scenario and free-form metadata as JSON) and loaded back unchanged.

Recording: `Recorder`, fed the actions and the `BatchStep` of every step
of a batched rollout someone else drives (the trainer, or
`training.studies.recordings.record_episodes`, which runs a policy the way
`agents.rollout.run_episodes` does); it hands back each episode of the envs
it watches as it ends, auto-reset included. Nothing here runs a policy:
render/ imports only sim.

Nothing here imports pygame, so the trainer can record without a display.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sim.atomic import atomic_path
from sim.batched import REWARD_TERMS
from sim.regions import N_ACTIONS
from sim.scenario import Obstacle, Scenario, load_scenario, scenario_from_dict

if TYPE_CHECKING:
    from sim.batched import BatchedBoxPushing, BatchStep

# 2: the header holds the scenario; 1 (before scenarios) held the flat layout fields, still read.
FORMAT_VERSION = 2
OUTCOMES = ("success", "obstacle", "wall", "timeout", "unfinished")

# The flat fields of the Layout that recordings of format 1 store, by their place in a scenario.
_LAYOUT_FIELDS = {
    "arena_width": ("arena", "width"), "arena_height": ("arena", "height"),
    "walls_sensed": ("sensor", "walls_sensed"), "box_width": ("box", "width"),
    "box_length": ("box", "length"), "goal_x": ("goal", "x"), "goal_y": ("goal", "y"),
    "start_x": ("start", "x"), "start_y": ("start", "y"), "start_theta": ("start", "theta"),
    "sensor_range": ("sensor", "range"), "max_steps": ("episode", "max_steps"),
    "push_distance": ("pushes", "distance"), "push_rotation": ("pushes", "rotation"),
    "contact_resolution": ("contact", "resolution"), "distance_coef": ("reward", "distance_coef"),
    "rotation_offset": ("reward", "rotation_offset"), "collision_reward": ("reward", "collision"),
    "goal_reward": ("reward", "goal"), "weight_distance": ("reward", "weight_distance"),
    "weight_rotation": ("reward", "weight_rotation"), "weight_collision": ("reward", "weight_collision"),
    "weight_goal": ("reward", "weight_goal"), "pymunk_dt": ("pymunk", "dt"),
    "pymunk_substeps": ("pymunk", "substeps"), "pymunk_rest_fraction": ("pymunk", "rest_fraction"),
    "pymunk_friction": ("pymunk", "friction"), "pymunk_max_move": ("pymunk", "max_move"),
    "viscous_speed_left": ("momentum", "viscous_speed_left"),
    "coulomb_speed_left": ("momentum", "coulomb_speed_left"), "agent_size": ("agents", "size"),
}


def scenario_from_layout(values: dict, name: str = "paper") -> Scenario:
    """The scenario of the flat layout fields that recordings of format 1 stored (before
    scenarios): the paper's, with those fields in their sections."""
    if not isinstance(values, dict):
        raise ValueError(f"layout: expected a table of fields, got {values!r}")
    changes: dict = {}
    for key, value in values.items():
        if key in _LAYOUT_FIELDS:
            section, field_name = _LAYOUT_FIELDS[key]
            changes.setdefault(section, {})[field_name] = value
        elif key == "walls":
            w, h = float(values.get("arena_width", 600.0)), float(values.get("arena_height", 480.0))
            ends = {"top": [0.0, h, w, h], "bottom": [0.0, 0.0, w, 0.0], "left": [0.0, 0.0, 0.0, h]}
            changes.setdefault("arena", {})["walls"] = [ends[wall] for wall in value]
        elif key not in ("obstacle_x", "obstacle_y", "obstacle_radius"):
            raise ValueError(f"layout: unknown field {key!r}")
    if "goal" in changes and "x" in changes["goal"]:
        changes["goal"]["success_x"] = changes["goal"]["x"]
    if {"obstacle_x", "obstacle_y", "obstacle_radius"} & set(values):
        default = Obstacle()
        changes["obstacle"] = [{"x": values.get("obstacle_x", default.x),
                                "y": values.get("obstacle_y", default.y),
                                "radius": values.get("obstacle_radius", default.radius)}]
    return load_scenario("paper").overlay(changes, name=name)


@dataclass(frozen=True)
class Recording:
    """One episode of T steps, in the simulator's math frame (x right, y up)."""

    scenario: Scenario
    poses: np.ndarray  # (T + 1, 3) x [px], y [px], theta [deg]; row 0 is the start pose
    regions: np.ndarray  # (T, n) int, region 1..6 each agent pushed from in step t
    rewards: np.ndarray  # (T,) shared reward of each step, eq. (10)
    obstacle_contact: np.ndarray  # (T,) bool, the step touched the obstacle
    wall_contact: np.ndarray  # (T,) bool, the step touched a wall
    success: bool  # the episode ended on the goal line
    truncated: bool  # the episode ran out of steps (max_steps)
    reward_terms: np.ndarray | None = None  # (T, 4) unweighted R_dis, R_rot, R_col, R_goal
    meta: dict = field(default_factory=dict)  # JSON-safe notes: policy, noise, seed, episode

    def __post_init__(self) -> None:
        poses = np.asarray(self.poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] < 1:
            raise ValueError(f"recording.poses: expected (T + 1, 3), got shape {poses.shape}")
        steps = poses.shape[0] - 1
        regions = np.asarray(self.regions, dtype=np.int64).reshape(steps, -1)
        if regions.size and (regions.min() < 1 or regions.max() > N_ACTIONS):
            raise ValueError(f"recording.regions: expected regions 1..{N_ACTIONS}, got values "
                             f"{regions.min()}..{regions.max()}")
        arrays = {"rewards": (np.float64, (steps,)), "obstacle_contact": (bool, (steps,)),
                  "wall_contact": (bool, (steps,))}
        if self.reward_terms is not None:
            arrays["reward_terms"] = (np.float64, (steps, len(REWARD_TERMS)))
        for name, (dtype, shape) in arrays.items():
            value = np.asarray(getattr(self, name), dtype=dtype)
            if value.shape != shape:
                raise ValueError(f"recording.{name}: expected shape {shape} for {steps} steps, "
                                 f"got {value.shape}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "regions", regions)
        object.__setattr__(self, "success", bool(self.success))
        object.__setattr__(self, "truncated", bool(self.truncated))
        json.dumps(self.meta)  # fails early, naming the culprit, if meta is not JSON-safe

    @property
    def steps(self) -> int:
        return self.poses.shape[0] - 1

    @property
    def n_agents(self) -> int:
        return self.regions.shape[1]

    @property
    def contact(self) -> np.ndarray:
        """(T,) bool, the step touched the obstacle or a wall."""
        return self.obstacle_contact | self.wall_contact

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def outcome(self) -> str:
        """How the episode ended, one of OUTCOMES; the obstacle wins a step that hit both."""
        if self.success:
            return "success"
        if self.steps and self.obstacle_contact[-1]:
            return "obstacle"
        if self.steps and self.wall_contact[-1]:
            return "wall"
        if self.truncated:
            return "timeout"
        return "unfinished"

    @classmethod
    def from_steps(cls, scenario: Scenario, start_pose: np.ndarray, actions: list[np.ndarray],
                   steps: list[BatchStep], env: int = 0, meta: dict | None = None) -> Recording:
        """One env's episode from the actions (B, n) and `BatchStep`s of its steps, in order."""
        if not steps or len(actions) != len(steps):
            raise ValueError(f"steps: expected one action array per step and at least one step, "
                             f"got {len(actions)} actions and {len(steps)} steps")
        poses = [np.asarray(start_pose, dtype=np.float64)] + [s.poses[env] for s in steps]
        last = steps[-1]
        return cls(
            scenario=scenario, poses=np.array(poses),
            regions=np.array([a[env] + 1 for a in actions]).reshape(len(steps), -1),
            rewards=np.array([s.reward[env] for s in steps]),
            obstacle_contact=np.array([s.obstacle_contact[env] for s in steps], dtype=bool),
            wall_contact=np.array([s.wall_contact[env] for s in steps], dtype=bool),
            success=bool(last.success[env]), truncated=bool(last.truncated[env]),
            reward_terms=np.array([s.reward_terms[env] for s in steps]).reshape(-1, len(REWARD_TERMS)),
            meta=dict(meta or {}))

    def save(self, path: str | os.PathLike) -> Path:
        """Write as `.npz`, atomically (sim.atomic)."""
        path = Path(path)
        header = {"version": FORMAT_VERSION, "scenario": self.scenario.to_dict(),
                  "success": self.success, "truncated": self.truncated, "meta": self.meta}
        arrays = {"poses": self.poses, "regions": self.regions.astype(np.int8),
                  "rewards": self.rewards, "obstacle_contact": self.obstacle_contact,
                  "wall_contact": self.wall_contact, "header": np.array(json.dumps(header))}
        if self.reward_terms is not None:
            arrays["reward_terms"] = self.reward_terms
        with atomic_path(path) as tmp, open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Recording:
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                arrays = {name: data[name] for name in data.files if name != "header"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:  # empty, cut or foreign
            raise ValueError(f"{path}: not a boxpush recording ({type(err).__name__}: {err})") from None
        version = header.get("version")
        if version not in (1, FORMAT_VERSION):
            raise ValueError(f"{path}: recording format version {version!r}, expected 1 or {FORMAT_VERSION}")
        scenario = (scenario_from_dict(header["scenario"]) if version == FORMAT_VERSION
                    else scenario_from_layout(header["layout"]))
        return cls(scenario=scenario, poses=arrays["poses"],
                   regions=arrays["regions"], rewards=arrays["rewards"],
                   obstacle_contact=arrays["obstacle_contact"], wall_contact=arrays["wall_contact"],
                   success=header["success"], truncated=header["truncated"],
                   reward_terms=arrays.get("reward_terms"), meta=header.get("meta", {}))


class Recorder:
    """Records the episodes of some envs of a batched rollout, step by step.

    Call `start(poses)` after `env.reset()`, then `add(actions, out)` after
    every `out = env.step(actions)`; `add` returns the episodes that ended in
    that step. With auto-reset a new episode starts at once from the scenario's
    start pose; without it an env that ended is no longer recorded.
    """

    def __init__(self, env: BatchedBoxPushing, envs: list[int] | None = None,
                 meta: dict | None = None) -> None:
        self.env = env
        self.envs = list(range(env.n_envs)) if envs is None else [int(e) for e in envs]
        self.meta = dict(meta or {})
        self._start: dict[int, np.ndarray] = {}
        self._world: dict[int, Scenario] = {}  # the world of each recorded env's episode
        self._actions: dict[int, list[np.ndarray]] = {}
        self._steps: dict[int, list[tuple]] = {}
        self._episodes: dict[int, int] = {}  # episodes finished so far, per env

    def start(self, poses: np.ndarray | None = None) -> None:
        poses = self.env.poses if poses is None else np.asarray(poses)
        for e in self.envs:
            self.begin(e, poses[e])

    def begin(self, env: int, pose: np.ndarray) -> None:
        """Start recording `env` afresh, its episode starting at `pose`."""
        self._start[env] = np.array(pose, dtype=np.float64)
        self._world[env] = self.env.episode_scenario(env)
        self._actions[env] = []
        self._steps[env] = []

    def stop(self, env: int) -> None:
        """Stop recording `env`; its unfinished episode is dropped."""
        for table in (self._start, self._world, self._actions, self._steps):
            table.pop(env, None)

    def add(self, actions: np.ndarray, out: BatchStep) -> list[Recording]:
        finished = []
        ended = out.terminated | out.truncated
        for e in list(self._start):
            self._actions[e].append(np.array(actions[e]))
            self._steps[e].append((out.poses[e].copy(), out.reward[e], out.obstacle_contact[e],
                                   out.wall_contact[e], out.success[e], out.truncated[e],
                                   out.reward_terms[e].copy()))
            if ended[e]:
                finished.append(self._finish(e))
                if self.env.autoreset:
                    self.begin(e, self.env.episode_scenario(e).start_pose)
                else:
                    self.stop(e)
        return finished

    def _finish(self, env: int) -> Recording:
        rows = self._steps[env]
        poses, rewards, obstacle, wall, success, truncated, terms = zip(*rows)
        # "episode" counts the episodes of this env since start(), from 0.
        episode = self._episodes.get(env, 0)
        self._episodes[env] = episode + 1
        meta = self.meta | {"env": env, "episode": episode}
        return Recording(scenario=self._world[env], poses=np.vstack([self._start[env], *poses]),
                         regions=np.array(self._actions[env]) + 1, rewards=np.array(rewards),
                         obstacle_contact=np.array(obstacle), wall_contact=np.array(wall),
                         success=success[-1], truncated=truncated[-1], reward_terms=np.array(terms),
                         meta=meta)
