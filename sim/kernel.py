"""The kinematic step, written once: per-box functions on floats, compiled by Numba.

One definition serves a batch of B envs (`step_batch`, the trainer's and the
evaluator's; `step_batch_threads`, the same boxes' steps in shares on Numba's
threads) and a single env (`BoxPushingEnv`, the same function on B = 1).
A step of one box, in order (the paper's Sec. 4.2):

1. pushes: the agents per region give the summed push (box frame) and turn,
   rotated to the world by the heading at the start of the step (Table of
   SPEC.md: 5 px and `pushes.rotation` per push);
2. motion: momentum "none" moves the box by the pushes and leaves it at
   rest [paper]; "viscous" and "coulomb" add the pushes' velocity to what the
   box carries and let ground friction act for the step (closed forms of
   pymunk's per-substep integration, `friction_constants`);
3. contact: swept along the motion, for the box and for its pushing agents'
   bodies (`agents.size` > 0): a box whose clearance exceeds the farthest any
   of its points moves touches nothing; the others are tested at poses so
   dense along the motion that no point moves more than `contact.resolution`
   between two (each pose exact: circle and segment against rectangles);
4. success: a box corner reaches x >= `goal.success_x` with no contact in
   the episode so far [paper: "without a collision in that step or before"];
5. the reward terms of eqs. (6)-(9) and their weighted sum, eq. (10);
6. the observation (Sec. 4.2): s1..s8 sector bits of the obstacles and the
   sensed walls within the sensor range (exact bearing intervals, Fig. 3),
   s9 of eq. (5) (or sin/cos), and with `sensor.observe_velocity` the box's
   velocity;
7. episode end: terminated on success or on contact (unless the scenario's
   contact continues), truncated at `episode.max_steps`; with autoreset the
   box goes back to the start pose within the same step.

The pymunk backend moves the box itself and hands its poses and contacts to
`finish_batch`, which runs steps 4-7: one observation and reward for both
backends.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.core import cgutils
from numba.extending import intrinsic

from sim import regions
from sim.jit_cache import invalidate_stale
from sim.regions import N_ACTIONS, PUSH_REGIONS, push_effects
from sim.scenario import Scenario

N_SECTORS = 8
SECTOR_DEG = 360.0 / N_SECTORS
FULL_MASK = (1 << N_SECTORS) - 1
VELOCITY_SIZE = 3  # vx, vy in the box frame and the spin, appended by sensor.observe_velocity
# sensor.observe_pose: the box's centre and heading (4 numbers), then 3 per reported obstacle
POSE_HEAD, POSE_OBSTACLE = 4, 3
MOTION_SIZE = 3  # the last step's displacement in the box frame and its turn, by sensor.observe_motion
TEAM_SIZE_UNIT = 12.0  # the team size that sensor.observe_team_size reads as 1: the scaling study's largest
MOMENTUM_CODES = {"none": 0, "viscous": 1, "coulomb": 2}

# A world is one float64 array (`World.data`, so that a call of the compiled step passes few
# arguments): the constants `geo` at these indices, then the (6, 3) push effects, the (6, 4)
# push regions, the walls (W, WALL_COLUMNS), the sensed walls (S, WALL_COLUMNS), the obstacles
# (C, 3), the wall dots (P, 3) (discs as the obstacles: x, y, radius) and the check points
# (Q, 2). Numba freezes module-level ints into the compiled kernels.
(HW, HL, SENSOR_R, GOAL_X, GOAL_Y, SUCCESS_X, RESOLUTION, DIST_COEF, ROT_OFFSET, COLLISION,
 GOAL_REWARD, W_DIS, W_ROT, W_COL, W_GOAL, MAX_STEPS, TERMINATE, SINCOS, OBSERVE_VELOCITY,
 MOMENTUM, DT, SUBSTEPS, GAIN, KEEP, SPEED_LOSS, SPIN_LOSS, VISCOUS_TRAVEL, AGENT_SIZE,
 SCALE_X, SCALE_Y, SCALE_SPIN, N_WALLS, N_SENSED, N_CIRCLES, START_X, START_Y, START_THETA,
 N_DOTS, DOTS_SENSED, N_POINTS, CHECKPOINTS, SENSOR_POINTS, STRICT_GOAL, CONTACT_VOIDS, ROTATION_TURN,
 DOT_RADIUS, POINTS_REACH, OBSERVE_MOTION, MOTION_UNIT, TURN_UNIT, OBSERVE_TEAM_SIZE, BOX_REACH,
 OBSERVE_POSE, ARENA_W, ARENA_H, POSE_OBSTACLES) = range(56)
N_GEO = 56
# Columns of a batch's state (B, N_STATE): the pose, the velocity it carries, the goal distance
# and angle of the pose (eqs. 6-7 compare them across a step), the steps taken in the episode
# and whether it touched anything yet.
# COS and SIN hold the cosine and sine of the heading, made where the heading is (the step that
# reached it, `set_headings`), so the next step starts from them. MOVE_X, MOVE_Y and MOVE_TURN:
# the last step's world displacement [px] and turn [deg] (0 at reset), for sensor.observe_motion.
# TEAM: the number of agents who push in this env (the batched env writes it; a restart keeps
# it), for sensor.observe_team_size.
(X, Y, THETA, VX, VY, SPIN, DISTANCE, ANGLE, STEPS, TOUCHED, COS, SIN, MOVE_X, MOVE_Y, MOVE_TURN,
 TEAM) = range(16)
N_STATE = 16
# Columns of a wall: its ends, unit direction, unit normal (the direction turned +90 deg) and length.
WALL_X0, WALL_Y0, WALL_X1, WALL_Y1, WALL_UX, WALL_UY, WALL_NX, WALL_NY, WALL_LENGTH = range(9)
WALL_COLUMNS = 9


def wall_table(walls: object) -> np.ndarray:
    """(W, WALL_COLUMNS) of wall segments (x0, y0, x1, y1) [px]."""
    ends = np.array(walls, dtype=np.float64).reshape(-1, 4)
    along = ends[:, 2:] - ends[:, :2]
    length = np.hypot(along[:, 0], along[:, 1])
    unit = along / np.where(length > 0, length, 1.0)[:, None]
    return np.column_stack([ends, unit, -unit[:, 1], unit[:, 0], length])
# Columns of a step's output (B, N_OUT): the pose reached, the unweighted reward terms R_dis,
# R_rot, R_col, R_goal (eqs. 6-9), the reward (eq. 10), the flags (1.0 for true) and the steps
# taken in the episode, this one included.
(OUT_X, OUT_Y, OUT_THETA, OUT_DIS, OUT_ROT, OUT_COL, OUT_GOAL, OUT_REWARD, OUT_OBSTACLE, OUT_WALL,
 OUT_SUCCESS, OUT_TERMINATED, OUT_TRUNCATED, OUT_STEPS) = range(14)
N_OUT = 14


def dot_table(scenario: Scenario) -> np.ndarray:
    """(P, 3) the wall dots as discs: x, y [px] and the arena's dot_radius."""
    dots = np.array(scenario.arena.dots, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([dots, np.full(len(dots), scenario.arena.dot_radius)])


def points_reach(points: np.ndarray) -> float:
    """[px] the farthest check point from the box centre (0 without check points)."""
    return float(np.hypot(points[:, 0], points[:, 1]).max()) if len(points) else 0.0


def friction_constants(scenario: Scenario) -> tuple[float, float, float, float, float]:
    """(gain [1/s], keep, speed_loss [px/s], spin_loss [deg/s], viscous_travel [s]) of the
    scenario's ground friction (docs/momentum.md).

    A step lasts T = N dt (the pymunk section's clock); a push of effect e gives the velocity
    gain * e. Viscous: v *= keep per substep, keep^N = f (`viscous_speed_left`); a step moves
    v0 * dt (1 - f) / (1 - keep). Coulomb: the speed falls by a fixed q per substep until it
    stops; from rest two pushes move the box 10 px / 20 deg in the first step [paper] under
    either model, and leave the fraction f of their speed.
    """
    dt, n = scenario.pymunk.dt, scenario.pymunk.substeps
    model = scenario.momentum.model
    if model == "viscous":
        f = scenario.momentum.viscous_speed_left
        keep = f ** (1.0 / n)
        travel = dt * (1.0 - f) / (1.0 - keep)
        return 1.0 / travel, keep, 0.0, 0.0, travel
    if model == "coulomb":
        lost = 1.0 - scenario.momentum.coulomb_speed_left
        gain = 1.0 / (dt * n * (1.0 - lost * (n - 1) / (2.0 * n)))
        return (gain, 1.0, lost * 2.0 * scenario.pushes.distance * gain / n,
                lost * 2.0 * scenario.pushes.rotation * gain / n, 0.0)
    return 1.0, 1.0, 0.0, 0.0, 0.0


def observation_size(scenario: Scenario) -> int:
    """9 numbers with the paper's angle, 10 with sin/cos, 3 more with the observed velocity, 3
    more with the observed motion, 1 more with the observed team size and `pose_size` with the pose."""
    angle = 1 if scenario.sensor.angle_encoding == "paper" else 2
    return (N_SECTORS + angle + (VELOCITY_SIZE if scenario.sensor.observe_velocity else 0)
            + (MOTION_SIZE if scenario.sensor.observe_motion else 0)
            + (1 if scenario.sensor.observe_team_size else 0)
            + pose_size(scenario.sensor))


def pose_size(sensor) -> int:
    """The numbers of the pose (sensor.observe_pose): 4, and 3 per obstacle it reports; 0 without it."""
    return POSE_HEAD + POSE_OBSTACLE * sensor.pose_obstacles if sensor.observe_pose else 0


def agent_observation_size(scenario: Scenario) -> int:
    """The numbers one agent's network reads: the team's observation (`observation_size`) and,
    with sensor.observe_agent_index, the agent's own index over TEAM_SIZE_UNIT."""
    return observation_size(scenario) + (1 if scenario.sensor.observe_agent_index else 0)


def agent_index_feature(index: np.ndarray) -> np.ndarray:
    """The input an agent's index (...) is to a network: over TEAM_SIZE_UNIT, float32."""
    return np.asarray(index, dtype=np.float32) / np.float32(TEAM_SIZE_UNIT)


def with_agent_index(obs: np.ndarray, index: np.ndarray) -> np.ndarray:
    """obs (..., D) float32 with each row's agent index feature (...) appended: (..., D + 1)."""
    column = agent_index_feature(index)[..., None]
    return np.concatenate([obs, np.broadcast_to(column, obs.shape[:-1] + (1,))], axis=-1)


class World:
    """A scenario's constants laid out for the compiled step (made once per scenario)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        check_start(scenario)
        geo = np.zeros(N_GEO)
        gain, keep, speed_loss, spin_loss, travel = friction_constants(scenario)
        moving = scenario.momentum.model != "none"
        spin_unit = scenario.pushes.rotation if scenario.pushes.rotation > 0 else 1.0
        r, s = scenario.reward, scenario.sensor
        walls = wall_table(scenario.arena.walls)
        sensed = walls if s.walls_sensed else walls[:0]
        circles = obstacle_discs(scenario)
        dots = dot_table(scenario)
        points = np.array(scenario.contact.points, dtype=np.float64).reshape(-1, 2)
        values = {
            HW: scenario.box.half_width, HL: scenario.box.half_length, SENSOR_R: s.range,
            GOAL_X: scenario.goal.x, GOAL_Y: scenario.goal.y, SUCCESS_X: scenario.goal.success_x,
            RESOLUTION: scenario.contact.resolution, DIST_COEF: r.distance_coef,
            ROT_OFFSET: r.rotation_offset, COLLISION: r.collision, GOAL_REWARD: r.goal,
            W_DIS: r.weight_distance, W_ROT: r.weight_rotation, W_COL: r.weight_collision,
            W_GOAL: r.weight_goal, MAX_STEPS: scenario.episode.max_steps,
            TERMINATE: scenario.contact.on_contact == "terminate", SINCOS: s.angle_encoding == "sincos",
            OBSERVE_VELOCITY: s.observe_velocity, MOMENTUM: MOMENTUM_CODES[scenario.momentum.model],
            DT: scenario.pymunk.dt, SUBSTEPS: scenario.pymunk.substeps, GAIN: gain, KEEP: keep,
            SPEED_LOSS: speed_loss, SPIN_LOSS: spin_loss, VISCOUS_TRAVEL: travel,
            AGENT_SIZE: scenario.agents.size,
            # The unit of the observed velocity: what four pushes give a box at rest [assumed].
            SCALE_X: 4.0 * gain * scenario.pushes.distance if moving else 1.0,
            SCALE_Y: 4.0 * gain * scenario.pushes.distance if moving else 1.0,
            SCALE_SPIN: 4.0 * gain * spin_unit if moving else 1.0,
            N_WALLS: len(walls), N_SENSED: len(sensed), N_CIRCLES: len(circles),
            START_X: scenario.start.x, START_Y: scenario.start.y, START_THETA: scenario.start.theta % 360.0,
            N_DOTS: len(dots), DOTS_SENSED: s.walls_sensed, N_POINTS: len(points),
            CHECKPOINTS: scenario.contact.model == "checkpoints", SENSOR_POINTS: s.model == "points",
            STRICT_GOAL: scenario.goal.strictly_past, CONTACT_VOIDS: scenario.goal.contact_voids_success,
            ROTATION_TURN: r.rotation_term == "turn", DOT_RADIUS: scenario.arena.dot_radius,
            POINTS_REACH: points_reach(points), OBSERVE_MOTION: s.observe_motion,
            # The unit of the observed motion: four pushes' displacement and turn [assumed].
            MOTION_UNIT: 4.0 * scenario.pushes.distance, TURN_UNIT: 4.0 * spin_unit,
            OBSERVE_TEAM_SIZE: s.observe_team_size,
            BOX_REACH: np.hypot(scenario.box.half_width, scenario.box.half_length),  # libm hypot, as the step
            OBSERVE_POSE: s.observe_pose, ARENA_W: scenario.arena.width, ARENA_H: scenario.arena.height,
            POSE_OBSTACLES: s.pose_obstacles,
        }
        for index, value in values.items():
            geo[index] = float(value)
        effects = push_effects(scenario)  # (6, 3) per push: dx, dy [px, box frame], dtheta [deg]
        self.data = np.concatenate([geo, effects.ravel(), PUSH_REGIONS.ravel(), walls.ravel(),
                                    sensed.ravel(), circles.ravel(), dots.ravel(), points.ravel()])
        self.obs_size = observation_size(scenario)
        self.start = geo[[START_X, START_Y, START_THETA]].copy()
        state = np.zeros((1, N_STATE))
        state[0, :3] = self.start
        set_headings(state)
        self.circles = circles  # (C, 3) the obstacles of the nominal layout
        self.start_obs = np.empty((1, self.obs_size), dtype=np.float32)
        observe_batch(self.data, state, circles[None], self.start_obs)
        self.start_obs = self.start_obs[0]
        self.start_state = state[0]  # the state of a box at reset: the start pose, at rest


@njit(cache=True, error_model="numpy")
def unpack(world):
    """(geo, effects (6, 3), regions (6, 4), walls (W, WALL_COLUMNS), sensed walls
    (S, WALL_COLUMNS), circles (C, 3), dots (P, 3), check points (Q, 2)) as views of a world's
    array."""
    geo = world[:N_GEO]
    at = N_GEO
    effects = world[at:at + 3 * N_ACTIONS].reshape((N_ACTIONS, 3))
    at += 3 * N_ACTIONS
    regions = world[at:at + 4 * N_ACTIONS].reshape((N_ACTIONS, 4))
    at += 4 * N_ACTIONS
    n = int(geo[N_WALLS])
    walls = world[at:at + WALL_COLUMNS * n].reshape((n, WALL_COLUMNS))
    at += WALL_COLUMNS * n
    n = int(geo[N_SENSED])
    sensed = world[at:at + WALL_COLUMNS * n].reshape((n, WALL_COLUMNS))
    at += WALL_COLUMNS * n
    n = int(geo[N_CIRCLES])
    circles = world[at:at + 3 * n].reshape((n, 3))
    at += 3 * n
    n = int(geo[N_DOTS])
    dots = world[at:at + 3 * n].reshape((n, 3))
    at += 3 * n
    n = int(geo[N_POINTS])
    points = world[at:at + 2 * n].reshape((n, 2))
    return geo, effects, regions, walls, sensed, circles, dots, points


# Numba compiles each function on its own, and a call of one passes every array as a struct
# and counts its references (NRT_incref and NRT_decref took 9 % of a step even on borrowed
# arrays). So what a box's step calls once (the motion, the finish, the sensor, the reward) and
# the gap of one pose are inlined into the step (inline="always"), the same arithmetic in the
# same order. 22 Dec, B = 1000 on one thread, alternated three times: 1.29-1.34 M box-steps/s
# -> 1.88-1.92 M, for 75 s of compile on first use against 33 s. The swept test itself stays a
# call: it evaluates gaps at three places and the Coulomb path calls it again, and inlining it
# too (2.0 M) took 190 s.

# --- geometry of one pose ---------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def wrap360(angle):
    """angle % 360.0 [deg], the same bits (Python's float modulo), without the fmod call where
    one subtraction or addition gives them (fmod took 7 % of a step): for angle in [180, 720]
    angle - 360 is exact (Sterbenz), which fmod's result is; for angle in [-360, 0) Python's
    modulo adds 360 to fmod's result, the angle itself."""
    if 0.0 < angle < 360.0:
        return angle
    if 360.0 <= angle < 720.0:
        return angle - 360.0
    if -360.0 <= angle < 0.0:
        return angle + 360.0
    return angle % 360.0


# The cosine and sine of every heading that is a multiple of 1/HEADING_STEPS deg in [-360, 720),
# the range of a heading plus a step's turn before it is wrapped (`heading`).
HEADING_STEPS = 8
HEADING_FIRST, HEADING_END = -360 * HEADING_STEPS, 720 * HEADING_STEPS


def heading_table() -> np.ndarray:
    """(HEADING_END - HEADING_FIRST, 2): cos and sin of k / HEADING_STEPS deg, k from
    HEADING_FIRST, by the C library as the compiled step calls it (tests/test_kernel.py checks
    the bits)."""
    rads = [math.radians(k / HEADING_STEPS) for k in range(HEADING_FIRST, HEADING_END)]
    return np.array([(math.cos(rad), math.sin(rad)) for rad in rads])


HEADINGS = heading_table()  # frozen into the compiled step as a constant


@njit(cache=True, error_model="numpy")
def heading(theta):
    """(cos, sin) of theta [deg], the bits of math.cos and math.sin of math.radians(theta):
    looked up where theta is a nonzero multiple of 1/HEADING_STEPS deg in the table's range.
    Kinematic pushes turn a box by whole degrees, so its headings, the ends of its motion and
    the first halvings of the swept test are such; sincos took 16 % of a step (perf, 22 Dec).
    Zero is left to the C library for the sign of sin(-0.0)."""
    q = theta * HEADING_STEPS  # exact: a power of two
    if q != 0.0 and HEADING_FIRST <= q < HEADING_END:
        k = int(q)
        if k == q:
            return HEADINGS[k - HEADING_FIRST, 0], HEADINGS[k - HEADING_FIRST, 1]
    rad = math.radians(theta)
    return math.cos(rad), math.sin(rad)


@njit(cache=True, error_model="numpy")
def rect_point_distance(half_x, half_y, qx, qy):
    """[px] from the point (qx, qy) to the centred rectangle of half extents (half_x, half_y); 0 inside."""
    out_x = max(abs(qx) - half_x, 0.0)
    out_y = max(abs(qy) - half_y, 0.0)
    return math.hypot(out_x, out_y)


@njit(cache=True, error_model="numpy")
def clip_slab(q, d, half, t_in, t_out):
    """Liang-Barsky: (t_in, t_out) of the line q + t d narrowed to the slab |q + t d| <= half."""
    if d == 0.0:
        return (math.inf, -math.inf) if abs(q) > half else (t_in, t_out)
    t1, t2 = (-half - q) / d, (half - q) / d
    return max(t_in, min(t1, t2)), min(t_out, max(t1, t2))


@njit(cache=True, error_model="numpy")
def segment_rect_distance(half_x, half_y, x0, y0, x1, y1):
    """[px] from the segment (x0, y0) -> (x1, y1) to the centred rectangle: 0 where the
    segment enters it (Liang-Barsky clipping), else the nearer of its ends' distances and the
    corners' distances to it (the closest pair of two convex sets has an end of one)."""
    dx, dy = x1 - x0, y1 - y0
    t_in, t_out = clip_slab(x0, dx, half_x, -math.inf, math.inf)
    t_in, t_out = clip_slab(y0, dy, half_y, t_in, t_out)
    if max(t_in, 0.0) <= min(t_out, 1.0):
        return 0.0
    nearest = min(rect_point_distance(half_x, half_y, x0, y0), rect_point_distance(half_x, half_y, x1, y1))
    len2 = max(dx * dx + dy * dy, 1e-300)
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            rx, ry = sx * half_x - x0, sy * half_y - y0
            t = min(max((rx * dx + ry * dy) / len2, 0.0), 1.0)
            vx, vy = rx - t * dx, ry - t * dy
            nearest = min(nearest, math.sqrt(vx * vx + vy * vy))
    return nearest


@njit(cache=True, error_model="numpy", inline="always")
def body_rects(geo, effects_regions, counts, rects):
    """The rectangles (box frame: centre x, y, half extents x, y) of the box and of its pushing
    agents' bodies into `rects` (7, 4); returns how many, and the farthest body point [px].

    The c agents of region k fill one rectangle from the contact point p_k outwards along -d_k
    (d_k the push direction, a box axis) for c * size, and size wide across (the agent_bodies
    reading); with agents.size 0 only the box counts.
    """
    hw, hl = geo[HW], geo[HL]
    rects[0, 0], rects[0, 1], rects[0, 2], rects[0, 3] = 0.0, 0.0, hw, hl
    reach = geo[BOX_REACH]
    n = 1
    size = geo[AGENT_SIZE]
    if size > 0.0:
        for k in range(N_ACTIONS):
            if counts[k] == 0:
                continue
            px, py = effects_regions[k, 0] * hw, effects_regions[k, 1] * hl
            ux, uy = effects_regions[k, 2], effects_regions[k, 3]
            depth = counts[k] * size
            cx, cy = px - ux * depth / 2.0, py - uy * depth / 2.0
            ax, ay = abs(ux), abs(uy)
            half_x, half_y = (ax * depth + (1.0 - ax) * size) / 2.0, (ay * depth + (1.0 - ay) * size) / 2.0
            rects[n, 0], rects[n, 1], rects[n, 2], rects[n, 3] = cx, cy, half_x, half_y
            reach = max(reach, math.hypot(abs(cx) + half_x, abs(cy) + half_y))
            n += 1
    return n, reach


@njit(cache=True, error_model="numpy")
def overlap_depth(half_x, half_y, x0, y0, x1, y1):
    """[px] the depth of the segment (x0, y0) -> (x1, y1) in the centred rectangle it enters:
    the shortest move that separates them, the least overlap of their projections on the three
    axes that can separate a rectangle and a segment (the rectangle's two and the segment's
    normal; the separating axis theorem). A wall that ends inside the rectangle is as deep as
    its end, not as the rectangle's reach past its line."""
    dx, dy = x1 - x0, y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    nx, ny = -dy / length, dx / length
    across = abs(x0 * nx + y0 * ny)  # the segment's line from the centre
    depth = half_x * abs(nx) + half_y * abs(ny) - across
    depth = min(depth, half_x - min(x0, x1), max(x0, x1) + half_x)
    return min(depth, half_y - min(y0, y1), max(y0, y1) + half_y)


@njit(cache=True, error_model="numpy", inline="always")
def discs_gap(discs, rects, n_rects, reach, need, x, y, theta, c, s):
    """(gap, c, s): the least gap [px] of the bodies `rects` at the pose (x, y, theta) to the
    discs (x, y, radius), as `gaps_at` gives it, and the heading's cosine and sine if it made them."""
    gap = math.inf
    for i in range(discs.shape[0]):
        dx, dy = discs[i, 0] - x, discs[i, 1] - y
        bound = math.sqrt(dx * dx + dy * dy) - discs[i, 2] - reach
        if bound > need:
            gap = min(gap, bound)
            continue
        if c != c:
            c, s = heading(theta)
        qx, qy = c * dx + s * dy, c * dy - s * dx  # the centre in the box frame
        for j in range(n_rects):
            out_x = abs(qx - rects[j, 0]) - rects[j, 2]
            out_y = abs(qy - rects[j, 1]) - rects[j, 3]
            d = math.hypot(max(out_x, 0.0), max(out_y, 0.0)) + min(max(out_x, out_y), 0.0)
            gap = min(gap, d - discs[i, 2])
    return gap, c, s


@njit(cache=True, error_model="numpy", inline="always")
def gaps_at(walls, circles, dots, rects, n_rects, reach, need, x, y, theta, c, s):
    """(obstacle gap, wall gap) [px] of the bodies `rects` at the pose (x, y, theta): the least
    distance to an obstacle disc and to a wall (segment or dot), minus the depth of the deepest
    overlap where they overlap; <= 0 is contact (touching counts). A gap beyond `need` may be
    given as a lower bound (the centre's distance less `reach`, the farthest body point), which
    is all a caller that asks for `need` uses. (c, s): the heading's cosine and sine, or NaN for
    "compute them once a gap needs them"."""
    obstacle_gap, c, s = discs_gap(circles, rects, n_rects, reach, need, x, y, theta, c, s)
    wall_gap, c, s = discs_gap(dots, rects, n_rects, reach, need, x, y, theta, c, s)
    for i in range(walls.shape[0]):
        ax, ay = walls[i, WALL_X0] - x, walls[i, WALL_Y0] - y
        bx, by = walls[i, WALL_X1] - x, walls[i, WALL_Y1] - y
        ux, uy = walls[i, WALL_UX], walls[i, WALL_UY]
        nx, ny, length = walls[i, WALL_NX], walls[i, WALL_NY], walls[i, WALL_LENGTH]
        # The centre's distance to the segment is at least its distance to the wall's line and
        # its distance along the wall beyond an end.
        along = -(ax * ux + ay * uy)
        bound = max(abs(ax * nx + ay * ny), -along, along - length) - reach
        if bound > need:
            wall_gap = min(wall_gap, bound)
            continue
        if c != c:
            c, s = heading(theta)
        for j in range(n_rects):
            # The rectangle's centre and half extents along the wall and across it.
            rx = x + c * rects[j, 0] - s * rects[j, 1] - walls[i, WALL_X0]
            ry = y + s * rects[j, 0] + c * rects[j, 1] - walls[i, WALL_Y0]
            across = rx * nx + ry * ny
            on = rx * ux + ry * uy
            half_across = rects[j, 2] * abs(c * nx + s * ny) + rects[j, 3] * abs(c * ny - s * nx)
            half_on = rects[j, 2] * abs(c * ux + s * uy) + rects[j, 3] * abs(c * uy - s * ux)
            in_span = on - half_on >= 0.0 and on + half_on <= length
            if in_span:
                # The rectangle lies within the wall's span: its gap is that to the wall's line.
                d = abs(across) - half_across
                if d > 0.0:
                    wall_gap = min(wall_gap, d)
                    continue
            cx, cy = rects[j, 0], rects[j, 1]  # the segment in the rectangle's frame
            q0x, q0y = c * ax + s * ay - cx, c * ay - s * ax - cy
            q1x, q1y = c * bx + s * by - cx, c * by - s * bx - cy
            if not in_span:
                d = segment_rect_distance(rects[j, 2], rects[j, 3], q0x, q0y, q1x, q1y)
            if d <= 0.0:
                # Overlapping: negative by the depth, which only the sign of decides contact
                # (the clamp keeps a touch that rounding makes shallower than 0 a contact).
                d = -max(overlap_depth(rects[j, 2], rects[j, 3], q0x, q0y, q1x, q1y), 0.0)
            wall_gap = min(wall_gap, d)
    return obstacle_gap, wall_gap


@njit(cache=True, error_model="numpy")
def walls_beside(walls, rects, n_rects, bulge, x, y, c0, s0, dx, dy, c1, s1):
    """Whether the bodies, moving by (dx, dy) from (x, y) while their heading turns from
    (c0, s0) to (c1, s1) (cosine and sine), stay clear of every wall by the chord test: at both
    ends each rectangle lies on the same side of the wall's line and farther than `bulge` from
    it, `bulge` bounding how far a turning corner strays from its chord (a translation's gap to
    a line is linear, so its least is at an end, and a body that never reaches the line never
    reaches the segment on it). False: undecided here (the caller halves the motion)."""
    for i in range(walls.shape[0]):
        nx, ny = walls[i, WALL_NX], walls[i, WALL_NY]
        for j in range(n_rects):
            side = 0.0
            for end in range(2):
                px, py, c, s = (x, y, c0, s0) if end == 0 else (x + dx, y + dy, c1, s1)
                rx = px + c * rects[j, 0] - s * rects[j, 1] - walls[i, WALL_X0]
                ry = py + s * rects[j, 0] + c * rects[j, 1] - walls[i, WALL_Y0]
                across = rx * nx + ry * ny
                half_across = rects[j, 2] * abs(c * nx + s * ny) + rects[j, 3] * abs(c * ny - s * nx)
                if abs(across) - half_across <= bulge or across * side < 0.0:
                    return False
                side = across
    return True


@njit(cache=True, error_model="numpy")
def obstacle_chords(circles, rects, n_rects, reach, x, y, c0, s0, dx, dy, turn, c1, s1):
    """(hit, maybe) of the obstacle discs along the motion: in the box frame a disc's centre
    moves from q0 to q1 and strays from that chord by at most (phi^2 |u| + 2 |phi| |t|) / 8
    (u its distance from the box centre, t the translation, phi the turn); the chord's distance
    to each rectangle is exact (segment_rect_distance). hit: a contact certain; maybe: one the
    stray leaves open (a pure translation is decided exactly)."""
    phi = math.radians(turn)
    travel2 = dx * dx + dy * dy
    maybe = False
    for i in range(circles.shape[0]):
        r = circles[i, 2]
        ox, oy = circles[i, 0] - x, circles[i, 1] - y
        # Broad phase: the disc's distance to the path of the box centre.
        t = min(max((ox * dx + oy * dy) / max(travel2, 1e-12), 0.0), 1.0)
        gx, gy = ox - t * dx, oy - t * dy
        if gx * gx + gy * gy > (r + reach) ** 2:
            continue
        ax, ay = ox - dx, oy - dy
        q0x, q0y = c0 * ox + s0 * oy, c0 * oy - s0 * ox
        q1x, q1y = c1 * ax + s1 * ay, c1 * ay - s1 * ax
        far = math.sqrt(max(ox * ox + oy * oy, ax * ax + ay * ay))
        stray = (phi * phi * far + 2 * abs(phi) * math.sqrt(travel2)) / 8.0
        for j in range(n_rects):
            cx, cy, hx, hy = rects[j, 0], rects[j, 1], rects[j, 2], rects[j, 3]
            at_ends = min(rect_point_distance(hx, hy, q0x - cx, q0y - cy),
                          rect_point_distance(hx, hy, q1x - cx, q1y - cy))
            chord = segment_rect_distance(hx, hy, q0x - cx, q0y - cy, q1x - cx, q1y - cy)
            if at_ends <= r or (stray == 0.0 and chord <= r):
                return True, False
            maybe = maybe or chord - stray <= r
    return False, maybe


# Most pending intervals of the swept test's bisection: its depth is about log2(travel /
# resolution), at most 22 for the largest push a scenario admits (MAX_WORK_PER_PUSH).
SWEEP_STACK = 64


@njit(cache=True, error_model="numpy")
def swept_contact(geo, walls, circles, dots, rects, n_rects, reach, x, y, theta, c, s, dx, dy, turn):
    """(obstacle, wall): whether the bodies touch an obstacle or a wall anywhere on the
    straight motion (dx, dy, turn) from (x, y, theta), whose heading's cosine and sine are
    (c, s) (NaN: not known) (module docstring, step 3).

    No body point moves faster than T = |(dx, dy)| + |turn| * reach per unit of the motion's
    parameter s in [0, 1], so a gap g(s) changes at most T |s - s'| between two poses: on an
    interval [a, b] whose end gaps satisfy g(a) + g(b) > T (b - a) the gap stays positive.
    Intervals that this does not clear are halved until a pose touches or the interval is so
    short that no point moves more than `contact.resolution` across it (a graze shallower than
    about resolution^2 / (8 r) can then be missed). The ends are always tested exactly.
    """
    rate = math.sqrt(dx * dx + dy * dy) + abs(math.radians(turn)) * reach
    go0, gw0 = gaps_at(walls, circles, dots, rects, n_rects, reach, rate, x, y, theta, c, s)
    if go0 > rate and gw0 > rate:
        return False, False  # no body point moves as far as the nearest obstacle or wall
    go1, gw1 = gaps_at(walls, circles, dots, rects, n_rects, reach, rate, x + dx, y + dy, theta + turn,
                       math.nan, math.nan)
    obstacle = go0 <= 0.0 or go1 <= 0.0
    wall = gw0 <= 0.0 or gw1 <= 0.0
    if (obstacle or go0 + go1 > rate) and (wall or gw0 + gw1 > rate):
        return obstacle, wall  # both gaps stay positive all the way (or contact is found)
    # The chord tests decide most of the rest without halving: a wall the bodies stay beside
    # (the bulge of a turning corner bounds them), an obstacle whose centre's path in the box
    # frame is measured to each rectangle exactly (its stray bounds the turn).
    phi = math.radians(turn)
    if c != c:
        c, s = heading(theta)
    c1, s1 = heading(theta + turn)
    open_o = not obstacle and go0 + go1 <= rate
    if open_o:
        hit, maybe = obstacle_chords(circles, rects, n_rects, reach, x, y, c, s, dx, dy, turn, c1, s1)
        obstacle, open_o = hit, maybe and not hit
    open_w = not wall and gw0 + gw1 <= rate
    if open_w:  # the wall dots by their chords, the segments by the side the bodies stay on
        hit, maybe = obstacle_chords(dots, rects, n_rects, reach, x, y, c, s, dx, dy, turn, c1, s1)
        wall = hit
        open_w = not hit and (maybe or not walls_beside(walls, rects, n_rects,
                                                         reach * min(phi * phi / 8.0, 2.0), x, y, c, s,
                                                         dx, dy, c1, s1))
    if not (open_o or open_w):
        return obstacle, wall
    # Halve only what is left open: a decided kind's gaps no longer open an interval.
    if not open_o:
        go0 = go1 = math.inf
    if not open_w:
        gw0 = gw1 = math.inf
    shortest = geo[RESOLUTION] / rate  # [s] an interval this short is not halved
    stack = np.empty((SWEEP_STACK, 6))
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3], stack[0, 4], stack[0, 5] = (
        0.0, 1.0, go0, gw0, go1, gw1)
    top = 1
    while top > 0 and not (obstacle and wall):
        top -= 1
        a, b = stack[top, 0], stack[top, 1]
        oa, wa, ob, wb = stack[top, 2], stack[top, 3], stack[top, 4], stack[top, 5]
        span = rate * (b - a)
        open_o = not obstacle and oa + ob <= span
        open_w = not wall and wa + wb <= span
        if not (open_o or open_w) or b - a <= shortest:
            continue
        m = 0.5 * (a + b)
        om, wm = gaps_at(walls, circles, dots, rects, n_rects, reach, rate, x + m * dx, y + m * dy,
                         theta + m * turn, math.nan, math.nan)
        obstacle = obstacle or om <= 0.0
        wall = wall or wm <= 0.0
        if top + 2 > SWEEP_STACK:
            raise RuntimeError("swept contact: the bisection ran out of stack")
        stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3], stack[top, 4], stack[top, 5] = (
            m, b, om, wm, ob, wb)
        stack[top + 1, 0], stack[top + 1, 1], stack[top + 1, 2] = a, m, oa
        stack[top + 1, 3], stack[top + 1, 4], stack[top + 1, 5] = wa, om, wm
        top += 2
    return obstacle, wall


