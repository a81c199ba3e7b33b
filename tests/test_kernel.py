"""The compiled kernel (sim.kernel) against the brute-force oracles of tests/oracle.py.

The kernel computes contact, sectors, the goal angle and the reward in closed form; the
oracle samples (poses along a motion, points of the obstacle and of the walls) and clamps.
(a) static contact, (b) swept contact, (c) sector bits, (d) s9 and the reward terms of
eqs. (6)-(10); then SPEC.md's hand-computed cases, the single env against a batch, and
bit-identical reruns.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from sim import BatchedBoxPushing, BoxPushingEnv
from sim.kernel import box_sweeps, clearance
from sim.scenario import load_scenario
from tests import oracle

PAPER = load_scenario("paper")
# Arbitrary segments and two obstacles: the kernel is not specialised to the paper's walls.
EXTRA = PAPER.overlay({
    "arena": {"walls": [[0.0, 480.0, 400.0, 480.0], [400.0, 480.0, 600.0, 330.0], [0.0, 0.0, 450.0, 0.0],
                        [450.0, 0.0, 600.0, 120.0], [0.0, 0.0, 0.0, 480.0]]},
    "obstacle": [{"x": 300.0, "y": 240.0, "radius": 15.0}, {"x": 420.0, "y": 150.0, "radius": 22.0}],
}, name="extra")
SCENARIOS = {"paper": PAPER, "extra": EXTRA, "obstacle_off_60": load_scenario("obstacle_off_60"),
             "walls_not_sensed": load_scenario("walls_not_sensed")}

# [px] how close to zero the oracle's sampled least gap may be where it and the kernel disagree
# on a swept contact: a graze (the kernel bisects to contact.resolution, the oracle samples).
GRAZE = 0.01


def random_poses(rng: np.random.Generator, n: int, near: bool = True) -> np.ndarray:
    """(n, 3) poses across the arena, half of them near the obstacle or a wall (if `near`)."""
    poses = np.column_stack([rng.uniform(0, 600, n), rng.uniform(0, 480, n), rng.uniform(0, 360, n)])
    if near:
        k = n // 2
        which = rng.integers(0, 4, k)
        poses[:k, 0] = np.where(which == 0, rng.uniform(200, 400, k),
                                np.where(which == 1, rng.uniform(0, 120, k), rng.uniform(0, 600, k)))
        poses[:k, 1] = np.where(which == 0, rng.uniform(140, 340, k),
                                np.where(which == 2, rng.uniform(0, 110, k),
                                         np.where(which == 3, rng.uniform(370, 480, k), poses[:k, 1])))
    return poses


# --- (a) static contact ----------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_static_clearance_is_the_clamp_and_separating_axis_oracle(name):
    scenario = SCENARIOS[name]
    poses = random_poses(np.random.default_rng(1), 20_000)
    got = clearance(scenario, poses)
    obstacle, wall = oracle.gaps(scenario, poses)
    want = np.minimum(obstacle, wall)
    assert ((got <= 0) == (want <= 0)).all()  # the same contacts, touching included
    # The gap where clear, minus the penetration depth where not: walls that end inside the
    # box included (their depth is the end's, not the box's reach past the wall's line).
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert 0.2 < (want <= 0).mean() < 0.8  # both outcomes, in numbers


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-40, 640), y=st.floats(-40, 520), theta=st.floats(0, 360, exclude_max=True))
def test_static_contact_sign_on_any_pose(x, y, theta):
    pose = np.array([[x, y, theta]])
    got = clearance(EXTRA, pose)[0]
    want = min(g[0] for g in oracle.gaps(EXTRA, pose))
    assert (got <= 0) == (want <= 0), (got, want)
    if want > 0:
        assert got == pytest.approx(want, abs=1e-9)


def test_touching_is_contact():
    # Front face exactly on the obstacle (300 - 15 - 30 = 255), bottom end exactly on the floor.
    assert clearance(PAPER, np.array([[255.0, 240.0, 0.0]]))[0] == pytest.approx(0.0, abs=1e-12)
    assert clearance(PAPER, np.array([[255.0, 240.0, 0.0]]))[0] <= 0.0
    assert clearance(PAPER, np.array([[120.0, 75.0, 0.0]]))[0] <= 0.0
    assert clearance(PAPER, np.array([[120.0, 75.0 + 1e-9, 0.0]]))[0] > 0.0


# --- (b) swept contact -----------------------------------------------------------------------

def check_sweeps(world, scenario, starts, motions) -> tuple[np.ndarray, np.ndarray]:
    """Assert the kernel's box sweeps agree with the oracle's dense sampling, but for grazes;
    the kernel's (obstacle, wall) contacts."""
    obstacle, wall = box_sweeps(world, np.asarray(starts, dtype=float), np.asarray(motions, dtype=float))
    gap_o, gap_w = oracle.swept_gaps_batch(scenario, starts, motions)
    for got, gap, what in ((obstacle, gap_o, "obstacle"), (wall, gap_w, "wall")):
        bad = np.flatnonzero(got != (gap <= 0))
        assert (np.abs(gap[bad]) <= GRAZE).all(), [(what, starts[i], motions[i], got[i], gap[i]) for i in bad]
    return obstacle, wall


