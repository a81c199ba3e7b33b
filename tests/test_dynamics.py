"""The action table of SPEC.md on every backend, and kinematic contact sweeping.

The box is pushed through the public API (`push`, `Pusher`: BatchedBoxPushing of one env
without autoreset); tests/test_pymunk.py, test_momentum.py and test_agent_bodies.py use the
same helpers.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.batched import BatchedBoxPushing
from sim.kernel import clearance
from sim.regions import push_effects
from sim.scenario import load_scenario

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

PAPER = load_scenario("paper")
# A roomy arena, so no push in these tests gets near the obstacle or a wall.
FREE_SPACE = PAPER.overlay({
    "arena": {"width": 3000.0, "height": 3000.0,
              "walls": [[0.0, 3000.0, 3000.0, 3000.0], [0.0, 0.0, 3000.0, 0.0], [0.0, 0.0, 0.0, 3000.0]]},
    "obstacle": [{"x": 2900.0, "y": 2900.0, "radius": 15.0}],
    "goal": {"x": 2990.0, "y": 1500.0, "success_x": 2990.0},
    "start": {"x": 1500.0, "y": 1500.0, "theta": 0.0},
}, name="free_space")

# a1 + a4 cancel exactly (opposite pushes on the box's y axis, no moment arm): a "step" with
# no net push for a team that must act (BatchedBoxPushing has at least one active agent).
CANCEL = [1, 0, 0, 1, 0, 0]


def team(counts) -> list[int]:
    """The actions (0..5) of a team with counts[k] agents on region k."""
    return [k for k, c in enumerate(counts) for _ in range(int(c))]


class Pusher:
    """One box in `scenario`, stepped by counts of agents per region (a1..a6).

    BatchedBoxPushing of one env, `max_agents` agents and no autoreset: a step activates as
    many agents as the counts sum to (the rest sit out) and gives them the counts' regions.
    Counts that sum to 0 are the cancelling pair a1 + a4.
    """

    def __init__(self, physics: str, scenario=PAPER, pose=None, max_agents: int = 64) -> None:
        self.env = BatchedBoxPushing(1, max_agents, physics=physics, scenario=scenario, autoreset=False)
        self.env.reset(None if pose is None else np.asarray(pose, dtype=float))

    def step(self, counts):
        counts = np.asarray(counts).ravel()
        actions = team(counts if counts.sum() > 0 else CANCEL)
        n = self.env.n_agents
        if len(actions) > n:
            raise ValueError(f"{len(actions)} agents, at most {n}")
        active = np.zeros((1, n), dtype=bool)
        active[0, :len(actions)] = True
        self.env.set_active(active)
        row = np.zeros((1, n), dtype=np.int64)
        row[0, :len(actions)] = actions
        return self.env.step(row)

    @property
    def pose(self) -> np.ndarray:
        return self.env.poses[0]


def push(physics, scenario, pose, counts):
    """(pose reached, contact) of one step of counts[k] agents on region k from `pose`."""
    out = Pusher(physics, scenario, pose).step(counts)
    return out.poses[0], bool(out.contact[0])


def expected_pose(pose, counts):
    """Closed form of the kinematic model: box-frame sum rotated by the start angle."""
    dx = sum(c * SPEC_TABLE[a][0] for a, c in enumerate(counts))
    dy = sum(c * SPEC_TABLE[a][1] for a, c in enumerate(counts))
    dt = sum(c * SPEC_TABLE[a][2] for a, c in enumerate(counts))
    th = math.radians(pose[2])
    return (pose[0] + math.cos(th) * dx - math.sin(th) * dy,
            pose[1] + math.sin(th) * dx + math.cos(th) * dy, (pose[2] + dt) % 360.0)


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


def test_effects_follow_the_scenario_calibration():
    scenario = PAPER.overlay({"pushes": {"distance": 2.0, "rotation": 4.0}})
    np.testing.assert_allclose(push_effects(scenario)[1], [2.0, 0.0, -4.0])
    moved, _ = push("kinematic", scenario, (120.0, 240.0, 0.0), [0, 2, 0, 0, 0, 0])
    np.testing.assert_allclose(moved, [124.0, 240.0, 352.0], atol=1e-12)


def test_hundred_px_jump_over_the_obstacle_is_a_contact():
    # Front face at 280 < 285 before, back face at 320 > 315 after: neither end
    # pose touches the obstacle, the motion passes straight through it.
    start = (250.0, 240.0, 0.0)
    moved, contact = push("kinematic", PAPER, start, [0, 10, 10, 0, 0, 0])
    np.testing.assert_allclose(moved, [350.0, 240.0, 0.0])
    assert contact
    assert clearance(PAPER, np.array([start]))[0] > 0
    assert clearance(PAPER, moved[None])[0] > 0


def test_kinematic_box_passes_through_on_contact():
    moved, contact = push("kinematic", PAPER, (250.0, 240.0, 0.0), [0, 2, 2, 0, 0, 0])
    assert contact
    np.testing.assert_allclose(moved, [270.0, 240.0, 0.0])  # expected end pose reached [paper]


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-50, 650), y=st.floats(-50, 530), theta=st.floats(0, 360, exclude_max=True),
       counts=st.lists(st.integers(0, 8), min_size=6, max_size=6))
def test_kinematic_pose_update_is_the_closed_form(x, y, theta, counts):
    moved, _ = push("kinematic", PAPER, (x, y, theta), counts)
    assert np.isfinite(moved).all()
    assert_pose(moved, expected_pose((x, y, theta), counts), 1e-9, 1e-9)


def test_the_pusher_steps_varying_teams():
    # One env, teams of 2, 12 and 0 (the cancelling pair) agents in turn.
    pusher = Pusher("kinematic", FREE_SPACE)
    pusher.step([0, 1, 1, 0, 0, 0])
    pusher.step([0, 6, 6, 0, 0, 0])
    out = pusher.step([0] * 6)
    np.testing.assert_allclose(out.poses[0], [1570.0, 1500.0, 0.0], atol=1e-12)
    assert out.steps[0] == 3