# --- sensors, goal and reward -------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def interval_mask(start, width):
    """The sectors (bit k: sector k, [45k, 45(k+1)) deg) that the bearing interval
    [start, start + width] [deg] touches."""
    first = math.floor(start / SECTOR_DEG)
    span = math.floor((start + width) / SECTOR_DEG) - first
    run = (1 << (min(span, N_SECTORS - 1) + 1)) - 1  # span + 1 consecutive sectors
    first = first % N_SECTORS
    return ((run << first) | (run >> (N_SECTORS - first))) & FULL_MASK


@njit(cache=True, error_model="numpy")
def octant(u, v):
    """The sector k (bearing in [45k, 45(k+1)) deg) of the box-frame direction (u, v), by
    comparisons: the sector boundaries are the axes and the diagonals."""
    if v >= 0.0 and u > 0.0:
        return 0 if v < u else 1
    if v > 0.0:  # u <= 0
        return 2 if -u < v else 3
    if u < 0.0:  # v <= 0
        return 4 if -v < -u else 5
    if v < 0.0:  # u >= 0
        return 6 if u < -v else 7
    return 0  # the zero vector: no bearing (a point at the box centre)


@njit(cache=True, error_model="numpy")
def arc_mask(first_u, first_v, last_u, last_v):
    """The sectors that the counter-clockwise arc of less than 180 deg from the direction
    (first_u, first_v) to (last_u, last_v) touches."""
    first = octant(first_u, first_v)
    span = (octant(last_u, last_v) - first) % N_SECTORS
    run = (1 << (span + 1)) - 1  # span + 1 consecutive sectors
    return ((run << first) | (run >> (N_SECTORS - first))) & FULL_MASK


