"""The scalar fast path (sim.scalar_step) gives the batched core's bits, step for step.

BoxPushingEnv on the fast path is run next to `BatchedBoxPushing(1, n)`, the core it
replaces: the SPEC steps of the other tests, then 10,000 random steps over team sizes,
layouts and episode ends. Observations, poses, rewards and reward terms must be equal
bit for bit, and the flags equal.
"""

import numpy as np
import pytest

import sim.batched
import sim.scalar_step
from sim import BatchedBoxPushing, BoxPushingEnv
from sim.env import INFO_REWARD_KEYS

START = (120.0, 240.0, 0.0)
FORWARD_4 = [1, 2, 1, 2]  # a2 a3 a2 a3: +20 px
HOLD_4 = [0, 3, 0, 3]  # a1 + a4 cancel: the observation of the pose itself


def bits(value, dtype) -> bytes:
    return np.asarray(value, dtype=dtype).tobytes()


class Pair:
    """The fast-path env and the batched core, reset and stepped alike."""

    def __init__(self, n_agents: int, **settings) -> None:
        self.env = BoxPushingEnv(n_agents=n_agents, **settings)
        assert self.env._scalar is not None  # the fast path is the one under test
        self.core = BatchedBoxPushing(1, n_agents, autoreset=False, **settings)
        self.core._rows = None  # the vectorised numpy step, neither rows nor compiled
        self.core._compiled = False

    def reset(self, pose=None) -> None:
        obs, _ = self.env.reset(options=None if pose is None else {"box_pose": pose})
        assert bits(obs["agent_0"], np.float32) == self.core.reset(pose)[0].tobytes()

    def step(self, joint) -> tuple[bool, bool]:
        """One step on both; asserts they agree and returns (episode ended, success)."""
        obs, rewards, terms, truncs, infos = self.env.step(
            {agent: int(a) for agent, a in zip(self.env.possible_agents, joint)})
        out = self.core.step(np.array([joint], dtype=np.int64))
        info = infos["agent_0"]
        assert bits(obs["agent_0"], np.float32) == out.obs[0].tobytes()
        assert bits(info["box_pose"], np.float64) == out.poses[0].tobytes()
        assert bits(self.env.state(), np.float64) == out.poses[0].tobytes()
        assert bits(rewards["agent_0"], np.float64) == out.reward[0].tobytes()
        assert bits([info[key] for key in INFO_REWARD_KEYS], np.float64) == out.reward_terms[0].tobytes()
        assert np.array_equal(obs["agent_0"], out.obs[0]) and np.array_equal(info["box_pose"], out.poses[0])
        assert terms["agent_0"] == out.terminated[0] and truncs["agent_0"] == out.truncated[0]
        assert info["contact"] == out.contact[0] and info["success"] == out.success[0]
        return bool(out.terminated[0] or out.truncated[0]), bool(out.success[0])


# (team actions per step, reset pose, settings): the SPEC steps of tests/test_batched.py,
# test_env.py, test_rewards.py and test_dynamics.py, and the sensor poses of test_sensors.py
# observed after a step that cancels out.
SPEC_CASES = [
    ([[1, 2]], START, {}),  # 10 px along +x
    ([[0, 3]], START, {}),  # cancel
    ([[1, 1]], START, {}),  # 10 px and 20 deg clockwise
    ([[4, 5]], START, {}),  # 10 px along -x
    ([[0, 5]], START, {}),  # a1 + a6: (115, 235, 10)
    ([FORWARD_4], START, {}),  # toward the goal: R_dis = 50
    ([FORWARD_4], (250.0, 240.0, 0.0), {}),  # into the obstacle: terminated
    ([FORWARD_4] * 3, (250.0, 240.0, 0.0), {"on_contact": "continue"}),  # through it
    ([FORWARD_4], (460.0, 240.0, 0.0), {}),  # success
    ([[1] * 10 + [2] * 10], (250.0, 240.0, 0.0), {}),  # a 100 px jump over the obstacle
    ([HOLD_4] * 500, START, {}),  # truncated at exactly 500 steps
    ([HOLD_4], (120.0, 240.0, 30.0), {}),  # s9 at 30 deg
    ([HOLD_4], (120.0, 240.0, 30.0), {"angle_encoding": "sincos"}),
    ([HOLD_4], (500.0, 40.0, 120.0), {}),  # the goal straight up
    ([HOLD_4], (200.0, 240.0, 0.0), {}),  # the obstacle dead ahead
    ([HOLD_4], (140.0, 240.0, 0.0), {}),  # the obstacle in range only in part
    ([HOLD_4], (134.0, 240.0, 0.0), {}),  # out of range
    ([HOLD_4], (300 - 100 * np.cos(np.deg2rad(67.5)), 240 - 100 * np.sin(np.deg2rad(67.5)), 0.0), {}),
    ([HOLD_4], (200.0, 240.0, 90.0), {}),
    ([HOLD_4], (200.0, 240.0, 45.0), {}),
    ([HOLD_4], (200.0, 240.0, 60.0), {}),
    ([HOLD_4], (450.0, 400.0, 0.0), {}),  # the top wall
    ([HOLD_4], (450.0, 80.0, 0.0), {}),  # the bottom wall
    ([HOLD_4], (560.0, 400.0, 0.0), {}),  # the top wall clipped at its end
    ([HOLD_4], START, {"walls": ()}),
    ([HOLD_4], START, {"walls_sensed": False}),
]


