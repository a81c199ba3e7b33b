"""One env's step in plain Python floats: the scalar fast path of BoxPushingEnv (issue 12).

SB3, SuperSuit and TorchRL step `sim.env.BoxPushingEnv` one env at a time. Its batched core,
`sim.batched.BatchedBoxPushing` with B = 1, spends a step on some hundred numpy calls over
arrays of one box, about 200 us; the same arithmetic on Python floats takes a tenth of that.

The results are equal bit for bit, not just close: the observation (the same float32 cast),
the reward, the pose, the flags. Every formula below repeats the vectorised code's
floating-point operations in the same order (sim.dynamics.KinematicDynamics.step,
sim.geometry.swept_contact and reached_goal, sim.sensors.observe, sim.rewards.reward_terms and
total_reward, in the order sim.batched.BatchedBoxPushing.step gives them). math's sin, cos,
sqrt, radians, degrees and floor give numpy's float64 bits; atan2, hypot, arcsin and arccos are
numpy's own called on Python floats, since their math versions round differently (numpy's
arctan2 is its own SIMD code: math.atan2 differs in the last bit for about 8 % of arguments).
tests/test_scalar_step.py proves the equality: the hand-computed SPEC steps and 10,000 random
steps over several team sizes and layouts give the same bits on both paths.

It covers the settings of `supports`: kinematic physics, momentum "none" (the box at rest
between steps, so the pose is the whole state), point agents (layout.agent_size 0) and no
observed velocity; BoxPushingEnv steps the batched core otherwise. The swept contact test that
the chord bound cannot decide (its dense sampling, rare) is sim.geometry.swept_contact itself,
called for this one box.
"""

from __future__ import annotations

import math
from math import cos, degrees, floor, radians, sin, sqrt
from typing import NamedTuple

import numpy as np

from sim.geometry import swept_contact
from sim.layout import Layout
from sim.regions import N_ACTIONS, push_effects
from sim.rewards import reward_weights
from sim.sensors import N_SECTORS, SECTOR_DEG, _wall_segments, observation_size

# A sector mask (bit k: sector k, sim.sensors) -> its bits s1..s8 as floats, for the observation.
SECTOR_BITS = tuple([float(mask >> k & 1) for k in range(N_SECTORS)] for mask in range(1 << N_SECTORS))
FULL_MASK = (1 << N_SECTORS) - 1


class ScalarStep(NamedTuple):
    """sim.batched.BatchStep of one env without auto-reset, in Python values."""

    obs: np.ndarray  # (D,) float32
    reward: float  # shared reward, eq. (10)
    terminated: bool
    truncated: bool
    pose: tuple[float, float, float]  # the pose the step reached
    contact: bool
    success: bool
    reward_terms: tuple[float, float, float, float]  # unweighted R_dis, R_rot, R_col, R_goal
    steps: int  # steps taken in the episode, this one included
    obstacle_contact: bool
    wall_contact: bool


def supports(physics: str, momentum: str, layout: Layout, observe_velocity: bool) -> bool:
    """Whether ScalarBoxPushing computes the step of these settings (module docstring)."""
    return (physics == "kinematic" and momentum == "none" and layout.agent_size == 0
            and not observe_velocity)


def _atan2(y: float, x: float) -> float:
    """numpy's arctan2, which differs from math.atan2 in the last bit for some 8 % of arguments."""
    return float(np.arctan2(y, x))


def _hypot(a: float, b: float) -> float:
    """numpy's (libm's) hypot, which is exactly the other side's magnitude where one side is 0."""
    if a == 0.0:
        return abs(b)
    if b == 0.0:
        return abs(a)
    return float(np.hypot(a, b))


