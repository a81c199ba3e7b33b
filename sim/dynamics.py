"""The seam between the env and a physics backend, the kinematic backend of the paper, and momentum.

A backend owns the box poses (and velocities) of B envs. `step` takes how
many agents push from each region and returns the new poses and what the
box touched. Nothing above this module knows which backend runs.

Momentum (`momentum`, docs/momentum.md). A step lasts T = N dt [s], the
layout's `pymunk_substeps` N of `pymunk_dt`; the pushes of a step add their
velocity to what the box still has, then ground friction acts for the step.
Both backends integrate as pymunk does, per substep x += v dt, then friction
on v, so the kinematic backend's closed forms are sums over those N substeps:
- "none" [paper]: every step starts and ends at rest; a step moves the box
  by the summed push table (5 px / 10 deg per push).
- "viscous": v *= k per substep (k^N = `viscous_speed_left` = f), linear and
  angular alike. A step moves v0 * dt (1 - f) / (1 - k) and leaves f * v0.
- "coulomb": friction of constant magnitude mu m g: the speed falls by a
  fixed q per substep until it stops, s_i = max(s0 - i q, 0), and the spin
  by its own fixed loss (the matching friction torque); the direction of the
  velocity stays. A step moves dt * sum_i s_i = dt (K s0 - q K (K - 1) / 2),
  K = min(N, ceil(s0 / q)) moving substeps, and leaves max(s0 - N q, 0).
Calibration [paper]: from rest, two pushes move the box 10 px and two corner
pushes turn it 20 deg in the first step, under every model; the speed they
leave at its end is the layout's `*_speed_left` [assumed]. So a push gives
the velocity gain * (5 px, 10 deg), gain [1/s] = 1 / (per-unit travel of
that first step), and Coulomb friction removes q = (1 - f) * 2 * gain *
(5 px, 10 deg) / N per substep. Viscous friction is linear in the velocity
(pushes superpose: 4 pushes glide twice as far as 2); Coulomb friction is
not (4 pushes glide more than twice as far).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from sim.agent_bodies import swept_agent_contact
from sim.geometry import swept_contact
from sim.layout import Layout
from sim.regions import push_effects, summed_effects

ON_CONTACT = ("terminate", "continue")
MOMENTUM = ("none", "viscous", "coulomb")


class DynamicsStep(NamedTuple):
    poses: np.ndarray  # (B, 3) x [px], y [px], theta [deg] in [0, 360)
    obstacle_contact: np.ndarray  # (B,) bool, touched the obstacle during the step
    wall_contact: np.ndarray  # (B,) bool, touched a wall during the step


class Dynamics(Protocol):
    poses: np.ndarray
    # (B, 3) world velocity the box carries into the next step: vx, vy [px/s],
    # spin [deg/s]; zero under momentum="none".
    velocities: np.ndarray

    def reset(self, poses: np.ndarray, envs: np.ndarray | None = None) -> None:
        """Place the boxes of `envs` (all when None) at `poses` (len(envs), 3), at rest."""

    def step(self, push_counts: np.ndarray) -> DynamicsStep:
        """Advance every box one step under (B, 6) agents per region."""

    def keep(self, envs: np.ndarray) -> None:
        """Keep only the boxes of `envs` (indices, in that order); B becomes len(envs)."""


@dataclass(frozen=True)
class GroundFriction:
    """One momentum model's calibrated constants (module docstring); both backends use them."""

    model: str  # "viscous" or "coulomb"
    dt: float  # [s] one substep
    substeps: int  # N substeps in a step
    gain: float  # [1/s] a push of effect (dx [px], dtheta [deg]) gives velocity gain * effect
    keep: float  # viscous: fraction of velocity kept per substep (1 under coulomb)
    speed_loss: float  # coulomb: [px/s] speed friction removes per substep (0 under viscous)
    spin_loss: float  # coulomb: [deg/s] spin the friction torque removes per substep

    @property
    def duration(self) -> float:
        """[s] one step."""
        return self.dt * self.substeps

    @property
    def viscous_travel(self) -> float:
        """[s] viscous: distance [px] a step covers per unit of start velocity [px/s]."""
        return self.dt * (1.0 - self.keep**self.substeps) / (1.0 - self.keep)

    def glide(self, speed: np.ndarray, loss: float) -> tuple[np.ndarray, np.ndarray]:
        """Coulomb: (distance, end speed) of one step from speeds `speed` >= 0 losing `loss` per substep.

        The closed form of dt * sum_i max(s0 - i q, 0) over the N substeps
        (module docstring); with loss 0 the speed is kept.
        """
        n = self.substeps
        if loss == 0.0:
            return speed * self.duration, speed
        moving = np.minimum(np.ceil(speed / loss), n)
        distance = self.dt * (moving * speed - loss * moving * (moving - 1.0) / 2.0)
        return distance, np.maximum(speed - n * loss, 0.0)


