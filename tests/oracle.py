"""Brute-force oracles of the box-pushing world, in plain numpy, written from SPEC.md.

Nothing here imports sim.kernel (nor the other sim modules that compute geometry): the
tests compare the compiled kernel with these slow, obviously-correct versions.

- static contact: the box (a rectangle) against a disc by clamping the disc's centre to the
  rectangle, against a segment by the separating-axis theorem (the two box axes and the
  segment's normal); a gap <= 0 is contact (touching counts);
- swept contact: the static test at thousands of poses along the motion;
- sector bits: points of the obstacle discs and of the sensed walls within the sensor range,
  their bearings in the box frame binned into the 8 sectors of 45 deg;
- goal polar, s9 and the reward terms of eqs. (5)-(10).

Poses are (x [px], y [px], theta [deg]); a rectangle is (cx, cy, hx, hy) in the box frame
(centre and half extents), so that agent bodies can be tested like the box.
"""

from __future__ import annotations

import math

import numpy as np

N_SECTORS = 8


def to_box_frame(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, 3) poses, (N, K, 2) or (K, 2) world points -> (N, K, 2) box-frame coordinates."""
    poses = np.asarray(poses, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim == 2:
        points = points[None]  # the same points for every pose
    rad = np.deg2rad(poses[:, 2])[:, None]
    c, s = np.cos(rad), np.sin(rad)
    dx = points[..., 0] - poses[:, 0:1]
    dy = points[..., 1] - poses[:, 1:2]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def rect_corners_world(poses: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    """(N, 4, 2) world corners of the box-frame rectangle `rect` at each pose."""
    poses = np.asarray(poses, dtype=np.float64)
    cx, cy, hx, hy = rect
    local = np.array([[cx + hx, cy + hy], [cx - hx, cy + hy], [cx - hx, cy - hy], [cx + hx, cy - hy]])
    rad = np.deg2rad(poses[:, 2])[:, None]
    c, s = np.cos(rad), np.sin(rad)
    x = poses[:, 0:1] + c * local[:, 0] - s * local[:, 1]
    y = poses[:, 1:2] + s * local[:, 0] + c * local[:, 1]
    return np.stack([x, y], axis=-1)


def circle_gap(poses: np.ndarray, rect, circle: tuple[float, float, float]) -> np.ndarray:
    """(N,) signed gap [px] between the rectangle at each pose and the disc (x, y, r): the
    distance from the disc's centre to its clamp onto the rectangle, minus r; where the centre
    lies inside the rectangle, minus (r + its distance to the nearest edge)."""
    cx, cy, hx, hy = rect
    q = to_box_frame(poses, np.array([[circle[0], circle[1]]]))[:, 0] - [cx, cy]
    clamped = np.clip(q, [-hx, -hy], [hx, hy])
    outside = np.hypot(q[:, 0] - clamped[:, 0], q[:, 1] - clamped[:, 1])
    inside = np.minimum(hx - np.abs(q[:, 0]), hy - np.abs(q[:, 1]))
    return np.where(outside > 0, outside, -inside) - circle[2]


def _point_segment_distance(px, py, ax, ay, bx, by):
    """Distance from the points (px, py) to the segments (ax, ay) -> (bx, by), arrays alike."""
    dx, dy = bx - ax, by - ay
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    return np.hypot(px - ax - t * dx, py - ay - t * dy)


def _point_rect_distance(px, py, hx, hy):
    """Distance from the points (px, py) to the centred rectangle [-hx, hx] x [-hy, hy] (0 inside)."""
    return np.hypot(px - np.clip(px, -hx, hx), py - np.clip(py, -hy, hy))


def segment_gap(poses: np.ndarray, rect, segment: tuple[float, float, float, float]) -> np.ndarray:
    """(N,) signed gap [px] between the rectangle at each pose and the segment (x0, y0, x1, y1).

    Separating-axis theorem on the rectangle's two axes and the segment's normal: where some
    axis separates them the gap is their distance (the nearest pair of two convex polygons has
    a vertex of one: the segment's ends against the rectangle, the corners against the
    segment); where none does it is minus the smallest overlap of their projections (the
    penetration depth).
    """
    poses = np.asarray(poses, dtype=np.float64)
    cx, cy, hx, hy = rect
    ends = to_box_frame(poses, np.array([segment[:2], segment[2:]], dtype=np.float64))  # (N, 2, 2)
    ax, ay = ends[:, 0, 0] - cx, ends[:, 0, 1] - cy
    bx, by = ends[:, 1, 0] - cx, ends[:, 1, 1] - cy
    # Projections on the box axes: the rectangle is [-h, h], the segment [min, max] of its ends.
    lo_x, hi_x = np.minimum(ax, bx), np.maximum(ax, bx)
    lo_y, hi_y = np.minimum(ay, by), np.maximum(ay, by)
    separated = (lo_x > hx) | (hi_x < -hx) | (lo_y > hy) | (hi_y < -hy)
    depth = np.minimum(np.minimum(hi_x + hx, hx - lo_x), np.minimum(hi_y + hy, hy - lo_y))
    # The segment's normal: the segment projects to one value, the rectangle to centre +- extent.
    length = np.hypot(bx - ax, by - ay)
    nx, ny = -(by - ay) / length, (bx - ax) / length
    p = np.abs(ax * nx + ay * ny)
    extent = hx * np.abs(nx) + hy * np.abs(ny)
    separated |= p > extent
    depth = np.minimum(depth, extent - p)
    # Distance when separated: segment ends to the rectangle, corners to the segment.
    distance = np.minimum(_point_rect_distance(ax, ay, hx, hy), _point_rect_distance(bx, by, hx, hy))
    for sx, sy in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)):
        distance = np.minimum(distance, _point_segment_distance(sx, sy, ax, ay, bx, by))
    return np.where(separated, distance, -depth)


def gaps(scenario, poses: np.ndarray, rects=None) -> tuple[np.ndarray, np.ndarray]:
    """(obstacle gap, wall gap), each (N,) [px]: the least gap of the bodies `rects` (default:
    the box alone) at each pose to any obstacle disc and to any wall segment (inf if none)."""
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if rects is None:
        rects = [(0.0, 0.0, scenario.box.half_width, scenario.box.half_length)]
    obstacle = np.full(len(poses), np.inf)
    wall = np.full(len(poses), np.inf)
    for rect in rects:
        for o in scenario.obstacles:
            obstacle = np.minimum(obstacle, circle_gap(poses, rect, (o.x, o.y, o.radius)))
        for w in scenario.arena.walls:
            wall = np.minimum(wall, segment_gap(poses, rect, w))
    return obstacle, wall


def agent_rects(scenario, counts) -> list[tuple[float, float, float, float]]:
    """The box and its agents' bodies as box-frame rectangles (the agent_bodies reading): the c
    agents of a region fill a rectangle from the region's contact point outwards, against the
    push direction, c * size deep and size wide (SPEC.md's table of contact points and push
    directions, written out here)."""
    hw, hl, size = scenario.box.half_width, scenario.box.half_length, scenario.agents.size
    rects = [(0.0, 0.0, hw, hl)]
    if size <= 0:
        return rects
    # (contact x, contact y, outward x, outward y) of a1..a6: outward = minus the push direction.
    table = [(0, hl, 0, 1), (-hw, hl, -1, 0), (-hw, -hl, -1, 0), (0, -hl, 0, -1), (hw, -hl, 1, 0),
             (hw, hl, 1, 0)]
    for (px, py, ox, oy), c in zip(table, counts):
        if c == 0:
            continue
        depth = c * size
        cx, cy = px + ox * depth / 2, py + oy * depth / 2
        hx = depth / 2 if ox else size / 2
        hy = depth / 2 if oy else size / 2
        rects.append((cx, cy, hx, hy))
    return rects


def motion_poses(start, motion, n: int = 4001) -> np.ndarray:
    """(n, 3) poses evenly along the straight motion (dx, dy, dtheta) from `start`."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(start, dtype=np.float64) + s * np.asarray(motion, dtype=np.float64)


