"""Swept contact against a brute-force dense sampling of the same motion."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.geometry import (
    _rect_distance,
    obstacle_contact_at,
    static_contact,
    swept_contact,
    wall_clearance,
)
from sim.layout import Layout
from sim.regions import push_effects

LAYOUT = Layout()


def dense_gaps(layout, start, shift, turn, n=20001):
    """Smallest gap [px] to the obstacle and to any wall over n samples of the motion."""
    s = np.linspace(0, 1, n)[:, None]
    motion = np.concatenate([shift, [turn]])
    poses = np.asarray(start) + s * motion
    rad = np.deg2rad(poses[:, 2])
    dx = layout.obstacle_x - poses[:, 0]
    dy = layout.obstacle_y - poses[:, 1]
    q = np.stack([np.cos(rad) * dx + np.sin(rad) * dy, np.cos(rad) * dy - np.sin(rad) * dx], 1)
    obstacle_gap = (_rect_distance(layout, q) - layout.obstacle_radius).min()
    wall_gap = min(g.min() for g in wall_clearance(layout, poses).values())
    return obstacle_gap, wall_gap


@settings(max_examples=300, deadline=None)
@given(x=st.floats(40, 560), y=st.floats(40, 440), theta=st.floats(0, 360, exclude_max=True),
       counts=st.lists(st.integers(0, 5), min_size=6, max_size=6))
def test_swept_contact_matches_dense_sampling(x, y, theta, counts):
    motion = np.array(counts) @ push_effects(LAYOUT)
    th = np.deg2rad(theta)
    shift = np.array([np.cos(th) * motion[0] - np.sin(th) * motion[1],
                      np.sin(th) * motion[0] + np.cos(th) * motion[1]])
    world = np.array([[shift[0], shift[1], motion[2]]])
    obstacle, wall = swept_contact(LAYOUT, np.array([[x, y, theta]]), world)
    obstacle_gap, wall_gap = dense_gaps(LAYOUT, (x, y, theta), shift, motion[2])
    # No contact is missed; a reported one is real to within the sampling tolerance.
    if obstacle_gap <= 0:
        assert obstacle[0]
    if obstacle[0]:
        assert obstacle_gap <= 0.01
    if wall_gap <= 0:
        assert wall[0]
    if wall[0]:
        assert wall_gap <= 0.01


def test_turning_corner_sweeps_through_the_obstacle():
    # The box turns 180 deg in place next to the obstacle: a corner swings
    # through it although both end poses are clear of it.
    start = np.array([[300.0, 240.0 - 15 - 75 - 5, 0.0]])  # top end 5 px below the obstacle
    assert not static_contact(LAYOUT, tuple(start[0]))["obstacle"]
    obstacle, wall = swept_contact(LAYOUT, start, np.array([[0.0, 0.0, 180.0]]))
    assert obstacle[0] and not wall[0]
    end = start.copy()
    end[0, 2] = 180.0
    assert not obstacle_contact_at(LAYOUT, end)[0]


@pytest.mark.parametrize(("pose", "wall"), [((120.0, 240.0 + 165.0 + 1.0, 0.0), "top"),
                                             ((120.0, 74.0, 0.0), "bottom"),
                                             ((29.0, 240.0, 0.0), "left")])
def test_each_wall_is_a_contact(pose, wall):
    hits = static_contact(LAYOUT, pose)
    assert hits[wall]
    assert not hits["obstacle"]


def test_missing_wall_is_never_touched():
    lay = Layout(walls=("top", "bottom"))
    assert "left" not in static_contact(lay, (20.0, 240.0, 0.0))
    _, wall = swept_contact(lay, np.array([[40.0, 240.0, 0.0]]), np.array([[-30.0, 0.0, 0.0]]))
    assert not wall[0]