class ScalarBoxPushing:
    """The step of one env under `supports`' settings, from a pose and a step count."""

    def __init__(self, layout: Layout, on_contact: str, angle_encoding: str) -> None:
        observation_size(angle_encoding)  # which names a bad encoding
        self.layout = layout
        self.terminate_on_contact = on_contact == "terminate"
        self.sincos = angle_encoding == "sincos"
        # (6 x 3) push effects, row by row: dx, dy [px, box frame], dtheta [deg] (sim.regions).
        self.effects = tuple(push_effects(layout).ravel().tolist())
        self.half_width, self.half_length = float(layout.half_width), float(layout.half_length)
        # Derived constants by the vectorised code's own Python expressions, so of its bits.
        self.reach = math.hypot(layout.half_width, layout.half_length)  # centre to corner [px]
        self.near_obstacle2 = float((layout.obstacle_radius + self.reach) ** 2)
        self.safe_distance = float(layout.obstacle_radius * (1 + 1e-12))
        self.range2 = float(layout.sensor_range**2)
        self.radius2 = float(layout.obstacle_radius**2)
        self.walls = tuple(layout.walls)
        segments = _wall_segments(layout)
        if not (layout.walls and layout.walls_sensed):
            segments = segments[:0]
        dx, dy = (segments[:, 1] - segments[:, 0]).T
        # Per sensed wall: start point, direction (dx, dy) and dx * dx + dy * dy (sim.sensors).
        self.sensed_walls = tuple(zip(segments[:, 0, 0].tolist(), segments[:, 0, 1].tolist(),
                                      dx.tolist(), dy.tolist(), (dx * dx + dy * dy).tolist()))
        self.weights = tuple(reward_weights(layout).tolist())
        # The last pose a step reached and its goal distance and angle, which the next step
        # starts from: a step then computes those of its end pose only.
        self._reached: tuple[tuple[float, float, float], float, float] | None = None

    def step(self, pose: tuple[float, float, float], steps: int, actions: list[int]) -> ScalarStep:
        """One step from `pose` after `steps` steps of the episode, each agent's action an int
        in 0..5 (a1..a6) that the caller has checked."""
        lay = self.layout
        x, y, theta = pose
        counts = [0] * N_ACTIONS  # agents per region (sim.regions.action_counts)
        for action in actions:
            counts[action] += 1
        c0, c1, c2, c3, c4, c5 = counts
        (e00, e01, e02, e10, e11, e12, e20, e21, e22,
         e30, e31, e32, e40, e41, e42, e50, e51, e52) = self.effects
        # Summed effects, added region by region as numpy's reduction does (sim.dynamics).
        push_x = c0 * e00 + c1 * e10 + c2 * e20 + c3 * e30 + c4 * e40 + c5 * e50
        push_y = c0 * e01 + c1 * e11 + c2 * e21 + c3 * e31 + c4 * e41 + c5 * e51
        turn = c0 * e02 + c1 * e12 + c2 * e22 + c3 * e32 + c4 * e42 + c5 * e52
        rad = radians(theta)
        cos_t, sin_t = cos(rad), sin(rad)
        dx = cos_t * push_x - sin_t * push_y  # the translation rotated to the world
        dy = sin_t * push_x + cos_t * push_y
        obstacle, wall = self._swept_contact(x, y, theta, abs(cos_t), abs(sin_t), dx, dy, turn)
        nx, ny, ntheta = x + dx, y + dy, (theta + turn) % 360.0
        contact = obstacle or wall
        rad = radians(ntheta)
        cos_n, sin_n = cos(rad), sin(rad)
        # A corner on the goal line with no collision in the step (sim.geometry.reached_goal).
        reached = nx + (self.half_width * abs(cos_n) + self.half_length * abs(sin_n)) >= lay.goal_x
        success = reached and not contact
        steps += 1
        terminated = success or (contact and self.terminate_on_contact)
        truncated = not terminated and steps >= lay.max_steps
        # Eqs. (6)-(9), sim.rewards.reward_terms.
        if self._reached is not None and self._reached[0] is pose:
            _, distance_old, alpha_old = self._reached
        else:
            distance_old, alpha_old = self._goal_distance_and_angle(x, y, theta)
        new_pose = (nx, ny, ntheta)
        distance, alpha = self._goal_distance_and_angle(nx, ny, ntheta)
        self._reached = new_pose, distance, alpha
        r_dis = (distance_old - distance) * lay.distance_coef  # eq. (6)
        r_rot = cos(radians(alpha - alpha_old)) - lay.rotation_offset  # eq. (7)
        r_col = float(lay.collision_reward) if contact else 0.0  # eq. (8)
        r_goal = float(lay.goal_reward) if success else 0.0  # eq. (9)
        w_dis, w_rot, w_col, w_goal = self.weights
        reward = r_dis * w_dis + r_rot * w_rot + r_col * w_col + r_goal * w_goal  # eq. (10)
        # The observation of the pose reached (sim.sensors.observe): s1..s8, then s9 (eq. 5)
        # or (sin, cos) of the same goal angle.
        mask = self._sector_mask(nx, ny, ntheta)
        if self.sincos:
            rad = radians(alpha)
            angle = [sin(rad), cos(rad)]
        else:
            angle = [alpha / 180.0 - 1.0]
        obs = np.array(SECTOR_BITS[mask] + angle, dtype=np.float32)
        return ScalarStep(obs, reward, terminated, truncated, new_pose, contact, success,
                          (r_dis, r_rot, r_col, r_goal), steps, obstacle, wall)

    def _goal_distance_and_angle(self, x: float, y: float, theta: float) -> tuple[float, float]:
        """The box centre's distance to the goal [px] (eq. 6) and the goal angle [deg] in
        [0, 360) (sim.sensors.goal_angle, eqs. 5 and 7)."""
        lay = self.layout
        to_goal = _atan2(lay.goal_y - y, lay.goal_x - x)
        return _hypot(x - lay.goal_x, y - lay.goal_y), (theta - degrees(to_goal)) % 360.0

    def _swept_contact(self, x: float, y: float, theta: float, abs_cos: float, abs_sin: float,
                       dx: float, dy: float, turn: float) -> tuple[bool, bool]:
        """sim.geometry.swept_contact of the box at (x, y, theta), |cos|, |sin| of theta, moving
        by (dx, dy, turn): (obstacle, wall)."""
        lay = self.layout
        hw, hl, reach = self.half_width, self.half_length, self.reach
        ex, ey, etheta = x + dx, y + dy, theta + turn
        phi = radians(turn)
        travel2 = dx * dx + dy * dy
        # Walls: the nearest gap at the two ends, against the bulge of a turning corner.
        bend = phi * phi / 8.0
        bulge = reach * (bend if bend < 2.0 else 2.0)
        nearest = math.inf
        if self.walls:
            rad = radians(etheta)
            end_cos, end_sin = abs(cos(rad)), abs(sin(rad))
            for wall in self.walls:  # sim.geometry.wall_clearance at the start, then the end
                if wall == "top":
                    gaps = (lay.arena_height - (y + (hw * abs_sin + hl * abs_cos)),
                            lay.arena_height - (ey + (hw * end_sin + hl * end_cos)))
                elif wall == "bottom":
                    gaps = (y - (hw * abs_sin + hl * abs_cos), ey - (hw * end_sin + hl * end_cos))
                else:
                    gaps = (x - (hw * abs_cos + hl * abs_sin), ex - (hw * end_cos + hl * end_sin))
                nearest = min(nearest, *gaps)
        wall = nearest <= 0.0
        wall_maybe = not wall and nearest <= bulge
        # Obstacle, broad phase: its distance to the path of the box centre.
        ox, oy = lay.obstacle_x - x, lay.obstacle_y - y
        t = (ox * dx + oy * dy) / (travel2 if travel2 > 1e-12 else 1e-12)
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        gx, gy = ox - t * dx, oy - t * dy
        obstacle = obstacle_maybe = False
        if gx * gx + gy * gy <= self.near_obstacle2:
            r = lay.obstacle_radius
            q0 = self._obstacle_in_box_frame(x, y, theta)
            q1 = self._obstacle_in_box_frame(ex, ey, etheta)
            ax, ay = ox - dx, oy - dy
            far = sqrt(max(ox * ox + oy * oy, ax * ax + ay * ay))
            stray = (phi * phi * far + 2 * abs(phi) * sqrt(travel2)) / 8.0
            at_ends = min(self._rect_distance(*q0), self._rect_distance(*q1))
            obstacle = at_ends <= r
            if not obstacle:
                chord = segment_rect_distance(hw, hl, *q0, *q1, at_ends)
                obstacle = stray == 0.0 and chord <= r
                obstacle_maybe = not obstacle and chord - stray <= r
        if obstacle_maybe or wall_maybe:  # the dense sampling: the vectorised test of this box
            hit_obstacle, hit_wall = swept_contact(lay, np.array([[x, y, theta]]),
                                                   np.array([[dx, dy, turn]]))
            return bool(hit_obstacle[0]), bool(hit_wall[0])
        return obstacle, wall

    def _obstacle_in_box_frame(self, x: float, y: float, theta: float) -> tuple[float, float]:
        rad = radians(theta)
        c, s = cos(rad), sin(rad)
        dx, dy = self.layout.obstacle_x - x, self.layout.obstacle_y - y
        return c * dx + s * dy, c * dy - s * dx

    def _rect_distance(self, qx: float, qy: float) -> float:
        """Distance from the box-frame point (qx, qy) to the box rectangle; 0 inside [px]."""
        out_x, out_y = abs(qx) - self.half_width, abs(qy) - self.half_length
        return _hypot(out_x if out_x > 0.0 else 0.0, out_y if out_y > 0.0 else 0.0)

    def _sector_mask(self, x: float, y: float, theta: float) -> int:
        """sim.sensors.sector_bits of the pose as an int mask, bit k = sector k (Fig. 3)."""
        lay = self.layout
        r = lay.obstacle_radius
        dx, dy = lay.obstacle_x - x, lay.obstacle_y - y
        d = _hypot(dx, dy)
        mask = 0
        if d - r < lay.sensor_range:  # the obstacle disc in range
            safe_d = d if d > self.safe_distance else self.safe_distance
            # Half-width: the tangent lines when the tangent points lie in range,
            # else the intersection points of the obstacle and the sensor circles.
            if self.range2 >= safe_d * safe_d - self.radius2:
                ratio = r / safe_d
                half = degrees(float(np.arcsin(ratio if ratio < 1.0 else 1.0)))
            else:
                cos_cut = (safe_d * safe_d + self.range2 - self.radius2) / (2 * safe_d * lay.sensor_range)
                cos_cut = -1.0 if cos_cut < -1.0 else (1.0 if cos_cut > 1.0 else cos_cut)
                half = degrees(float(np.arccos(cos_cut)))
            start = degrees(_atan2(dy, dx)) - theta - half
            mask = interval_mask(start, 360.0 if d <= r else 2 * half)
        for sx, sy, wdx, wdy, qa in self.sensed_walls:  # sim.sensors._wall_intervals
            ax, ay = sx - x, sy - y
            qb = ax * wdx + ay * wdy
            disc = qb * qb - qa * (ax * ax + ay * ay - self.range2)
            if not disc > 0:
                continue
            root = sqrt(disc)
            t_lo, t_hi = (-qb - root) / qa, (-qb + root) / qa
            t_lo = 0.0 if t_lo < 0.0 else (1.0 if t_lo > 1.0 else t_lo)
            t_hi = 0.0 if t_hi < 0.0 else (1.0 if t_hi > 1.0 else t_hi)
            if not t_lo < t_hi:
                continue
            lo_x, lo_y = ax + t_lo * wdx, ay + t_lo * wdy
            hi_x, hi_y = ax + t_hi * wdx, ay + t_hi * wdy
            # Signed angle from the near end to the far end, the short way round.
            sweep = _atan2(lo_x * hi_y - lo_y * hi_x, lo_x * hi_x + lo_y * hi_y)
            start = _atan2(lo_y, lo_x) + (sweep if sweep <= 0.0 else 0.0)
            mask |= interval_mask(degrees(start) - theta, degrees(abs(sweep)))
        return mask