@njit(cache=True, error_model="numpy", inline="always")
def centre_sectors(discs, big_r, x, y, c, s):
    """The sectors of the discs' centres strictly within `big_r` of the box at (x, y) whose x
    axis is (c, s) (the points sensor: the authors' code)."""
    mask = 0
    within = big_r * big_r  # squared distances: exact where the coordinates are integers
    for i in range(discs.shape[0]):
        dx, dy = discs[i, 0] - x, discs[i, 1] - y
        if dx * dx + dy * dy < within:
            mask |= 1 << octant(c * dx + s * dy, c * dy - s * dx)
    return mask


@njit(cache=True, error_model="numpy", inline="always")
def sector_mask(geo, sensed_walls, circles, dots, x, y, c, s):
    """s1..s8 of the box at (x, y) whose x axis is (c, s), as a mask. The arcs sensor: the
    bearing interval of each obstacle disc, each sensed wall dot and each sensed wall clipped
    to the sensor disc, in the box frame (Fig. 3) [assumed: walls count]; the points sensor:
    the obstacles' centres and the wall dots in range, wall segments by their interval. The
    intervals' ends are found as directions, rotated by the half-angle's cosine and sine, and
    placed in sectors by `octant`; no arctangent."""
    big_r = geo[SENSOR_R]
    sensed_dots = dots if geo[DOTS_SENSED] != 0.0 else dots[:0]
    if geo[SENSOR_POINTS] != 0.0:
        mask = centre_sectors(circles, big_r, x, y, c, s) | centre_sectors(sensed_dots, big_r, x, y, c, s)
    else:
        mask = disc_arcs(circles, big_r, x, y, c, s) | disc_arcs(sensed_dots, big_r, x, y, c, s)
    return mask | segment_arcs(sensed_walls, big_r, x, y, c, s)


