"""Agent bodies (the agent_bodies reading): squares outside the contact points that collide."""

import numpy as np
import pytest

from sim.agent_bodies import _contact_at, agent_rectangles, swept_agent_contact
from sim.batched import BatchedBoxPushing
from sim.dynamics import clearance
from sim.layout import Layout
from training.config import TrainConfig

BODIES = Layout(agent_size=10.0)


def counts(**regions: int) -> np.ndarray:
    """(1, 6) agents per region from a1=..., a6=..."""
    row = np.zeros((1, 6), dtype=np.int64)
    for name, c in regions.items():
        row[0, int(name[1:]) - 1] = c
    return row


def test_the_rectangles_of_queued_agents():
    centres, half = agent_rectangles(BODIES, counts(a1=3, a2=1))
    # a2: the back face's upper corner (-30, 75), pushing +x: one square just behind it.
    assert centres[0, 1].tolist() == [-35.0, 75.0] and half[0, 1].tolist() == [5.0, 5.0]
    # a1: the top end (0, 75), pushing -y: three squares queued upwards, 30 px deep.
    assert centres[0, 0].tolist() == [0.0, 90.0] and half[0, 0].tolist() == [5.0, 15.0]
    assert half[0, 2:].tolist() == [[0.0, 0.0]] * 4  # empty regions


def one_step(layout: Layout, pose, actions) -> bool:
    env = BatchedBoxPushing(1, len(actions), layout=layout, on_contact="continue")
    env.reset(np.array([pose]))
    return bool(env.step(np.array([actions])).contact[0])


def test_an_agent_in_front_of_the_obstacle_collides_where_the_box_does_not():
    # The box's back face 4 px right of the obstacle, its upper back corner level with it:
    # the a2 agent's square (x 309..319, y 235..245) overlaps the disc (x up to 315).
    pose = (300.0 + 15.0 + 30.0 + 4.0, 240.0 - 75.0, 0.0)
    assert not one_step(Layout(), pose, [1])  # agents as points [paper]
    assert one_step(BODIES, pose, [1])
    assert not one_step(BODIES, pose, [3])  # a4 pushes from the bottom end, far from it


def test_agents_sharing_a_region_queue_outwards_into_the_wall():
    # The back face 42 px from the left wall; a2 and a3 pushes cancel each other's turn.
    pose = (42.0 + 30.0, 240.0, 0.0)
    four = [1] * 4 + [2] * 4  # queues of 4: 40 px deep, clear of the wall by 2 px
    five = [1] * 5 + [2] * 5  # queues of 5: 50 px, through it
    assert not one_step(BODIES, pose, four)
    assert one_step(BODIES, pose, five)
    assert not one_step(Layout(), pose, five)


def test_the_swept_test_agrees_with_dense_sampling():
    rng = np.random.default_rng(0)
    b = 400
    start = np.column_stack([rng.uniform(60, 450, b), rng.uniform(60, 420, b), rng.uniform(0, 360, b)])
    motion = np.column_stack([rng.uniform(-30, 30, (b, 2)), rng.uniform(-60, 60, b)])
    push = rng.integers(0, 4, (b, 6))
    obstacle, wall = swept_agent_contact(BODIES, start, motion, push, clearance(BODIES, start))
    s = np.linspace(0.0, 1.0, 4001)[None, :, None]
    centres, half = agent_rectangles(BODIES, push)
    dense_obstacle, dense_wall = _contact_at(BODIES, start[:, None] + s * motion[:, None], centres, half,
                                             push > 0)
    assert obstacle.tolist() == dense_obstacle.any(axis=1).tolist()
    assert wall.tolist() == dense_wall.any(axis=1).tolist()
    assert 0 < obstacle.sum() < b and 0 < wall.sum() < b  # the cases test both outcomes


def test_agent_bodies_outside_their_model_are_refused():
    with pytest.raises(ValueError, match="layout.agent_size: .*kinematic backend only"):
        BatchedBoxPushing(1, 3, physics="pymunk", agent_size=10.0)
    with pytest.raises(ValueError, match="layout.agent_size: .*'none' or 'viscous'"):
        BatchedBoxPushing(1, 3, momentum="coulomb", agent_size=10.0)
    with pytest.raises(ValueError, match=r"agent_size: expected a number of px in \[0, 100\]"):
        TrainConfig(agent_size=-1.0)
    with pytest.raises(ValueError, match="layout.agent_size"):
        Layout(agent_size=500.0)
