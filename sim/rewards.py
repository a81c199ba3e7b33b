"""The shared reward, eqs. (6)-(10): pure functions of the step's poses and events."""

from __future__ import annotations

import numpy as np

from sim.layout import Layout
from sim.sensors import goal_angle

# Columns of the term array, in the order of eq. (10).
REWARD_TERMS = ("distance", "rotation", "collision", "goal")


def goal_polar(layout: Layout, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) poses -> (distance box centre -> goal [px], goal angle [deg]): what eqs. (6)-(7)
    compare across a step. The batched env keeps them of its current poses for the next step."""
    poses = np.asarray(poses, dtype=np.float64)
    return np.hypot(poses[..., 0] - layout.goal_x, poses[..., 1] - layout.goal_y), goal_angle(layout, poses)


def reward_terms(
    layout: Layout,
    before: tuple[np.ndarray, np.ndarray],
    after: tuple[np.ndarray, np.ndarray],
    contact: np.ndarray,
    success: np.ndarray,
) -> np.ndarray:
    """(B, 4) unweighted R_dis, R_rot, R_col, R_goal of one step, from `goal_polar` of the poses
    before and after it."""
    (d_old, alpha1), (d_new, alpha2) = before, after
    r_dis = (d_old - d_new) * layout.distance_coef  # eq. (6)
    turn = np.deg2rad(alpha2 - alpha1)
    r_rot = np.cos(turn) - layout.rotation_offset  # eq. (7)
    r_col = np.where(contact, layout.collision_reward, 0.0)  # eq. (8)
    r_goal = np.where(success, layout.goal_reward, 0.0)  # eq. (9)
    return np.stack([r_dis, r_rot, r_col, r_goal], axis=1)


def reward_weights(layout: Layout) -> np.ndarray:
    """(4,) w1..w4 of eq. (10)."""
    return np.array([layout.weight_distance, layout.weight_rotation,
                     layout.weight_collision, layout.weight_goal])


def total_reward(layout: Layout, terms: np.ndarray) -> np.ndarray:
    """(B, 4) terms -> (B,) R_tot = w1 R_dis + w2 R_rot + w3 R_col + w4 R_goal, eq. (10).

    Summed term by term rather than by a matrix product, whose BLAS kernel
    (and so its rounding) changes with B; this way one env gives the same
    bits alone or in a batch.
    """
    w = reward_weights(layout)
    return terms[:, 0] * w[0] + terms[:, 1] * w[1] + terms[:, 2] * w[2] + terms[:, 3] * w[3]