@pytest.mark.parametrize("name", ["paper", "extra"])
def test_swept_contact_is_the_dense_sampling(name):
    scenario = SCENARIOS[name]
    world = BatchedBoxPushing(1, 1, scenario=scenario).world
    rng = np.random.default_rng(2)
    starts = random_poses(rng, 300)
    starts = starts[clearance(scenario, starts) > 0]  # clear at the start: the sweep decides
    motions = np.column_stack([rng.uniform(-40, 40, (len(starts), 2)), rng.uniform(-90, 90, len(starts))])
    obstacle, wall = check_sweeps(world, scenario, starts, motions)
    # Both outcomes, for the obstacle and for the walls; and most contacts are not at an end pose.
    assert 5 < obstacle.sum() < len(starts) - 5 and 5 < wall.sum() < len(starts) - 5
    ends = (clearance(scenario, starts + motions) <= 0)
    assert ((obstacle | wall) & ~ends).sum() >= 5


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(x=st.floats(180, 420), y=st.floats(100, 380), theta=st.floats(0, 360, exclude_max=True),
       dx=st.floats(-30, 30), dy=st.floats(-30, 30), turn=st.floats(-120, 120))
def test_swept_contact_near_the_obstacle(x, y, theta, dx, dy, turn):
    world = BatchedBoxPushing(1, 1).world
    check_sweeps(world, PAPER, np.array([[x, y, theta]]), np.array([[dx, dy, turn]]))


def test_a_graze_is_within_the_resolution():
    # The top end slides past the obstacle's bottom 0.1 px below it: no contact, and 0.1 px up
    # it is one; the middle of the motion is the closest pose (end poses are 30 px off).
    world = BatchedBoxPushing(1, 1).world
    below = 240.0 - 15.0 - 75.0 - 0.1
    for y, expected in ((below, False), (below + 0.2, True)):
        obstacle, _ = box_sweeps(world, np.array([[240.0, y, 0.0]]), np.array([[120.0, 0.0, 0.0]]))
        assert bool(obstacle[0]) is expected
        assert (oracle.swept_gaps(PAPER, (240.0, y, 0.0), (120.0, 0.0, 0.0))[0] <= 0) is expected


# --- (c) sector bits -------------------------------------------------------------------------

def kernel_bits(scenario, poses: np.ndarray) -> np.ndarray:
    env = BatchedBoxPushing(len(poses), 1, scenario=scenario)
    return env.reset(poses)[:, :8].astype(int)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_sector_bits_are_the_sampled_bearings(name):
    scenario = SCENARIOS[name]
    poses = random_poses(np.random.default_rng(3), 1000)
    got = kernel_bits(scenario, poses)
    points = oracle.sensed_points(scenario)
    agree = 0
    for pose, bits in zip(poses, got):
        seen = oracle.sector_bits(scenario, pose, points)
        # Every sector a sampled point falls in is set (the kernel's bearing intervals are exact;
        # sampling can only miss a sliver of a sector).
        assert (bits >= seen).all(), (pose, bits.tolist(), seen.tolist())
        agree += (bits == seen).all()
    assert agree >= 0.99 * len(poses), agree
    assert 0 < got.mean() < 1


def on_a_wall_line(scenario, pose) -> bool:
    """The box centre on a wall segment (to 1e-9 px): the degenerate pose of KNOWN_BUG_CENTRE_ON_WALL."""
    p = np.array(pose[:2], dtype=float)
    for x0, y0, x1, y1 in scenario.arena.walls:
        a, d = np.array([x0, y0]), np.array([x1 - x0, y1 - y0])
        t = min(max(float((p - a) @ d / (d @ d)), 0.0), 1.0)
        if np.linalg.norm(p - a - t * d) < 1e-9:
            return True
    return False


