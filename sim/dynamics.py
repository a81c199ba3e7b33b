"""The seam between the env and a physics backend, and the kinematic backend of the paper.

A backend owns the box poses of B envs. `step` takes how many agents push
from each region and returns the new poses and what the box touched.
Nothing above this module knows which backend runs.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from sim.geometry import swept_contact
from sim.layout import Layout
from sim.regions import push_effects

ON_CONTACT = ("terminate", "continue")


class DynamicsStep(NamedTuple):
    poses: np.ndarray  # (B, 3) x [px], y [px], theta [deg] in [0, 360)
    obstacle_contact: np.ndarray  # (B,) bool, touched the obstacle during the step
    wall_contact: np.ndarray  # (B,) bool, touched a wall during the step


class Dynamics(Protocol):
    poses: np.ndarray

    def reset(self, poses: np.ndarray, envs: np.ndarray | None = None) -> None:
        """Place the boxes of `envs` (all when None) at `poses` (len(envs), 3), at rest."""

    def step(self, push_counts: np.ndarray) -> DynamicsStep:
        """Advance every box one step under (B, 6) agents per region."""

    def keep(self, envs: np.ndarray) -> None:
        """Keep only the boxes of `envs` (indices, in that order); B becomes len(envs)."""


class KinematicDynamics:
    """The paper's simplified model (Sec. 4.2, box dynamics).

    The summed pushes give a translation in the box frame, rotated to the
    world by the angle at the start of the step, and the summed torque a
    rotation. The box always reaches its expected end pose, through any
    contact [paper]; contact is tested along the whole swept motion.
    """

    def __init__(self, layout: Layout, n_envs: int) -> None:
        self.layout = layout
        self.effects = push_effects(layout)  # (6, 3) per push: dx, dy [px, box frame], dtheta [deg]
        self.poses = np.tile(np.asarray(layout.start_pose, dtype=np.float64), (n_envs, 1))

    def reset(self, poses: np.ndarray, envs: np.ndarray | None = None) -> None:
        # A new array, so poses handed out by an earlier step stay as they were.
        new = np.array(self.poses if envs is not None else poses, dtype=np.float64)
        if envs is not None:
            new[envs] = poses
        self.poses = new.reshape(self.poses.shape)

    def keep(self, envs: np.ndarray) -> None:
        self.poses = self.poses[envs]

    def step(self, push_counts: np.ndarray) -> DynamicsStep:
        # (B, 3) summed force and torque effects; an elementwise sum, not a
        # BLAS product, so the bits do not depend on the batch size.
        motion = (push_counts[:, :, None] * self.effects).sum(axis=1)
        rad = np.deg2rad(self.poses[:, 2])
        cos, sin = np.cos(rad), np.sin(rad)
        world = np.empty_like(motion)  # translation rotated to the world, turn unchanged
        world[:, 0] = cos * motion[:, 0] - sin * motion[:, 1]
        world[:, 1] = sin * motion[:, 0] + cos * motion[:, 1]
        world[:, 2] = motion[:, 2]
        obstacle, wall = swept_contact(self.layout, self.poses, world)
        poses = self.poses + world
        poses[:, 2] %= 360.0
        self.poses = poses
        return DynamicsStep(poses, obstacle, wall)


def make_dynamics(physics: str, layout: Layout, n_envs: int) -> Dynamics:
    """The backend named `physics` for `n_envs` boxes."""
    if physics == "kinematic":
        return KinematicDynamics(layout, n_envs)
    if physics == "pymunk":
        from sim.pymunk_dynamics import PymunkDynamics  # imports this module

        return PymunkDynamics(layout, n_envs)
    raise ValueError(f"physics: expected 'kinematic' or 'pymunk', got {physics!r}")
