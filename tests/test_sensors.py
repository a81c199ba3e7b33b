"""Sector bits and the shaped angle against hand-computed bearings, through the observation
that BatchedBoxPushing.reset(poses) returns."""

import numpy as np
import pytest

from sim.batched import BatchedBoxPushing
from sim.kernel import N_GEO, World, goal_polar
from sim.scenario import load_scenario

PAPER = load_scenario("paper")


def observe(poses, scenario=PAPER) -> np.ndarray:
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    return BatchedBoxPushing(len(poses), 1, scenario=scenario).reset(poses)


def bits(pose, scenario=PAPER):
    return observe(pose, scenario)[0, :8].astype(int).tolist()


def test_s9_at_thirty_degrees_is_the_paper_value():
    # Fig. 3: theta about 30 deg gives s9 = -0.83 [paper].
    obs = observe([120.0, 240.0, 30.0])
    assert obs[0, 8] == pytest.approx(30 / 180 - 1)
    assert obs[0, 8] == pytest.approx(-0.833, abs=1e-3)


def test_goal_angle_is_measured_from_the_goal_direction():
    # Goal at (500, 240); from (500, 40) it lies straight up (90 deg).
    geo = World(PAPER).data[:N_GEO]
    for theta, alpha in ((90.0, 0.0), (120.0, 30.0), (60.0, 330.0)):
        distance, got = goal_polar(geo, 500.0, 40.0, theta)
        assert distance == pytest.approx(200.0)
        assert got == pytest.approx(alpha, abs=1e-12)
        assert observe([500.0, 40.0, theta])[0, 8] == pytest.approx(alpha / 180 - 1, abs=1e-6)


def test_sincos_encoding():
    obs = observe([120.0, 240.0, 30.0], load_scenario("angle_sincos"))
    assert obs.shape == (1, 10)
    np.testing.assert_allclose(obs[0, 8:], [0.5, np.sqrt(3) / 2], atol=1e-6)
    np.testing.assert_array_equal(obs[0, :8], observe([120.0, 240.0, 30.0])[0, :8])


def test_obstacle_dead_ahead_straddles_sectors_7_and_0():
    # d = 100, half-width asin(15/100) = 8.6 deg around bearing 0; no wall within 150 px.
    assert bits((200.0, 240.0, 0.0)) == [1, 0, 0, 0, 0, 0, 0, 1]


def test_obstacle_in_range_only_in_part():
    # d = 160: only the near cap is within 150 px, half-width 4.1 deg; the
    # left wall, 140 px behind, fills sectors 3 and 4.
    assert bits((140.0, 240.0, 0.0)) == [1, 0, 0, 1, 1, 0, 0, 1]
    # d = 166: the nearest point is 151 px away, out of range.
    assert bits((134.0, 240.0, 0.0)) == [0, 0, 0, 1, 1, 0, 0, 0]  # only the left wall


def test_obstacle_inside_one_sector_and_bottom_wall_in_two():
    # Obstacle at bearing 67.5 deg, 100 px away: [58.9, 76.1] lies in sector 1.
    # Bottom wall 147.6 px below: bearings [259.8, 280.2] cross sectors 5 and 6.
    b = np.deg2rad(67.5)
    pose = (300 - 100 * np.cos(b), 240 - 100 * np.sin(b), 0.0)
    assert bits(pose) == [0, 1, 0, 0, 0, 1, 1, 0]


def test_bearings_are_in_the_box_frame():
    # Box turned 90 deg: the obstacle dead ahead in the world is at -90 deg,
    # i.e. [261.4, 278.6], sectors 5 and 6.
    assert bits((200.0, 240.0, 90.0)) == [0, 0, 0, 0, 0, 1, 1, 0]
    # Turned 45 deg: [306.4, 323.6] straddles 315, sectors 6 and 7.
    assert bits((200.0, 240.0, 45.0)) == [0, 0, 0, 0, 0, 0, 1, 1]
    # Turned 60 deg: [291.4, 308.6] lies in sector 6 alone.
    assert bits((200.0, 240.0, 60.0)) == [0, 0, 0, 0, 0, 0, 1, 0]


@pytest.mark.parametrize(
    ("pose", "expected"),
    [
        # Left wall 120 px away: bearings 180 +- 36.9 deg, sectors 3 and 4.
        ((120.0, 240.0, 0.0), [0, 0, 0, 1, 1, 0, 0, 0]),
        # Top wall 80 px above: 90 +- 57.8 deg, sectors 0..3.
        ((450.0, 400.0, 0.0), [1, 1, 1, 1, 0, 0, 0, 0]),
        # Bottom wall 80 px below: 270 +- 57.8 deg, sectors 4..7.
        ((450.0, 80.0, 0.0), [0, 0, 0, 0, 1, 1, 1, 1]),
        # Top wall clipped at its end x = 600: bearings [63.4, 147.8], not sector 0.
        ((560.0, 400.0, 0.0), [0, 1, 1, 1, 0, 0, 0, 0]),
    ],
)
def test_each_wall(pose, expected):
    assert bits(pose) == expected


def test_a_wall_segment_of_any_direction():
    # One wall from (200, 300) to (400, 100), 100 / sqrt(2) = 70.7 px from (250, 200) at
    # bearing 45 deg; its points within 150 px span 45 +- acos(70.7 / 150) = 45 +- 61.9 deg.
    diagonal = PAPER.overlay({"arena": {"walls": [[200.0, 300.0, 400.0, 100.0]]},
                              "obstacle": [{"x": 2000.0, "y": 2000.0, "radius": 15.0}]})
    assert bits((250.0, 200.0, 0.0), diagonal) == [1, 1, 1, 0, 0, 0, 0, 1]
    # Turned 45 deg: the same wall at bearings 0 +- 61.9 deg in the box frame.
    assert bits((250.0, 200.0, 45.0), diagonal) == [1, 1, 0, 0, 0, 0, 1, 1]


def test_walls_can_be_left_out():
    no_walls = PAPER.overlay({"arena": {"walls": []}})
    assert bits((120.0, 240.0, 0.0), no_walls) == [0] * 8
    assert bits((120.0, 240.0, 0.0), load_scenario("walls_not_sensed")) == [0] * 8
    assert bits((200.0, 240.0, 0.0), load_scenario("walls_not_sensed")) == [1, 0, 0, 0, 0, 0, 0, 1]


def test_sensor_range_is_the_scenario_field():
    # At 134 px the obstacle's near edge is 151 px away: in range of a 152 px sensor, not of 150.
    wider = PAPER.overlay({"sensor": {"range": 152.0}})
    assert bits((134.0, 240.0, 0.0), wider) == [1, 0, 0, 1, 1, 0, 0, 1]


def test_observation_dtype_and_range():
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(0, 600, 500), rng.uniform(0, 480, 500),
                             rng.uniform(0, 360, 500)])
    obs = observe(poses)
    assert obs.dtype == np.float32 and obs.shape == (500, 9)
    assert set(np.unique(obs[:, :8])) <= {0.0, 1.0}
    assert (obs[:, 8] >= -1).all() and (obs[:, 8] < 1).all()
    # observe() of the poses reached is the same observation.
    env = BatchedBoxPushing(500, 1)
    env.reset(poses)
    np.testing.assert_array_equal(env.observe(), obs)
