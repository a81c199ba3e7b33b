import numpy as np
import pytest

from sim.layout import Layout
from sim.regions import action_counts, push_effects, region_distance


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
    np.testing.assert_allclose(push_effects(Layout()), expected, atol=1e-12)


@pytest.mark.parametrize(("a", "b", "d"), [(0, 0, 0), (0, 1, 1), (0, 3, 3), (0, 5, 1), (1, 4, 3),
                                           (2, 5, 3), (5, 1, 2), (4, 0, 2)])
def test_hierarchical_distance(a, b, d):
    assert region_distance(a, b) == d
    assert region_distance(b, a) == d


def test_action_counts():
    counts = action_counts(np.array([[0, 0, 5, 2], [1, 1, 1, 1]]))
    np.testing.assert_array_equal(counts, [[2, 0, 1, 0, 0, 1], [0, 4, 0, 0, 0, 0]])
