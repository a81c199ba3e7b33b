"""The batched kinematic step as two Numba kernels, the same bits as numpy's (issue 12).

A grid job's batched env (20 envs) spends about 350 us a step on some two hundred numpy
calls over arrays of 20 boxes; the arithmetic itself is a few microseconds. Here the step
of every env is one pass of compiled loops, in the vectorised code's floating-point
operations and order (sim.dynamics.KinematicDynamics.step, sim.geometry.swept_contact and
reached_goal, sim.sensors.observe, sim.rewards.reward_terms), which sim.scalar_step repeats
on Python floats. LLVM's sin, cos, sqrt, hypot, floor and float % give numpy's float64
bits, but atan2, arcsin and arccos do not (numpy's arctan2 is its own SIMD code: libm's
differs in the last bit for about 8 % of arguments). So a step is

1. `geometry_kernel`: the pushes, the swept contact (the dense sampling included, its
   sample count shared by the batch as sim.geometry's is), the pose reached, success, and
   the arguments of every arctangent and arcsine of the sensors and the goal angle;
2. numpy's own arctan2, arcsin and arccos on those arguments, three calls;
3. `observation_kernel`: the sector bits, the goal angle, the observation and the reward
   terms.

`sim.batched.BatchedBoxPushing` steps this way when numba is installed and `supports`
holds (the settings of sim.scalar_step: kinematic, momentum "none", point agents, no
observed velocity), for any B. tests/test_numba_step.py proves the equality: every field of
every step equal to the numpy step's over random steps with resets, team masks, both
contact modes, both angle encodings and other layouts, the dense sampling exercised.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim.layout import Layout
from sim.regions import N_ACTIONS, push_effects
from sim.rewards import reward_weights
from sim.scalar_step import interval_mask, segment_rect_distance
from sim.sensors import N_SECTORS, _wall_segments

# Indices into the float64 array of layout constants (`StepConstants.geo`). Numba freezes
# module-level ints into the compiled, cached kernels.
HW, HL, REACH, OBS_X, OBS_Y, OBS_R, ARENA_H, GOAL_X, GOAL_Y = range(9)
SENSOR_R, SENSOR_R2, OBS_R2, SAFE_D, NEAR2, RESOLUTION = range(9, 15)
DIST_COEF, ROT_OFFSET, COLLISION, GOAL_REWARD, W_DIS, W_ROT, W_COL, W_GOAL = range(15, 23)
N_GEO = 23
# Walls for the contact test: flags in `walls_present` (B-independent), in this order.
TOP, BOTTOM, LEFT = range(3)
# Rows of the per-box scratch `aux` the first kernel leaves for the second.
AUX_DISTANCE, AUX_TANGENT, AUX_VISIBLE, AUX_GOAL_DISTANCE = range(4)
N_AUX = 4


class StepConstants:
    """A layout's constants, laid out for the kernels, each by the vectorised code's own
    Python expression (so of its bits)."""

    def __init__(self, layout: Layout, angle_encoding: str) -> None:
        reach = math.hypot(layout.half_width, layout.half_length)
        geo = np.zeros(N_GEO)
        geo[[HW, HL, REACH, OBS_X, OBS_Y, OBS_R, ARENA_H, GOAL_X, GOAL_Y]] = (
            layout.half_width, layout.half_length, reach, layout.obstacle_x, layout.obstacle_y,
            layout.obstacle_radius, layout.arena_height, layout.goal_x, layout.goal_y)
        geo[[SENSOR_R, SENSOR_R2, OBS_R2, SAFE_D, NEAR2, RESOLUTION]] = (
            layout.sensor_range, layout.sensor_range**2, layout.obstacle_radius**2,
            layout.obstacle_radius * (1 + 1e-12), (layout.obstacle_radius + reach) ** 2,
            layout.contact_resolution)
        geo[[DIST_COEF, ROT_OFFSET, COLLISION, GOAL_REWARD]] = (
            layout.distance_coef, layout.rotation_offset, layout.collision_reward, layout.goal_reward)
        geo[[W_DIS, W_ROT, W_COL, W_GOAL]] = reward_weights(layout)
        self.geo = geo
        self.effects = push_effects(layout)  # (6, 3)
        self.walls_present = np.array([name in layout.walls for name in ("top", "bottom", "left")])
        segments = _wall_segments(layout) if layout.walls and layout.walls_sensed else np.zeros((0, 2, 2))
        d = segments[:, 1] - segments[:, 0]
        # (F, 5) per sensed wall: start point, direction, and |direction|^2 (sim.sensors).
        self.sensed_walls = np.column_stack([segments[:, 0], d, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]])
        self.sincos = angle_encoding == "sincos"


def step(constants: StepConstants, poses: np.ndarray, actions: np.ndarray, active: np.ndarray,
         before: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, ...]:
    """One step of B boxes at `poses` (B, 3), agents' `actions` (B, n) of which `active` (B, n)
    push, `before` their goal_polar. Returns the pose reached, obstacle and wall contact,
    success, the reward terms (B, 4), the observation (B, D) and the new goal_polar."""
    n_boxes = poses.shape[0]
    n_walls = constants.sensed_walls.shape[0]
    new_poses = np.empty((n_boxes, 3))
    flags = np.zeros((3, n_boxes), dtype=np.bool_)  # obstacle, wall, success
    # atan2 arguments, rows: the goal direction, the obstacle bearing, each wall's sweep,
    # each wall's near end; then one numpy call for all.
    y_args = np.zeros((2 + 2 * n_walls, n_boxes))
    x_args = np.ones((2 + 2 * n_walls, n_boxes))
    asin_args = np.zeros(n_boxes)
    acos_args = np.zeros(n_boxes)
    aux = np.zeros((N_AUX, n_boxes))
    wall_visible = np.zeros((n_walls, n_boxes), dtype=np.bool_)
    geometry_kernel(constants.geo, constants.effects, constants.walls_present, constants.sensed_walls,
                    poses, actions, active, new_poses, flags, y_args, x_args, asin_args, acos_args, aux,
                    wall_visible)
    angles = np.arctan2(y_args, x_args)
    half_tangent, half_cut = np.arcsin(asin_args), np.arccos(acos_args)
    obs = np.empty((n_boxes, N_SECTORS + (2 if constants.sincos else 1)), dtype=np.float32)
    terms = np.empty((n_boxes, 4))
    goal_angle = np.empty(n_boxes)
    observation_kernel(constants.geo, constants.sincos, new_poses, flags, angles, half_tangent, half_cut,
                       aux, wall_visible, before[0], before[1], obs, terms, goal_angle)
    return (new_poses, flags[0], flags[1], flags[2], terms, obs,
            (aux[AUX_GOAL_DISTANCE].copy(), goal_angle))


@njit(cache=True)
def _rect_distance(geo, qx, qy):
    """sim.geometry._rect_distance of one box-frame point."""
    out_x = max(abs(qx) - geo[HW], 0.0)
    out_y = max(abs(qy) - geo[HL], 0.0)
    return math.hypot(out_x, out_y)


@njit(cache=True)
def _obstacle_in_box_frame(geo, x, y, theta):
    rad = math.radians(theta)
    c, s = math.cos(rad), math.sin(rad)
    dx, dy = geo[OBS_X] - x, geo[OBS_Y] - y
    return c * dx + s * dy, c * dy - s * dx


@njit(cache=True)
def _wall_gap(geo, walls_present, x, y, theta):
    """The nearest gap to a present wall of the box at (x, y, theta) (sim.geometry.wall_clearance)."""
    rad = math.radians(theta)
    abs_cos, abs_sin = abs(math.cos(rad)), abs(math.sin(rad))
    ext_x = geo[HW] * abs_cos + geo[HL] * abs_sin
    ext_y = geo[HW] * abs_sin + geo[HL] * abs_cos
    nearest = np.inf
    if walls_present[TOP]:
        nearest = min(nearest, geo[ARENA_H] - (y + ext_y))
    if walls_present[BOTTOM]:
        nearest = min(nearest, y - ext_y)
    if walls_present[LEFT]:
        nearest = min(nearest, x - ext_x)
    return nearest


# The scalar path's own functions, compiled: one definition for both.
_segment_rect_distance = njit(cache=True)(segment_rect_distance)
_interval_mask = njit(cache=True)(interval_mask)


@njit(cache=True)
def _sampled_contact(geo, walls_present, poses, motion, maybe, obstacle_test, hits):
    """sim.geometry.swept_contact's dense sampling of the boxes `maybe`, with samples shared by
    them and spaced for the fastest: hits[b] = any sample of box b touches (the obstacle if
    `obstacle_test`, else a wall)."""
    longest = -np.inf
    for b in range(poses.shape[0]):
        if maybe[b]:
            phi = math.radians(motion[b, 2])
            travel2 = motion[b, 0] * motion[b, 0] + motion[b, 1] * motion[b, 1]
            longest = max(longest, math.sqrt(travel2) + abs(phi) * geo[REACH])
    if longest == -np.inf:
        return
    n_samples = max(1, math.ceil(longest / geo[RESOLUTION]))
    step = 1.0 / n_samples  # np.linspace(0, 1, n + 1): i * (1 / n) + 0, the last exactly 1
    for b in range(poses.shape[0]):
        if not maybe[b]:
            continue
        hit = False
        for i in range(n_samples + 1):
            s = 1.0 if i == n_samples else i * step + 0.0
            x = poses[b, 0] + s * motion[b, 0]
            y = poses[b, 1] + s * motion[b, 1]
            theta = poses[b, 2] + s * motion[b, 2]
            if obstacle_test:
                qx, qy = _obstacle_in_box_frame(geo, x, y, theta)
                hit = _rect_distance(geo, qx, qy) <= geo[OBS_R]
            else:
                hit = _wall_gap(geo, walls_present, x, y, theta) <= 0.0
            if hit:
                break
        hits[b] = hit


@njit(cache=True)
def geometry_kernel(geo, effects, walls_present, sensed_walls, poses, actions, active, new_poses, flags,
                    y_args, x_args, asin_args, acos_args, aux, wall_visible):
    """Step 1 of `step`, in place on its outputs (see there)."""
    n_boxes, n_agents = actions.shape
    n_walls = sensed_walls.shape[0]
    motion = np.empty((n_boxes, 3))
    obstacle_maybe = np.zeros(n_boxes, dtype=np.bool_)
    wall_maybe = np.zeros(n_boxes, dtype=np.bool_)
    counts = np.zeros(N_ACTIONS)
    for b in range(n_boxes):
        x, y, theta = poses[b, 0], poses[b, 1], poses[b, 2]
        # Agents per region, then the summed effects region by region (sim.regions.summed_effects).
        counts[:] = 0.0
        for i in range(n_agents):
            if active[b, i]:
                counts[actions[b, i]] += 1.0
        push_x, push_y, turn = counts[0] * effects[0, 0], counts[0] * effects[0, 1], counts[0] * effects[0, 2]
        for k in range(1, N_ACTIONS):
            push_x = push_x + counts[k] * effects[k, 0]
            push_y = push_y + counts[k] * effects[k, 1]
            turn = turn + counts[k] * effects[k, 2]
        rad = math.radians(theta)
        cos_t, sin_t = math.cos(rad), math.sin(rad)
        dx = cos_t * push_x - sin_t * push_y  # the translation rotated to the world
        dy = sin_t * push_x + cos_t * push_y
        motion[b, 0], motion[b, 1], motion[b, 2] = dx, dy, turn

        # sim.geometry.swept_contact. Walls: the nearer end gap against a turning corner's bulge.
        phi = math.radians(turn)
        travel2 = dx * dx + dy * dy
        bulge = geo[REACH] * min(phi * phi / 8.0, 2.0)
        nearest = min(_wall_gap(geo, walls_present, x, y, theta),
                      _wall_gap(geo, walls_present, x + dx, y + dy, theta + turn))
        wall = nearest <= 0.0
        wall_maybe[b] = not wall and nearest <= bulge
        # Obstacle, broad phase: its distance to the path of the box centre.
        ox, oy = geo[OBS_X] - x, geo[OBS_Y] - y
        t = min(max((ox * dx + oy * dy) / max(travel2, 1e-12), 0.0), 1.0)
        gx, gy = ox - t * dx, oy - t * dy
        obstacle = False
        if gx * gx + gy * gy <= geo[NEAR2]:
            q0x, q0y = _obstacle_in_box_frame(geo, x, y, theta)
            q1x, q1y = _obstacle_in_box_frame(geo, x + dx, y + dy, theta + turn)
            ax, ay = ox - dx, oy - dy
            far = math.sqrt(max(ox * ox + oy * oy, ax * ax + ay * ay))
            stray = (phi * phi * far + 2 * abs(phi) * math.sqrt(travel2)) / 8.0
            at_ends = min(_rect_distance(geo, q0x, q0y), _rect_distance(geo, q1x, q1y))
            chord = _segment_rect_distance(geo[HW], geo[HL], q0x, q0y, q1x, q1y, at_ends)
            obstacle = at_ends <= geo[OBS_R] or (stray == 0.0 and chord <= geo[OBS_R])
            obstacle_maybe[b] = not obstacle and chord - stray <= geo[OBS_R]
        flags[0, b], flags[1, b] = obstacle, wall
    _sampled_contact(geo, walls_present, poses, motion, obstacle_maybe, True, flags[0])
    _sampled_contact(geo, walls_present, poses, motion, wall_maybe, False, flags[1])

    for b in range(n_boxes):
        nx, ny = poses[b, 0] + motion[b, 0], poses[b, 1] + motion[b, 1]
        ntheta = (poses[b, 2] + motion[b, 2]) % 360.0
        new_poses[b, 0], new_poses[b, 1], new_poses[b, 2] = nx, ny, ntheta
        # Success: a corner on the goal line, no collision in the step (sim.geometry.reached_goal).
        rad = math.radians(ntheta)
        ext_x = geo[HW] * abs(math.cos(rad)) + geo[HL] * abs(math.sin(rad))
        flags[2, b] = nx + ext_x >= geo[GOAL_X] and not (flags[0, b] or flags[1, b])
        # The goal direction (sim.rewards.goal_polar, sim.sensors.goal_angle).
        aux[AUX_GOAL_DISTANCE, b] = math.hypot(nx - geo[GOAL_X], ny - geo[GOAL_Y])
        y_args[0, b], x_args[0, b] = geo[GOAL_Y] - ny, geo[GOAL_X] - nx
        # The obstacle disc's bearing interval (sim.sensors._obstacle_interval).
        odx, ody = geo[OBS_X] - nx, geo[OBS_Y] - ny
        d = math.hypot(odx, ody)
        r = geo[OBS_R]
        safe_d = max(d, geo[SAFE_D])
        aux[AUX_DISTANCE, b] = d
        aux[AUX_VISIBLE, b] = d - r < geo[SENSOR_R]
        aux[AUX_TANGENT, b] = geo[SENSOR_R2] >= safe_d * safe_d - geo[OBS_R2]
        asin_args[b] = min(r / safe_d, 1.0)
        cos_cut = (safe_d * safe_d + geo[SENSOR_R2] - geo[OBS_R2]) / (2 * safe_d * geo[SENSOR_R])
        acos_args[b] = min(max(cos_cut, -1.0), 1.0)
        y_args[1, b], x_args[1, b] = ody, odx
        # Each sensed wall clipped to the sensor disc (sim.sensors._wall_intervals).
        for f in range(n_walls):
            ax, ay = sensed_walls[f, 0] - nx, sensed_walls[f, 1] - ny
            wdx, wdy, qa = sensed_walls[f, 2], sensed_walls[f, 3], sensed_walls[f, 4]
            qb = ax * wdx + ay * wdy
            qc = ax * ax + ay * ay - geo[SENSOR_R2]
            disc = qb * qb - qa * qc
            root = math.sqrt(max(disc, 0.0))
            t_lo = min(max((-qb - root) / qa, 0.0), 1.0)
            t_hi = min(max((-qb + root) / qa, 0.0), 1.0)
            wall_visible[f, b] = disc > 0 and t_lo < t_hi
            lo_x, lo_y = ax + t_lo * wdx, ay + t_lo * wdy
            hi_x, hi_y = ax + t_hi * wdx, ay + t_hi * wdy
            y_args[2 + f, b], x_args[2 + f, b] = lo_x * hi_y - lo_y * hi_x, lo_x * hi_x + lo_y * hi_y
            y_args[2 + n_walls + f, b], x_args[2 + n_walls + f, b] = lo_y, lo_x


@njit(cache=True)
def observation_kernel(geo, sincos, new_poses, flags, angles, half_tangent, half_cut, aux, wall_visible,
                       distance_before, angle_before, obs, terms, goal_angle):
    """Step 3 of `step`, in place on obs, terms and goal_angle (see there)."""
    n_walls = wall_visible.shape[0]
    for b in range(new_poses.shape[0]):
        theta = new_poses[b, 2]
        mask = 0
        if aux[AUX_VISIBLE, b]:
            half = math.degrees(half_tangent[b] if aux[AUX_TANGENT, b] else half_cut[b])
            bearing = math.degrees(angles[1, b]) - theta
            width = 360.0 if aux[AUX_DISTANCE, b] <= geo[OBS_R] else 2 * half
            mask = _interval_mask(bearing - half, width)
        for f in range(n_walls):
            if wall_visible[f, b]:
                sweep = angles[2 + f, b]
                start = angles[2 + n_walls + f, b] + min(sweep, 0.0)
                mask |= _interval_mask(math.degrees(start) - theta, math.degrees(abs(sweep)))
        for k in range(N_SECTORS):
            obs[b, k] = (mask >> k) & 1
        alpha = (theta - math.degrees(angles[0, b])) % 360.0
        goal_angle[b] = alpha
        if sincos:
            rad = math.radians(alpha)
            obs[b, N_SECTORS], obs[b, N_SECTORS + 1] = math.sin(rad), math.cos(rad)
        else:
            obs[b, N_SECTORS] = alpha / 180.0 - 1.0
        # Eqs. (6)-(9), sim.rewards.reward_terms.
        terms[b, 0] = (distance_before[b] - aux[AUX_GOAL_DISTANCE, b]) * geo[DIST_COEF]
        terms[b, 1] = math.cos(math.radians(alpha - angle_before[b])) - geo[ROT_OFFSET]
        terms[b, 2] = geo[COLLISION] if flags[0, b] or flags[1, b] else 0.0
        terms[b, 3] = geo[GOAL_REWARD] if flags[2, b] else 0.0