@njit(cache=True, error_model="numpy", inline="always")
def disc_arcs(discs, big_r, x, y, c, s):
    """The sectors of the bearing intervals of the discs (x, y, radius) clipped to the sensor
    disc of radius `big_r` about the box at (x, y) whose x axis is (c, s) (Fig. 3)."""
    mask = 0
    for i in range(discs.shape[0]):
        dx, dy = discs[i, 0] - x, discs[i, 1] - y
        r = discs[i, 2]
        d = math.hypot(dx, dy)
        if not d - r < big_r:
            continue
        if d <= r:  # the centre inside the disc: every bearing
            return FULL_MASK
        qx, qy = c * dx + s * dy, c * dy - s * dx  # the obstacle centre in the box frame
        # Half-angle beta: the tangent lines when the tangent points lie in range, else the
        # intersection points of the obstacle and the sensor circles.
        if big_r * big_r >= d * d - r * r:
            sin_b = min(r / d, 1.0)
            cos_b = math.sqrt(1.0 - sin_b * sin_b)
        else:
            cos_b = min(max((d * d + big_r * big_r - r * r) / (2 * d * big_r), -1.0), 1.0)
            sin_b = math.sqrt(1.0 - cos_b * cos_b)
        if cos_b < 0.0:  # an arc wider than 180 deg: the sensor disc lies mostly inside the obstacle
            start = math.degrees(math.atan2(qy, qx) - math.acos(cos_b))
            mask |= interval_mask(start, 2.0 * math.degrees(math.acos(cos_b)))
            continue
        mask |= arc_mask(qx * cos_b + qy * sin_b, qy * cos_b - qx * sin_b,
                         qx * cos_b - qy * sin_b, qy * cos_b + qx * sin_b)
    return mask


