"""The box-pushing scene and its scoring constants, as one frozen config.

Every number the simulator uses lives here, with the paper's value or the
SPEC.md reading as its default. Units: pixels [px] in the math frame (x right,
y up), angles in degrees [deg] counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

WALL_NAMES = ("top", "bottom", "left")

# Closed ranges [assumed] of the numeric fields, so that every accepted layout
# steps in bounded time and memory: a step's swept contact test
# (sim.geometry) takes about path / contact_resolution samples per push, and a
# pymunk step about path / pymunk_max_move substeps per push, where path
# [px] = push_distance + radians(push_rotation) * half diagonal of the box is
# the farthest a box point moves per push; both counts are bounded by
# MAX_WORK_PER_PUSH below. The ranges hold the paper's values with room on
# both sides (the arena 600 x 480 fits 16 times each way). Measured at the
# bounds with 64 agents on one region (docs/reliability.md): a kinematic step
# 0.5 s and 67 MB, a pymunk step 0.7 s.
FIELD_RANGES: dict[str, tuple[float, float]] = {
    "arena_width": (0.0, 10_000.0), "arena_height": (0.0, 10_000.0),  # [px]
    "box_width": (0.0, 10_000.0), "box_length": (0.0, 10_000.0),  # [px]
    "obstacle_radius": (0.0, 10_000.0), "sensor_range": (0.0, 10_000.0),  # [px]
    "start_theta": (-360.0, 360.0),  # [deg]
    "max_steps": (1, 100_000),
    "push_distance": (0.0, 100.0),  # [px]
    "push_rotation": (0.0, 90.0),  # [deg]
    "contact_resolution": (0.01, 100.0),  # [px]
    "distance_coef": (0.0, 1e6), "rotation_offset": (-1e6, 1e6),
    "collision_reward": (-1e6, 1e6), "goal_reward": (-1e6, 1e6),
    "weight_distance": (-1e6, 1e6), "weight_rotation": (-1e6, 1e6),
    "weight_collision": (-1e6, 1e6), "weight_goal": (-1e6, 1e6),
    "pymunk_dt": (1e-4, 1.0),  # [s]
    "pymunk_substeps": (1, 10_000),
    "pymunk_rest_fraction": (0.01, 0.99),
    "pymunk_friction": (0.0, 100.0),
    "pymunk_max_move": (0.01, 100.0),  # [px]
    "viscous_speed_left": (0.01, 0.99), "coulomb_speed_left": (0.01, 0.99),
    "agent_size": (0.0, 100.0),  # [px]
}
# [s] range of a pymunk step, pymunk_dt * pymunk_substeps: the viscous damping
# per second, rest_fraction ** (1 / duration), stays a normal float in it.
STEP_DURATION_RANGE = (0.01, 100.0)
# Most swept-contact samples, and most pymunk substeps, one push may cost
# (the defaults cost 38 of each); a pymunk substep costs about ten samples.
MAX_WORK_PER_PUSH = {"contact_resolution": 10_000, "pymunk_max_move": 1_000}


@dataclass(frozen=True)
class Layout:
    """Arena, bodies, sensor, episode length and reward constants."""

    arena_width: float = 600.0  # [px] [paper]
    arena_height: float = 480.0  # [px] [paper]
    # Static wall segments on the arena edges; the right side is open past
    # the goal line [assumed].
    walls: tuple[str, ...] = WALL_NAMES
    # Whether the walls set sector bits s1..s8 [assumed: walls count]; off, only the
    # obstacle does (the walls still collide).
    walls_sensed: bool = True
    box_width: float = 60.0  # [px] along the box x axis [paper]
    box_length: float = 150.0  # [px] along the box y axis [paper]
    obstacle_x: float = 300.0  # [px] [assumed]
    obstacle_y: float = 240.0  # [px] [assumed]
    obstacle_radius: float = 15.0  # [px] "rather small" [paper], 15 [assumed]
    goal_x: float = 500.0  # [px] goal point and vertical goal line [assumed]
    goal_y: float = 240.0  # [px] [assumed]
    start_x: float = 120.0  # [px] [assumed]
    start_y: float = 240.0  # [px] [assumed]
    start_theta: float = 0.0  # [deg] box x axis points at the goal [assumed]
    sensor_range: float = 150.0  # [px] radius of the 8-sector sensor [paper]
    max_steps: int = 500  # steps before truncation [paper]
    push_distance: float = 5.0  # [px] one push; two pushes move 10 px [paper]
    # [deg] one push with a 75 px moment arm; two rotate 20 deg [paper].
    push_rotation: float = 10.0
    # [px] largest motion of any box point between two samples of the swept
    # contact test; a graze shallower than about resolution^2 / (8 r) can be
    # missed, 0.002 px for the obstacle at the default.
    contact_resolution: float = 0.5
    distance_coef: float = 2.5  # C_d of eq. (6) [paper]
    rotation_offset: float = 0.98  # the constant of eq. (7) [paper]
    collision_reward: float = -900.0  # eq. (8) [paper]
    goal_reward: float = 900.0  # eq. (9) [paper]
    weight_distance: float = 0.6  # w1 of eq. (10) [paper]
    weight_rotation: float = 0.1  # w2 [paper]
    weight_collision: float = 0.1  # w3 [paper]
    weight_goal: float = 0.2  # w4 [paper]
    # Pymunk backend (physics="pymunk"; the kinematic backend ignores these).
    # See sim/pymunk_dynamics.py for how they give the calibrated pushes.
    pymunk_dt: float = 1.0 / 60.0  # [s] one substep; a step lasts pymunk_dt * pymunk_substeps
    # Substeps of a step that cannot reach the obstacle or a wall [assumed];
    # a step that may reach one takes more (pymunk_max_move).
    pymunk_substeps: int = 60
    # Fraction of a push's velocity that the viscous ground friction leaves
    # at the end of the step; static friction then holds the box at rest.
    pymunk_rest_fraction: float = 0.2
    pymunk_friction: float = 0.3  # Coulomb friction of the box on the obstacle and walls
    # [px] most any box point moves in one substep of a step that may reach
    # the obstacle or a wall, so that no corner enters them deeper before the
    # solver sees the contact (no tunnelling, sim/pymunk_dynamics.py).
    pymunk_max_move: float = 0.5
    # Momentum models (momentum="viscous" / "coulomb", sim/dynamics.py): the
    # fraction of its speed (and spin) that a box pushed from rest by two
    # pushes still has at the end of that first step [assumed]. Each model
    # is calibrated so that this first step still moves 10 px / turns 20 deg
    # [paper]; viscous friction keeps this fraction per step at any speed,
    # Coulomb friction takes a fixed speed per step instead.
    viscous_speed_left: float = 0.5
    coulomb_speed_left: float = 0.5
    # [px] side of each agent's square body (sim/agent_bodies.py, the agent_bodies reading);
    # 0: agents are points on the box outline, as the paper draws them (Fig. 4).
    agent_size: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "walls":
                continue
            if f.name == "walls_sensed":
                if not isinstance(value, bool):
                    raise ValueError(f"layout.walls_sensed: expected True or False, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"layout.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"layout.{f.name}: expected a finite number, got {value!r}")
        positive = (
            "arena_width", "arena_height", "box_width", "box_length", "obstacle_radius",
            "sensor_range", "push_distance", "contact_resolution", "distance_coef",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"layout.{name}: expected > 0, got {getattr(self, name)!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"layout.max_steps: expected an integer >= 1, got {self.max_steps!r}")
        if not isinstance(self.pymunk_substeps, int) or self.pymunk_substeps < 1:
            raise ValueError(f"layout.pymunk_substeps: expected an integer >= 1, "
                             f"got {self.pymunk_substeps!r}")
        if self.pymunk_dt <= 0:
            raise ValueError(f"layout.pymunk_dt: expected > 0, got {self.pymunk_dt!r}")
        if not 0 < self.pymunk_rest_fraction < 1:
            raise ValueError(f"layout.pymunk_rest_fraction: expected in (0, 1), "
                             f"got {self.pymunk_rest_fraction!r}")
        if self.pymunk_friction < 0:
            raise ValueError(f"layout.pymunk_friction: expected >= 0, got {self.pymunk_friction!r}")
        if self.pymunk_max_move <= 0:
            raise ValueError(f"layout.pymunk_max_move: expected > 0, got {self.pymunk_max_move!r}")
        if self.push_rotation < 0:
            raise ValueError(f"layout.push_rotation: expected >= 0, got {self.push_rotation!r}")
        if not isinstance(self.walls, tuple) or not set(self.walls) <= set(WALL_NAMES):
            raise ValueError(
                f"layout.walls: expected a tuple drawn from {WALL_NAMES}, got {self.walls!r}"
            )
        if len(set(self.walls)) != len(self.walls):
            raise ValueError(f"layout.walls: names repeat in {self.walls!r}")
        for name, lo, hi in (
            ("goal_x", 0.0, self.arena_width), ("goal_y", 0.0, self.arena_height),
            ("obstacle_x", 0.0, self.arena_width), ("obstacle_y", 0.0, self.arena_height),
            ("start_x", 0.0, self.arena_width), ("start_y", 0.0, self.arena_height),
        ):
            value = getattr(self, name)
            if not lo < value < hi:
                raise ValueError(f"layout.{name}: expected inside the arena ({lo}, {hi}), got {value}")
        self._check_ranges()
        # Geometry checks of the start pose reuse the contact code, imported
        # here because that module depends on this one.
        from sim.geometry import static_contact, vertex_xy

        pose = (self.start_x, self.start_y, self.start_theta)
        hits = static_contact(self, pose)
        if hits["obstacle"]:
            raise ValueError(f"layout.start_x/start_y: the start pose {pose} overlaps the obstacle")
        for wall in self.walls:
            if hits[wall]:
                raise ValueError(f"layout.start_x/start_y: the start pose {pose} touches the {wall} wall")
        if vertex_xy(self, pose)[:, 0].max() >= self.goal_x:
            raise ValueError(f"layout.goal_x: the start pose {pose} already reaches the goal line")

    def _check_ranges(self) -> None:
        """FIELD_RANGES, the step duration and the work per push (see FIELD_RANGES)."""
        for name, (lo, hi) in FIELD_RANGES.items():
            if not lo <= getattr(self, name) <= hi:
                raise ValueError(f"layout.{name}: expected in [{lo:g}, {hi:g}] (bounded time and "
                                 f"memory per step), got {getattr(self, name)!r}")
        duration = self.pymunk_dt * self.pymunk_substeps
        lo, hi = STEP_DURATION_RANGE
        if not lo <= duration <= hi:
            raise ValueError(f"layout.pymunk_dt: a step of pymunk_dt * pymunk_substeps = {duration:g} s, "
                             f"expected in [{lo:g}, {hi:g}] s")
        path = self.push_distance + math.radians(self.push_rotation) * math.hypot(
            self.half_width, self.half_length)
        for name, most in MAX_WORK_PER_PUSH.items():
            work = path / getattr(self, name)
            if work > most:
                raise ValueError(f"layout.{name}: a push moves a box point up to {path:g} px, "
                                 f"{work:.0f} times {name} = {getattr(self, name)!r}; expected at "
                                 f"most {most} (bounded time and memory per step)")

    @property
    def half_width(self) -> float:
        """Half the box extent along its x axis [px]."""
        return self.box_width / 2

    @property
    def half_length(self) -> float:
        """Half the box extent along its y axis [px]; the moment arm of a corner push."""
        return self.box_length / 2

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """(x [px], y [px], theta [deg]) of the box at reset."""
        return (self.start_x, self.start_y, self.start_theta)

    def replace(self, **overrides: object) -> Layout:
        """A copy with some fields changed; unknown names raise ValueError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"layout: unknown field(s) {unknown}; expected some of {sorted(known)}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(overrides)
        return Layout(**values)
