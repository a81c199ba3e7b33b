"""The rigid-body backend: the box as a pymunk body among a static obstacle and walls.

Each env owns one `pymunk.Space`, built afresh on every reset and stepped
single-threaded (by pymunk's C step, cpSpaceStep): the box is a dynamic
60 x 150 px polygon, the obstacle a static circle, the walls static
segments (and a wall of dots static discs). A step gives the resting box the
impulses of the agents' pushes, each at its region's contact point in its
push direction (sim.regions), then integrates `pymunk_substeps` substeps of
`pymunk_dt` [s] (more where it may reach the obstacle or a wall: below).
The paragraphs below describe momentum "none", the default; with momentum
"viscous" or "coulomb" the box keeps its velocity between steps and ground
friction slows it (`_GroundFriction`, `PymunkDynamics._momentum_rows`,
sim.kernel and docs/momentum.md).
Viscous ground friction (the space's damping) slows the box to
`pymunk_rest_fraction` of its push velocity by the end of the step, and
static friction then holds it at rest (the velocity left is removed), so
every step starts and ends at rest. Contacts are real: the box stops at, or
slides along, the obstacle and the walls. Collision handlers on the
box-obstacle and box-wall pairs report every step in which they touch.

Calibration (analytic, `calibrate`). Pymunk integrates a substep as
x += v dt, then v *= damping^dt, so a box given velocity v0 at rest travels
v0 * dt * (1 - k^N) / (1 - k) in N substeps, k = damping^dt. Viscous
friction is linear in the velocity, so pushes superpose exactly: the impulse
of one push is chosen to move the box `push_distance` [paper: 5 px], and the
box's moment of inertia to turn it `push_rotation` per push with a moment
arm of half its length [paper: 10 deg at 75 px]. That moment,
m * 75 * 5 / (10 deg in rad) = 2149 m px^2, is 1.2 % below that of a uniform
60 x 150 slab, m (60^2 + 150^2) / 12 = 2175 m px^2. In free space a step
then reproduces the kinematic table to rounding; tests/test_dynamics.py
checks it within 0.5 px and 1 deg.

No tunnelling (graded substeps). Pymunk has no continuous collision
detection and integrates positions before it looks for contacts, so in the
substep where a box point reaches the obstacle or a wall it goes in by as
far as it moves in that substep, and the solver then pushes it out at the
collision bias's rate over many substeps. With 60 uniform substeps a corner
of a box turned by 12 agents moves about 6 px in the first one, and the
overlap reached 6.8 px within a step (0.43 px at its end). A step therefore
checks, per env, whether its free path can reach anything: no box point
moves faster than s = |v| + |spin| * 80.8 px (half the diagonal) and
speeds only decay, so no point travels further than s * travel; if the
box's clearance (`clearance`) is more than that plus `pymunk_max_move`, the
step keeps the scenario's uniform substeps and its bits. Otherwise it runs a
graded schedule (`graded_schedule`): n substeps of the same total duration,
the i-th r^(-i/n) times as long as the first, r = pymunk_rest_fraction, so
that each covers about the same distance while the velocity decays; n is the
first found (>= pymunk_substeps) for which no point moves more than
`pymunk_max_move` [0.5 px] in a substep. The travel of the schedule is
summed as pymunk integrates and the push velocities scaled to match, so a
graded step in free space still moves the box as the table (the damping
per second, hence the rest fraction, is the same). From 3,000 random starts
near the obstacle and the walls x 4 steps of 1-12 agents the overlap is at
most 0.46 px at any substep (0.26 px at the end of a step), and from 3,000
beside the floor's open end, where the floor ends inside the box's extent,
0.55 px (0.27 px; the excess over 0.5 px arises while in contact;
`bench/overlap.py`). The benchmark (4 random agents) grades
about 14 % of its steps and runs about 10 % more substeps. Rejected: uniform
fine substeps for the step (1.6 times the substeps of the graded ones,
30 % off the benchmark); more uniform substeps everywhere (a corner moving
6 px in a 1/60 s substep needs about 12 times as many to stay under
0.5 px); `space.iterations`, `collision_slop` and `collision_bias` (they
act after the contact is found, not before). The 1.31 px "overlap" that
CI's long search once found beside the floor's end (box at (537, 40,
93 deg)) was how `clearance` measured it, not tunnelling: it took a wall
that ends inside the box as deep as the box reaches past the wall's line
(at (552.8, 34.6, 84.55 deg) 2.37 px, where the floor's end is 0.02 px
in); it now takes the separating-axis depth, and the same 3,000 starts
beside the floor's end by the old measure reach 8.4 px.

Gliding (the same bits, 4.5 times the throughput). A box whose free path
reaches nothing meets no contact, so pymunk does nothing to it but, per
substep, x += v dt and then v *= damping^dt (cpSpaceStep integrates the
positions, finds no pair, integrates the velocities; no force, gravity or
bias acts). `PymunkDynamics._glide` does exactly that for all such boxes
at once in numpy, with the damping factor pymunk computes, and the scene's
body is brought up to date only when its scene next steps it; the result
equals the scene's bit for bit (tests/test_pymunk.py, 150 random steps
with contacts and resets). One condition: a space glided over is not
stepped, so an arbiter cached from an ended contact (kept
`collision_persistence` substeps to warm-start the same contact) would
outlive its time there; a box glides only once its scene has run a whole
step that began and stayed out of contact (`_Scene.settled`). Coulomb
friction is a solved joint, so those boxes never glide. Measured
(bench/env.py, 4 random agents, B = 100): 18.0 k -> 80 k box-steps/s,
together with the C step. Not done: reusing a space across resets. Most
resets follow a contact, whose cached arbiter a reused space would keep,
and rebuilding costs about 5 % of the benchmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pymunk

from sim.kernel import clearance, friction_constants
from sim.regions import N_ACTIONS, contact_points, push_directions, summed_effects
from sim.scenario import Scenario

BOX_MASS = 1.0  # [mass unit]; only impulse / mass matters in free space
# Collision types of the shapes, for the contact handlers.
BOX, OBSTACLE, WALL = 1, 2, 3
# Fewest free boxes that _glide integrates together: one numpy pass costs about 70 us whatever
# their number, a scene's free step 62 us (measured, this machine).
GLIDE_MIN_BOXES = 2
# [px] walls are thick: a segment of this radius whose surface lies on the
# arena edge, so a corner cannot cross a zero-width line within a substep.
WALL_RADIUS = 50.0


class DynamicsStep(NamedTuple):
    poses: np.ndarray  # (B, 3) x [px], y [px], theta [deg] in [0, 360)
    obstacle_contact: np.ndarray  # (B,) bool, touched the obstacle during the step
    wall_contact: np.ndarray  # (B,) bool, touched a wall during the step


@dataclass(frozen=True)
class GroundFriction:
    """A momentum model's calibrated constants (sim.kernel.friction_constants), as pymunk uses them."""

    model: str  # "viscous" or "coulomb"
    dt: float  # [s] one substep
    substeps: int  # N substeps in a step
    gain: float  # [1/s] a push of effect (dx [px], dtheta [deg]) gives velocity gain * effect
    keep: float  # viscous: fraction of velocity kept per substep (1 under coulomb)
    speed_loss: float  # coulomb: [px/s] speed friction removes per substep (0 under viscous)
    spin_loss: float  # coulomb: [deg/s] spin the friction torque removes per substep

    @property
    def duration(self) -> float:
        """[s] one step."""
        return self.dt * self.substeps

    @property
    def viscous_travel(self) -> float:
        """[s] viscous: distance [px] a step covers per unit of start velocity [px/s]."""
        return self.dt * (1.0 - self.keep**self.substeps) / (1.0 - self.keep)

    def glide(self, speed: np.ndarray, loss: float) -> tuple[np.ndarray, np.ndarray]:
        """Coulomb: (distance, end speed) of one step from speeds `speed` >= 0 losing `loss` per
        substep, the closed form of dt * sum_i max(s0 - i q, 0) (sim.kernel.coulomb_glide)."""
        n = self.substeps
        if loss == 0.0:
            return speed * self.duration, speed
        moving = np.minimum(np.ceil(speed / loss), n)
        distance = self.dt * (moving * speed - loss * moving * (moving - 1.0) / 2.0)
        return distance, np.maximum(speed - n * loss, 0.0)