@settings(max_examples=150, deadline=None)
@given(x=st.floats(0, 600), y=st.floats(0, 480), theta=st.floats(0, 360, exclude_max=True))
def test_every_sampled_sector_is_set(x, y, theta):
    pose = np.array([x, y, theta])
    assume(not on_a_wall_line(EXTRA, pose))
    bits = kernel_bits(EXTRA, pose[None])[0]
    # Points that round onto a sector boundary (hypothesis likes y = 0 and theta = 1e-200, a
    # wall's line through the centre at bearing 180 - 1e-207 deg) may be in either sector.
    assert (bits >= oracle.sector_bits(EXTRA, pose, margin=1e-6)).all()


# Found by the property above: with the box centre exactly on a wall segment the wall's points
# lie at two opposite bearings (90 and 270 deg for the left wall at theta 0), not on an arc of
# 180 deg. The pose is reachable when contact continues: 12 steps of a5 + a6 from the start
# reach (0, 240, 0).
@pytest.mark.parametrize("pose", [(0.0, 240.0, 0.0), (300.0, 480.0, 0.0), (0.0, 240.0, 90.0)])
def test_a_centre_on_a_wall_sees_the_wall_at_two_bearings(pose):
    bits = kernel_bits(PAPER, np.array([pose]))[0]
    np.testing.assert_array_equal(bits, oracle.sector_bits(PAPER, np.array(pose)))


def test_walls_not_sensed_leaves_the_obstacle_only_and_the_walls_still_collide():
    unsensed = SCENARIOS["walls_not_sensed"]
    no_walls = PAPER.overlay({"arena": {"walls": []}})
    poses = random_poses(np.random.default_rng(4), 500)
    np.testing.assert_array_equal(kernel_bits(unsensed, poses), kernel_bits(no_walls, poses))
    assert kernel_bits(unsensed, np.array([PAPER.start_pose]))[0].tolist() == [0] * 8
    env = BatchedBoxPushing(1, 2, scenario=unsensed, autoreset=False)
    env.reset(np.array([40.0, 240.0, 0.0]))  # back face 10 px from the left wall
    out = env.step(np.array([[4, 5]]))  # a5 + a6: 10 px back, onto it
    assert out.wall_contact[0] and out.terminated[0] and out.final_obs[0, :8].tolist() == [0] * 8


# --- (d) the goal angle and the reward terms ---------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(x=st.floats(0, 600), y=st.floats(0, 480), theta=st.floats(0, 360, exclude_max=True))
def test_s9_is_the_goal_angle_of_eq_5(x, y, theta):
    obs = BatchedBoxPushing(1, 1).reset(np.array([x, y, theta]))[0]
    assert obs[8] == pytest.approx(oracle.s9(PAPER, (x, y, theta)), abs=2e-6)
    sincos = BatchedBoxPushing(1, 1, scenario="angle_sincos").reset(np.array([x, y, theta]))[0]
    alpha = math.radians(oracle.goal_polar(PAPER, (x, y, theta))[1])
    np.testing.assert_allclose(sincos[8:], [math.sin(alpha), math.cos(alpha)], atol=2e-6)


@pytest.mark.parametrize("name", ["paper", "contact_continue", "agent_bodies"])
def test_reward_terms_are_eqs_6_to_10_of_the_poses(name):
    """Random episodes (a third of the agents push straight ahead, so some reach the goal):
    every step's reward terms, reward, success and s9, recomputed from the poses."""
    scenario = load_scenario(name)
    n_envs, n_agents = 16, 4
    env = BatchedBoxPushing(n_envs, n_agents, scenario=scenario)
    env.reset()
    rng = np.random.default_rng(5)
    before = env.poses
    touched = np.zeros(n_envs, dtype=bool)
    successes = contacts = 0
    for _ in range(400):
        actions = rng.integers(0, 6, (n_envs, n_agents))
        actions[rng.random(n_envs) < 0.4] = [1, 2, 1, 2]  # a2 a3 a2 a3: 20 px ahead
        out = env.step(actions)
        touched |= out.contact
        for b in range(n_envs):
            pose = out.poses[b]
            success = oracle.reaches_goal_line(scenario, pose) and not touched[b]
            assert out.success[b] == success
            terms = oracle.reward_terms(scenario, before[b], pose, bool(out.contact[b]), success)
            np.testing.assert_allclose(out.reward_terms[b], terms, rtol=0, atol=1e-9)
            assert out.reward[b] == pytest.approx(oracle.total_reward(scenario, terms), abs=1e-9)
            assert out.final_obs[b, 8] == pytest.approx(oracle.s9(scenario, pose), abs=2e-6)
        ended = out.terminated | out.truncated
        successes += int(out.success.sum())
        contacts += int(out.contact.sum())
        before = out.poses.copy()
        before[ended] = scenario.start_pose  # auto-reset
        touched[ended] = False
    assert successes > 0 and contacts > 0