@njit(cache=True, error_model="numpy", inline="always")
def segment_arcs(sensed_walls, big_r, x, y, c, s):
    """The sectors of the bearing intervals of the wall segments clipped to the sensor disc of
    radius `big_r` about the box at (x, y) whose x axis is (c, s)."""
    mask = 0
    for i in range(sensed_walls.shape[0]):
        ax, ay = sensed_walls[i, WALL_X0] - x, sensed_walls[i, WALL_Y0] - y
        if abs(ax * sensed_walls[i, WALL_NX] + ay * sensed_walls[i, WALL_NY]) > big_r * (1.0 + 1e-12):
            continue  # the wall's line lies out of range (a tangent one is left to the test below)
        wdx = sensed_walls[i, WALL_X1] - sensed_walls[i, WALL_X0]
        wdy = sensed_walls[i, WALL_Y1] - sensed_walls[i, WALL_Y0]
        # |a + t d|^2 = R^2 solved for t, then clipped to the segment [0, 1].
        qa = wdx * wdx + wdy * wdy
        qb = ax * wdx + ay * wdy
        disc = qb * qb - qa * (ax * ax + ay * ay - big_r * big_r)
        if not disc > 0:
            continue
        root = math.sqrt(disc)
        t_lo = min(max((-qb - root) / qa, 0.0), 1.0)
        t_hi = min(max((-qb + root) / qa, 0.0), 1.0)
        if not t_lo < t_hi:
            continue
        lo_x, lo_y = ax + t_lo * wdx, ay + t_lo * wdy
        hi_x, hi_y = ax + t_hi * wdx, ay + t_hi * wdy
        lo_u, lo_v = c * lo_x + s * lo_y, c * lo_y - s * lo_x  # box frame
        hi_u, hi_v = c * hi_x + s * hi_y, c * hi_y - s * hi_x
        # A segment that misses the centre subtends less than 180 deg: the short way round. One
        # through the centre lies along two opposite bearings, whose two sectors it sets.
        cross = lo_u * hi_v - lo_v * hi_u
        if cross == 0.0 and lo_u * hi_u + lo_v * hi_v < 0.0:
            mask |= (1 << octant(lo_u, lo_v)) | (1 << octant(hi_u, hi_v))
        elif cross >= 0.0:
            mask |= arc_mask(lo_u, lo_v, hi_u, hi_v)
        else:
            mask |= arc_mask(hi_u, hi_v, lo_u, lo_v)
    return mask


