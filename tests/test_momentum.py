"""Momentum: viscous and Coulomb ground friction glide as their equations say, on both
backends, without tunnelling, deterministically; "none" leaves the box at rest after every step.

Oracles: the paper's calibration (10 px / 20 deg per two pushes from rest), an explicit
per-substep integration written here (x += v dt, then friction on v), independent of the
closed forms in sim/kernel.py, and dense sampling of the substep polyline with the static
contact test of tests/oracle.py. (The SHA-256 digests of the code before momentum that this
file pinned compared against the deleted numpy step; determinism is checked instead.)
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.batched import BatchedBoxPushing
from sim.env import BoxPushingEnv
from sim.kernel import (
    N_STATE,
    SPIN,
    THETA,
    VX,
    VY,
    World,
    X,
    Y,
    box_vertices,
    clearance,
    move_box,
    set_headings,
    unpack,
)
from sim.pymunk_dynamics import PymunkDynamics, ground_friction, penetration
from sim.regions import push_effects
from sim.scenario import load_scenario
from tests import oracle
from tests.test_dynamics import Pusher

BACKENDS = ("kinematic", "pymunk")
MODELS = ("viscous", "coulomb")
PAPER = load_scenario("paper")
START = np.array(PAPER.start_pose)


def with_momentum(model: str, scenario=PAPER, **changes):
    return scenario.overlay({"momentum": {"model": model}, **changes})


def counts(**pushes: int) -> np.ndarray:
    """(6,) agents per region, e.g. counts(a2=1, a3=1)."""
    c = np.zeros(6, dtype=np.int64)
    for name, n in pushes.items():
        c[int(name[1]) - 1] = n
    return c


def substep_glide(speed: float, model: str, scenario=PAPER, spin: bool = False) -> tuple[float, float]:
    """(distance, end speed) of one step integrated substep by substep, as pymunk does.

    Written from the model's definition (docs/momentum.md), not from sim.kernel: viscous keeps
    f^(1/N) of the speed per substep, Coulomb loses a fixed (1 - f) * s2 / N, s2 the speed of two
    pushes from rest, whose first step must cover 2 * push (distance or rotation).
    """
    n, dt = scenario.pymunk.substeps, scenario.pymunk.dt
    push = scenario.pushes.rotation if spin else scenario.pushes.distance
    if model == "viscous":
        f = scenario.momentum.viscous_speed_left
        keep = f ** (1 / n)
        # two pushes: s2 * dt * sum keep^i = 2 push
        s2 = 2 * push / (dt * sum(keep**i for i in range(n)))
    else:
        f = scenario.momentum.coulomb_speed_left
        # two pushes: s2 * dt * sum (1 - (1 - f) i / n) = 2 push
        s2 = 2 * push / (dt * sum(1 - (1 - f) * i / n for i in range(n)))
    distance = 0.0
    for _ in range(n):
        distance += speed * dt
        speed = speed * keep if model == "viscous" else max(speed - (1 - f) * s2 / n, 0.0)
    return distance, speed


def push_speed(model: str, scenario=PAPER) -> float:
    """[px/s] the speed one push gives a box at rest, from the calibration: a step of two pushes
    covers 2 * push_distance (bisection on the oracle, no closed form)."""
    lo, hi = 0.0, 1000.0
    for _ in range(200):
        mid = (lo + hi) / 2
        short = substep_glide(2 * mid, model, scenario)[0] < 2 * scenario.pushes.distance
        lo, hi = (mid, hi) if short else (lo, mid)
    return lo


def reached_goal(scenario, poses: np.ndarray) -> np.ndarray:
    """(B,) a box corner at x >= goal.success_x."""
    return box_vertices(scenario, poses)[..., 0].max(axis=-1) >= scenario.goal.success_x


# --- determinism (replaces the digests of the code before momentum) ------------------------------

def rollout_digest(physics: str, scenario, n_envs: int, n_steps: int) -> str:
    """sha256 of (reset obs, then per step obs, reward, poses, contact, terminated, truncated) of
    6 agents acting at random (np.random.default_rng(11)) in a fresh batch."""
    rng = np.random.default_rng(11)
    env = BatchedBoxPushing(n_envs, 6, physics=physics, scenario=scenario)
    h = hashlib.sha256(env.reset().tobytes())
    for _ in range(n_steps):
        out = env.step(rng.integers(0, 6, size=(n_envs, 6)))
        for a in (out.obs, out.reward, out.poses, out.contact, out.terminated, out.truncated,
                  env.velocities):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize(("physics", "n_envs", "n_steps"), [("kinematic", 16, 300), ("pymunk", 4, 150)])
@pytest.mark.parametrize("on_contact", ["terminate", "continue"])
def test_momentum_none_rollouts_are_deterministic_and_see_the_physics(physics, n_envs, n_steps, on_contact):
    scenario = PAPER.overlay({"contact": {"on_contact": on_contact}})
    first = rollout_digest(physics, scenario, n_envs, n_steps)
    assert rollout_digest(physics, scenario, n_envs, n_steps) == first  # two fresh envs, same bytes
    # The digest sees the physics: a momentum model changes it.
    assert rollout_digest(physics, with_momentum("viscous", scenario), n_envs, n_steps) != first


@pytest.mark.parametrize("physics", BACKENDS)
@pytest.mark.parametrize("model", MODELS)
def test_200_steps_are_bit_for_bit_deterministic(physics, model):
    scenario = with_momentum(model, load_scenario("contact_continue"))
    digests = {rollout_digest(physics, scenario, 2, 200) for _ in range(2)}
    assert len(digests) == 1


def test_momentum_none_leaves_no_velocity():
    env = BatchedBoxPushing(4, 6)
    env.reset()
    rng = np.random.default_rng(2)
    for _ in range(50):
        env.step(rng.integers(0, 6, (4, 6)))
        np.testing.assert_array_equal(env.velocities, 0.0)


def test_momentum_training_is_deterministic(tmp_path):
    trainer = pytest.importorskip("training.trainer", exc_type=ImportError,
                                  reason="training/ is not ported to sim.scenario yet")
    from training.config import TrainConfig

    metrics = []
    for i in range(2):
        trainer.train_runs(TrainConfig(agents=3, episodes=5, scenario="momentum_viscous"), [0],
                           tmp_path / str(i), progress=False)
        metrics.append((tmp_path / str(i) / "n3_s0" / "metrics.csv").read_bytes())
    assert metrics[0] == metrics[1]


# --- calibration and glide ---------------------------------------------------------------------

@pytest.mark.parametrize("physics", BACKENDS)
@pytest.mark.parametrize("model", ("none",) + MODELS)
def test_first_step_from_rest_is_the_papers_table(physics, model):
    tol = 1e-9 if physics == "kinematic" else 1e-6
    pose = Pusher(physics, with_momentum(model)).step(counts(a2=1, a3=1)).poses[0]  # the back face
    np.testing.assert_allclose(pose, START + [10.0, 0.0, 0.0], atol=tol)
    pose = Pusher(physics, with_momentum(model)).step(counts(a2=2)).poses[0]  # the upper back corner
    np.testing.assert_allclose(pose, [130.0, 240.0, 340.0], atol=tol)  # 10 px, 20 deg clockwise


def glides(physics: str, model: str, pushes: int, steps: int = 6) -> np.ndarray:
    """x [px] covered in each of `steps` steps of a1 + a4 (they cancel) after one step of
    `pushes` agents split over a2 and a3."""
    pusher = Pusher(physics, with_momentum(model))
    xs = [pusher.step(counts(a2=pushes // 2, a3=pushes // 2)).poses[0, 0]]
    for _ in range(steps):
        pose = pusher.step(counts(a1=1, a4=1)).poses[0]
        assert abs(pose[1] - 240.0) < 1e-6 and min(pose[2], 360 - pose[2]) < 1e-6  # straight on
        xs.append(pose[0])
    return np.diff(xs)


@pytest.mark.parametrize("physics", BACKENDS)
def test_cancelling_pushes_glide_on_by_the_substep_oracle(physics):
    u = push_speed("viscous")
    expected, speed = [], 2 * u
    speed = substep_glide(speed, "viscous")[1]  # left after the first step
    for _ in range(6):
        d, speed = substep_glide(speed, "viscous")
        expected.append(d)
    got = glides(physics, "viscous", 2)
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert got[0] == pytest.approx(5.0)  # f = 0.5 of the first step's 10 px [assumed default]
    assert (np.diff(got) < 0).all() and (got > 0).all()  # positive, decaying

    u = push_speed("coulomb")
    speed = substep_glide(2 * u, "coulomb")[1]
    d, speed = substep_glide(speed, "coulomb")
    got = glides(physics, "coulomb", 2)
    assert got[0] == pytest.approx(d, rel=1e-9) and d > 0
    # With f = 0.5 the box stops at the end of this step (to rounding), by friction.
    assert speed < 1e-9 and np.allclose(got[1:], 0.0, atol=1e-9)

    assert np.allclose(glides(physics, "none", 2), 0.0, atol=1e-12)  # at rest after every step


@pytest.mark.parametrize("physics", BACKENDS)
def test_glide_is_linear_in_the_pushes_under_viscous_and_not_under_coulomb(physics):
    viscous = [glides(physics, "viscous", n, steps=40).sum() for n in (2, 4)]
    assert viscous[1] == pytest.approx(2 * viscous[0], rel=1e-9)
    coulomb = [glides(physics, "coulomb", n, steps=6).sum() for n in (2, 4)]
    assert coulomb[1] > 2 * coulomb[0] + 1.0
    # Coulomb, by the oracle: 4 pushes from rest leave more speed, and glide (v^2 law) further.
    u = push_speed("coulomb")
    for n, got in zip((2, 4), coulomb):
        speed, total = substep_glide(n * u, "coulomb")[1], 0.0
        while speed > 0:
            d, speed = substep_glide(speed, "coulomb")
            total += d
        assert got == pytest.approx(total, rel=1e-9)


def test_the_speed_left_is_the_scenario_field():
    # viscous_speed_left 0.25: the first step still moves 10 px [paper], the next a quarter of it.
    scenario = with_momentum("viscous", momentum={"model": "viscous", "viscous_speed_left": 0.25})
    pusher = Pusher("kinematic", scenario)
    x1 = pusher.step(counts(a2=1, a3=1)).poses[0, 0]
    x2 = pusher.step(counts(a1=1, a4=1)).poses[0, 0]
    assert x1 - START[0] == pytest.approx(10.0) and x2 - x1 == pytest.approx(2.5)
    d, _ = substep_glide(substep_glide(2 * push_speed("viscous", scenario), "viscous", scenario)[1],
                         "viscous", scenario)
    assert x2 - x1 == pytest.approx(d, rel=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_backends_agree_in_free_space_over_random_sequences(model):
    # 4 random agents, 50 sequences of 20 steps (those of `boxpush compare --seed 0`); steps that
    # pass near the obstacle or a wall split their substeps in pymunk, so this also checks that a
    # split step next to an unsplit one keeps the friction exact.
    sequences = np.random.default_rng(0).integers(0, 6, size=(500, 50, 4))[:20]
    scenario = with_momentum(model, load_scenario("contact_continue"))
    compared = 0
    for e in range(sequences.shape[1]):
        actions = sequences[:, e]
        runs, touched = {}, False
        for physics in BACKENDS:
            pusher = Pusher(physics, scenario)
            steps = []
            for a in actions:
                steps.append(pusher.step(np.bincount(a, minlength=6)))
                if steps[-1].terminated[0]:  # reached the goal line
                    break
            runs[physics] = np.array([out.poses[0] for out in steps])
            touched |= any(out.contact[0] or out.terminated[0] for out in steps)
        if touched or (clearance(scenario, runs["kinematic"]) < 5.0).any():
            continue  # a sequence that touches or comes near the obstacle or a wall
        compared += 1
        kin, pym = runs["kinematic"], runs["pymunk"]
        assert np.hypot(*(kin[:, :2] - pym[:, :2]).T).max() <= 0.5
        assert np.abs((kin[:, 2] - pym[:, 2] + 180) % 360 - 180).max() <= 1.0
    assert compared >= 15


# --- safety -------------------------------------------------------------------------------------

TOUCHED = {"pymunk": [], "kinematic": []}  # per example: whether it reached a contact


@settings(max_examples=12, deadline=None, derandomize=True)
@given(model=st.sampled_from(MODELS), region=st.integers(0, 5),
       xy=st.tuples(st.floats(150, 450), st.floats(110, 370)), theta=st.floats(0, 360, exclude_max=True))
def test_no_tunnelling_when_12_agents_push_the_same_way_for_10_steps(model, region, xy, theta):
    pose = (xy[0], xy[1], theta)
    if clearance(PAPER, np.array([pose]))[0] <= 0:
        return
    scenario = with_momentum(model)
    dyn = PymunkDynamics(scenario, 1)
    dyn.reset(np.array([pose]))
    push = np.zeros((1, 6), dtype=np.int64)
    push[0, region] = 12
    touched = False
    for _ in range(10):
        trace = [[]]
        out = dyn.step(push, trace)  # continue mode: the box is pushed on after a contact
        sub = np.array(trace[0])
        sub[:, 2] = np.rad2deg(sub[:, 2])
        # Within the arena (the walls end past it; a box out there slides off their end).
        inside = sub[:, 0] <= scenario.arena.width
        assert penetration(scenario, sub[inside]).max(initial=0.0) <= 1.0, (model, region, pose)
        touched |= bool(out.obstacle_contact[0] | out.wall_contact[0])
        if reached_goal(scenario, out.poses)[0]:
            break  # success ends the episode in either contact mode
    TOUCHED["pymunk"].append(touched)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("pose, push", [
    ((120.0, 240.0, 0.0), counts(a2=6, a3=6)),  # straight at the obstacle from the start
    ((300.0, 360.0, 0.0), counts(a1=12)),  # down onto the obstacle
    ((150.0, 300.0, 0.0), counts(a5=6, a6=6)),  # back into the left wall
    ((450.0, 200.0, 0.0), counts(a1=12)),  # down onto the bottom wall
    ((450.0, 300.0, 0.0), counts(a4=12)),  # up into the top wall
])
def test_no_tunnelling_into_the_obstacle_and_each_wall_at_full_speed(model, pose, push):
    # 12 agents the same way for 10 steps, continue mode.
    scenario = with_momentum(model)
    dyn = PymunkDynamics(scenario, 1)
    dyn.reset(np.array([pose]))
    deepest, touched = 0.0, False
    for _ in range(10):
        trace = [[]]
        out = dyn.step(push[None], trace)
        sub = np.array(trace[0])
        sub[:, 2] = np.rad2deg(sub[:, 2])
        deepest = max(deepest, penetration(scenario, sub[sub[:, 0] <= scenario.arena.width]).max(initial=0.0))
        touched |= bool(out.obstacle_contact[0] | out.wall_contact[0])
        if reached_goal(scenario, out.poses)[0]:
            break
    assert touched and deepest <= 1.0


def dense_contact(scenario, start: np.ndarray, seg: np.ndarray, samples: int = 40) -> tuple[bool, bool]:
    """Contact along a polyline of substep motions `seg` (N, 3) from `start`, by sampling each
    substep `samples` times with the static test of tests/oracle.py."""
    s = np.linspace(0.0, 1.0, samples + 1)[None, :, None]
    ends = start + np.concatenate([np.zeros((1, 3)), np.cumsum(seg, axis=0)])
    poses = (ends[:-1, None, :] + s * seg[:, None, :]).reshape(-1, 3)
    obstacle, wall = oracle.gaps(scenario, poses)
    return bool((obstacle <= 0).any()), bool((wall <= 0).any())


def kernel_move(scenario, pose, velocity, push) -> tuple[np.ndarray, np.ndarray, bool, bool]:
    """sim.kernel.move_box of one box at `pose` carrying `velocity` (vx, vy [px/s], spin [deg/s])
    with the pushes `push` (6,): (pose reached, velocity left, obstacle, wall)."""
    geo, effects, regions, walls, _, circles, dots, points = unpack(World(scenario).data)
    state = np.zeros((1, N_STATE))
    state[0, [X, Y, THETA]] = pose
    state[0, [VX, VY, SPIN]] = velocity
    set_headings(state)  # the heading's cosine and sine, as a step that reached it leaves them
    row = state[0]
    x, y, theta, vx, vy, spin, obstacle, wall = move_box(geo, effects, regions, walls, circles, dots,
                                                         points, np.asarray(push, dtype=np.float64),
                                                         np.zeros((7, 4)), row)
    return np.array([x, y, theta]), np.array([vx, vy, spin]), bool(obstacle), bool(wall)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(model=st.sampled_from(MODELS), pushes=st.lists(st.integers(0, 5), min_size=1, max_size=12),
       carried=st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(-400, 400)),
       xy=st.tuples(st.floats(150, 450), st.floats(110, 370)), theta=st.floats(0, 360, exclude_max=True))
def test_kinematic_swept_contact_catches_every_touch_at_momentum_speeds(model, pushes, carried, xy, theta):
    pose = np.array([xy[0], xy[1], theta])
    if clearance(PAPER, pose[None])[0] <= 0:
        return
    scenario = with_momentum(model)
    f = ground_friction(scenario)
    push = np.bincount(pushes, minlength=6)
    reached, _, obstacle_hit, wall_hit = kernel_move(scenario, pose, carried, push)
    # The same step, substep by substep from the world velocity the step starts with.
    rad = math.radians(theta)
    local = (push[:, None] * push_effects(scenario)).sum(axis=0) * f.gain
    v = np.array(carried) + [math.cos(rad) * local[0] - math.sin(rad) * local[1],
                             math.sin(rad) * local[0] + math.cos(rad) * local[1], local[2]]
    seg = []
    speed, spin = math.hypot(v[0], v[1]), abs(v[2])
    unit = v[:2] / speed if speed > 0 else np.zeros(2)
    for _ in range(f.substeps):
        seg.append([*(unit * speed * f.dt), math.copysign(spin, v[2]) * f.dt])
        if model == "viscous":
            speed, spin = speed * f.keep, spin * f.keep
        else:
            speed, spin = max(speed - f.speed_loss, 0.0), max(spin - f.spin_loss, 0.0)
    seg = np.array(seg)
    np.testing.assert_allclose(reached[:2], pose[:2] + seg[:, :2].sum(axis=0), atol=1e-6)
    obstacle, wall = dense_contact(scenario, pose, seg)
    # Every touch the dense samples find is reported.
    assert (not obstacle or obstacle_hit) and (not wall or wall_hit)
    TOUCHED["kinematic"].append(obstacle or wall)


def test_the_momentum_property_searches_reached_contacts():
    if not TOUCHED["kinematic"] or not TOUCHED["pymunk"]:
        pytest.skip("run with the two property tests above")
    assert sum(TOUCHED["kinematic"]) >= 10 and sum(TOUCHED["pymunk"]) >= 3, TOUCHED


def test_a_non_finite_state_raises_a_clear_error():
    dyn = PymunkDynamics(with_momentum("viscous"), 2)
    dyn.velocities = np.array([[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]])
    with pytest.raises(FloatingPointError, match="env 1"):
        dyn.step(np.zeros((2, 6), dtype=np.int64))
    for model, velocity in (("viscous", (np.nan, 0.0, 0.0)), ("coulomb", (np.inf, 0.0, 0.0)),
                            ("coulomb", (0.0, np.nan, 0.0))):
        with pytest.raises(FloatingPointError, match="non-finite"):
            kernel_move(with_momentum(model), START, velocity, np.zeros(6))


# The velocity is checked before the swept contact: an infinite one is a FloatingPointError, not a
# bisection that runs out of stack.
def test_an_infinite_viscous_velocity_raises_the_non_finite_error():
    with pytest.raises(FloatingPointError, match="non-finite"):
        kernel_move(with_momentum("viscous"), START, (np.inf, 0.0, 0.0), np.zeros(6))


# --- settings and observation ------------------------------------------------------------------

def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="scenario momentum.model"):
        BatchedBoxPushing(1, 2, scenario={"momentum": {"model": "sticky"}})
    with pytest.raises(ValueError, match="scenario sensor.observe_velocity"):
        BatchedBoxPushing(1, 2, scenario={"sensor": {"observe_velocity": "yes"}})
    with pytest.raises(ValueError, match="scenario momentum.coulomb_speed_left"):
        with_momentum("coulomb", momentum={"coulomb_speed_left": 1.0})
    with pytest.raises(ValueError, match="scenario momentum.viscous_speed_left"):
        with_momentum("viscous", momentum={"viscous_speed_left": 0.0})


def test_observe_velocity_appends_the_scaled_box_velocity():
    hidden = BatchedBoxPushing(1, 2, scenario="momentum_viscous")
    seen = BatchedBoxPushing(1, 2, scenario="observe_velocity")  # momentum_viscous, velocity seen
    assert hidden.reset().shape == (1, 9) and seen.reset().shape == (1, 12)
    np.testing.assert_array_equal(seen.reset()[0, 9:], 0.0)  # at rest after reset
    a = hidden.step(np.array([[1, 2]]))  # a2 + a3
    b = seen.step(np.array([[1, 2]]))
    np.testing.assert_array_equal(a.obs, b.obs[:, :9])  # the paper's 9 numbers are unchanged
    # The box keeps f = 0.5 of two pushes' speed; the unit is four pushes' speed: tanh(0.25).
    np.testing.assert_allclose(b.obs[0, 9:], [math.tanh(0.25), 0.0, 0.0], atol=1e-6)
    # Box frame: turned 90 deg, the same push is along the box x axis, world +y.
    turned = BatchedBoxPushing(1, 2, scenario="observe_velocity")
    turned.reset(np.array([200.0, 240.0, 90.0]))
    np.testing.assert_allclose(turned.step(np.array([[1, 2]])).obs[0, 9:], [math.tanh(0.25), 0.0, 0.0],
                               atol=1e-6)
    coulomb_seen = with_momentum("coulomb", sensor={"observe_velocity": True})
    env = BoxPushingEnv(n_agents=2, scenario=coulomb_seen)
    obs, _ = env.reset()
    assert obs["agent_0"].shape == (12,) and env.observation_space("agent_0").shape == (12,)
    assert env.observation_space("agent_0").contains(obs["agent_0"])
    np.testing.assert_array_equal(env.box_velocity(), 0.0)


def test_train_config_records_the_momentum_in_its_scenario():
    config = pytest.importorskip("training.config", exc_type=ImportError,
                                 reason="training/ is not ported to sim.scenario yet")
    data = config.TrainConfig(scenario="observe_velocity").learning_dict()
    assert data["scenario"]["momentum"]["model"] == "viscous"
    assert data["scenario"]["sensor"]["observe_velocity"] is True
    restored = config.TrainConfig.from_dict(data)
    assert restored.scenario.momentum.model == "viscous" and restored.scenario.sensor.observe_velocity
    assert config.TrainConfig().learning_dict()["scenario"]["momentum"]["model"] == "none"


# --- a run's recorded scenario --------------------------------------------------------------------

def replayed_poses(regions: np.ndarray, scenario) -> np.ndarray:
    """Poses of the kinematic box in `scenario` when agents push from `regions` (T, n)."""
    # continue mode: the replay goes on through a contact the other model may meet earlier
    env = BatchedBoxPushing(1, regions.shape[1], scenario=scenario.overlay(
        {"contact": {"on_contact": "continue"}}), autoreset=False)
    env.reset()
    poses = [START]
    for r in regions:
        out = env.step(r[None] - 1)
        poses.append(out.poses[0])
        if out.terminated[0]:
            break
    return np.array(poses)


def test_render_and_evaluate_use_the_runs_scenario_unless_a_flag_overrides(tmp_path, monkeypatch):
    cli = pytest.importorskip("training.cli", exc_type=ImportError,
                              reason="training/ is not ported to sim.scenario yet")
    from render.recording import Recording
    from training.config import TrainConfig
    from training.studies.transfer import evaluate_cell
    from training.trainer import train_runs

    train_runs(TrainConfig(agents=3, episodes=4, scenario="momentum_coulomb"), [0], tmp_path, progress=False)
    run = tmp_path / "n3_s0"
    coulomb = load_scenario("momentum_coulomb")
    for flags, scenario in (([], coulomb), (["--scenario", "paper"], PAPER)):
        saved = tmp_path / f"episode_{scenario.name}.npz"
        assert cli.main(["render", str(run), "--trace", str(tmp_path / "t.png"), "--noise", "0.5",
                         "--save-recording", str(saved), *flags]) == 0
        rec = Recording.load(saved)
        assert rec.meta["scenario"] == scenario.name
        # The rendered episode is the recorded pushes replayed in that scenario, not the other.
        replay = replayed_poses(rec.regions, scenario)
        np.testing.assert_allclose(rec.poses[:len(replay)], replay, atol=1e-9)
        other = PAPER if scenario is coulomb else coulomb
        assert not np.allclose(rec.poses[:len(replay)], replayed_poses(rec.regions, other)[:len(replay)],
                               atol=1e-3)
    # evaluate: the env of every cell is built in the run's coulomb scenario, or in the override.
    import training.studies.transfer as transfer

    built = []

    class Recorded(BatchedBoxPushing):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self.scenario.momentum.model)

    monkeypatch.setattr(transfer, "BatchedBoxPushing", Recorded)
    evaluate_cell([run], 3, 0.1, "kinematic", 5)
    evaluate_cell([run], 3, 0.1, "kinematic", 5, scenario=PAPER)
    assert built == ["coulomb", "none"]


def test_a_run_that_sees_the_velocity_trains_and_is_evaluated_on_12_numbers(tmp_path):
    pytest.importorskip("training.trainer", exc_type=ImportError,
                        reason="training/ is not ported to sim.scenario yet")
    from agents.policy import load_networks
    from training.config import TrainConfig
    from training.studies.transfer import evaluate_cell
    from training.trainer import train_runs

    train_runs(TrainConfig(agents=3, episodes=3, scenario="observe_velocity"), [0], tmp_path, progress=False)
    run = tmp_path / "n3_s0"
    assert load_networks(run).shape.obs_size == 12
    # The transfer env is built from the run's config.json: 12 numbers, as the networks expect.
    cell = evaluate_cell([run], 4, 0.1, "kinematic", 5)
    assert cell.episodes == 5 and 0.0 <= cell.success <= 1.0