# --- hand-computed cases (SPEC.md) -------------------------------------------------------------

def test_the_start_observation_by_hand():
    # The left wall 120 px behind the centre: bearings 180 +- acos(120 / 150) = 143.1..216.9 deg,
    # sectors 3 and 4; the obstacle 180 px ahead (165 px to its edge) is out of range; the box
    # x axis points at the goal: alpha = 0, s9 = -1.
    obs = BatchedBoxPushing(1, 3).reset()
    np.testing.assert_array_equal(obs[0], [0, 0, 0, 1, 1, 0, 0, 0, -1])
    np.testing.assert_array_equal(oracle.sector_bits(PAPER, PAPER.start_pose), [0, 0, 0, 1, 1, 0, 0, 0])


def test_a2_a3_from_the_start_by_hand():
    # 10 px along +x: D 380 -> 370, R_dis = 10 * 2.5 = 25; R_rot = cos 0 - 0.98 = 0.02.
    env = BatchedBoxPushing(1, 2, autoreset=False)
    env.reset()
    out = env.step(np.array([[1, 2]]))
    np.testing.assert_allclose(out.poses[0], [130.0, 240.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out.reward_terms[0], [25.0, 0.02, 0.0, 0.0], atol=1e-12)
    assert out.reward[0] == pytest.approx(0.6 * 25 + 0.1 * 0.02)
    assert out.reward[0] == pytest.approx(15.002, abs=1e-12)


def test_a_100_px_jump_through_the_obstacle_is_a_contact():
    # 20 agents on a2 and a3: 100 px along +x. The front face at 280 < 285 before and the back
    # face at 320 > 315 after: both end poses clear, the motion passes through the obstacle.
    start, end = np.array([[250.0, 240.0, 0.0]]), np.array([[350.0, 240.0, 0.0]])
    assert clearance(PAPER, start)[0] > 0 and clearance(PAPER, end)[0] > 0
    env = BatchedBoxPushing(1, 20, autoreset=False)
    env.reset(start)
    out = env.step(np.array([[1] * 10 + [2] * 10]))
    np.testing.assert_allclose(out.poses, end, atol=1e-9)
    assert out.obstacle_contact[0] and not out.wall_contact[0] and out.terminated[0]
    assert oracle.swept_gaps(PAPER, start[0], (100.0, 0.0, 0.0))[0] < 0


@pytest.mark.parametrize("name", ["paper", "contact_continue", "angle_sincos", "agent_bodies",
                                  "momentum_viscous", "observe_velocity"])
def test_the_single_env_and_a_batch_agree_step_for_step(name):
    # Episodes of at most 60 steps, so that truncations come as well as contacts.
    scenario = load_scenario(name).overlay({"episode": {"max_steps": 60}}, name=name)
    n_envs, n_agents, n_steps = 5, 4, 250
    actions = np.random.default_rng(6).integers(0, 6, (n_steps, n_envs, n_agents))
    batch = BatchedBoxPushing(n_envs, n_agents, scenario=scenario)
    batch.reset()
    singles = [BoxPushingEnv(n_agents=n_agents, scenario=scenario) for _ in range(n_envs)]
    for env in singles:
        env.reset()
    ended = 0
    for t in range(n_steps):
        out = batch.step(actions[t])
        for b, env in enumerate(singles):
            joint = {f"agent_{i}": int(actions[t, b, i]) for i in range(n_agents)}
            obs, rew, term, trunc, info = env.step(joint)
            assert obs["agent_0"].tobytes() == out.final_obs[b].tobytes()
            assert rew["agent_0"] == out.reward[b] and info["agent_0"]["box_pose"] == tuple(out.poses[b])
            assert (term["agent_0"], trunc["agent_0"]) == (out.terminated[b], out.truncated[b])
            if not env.agents:
                obs, _ = env.reset()
                assert obs["agent_0"].tobytes() == out.obs[b].tobytes()
                ended += 1
    assert ended >= 5


@pytest.mark.parametrize("physics", ["kinematic", "pymunk"])
def test_two_runs_with_the_same_actions_are_bit_identical(physics):
    def run() -> bytes:
        env = BatchedBoxPushing(8, 5, physics=physics, scenario="contact_continue")
        chunks = [env.reset().tobytes()]
        rng = np.random.default_rng(8)
        for _ in range(150):
            out = env.step(rng.integers(0, 6, (8, 5)))
            chunks += [np.ascontiguousarray(a).tobytes() for a in out]
        return b"".join(chunks)

    assert run() == run()


@pytest.mark.parametrize("bearing, sector", [(0, 0), (45, 1), (90, 2), (135, 3), (180, 4), (225, 5),
                                             (270, 6), (315, 7), (44.9, 0), (89.9, 1), (314.9, 6)])
def test_a_bearing_on_a_sector_boundary_opens_the_next_sector(bearing, sector) -> None:
    # Sector k is [45 k, 45 (k + 1)): a direction exactly on an axis or a diagonal belongs to the
    # sector it opens (the authors' integer dots make such bearings happen).
    from sim.kernel import octant

    exact = {0: (1.0, 0.0), 45: (1.0, 1.0), 90: (0.0, 1.0), 135: (-1.0, 1.0), 180: (-1.0, 0.0),
             225: (-1.0, -1.0), 270: (0.0, -1.0), 315: (1.0, -1.0)}
    u, v = exact.get(bearing, (math.cos(math.radians(bearing)), math.sin(math.radians(bearing))))
    assert octant(u, v) == sector


def test_wrap360_is_pythons_float_modulo_bit_for_bit():
    """The kernel's angle wrap against `angle % 360.0` on its fast ranges' edges, signed zeros,
    a negative angle that rounds to 360, the infinities, and random angles near and far."""
    from sim.kernel import wrap360

    rng = np.random.default_rng(0)
    edges = [0.0, -0.0, 180.0, -180.0, 360.0, -360.0, 720.0, -720.0, 1e-300, -1e-300, -1e-17, 5e-324,
             -5e-324, np.nextafter(360.0, 0.0), np.nextafter(720.0, 0.0), np.nextafter(-360.0, 0.0),
             np.nextafter(-360.0, -1e9), np.inf, -np.inf]
    angles = np.concatenate([edges, rng.uniform(-361.0, 721.0, 20_000), rng.uniform(-1e6, 1e6, 2_000),
                             rng.uniform(-1.0, 1.0, 2_000) * 1e-12])
    expected = np.array([a % 360.0 if math.isfinite(a) else math.nan for a in angles.tolist()])
    got = np.array([wrap360(a) for a in angles.tolist()])
    same = (got.view(np.int64) == expected.view(np.int64)) | (np.isnan(got) & np.isnan(expected))
    assert same.all(), angles[~same][:5]
    assert np.isnan(wrap360(np.nan))


def test_heading_is_the_c_librarys_cosine_and_sine_bit_for_bit():
    """The kernel's looked-up heading against cos and sin of the radians as the compiled step
    called them before the table: every entry, the table's ends and just past them, signed zeros,
    non-multiples, NaN and the infinities."""
    from numba import njit

    from sim.kernel import HEADING_END, HEADING_FIRST, HEADING_STEPS, heading

    @njit
    def libm(theta):
        rad = math.radians(theta)
        return math.cos(rad), math.sin(rad)

    rng = np.random.default_rng(0)
    entries = np.arange(HEADING_FIRST, HEADING_END) / HEADING_STEPS
    edges = [0.0, -0.0, HEADING_FIRST / HEADING_STEPS, HEADING_END / HEADING_STEPS,
             np.nextafter(HEADING_END / HEADING_STEPS, 0.0), (HEADING_FIRST - 1) / HEADING_STEPS,
             1.0 / 16.0, 1e-300, -5e-324, np.inf, -np.inf, np.nan]
    angles = np.concatenate([entries, edges, rng.uniform(-400.0, 760.0, 20_000)]).tolist()
    got = np.array([heading(a) for a in angles])
    expected = np.array([libm(a) for a in angles])
    same = (got.view(np.int64) == expected.view(np.int64)) | (np.isnan(got) & np.isnan(expected))
    assert same.all(), np.array(angles)[~same.all(axis=1)][:5]
