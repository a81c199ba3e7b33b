"""Agent bodies (the agent_bodies scenario): squares outside the contact points that collide."""

import numpy as np
import pytest

from sim.batched import BatchedBoxPushing
from sim.kernel import clearance
from sim.scenario import load_scenario
from tests import oracle
from tests.test_dynamics import team

PAPER = load_scenario("paper")
BODIES = load_scenario("agent_bodies")  # agents.size = 10 px
CONTINUE = {"contact": {"on_contact": "continue"}}


def one_step(scenario, pose, actions) -> tuple[bool, bool]:
    """(obstacle, wall) contact of one step of `actions` (0..5 per agent) from `pose`."""
    env = BatchedBoxPushing(1, len(actions), scenario=scenario.overlay(CONTINUE), autoreset=False)
    env.reset(np.array([pose], dtype=float))
    out = env.step(np.array([actions]))
    return bool(out.obstacle_contact[0]), bool(out.wall_contact[0])


def touches(scenario, pose, actions) -> bool:
    return any(one_step(scenario, pose, actions))


def test_the_rectangles_of_queued_agents():
    # a1 pushes -y from the top end (0, 75): three agents queue upwards, a 10 x 30 px rectangle
    # x -5..5, y 75..105 (box frame). Probed with the obstacle's disc (r = 15): the box moves
    # 15 px down (away) in the step, so the start pose decides.
    three = [0, 0, 0]
    # Above the queue: centre 15 + 1 px above its top (y 105) is clear, 1 px lower touches.
    assert not touches(BODIES, (300.0, 240.0 - 105.0 - 16.0, 0.0), three)
    assert touches(BODIES, (300.0, 240.0 - 105.0 - 14.0, 0.0), three)
    # Beside the queue at its height (y 100, 25 px above the box): x 21 clear, x 19 touches.
    assert not touches(BODIES, (300.0 - 21.0, 140.0, 0.0), three)
    assert touches(BODIES, (300.0 - 19.0, 140.0, 0.0), three)
    # Without bodies neither touches; with two agents the queue ends at y 95.
    assert not touches(PAPER, (300.0 - 19.0, 140.0, 0.0), three)
    assert not touches(BODIES, (300.0, 240.0 - 95.0 - 16.0, 0.0), [0, 0])
    assert touches(BODIES, (300.0, 240.0 - 95.0 - 14.0, 0.0), [0, 0])
    # a2 (the back face's upper corner (-30, 75), pushing +x): one square x -40..-30, y 70..80.
    assert oracle.agent_rects(BODIES, [3, 1, 0, 0, 0, 0]) == [
        (0.0, 0.0, 30.0, 75.0), (0.0, 90.0, 5.0, 15.0), (-35.0, 75.0, 5.0, 5.0)]


def test_an_agent_in_front_of_the_obstacle_collides_where_the_box_does_not():
    # The box's back face 4 px right of the obstacle, its upper back corner level with it:
    # the a2 agent's square (x 309..319, y 235..245) overlaps the disc (x up to 315).
    pose = (300.0 + 15.0 + 30.0 + 4.0, 240.0 - 75.0, 0.0)
    assert not touches(PAPER, pose, [1])  # agents as points [paper]
    assert one_step(BODIES, pose, [1]) == (True, False)
    assert not touches(BODIES, pose, [3])  # a4 pushes from the bottom end, far from it


def test_agents_sharing_a_region_queue_outwards_into_the_wall():
    # The back face 42 px from the left wall; a2 and a3 pushes cancel each other's turn.
    pose = (42.0 + 30.0, 240.0, 0.0)
    four = [1] * 4 + [2] * 4  # queues of 4: 40 px deep, clear of the wall by 2 px
    five = [1] * 5 + [2] * 5  # queues of 5: 50 px, through it
    assert not touches(BODIES, pose, four)
    assert one_step(BODIES, pose, five) == (False, True)
    assert not touches(PAPER, pose, five)


def test_a_body_contact_ends_the_episode_with_the_collision_reward():
    env = BatchedBoxPushing(1, 1, scenario=BODIES, autoreset=False)
    env.reset(np.array([300.0 + 15.0 + 30.0 + 4.0, 240.0 - 75.0, 0.0]))
    out = env.step(np.array([[1]]))
    assert out.terminated[0] and out.obstacle_contact[0] and out.reward_terms[0, 2] == -900.0


def test_the_swept_test_agrees_with_dense_sampling():
    rng = np.random.default_rng(0)
    n = 150
    starts = np.column_stack([rng.uniform(60, 450, n), rng.uniform(60, 420, n), rng.uniform(0, 360, n)])
    pushes = rng.integers(0, 4, (n, 6))
    pushes[pushes.sum(axis=1) == 0, 1] = 1  # at least one agent
    hits, dense = [], []
    for start, counts in zip(starts, pushes):
        hits.append(one_step(BODIES, start, team(counts)))
        motion = oracle.push_motion(start, counts)
        rects = oracle.agent_rects(BODIES, counts)
        dense.append([g <= 0 for g in oracle.swept_gaps(BODIES, start, motion, rects, n=2001)])
        if hits[-1] != tuple(dense[-1]):  # a graze the sampling and the bisection see apart
            gaps = oracle.swept_gaps(BODIES, start, motion, rects, n=2001)
            assert min(abs(g) for g in gaps) <= 0.05, (start, counts, hits[-1], gaps)
    hits, dense = np.array(hits), np.array(dense)
    assert (hits == dense).mean() > 0.99
    # The cases test both outcomes, and contacts of the bodies that the box alone does not make.
    assert 0 < hits[:, 0].sum() < n and 0 < hits[:, 1].sum() < n
    box_only = np.array([[g <= 0 for g in oracle.swept_gaps(PAPER, s, oracle.push_motion(s, c), n=2001)]
                         for s, c in zip(starts, pushes)])
    assert (hits & ~box_only).any()


def test_agent_bodies_outside_their_model_are_refused():
    with pytest.raises(ValueError, match="agents.size: .*kinematic backend only"):
        BatchedBoxPushing(1, 3, physics="pymunk", scenario=BODIES)
    with pytest.raises(ValueError, match="scenario agents.size: .*'none' or 'viscous'"):
        BODIES.overlay({"momentum": {"model": "coulomb"}})
    with pytest.raises(ValueError, match="scenario agents.size"):
        PAPER.overlay({"agents": {"size": 500.0}})
    BatchedBoxPushing(1, 3, scenario=BODIES.overlay({"momentum": {"model": "viscous"}}))  # allowed


def test_train_config_refuses_agent_bodies_on_pymunk():
    config = pytest.importorskip("training.config", exc_type=ImportError,
                                 reason="training/ is not ported to sim.scenario yet")
    with pytest.raises(ValueError, match="scenario agents.size: .*kinematic backend only"):
        config.TrainConfig(physics="pymunk", scenario="agent_bodies")


def test_a_start_pose_clear_for_the_box_is_clear_for_the_bodies_at_rest():
    # Bodies exist only while agents push: the start check (and reset) look at the box alone.
    assert clearance(BODIES, np.array([BODIES.start_pose]))[0] > 0
    env = BatchedBoxPushing(1, 4, scenario=BODIES)
    env.reset()
    out = env.step(np.array([[1, 2, 1, 2]]))
    assert not out.contact[0]  # the a2/a3 queues, 20 px behind the back face, miss the left wall
