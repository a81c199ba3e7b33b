"""The box sensor (Fig. 3): 8 sector bits and the shaped angle s9 (eq. 5).

Sector k spans [45k, 45(k+1)) deg counter-clockwise from the box x axis,
out to `sensor_range` px from the box centre; its bit is 1 iff some point of
the obstacle or of a wall lies inside it [assumed: box frame, walls count].
The bits come from exact geometry: the bearing interval of the obstacle disc
and of each wall segment clipped to the sensor disc, no point sampling.
"""

from __future__ import annotations

import numpy as np

from sim.layout import Layout

N_SECTORS = 8
SECTOR_DEG = 360.0 / N_SECTORS
ANGLE_ENCODINGS = ("paper", "sincos")


def _wall_segments(layout: Layout) -> np.ndarray:
    """(n_walls, 2, 2) world end points of the walls present [px]."""
    w, h = layout.arena_width, layout.arena_height
    ends = {"top": [(0.0, h), (w, h)], "bottom": [(0.0, 0.0), (w, 0.0)],
            "left": [(0.0, 0.0), (0.0, h)]}
    return np.array([ends[name] for name in layout.walls], dtype=np.float64).reshape(-1, 2, 2)


def _obstacle_interval(layout: Layout, poses: np.ndarray):
    """Bearing interval (start [deg, box frame], width [deg], visible) of the obstacle disc."""
    dx = layout.obstacle_x - poses[:, 0]
    dy = layout.obstacle_y - poses[:, 1]
    d = np.hypot(dx, dy)
    r, big_r = layout.obstacle_radius, layout.sensor_range
    visible = d - r < big_r
    safe_d = np.maximum(d, r * (1 + 1e-12))
    # Half-width: the tangent lines when the tangent points lie in range,
    # else the intersection points of the obstacle and the sensor circles.
    tangent_in_range = big_r**2 >= safe_d**2 - r**2
    half_tangent = np.arcsin(np.minimum(r / safe_d, 1.0))
    cos_cut = (safe_d**2 + big_r**2 - r**2) / (2 * safe_d * big_r)
    half_cut = np.arccos(np.minimum(np.maximum(cos_cut, -1.0), 1.0))
    half = np.rad2deg(np.where(tangent_in_range, half_tangent, half_cut))
    bearing = np.rad2deg(np.arctan2(dy, dx)) - poses[:, 2]
    width = np.where(d <= r, 360.0, 2 * half)  # centre inside the obstacle: every bearing
    return bearing - half, width, visible


def _wall_intervals(layout: Layout, poses: np.ndarray):
    """Bearing intervals (start, width, visible), each (n_walls, B), of the walls clipped to range.

    Walls first, boxes innermost: numpy then runs every operation as one loop
    over B, where (B, n_walls) arrays' broadcasts looped over the 3 walls (154
    -> 119 us at B = 1000), and each element is computed as before.
    """
    segments = _wall_segments(layout)  # (F, 2, 2)
    dx, dy = (segments[:, 1] - segments[:, 0]).T[:, :, None]  # (F, 1) each
    ax = segments[:, 0, 0:1] - poses[:, 0]  # (F, B) wall start from the box centre
    ay = segments[:, 0, 1:2] - poses[:, 1]
    # |a + t d|^2 = R^2 solved for t, then clipped to the segment [0, 1].
    qa = dx * dx + dy * dy
    qb = ax * dx + ay * dy
    qc = ax * ax + ay * ay - layout.sensor_range**2
    disc = qb * qb - qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    t_lo = np.minimum(np.maximum((-qb - root) / qa, 0.0), 1.0)
    t_hi = np.minimum(np.maximum((-qb + root) / qa, 0.0), 1.0)
    visible = (disc > 0) & (t_lo < t_hi)
    lo_x, lo_y = ax + t_lo * dx, ay + t_lo * dy
    hi_x, hi_y = ax + t_hi * dx, ay + t_hi * dy
    # Signed angle from the near end to the far end; a segment that misses
    # the centre subtends less than 180 deg, so it is the short way round.
    sweep = np.arctan2(lo_x * hi_y - lo_y * hi_x, lo_x * hi_x + lo_y * hi_y)
    start = np.arctan2(lo_y, lo_x) + np.minimum(sweep, 0.0)
    return np.rad2deg(start) - poses[:, 2], np.rad2deg(np.abs(sweep)), visible