def ground_friction(scenario: Scenario) -> GroundFriction | None:
    """The scenario's ground friction; None under momentum "none"."""
    if scenario.momentum.model == "none":
        return None
    gain, keep, speed_loss, spin_loss, _ = friction_constants(scenario)
    return GroundFriction(scenario.momentum.model, scenario.pymunk.dt, scenario.pymunk.substeps,
                          gain, keep, speed_loss, spin_loss)


def check_finite(poses: np.ndarray, velocities: np.ndarray, before: np.ndarray,
                 push_counts: np.ndarray) -> None:
    """A FloatingPointError naming the first env whose pose or velocity is not finite."""
    bad = ~(np.isfinite(poses).all(axis=1) & np.isfinite(velocities).all(axis=1))
    if bad.any():
        env = int(np.flatnonzero(bad)[0])
        raise FloatingPointError(
            f"momentum: the box of env {env} reached a non-finite pose {poses[env].tolist()} or "
            f"velocity {velocities[env].tolist()} from pose {before[env].tolist()} with "
            f"push_counts {push_counts[env].tolist()}")


@dataclass(frozen=True)
class PushCalibration:
    """The pymunk constants that make one push move and turn the box as the paper's table."""

    impulse: float  # [mass px / s] linear impulse of one push
    moment: float  # [mass px^2] moment of inertia of the box (inf: it never turns)
    damping: float  # pymunk Space.damping: fraction of velocity kept per second
    travel: float  # [s] distance [px] the box covers in one step per unit velocity [px/s]


