"""Momentum (issue 11): "none" is today's model bit for bit; viscous and Coulomb ground friction
glide as their equations say, on both backends, without tunnelling, deterministically.

Oracles: SHA-256 digests recorded with commit 7e58f3b (the code before momentum existed), the
paper's calibration (10 px / 20 deg per two pushes from rest), and an explicit per-substep
integration written here (x += v dt, then friction on v), independent of the closed forms in
sim/dynamics.py.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.batched import BatchedBoxPushing
from sim.dynamics import KinematicDynamics, clearance, make_dynamics
from sim.env import BoxPushingEnv
from sim.geometry import obstacle_contact_at, reached_goal, static_contact, wall_contacts_at
from sim.layout import Layout
from sim.pymunk_dynamics import PymunkDynamics, penetration

BACKENDS = ("kinematic", "pymunk")
MODELS = ("viscous", "coulomb")
LAYOUT = Layout()
START = np.array(LAYOUT.start_pose)
REPO = Path(__file__).resolve().parents[1]


def counts(**pushes: int) -> np.ndarray:
    """(1, 6) agents per region, e.g. counts(a2=1, a3=1)."""
    c = np.zeros((1, 6), dtype=np.int64)
    for name, n in pushes.items():
        c[0, int(name[1]) - 1] = n
    return c


def substep_glide(speed: float, model: str, lay: Layout = LAYOUT, spin: bool = False) -> tuple[float, float]:
    """(distance, end speed) of one step integrated substep by substep, as pymunk does.

    Written from the model's definition (docs/momentum.md), not from sim.dynamics: viscous keeps
    f^(1/N) of the speed per substep, Coulomb loses a fixed (1 - f) * s2 / N, s2 the speed of two
    pushes from rest, whose first step must cover 2 * push (distance or rotation).
    """
    n, dt = lay.pymunk_substeps, lay.pymunk_dt
    push = lay.push_rotation if spin else lay.push_distance
    if model == "viscous":
        f = lay.viscous_speed_left
        keep = f ** (1 / n)
        # two pushes: s2 * dt * sum keep^i = 2 push
        s2 = 2 * push / (dt * sum(keep**i for i in range(n)))
    else:
        f = lay.coulomb_speed_left
        # two pushes: s2 * dt * sum (1 - (1 - f) i / n) = 2 push
        s2 = 2 * push / (dt * sum(1 - (1 - f) * i / n for i in range(n)))
    distance = 0.0
    for _ in range(n):
        distance += speed * dt
        speed = speed * keep if model == "viscous" else max(speed - (1 - f) * s2 / n, 0.0)
    return distance, speed


def push_speed(model: str, lay: Layout = LAYOUT) -> float:
    """[px/s] the speed one push gives a box at rest, from the calibration: a step of two pushes
    covers 2 * push_distance (bisection on the oracle, no closed form)."""
    lo, hi = 0.0, 1000.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if substep_glide(2 * mid, model, lay)[0] < 2 * lay.push_distance else (lo, mid)
    return lo


# --- "none" is today's model, bit for bit -------------------------------------------------------

# sha256 of (reset obs, then per step obs, reward, poses, contact, terminated, truncated) of 6
# agents acting at random (np.random.default_rng(11)), computed with commit 7e58f3b.
NONE_DIGESTS = {
    ("kinematic", "terminate", 16, 300): "b5188db8bd2e7a76709bea66b3a171d3cc4854e21b00c22bcaa56ec58fb25108",
    ("kinematic", "continue", 16, 300): "f434c0b953a800f24469652ea299c0f005271967fc7a012a4dcc255d725700a5",
    ("pymunk", "terminate", 4, 150): "88687e73d775ba0c97166b67aad2291544fc842aa77b195b3a7f9a03d3d6b16c",
    ("pymunk", "continue", 4, 150): "9673718986fc8157043a60e377617f43c16b3c01ea4bf8189362f860081ab31a",
}


def rollout_digest(physics: str, on_contact: str, n_envs: int, n_steps: int, **env_kw) -> str:
    rng = np.random.default_rng(11)
    env = BatchedBoxPushing(n_envs, 6, physics=physics, on_contact=on_contact, **env_kw)
    h = hashlib.sha256(env.reset().tobytes())
    for _ in range(n_steps):
        out = env.step(rng.integers(0, 6, size=(n_envs, 6)))
        for a in (out.obs, out.reward, out.poses, out.contact, out.terminated, out.truncated):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.mark.parametrize("key", sorted(NONE_DIGESTS))
def test_momentum_none_is_the_code_before_momentum_bit_for_bit(key):
    assert rollout_digest(*key) == NONE_DIGESTS[key]
    assert rollout_digest(*key, momentum="none") == NONE_DIGESTS[key]
    # The digest sees the physics: a momentum model changes it.
    assert rollout_digest(*key, momentum="viscous") != NONE_DIGESTS[key]


def test_momentum_none_training_metrics_are_unchanged(tmp_path):
    from training.config import TrainConfig
    from training.trainer import train_runs

    # `train.py --agents 3 --seeds 0 --episodes 30`, metrics.csv sha256 at commit 7e58f3b.
    train_runs(TrainConfig(agents=3, episodes=30), [0], tmp_path, progress=False)
    metrics = (tmp_path / "n3_s0" / "metrics.csv").read_bytes()
    assert hashlib.sha256(metrics).hexdigest() == (
        "124fcb9052bd4412a32f0164974188b48ae99d67bf91e9944f85d052aed63e5b")


@pytest.mark.slow
def test_committed_seed0_kinematic_run_reproduces(tmp_path):
    from training.config import TrainConfig
    from training.trainer import train_runs

    committed = REPO / "assets" / "pretrained" / "kinematic" / "n3_s0" / "networks.pt"
    train_runs(TrainConfig(agents=3, episodes=5000), [0], tmp_path, progress=False)
    ours = torch.load(tmp_path / "n3_s0" / "networks.pt", weights_only=True)["params"]
    assert torch.equal(ours, torch.load(committed, weights_only=True)["params"])


# --- calibration and glide ---------------------------------------------------------------------

@pytest.mark.parametrize("physics", BACKENDS)
@pytest.mark.parametrize("model", ("none",) + MODELS)
def test_first_step_from_rest_is_the_papers_table(physics, model):
    tol = 1e-9 if physics == "kinematic" else 1e-6
    dyn = make_dynamics(physics, LAYOUT, 1, model)
    pose = dyn.step(counts(a2=1, a3=1)).poses[0]  # two pushes on the back face
    np.testing.assert_allclose(pose, START + [10.0, 0.0, 0.0], atol=tol)
    dyn = make_dynamics(physics, LAYOUT, 1, model)
    pose = dyn.step(counts(a2=2)).poses[0]  # two pushes at the upper back corner
    np.testing.assert_allclose(pose, [130.0, 240.0, 340.0], atol=tol)  # 10 px, 20 deg clockwise


def glides(physics: str, model: str, pushes: int, steps: int = 6) -> np.ndarray:
    """x [px] covered in each of `steps` steps of a1 + a4 (they cancel) after one step of
    `pushes` agents split over a2 and a3."""
    dyn = make_dynamics(physics, LAYOUT, 1, model)
    xs = [dyn.step(counts(a2=pushes // 2, a3=pushes // 2)).poses[0, 0]]
    for _ in range(steps):
        pose = dyn.step(counts(a1=1, a4=1)).poses[0]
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


@pytest.mark.parametrize("model", MODELS)
def test_backends_agree_in_free_space_over_random_sequences(model):
    # 4 random agents, 50 sequences of 20 steps (those of `boxpush compare --seed 0`); steps that
    # pass near the obstacle or a wall split their substeps in pymunk, so this also checks that a
    # split step next to an unsplit one keeps the friction exact.
    sequences = np.random.default_rng(0).integers(0, 6, size=(500, 50, 4))[:20]
    compared = 0
    for e in range(sequences.shape[1]):
        actions = sequences[:, e]
        runs, touched = {}, False
        for physics in BACKENDS:
            dyn = make_dynamics(physics, LAYOUT, 1, model)
            steps = [dyn.step(np.bincount(a, minlength=6)[None]) for a in actions]
            runs[physics] = np.array([out.poses[0] for out in steps])
            touched |= any(out.obstacle_contact[0] | out.wall_contact[0] for out in steps)
        if touched or (clearance(LAYOUT, runs["kinematic"]) < 5.0).any():
            continue  # a sequence that touches or comes near the obstacle or a wall
        compared += 1
        kin, pym = runs["kinematic"], runs["pymunk"]
        assert np.hypot(*(kin[:, :2] - pym[:, :2]).T).max() <= 0.5
        assert np.abs((kin[:, 2] - pym[:, 2] + 180) % 360 - 180).max() <= 1.0
    assert compared >= 15


# --- safety -------------------------------------------------------------------------------------

TOUCHED = {"pymunk": [], "kinematic": []}  # per example: whether it reached a contact


@settings(max_examples=12, deadline=None)
@given(model=st.sampled_from(MODELS), region=st.integers(0, 5),
       xy=st.tuples(st.floats(150, 450), st.floats(110, 370)), theta=st.floats(0, 360, exclude_max=True))
def test_no_tunnelling_when_12_agents_push_the_same_way_for_10_steps(model, region, xy, theta):
    pose = (xy[0], xy[1], theta)
    if any(static_contact(LAYOUT, pose).values()):
        return
    dyn = PymunkDynamics(LAYOUT, 1, model)
    dyn.reset(np.array([pose]))
    push = np.zeros((1, 6), dtype=np.int64)
    push[0, region] = 12
    touched = False
    for _ in range(10):
        trace = [[]]
        out = dyn.step(push, trace)  # continue mode: the box is pushed on after a contact
        sub = np.array(trace[0])
        sub[:, 2] = np.rad2deg(sub[:, 2])
        # Within the arena (the walls end 162 px past it; a box out there slides off their end).
        inside = sub[:, 0] <= LAYOUT.arena_width
        assert penetration(LAYOUT, sub[inside]).max(initial=0.0) <= 1.0, (model, region, pose)
        touched |= bool(out.obstacle_contact[0] | out.wall_contact[0])
        if reached_goal(LAYOUT, out.poses)[0]:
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
    dyn = PymunkDynamics(LAYOUT, 1, model)
    dyn.reset(np.array([pose]))
    deepest, touched = 0.0, False
    for _ in range(10):
        trace = [[]]
        out = dyn.step(push, trace)
        sub = np.array(trace[0])
        sub[:, 2] = np.rad2deg(sub[:, 2])
        deepest = max(deepest, penetration(LAYOUT, sub[sub[:, 0] <= LAYOUT.arena_width]).max(initial=0.0))
        touched |= bool(out.obstacle_contact[0] | out.wall_contact[0])
        if reached_goal(LAYOUT, out.poses)[0]:
            break
    assert touched and deepest <= 1.0


def dense_contact(lay: Layout, start: np.ndarray, seg: np.ndarray, samples: int = 40) -> tuple[bool, bool]:
    """Contact along a polyline of substep motions `seg` (N, 3) from `start`, by sampling each
    substep `samples` times with the static tests of sim.geometry."""
    s = np.linspace(0.0, 1.0, samples + 1)[None, :, None]
    ends = start + np.concatenate([np.zeros((1, 3)), np.cumsum(seg, axis=0)])
    poses = (ends[:-1, None, :] + s * seg[:, None, :]).reshape(-1, 3)
    return bool(obstacle_contact_at(lay, poses).any()), bool(wall_contacts_at(lay, poses).any())


@settings(max_examples=60, deadline=None)
@given(model=st.sampled_from(MODELS), pushes=st.lists(st.integers(0, 5), min_size=1, max_size=12),
       carried=st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(-400, 400)),
       xy=st.tuples(st.floats(150, 450), st.floats(110, 370)), theta=st.floats(0, 360, exclude_max=True))
def test_kinematic_swept_contact_catches_every_touch_at_momentum_speeds(model, pushes, carried, xy, theta):
    pose = np.array([xy[0], xy[1], theta])
    if any(static_contact(LAYOUT, tuple(pose)).values()):
        return
    dyn = KinematicDynamics(LAYOUT, 1, model)
    dyn.reset(pose[None])
    dyn.velocities = np.array([carried], dtype=np.float64)
    f = dyn.friction
    push = np.bincount(pushes, minlength=6)[None]
    out = dyn.step(push)
    # The same step, substep by substep from the world velocity the step starts with.
    rad = math.radians(theta)
    local = (push[0][:, None] * dyn.effects).sum(axis=0) * f.gain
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
    np.testing.assert_allclose(out.poses[0, :2], pose[:2] + seg[:, :2].sum(axis=0), atol=1e-6)
    obstacle, wall = dense_contact(LAYOUT, pose, seg)
    # Every touch the dense samples find is reported.
    assert (not obstacle or out.obstacle_contact[0]) and (not wall or out.wall_contact[0])
    TOUCHED["kinematic"].append(obstacle or wall)


def test_the_momentum_property_searches_reached_contacts():
    if not TOUCHED["kinematic"] or not TOUCHED["pymunk"]:
        pytest.skip("run with the two property tests above")
    assert sum(TOUCHED["kinematic"]) >= 10 and sum(TOUCHED["pymunk"]) >= 3, TOUCHED


@pytest.mark.parametrize("physics", BACKENDS)
def test_a_non_finite_state_raises_a_clear_error(physics):
    dyn = make_dynamics(physics, LAYOUT, 2, "viscous")
    dyn.velocities = np.array([[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]])
    with pytest.raises(FloatingPointError, match="env 1"):
        dyn.step(np.zeros((2, 6), dtype=np.int64))


@pytest.mark.parametrize("physics", BACKENDS)
@pytest.mark.parametrize("model", MODELS)
def test_200_steps_are_bit_for_bit_deterministic(physics, model):
    digests = {rollout_digest(physics, "continue", 2, 200, momentum=model) for _ in range(2)}
    assert len(digests) == 1


# --- settings and observation ------------------------------------------------------------------

def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="momentum"):
        BatchedBoxPushing(1, 2, momentum="sticky")
    with pytest.raises(ValueError, match="observe_velocity"):
        BatchedBoxPushing(1, 2, observe_velocity="yes")
    with pytest.raises(ValueError, match="layout.coulomb_speed_left"):
        Layout(coulomb_speed_left=1.0)
    with pytest.raises(ValueError, match="layout.viscous_speed_left"):
        Layout(viscous_speed_left=0.0)


def test_observe_velocity_appends_the_scaled_box_velocity():
    hidden = BatchedBoxPushing(1, 2, momentum="viscous")
    seen = BatchedBoxPushing(1, 2, momentum="viscous", observe_velocity=True)
    assert hidden.reset().shape == (1, 9) and seen.reset().shape == (1, 12)
    np.testing.assert_array_equal(seen.reset()[0, 9:], 0.0)  # at rest after reset
    a = hidden.step(np.array([[1, 2]]))  # a2 + a3
    b = seen.step(np.array([[1, 2]]))
    np.testing.assert_array_equal(a.obs, b.obs[:, :9])  # the paper's 9 numbers are unchanged
    # The box keeps f = 0.5 of two pushes' speed; the unit is four pushes' speed: tanh(0.25).
    np.testing.assert_allclose(b.obs[0, 9:], [math.tanh(0.25), 0.0, 0.0], atol=1e-6)
    env = BoxPushingEnv(n_agents=2, momentum="coulomb", observe_velocity=True)
    obs, _ = env.reset()
    assert obs["agent_0"].shape == (12,) and env.observation_space("agent_0").shape == (12,)
    assert env.observation_space("agent_0").contains(obs["agent_0"])
    np.testing.assert_array_equal(env.box_velocity(), 0.0)


def test_train_config_records_momentum_only_when_set():
    from training.config import TrainConfig

    assert "momentum" not in TrainConfig().learning_dict()  # committed runs' config.json match
    data = TrainConfig(momentum="coulomb", observe_velocity=True).learning_dict()
    assert data["momentum"] == "coulomb" and data["observe_velocity"] is True
    assert TrainConfig.from_dict(data).momentum == "coulomb"
    with pytest.raises(ValueError, match="momentum"):
        TrainConfig(momentum="sticky")


# --- a run's recorded settings ------------------------------------------------------------------

def replayed_poses(regions: np.ndarray, momentum: str) -> np.ndarray:
    """Poses of the kinematic box under `momentum` when agents push from `regions` (T, n)."""
    # continue mode: the replay goes on through a contact the other model may meet earlier
    env = BatchedBoxPushing(1, regions.shape[1], momentum=momentum, on_contact="continue",
                            autoreset=False)
    env.reset()
    return np.array([START] + [env.step(r[None] - 1).poses[0] for r in regions])


def test_render_and_evaluate_use_the_runs_recorded_momentum_unless_a_flag_overrides(tmp_path, monkeypatch):
    from render.recording import Recording
    from training.cli import main as boxpush
    from training.config import TrainConfig
    from training.trainer import train_runs
    from training.transfer import evaluate_cell

    train_runs(TrainConfig(agents=3, episodes=4, momentum="coulomb"), [0], tmp_path, progress=False)
    run = tmp_path / "n3_s0"
    for flags, model in (([], "coulomb"), (["--momentum", "none"], "none")):
        saved = tmp_path / f"episode_{model}.npz"
        assert boxpush(["render", str(run), "--trace", str(tmp_path / "t.png"), "--noise", "0.5",
                        "--save-recording", str(saved), *flags]) == 0
        rec = Recording.load(saved)
        assert rec.meta["momentum"] == model
        # The rendered episode is the recorded pushes replayed under that model, not the other.
        np.testing.assert_allclose(rec.poses, replayed_poses(rec.regions, model), atol=1e-9)
        other = "none" if model == "coulomb" else "coulomb"
        assert not np.allclose(rec.poses, replayed_poses(rec.regions, other), atol=1e-3)
    # evaluate: the env of every cell is built with the recorded coulomb, or with the override.
    import training.transfer as transfer

    built = []

    class Recorded(BatchedBoxPushing):
        def __init__(self, *args, **kwargs):
            built.append(kwargs["momentum"])
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(transfer, "BatchedBoxPushing", Recorded)
    evaluate_cell([run], 3, 0.1, "kinematic", 5)
    evaluate_cell([run], 3, 0.1, "kinematic", 5, env_overrides={"momentum": "none"})
    assert built == ["coulomb", "none"]


def test_a_run_that_sees_the_velocity_trains_and_is_evaluated_on_12_numbers(tmp_path):
    from agents.policy import load_networks
    from training.config import TrainConfig
    from training.trainer import train_runs
    from training.transfer import evaluate_cell

    config = TrainConfig(agents=3, episodes=3, momentum="viscous", observe_velocity=True)
    train_runs(config, [0], tmp_path, progress=False)
    run = tmp_path / "n3_s0"
    assert load_networks(run).shape.obs_size == 12
    # The transfer env is built from the run's config.json: 12 numbers, as the networks expect.
    cell = evaluate_cell([run], 4, 0.1, "kinematic", 5)
    assert cell.episodes == 5 and 0.0 <= cell.success <= 1.0