def segment_rect_distance(half_width: float, half_length: float, x0: float, y0: float, x1: float,
                          y1: float, ends: float) -> float:
    """sim.geometry._segment_rect_distance of the box-frame segment (x0, y0) -> (x1, y1), whose
    end points lie `ends` px from the rectangle: 0 if it enters it, else the nearer of `ends`
    and the corners' distance to the segment. Plain floats, so sim.numba_step compiles this
    very function."""
    dx, dy = x1 - x0, y1 - y0
    t_in, t_out = -math.inf, math.inf  # Liang-Barsky clipping, slab by slab
    for q, d, half in ((x0, dx, half_width), (y0, dy, half_length)):
        if d == 0.0:
            if abs(q) > half:
                t_in, t_out = math.inf, -math.inf
            continue
        t1, t2 = (-half - q) / d, (half - q) / d
        t_in, t_out = max(t_in, min(t1, t2)), min(t_out, max(t1, t2))
    if max(t_in, 0.0) <= min(t_out, 1.0):
        return 0.0
    len2 = dx * dx + dy * dy
    len2 = len2 if len2 > 1e-300 else 1e-300
    nearest = ends
    for cx, cy in ((half_width, half_length), (-half_width, half_length),
                   (-half_width, -half_length), (half_width, -half_length)):
        rx, ry = cx - x0, cy - y0
        t = (rx * dx + ry * dy) / len2
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        vx, vy = rx - t * dx, ry - t * dy
        nearest = min(nearest, sqrt(vx * vx + vy * vy))
    return nearest


def interval_mask(start: float, width: float) -> int:
    """sim.sensors._sector_masks of one visible bearing interval [start, start + width] [deg]
    (sim.numba_step compiles this function too)."""
    first = floor(start / SECTOR_DEG)
    span = floor((start + width) / SECTOR_DEG) - first
    run = (1 << (min(span, N_SECTORS - 1) + 1)) - 1  # span + 1 consecutive sectors
    first %= N_SECTORS
    return ((run << first) | (run >> (N_SECTORS - first))) & FULL_MASK