def calibrate(scenario: Scenario) -> PushCalibration:
    """The impulse, moment and damping of `scenario`, derived in closed form (module docstring)."""
    dt, n = scenario.pymunk.dt, scenario.pymunk.substeps
    damping = scenario.pymunk.rest_fraction ** (1.0 / (n * dt))
    keep = damping**dt  # per substep, as pymunk computes it
    travel = dt * (1.0 - keep**n) / (1.0 - keep)
    impulse = BOX_MASS * scenario.pushes.distance / travel
    rotation = math.radians(scenario.pushes.rotation)
    moment = (BOX_MASS * scenario.box.half_length * scenario.pushes.distance / rotation
              if rotation > 0 else math.inf)
    if not (math.isfinite(impulse) and impulse * scenario.box.half_length / moment < math.inf):
        raise ValueError(f"scenario pushes.distance: the pymunk impulse of a push, {impulse!r}, "
                         f"overflows; expected a distance far below {scenario.pushes.distance!r}")
    return PushCalibration(impulse, moment, damping, travel)


@dataclass(frozen=True)
class SubstepSchedule:
    """A step cut into substeps that grow as the push velocity decays, calibrated as the scenario's."""

    dts: tuple[float, ...]  # [s] substep lengths; they sum to the step's duration
    scale: float  # factor on the push velocities that keeps the free-space step calibrated
    move: float  # [s] largest distance [px] one substep covers per unit of push speed [px/s]


def graded_schedule(scenario: Scenario, calibration: PushCalibration, substeps: int) -> SubstepSchedule:
    """`substeps` substeps, the i-th r^(-i / n) times as long as the first (module docstring).

    The velocity decays by r = pymunk_rest_fraction over the step, so each
    substep covers about the same distance. The travel is summed as pymunk
    integrates (x += v dt, then v *= damping^dt) and the velocity scaled so
    that a push still moves the box push_distance in free space.
    """
    duration = scenario.pymunk.dt * scenario.pymunk.substeps
    weights = [scenario.pymunk.rest_fraction ** (-i / substeps) for i in range(substeps)]
    total = sum(weights)
    dts = tuple(duration * w / total for w in weights)
    travel, velocity, move = 0.0, 1.0, 0.0
    for dt in dts:
        travel += velocity * dt
        move = max(move, velocity * dt)
        velocity *= calibration.damping**dt
    scale = calibration.travel / travel
    return SubstepSchedule(dts, scale, move * scale)


def penetration(scenario: Scenario, poses: np.ndarray) -> np.ndarray:
    """(..., 3) poses -> (...,) deepest overlap [px] of the box with the obstacle or a wall; 0 if none."""
    return np.maximum(-clearance(scenario, poses), 0.0)


