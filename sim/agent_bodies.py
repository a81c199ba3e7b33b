"""Agents with bodies (the `agent_bodies` reading of issue 13): squares that collide.

The paper draws agents as points on the box's perimeter (Fig. 4). In this
reading every agent is a square of side `layout.agent_size` [assumed 10 px]
standing just outside its region's contact point, on the side it pushes
from; agents sharing a region queue outwards, one behind the other. An
agent touching the obstacle or a wall is a collision, so a larger team has a
larger footprint.

The c agents of region k fill one rectangle in the box frame: from the
contact point p_k outwards along -d_k (d_k the push direction, which points
into the box) for c * size, and size wide across. The push directions are
box axes, so each rectangle is axis-aligned in the box frame and its contact
with the obstacle is the exact circle-rectangle test of the box itself.

The agents ride with the box through a step. Their contact is tested at the
start and end poses and at poses along the step's chord so dense that no
agent point moves more than `layout.contact_resolution` between two
(a graze shallower than about resolution^2 / (8 r) can be missed, as in the
box's own sampled test); a box whose agents stay farther from everything
than they can move skips the samples.
"""

from __future__ import annotations

import math

import numpy as np

from sim.layout import Layout
from sim.regions import PUSH_REGIONS, contact_points

# Corner signs of a rectangle, in units of its half extents.
_CORNERS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def agent_rectangles(layout: Layout, push_counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, 6) agents per region -> (centres (B, 6, 2), half extents (B, 6, 2)) in the box frame [px].

    A region with no agent gets half extents 0 at its contact point (a point
    on the box outline, which touches only what the box touches).
    """
    size = layout.agent_size
    d = PUSH_REGIONS[:, 2:]  # (6, 2) push directions, box axes
    depth = push_counts[..., None] * size  # (B, 6, 1) queue length along -d
    centres = contact_points(layout) - d * depth / 2.0
    along = np.abs(d)  # 1 on the axis of the push
    half = np.where(push_counts[..., None] > 0, (along * depth + (1.0 - along) * size) / 2.0, 0.0)
    return centres, half


def _rect_distance(q: np.ndarray, centres: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Distance [px] from box-frame points q (..., 2) to rectangles (..., 6, 2); 0 inside."""
    gap = np.maximum(np.abs(q[..., None, :] - centres) - half, 0.0)
    return np.hypot(gap[..., 0], gap[..., 1])


def _contact_at(layout: Layout, poses: np.ndarray, centres: np.ndarray, half: np.ndarray,
                occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contact of the agent rectangles (E, 6, 2) of E boxes at poses (E, S, 3): (obstacle, wall) (E, S)."""
    rad = np.deg2rad(poses[..., 2])
    cos, sin = np.cos(rad)[..., None], np.sin(rad)[..., None]  # (E, S, 1)
    dx = layout.obstacle_x - poses[..., 0:1]
    dy = layout.obstacle_y - poses[..., 1:2]
    q = np.concatenate([cos * dx + sin * dy, cos * dy - sin * dx], axis=-1)  # (E, S, 2)
    near = _rect_distance(q, centres[:, None], half[:, None]) <= layout.obstacle_radius  # (E, S, 6)
    obstacle = (near & occupied[:, None]).any(axis=-1)
    # World corners of every rectangle: (E, S, 6, 4).
    lx = centres[:, None, :, None, 0] + _CORNERS[:, 0] * half[:, None, :, None, 0]
    ly = centres[:, None, :, None, 1] + _CORNERS[:, 1] * half[:, None, :, None, 1]
    cos, sin = cos[..., None], sin[..., None]
    wx = poses[..., 0, None, None] + cos * lx - sin * ly
    wy = poses[..., 1, None, None] + sin * lx + cos * ly
    out = np.zeros(wx.shape, dtype=bool)
    for name in layout.walls:
        out |= {"top": wy >= layout.arena_height, "bottom": wy <= 0.0, "left": wx <= 0.0}[name]
    wall = (out.any(axis=-1) & occupied[:, None]).any(axis=-1)
    return obstacle, wall


def swept_agent_contact(layout: Layout, start: np.ndarray, motion: np.ndarray, push_counts: np.ndarray,
                        box_clearance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contact of the pushing agents' bodies along a step (module docstring): (obstacle, wall) (B,).

    `start` (B, 3) and `motion` (B, 3) as in `sim.geometry.swept_contact`,
    `push_counts` (B, 6) the agents on each region, `box_clearance` (B,) the
    box's gap to the obstacle and walls at `start`.
    """
    n = len(start)
    obstacle, wall = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    centres, half = agent_rectangles(layout, push_counts)
    # The farthest agent point from the box centre, and how far any agent point can move.
    corner_reach = np.hypot(np.abs(centres[..., 0]) + half[..., 0], np.abs(centres[..., 1]) + half[..., 1])
    phi = np.abs(np.deg2rad(motion[:, 2]))
    travel = np.hypot(motion[:, 0], motion[:, 1]) + phi * corner_reach.max(axis=1)
    # Every agent point lies within hypot(c size, size / 2) of its contact point on the box
    # outline, so a box farther than that plus the travel from everything keeps its agents clear.
    extent = np.hypot(push_counts.max(axis=1) * layout.agent_size, layout.agent_size / 2.0)
    near = np.flatnonzero(box_clearance <= extent + travel)
    if near.size == 0:
        return obstacle, wall
    samples = max(1, math.ceil(travel[near].max() / layout.contact_resolution))
    s = np.linspace(0.0, 1.0, samples + 1)[None, :, None]
    poses = start[near, None, :] + s * motion[near, None, :]  # (E, S, 3)
    hit_obstacle, hit_wall = _contact_at(layout, poses, centres[near], half[near], push_counts[near] > 0)
    obstacle[near], wall[near] = hit_obstacle.any(axis=1), hit_wall.any(axis=1)
    return obstacle, wall
