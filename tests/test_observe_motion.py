"""sensor.observe_motion: the last step's box-frame displacement and turn as three inputs, tanh of
them over four pushes' (5 px and the rotation per push [paper]), 0 after a reset; both backends."""

import math

import numpy as np
import pytest

from sim import BatchedBoxPushing, load_scenario
from sim.kernel import observation_size

MOVING = load_scenario("paper").overlay({"sensor": {"observe_motion": True}}, name="moving")


def expected_motion(before: np.ndarray, after: np.ndarray, scenario) -> np.ndarray:
    """The three inputs from two poses, worked out here: the world displacement rotated into the
    frame of the pose reached, the turn wrapped to [-180, 180)."""
    dx, dy = after[0] - before[0], after[1] - before[1]
    rad = math.radians(after[2])
    along, across = math.cos(rad) * dx + math.sin(rad) * dy, -math.sin(rad) * dx + math.cos(rad) * dy
    turn = (after[2] - before[2] + 180.0) % 360.0 - 180.0
    unit, turn_unit = 4 * scenario.pushes.distance, 4 * scenario.pushes.rotation
    return np.array([math.tanh(along / unit), math.tanh(across / unit), math.tanh(turn / turn_unit)])


def test_the_size_and_the_first_observation():
    assert observation_size(MOVING) == 12
    assert observation_size(MOVING.overlay({"sensor": {"observe_velocity": True}})) == 15
    obs = BatchedBoxPushing(2, 3, scenario=MOVING).reset()
    assert np.array_equal(obs[:, 9:], np.zeros((2, 3)))  # nothing moved yet


def test_two_pushes_of_the_back_move_the_box_10_px_along_its_axis():
    env = BatchedBoxPushing(1, 2, scenario=MOVING, autoreset=False)
    env.reset()
    out = env.step(np.array([[1, 2]]))  # a2 + a3: 10 px straight ahead [paper]
    assert out.poses[0].tolist() == [130.0, 240.0, 0.0]
    assert np.allclose(out.obs[0, 9:], [math.tanh(10 / 20), 0.0, 0.0], atol=1e-7)


@pytest.mark.parametrize("physics", ["kinematic", "pymunk"])
def test_random_pushes_observe_each_steps_own_motion_and_zero_after_autoreset(physics):
    rng = np.random.default_rng(5)
    env = BatchedBoxPushing(6, 4, physics=physics, scenario=MOVING)
    env.reset()
    before = env.poses
    restarts = 0
    for _ in range(60 if physics == "pymunk" else 200):
        out = env.step(rng.integers(0, 6, size=(6, 4)))
        for b in range(6):
            wanted = expected_motion(before[b], out.poses[b], MOVING)
            assert np.allclose(out.final_obs[b, 9:], wanted, atol=1e-6)
            if out.terminated[b] or out.truncated[b]:
                restarts += 1
                assert np.array_equal(out.obs[b, 9:], np.zeros(3))
        before = env.poses
    assert restarts > 0
