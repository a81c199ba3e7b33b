import numpy as np
import pytest

from sim.regions import action_counts, contact_points, push_directions, push_effects, region_distance
from sim.scenario import load_scenario


def test_push_effects_match_spec_table():
    # SPEC.md: one push moves 5 px; a push with a 75 px arm turns 10 deg (negative = clockwise).
    expected = np.array([
        [0, -5, 0],    # a1 top end, along -y
        [5, 0, -10],   # a2 back face, upper corner: +x, clockwise
        [5, 0, 10],    # a3 back face, lower corner: +x, counter-clockwise
        [0, 5, 0],     # a4 bottom end, along +y
        [-5, 0, -10],  # a5 front face, lower corner: -x, clockwise
        [-5, 0, 10],   # a6 front face, upper corner: -x, counter-clockwise
    ], dtype=float)
    np.testing.assert_allclose(push_effects(load_scenario("paper")), expected, atol=1e-12)


@pytest.mark.parametrize(("a", "b", "d"), [(0, 0, 0), (0, 1, 1), (0, 3, 3), (0, 5, 1), (1, 4, 3),
                                           (2, 5, 3), (5, 1, 2), (4, 0, 2)])
def test_hierarchical_distance(a, b, d):
    assert region_distance(a, b) == d
    assert region_distance(b, a) == d


def test_action_counts():
    counts = action_counts(np.array([[0, 0, 5, 2], [1, 1, 1, 1]]))
    np.testing.assert_array_equal(counts, [[2, 0, 1, 0, 0, 1], [0, 4, 0, 0, 0, 0]])


def test_contact_points_and_directions_match_spec_table():
    # SPEC.md's table: contact (x, y) in the box frame [px] and push direction per region.
    np.testing.assert_allclose(contact_points(load_scenario("paper")),
                               [[0, 75], [-30, 75], [-30, -75], [0, -75], [30, -75], [30, 75]])
    np.testing.assert_allclose(push_directions(), [[0, -1], [1, 0], [1, 0], [0, 1], [-1, 0], [-1, 0]])
    # The points scale with the box: half extents of a 40 x 100 box.
    small = load_scenario("paper").overlay({"box": {"width": 40.0, "length": 100.0}})
    np.testing.assert_allclose(contact_points(small)[1], [-20, 50])
    # ... and a corner push still turns pushes.rotation: the moment arm is half the length.
    np.testing.assert_allclose(push_effects(small)[1], [5.0, 0.0, -10.0])


def test_action_counts_of_active_agents_only():
    actions = np.array([[0, 0, 5, 2], [1, 1, 1, 1]])
    active = np.array([[True, False, True, True], [False, False, True, False]])
    np.testing.assert_array_equal(action_counts(actions, active), [[1, 0, 1, 0, 0, 1], [0, 1, 0, 0, 0, 0]])
