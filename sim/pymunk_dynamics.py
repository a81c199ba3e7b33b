"""The rigid-body backend: the box as a pymunk body among a static obstacle and walls.

Each env owns one `pymunk.Space`, built afresh on every reset and stepped
single-threaded: the box is a dynamic 60 x 150 px polygon, the obstacle a
static circle, the walls static segments. A step gives the resting box the
impulses of the agents' pushes, each at its region's contact point in its
push direction (sim.regions), then integrates `pymunk_substeps` substeps of
`pymunk_dt` [s]. Viscous ground friction (the space's damping) slows the box
to `pymunk_rest_fraction` of its push velocity by the end of the step, and
static friction then holds it at rest (the velocity left is removed), so
every step starts and ends at rest. Contacts are real: the box stops at, or
slides along, the obstacle and the walls. Collision handlers on the
box-obstacle and box-wall pairs report every step in which they touch.

Calibration (analytic, `calibrate`). Pymunk integrates a substep as
x += v dt, then v *= damping^dt, so a box given velocity v0 at rest travels
v0 * dt * (1 - k^N) / (1 - k) in N substeps, k = damping^dt. Viscous
friction is linear in the velocity, so pushes superpose exactly: the impulse
of one push is chosen to move the box `push_distance` [paper: 5 px], and the
box's moment of inertia to turn it `push_rotation` per push with a moment
arm of half its length [paper: 10 deg at 75 px]. That moment,
m * 75 * 5 / (10 deg in rad) = 2149 m px^2, is 1.2 % below that of a uniform
60 x 150 slab, m (60^2 + 150^2) / 12 = 2175 m px^2. In free space a step
then reproduces the kinematic table to rounding; tests/test_dynamics.py
checks it within 0.5 px and 1 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from sim.dynamics import DynamicsStep
from sim.layout import Layout
from sim.regions import N_ACTIONS, contact_points, push_directions

BOX_MASS = 1.0  # [mass unit]; only impulse / mass matters in free space
# Collision types of the shapes, for the contact handlers.
BOX, OBSTACLE, WALL = 1, 2, 3
# [px] walls are thick: a segment of this radius whose surface lies on the
# arena edge, so a corner cannot cross a zero-width line within a substep.
WALL_RADIUS = 50.0


@dataclass(frozen=True)
class PushCalibration:
    """The pymunk constants that make one push move and turn the box as the paper's table."""

    impulse: float  # [mass px / s] linear impulse of one push
    moment: float  # [mass px^2] moment of inertia of the box (inf: it never turns)
    damping: float  # pymunk Space.damping: fraction of velocity kept per second
    travel: float  # [s] distance [px] the box covers in one step per unit velocity [px/s]


def calibrate(layout: Layout) -> PushCalibration:
    """The impulse, moment and damping of `layout`, derived in closed form (module docstring)."""
    dt, n = layout.pymunk_dt, layout.pymunk_substeps
    damping = layout.pymunk_rest_fraction ** (1.0 / (n * dt))
    keep = damping**dt  # per substep, as pymunk computes it
    travel = dt * (1.0 - keep**n) / (1.0 - keep)
    impulse = BOX_MASS * layout.push_distance / travel
    rotation = math.radians(layout.push_rotation)
    moment = (BOX_MASS * layout.half_length * layout.push_distance / rotation
              if rotation > 0 else math.inf)
    if not (math.isfinite(impulse) and impulse * layout.half_length / moment < math.inf):
        raise ValueError(f"layout.push_distance: the pymunk impulse of a push, {impulse!r}, "
                         f"overflows; expected a push_distance far below {layout.push_distance!r}")
    return PushCalibration(impulse, moment, damping, travel)