def ground_friction(layout: Layout, model: str) -> GroundFriction:
    """The calibrated friction of `model` ("viscous" or "coulomb") in `layout` (module docstring)."""
    dt, n = layout.pymunk_dt, layout.pymunk_substeps
    if model == "viscous":
        keep = layout.viscous_speed_left ** (1.0 / n)
        travel = dt * (1.0 - layout.viscous_speed_left) / (1.0 - keep)
        return GroundFriction(model, dt, n, 1.0 / travel, keep, 0.0, 0.0)
    if model == "coulomb":
        # From rest, two pushes give s0 = 2 gain e; the box still moves at the
        # end (f > 0), so all N substeps count: dt (N s0 - q N (N - 1) / 2) =
        # 2 e with q = (1 - f) s0 / N, i.e. gain = 1 / (T (1 - (1 - f)(N - 1) / (2 N))).
        lost = 1.0 - layout.coulomb_speed_left
        gain = 1.0 / (dt * n * (1.0 - lost * (n - 1) / (2.0 * n)))
        speed_loss = lost * 2.0 * layout.push_distance * gain / n
        spin_loss = lost * 2.0 * layout.push_rotation * gain / n
        return GroundFriction(model, dt, n, gain, 1.0, speed_loss, spin_loss)
    raise ValueError(f"momentum: expected one of {MOMENTUM}, got {model!r}")


def validate_momentum(momentum: object) -> str:
    """`momentum` if it names a model of MOMENTUM, else a ValueError naming the setting."""
    if momentum not in MOMENTUM:
        raise ValueError(f"momentum: expected one of {MOMENTUM}, got {momentum!r}")
    return str(momentum)


def check_finite(poses: np.ndarray, velocities: np.ndarray, before: np.ndarray,
                 push_counts: np.ndarray) -> None:
    """A FloatingPointError naming the first env whose pose or velocity is not finite."""
    bad = ~(np.isfinite(poses).all(axis=1) & np.isfinite(velocities).all(axis=1))
    if bad.any():
        env = int(np.flatnonzero(bad)[0])
        raise FloatingPointError(
            f"momentum: the box of env {env} reached a non-finite pose {poses[env].tolist()} or "
            f"velocity {velocities[env].tolist()} from pose {before[env].tolist()} with "
            f"push_counts {push_counts[env].tolist()}")