@pytest.mark.parametrize(("steps", "pose", "settings"), SPEC_CASES)
def test_spec_steps_are_the_batched_cores(steps, pose, settings):
    pair = Pair(len(steps[0]), **settings)
    pair.reset(pose)
    for joint in steps:
        pair.step(joint)


# (team size, settings) of the random rollouts; the odd layout's sums of pushes are inexact.
ROLLOUTS = [
    (1, {}),
    (3, {"on_contact": "continue"}),
    (6, {}),
    (3, {"angle_encoding": "sincos", "walls_sensed": False}),
    (6, {"on_contact": "continue", "walls": ("top", "bottom")}),
    (3, {"push_distance": 3.7, "push_rotation": 7.3, "box_width": 52.5, "box_length": 131.0,
         "obstacle_radius": 21.3, "angle_encoding": "sincos"}),
]


def test_10000_random_steps_are_the_batched_cores(monkeypatch):
    """Random actions from the start and from random poses, through contacts, successes,
    truncations and resets; the rare dense swept-contact test included."""
    dense_calls = []
    dense = sim.scalar_step.swept_contact
    monkeypatch.setattr(sim.scalar_step, "swept_contact",
                        lambda *args: dense_calls.append(1) or dense(*args))
    rng = np.random.default_rng(12)
    ends = successes = 0
    for n_agents, settings in ROLLOUTS:
        pair = Pair(n_agents, max_steps=300, **settings)
        pair.reset()
        for _ in range(10_000 // len(ROLLOUTS)):
            ended, success = pair.step(rng.integers(0, 6, n_agents))
            successes += success
            if ended:
                ends += 1
                # Half the episodes start anywhere, near the obstacle, walls and goal too.
                pose = (None if rng.random() < 0.5 else
                        (rng.uniform(20, 580), rng.uniform(20, 460), rng.uniform(0, 360)))
                pair.reset(pose)
    assert ends > 100 and successes > 0 and len(dense_calls) > 0


@pytest.mark.parametrize("settings", [{"physics": "pymunk"}, {"momentum": "viscous"},
                                      {"agent_size": 4.0}, {"observe_velocity": True}])
def test_other_settings_step_the_batched_core(settings):
    assert BoxPushingEnv(**settings)._scalar is None


@pytest.mark.parametrize("settings", [{}, {"on_contact": "continue"}, {"angle_encoding": "sincos"},
                                      {"walls_sensed": False}, {"obstacle_y": 280.0},
                                      {"team_sizes": np.array([3, 4, 5, 6, 6, 3, 4, 5])}])
def test_a_small_batch_steps_row_by_row_with_the_vectorised_bits(settings, monkeypatch):
    # Without numba, BatchedBoxPushing of at most ROWS_MAX_ENVS envs steps each row on the scalar
    # path; against the vectorised step every field of every step is the same, through
    # auto-resets, successes (half the envs start near the goal), a reset to given poses and a keep().
    monkeypatch.setattr(sim.batched, "compiled_step_enabled", lambda: False)
    rows = BatchedBoxPushing(8, 6, **settings)
    vectorised = BatchedBoxPushing(8, 6, **settings)
    vectorised._rows = None
    assert rows._rows is not None
    rng = np.random.default_rng(1)
    near_goal = np.array([[600.0, 240.0, 0.0], [120.0, 240.0, 0.0]] * 4)
    rows.reset(near_goal), vectorised.reset(near_goal)
    successes = 0
    for t in range(1200):
        actions = rng.integers(0, 6, size=(rows.n_envs, 6))
        actions[rng.random(rows.n_envs) < 0.5] = 1  # every agent a2: straight at the goal
        a, b = rows.step(actions), vectorised.step(actions)
        for name, x, y in zip(a._fields, a, b):
            x, y = np.asarray(x), np.asarray(y)
            assert (x.dtype, x.shape, x.tobytes()) == (y.dtype, y.shape, y.tobytes()), (t, name)
        successes += int(a.success.sum())
        if t == 300:
            rows.reset(near_goal), vectorised.reset(near_goal)
        if t == 600:
            rows.keep(np.array([0, 2, 3, 5])), vectorised.keep(np.array([0, 2, 3, 5]))
    assert successes >= 8  # the near-goal envs of both resets reached the goal
