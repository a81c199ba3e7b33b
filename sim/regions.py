"""The six push regions around the box (Fig. 4) and the hierarchical distance (Fig. 11).

Action a_k (index k-1) puts the agent in region k, which pushes at a contact
point in a direction, both in the box frame. Contact points are given in
units of the box half extents, so the table holds for any box size.
"""

from __future__ import annotations

import numpy as np

from sim.scenario import Scenario

N_ACTIONS = 6

# Rows a1..a6, numbered counter-clockwise around the perimeter [assumed]:
# (contact x / half_width, contact y / half_length, push dir x, push dir y).
PUSH_REGIONS = np.array(
    [
        [0.0, +1.0, 0.0, -1.0],  # a1: top end, pushes along -y [paper]
        [-1.0, +1.0, +1.0, 0.0],  # a2: back face, upper corner
        [-1.0, -1.0, +1.0, 0.0],  # a3: back face, lower corner
        [0.0, -1.0, 0.0, +1.0],  # a4: bottom end, pushes along +y
        [+1.0, -1.0, -1.0, 0.0],  # a5: front face, lower corner
        [+1.0, +1.0, -1.0, 0.0],  # a6: front face, upper corner
    ]
)


def contact_points(scenario: Scenario) -> np.ndarray:
    """(6, 2) contact point of each region in the box frame [px]."""
    return PUSH_REGIONS[:, :2] * np.array([scenario.box.half_width, scenario.box.half_length])


def push_directions() -> np.ndarray:
    """(6, 2) unit push direction of each region in the box frame."""
    return PUSH_REGIONS[:, 2:].copy()


def push_effects(scenario: Scenario) -> np.ndarray:
    """(6, 3) effect of one push per action: (dx, dy) [px] in the box frame, dtheta [deg].

    One push moves the box `push_distance` along its direction; its torque
    about the centre, r x F, turns the box `push_rotation` per moment arm of
    half the box length (two pushes with 75 px arms turn 20 deg [paper]).
    """
    r = contact_points(scenario)
    d = push_directions()
    torque_arm = r[:, 0] * d[:, 1] - r[:, 1] * d[:, 0]  # z of r x d [px]
    rotation = torque_arm / scenario.box.half_length * scenario.pushes.rotation
    return np.column_stack([d * scenario.pushes.distance, rotation])


def region_distance(a: np.ndarray | int, b: np.ndarray | int) -> np.ndarray:
    """Hierarchical distance between regions: steps around the perimeter, 0..3 [paper]."""
    diff = np.abs(np.asarray(a) - np.asarray(b))
    return np.minimum(diff, N_ACTIONS - diff)


def action_counts(actions: np.ndarray, active: np.ndarray | None = None) -> np.ndarray:
    """(B, n) action indices 0..5 -> (B, 6) number of agents on each region.

    With `active` (B, n) bool, only the active agents count: the others sit
    out (they are counted in a seventh bin that is dropped), so the counts
    stay integers and equal those of the active agents alone.
    """
    actions = np.asarray(actions)
    n_envs = actions.shape[0]
    if active is None:
        flat = (actions + N_ACTIONS * np.arange(n_envs)[:, None]).ravel()
        return np.bincount(flat, minlength=n_envs * N_ACTIONS).reshape(n_envs, N_ACTIONS)
    bins = N_ACTIONS + 1
    flat = (np.where(active, actions, N_ACTIONS) + bins * np.arange(n_envs)[:, None]).ravel()
    return np.bincount(flat, minlength=n_envs * bins).reshape(n_envs, bins)[:, :N_ACTIONS]


def summed_effects(push_counts: np.ndarray, effects: np.ndarray) -> np.ndarray:
    """(B, 6) counts x (6, ...) per-push effects -> (B, ...) their sum, sum_k counts[:, k] effects[k].

    Added in the order k = 0..5, as numpy sums the (B, 6, ...) product along its axis 1 (the
    same bits, for any B: no BLAS kernel, whose rounding changes with the batch), without
    building that product (half the time at B = 1000).
    """
    total = push_counts[:, 0:1] * effects[0]
    for k in range(1, N_ACTIONS):
        total = total + push_counts[:, k:k + 1] * effects[k]
    return total