def penetration(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (...,) deepest overlap [px] of the box with the obstacle or a wall; 0 if none."""
    poses = np.asarray(poses, dtype=np.float64)
    rad = np.deg2rad(poses[..., 2])
    cos, sin = np.cos(rad), np.sin(rad)
    dx, dy = layout.obstacle_x - poses[..., 0], layout.obstacle_y - poses[..., 1]
    # Obstacle centre in the box frame, and its signed distance to the rectangle.
    q = np.abs(np.stack([cos * dx + sin * dy, cos * dy - sin * dx], axis=-1))
    out = q - np.array([layout.half_width, layout.half_length])
    outside = np.hypot(np.maximum(out[..., 0], 0.0), np.maximum(out[..., 1], 0.0))
    signed = outside + np.minimum(out.max(axis=-1), 0.0)
    deepest = np.maximum(layout.obstacle_radius - signed, 0.0)
    ext_x = layout.half_width * np.abs(cos) + layout.half_length * np.abs(sin)
    ext_y = layout.half_width * np.abs(sin) + layout.half_length * np.abs(cos)
    gaps = {"top": layout.arena_height - (poses[..., 1] + ext_y),
            "bottom": poses[..., 1] - ext_y, "left": poses[..., 0] - ext_x}
    for wall in layout.walls:
        deepest = np.maximum(deepest, -gaps[wall])
    return deepest


class _Scene:
    """One env's space, box body and contact bookkeeping."""

    def __init__(self, layout: Layout, calibration: PushCalibration, pose: np.ndarray) -> None:
        space = pymunk.Space(threaded=False)
        space.damping = calibration.damping
        body = pymunk.Body(BOX_MASS, calibration.moment)
        body.position = (float(pose[0]), float(pose[1]))
        body.angle = math.radians(float(pose[2]))
        box = pymunk.Poly.create_box(body, (layout.box_width, layout.box_length))
        box.collision_type = BOX
        box.friction = layout.pymunk_friction
        space.add(body, box)
        obstacle = pymunk.Circle(space.static_body, layout.obstacle_radius,
                                 (layout.obstacle_x, layout.obstacle_y))
        obstacle.collision_type = OBSTACLE
        shapes = [obstacle]
        w, h, r = layout.arena_width, layout.arena_height, WALL_RADIUS
        reach = math.hypot(layout.box_width, layout.box_length)  # walls run past the corners
        ends = {"top": ((-reach, h + r), (w + reach, h + r)),
                "bottom": ((-reach, -r), (w + reach, -r)),
                "left": ((-r, -reach), (-r, h + reach))}
        for wall in layout.walls:
            segment = pymunk.Segment(space.static_body, *ends[wall], r)
            segment.collision_type = WALL
            shapes.append(segment)
        for shape in shapes:
            shape.friction = 1.0  # the pair's friction is the product: pymunk_friction
        space.add(*shapes)
        # touching: pairs in contact now; touched: contact seen during this step.
        self.touching = {OBSTACLE: 0, WALL: 0}
        self.touched = {OBSTACLE: False, WALL: False}
        for other in (OBSTACLE, WALL):
            space.on_collision(BOX, other, begin=self._begin, separate=self._separate, data=other)
        self.space, self.body = space, body

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, other: int) -> None:
        self.touching[other] += 1
        self.touched[other] = True

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, other: int) -> None:
        self.touching[other] -= 1

    def advance(self, velocity: tuple[float, float], spin: float, dt: float, substeps: int,
                trace: list | None = None) -> tuple[float, float, float, bool, bool, bool]:
        """Push the resting box, integrate one step, bring it to rest.

        Returns x, y [px], angle [rad], whether the velocity stayed finite,
        and whether the box touched the obstacle and a wall. With `trace`,
        appends (x, y, angle [rad]) after every substep (diagnostics).
        """
        body = self.body
        for other, n in self.touching.items():
            self.touched[other] = n > 0
        body.velocity = velocity
        body.angular_velocity = spin
        step = self.space.step
        if trace is None:
            for _ in range(substeps):
                step(dt)
        else:
            for _ in range(substeps):
                step(dt)
                trace.append((*body.position, body.angle))
        vx, vy = body.velocity
        finite = math.isfinite(vx + vy + body.angular_velocity)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
        x, y = body.position
        return x, y, body.angle, finite, self.touched[OBSTACLE], self.touched[WALL]