class _Scene:
    """One env's space, box body and contact bookkeeping."""

    def __init__(self, scenario: Scenario, calibration: PushCalibration, pose: np.ndarray,
                 friction: GroundFriction | None = None) -> None:
        space = pymunk.Space(threaded=False)
        space.damping = calibration.damping
        body = pymunk.Body(BOX_MASS, calibration.moment)
        body.position = (float(pose[0]), float(pose[1]))
        body.angle = math.radians(float(pose[2]))
        box = pymunk.Poly.create_box(body, (scenario.box.width, scenario.box.length))
        box.collision_type = BOX
        box.friction = scenario.pymunk.friction
        space.add(body, box)
        # momentum "none" brings the box to rest after every step; the others carry it on.
        self.ground = None if friction is None else _GroundFriction(space, body, friction)
        shapes = []
        for spot in scenario.obstacles:
            obstacle = pymunk.Circle(space.static_body, spot.radius, (spot.x, spot.y))
            obstacle.collision_type = OBSTACLE
            shapes.append(obstacle)
        # Each wall a thick segment whose surface lies on the wall's line, on the side away from
        # the start pose, and ends where the scenario's segment ends (its round caps bulge only
        # on the far side), so that what the kernel's clearance calls free (a glide) is free here.
        r = WALL_RADIUS
        sx, sy = scenario.start.x, scenario.start.y
        for x0, y0, x1, y1 in scenario.arena.walls:
            length = math.hypot(x1 - x0, y1 - y0)
            nx, ny = -(y1 - y0) / length, (x1 - x0) / length
            if (sx - x0) * nx + (sy - y0) * ny > 0:  # the normal points at the start: turn it
                nx, ny = -nx, -ny
            a, b = (x0 + nx * r, y0 + ny * r), (x1 + nx * r, y1 + ny * r)
            segment = pymunk.Segment(space.static_body, a, b, r)
            segment.collision_type = WALL
            shapes.append(segment)
        for dot_x, dot_y in scenario.arena.dots:  # a wall of dots: each a static disc
            dot = pymunk.Circle(space.static_body, scenario.arena.dot_radius, (dot_x, dot_y))
            dot.collision_type = WALL
            shapes.append(dot)
        for shape in shapes:
            shape.friction = 1.0  # the pair's friction is the product: pymunk_friction
        space.add(*shapes)
        # touching: pairs in contact now; touched: contact seen during this step.
        self.touching = {OBSTACLE: 0, WALL: 0}
        self.touched = {OBSTACLE: False, WALL: False}
        # settled: the space caches no arbiter (contact) that a later step could warm-start
        # from, so a free step may be integrated outside it (PymunkDynamics._glide).
        self.settled, self.began = True, False
        for other in (OBSTACLE, WALL):
            space.on_collision(BOX, other, begin=self._begin, separate=self._separate, data=other)
        self.space, self.body = space, body

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, other: int) -> None:
        self.touching[other] += 1
        self.touched[other] = True
        self.began = True

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, other: int) -> None:
        self.touching[other] -= 1

    def advance(self, velocity: tuple[float, float], spin: float, dts: tuple[float, ...],
                trace: list | None = None, split: int = 1) -> tuple[float, ...]:
        """Give the box `velocity` [px/s] and `spin` [rad/s], integrate one step of substeps
        `dts` [s], then bring it to rest (momentum "none") or leave it moving.

        With momentum, each model substep may be `split` into that many equal
        pymunk substeps (`dts` then holds N * split of them); the ground
        friction acts only in the last of each, so that in free space the box
        moves exactly as with N substeps, only its contacts are found finer.

        Returns x, y [px], angle [rad], whether the velocity stayed finite,
        whether the box touched the obstacle and a wall, and the velocity it
        keeps, vx, vy [px/s], spin [rad/s]. With `trace`, appends (x, y,
        angle [rad]) after every substep (diagnostics).
        """
        body = self.body
        for other, n in self.touching.items():
            self.touched[other] = n > 0
        # A step that starts out of contact and makes none leaves no arbiter in the
        # cache once it has run more substeps than an ended contact's arbiter persists.
        clear, self.began = not any(self.touched.values()), False
        body.velocity = velocity
        body.angular_velocity = spin
        if self.ground is not None and self.ground.joints:
            self.ground.renew()
        # The C step itself: pymunk's Space.step adds about 2 us of bookkeeping per call
        # (deferred adds and removals, post-step callbacks) that these scenes never use.
        handle, cp_step = self.space._space, pymunk._chipmunk.lib.cpSpaceStep
        if split > 1:
            ground = self.ground
            for k, dt in enumerate(dts):
                ground.act(split if k % split == split - 1 else 0)
                cp_step(handle, dt)
                if trace is not None:
                    trace.append((*body.position, body.angle))
            ground.act(1)
        elif trace is None:
            for dt in dts:
                cp_step(handle, dt)
        else:
            for dt in dts:
                cp_step(handle, dt)
                trace.append((*body.position, body.angle))
        self.settled = clear and not self.began and len(dts) > self.space.collision_persistence + 1
        vx, vy = body.velocity
        finite = math.isfinite(vx + vy + body.angular_velocity)
        if self.ground is None:
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
        x, y = body.position
        (vx, vy), w = body.velocity, body.angular_velocity
        return x, y, body.angle, finite, self.touched[OBSTACLE], self.touched[WALL], vx, vy, w