def clearance(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (...,) gap [px] between the box and the nearest of the obstacle and the walls.

    Negative where the box overlaps one: minus the depth of the deepest overlap.
    """
    poses = np.asarray(poses, dtype=np.float64)
    rad = np.deg2rad(poses[..., 2])
    return box_clearance(layout, poses[..., 0], poses[..., 1], np.cos(rad), np.sin(rad))


def box_clearance(layout: Layout, x: np.ndarray, y: np.ndarray, cos: np.ndarray,
                  sin: np.ndarray) -> np.ndarray:
    """`clearance` of boxes at (x, y) [px] whose x axis is (cos, sin)."""
    dx, dy = layout.obstacle_x - x, layout.obstacle_y - y
    # Obstacle centre in the box frame, and its signed distance to the rectangle.
    out_x = np.abs(cos * dx + sin * dy) - layout.half_width
    out_y = np.abs(cos * dy - sin * dx) - layout.half_length
    outside = np.hypot(np.maximum(out_x, 0.0), np.maximum(out_y, 0.0))
    gap = outside + np.minimum(np.maximum(out_x, out_y), 0.0) - layout.obstacle_radius
    abs_cos, abs_sin = np.abs(cos), np.abs(sin)
    for wall in layout.walls:
        if wall == "left":
            gap = np.minimum(gap, x - (layout.half_width * abs_cos + layout.half_length * abs_sin))
        else:
            ext_y = layout.half_width * abs_sin + layout.half_length * abs_cos
            gap = np.minimum(gap, layout.arena_height - (y + ext_y) if wall == "top" else y - ext_y)
    return gap


class KinematicDynamics:
    """The paper's simplified model (Sec. 4.2, box dynamics).

    The summed pushes give a translation in the box frame, rotated to the
    world by the angle at the start of the step, and the summed torque a
    rotation. The box always reaches its expected end pose, through any
    contact [paper]; contact is tested along the whole swept motion.
    """

    def __init__(self, layout: Layout, n_envs: int, momentum: str = "none") -> None:
        self.layout = layout
        self.effects = push_effects(layout)  # (6, 3) per push: dx, dy [px, box frame], dtheta [deg]
        self.poses = np.tile(np.asarray(layout.start_pose, dtype=np.float64), (n_envs, 1))
        self.momentum = validate_momentum(momentum)
        self.friction = None if momentum == "none" else ground_friction(layout, momentum)
        self.velocities = np.zeros((n_envs, 3))
        self._reach = math.hypot(layout.half_width, layout.half_length)  # centre to corner [px]
        if layout.agent_size > 0 and momentum == "coulomb":
            # Coulomb steps follow a polyline, not the chord that the agents' sweep samples.
            raise ValueError("layout.agent_size: agent bodies are modelled with momentum 'none' or "
                             f"'viscous', got momentum {momentum!r}")

    def reset(self, poses: np.ndarray, envs: np.ndarray | None = None) -> None:
        # A new array, so poses handed out by an earlier step stay as they were.
        new = np.array(self.poses if envs is not None else poses, dtype=np.float64)
        velocities = np.zeros_like(self.velocities)
        if envs is not None:
            new[envs] = poses
            velocities = self.velocities.copy()
            velocities[envs] = 0.0  # a reset box is at rest
        self.poses = new.reshape(self.poses.shape)
        self.velocities = velocities

    def keep(self, envs: np.ndarray) -> None:
        self.poses = self.poses[envs]
        self.velocities = self.velocities[envs]

    def step(self, push_counts: np.ndarray) -> DynamicsStep:
        motion = summed_effects(push_counts, self.effects)  # (B, 3) summed pushes
        rad = np.deg2rad(self.poses[:, 2])
        cos, sin = np.cos(rad), np.sin(rad)
        world = np.empty_like(motion)  # translation rotated to the world, turn unchanged
        world[:, 0] = cos * motion[:, 0] - sin * motion[:, 1]
        world[:, 1] = sin * motion[:, 0] + cos * motion[:, 1]
        world[:, 2] = motion[:, 2]
        if self.friction is not None:
            return self._glide(world, push_counts)
        obstacle, wall = self._swept_contact(world, push_counts)
        poses = self.poses + world
        poses[:, 2] %= 360.0
        self.poses = poses
        return DynamicsStep(poses, obstacle, wall)

    def _swept_contact(self, motion: np.ndarray, push_counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Contact of the box, and with agent bodies (layout.agent_size > 0) of its pushing
        agents, along the straight chord `motion` (B, 3) from the current poses."""
        obstacle, wall = swept_contact(self.layout, self.poses, motion)
        if self.layout.agent_size > 0:
            agent_obstacle, agent_wall = swept_agent_contact(self.layout, self.poses, motion, push_counts,
                                                             clearance(self.layout, self.poses))
            obstacle, wall = obstacle | agent_obstacle, wall | agent_wall
        return obstacle, wall

    def _glide(self, pushes: np.ndarray, push_counts: np.ndarray) -> DynamicsStep:
        """One momentum step: the pushes' table effects `pushes` (B, 3) (world frame) add their
        velocity to the carried one, then ground friction acts for the step (module docstring)."""
        f = self.friction
        start = self.velocities + pushes * f.gain  # (B, 3) [px/s, px/s, deg/s]
        check_finite(self.poses, start, self.poses, push_counts)
        if f.model == "viscous":
            # Translation and turn both scale with the same sum of k^i, so the
            # box follows the straight chord in (x, y, theta): swept exactly.
            motion = start * f.viscous_travel
            end = start * f.keep**f.substeps
            obstacle, wall = self._swept_contact(motion, push_counts)
        else:
            speed = np.hypot(start[:, 0], start[:, 1])
            direction = start[:, :2] / np.where(speed > 0.0, speed, 1.0)[:, None]
            turning = np.sign(start[:, 2])
            distance, end_speed = f.glide(speed, f.speed_loss)
            turn, end_spin = f.glide(np.abs(start[:, 2]), f.spin_loss)
            motion = np.column_stack([direction * distance[:, None], turning * turn])
            end = np.column_stack([direction * end_speed[:, None], turning * end_spin])
            obstacle, wall = self._coulomb_contact(start, motion)
        poses = self.poses + motion
        poses[:, 2] %= 360.0
        check_finite(poses, end, self.poses, push_counts)
        self.poses, self.velocities = poses, end
        return DynamicsStep(poses, obstacle, wall)

    def _coulomb_contact(self, start: np.ndarray, motion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Swept contact of Coulomb steps with start velocities `start` and net `motion` (B, 3).

        Speed and spin fall at their own rates, so the path in (x, y, theta)
        is no straight chord. A box whose clearance exceeds the farthest any
        point can move (distance + |turn| * half diagonal) touches nothing;
        the others are swept along the polyline of their N substeps, each
        straight in (x, y, theta) as pymunk moves the box.
        """
        layout, f = self.layout, self.friction
        obstacle = np.zeros(len(motion), dtype=bool)
        wall = np.zeros_like(obstacle)
        reach = np.hypot(motion[:, 0], motion[:, 1]) + np.abs(np.deg2rad(motion[:, 2])) * self._reach
        near = np.flatnonzero(clearance(layout, self.poses) <= reach)
        if near.size == 0:
            return obstacle, wall
        i = np.arange(f.substeps)
        speed = np.hypot(start[near, 0], start[near, 1])
        spin = np.abs(start[near, 2])
        # (E, N) displacement per substep, s_i dt, along the velocity and the spin direction.
        ds = np.maximum(speed[:, None] - i * f.speed_loss, 0.0) * f.dt
        dth = np.maximum(spin[:, None] - i * f.spin_loss, 0.0) * f.dt
        direction = start[near, :2] / np.where(speed > 0.0, speed, 1.0)[:, None]
        seg = np.stack([direction[:, None, 0] * ds, direction[:, None, 1] * ds,
                        np.sign(start[near, 2])[:, None] * dth], axis=-1)  # (E, N, 3)
        seg_start = self.poses[near, None, :] + np.cumsum(seg, axis=1) - seg
        # Substeps after the box stopped add nothing but their cost; the first always counts.
        moving = (seg != 0.0).any(axis=-1)
        moving[:, 0] = True
        hit_obstacle, hit_wall = np.zeros_like(moving), np.zeros_like(moving)
        hit_obstacle[moving], hit_wall[moving] = swept_contact(layout, seg_start[moving], seg[moving])
        obstacle[near], wall[near] = hit_obstacle.any(axis=1), hit_wall.any(axis=1)
        return obstacle, wall


def make_dynamics(physics: str, layout: Layout, n_envs: int, momentum: str = "none") -> Dynamics:
    """The backend named `physics` for `n_envs` boxes under the ground friction `momentum`."""
    validate_momentum(momentum)
    if physics == "kinematic":
        return KinematicDynamics(layout, n_envs, momentum)
    if physics == "pymunk":
        from sim.pymunk_dynamics import PymunkDynamics  # imports this module

        return PymunkDynamics(layout, n_envs, momentum)
    raise ValueError(f"physics: expected 'kinematic' or 'pymunk', got {physics!r}")
