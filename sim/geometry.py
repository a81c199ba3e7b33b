"""Box geometry: corners, contact with the obstacle and walls (static and swept), the goal test.

Poses are arrays (..., 3) of (x [px], y [px], theta [deg]); theta is the
angle of the box x axis, counter-clockwise from world +x.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from sim.layout import Layout

# Corner signs in units of the half extents, counter-clockwise.
_CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def box_vertices(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (..., 4, 2) world corners [px]."""
    poses = np.asarray(poses, dtype=np.float64)
    local = _CORNER_SIGNS * np.array([layout.half_width, layout.half_length])
    rad = np.deg2rad(poses[..., 2])[..., None]
    cos, sin = np.cos(rad), np.sin(rad)
    x = poses[..., 0:1] + cos * local[:, 0] - sin * local[:, 1]
    y = poses[..., 1:2] + sin * local[:, 0] + cos * local[:, 1]
    return np.stack([x, y], axis=-1)


def vertex_xy(layout: Layout, pose: tuple[float, float, float]) -> np.ndarray:
    """The (4, 2) corners of one pose."""
    return box_vertices(layout, np.asarray(pose, dtype=np.float64))


def obstacle_contact_at(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (...,) whether the box touches the obstacle (touching counts).

    Exact: the circle centre in the box frame, clamped to the rectangle.
    """
    return _rect_distance(layout, _obstacle_in_box_frame(layout, poses)) <= layout.obstacle_radius


def half_extents(layout: Layout, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) poses -> half the box's world-axis extents along x and along y [px]."""
    rad = np.deg2rad(poses[..., 2])
    cos, sin = np.abs(np.cos(rad)), np.abs(np.sin(rad))
    return (layout.half_width * cos + layout.half_length * sin,
            layout.half_width * sin + layout.half_length * cos)


def wall_clearance(layout: Layout, poses: np.ndarray) -> dict[str, np.ndarray]:
    """(..., 3) poses -> {wall name: (...,) gap between box and wall [px]}, <= 0 is contact.

    One entry per wall the layout names. The walls are the lines
    y = arena_height (top), y = 0 (bottom) and x = 0 (left). The top and
    bottom walls end at the open side x = arena_width, but a box that reaches
    past it has crossed the goal line first, so the lines can be taken whole.
    """
    ext_x, ext_y = half_extents(layout, poses)
    gap = {"top": layout.arena_height - (poses[..., 1] + ext_y),
           "bottom": poses[..., 1] - ext_y,
           "left": poses[..., 0] - ext_x}
    return {name: gap[name] for name in layout.walls}


def wall_contacts_at(layout: Layout, poses: np.ndarray, slack: np.ndarray | float = 0.0
                     ) -> np.ndarray:
    """(..., 3) poses -> (...,) whether the box comes within `slack` px of any wall."""
    hit = np.zeros(np.shape(poses)[:-1], dtype=bool)
    for gap in wall_clearance(layout, poses).values():
        hit |= gap <= slack
    return hit


def static_contact(layout: Layout, pose: tuple[float, float, float]) -> dict[str, bool]:
    """Contact of one pose, by name: obstacle, and each wall the layout names."""
    pose = np.asarray(pose, dtype=np.float64)
    walls = wall_clearance(layout, pose)
    return {"obstacle": bool(obstacle_contact_at(layout, pose))} | {
        name: bool(gap <= 0.0) for name, gap in walls.items()}


def _obstacle_in_box_frame(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (..., 2) obstacle centre in each box frame [px]."""
    rad = np.deg2rad(poses[..., 2])
    cos, sin = np.cos(rad), np.sin(rad)
    dx = layout.obstacle_x - poses[..., 0]
    dy = layout.obstacle_y - poses[..., 1]
    return np.stack([cos * dx + sin * dy, cos * dy - sin * dx], axis=-1)


def _rect_distance(layout: Layout, q: np.ndarray) -> np.ndarray:
    """Distance from box-frame points (..., 2) to the box rectangle; 0 inside [px]."""
    ex = np.maximum(np.abs(q[..., 0]) - layout.half_width, 0.0)
    ey = np.maximum(np.abs(q[..., 1]) - layout.half_length, 0.0)
    return np.hypot(ex, ey)


def _segment_rect_distance(layout: Layout, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Distance from box-frame segments q0 -> q1 (C, 2) to the box rectangle [px].

    Zero where the segment enters the rectangle (Liang-Barsky clipping);
    otherwise the closest pair involves an end point of one of the two
    convex sets: a segment end against the rectangle, or a corner against
    the segment.
    """
    half = np.array([layout.half_width, layout.half_length])
    d = q1 - q0
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - q0) / d
        t2 = (half - q0) / d
    parallel = d == 0.0
    inside_slab = np.abs(q0) <= half
    t_in = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    t_out = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    enters = np.maximum(t_in.max(axis=-1), 0.0) <= np.minimum(t_out.min(axis=-1), 1.0)
    ends = np.minimum(_rect_distance(layout, q0), _rect_distance(layout, q1))
    corners = _CORNER_SIGNS * half  # (4, 2)
    rel = corners[None] - q0[:, None, :]  # (C, 4, 2)
    len2 = np.maximum((d * d).sum(-1), 1e-300)[:, None]
    t = np.minimum(np.maximum((rel * d[:, None, :]).sum(-1) / len2, 0.0), 1.0)
    to_corner = np.linalg.norm(rel - t[..., None] * d[:, None, :], axis=-1).min(axis=-1)
    return np.where(enters, 0.0, np.minimum(ends, to_corner))


def swept_contact(layout: Layout, start: np.ndarray, motion: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Contact anywhere along a step's motion, per box.

    The box moves from `start` (B, 3) by `motion` (B, 3): a world
    translation (dx, dy) [px] and a turn dtheta [deg], both linear in time.
    Returns (obstacle (B,) bool, wall (B,) bool).

    Each test is exact at the two end poses and bounded in between by the
    linear interpolation error max|f''| / 8 of the moving point:
    - walls: a corner's path strays from the chord between its end
      positions by at most |v| phi^2 / 8 (an arc of phi rad);
    - obstacle: in the box frame its centre q(s) = R(-theta(s)) u(s) strays
      from its chord by at most (phi^2 |u| + 2 |phi| |t|) / 8, and the
      distance from the chord to the rectangle is exact.
    A pure translation is thus decided exactly. Boxes the bound cannot
    decide are sampled so densely that no box point moves more than
    `layout.contact_resolution` between two samples, each tested exactly,
    so a fast box cannot jump over the obstacle.
    """
    reach = math.hypot(layout.half_width, layout.half_length)  # centre to corner [px]
    end = start + motion
    dx, dy = motion[:, 0], motion[:, 1]
    phi = np.deg2rad(motion[:, 2])
    travel2 = dx * dx + dy * dy

    # Walls: between the ends a corner comes no nearer than its chord, less the bulge.
    bulge = reach * np.minimum(phi * phi / 8.0, 2.0)
    nearest = None
    for gaps in wall_clearance(layout, np.stack([start, end])).values():
        gap = np.minimum(gaps[0], gaps[1])
        nearest = gap if nearest is None else np.minimum(nearest, gap)
    if nearest is None:  # a layout without walls
        nearest = np.full(start.shape[0], np.inf)
    wall = nearest <= 0.0
    wall_maybe = ~wall & (nearest <= bulge)

    # Obstacle, broad phase: its distance to the path of the box centre.
    ox = layout.obstacle_x - start[:, 0]
    oy = layout.obstacle_y - start[:, 1]
    t = np.minimum(np.maximum((ox * dx + oy * dy) / np.maximum(travel2, 1e-12), 0.0), 1.0)
    gx, gy = ox - t * dx, oy - t * dy
    near_mask = gx * gx + gy * gy <= (layout.obstacle_radius + reach) ** 2
    obstacle = np.zeros_like(wall)
    obstacle_maybe = np.zeros_like(wall)
    if near_mask.any():
        near = np.flatnonzero(near_mask)
        q0 = _obstacle_in_box_frame(layout, start[near])
        q1 = _obstacle_in_box_frame(layout, end[near])
        far = np.sqrt(np.maximum(ox[near] ** 2 + oy[near] ** 2,
                                 (ox[near] - dx[near]) ** 2 + (oy[near] - dy[near]) ** 2))
        stray = (phi[near] ** 2 * far + 2 * np.abs(phi[near]) * np.sqrt(travel2[near])) / 8.0
        chord = _segment_rect_distance(layout, q0, q1)
        at_ends = np.minimum(_rect_distance(layout, q0), _rect_distance(layout, q1))
        obstacle[near] = (at_ends <= layout.obstacle_radius) | (
            (stray == 0.0) & (chord <= layout.obstacle_radius))
        obstacle_maybe[near] = ~obstacle[near] & (chord - stray <= layout.obstacle_radius)

    for maybe, hits in ((obstacle_maybe, obstacle), (wall_maybe, wall)):
        if not maybe.any():
            continue
        boxes = np.flatnonzero(maybe)
        # Samples s in [0, 1], shared by these boxes, spaced for the fastest.
        longest = (np.sqrt(travel2[boxes]) + np.abs(phi[boxes]) * reach).max()
        n_samples = max(1, math.ceil(longest / layout.contact_resolution))
        s = np.linspace(0.0, 1.0, n_samples + 1)[None, :, None]
        samples = start[boxes, None, :] + s * motion[boxes, None, :]
        if hits is obstacle:
            hits[boxes] = obstacle_contact_at(layout, samples).any(axis=1)
        else:
            hits[boxes] = wall_contacts_at(layout, samples).any(axis=1)
    return obstacle, wall


def reached_goal(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(B,) whether some corner reaches the goal line x >= goal_x [paper]."""
    return poses[..., 0] + half_extents(layout, poses)[0] >= layout.goal_x
