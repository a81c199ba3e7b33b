"""The pymunk backend: calibration, real contacts, no tunnelling, errors.

The action-table, determinism and API contract tests run on pymunk through
the `backend` fixture (tests/conftest.py); these are the rigid-body specifics.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, target
from hypothesis import strategies as st

from sim import BatchedBoxPushing, BoxPushingEnv
from sim.kernel import clearance
from sim.pymunk_dynamics import PymunkDynamics, calibrate, penetration
from sim.scenario import load_scenario
from tests.test_dynamics import FREE_SPACE, assert_pose, expected_pose

PAPER = load_scenario("paper")


def with_momentum(model: str):
    return PAPER.overlay({"momentum": {"model": model}})


def one_step(scenario, pose, counts, trace=None):
    dyn = PymunkDynamics(scenario, 1)
    dyn.reset(np.array([pose], dtype=float))
    return dyn, dyn.step(np.array([counts]), trace)


def test_calibrated_moment_is_near_the_uniform_slab():
    cal = calibrate(PAPER)
    # 75 px arm * 5 px / 10 deg [paper] against m (60^2 + 150^2) / 12 of a uniform slab.
    assert cal.moment == pytest.approx(75 * 5 / math.radians(10))
    assert cal.moment / ((60**2 + 150**2) / 12) == pytest.approx(0.9879, abs=1e-4)
    assert cal.impulse * cal.travel == pytest.approx(5.0)


@pytest.mark.parametrize("substeps", [10, 60, 200])
def test_calibration_holds_for_other_configs(substeps):
    lay = FREE_SPACE.overlay({"pushes": {"distance": 2.0, "rotation": 4.0},
                              "pymunk": {"substeps": substeps, "dt": 0.01, "rest_fraction": 0.05}})
    _, out = one_step(lay, (1500.0, 1500.0, 45.0), [0, 2, 0, 0, 0, 0])
    rad = math.radians(45.0)
    assert_pose(out.poses[0], (1500 + 4 * math.cos(rad), 1500 + 4 * math.sin(rad), 37.0),
                1e-6, 1e-6)


def test_ground_friction_is_viscous_and_the_box_rests_after_the_step():
    lay = FREE_SPACE
    trace = [[]]
    dyn, out = one_step(lay, (1500.0, 1500.0, 0.0), [0, 1, 1, 0, 0, 0], trace)
    xs = np.array([1500.0] + [p[0] for p in trace[0]])
    moves = np.diff(xs)
    assert len(moves) == lay.pymunk.substeps
    # Each substep keeps the same fraction of the velocity; the last one
    # leaves pymunk_rest_fraction of the push velocity, which is then removed.
    np.testing.assert_allclose(moves[1:] / moves[:-1], moves[1] / moves[0], rtol=1e-9)
    assert moves[-1] / moves[0] * moves[1] / moves[0] == pytest.approx(lay.pymunk.rest_fraction)
    body = dyn._scenes[0].body
    assert tuple(body.velocity) == (0.0, 0.0) and body.angular_velocity == 0.0
    again = dyn.step(np.zeros((1, 6), dtype=int))  # no push: nothing moves
    np.testing.assert_array_equal(again.poses, out.poses)


def test_box_stops_at_the_obstacle_and_the_episode_terminates():
    env = BatchedBoxPushing(1, 4, physics="pymunk", autoreset=False)
    env.reset(np.array([250.0, 240.0, 0.0]))  # front face 5 px from the obstacle
    out = env.step(np.array([[1, 2, 1, 2]]))
    assert out.terminated[0] and out.obstacle_contact[0] and not out.wall_contact[0]
    assert out.reward_terms[0, 2] == -900.0
    # The kinematic box would end at x = 270, inside the obstacle; this one is stopped.
    x = out.poses[0, 0]
    assert 254.0 < x <= 255.0 + 1.0
    assert penetration(env.scenario, out.poses)[0] <= 1.0


def test_continue_deflects_and_slides_where_kinematic_passes_through():
    # The box's lower front corner clips the top of the obstacle.
    start = np.array([200.0, 325.0, 0.0])
    paths = {}
    for physics in ("kinematic", "pymunk"):
        env = BoxPushingEnv(n_agents=4, physics=physics, scenario="contact_continue")
        env.reset(options={"box_pose": tuple(start)})
        poses, collisions = [], 0
        for _ in range(8):
            _, rew, term, trunc, info = env.step({f"agent_{i}": (1, 2)[i % 2] for i in range(4)})
            assert not term["agent_0"] and not trunc["agent_0"]  # contact does not end it
            collisions += info["agent_0"]["reward_col"] == -900.0
            poses.append(info["agent_0"]["box_pose"])
        paths[physics] = np.array(poses)
        assert collisions >= 3  # the collision reward on every contact step
    np.testing.assert_allclose(paths["kinematic"][-1], [360.0, 325.0, 0.0])  # straight through
    pym = paths["pymunk"]
    assert pym[:, 1].max() > 330.0  # pushed up by the obstacle
    turn = (pym[-1, 2] + 180.0) % 360.0 - 180.0
    assert turn < -20.0  # and turned clockwise by the off-centre contact
    assert (penetration(PAPER, pym) <= 1.0).all()


def test_wall_is_solid():
    lay = PAPER
    _, out = one_step(lay, (40.0, 240.0, 0.0), [0, 0, 0, 0, 6, 6])  # 60 px into the left wall
    assert out.wall_contact[0] and not out.obstacle_contact[0]
    assert 29.0 <= out.poses[0, 0] <= 31.0


def test_a_step_that_may_reach_a_wall_is_finer_and_still_calibrated():
    lay = PAPER
    # 10 px from the left wall, pushed away from it by 12 agents: the free path
    # bound reaches the wall, so the step is graded, but nothing is touched.
    pose, counts = (40.0, 240.0, 0.0), [0, 6, 6, 0, 0, 0]
    trace = [[]]
    _, out = one_step(lay, pose, counts, trace)
    assert not out.wall_contact[0]
    assert_pose(out.poses[0], expected_pose(pose, counts), 1e-6, 1e-6)
    sub = np.array([pose[:2]] + [p[:2] for p in trace[0]])
    assert len(sub) - 1 > lay.pymunk.substeps
    assert np.hypot(*np.diff(sub, axis=0).T).max() <= lay.pymunk.max_move
    # Far from everything the same push keeps the layout's uniform substeps.
    trace = [[]]
    one_step(lay, (450.0, 240.0, 0.0), [0, 1, 0, 0, 0, 0], trace)
    assert len(trace[0]) == lay.pymunk.substeps


def test_graded_steps_are_bit_identical_alone_and_in_a_batch():
    lay = PAPER
    starts = np.array([[250.0, 240.0, 0.0], [40.0, 240.0, 30.0], [300.0, 100.0, 80.0],
                       [450.0, 240.0, 0.0], [200.0, 390.0, 95.0]])
    counts = np.random.default_rng(7).integers(0, 3, size=(20, len(starts), 6))
    batch = PymunkDynamics(lay, len(starts))
    batch.reset(starts)
    together = np.array([batch.step(c).poses for c in counts])
    for i, start in enumerate(starts):
        alone = PymunkDynamics(lay, 1)
        alone.reset(start[None])
        poses = np.array([alone.step(c[i][None]).poses[0] for c in counts])
        assert poses.tobytes() == together[:, i].tobytes(), i


# Poses clear of the obstacle and the walls, most of them close to one, then
# up to 12 agents per step, often all on one region (the fastest corner motion).
team = st.one_of(st.lists(st.integers(0, 5), min_size=1, max_size=12),
                 st.tuples(st.integers(0, 5), st.integers(1, 12)).map(lambda a: [a[0]] * a[1]))


near_obstacle = st.tuples(st.floats(180, 420), st.floats(120, 360))
near_left_wall = st.tuples(st.floats(30, 160), st.floats(30, 450))
near_top_or_bottom = st.tuples(st.floats(30, 570), st.one_of(st.floats(30, 160), st.floats(320, 450)))
anywhere = st.tuples(st.floats(40, 560), st.floats(40, 440))
CONTACTS = []  # steps with contact, over all examples


def no_tunnelling(xy, theta, steps):
    lay = PAPER
    x, y = xy
    assume(clearance(lay, np.array([[x, y, theta]]))[0] > 0)
    dyn = PymunkDynamics(lay, 1)
    dyn.reset(np.array([[x, y, theta]]))
    deepest = 0.0
    # Continue mode: the box is pushed on after a contact, against the
    # obstacle or the wall it touches.
    for actions in steps:
        trace = [[]]
        out = dyn.step(np.bincount(actions, minlength=6)[None], trace)
        assert penetration(lay, out.poses)[0] <= 1.0  # the poses the env sees
        # And at every substep within the step: never more than 1 px in.
        sub = np.array(trace[0])
        sub[:, 2] = np.rad2deg(sub[:, 2])
        depth = penetration(lay, sub).max()
        assert depth <= 1.0, (x, y, theta, actions)
        deepest = max(deepest, depth)
        CONTACTS.append(bool(out.obstacle_contact[0] | out.wall_contact[0]))
    target(float(deepest))  # steer the search towards the deepest transient overlap


POSES_AND_TEAMS = dict(xy=st.one_of(near_obstacle, near_left_wall, near_top_or_bottom, anywhere),
                       theta=st.floats(0, 360, exclude_max=True),
                       steps=st.lists(team, min_size=1, max_size=5))


@settings(max_examples=200, deadline=None)
@given(**POSES_AND_TEAMS)
def test_no_tunnelling_with_up_to_12_agents(xy, theta, steps):
    no_tunnelling(xy, theta, steps)


@pytest.mark.slow
@settings(max_examples=1000, deadline=None)
@given(**POSES_AND_TEAMS)
def test_no_tunnelling_with_up_to_12_agents_long_search(xy, theta, steps):
    no_tunnelling(xy, theta, steps)


def test_the_tunnelling_search_reached_contacts():
    if not CONTACTS:
        pytest.skip("run with test_no_tunnelling_with_up_to_12_agents")
    assert sum(CONTACTS) >= 20, sum(CONTACTS)


def test_free_space_step_equals_kinematic_for_a_long_push_sequence():
    rng = np.random.default_rng(3)
    dyn = PymunkDynamics(FREE_SPACE, 1)
    dyn.reset(np.array([[1500.0, 1500.0, 0.0]]))
    pose = (1500.0, 1500.0, 0.0)
    for _ in range(50):
        counts = np.bincount(rng.integers(0, 6, size=4), minlength=6)
        pose = expected_pose(pose, counts.tolist())
        out = dyn.step(counts[None])
    assert_pose(out.poses[0], pose, 1e-6, 1e-6)  # no drift over 50 steps


def test_reset_builds_a_fresh_space_and_replays_bit_identically():
    actions = np.random.default_rng(5).integers(0, 6, size=(40, 3))
    env = BatchedBoxPushing(1, 3, physics="pymunk", scenario="contact_continue", autoreset=False)
    runs, spaces = [], []
    for _ in range(2):
        env.reset(np.array([230.0, 300.0, 10.0]))
        spaces.append(env.backend._scenes[0].space)
        runs.append(np.array([env.step(a[None]).poses[0] for a in actions]))
        assert env.backend._scenes[0].space is spaces[-1]  # steps keep the space
    assert spaces[0] is not spaces[1]  # each reset builds a new one
    assert runs[0].tobytes() == runs[1].tobytes()
    assert penetration(env.scenario, runs[0]).max() <= 1.0


def test_config_reaches_the_backend_through_the_scenario():
    scenario = PAPER.overlay({"pymunk": {"substeps": 12, "friction": 0.0}})
    env = BoxPushingEnv(n_agents=2, physics="pymunk", scenario=scenario)
    assert env.scenario.pymunk.substeps == 12 and env.core.backend.scenario is scenario
    assert env.core.backend._uniform == (scenario.pymunk.dt,) * 12
    env.reset()
    _, _, _, _, info = env.step({"agent_0": 1, "agent_1": 2})
    np.testing.assert_allclose(info["agent_0"]["box_pose"], [130.0, 240.0, 0.0], atol=1e-9)


@pytest.mark.parametrize(
    ("changes", "match"),
    [({"pymunk": {"substeps": 0}}, "scenario pymunk.substeps"),
     ({"pymunk": {"substeps": 2.5}}, "scenario pymunk.substeps"),
     ({"pymunk": {"dt": 0.0}}, "scenario pymunk.dt"),
     ({"pymunk": {"rest_fraction": 1.0}}, "scenario pymunk.rest_fraction"),
     ({"pymunk": {"rest_fraction": 0.0}}, "scenario pymunk.rest_fraction"),
     ({"pymunk": {"friction": -0.1}}, "scenario pymunk.friction"),
     ({"pymunk": {"dt": float("nan")}}, "scenario pymunk.dt"),
     ({"pushes": {"distance": 1e308}}, "scenario pushes.distance")],
)
def test_bad_config_names_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        BatchedBoxPushing(1, 2, physics="pymunk", scenario=changes)


# sim.kernel.clearance of a pose with a NaN coordinate is NaN, so a glided box whose pose went
# non-finite is not taken to be near the obstacle and stepped in its (finite) scene.
@pytest.mark.parametrize("path", ["scene", "glide"])
def test_non_finite_state_raises(path):
    dyn = PymunkDynamics(PAPER, 3)
    with pytest.raises(ValueError, match="poses"):
        dyn.reset(np.array([[120.0, float("inf"), 0.0], [120.0, 240.0, 0.0], [400.0, 240.0, 0.0]]))
    # A corrupted state, of a box its scene steps (beside the obstacle) or of one glided in
    # free space with the others (sim.pymunk_dynamics.PymunkDynamics._glide).
    if path == "scene":
        dyn.reset(np.array([[120.0, 240.0, 0.0], [250.0, 240.0, 0.0], [400.0, 100.0, 0.0]]))
        dyn._scenes[1].body.position = (float("nan"), 240.0)
    else:
        dyn.reset(np.array([[400.0, 100.0, 0.0], [400.0, 380.0, 0.0], [600.0, 100.0, 0.0]]))
        dyn.poses[1, 0] = float("nan")
    with pytest.raises(FloatingPointError, match="env 1.*non-finite"):
        dyn.step(np.array([[0, 1, 1, 0, 0, 0]] * 3))


# pymunk's walls (sim.pymunk_dynamics._Scene) end where the scenario's segments end, as the
# kernel's clearance, which decides whether a box may glide, measures them: a box beyond the end
# of a wall (x in 600..650 here, the arena's open right side) steps alike glided or in its scene,
# whatever the batch (GLIDE_MIN_BOXES) and whether a trace is asked for. (They once ran on 50 px
# past both ends, and such a box met the run-on in its scene only.)
# The same walls run on far past the arena: no box reaches their ends.
LONG_WALLS = {"arena": {"walls": [[-3000.0, 480.0, 3000.0, 480.0], [-3000.0, 0.0, 3000.0, 0.0],
                                  [0.0, -3000.0, 0.0, 3000.0]]}}


@pytest.mark.parametrize(("momentum", "on_contact", "walls"), [
    ("none", "terminate", "paper"),
    ("none", "continue", "paper"),  # its boxes happen to meet no run-on
    ("viscous", "continue", "paper"),
    ("none", "terminate", "long"), ("none", "continue", "long"), ("viscous", "continue", "long")])
def test_free_boxes_glide_bit_for_bit_as_their_scenes_step_them(momentum, on_contact, walls):
    # Boxes whose free path reaches nothing are integrated in one numpy pass (_glide); a
    # trace makes every scene step its box instead. Random pushes of 4 and 12 agents, contacts
    # (ending the episode, or not) and resets to random poses: the same bits either way.
    rng = np.random.default_rng(11)
    n = 32
    scenario = with_momentum(momentum).overlay(LONG_WALLS if walls == "long" else {})
    glided, traced = PymunkDynamics(scenario, n), PymunkDynamics(scenario, n)
    free_steps = contacts = 0
    for t in range(150):
        counts = rng.multinomial(12 if t % 5 == 0 else 4, [1 / 6] * 6, size=n)
        fast = glided.step(counts)
        slow = traced.step(counts, trace=[[] for _ in range(n)])
        free_steps += int(glided._stale.sum())
        assert fast.poses.tobytes() == slow.poses.tobytes(), f"step {t}"
        assert glided.velocities.tobytes() == traced.velocities.tobytes(), f"step {t}"
        assert (fast.obstacle_contact == slow.obstacle_contact).all()
        assert (fast.wall_contact == slow.wall_contact).all()
        hit = fast.obstacle_contact | fast.wall_contact
        contacts += int(hit.sum())
        reset = (hit if on_contact == "terminate" else np.zeros(n, bool)) | (rng.random(n) < 0.02)
        if reset.any():
            poses = np.column_stack([rng.uniform(100, 700, reset.sum()), rng.uniform(80, 400, reset.sum()),
                                     rng.uniform(0, 360, reset.sum())])
            glided.reset(poses, np.flatnonzero(reset))
            traced.reset(poses, np.flatnonzero(reset))
    assert free_steps > 0.5 * 150 * n and contacts > 20  # the comparison is not vacuous


def test_a_box_glides_only_once_its_space_caches_no_contact():
    # After a contact pymunk keeps the pair's arbiter (and its impulses, to warm-start a new
    # contact) for a few substeps: a box is glided only after a whole step of its scene
    # that started and stayed out of contact (_Scene.settled).
    dyn = PymunkDynamics(PAPER, 3)
    dyn.reset(np.array([[400.0, 100.0, 0.0], [250.0, 240.0, 0.0], [600.0, 100.0, 0.0]]))
    scene, rest = dyn._scenes[1], np.zeros((3, 6), dtype=int)
    assert scene.settled
    into = rest.copy()
    into[1] = [0, 2, 2, 0, 0, 0]
    assert dyn.step(into).obstacle_contact[1]
    assert not scene.settled and not dyn._stale[1] and dyn._stale[[0, 2]].all()
    # Carry the box clear of everything at once (body and pose): its next step is free.
    dyn.poses[1, :2] = 400.0, 380.0
    scene.body.position = (400.0, 380.0)
    dyn.step(rest)
    assert not dyn._stale[1] and scene.settled  # its scene stepped it: the arbiter expired
    dyn.step(rest)
    assert dyn._stale[1]
    np.testing.assert_array_equal(dyn.poses[1], [400.0, 380.0, 0.0])


def test_coulomb_boxes_never_glide():
    # Coulomb friction is a solved joint, not a factor per substep: every scene steps its box.
    dyn = PymunkDynamics(with_momentum("coulomb"), 4)
    dyn.reset(np.array([[400.0, 100.0, 0.0], [400.0, 380.0, 0.0], [600.0, 100.0, 0.0], [600.0, 380.0, 0.0]]))
    dyn.step(np.array([[0, 1, 1, 0, 0, 0]] * 4))
    assert not dyn._stale.any()


def test_bad_push_counts():
    dyn = PymunkDynamics(PAPER, 2)
    with pytest.raises(ValueError, match="push_counts"):
        dyn.step(np.zeros((3, 6), dtype=int))
    with pytest.raises(ValueError, match="push_counts"):
        dyn.step(np.array([[0, -1, 0, 0, 0, 0], [0] * 6]))


def test_a_box_past_a_walls_end_steps_alike_alone_and_in_a_batch():
    # The box at (660, 400, 0) spans x 630..690, past the top wall's end (600, 480); a4 + a4
    # push it 10 px up, its top end from 475 to 485. Its clearance (30.4 px, to the wall's end)
    # lets it glide in a batch with two other free boxes: no contact, as the kinematic box.
    # Alone, its scene steps it, and meets no wall either (the walls end where the segments do).
    pose = [660.0, 400.0, 0.0]
    assert clearance(PAPER, np.array([pose]))[0] == pytest.approx(np.hypot(30.0, 5.0))
    reached = []
    for physics, n in (("kinematic", 1), ("pymunk", 3), ("pymunk", 1)):
        env = BatchedBoxPushing(n, 2, physics=physics, scenario="contact_continue", autoreset=False)
        env.reset(np.array([pose] + [[400.0, 100.0, 0.0]] * (n - 1)))
        out = env.step(np.array([[3, 3]] * n))
        reached.append((bool(out.wall_contact[0]), round(float(out.poses[0, 1]), 3)))
    assert reached[0] == (False, 410.0) and reached[1] == reached[0]
    assert reached[2] == reached[0]