@njit(cache=True, error_model="numpy", inline="always")
def goal_polar(geo, x, y, theta):
    """(distance box centre -> goal point [px] (eq. 6), goal angle [deg] in [0, 360): from the
    direction box centre -> goal to the box x axis (eqs. 5 and 7))."""
    to_goal = math.atan2(geo[GOAL_Y] - y, geo[GOAL_X] - x)
    return math.hypot(x - geo[GOAL_X], y - geo[GOAL_Y]), wrap360(theta - math.degrees(to_goal))


@njit(cache=True, error_model="numpy", inline="always")
def observe_into(geo, sensed_walls, circles, dots, x, y, c, s, alpha, row, out):
    """The observation of the box at (x, y), x axis (c, s), goal angle `alpha`, into the row
    `out`: s1..s8, s9
    (eq. 5: alpha / 180 - 1) or (sin, cos) of alpha, with OBSERVE_VELOCITY the tanh of
    the box-frame velocity over its unit, in (-1, 1), with OBSERVE_MOTION the tanh of the
    last step's box-frame displacement and turn (the state `row`'s MOVE_*) over four pushes',
    and with OBSERVE_TEAM_SIZE the row's TEAM over TEAM_SIZE_UNIT, with OBSERVE_POSE the centre
    over the arena's size, (c, s) and the POSE_OBSTACLES nearest obstacle discs (by their
    surface, nearest first): each one's centre from the box centre over the arena's size and its
    radius over the height (zeros where the layout has fewer)."""
    mask = sector_mask(geo, sensed_walls, circles, dots, x, y, c, s)
    for k in range(N_SECTORS):
        out[k] = (mask >> k) & 1
    i = N_SECTORS
    if geo[SINCOS] != 0.0:
        rad = math.radians(alpha)
        out[i], out[i + 1] = math.sin(rad), math.cos(rad)
        i += 2
    else:
        out[i] = alpha / 180.0 - 1.0
        i += 1
    if geo[OBSERVE_VELOCITY] != 0.0:
        vx, vy = row[VX], row[VY]
        out[i] = math.tanh((c * vx + s * vy) / geo[SCALE_X])
        out[i + 1] = math.tanh((-s * vx + c * vy) / geo[SCALE_Y])
        out[i + 2] = math.tanh(row[SPIN] / geo[SCALE_SPIN])
        i += VELOCITY_SIZE
    if geo[OBSERVE_MOTION] != 0.0:
        mx, my = row[MOVE_X], row[MOVE_Y]
        out[i] = math.tanh((c * mx + s * my) / geo[MOTION_UNIT])
        out[i + 1] = math.tanh((-s * mx + c * my) / geo[MOTION_UNIT])
        out[i + 2] = math.tanh(row[MOVE_TURN] / geo[TURN_UNIT])
        i += MOTION_SIZE
    if geo[OBSERVE_TEAM_SIZE] != 0.0:
        out[i] = row[TEAM] / TEAM_SIZE_UNIT
        i += 1
    if geo[OBSERVE_POSE] != 0.0:
        w, h = geo[ARENA_W], geo[ARENA_H]
        out[i], out[i + 1], out[i + 2], out[i + 3] = x / w, y / h, c, s
        i += POSE_HEAD
        taken = -1  # the disc already reported (two at most: MAX_POSE_OBSTACLES)
        for _ in range(int(geo[POSE_OBSTACLES])):
            out[i], out[i + 1], out[i + 2] = 0.0, 0.0, 0.0
            nearest, best = math.inf, -1
            for k in range(circles.shape[0]):
                gap = math.hypot(circles[k, 0] - x, circles[k, 1] - y) - circles[k, 2]
                if k != taken and gap < nearest:
                    nearest, best = gap, k
            if best >= 0:
                out[i] = (circles[best, 0] - x) / w
                out[i + 1] = (circles[best, 1] - y) / h
                out[i + 2] = circles[best, 2] / h
            taken = best
            i += POSE_OBSTACLE


@njit(cache=True, error_model="numpy")
def set_headings(state):
    """The COS and SIN columns of each state's heading."""
    for b in range(state.shape[0]):
        state[b, COS], state[b, SIN] = heading(state[b, THETA])


@njit(cache=True, error_model="numpy")
def observe_batch(world, state, discs, obs):
    """The observation of each state's pose (B, N_STATE) among its obstacles discs (B, C, 3)
    into obs (B, D), its goal distance and angle and its heading's cosine and sine into the state."""
    geo, _, _, _, sensed, _, dots, _ = unpack(world)
    for b in range(state.shape[0]):
        row, circles = state[b], discs[b]
        d, alpha = goal_polar(geo, row[X], row[Y], row[THETA])
        row[DISTANCE], row[ANGLE] = d, alpha
        row[COS], row[SIN] = heading(row[THETA])
        observe_into(geo, sensed, circles, dots, row[X], row[Y], row[COS], row[SIN], alpha, row, obs[b])


# --- motion ------------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def coulomb_glide(geo, speed, loss):
    """(distance, end speed) of one step from `speed` >= 0 losing `loss` per substep: the closed
    form of dt * sum_i max(s0 - i q, 0) over the N substeps; with loss 0 the speed is kept."""
    n = geo[SUBSTEPS]
    if loss == 0.0:
        return speed * geo[DT] * n, speed
    moving = min(math.ceil(speed / loss), n)
    return geo[DT] * (moving * speed - loss * moving * (moving - 1.0) / 2.0), max(speed - n * loss, 0.0)


@njit(cache=True, error_model="numpy")
def checkpoint_contact(walls, circles, dots, points, reach, margin, x, y, c, s):
    """(obstacle, wall) of the checkpoints model at the pose (x, y) with x axis (c, s): a check
    point strictly inside an obstacle disc or a wall dot's disc, or closer than `margin` (the
    arena's dot radius) to a wall segment (the authors' code: 15 px of the obstacle centre,
    5 px of a dot). `reach`: the farthest check point from the centre (`points_reach`)."""
    obstacle, wall = False, False
    for discs, is_wall in ((circles, False), (dots, True)):
        for i in range(discs.shape[0]):
            r = discs[i, 2]
            dx, dy = discs[i, 0] - x, discs[i, 1] - y
            if dx * dx + dy * dy >= (reach + r) * (reach + r):
                continue  # no check point comes that close
            for k in range(points.shape[0]):
                px = x + c * points[k, 0] - s * points[k, 1]
                py = y + s * points[k, 0] + c * points[k, 1]
                if math.hypot(px - discs[i, 0], py - discs[i, 1]) < r:
                    if is_wall:
                        wall = True
                    else:
                        obstacle = True
                    break
    for i in range(walls.shape[0]):
        for k in range(points.shape[0]):
            px = x + c * points[k, 0] - s * points[k, 1] - walls[i, WALL_X0]
            py = y + s * points[k, 0] + c * points[k, 1] - walls[i, WALL_Y0]
            along = min(max(px * walls[i, WALL_UX] + py * walls[i, WALL_UY], 0.0), walls[i, WALL_LENGTH])
            if math.hypot(px - along * walls[i, WALL_UX], py - along * walls[i, WALL_UY]) < margin:
                wall = True
                break
    return obstacle, wall