class _GroundFriction:
    """The ground friction of a momentum model on one scene's box (sim.kernel.friction_constants).

    Viscous friction is the space's damping, fraction `keep` of the velocity
    per substep of `dt`, so per second keep^(1 / dt). Coulomb friction is
    pymunk's top-down friction of `tank.py`: a pivot joint and a gear joint to
    the static body with no error correction (max_bias 0) whose impulse per
    substep is capped at max_force * dt, so they remove a fixed speed
    (speed_loss) and spin (spin_loss) per substep of `dt` until the box stops,
    along the direction it moves.

    The joints are built afresh at the start of every step (`renew`): pymunk
    warm-starts a joint with its last impulse scaled by the ratio of the new
    substep to the last one but clamps the unscaled sum, so after a change of
    substep length (a split step next to an unsplit one) the friction of the
    first substep would be off by that impulse times (1 - ratio).
    """

    def __init__(self, space: pymunk.Space, body: pymunk.Body, friction: GroundFriction) -> None:
        self.space, self.body, self.friction = space, body, friction
        self.joints: list[tuple[pymunk.Constraint, float]] = []  # (joint, max_force at split 1)
        self.renew()

    def renew(self) -> None:
        """New joints (no cached impulse), friction on at split 1."""
        friction, body, space = self.friction, self.body, self.space
        if self.joints:
            space.remove(*(joint for joint, _ in self.joints))
            self.joints = []
        if friction.model == "coulomb":
            pivot = pymunk.PivotJoint(space.static_body, body, (0.0, 0.0), (0.0, 0.0))
            self.joints.append((pivot, body.mass * friction.speed_loss / friction.dt))
            if math.isfinite(body.moment):  # an infinite moment never turns (push_rotation 0)
                gear = pymunk.GearJoint(space.static_body, body, 0.0, 1.0)
                self.joints.append((gear, body.moment * math.radians(friction.spin_loss) / friction.dt))
            for joint, _ in self.joints:
                joint.max_bias = 0.0
            space.add(*(joint for joint, _ in self.joints))
        self.act(1)

    def act(self, split: int) -> None:
        """Friction of one model substep within the next pymunk substep of dt / split; none at 0."""
        if self.friction.model == "viscous":
            # pymunk keeps damping^(substep) of the velocity: keep over dt / split.
            self.space.damping = self.friction.keep ** (split / self.friction.dt) if split else 1.0
        else:
            self.space.damping = 1.0
            for joint, force in self.joints:
                joint.max_force = force * split  # impulse cap force * split * dt / split


