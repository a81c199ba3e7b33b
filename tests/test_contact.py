"""Swept contact of a step against a brute-force dense sampling of the same motion (tests/oracle.py)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.batched import BatchedBoxPushing
from sim.kernel import box_sweeps, clearance
from sim.scenario import load_scenario
from tests import oracle
from tests.test_dynamics import CANCEL, push

PAPER = load_scenario("paper")


def step_contacts(scenario, pose, counts) -> tuple[bool, bool]:
    """(obstacle, wall) contact of one kinematic step of counts[k] agents on region k."""
    env = BatchedBoxPushing(1, max(1, int(np.sum(counts))), scenario=scenario, autoreset=False)
    env.reset(np.array(pose, dtype=float))
    actions = [k for k, c in enumerate(counts) for _ in range(c)] or [0]
    if int(np.sum(counts)) == 0:  # no push at all: the static contact of the pose
        env = BatchedBoxPushing(1, 2, scenario=scenario, autoreset=False)
        env.reset(np.array(pose, dtype=float))
        actions = [k for k, c in enumerate(CANCEL) for _ in range(c)]
    out = env.step(np.array([actions]))
    return bool(out.obstacle_contact[0]), bool(out.wall_contact[0])


SAMPLES = 8001


@settings(max_examples=200, deadline=None)
@given(x=st.floats(40, 560), y=st.floats(40, 440), theta=st.floats(0, 360, exclude_max=True),
       counts=st.lists(st.integers(0, 5), min_size=6, max_size=6))
def test_swept_contact_matches_dense_sampling(x, y, theta, counts):
    pose = (x, y, theta)
    motion = oracle.push_motion(pose, counts)
    obstacle, wall = step_contacts(PAPER, pose, counts)
    obstacle_gap, wall_gap = oracle.swept_gaps(PAPER, pose, motion, n=SAMPLES)
    # Between two samples no box point moves more than this [px], nor does a gap change more.
    reach = np.hypot(PAPER.box.half_width, PAPER.box.half_length)
    spacing = (np.hypot(*motion[:2]) + np.deg2rad(abs(motion[2])) * reach) / (SAMPLES - 1)
    # No contact is missed; a reported one is real to within the sampling tolerance.
    if obstacle_gap <= 0:
        assert obstacle
    if obstacle:
        assert obstacle_gap <= 0.01 + spacing
    if wall_gap <= 0:
        assert wall
    if wall:
        assert wall_gap <= 0.01 + spacing


def test_turning_corner_sweeps_through_the_obstacle():
    # The box turns 180 deg in place next to the obstacle: a corner swings
    # through it although both end poses are clear of it.
    start = np.array([[300.0, 240.0 - 15 - 75 - 5, 0.0]])  # top end 5 px below the obstacle
    assert clearance(PAPER, start)[0] == pytest.approx(5.0)
    world = BatchedBoxPushing(1, 1).world
    obstacle, wall = box_sweeps(world, start, np.array([[0.0, 0.0, 180.0]]))
    assert obstacle[0] and not wall[0]
    end = start.copy()
    end[0, 2] = 180.0
    assert clearance(PAPER, end)[0] == pytest.approx(5.0)
    # The same turn by pushes: 9 agents on a2 and 9 on a5 turn the box -180 deg in place.
    moved = push("kinematic", PAPER, start[0], [0, 9, 0, 0, 9, 0])
    np.testing.assert_allclose(moved[0], [300.0, 145.0, 180.0], atol=1e-9)
    assert moved[1]
    assert oracle.swept_gaps(PAPER, start[0], (0.0, 0.0, -180.0))[0] < 0


WALLS = {"top": [0.0, 480.0, 600.0, 480.0], "bottom": [0.0, 0.0, 600.0, 0.0], "left": [0.0, 0.0, 0.0, 480.0]}


@pytest.mark.parametrize(("pose", "wall"), [((120.0, 240.0 + 165.0 + 1.0, 0.0), "top"),
                                             ((120.0, 74.0, 0.0), "bottom"),
                                             ((29.0, 240.0, 0.0), "left")])
def test_each_wall_is_a_contact(pose, wall):
    assert step_contacts(PAPER, pose, [0] * 6) == (False, True)
    assert clearance(PAPER, np.array([pose]))[0] == pytest.approx(-1.0)
    # It is that wall: alone it touches, the other two leave the pose clear.
    alone = PAPER.overlay({"arena": {"walls": [WALLS[wall]]}})
    others = PAPER.overlay({"arena": {"walls": [w for name, w in WALLS.items() if name != wall]}})
    assert step_contacts(alone, pose, [0] * 6) == (False, True)
    assert step_contacts(others, pose, [0] * 6) == (False, False)


def test_a_wall_ending_inside_the_box_is_as_deep_as_its_end():
    # Past x = 600 the arena is open: the floor (0, 0) -> (600, 0) ends inside the box's extent
    # here. Turning the box through 84.58 deg brings its corner past the floor's end onto it:
    # the gap goes through 0 continuously (the depth is the floor's end's, a few hundredths of
    # a px, not the 2.4 px the corner reaches below the floor's line beyond its end).
    poses = np.array([[552.8283470507113, 34.61268036068301, theta] for theta in np.linspace(84.5, 84.65, 16)])
    got = clearance(PAPER, poses)
    assert got[0] < 0 < got[-1]
    assert np.abs(np.diff(got)).max() < 0.02
    np.testing.assert_allclose(got, oracle.gaps(PAPER, poses)[1], rtol=0, atol=1e-9)


def test_missing_wall_is_never_touched():
    no_left = PAPER.overlay({"arena": {"walls": [WALLS["top"], WALLS["bottom"]]}})
    assert step_contacts(no_left, (20.0, 240.0, 0.0), [0] * 6) == (False, False)
    world = BatchedBoxPushing(1, 1, scenario=no_left).world
    _, wall = box_sweeps(world, np.array([[40.0, 240.0, 0.0]]), np.array([[-30.0, 0.0, 0.0]]))
    assert not wall[0]
    # ... and a step 6 pushes back through where it was: a contact with it, none without.
    assert step_contacts(PAPER, (40.0, 240.0, 0.0), [0, 0, 0, 0, 3, 3]) == (False, True)
    assert step_contacts(no_left, (40.0, 240.0, 0.0), [0, 0, 0, 0, 3, 3]) == (False, False)


def test_an_obstacle_moved_off_the_line_is_where_the_box_meets_it():
    # obstacle_off_60: the obstacle at (300, 300). Straight ahead from (250, 240) the box's
    # front face (y 165..315) still meets it; 40 px lower (y 125..275) it passes below it.
    off = load_scenario("obstacle_off_60")
    assert step_contacts(off, (250.0, 240.0, 0.0), [0, 2, 2, 0, 0, 0]) == (True, False)
    assert step_contacts(off, (250.0, 200.0, 0.0), [0, 2, 2, 0, 0, 0]) == (False, False)
    # At the end the front face is at x = 300, under the obstacle's lowest point (300, 285):
    # 10 px above the top end (y = 275).
    assert oracle.swept_gaps(off, (250.0, 200.0, 0.0), (20.0, 0.0, 0.0))[0] == pytest.approx(10.0, abs=1e-9)