@njit(cache=True, error_model="numpy", inline="always")
def move_box(geo, effects, regions, walls, circles, dots, points, counts, rects, row):
    """Steps 1-3 of the module docstring for one box: the pose reached, the velocity it carries
    on, and (obstacle, wall) contact during the step (or at its end, the checkpoints model)."""
    x, y, theta = row[X], row[Y], row[THETA]
    push_x, push_y, turn = 0.0, 0.0, 0.0
    for k in range(N_ACTIONS):  # summed effects, region by region
        push_x += counts[k] * effects[k, 0]
        push_y += counts[k] * effects[k, 1]
        turn += counts[k] * effects[k, 2]
    c, s = row[COS], row[SIN]  # of the heading, made when it was reached
    dx, dy = c * push_x - s * push_y, s * push_x + c * push_y  # the translation rotated to the world
    n_rects, reach = body_rects(geo, regions, counts, rects)
    model = geo[MOMENTUM]
    vx, vy, spin = 0.0, 0.0, 0.0
    coulomb = model == 2.0
    # The Coulomb glide's speed, spin, direction and spin sign, for its polyline contact test.
    speed, sspin, ux, uy, sign, distance, angle = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if model != 0.0:
        gain = geo[GAIN]
        svx, svy, sspin = row[VX] + dx * gain, row[VY] + dy * gain, row[SPIN] + turn * gain
        if not (math.isfinite(svx) and math.isfinite(svy) and math.isfinite(sspin)):
            raise FloatingPointError("momentum: a box reached a non-finite velocity")
        if model == 1.0:
            # Translation and turn scale with the same sum of keep^i: a straight chord in (x, y, theta).
            travel = geo[VISCOUS_TRAVEL]
            dx, dy, turn = svx * travel, svy * travel, sspin * travel
            left = geo[KEEP] ** geo[SUBSTEPS]
            vx, vy, spin = svx * left, svy * left, sspin * left
        else:
            speed = math.hypot(svx, svy)
            ux, uy = (svx / speed, svy / speed) if speed > 0.0 else (0.0, 0.0)
            sign = 1.0 if sspin > 0.0 else (-1.0 if sspin < 0.0 else 0.0)
            distance, end_speed = coulomb_glide(geo, speed, geo[SPEED_LOSS])
            angle, end_spin = coulomb_glide(geo, abs(sspin), geo[SPIN_LOSS])
            dx, dy, turn = ux * distance, uy * distance, sign * angle
            vx, vy, spin = ux * end_speed, uy * end_speed, sign * end_spin
        if not (math.isfinite(x + dx) and math.isfinite(y + dy) and math.isfinite(theta + turn)
                and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(spin)):
            raise FloatingPointError("momentum: a box reached a non-finite pose or velocity")
    if geo[CHECKPOINTS] != 0.0:
        c1, s1 = heading(theta + turn)
        obstacle, wall = checkpoint_contact(walls, circles, dots, points, geo[POINTS_REACH], geo[DOT_RADIUS],
                                            x + dx, y + dy, c1, s1)
    elif not coulomb:
        obstacle, wall = swept_contact(geo, walls, circles, dots, rects, n_rects, reach, x, y, theta, c, s,
                                       dx, dy, turn)
    else:
        # Speed and spin fall at their own rates: the path is the polyline of the N substeps,
        # each straight in (x, y, theta) as pymunk moves the box.
        path = distance + abs(math.radians(angle)) * reach
        gap_o, gap_w = gaps_at(walls, circles, dots, rects, n_rects, reach, path, x, y, theta, c, s)
        obstacle, wall = gap_o <= 0.0, gap_w <= 0.0
        if min(gap_o, gap_w) <= path:
            px, py, pt = x, y, theta
            for i in range(int(geo[SUBSTEPS])):
                ds = max(speed - i * geo[SPEED_LOSS], 0.0) * geo[DT]
                dth = max(abs(sspin) - i * geo[SPIN_LOSS], 0.0) * geo[DT]
                if ds == 0.0 and dth == 0.0:
                    break
                hit_o, hit_w = swept_contact(geo, walls, circles, dots, rects, n_rects, reach, px, py, pt,
                                             math.nan, math.nan, ux * ds, uy * ds, sign * dth)
                obstacle, wall = obstacle or hit_o, wall or hit_w
                px, py, pt = px + ux * ds, py + uy * ds, pt + sign * dth
    return x + dx, y + dy, wrap360(theta + turn), vx, vy, spin, obstacle, wall


# --- the step of a batch ----------------------------------------------------------------------

@njit(cache=True, error_model="numpy", inline="always")
def finish_box(geo, sensed, circles, dots, row, obstacle, wall, obs_row, out_row):
    """Steps 4-7 of the module docstring for the box whose state `row` holds the pose its step
    reached (and the goal distance and angle, and the heading's COS and SIN, of the pose
    before): the reward terms, the reward, the flags and the pose into `out_row`, the
    observation into `obs_row`, the state advanced."""
    x, y, theta = row[X], row[Y], row[THETA]
    contact = obstacle or wall
    touched = row[TOUCHED] != 0.0 or contact
    c, s = heading(theta)
    corner_x = x + geo[HW] * abs(c) + geo[HL] * abs(s)  # the box's farthest x
    reached = corner_x > geo[SUCCESS_X] if geo[STRICT_GOAL] != 0.0 else corner_x >= geo[SUCCESS_X]
    success = reached and not (touched and geo[CONTACT_VOIDS] != 0.0)
    distance, alpha = goal_polar(geo, x, y, theta)
    r_dis = (row[DISTANCE] - distance) * geo[DIST_COEF]  # eq. (6)
    if geo[ROTATION_TURN] != 0.0:  # cos of the step's own turn, from the two headings
        r_rot = min(c * row[COS] + s * row[SIN], 1.0) - geo[ROT_OFFSET]
    else:
        r_rot = math.cos(math.radians(alpha - row[ANGLE])) - geo[ROT_OFFSET]  # eq. (7)
    r_col = geo[COLLISION] if contact else 0.0  # eq. (8)
    r_goal = geo[GOAL_REWARD] if success else 0.0  # eq. (9)
    row[DISTANCE], row[ANGLE], row[TOUCHED] = distance, alpha, 1.0 if touched else 0.0
    row[COS], row[SIN] = c, s
    observe_into(geo, sensed, circles, dots, x, y, c, s, alpha, row, obs_row)
    row[STEPS] += 1.0
    terminated = success or (contact and geo[TERMINATE] != 0.0)
    truncated = not terminated and row[STEPS] >= geo[MAX_STEPS]
    out_row[OUT_X], out_row[OUT_Y], out_row[OUT_THETA] = x, y, theta
    out_row[OUT_DIS], out_row[OUT_ROT], out_row[OUT_COL], out_row[OUT_GOAL] = r_dis, r_rot, r_col, r_goal
    # eq. (10)
    out_row[OUT_REWARD] = r_dis * geo[W_DIS] + r_rot * geo[W_ROT] + r_col * geo[W_COL] + r_goal * geo[W_GOAL]
    out_row[OUT_OBSTACLE] = 1.0 if obstacle else 0.0
    out_row[OUT_WALL] = 1.0 if wall else 0.0
    out_row[OUT_SUCCESS] = 1.0 if success else 0.0
    out_row[OUT_TERMINATED] = 1.0 if terminated else 0.0
    out_row[OUT_TRUNCATED] = 1.0 if truncated else 0.0
    out_row[OUT_STEPS] = row[STEPS]


@njit(cache=True, error_model="numpy", inline="always")
def record_motion(row, x, y, theta):
    """The state row's MOVE_* from its pose to the pose (x, y, theta) the step reached; the turn
    wrapped to [-180, 180)."""
    row[MOVE_X], row[MOVE_Y] = x - row[X], y - row[Y]
    row[MOVE_TURN] = wrap360(theta - row[THETA] + 180.0) - 180.0


@njit(cache=True, error_model="numpy")
def motions_into(state, poses):
    """`record_motion` of each state row to poses (B, 3) (the pymunk backend's step)."""
    for b in range(state.shape[0]):
        record_motion(state[b], poses[b, 0], poses[b, 1], poses[b, 2])


@njit(cache=True, error_model="numpy", inline="always")
def restart(geo, row):
    """Autoreset of one box: back at the start pose, at rest, no steps, nothing touched."""
    row[X], row[Y], row[THETA] = geo[START_X], geo[START_Y], geo[START_THETA]
    row[COS], row[SIN] = heading(row[THETA])
    row[VX], row[VY], row[SPIN] = 0.0, 0.0, 0.0
    row[MOVE_X], row[MOVE_Y], row[MOVE_TURN] = 0.0, 0.0, 0.0
    row[DISTANCE], row[ANGLE] = goal_polar(geo, row[X], row[Y], row[THETA])
    row[STEPS], row[TOUCHED] = 0.0, 0.0


@intrinsic
def borrowed(typingctx, array):
    """`array` without its reference: views of it (a box's row, the world's tables) then make no
    atomic increment and decrement of a reference count, which took 22 % of a step of 1000 boxes
    (perf, 22 Dec) and, on two threads, made them contend for one cache line. Valid while
    `array` is, which the caller of a step holds for the call."""
    def codegen(context, builder, signature, args):
        source = context.make_array(signature.args[0])(context, builder, value=args[0])
        view = context.make_array(signature.args[0])(context, builder)
        for field in ("nitems", "itemsize", "data", "shape", "strides"):
            setattr(view, field, getattr(source, field))
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()
    return array(array), codegen


@njit(cache=True, error_model="numpy")
def step_boxes(world, state, discs, actions, obs, out, autoreset, first, last):
    """`step_batch` of the boxes first..last-1, on borrowed arrays."""
    geo, effects, regions, walls, sensed, _, dots, points = unpack(world)
    counts = np.zeros(N_ACTIONS)
    rects = np.zeros((1 + N_ACTIONS, 4))
    for b in range(first, last):
        circles = discs[b]
        counts[:] = 0.0
        for i in range(actions.shape[1]):
            if actions[b, i] >= 0:
                counts[actions[b, i]] += 1.0
        row = state[b]
        x, y, theta, vx, vy, spin, obstacle, wall = move_box(geo, effects, regions, walls, circles, dots,
                                                             points, counts, rects, row)
        record_motion(row, x, y, theta)
        row[X], row[Y], row[THETA], row[VX], row[VY], row[SPIN] = x, y, theta, vx, vy, spin
        finish_box(geo, sensed, circles, dots, row, obstacle, wall, obs[b], out[b])
        if autoreset and (out[b, OUT_TERMINATED] != 0.0 or out[b, OUT_TRUNCATED] != 0.0):
            restart(geo, row)