class PymunkDynamics:
    """B boxes, one pymunk space each, : reset, keep and step(push_counts) -> DynamicsStep."""

    def __init__(self, scenario: Scenario, n_envs: int) -> None:
        if scenario.agents.size > 0:
            raise ValueError("scenario agents.size: agent bodies exist on the kinematic backend only "
                             "(sim.kernel); use physics 'kinematic' or agents.size 0")
        self.scenario = scenario
        self.calibration = calibrate(scenario)
        c = self.calibration
        self.friction = ground_friction(scenario)
        # A push's impulse: calibrated for a step from rest to rest, or with momentum to
        # give the velocity gain * push_distance (sim.kernel); the moment is the same.
        impulse = c.impulse if self.friction is None else (
            BOX_MASS * self.friction.gain * scenario.pushes.distance)
        points, dirs = contact_points(scenario), push_directions()
        # Per push, box frame: linear impulse / mass [px/s] and angular impulse / moment [rad/s].
        self._push_velocity = dirs * (impulse / BOX_MASS)
        torque_arm = points[:, 0] * dirs[:, 1] - points[:, 1] * dirs[:, 0]  # z of r x d [px]
        self._push_spin = torque_arm * impulse / c.moment
        self.velocities = np.zeros((n_envs, 3))  # vx, vy [px/s], spin [deg/s] carried on
        self._split: dict[int, tuple[float, ...]] = {}  # momentum: split substeps, by split
        # [px] farthest box point from the centre: no point moves faster than
        # |v| + |spin| * reach, and speeds only decay in free space.
        self._reach = math.hypot(scenario.box.half_width, scenario.box.half_length)
        # Per wall: its start, unit direction, length and the unit normal pointing away from the
        # start pose (the side its thick shape lies on), for `_near`.
        walls = np.array(scenario.arena.walls, dtype=np.float64).reshape(-1, 4)
        along = walls[:, 2:] - walls[:, :2]
        self._wall_length = np.hypot(along[:, 0], along[:, 1])
        self._wall_dir = along / self._wall_length[:, None]
        normal = np.column_stack([-self._wall_dir[:, 1], self._wall_dir[:, 0]])
        start = np.array([scenario.start.x, scenario.start.y])
        normal[((start - walls[:, :2]) * normal).sum(axis=1) > 0] *= -1.0
        self._wall_start, self._wall_normal = walls[:, :2], normal
        self._uniform = (scenario.pymunk.dt,) * scenario.pymunk.substeps
        self._graded: dict[int, SubstepSchedule] = {}  # by substep count, built on first use
        # The velocity kept per uniform substep in free space, as pymunk computes it from the
        # space's damping (cpfpow(damping, dt)); Coulomb friction is a solved joint: no glide.
        dt = scenario.pymunk.dt
        self._glide_keep = (c.damping**dt if self.friction is None else
                            (self.friction.keep ** (1 / self.friction.dt))**dt
                            if self.friction.model == "viscous" else None)
        self.poses = np.tile(np.asarray(scenario.start_pose, dtype=np.float64), (n_envs, 1))
        self._scenes = [_Scene(scenario, c, pose, self.friction) for pose in self.poses]
        self._angles = np.deg2rad(self.poses[:, 2])  # [rad] body angles, unwrapped
        # A glided box's body lags its pose until the scene next steps (_advance syncs it).
        self._stale = np.zeros(n_envs, dtype=bool)

    def reset(self, poses: np.ndarray, envs: np.ndarray | None = None) -> None:
        poses = np.asarray(poses, dtype=np.float64)
        envs_idx = np.arange(len(self._scenes)) if envs is None else np.asarray(envs)
        if poses.shape != (envs_idx.size, 3) or not np.isfinite(poses).all():
            raise ValueError(f"poses: expected finite (x, y, theta_deg) for each of "
                             f"{envs_idx.size} envs, got {poses.tolist()}")
        new, angles = self.poses.copy(), self._angles.copy()
        for i, pose in zip(envs_idx.tolist(), poses):
            self._scenes[i] = _Scene(self.scenario, self.calibration, pose, self.friction)
            new[i] = pose[0], pose[1], pose[2] % 360.0
            angles[i] = self._scenes[i].body.angle
        velocities, stale = self.velocities.copy(), self._stale.copy()
        velocities[envs_idx] = 0.0  # a new space: the box is at rest
        stale[envs_idx] = False
        self.poses, self._angles, self.velocities, self._stale = new, angles, velocities, stale

    def keep(self, envs: np.ndarray) -> None:
        """Keep only the boxes (and spaces) of `envs`, in that order."""
        self.poses, self._angles = self.poses[envs], self._angles[envs]
        self.velocities, self._stale = self.velocities[envs], self._stale[envs]
        self._scenes = [self._scenes[e] for e in envs]

    def _near(self, path: np.ndarray) -> np.ndarray:
        """(B,) whether a box may reach an obstacle or a wall within `path` [px] of free motion
        (then its scene steps it in fine substeps), or lies beyond a wall's line, where the
        wall's thick shape (and its round ends) reach farther than the segment the kernel's
        clearance measures."""
        near = clearance(self.scenario, self.poses) < path + self.scenario.pymunk.max_move
        if len(self._wall_length):
            rel = self.poses[:, None, :2] - self._wall_start[None]  # (B, W, 2)
            beyond = (rel * self._wall_normal[None]).sum(-1) > -self._reach
            on = (rel * self._wall_dir[None]).sum(-1)
            run_on = self._reach + WALL_RADIUS  # a box corner against a round end
            spans = (on > -run_on) & (on < self._wall_length[None] + run_on)
            near |= (beyond & spans).any(axis=1)
        return near

    def _split_substeps(self, speed: float) -> tuple[tuple[float, ...], int]:
        """Momentum: the step's N model substeps each split into the fewest m equal pymunk
        substeps in which no box point moving at most `speed` [px/s] covers more than
        pymunk_max_move (speeds only fall in free space): (the substeps, m)."""
        f = self.friction
        m = max(1, math.ceil(speed * f.dt / self.scenario.pymunk.max_move))
        if m not in self._split:
            self._split[m] = (f.dt / m,) * (f.substeps * m)
        return self._split[m], m

    def _momentum_rows(self, counts: np.ndarray, local: np.ndarray, spin: np.ndarray,
                       cos: np.ndarray, sin: np.ndarray, trace: list[list] | None) -> np.ndarray:
        """The (B, 9) states (`_advance`) of one momentum step: the pushes' velocity `local` (B, 2)
        [px/s, box frame] and `spin` (B,) [rad/s] added to the velocity the box carries."""
        f = self.friction
        vx = cos * local[:, 0] - sin * local[:, 1] + self.velocities[:, 0]
        vy = sin * local[:, 0] + cos * local[:, 1] + self.velocities[:, 1]
        spin = spin + np.deg2rad(self.velocities[:, 2])
        check_finite(self.poses, np.column_stack([vx, vy, spin]), self.poses, counts)
        linear = np.hypot(vx, vy)
        speed = linear + np.abs(spin) * self._reach  # [px/s] no box point moves faster
        # The farthest any point can go in the step in free space [px] (sim.kernel).
        if f.model == "viscous":
            path = speed * f.viscous_travel
        else:
            turn = f.glide(np.rad2deg(np.abs(spin)), f.spin_loss)[0]
            path = f.glide(linear, f.speed_loss)[0] + np.deg2rad(turn) * self._reach
        near = self._near(path)

        def schedule(i: int) -> tuple[tuple[float, ...], int, float]:
            return (*self._split_substeps(speed[i]), 1.0) if near[i] else (self._uniform, 1, 1.0)

        return self._advance(vx, vy, spin, near, schedule, trace)

    def _schedule(self, speed: float) -> SubstepSchedule:
        """The coarsest graded schedule (>= pymunk_substeps) in which no box point moving at
        most `speed` [px/s] at the push covers more than pymunk_max_move in a substep."""
        limit = self.scenario.pymunk.max_move
        # Each substep covers about 1/n of the step's path, speed * travel.
        n = max(self.scenario.pymunk.substeps, math.ceil(speed * self.calibration.travel / limit))
        while True:
            if n not in self._graded:
                self._graded[n] = graded_schedule(self.scenario, self.calibration, n)
            if speed * self._graded[n].move <= limit:
                return self._graded[n]
            n += 1 + n // 64

    def step(self, push_counts: np.ndarray, trace: list[list] | None = None) -> DynamicsStep:
        """Advance every box one step; `trace` (one list per env) collects substep poses."""
        counts = np.asarray(push_counts)
        n_envs = len(self._scenes)
        if counts.shape != (n_envs, N_ACTIONS) or (counts < 0).any():
            raise ValueError(f"push_counts: expected non-negative counts of shape "
                             f"{(n_envs, N_ACTIONS)}, got {counts.tolist()}")
        # Summed impulses of the step: box-frame velocity, rotated to the world
        # by the angle at the start of the step, and spin. Elementwise sums, so
        # the bits do not depend on the batch size.
        local = summed_effects(counts, self._push_velocity)
        spin = summed_effects(counts, self._push_spin[:, None])[:, 0]
        cos, sin = np.cos(self._angles), np.sin(self._angles)
        if self.friction is None:
            rows = self._rest_to_rest_rows(local, spin, cos, sin, trace)
        else:
            rows = self._momentum_rows(counts, local, spin, cos, sin, trace)
        state = rows  # (B, 9), _Scene.advance
        bad = ~(np.isfinite(state[:, :3]).all(axis=1) & (state[:, 3] > 0))
        if bad.any():
            env = int(np.flatnonzero(bad)[0])
            raise FloatingPointError(
                f"pymunk: the box of env {env} reached a non-finite pose or velocity "
                f"(x, y, angle_rad = {state[env, :3].tolist()}) from pose "
                f"{self.poses[env].tolist()} with push_counts {counts[env].tolist()}")
        self._angles = state[:, 2]
        poses = np.empty((n_envs, 3))
        poses[:, :2] = state[:, :2]
        theta = np.rad2deg(state[:, 2]) % 360.0
        poses[:, 2] = np.where(theta < 360.0, theta, 0.0)  # -1e-17 % 360 rounds to 360
        self.poses = poses
        self.velocities = np.column_stack([state[:, 6], state[:, 7], np.rad2deg(state[:, 8])])
        return DynamicsStep(poses, state[:, 4] > 0, state[:, 5] > 0)

    def _rest_to_rest_rows(self, local: np.ndarray, spin: np.ndarray, cos: np.ndarray,
                           sin: np.ndarray, trace: list[list] | None) -> np.ndarray:
        """The (B, 9) states (`_advance`) of one step of momentum "none": the resting box gets
        the pushes' velocity `local` (B, 2) [px/s, box frame] and `spin` (B,) [rad/s]."""
        vx = cos * local[:, 0] - sin * local[:, 1]
        vy = sin * local[:, 0] + cos * local[:, 1]
        # Substeps per env: the scenario's where the step's free path (any point
        # moves at most speed * travel) stays clear of the obstacle and the
        # walls, else enough that no point moves more than pymunk_max_move in
        # a substep (module docstring: no tunnelling).
        speed = np.hypot(local[:, 0], local[:, 1]) + np.abs(spin) * self._reach  # [px/s]
        near = self._near(speed * self.calibration.travel)

        def schedule(i: int) -> tuple[tuple[float, ...], int, float]:
            if near[i]:
                graded = self._schedule(speed[i])
                return graded.dts, 1, graded.scale
            return self._uniform, 1, 1.0

        return self._advance(vx, vy, spin, near, schedule, trace)

    def _advance(self, vx: np.ndarray, vy: np.ndarray, spin: np.ndarray, near: np.ndarray,
                 schedule, trace: list[list] | None) -> np.ndarray:
        """(B, 9) states (_Scene.advance) after the boxes get velocity (vx, vy) [px/s] and `spin`
        [rad/s]: in their scenes with substeps `schedule(i)` -> (dts, split, velocity scale), or,
        where the free path reaches nothing (not `near`) and the space is settled, glided."""
        glide = ~near & np.array([scene.settled for scene in self._scenes])
        if self._glide_keep is None or trace is not None or glide.sum() < GLIDE_MIN_BOXES:
            glide[:] = False
        state = np.empty((len(self._scenes), 9))
        if glide.any():
            state[glide] = self._glide(np.column_stack([vx[glide], vy[glide], spin[glide]]),
                                       self.poses[glide, :2], self._angles[glide])
        stale = self._stale
        for i in np.flatnonzero(~glide).tolist():
            scene = self._scenes[i]
            if stale[i]:
                scene.body.position = (float(self.poses[i, 0]), float(self.poses[i, 1]))
                scene.body.angle = float(self._angles[i])
            dts, split, scale = schedule(i)
            state[i] = scene.advance((float(vx[i]) * scale, float(vy[i]) * scale),
                                     float(spin[i]) * scale, dts,
                                     None if trace is None else trace[i], split)
        self._stale = glide  # the others' bodies are now in sync
        return state

    def _glide(self, velocity: np.ndarray, position: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """(G, 9) states of boxes in free space given `velocity` (G, 3) [px/s, rad/s] at
        `position` (G, 2) [px] and `angle` (G,) [rad], integrated over the scenario's uniform
        substeps as pymunk does with no contact, bit for bit (x += v dt, then v *= damping^dt
        per substep, cpSpaceStep), in one numpy pass for all G; the box then rests (momentum
        "none") or keeps its velocity."""
        pose = np.column_stack([position, angle])
        v = velocity.copy()
        dt, keep = self.scenario.pymunk.dt, self._glide_keep
        for _ in range(self.scenario.pymunk.substeps):
            pose += v * dt
            v *= keep
        if self.friction is None:
            v[:] = 0.0
        # Velocities only decay here, so a non-finite one has made the pose non-finite, which
        # step() reports: the "velocity finite" column can say yes.
        return np.column_stack([pose, np.ones(len(v)), np.zeros((len(v), 2)), v])