class PymunkDynamics:
    """B boxes, one pymunk space each, behind the `sim.dynamics.Dynamics` protocol."""

    def __init__(self, layout: Layout, n_envs: int) -> None:
        self.layout = layout
        self.calibration = calibrate(layout)
        c = self.calibration
        points, dirs = contact_points(layout), push_directions()
        # Per push, box frame: linear impulse / mass [px/s] and angular impulse / moment [rad/s].
        self._push_velocity = dirs * (c.impulse / BOX_MASS)
        torque_arm = points[:, 0] * dirs[:, 1] - points[:, 1] * dirs[:, 0]  # z of r x d [px]
        self._push_spin = torque_arm * c.impulse / c.moment
        self.poses = np.tile(np.asarray(layout.start_pose, dtype=np.float64), (n_envs, 1))
        self._scenes = [_Scene(layout, c, pose) for pose in self.poses]
        self._angles = np.deg2rad(self.poses[:, 2])  # [rad] body angles, unwrapped

    def reset(self, poses: np.ndarray, envs: np.ndarray | None = None) -> None:
        poses = np.asarray(poses, dtype=np.float64)
        envs_idx = np.arange(len(self._scenes)) if envs is None else np.asarray(envs)
        if poses.shape != (envs_idx.size, 3) or not np.isfinite(poses).all():
            raise ValueError(f"poses: expected finite (x, y, theta_deg) for each of "
                             f"{envs_idx.size} envs, got {poses.tolist()}")
        new, angles = self.poses.copy(), self._angles.copy()
        for i, pose in zip(envs_idx.tolist(), poses):
            self._scenes[i] = _Scene(self.layout, self.calibration, pose)
            new[i] = pose[0], pose[1], pose[2] % 360.0
            angles[i] = self._scenes[i].body.angle
        self.poses, self._angles = new, angles

    def step(self, push_counts: np.ndarray, trace: list[list] | None = None) -> DynamicsStep:
        """Advance every box one step; `trace` (one list per env) collects substep poses."""
        counts = np.asarray(push_counts)
        n_envs = len(self._scenes)
        if counts.shape != (n_envs, N_ACTIONS) or (counts < 0).any():
            raise ValueError(f"push_counts: expected non-negative counts of shape "
                             f"{(n_envs, N_ACTIONS)}, got {counts.tolist()}")
        # Summed impulses of the step: box-frame velocity, rotated to the world
        # by the angle at the start of the step, and spin. Elementwise sums, so
        # the bits do not depend on the batch size.
        local = (counts[:, :, None] * self._push_velocity).sum(axis=1)
        spin = (counts * self._push_spin).sum(axis=1)
        cos, sin = np.cos(self._angles), np.sin(self._angles)
        vx = (cos * local[:, 0] - sin * local[:, 1]).tolist()
        vy = (sin * local[:, 0] + cos * local[:, 1]).tolist()
        spin = spin.tolist()
        dt, substeps = self.layout.pymunk_dt, self.layout.pymunk_substeps
        rows = [scene.advance((vx[i], vy[i]), spin[i], dt, substeps,
                              None if trace is None else trace[i])
                for i, scene in enumerate(self._scenes)]
        state = np.array(rows, dtype=np.float64)  # (B, 6)
        bad = ~(np.isfinite(state[:, :3]).all(axis=1) & (state[:, 3] > 0))
        if bad.any():
            env = int(np.flatnonzero(bad)[0])
            raise FloatingPointError(
                f"pymunk: the box of env {env} reached a non-finite pose or velocity "
                f"(x, y, angle_rad = {state[env, :3].tolist()}) from pose "
                f"{self.poses[env].tolist()} with push_counts {counts[env].tolist()}")
        self._angles = state[:, 2]
        poses = np.empty((n_envs, 3))
        poses[:, :2] = state[:, :2]
        theta = np.rad2deg(state[:, 2]) % 360.0
        poses[:, 2] = np.where(theta < 360.0, theta, 0.0)  # -1e-17 % 360 rounds to 360
        self.poses = poses
        return DynamicsStep(poses, state[:, 4] > 0, state[:, 5] > 0)