@njit(cache=True, error_model="numpy")
def step_batch(world, state, discs, actions, obs, out, autoreset):
    """One kinematic step of every box. `state` (B, N_STATE) is advanced in place among each
    box's obstacles discs (B, C, 3) (the scenario's, or its episode's drawn layout); `actions`
    (B, n) are the agents' regions 0..5, negative for one who sits out; the observation of the
    pose reached goes into obs (B, D), the rest into out (B, N_OUT). With `autoreset` a box
    whose episode ended is put back at the start (its obs row stays the final one)."""
    n_boxes = state.shape[0]
    step_boxes(borrowed(world), borrowed(state), borrowed(discs), borrowed(actions), borrowed(obs),
               borrowed(out), autoreset, n_boxes - n_boxes, n_boxes)  # first: an int64, not a literal 0


@njit(cache=True, error_model="numpy")
def step_share(world, state, discs, actions, obs, out, autoreset, first, last):
    """`step_boxes` of the boxes first..last-1 on one of Numba's threads: whether a box's step
    raised. An exception raised on a thread other than the caller's is lost, so it is caught here
    (a try in the threaded loop itself would keep it from running in parallel)."""
    try:
        step_boxes(world, state, discs, actions, obs, out, autoreset, first, last)
    except Exception:  # noqa: BLE001 (Numba catches no narrower class)
        return True
    return False


@njit(cache=True, error_model="numpy", parallel=True)
def step_batch_threads(world, state, discs, actions, obs, out, autoreset, shares):
    """`step_batch` in `shares` contiguous shares of the boxes on Numba's threads: a box's step
    reads and writes only its own rows, so the bits are `step_batch`'s. Returns whether a box's
    step raised; the state is then partly advanced, and the caller steps again from its copy on
    one thread (`step_batch`) for the error itself."""
    world, state, discs, actions = borrowed(world), borrowed(state), borrowed(discs), borrowed(actions)
    obs, out = borrowed(obs), borrowed(out)
    n_boxes = state.shape[0]
    failed = np.zeros(shares, dtype=np.bool_)
    for share in prange(shares):
        failed[share] = step_share(world, state, discs, actions, obs, out,
                                   autoreset, share * n_boxes // shares, (share + 1) * n_boxes // shares)
    return failed.any()


@njit(cache=True, error_model="numpy")
def finish_batch(world, state, discs, contacts, obs, out, autoreset):
    """Steps 4-7 for boxes another backend (pymunk) has moved: `state` holds the poses and
    velocities it reached, contacts (B, 2) its obstacle and wall contact."""
    geo, _, _, _, sensed, _, dots, _ = unpack(world)
    for b in range(state.shape[0]):
        row = state[b]
        finish_box(geo, sensed, discs[b], dots, row, contacts[b, 0], contacts[b, 1], obs[b], out[b])
        if autoreset and (out[b, OUT_TERMINATED] != 0.0 or out[b, OUT_TRUNCATED] != 0.0):
            restart(geo, row)


def box_vertices(scenario: Scenario, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (..., 4, 2) world corners [px], counter-clockwise from (+x, +y)."""
    poses = np.asarray(poses, dtype=np.float64)
    signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    local = signs * np.array([scenario.box.half_width, scenario.box.half_length])
    rad = np.deg2rad(poses[..., 2])[..., None]
    cos, sin = np.cos(rad), np.sin(rad)
    x = poses[..., 0:1] + cos * local[:, 0] - sin * local[:, 1]
    y = poses[..., 1:2] + sin * local[:, 0] + cos * local[:, 1]
    return np.stack([x, y], axis=-1)


def obstacle_discs(scenario: Scenario) -> np.ndarray:
    """(C, 3) the obstacles of the nominal layout as discs: x, y, radius [px]."""
    return np.array([(o.x, o.y, o.radius) for o in scenario.obstacles], dtype=np.float64)


def start_problem(scenario: Scenario, pose: tuple[float, float, float],
                  circles: np.ndarray | None = None) -> tuple[str, str] | None:
    """Why the box cannot start at `pose` among the obstacle discs `circles` (C, 3) (default:
    the scenario's), as (the scenario field to blame, the reason): it touches an obstacle or a
    wall, or already reaches the success line; None where it can."""
    if scenario.contact.model == "checkpoints":
        touching = any(_checkpoint_contact_at(scenario, pose, circles))
    else:
        touching = float(clearance(scenario, np.array([pose], dtype=np.float64), circles)[0]) <= 0.0
    if touching:
        return "start", f"the start pose {tuple(pose)} touches an obstacle or a wall"
    rad = math.radians(pose[2])
    ext = scenario.box.half_width * abs(math.cos(rad)) + scenario.box.half_length * abs(math.sin(rad))
    if pose[0] + ext >= scenario.goal.success_x:
        return ("goal.success_x", f"the start pose {tuple(pose)} already reaches the success line "
                                  f"x = {scenario.goal.success_x}")
    return None


def check_start(scenario: Scenario) -> None:
    """A ValueError unless the start pose lies clear of every obstacle and wall and short of the
    success line."""
    problem = start_problem(scenario, scenario.start_pose)
    if problem is not None:
        raise ValueError(f"scenario {problem[0]}: {problem[1]}")


def _checkpoint_contact_at(scenario: Scenario, pose: tuple[float, float, float],
                           circles: np.ndarray | None = None) -> tuple[bool, bool]:
    """(obstacle, wall) of the checkpoints model at `pose`."""
    rad = math.radians(pose[2])
    circles = obstacle_discs(scenario) if circles is None else circles
    points = np.array(scenario.contact.points, dtype=np.float64).reshape(-1, 2)
    return checkpoint_contact(wall_table(scenario.arena.walls), circles, dot_table(scenario), points,
                              points_reach(points), scenario.arena.dot_radius, float(pose[0]),
                              float(pose[1]), math.cos(rad), math.sin(rad))


@njit(cache=True, error_model="numpy")
def _clearances(walls, circles, dots, rects, poses, out):
    reach = math.hypot(rects[0, 2], rects[0, 3])
    for b in range(poses.shape[0]):
        if not (math.isfinite(poses[b, 0]) and math.isfinite(poses[b, 1]) and math.isfinite(poses[b, 2])):
            out[b] = math.nan  # no gap of a pose that is not one
            continue
        obstacle_gap, wall_gap = gaps_at(walls, circles, dots, rects, 1, reach, math.inf, poses[b, 0],
                                         poses[b, 1], poses[b, 2], math.nan, math.nan)
        out[b] = min(obstacle_gap, wall_gap)


def clearance(scenario: Scenario, poses: np.ndarray, circles: np.ndarray | None = None) -> np.ndarray:
    """(..., 3) poses -> (...,) gap [px] between the box and the nearest obstacle (of the discs
    `circles` (C, 3), default the scenario's) or wall; negative where the box overlaps one:
    minus the depth of the deepest overlap."""
    poses = np.asarray(poses, dtype=np.float64)
    flat = np.ascontiguousarray(poses.reshape(-1, 3))
    box = np.array([[0.0, 0.0, scenario.box.half_width, scenario.box.half_length]])
    walls = wall_table(scenario.arena.walls)
    circles = obstacle_discs(scenario) if circles is None else np.ascontiguousarray(circles, dtype=np.float64)
    out = np.empty(flat.shape[0])
    _clearances(walls, circles, dot_table(scenario), box, flat, out)
    return out.reshape(poses.shape[:-1])


@njit(cache=True, error_model="numpy")
def _box_sweeps(world, starts, motions, hits):
    geo, _, _, walls, _, circles, dots, _ = unpack(world)
    rects = np.zeros((1, 4))
    rects[0, 2], rects[0, 3] = geo[HW], geo[HL]
    reach = geo[BOX_REACH]
    for b in range(starts.shape[0]):
        obstacle, wall = swept_contact(geo, walls, circles, dots, rects, 1, reach, starts[b, 0], starts[b, 1],
                                       starts[b, 2], math.nan, math.nan, motions[b, 0], motions[b, 1],
                                       motions[b, 2])
        hits[b, 0], hits[b, 1] = obstacle, wall


def box_sweeps(world: World, starts: np.ndarray, motions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(obstacle, wall) (K,) bool: whether the box alone, moved from `starts` (K, 3) by `motions`
    (K, 3) (world translation [px] and turn [deg]), touches an obstacle or a wall on the way."""
    hits = np.zeros((len(starts), 2), dtype=np.bool_)
    _box_sweeps(world.data, np.ascontiguousarray(starts, dtype=np.float64),
                np.ascontiguousarray(motions, dtype=np.float64), hits)
    return hits[:, 0], hits[:, 1]


invalidate_stale(globals(), [regions])  # N_ACTIONS and PUSH_REGIONS are frozen into the step
