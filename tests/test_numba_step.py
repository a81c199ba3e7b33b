"""The compiled batched step (sim.numba_step) gives the numpy step's bits, step for step.

Two BatchedBoxPushing of the same settings, one on the compiled step and one on the
vectorised numpy step, are stepped alike: every field of every step must be equal bit for
bit, through auto-resets, successes, team masks, resets to given poses, keep(), and the
swept contact test's dense sampling.
"""

import numpy as np
import pytest

import sim.geometry
from sim import BatchedBoxPushing
from sim.layout import Layout

pytest.importorskip("numba")


def pair(n_envs: int, n_agents: int, **settings) -> tuple[BatchedBoxPushing, BatchedBoxPushing]:
    compiled = BatchedBoxPushing(n_envs, n_agents, **settings)
    assert compiled._compiled and compiled._rows is None
    numpy_step = BatchedBoxPushing(n_envs, n_agents, **settings)
    numpy_step._compiled, numpy_step._rows = False, None
    return compiled, numpy_step


def assert_same(a, b, where) -> None:
    for name, x, y in zip(a._fields, a, b):
        x, y = np.asarray(x), np.asarray(y)
        assert (x.dtype, x.shape, x.tobytes()) == (y.dtype, y.shape, y.tobytes()), (where, name)


SETTINGS = [{}, {"on_contact": "continue"}, {"angle_encoding": "sincos"}, {"walls_sensed": False},
            {"obstacle_y": 280.0}, {"walls": ("top", "bottom")}, {"walls": ()},
            {"push_distance": 3.7, "push_rotation": 7.3, "box_width": 52.5, "box_length": 131.0,
             "obstacle_radius": 21.3, "sensor_range": 95.0},
            {"team_sizes": np.array([3, 4, 5, 6] * 10)}]


@pytest.mark.parametrize("settings", SETTINGS)
def test_random_steps_are_the_numpy_steps(settings, monkeypatch):
    """40 envs of 6 agents from random poses (near the obstacle, walls and goal too) with
    random actions; a reset to given poses halfway and a keep()."""
    sampled = []  # numpy's dense sampling ran (the compiled one must then agree with it)
    dense_wall, dense_obstacle = sim.geometry.wall_contacts_at, sim.geometry.obstacle_contact_at
    monkeypatch.setattr(sim.geometry, "wall_contacts_at", lambda *a: sampled.append(1) or dense_wall(*a))
    monkeypatch.setattr(sim.geometry, "obstacle_contact_at",
                        lambda *a: sampled.append(1) or dense_obstacle(*a))
    compiled, numpy_step = pair(40, 6, max_steps=200, **settings)
    rng = np.random.default_rng(3)
    layout = compiled.layout

    def random_poses(n):
        return np.column_stack([rng.uniform(0.05, 0.95, n) * layout.arena_width,
                                rng.uniform(0.05, 0.95, n) * layout.arena_height, rng.uniform(0, 360, n)])

    poses = random_poses(40)
    compiled.reset(poses), numpy_step.reset(poses)
    ends = successes = 0
    for t in range(600):
        actions = rng.integers(0, 6, size=(compiled.n_envs, 6))
        actions[rng.random(compiled.n_envs) < 0.3] = 1  # every agent a2: straight ahead
        a, b = compiled.step(actions), numpy_step.step(actions)
        assert_same(a, b, t)
        ends += int((a.terminated | a.truncated).sum())
        successes += int(a.success.sum())
        if t == 300:
            poses = random_poses(40)
            compiled.reset(poses), numpy_step.reset(poses)
        if t == 450:
            keep = np.flatnonzero(rng.random(40) < 0.6)
            compiled.keep(keep), numpy_step.keep(keep)
    assert ends > 50 and successes > 0 and sampled


def test_a_batch_of_one_and_bad_actions():
    """B = 1 steps compiled too, and the actions are checked before the kernel sees them."""
    compiled, numpy_step = pair(1, 4)
    compiled.reset(), numpy_step.reset()
    for joint in ([1, 2, 1, 2], [0, 3, 0, 3], [5, 5, 4, 4]):
        assert_same(compiled.step(np.array([joint])), numpy_step.step(np.array([joint])), joint)
    with pytest.raises(ValueError, match=r"actions\[env 0, agent_2\]"):
        compiled.step(np.array([[1, 2, 6, 0]]))


@pytest.mark.parametrize("settings", [{"physics": "pymunk"}, {"momentum": "viscous"},
                                      {"agent_size": 4.0}, {"observe_velocity": True}])
def test_other_settings_step_with_numpy(settings):
    assert not BatchedBoxPushing(4, 3, **settings)._compiled


def test_a_layout_is_compiled_as_its_own_constants():
    """The kernels read the layout from StepConstants: a moved goal moves success and reward."""
    near = np.array([[465.0, 240.0, 0.0]])  # a corner 5 px short of the goal line x = 500
    far_goal = Layout().replace(goal_x=560.0)
    a, b = pair(1, 2, layout=far_goal)
    a.reset(near), b.reset(near)
    out = a.step(np.array([[1, 2]]))
    assert_same(out, b.step(np.array([[1, 2]])), "goal_x 560")
    assert not out.success[0]
    c = BatchedBoxPushing(1, 2)
    c.reset(near)
    assert c.step(np.array([[1, 2]])).success[0]


def test_boxpush_numba_0_selects_the_numpy_step_and_a_bad_value_is_named(monkeypatch):
    monkeypatch.setenv("BOXPUSH_NUMBA", "0")
    assert not BatchedBoxPushing(4, 3)._compiled
    monkeypatch.setenv("BOXPUSH_NUMBA", "yes")
    with pytest.raises(ValueError, match="BOXPUSH_NUMBA: expected 0 .* got 'yes'"):
        BatchedBoxPushing(4, 3)
