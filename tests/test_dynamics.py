"""The action table of SPEC.md on every backend, and kinematic contact sweeping."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.dynamics import make_dynamics
from sim.layout import Layout
from sim.regions import push_effects

# SPEC.md, "effect of one push", written out independently of sim.regions:
# (dx, dy) [px] in the box frame and dtheta [deg] of one push per action.
SPEC_TABLE = {
    0: (0.0, -5.0, 0.0),
    1: (5.0, 0.0, -10.0),
    2: (5.0, 0.0, 10.0),
    3: (0.0, 5.0, 0.0),
    4: (-5.0, 0.0, -10.0),
    5: (-5.0, 0.0, 10.0),
}

# A roomy arena, so no push in these tests gets near the obstacle or a wall.
FREE_SPACE = Layout(arena_width=3000, arena_height=3000, obstacle_x=2900, obstacle_y=2900,
                    goal_x=2990, goal_y=1500, start_x=1500, start_y=1500)


def expected_pose(pose, counts):
    """Closed form of the kinematic model: box-frame sum rotated by the start angle."""
    dx = sum(c * SPEC_TABLE[a][0] for a, c in enumerate(counts))
    dy = sum(c * SPEC_TABLE[a][1] for a, c in enumerate(counts))
    dt = sum(c * SPEC_TABLE[a][2] for a, c in enumerate(counts))
    th = math.radians(pose[2])
    return (pose[0] + math.cos(th) * dx - math.sin(th) * dy,
            pose[1] + math.sin(th) * dx + math.cos(th) * dy, (pose[2] + dt) % 360.0)


def push(physics, layout, pose, counts):
    dyn = make_dynamics(physics, layout, 1)
    dyn.reset(np.array([pose], dtype=float))
    out = dyn.step(np.array([counts]))
    return out.poses[0], bool(out.obstacle_contact[0] | out.wall_contact[0])


def assert_pose(pose, expected, pos_tol, ang_tol):
    assert math.hypot(pose[0] - expected[0], pose[1] - expected[1]) <= pos_tol, (pose, expected)
    turn = (pose[2] - expected[2] + 180.0) % 360.0 - 180.0
    assert abs(turn) <= ang_tol, (pose, expected)


@pytest.mark.parametrize("action", range(6))
@pytest.mark.parametrize("theta", [0.0, 30.0, 135.0])
def test_two_agents_on_one_action(backend, action, theta):
    physics, pos_tol, ang_tol = backend
    pose = (1500.0, 1500.0, theta)
    counts = [0] * 6
    counts[action] = 2
    moved, contact = push(physics, FREE_SPACE, pose, counts)
    assert not contact
    assert_pose(moved, expected_pose(pose, counts), pos_tol, ang_tol)
    # Two pushes: 10 px, and 20 deg with the corner arms [paper].
    assert math.hypot(moved[0] - pose[0], moved[1] - pose[1]) == pytest.approx(10.0, abs=pos_tol)
    turn = (moved[2] - theta + 180.0) % 360.0 - 180.0
    assert abs(turn) == pytest.approx(20.0 if action in (1, 2, 4, 5) else 0.0, abs=ang_tol)


def test_a2_a3_is_pure_translation_and_a1_a4_cancel(backend):
    physics, pos_tol, ang_tol = backend
    pose = (1500.0, 1500.0, 0.0)
    moved, _ = push(physics, FREE_SPACE, pose, [0, 1, 1, 0, 0, 0])
    assert_pose(moved, (1510.0, 1500.0, 0.0), pos_tol, ang_tol)
    moved, _ = push(physics, FREE_SPACE, pose, [1, 0, 0, 1, 0, 0])
    assert_pose(moved, pose, pos_tol, ang_tol)
    moved, _ = push(physics, FREE_SPACE, pose, [0, 2, 2, 0, 0, 0])  # 4 agents: 20 px
    assert_pose(moved, (1520.0, 1500.0, 0.0), pos_tol, ang_tol)


def test_rotated_box_is_pushed_along_its_own_axes(backend):
    physics, pos_tol, ang_tol = backend
    pose = (1500.0, 1500.0, 90.0)  # box x axis points along world +y
    moved, _ = push(physics, FREE_SPACE, pose, [0, 1, 1, 0, 0, 0])
    assert_pose(moved, (1500.0, 1510.0, 90.0), pos_tol, ang_tol)
    moved, _ = push(physics, FREE_SPACE, pose, [0, 0, 0, 2, 0, 0])  # box +y is world -x
    assert_pose(moved, (1490.0, 1500.0, 90.0), pos_tol, ang_tol)


@settings(max_examples=60, deadline=None)
@given(actions=st.lists(st.integers(0, 5), min_size=3, max_size=20),
       theta=st.floats(0, 360, exclude_max=True))
def test_superposition_3_to_20_agents(backend, actions, theta):
    physics, pos_tol, ang_tol = backend
    counts = np.bincount(actions, minlength=6).tolist()
    pose = (1500.0, 1500.0, theta)
    moved, contact = push(physics, FREE_SPACE, pose, counts)
    assert not contact
    assert_pose(moved, expected_pose(pose, counts), pos_tol, ang_tol)


def test_effects_follow_layout_calibration():
    lay = Layout(push_distance=2.0, push_rotation=4.0)
    np.testing.assert_allclose(push_effects(lay)[1], [2.0, 0.0, -4.0])


def test_hundred_px_jump_over_the_obstacle_is_a_contact():
    lay = Layout()
    # Front face at 280 < 285 before, back face at 320 > 315 after: neither end
    # pose touches the obstacle, the motion passes straight through it.
    start = (250.0, 240.0, 0.0)
    moved, contact = push("kinematic", lay, start, [0, 10, 10, 0, 0, 0])
    np.testing.assert_allclose(moved, [350.0, 240.0, 0.0])
    assert contact
    from sim.geometry import static_contact
    assert not static_contact(lay, start)["obstacle"]
    assert not static_contact(lay, tuple(moved))["obstacle"]


def test_kinematic_box_passes_through_on_contact():
    moved, contact = push("kinematic", Layout(), (250.0, 240.0, 0.0), [0, 2, 2, 0, 0, 0])
    assert contact
    np.testing.assert_allclose(moved, [270.0, 240.0, 0.0])  # expected end pose reached [paper]


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-50, 650), y=st.floats(-50, 530), theta=st.floats(0, 360, exclude_max=True),
       counts=st.lists(st.integers(0, 8), min_size=6, max_size=6))
def test_kinematic_pose_update_is_the_closed_form(x, y, theta, counts):
    moved, _ = push("kinematic", Layout(), (x, y, theta), counts)
    assert np.isfinite(moved).all()
    assert_pose(moved, expected_pose((x, y, theta), counts), 1e-9, 1e-9)