def swept_gaps(scenario, start, motion, rects=None, n: int = 4001) -> tuple[float, float]:
    """(least obstacle gap, least wall gap) [px] over n poses sampled along the motion."""
    o, w = gaps(scenario, motion_poses(start, motion, n), rects)
    return float(o.min()), float(w.min())


def swept_gaps_batch(scenario, starts, motions, n: int = 4001,
                     chunk: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """(K,) least obstacle and wall gaps of the box along K motions from K starts, n samples each."""
    starts, motions = np.asarray(starts, dtype=np.float64), np.asarray(motions, dtype=np.float64)
    s = np.linspace(0.0, 1.0, n)[None, :, None]
    out_o, out_w = np.empty(len(starts)), np.empty(len(starts))
    for i in range(0, len(starts), chunk):
        poses = (starts[i:i + chunk, None] + s * motions[i:i + chunk, None]).reshape(-1, 3)
        o, w = gaps(scenario, poses)
        out_o[i:i + chunk] = o.reshape(-1, n).min(axis=1)
        out_w[i:i + chunk] = w.reshape(-1, n).min(axis=1)
    return out_o, out_w


def push_motion(pose, counts, distance: float = 5.0, rotation: float = 10.0) -> np.ndarray:
    """(dx, dy, dtheta) in the world of the summed pushes `counts` (a1..a6) at `pose`: SPEC.md's
    table (5 px per push; 10 deg per corner push, a2 and a5 clockwise), turned by the heading."""
    table = np.array([[0, -1, 0], [1, 0, -1], [1, 0, 1], [0, 1, 0], [-1, 0, -1], [-1, 0, 1]], dtype=float)
    local = np.asarray(counts, dtype=float) @ (table * [distance, distance, rotation])
    th = math.radians(pose[2])
    return np.array([math.cos(th) * local[0] - math.sin(th) * local[1],
                     math.sin(th) * local[0] + math.cos(th) * local[1], local[2]])


# --- sensors ----------------------------------------------------------------------------------

def _disc_points(x: float, y: float, r: float, rings: int = 6, around: int = 1440) -> np.ndarray:
    """(K, 2) points of the disc: its centre and `rings` circles out to its boundary."""
    radii = np.linspace(r / rings, r, rings)
    angles = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    ring = np.stack([np.outer(radii, np.cos(angles)).ravel(), np.outer(radii, np.sin(angles)).ravel()], 1)
    return np.vstack([[0.0, 0.0], ring]) + [x, y]


def _segment_points(wall, spacing: float = 0.05) -> np.ndarray:
    x0, y0, x1, y1 = wall
    n = max(2, int(math.hypot(x1 - x0, y1 - y0) / spacing) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.array([x0, y0]) + t * np.array([x1 - x0, y1 - y0])


def sensed_points(scenario) -> np.ndarray:
    """(K, 2) sample points of everything the sensor sees, the obstacle discs and the sensed
    walls, sorted by x (so that `sector_bits` can take the points near a pose by bisection)."""
    parts = [_disc_points(o.x, o.y, o.radius) for o in scenario.obstacles]
    if scenario.sensor.walls_sensed:
        parts += [_segment_points(w) for w in scenario.arena.walls]
    points = np.vstack(parts)
    return points[np.argsort(points[:, 0], kind="stable")]


def sector_bits(scenario, pose, points: np.ndarray | None = None, margin: float = 0.0) -> np.ndarray:
    """(8,) 0/1: sector k is set if a sampled point lies within the sensor range of the box centre
    at a box-frame bearing in [45k, 45(k+1)) deg. `points`: `sensed_points(scenario)`. With a
    `margin` [deg], only points at least that far from a sector boundary count (a bearing that
    rounds onto a boundary may belong to either sector)."""
    if points is None:
        points = sensed_points(scenario)
    bits = np.zeros(N_SECTORS, dtype=int)
    # The sensor disc around a centre inside an obstacle is seen at every bearing.
    for o in scenario.obstacles:
        if math.hypot(o.x - pose[0], o.y - pose[1]) < o.radius:
            bits[:] = 1
            return bits
    big_r = scenario.sensor.range
    lo, hi = np.searchsorted(points[:, 0], [pose[0] - big_r, pose[0] + big_r])
    near = points[lo:hi]
    near = near[np.abs(near[:, 1] - pose[1]) < big_r]
    q = to_box_frame(np.array([pose], dtype=float), near)[0]
    dist = np.hypot(q[:, 0], q[:, 1])
    q = q[(dist < big_r) & (dist > 0)]
    bearing = np.degrees(np.arctan2(q[:, 1], q[:, 0])) % 360.0
    if margin > 0:
        off = bearing % 45.0
        bearing = bearing[(off >= margin) & (off <= 45.0 - margin)]
    sector = np.minimum((bearing // 45.0).astype(int), N_SECTORS - 1)
    bits[np.unique(sector)] = 1
    return bits


# --- goal, observation, reward ------------------------------------------------------------------

def goal_polar(scenario, pose) -> tuple[float, float]:
    """(distance box centre -> goal point [px], alpha [deg] in [0, 360)): alpha is the angle from
    the direction box centre -> goal to the box x axis (SPEC.md, Observation)."""
    gx, gy = scenario.goal.x, scenario.goal.y
    to_goal = math.degrees(math.atan2(gy - pose[1], gx - pose[0]))
    return math.hypot(gx - pose[0], gy - pose[1]), (pose[2] - to_goal) % 360.0


def s9(scenario, pose) -> float:
    """eq. (5): theta' = theta / 180 - 1."""
    return goal_polar(scenario, pose)[1] / 180.0 - 1.0


def reaches_goal_line(scenario, pose) -> bool:
    """A box corner at x >= goal.success_x."""
    th = math.radians(pose[2])
    hw, hl = scenario.box.half_width, scenario.box.half_length
    xs = [pose[0] + math.cos(th) * sx * hw - math.sin(th) * sy * hl for sx in (-1, 1) for sy in (-1, 1)]
    return max(xs) >= scenario.goal.success_x


def reward_terms(scenario, before, after, contact: bool, success: bool) -> np.ndarray:
    """(R_dis, R_rot, R_col, R_goal) of eqs. (6)-(9) for a step from pose `before` to `after`."""
    r = scenario.reward
    d0, a0 = goal_polar(scenario, before)
    d1, a1 = goal_polar(scenario, after)
    return np.array([(d0 - d1) * r.distance_coef, math.cos(math.radians(a1 - a0)) - r.rotation_offset,
                     r.collision if contact else 0.0, r.goal if success else 0.0])


def total_reward(scenario, terms: np.ndarray) -> float:
    """eq. (10)."""
    r = scenario.reward
    return float(np.dot(terms, [r.weight_distance, r.weight_rotation, r.weight_collision, r.weight_goal]))