def _sector_masks(start: np.ndarray, width: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Bearing intervals [start, start + width] [deg] -> int masks, bit k = sector k touched."""
    first = np.floor(start / SECTOR_DEG).astype(np.int64)
    span = np.floor((start + width) / SECTOR_DEG).astype(np.int64) - first
    run = (1 << (np.minimum(span, N_SECTORS - 1) + 1)) - 1  # span + 1 consecutive sectors
    first &= N_SECTORS - 1  # integer wrap of the bearing to [0, 360): first % 8, two's complement
    mask = ((run << first) | (run >> (N_SECTORS - first))) & 0xFF
    return np.where(visible, mask, 0)


def sector_bits(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(B, 3) poses -> (B, 8) bool: s1..s8, obstacle or wall in each sector."""
    poses = np.asarray(poses, dtype=np.float64)
    start, width, visible = _obstacle_interval(layout, poses)
    if layout.walls and layout.walls_sensed:  # the obstacle's interval and the walls', (1 + F, B)
        walls = _wall_intervals(layout, poses)
        start, width, visible = (np.concatenate([one[None], many]) for one, many in
                                 zip((start, width, visible), walls))
        mask = np.bitwise_or.reduce(_sector_masks(start, width, visible), axis=0)
    else:
        mask = _sector_masks(start, width, visible)
    bits = np.unpackbits(mask.astype(np.uint8)[:, None], axis=1, bitorder="little")
    return bits.astype(bool)


def goal_angle(layout: Layout, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (...,) theta in [0, 360) [deg]: from the direction box centre -> goal
    to the box x axis."""
    poses = np.asarray(poses, dtype=np.float64)
    to_goal = np.arctan2(layout.goal_y - poses[..., 1], layout.goal_x - poses[..., 0])
    return (poses[..., 2] - np.rad2deg(to_goal)) % 360.0


def encode_angle(theta_deg: np.ndarray, encoding: str) -> np.ndarray:
    """(B,) theta [deg] -> (B, 1) s9 = theta / 180 - 1 (eq. 5 as SPEC reads it) or (B, 2) sin, cos."""
    if encoding == "paper":
        return (theta_deg / 180.0 - 1.0)[:, None]
    if encoding == "sincos":
        rad = np.deg2rad(theta_deg)
        return np.stack([np.sin(rad), np.cos(rad)], axis=1)
    raise ValueError(f"angle_encoding: expected one of {ANGLE_ENCODINGS}, got {encoding!r}")


def observation_size(encoding: str) -> int:
    """9 numbers with the paper's angle, 10 with sin/cos."""
    if encoding not in ANGLE_ENCODINGS:
        raise ValueError(f"angle_encoding: expected one of {ANGLE_ENCODINGS}, got {encoding!r}")
    return N_SECTORS + (1 if encoding == "paper" else 2)


def observe(layout: Layout, poses: np.ndarray, encoding: str = "paper",
            theta: np.ndarray | None = None) -> np.ndarray:
    """(B, 3) poses -> (B, 9) float32 state shared by every agent (Sec. 4.2); `theta`: their
    goal_angle, if the caller has it already."""
    angle = encode_angle(goal_angle(layout, poses) if theta is None else theta, encoding)
    obs = np.empty((angle.shape[0], N_SECTORS + angle.shape[1]), dtype=np.float32)
    obs[:, :N_SECTORS] = sector_bits(layout, poses)
    obs[:, N_SECTORS:] = angle
    return obs
