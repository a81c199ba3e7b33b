"""A scenario: everything the world is, as data (a TOML file under sim/scenarios/).

A scenario fixes the arena (walls as segments), the box, the obstacles, the
goal and its success line, the start pose, the pushes, the sensor and the
observation, the contact model, the reward of eqs. (6)-(10), the step cap,
the momentum model, the agents' bodies and the pymunk backend's solver
settings. `scenario="paper"` (sim/scenarios/paper.toml) is SPEC.md's reading
of the paper, the default; every other reading is an overlay file that names
its base (`based_on = "paper"`) and changes some fields, so a new reading is
one file and no code (docs/scenarios.md).

Units: pixels [px] in the math frame (x right, y up), angles in degrees
[deg] counter-clockwise, time in seconds [s].
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import tomllib

SCENARIO_DIR = Path(__file__).with_name("scenarios")
ON_CONTACT = ("terminate", "continue")
ANGLE_ENCODINGS = ("paper", "sincos")
MOMENTUM_MODELS = ("none", "viscous", "coulomb")
CONTACT_MODELS = ("swept", "checkpoints")
SENSOR_MODELS = ("arcs", "points")
ROTATION_TERMS = ("goal_angle", "turn")
MAX_POSE_OBSTACLES = 2  # sensor.pose_obstacles: the nearest two at most


def _number(section: str, name: str, value: object, lo: float = -math.inf, hi: float = math.inf,
            integer: bool = False) -> None:
    """A ValueError naming `section.name` unless `value` is a finite number in [lo, hi]."""
    kind = "an integer" if integer else "a number"
    if (isinstance(value, bool) or not isinstance(value, int if integer else (int, float))
            or not math.isfinite(value)):
        raise ValueError(f"scenario {section}.{name}: expected {kind}, got {value!r}")
    if not lo <= value <= hi:
        raise ValueError(f"scenario {section}.{name}: expected {kind} in [{lo:g}, {hi:g}], got {value!r}")


def _positive(section: str, name: str, value: object, hi: float = 10_000.0) -> None:
    _number(section, name, value, 0.0, hi)
    if value <= 0:
        raise ValueError(f"scenario {section}.{name}: expected > 0, got {value!r}")


def _choice(section: str, name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"scenario {section}.{name}: expected one of {choices}, got {value!r}")


def _flag(section: str, name: str, value: object) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"scenario {section}.{name}: expected true or false, got {value!r}")


def _point_list(section: str, name: str, value: object) -> tuple[tuple[float, float], ...]:
    """A list of [x, y] [px] as a tuple of float pairs; a ValueError naming the bad entry."""
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"scenario {section}.{name}: expected a list of [x, y], got {value!r}")
    points = []
    for i, point in enumerate(value):
        if not isinstance(point, (list, tuple)) or len(point) != 2:
            raise ValueError(f"scenario {section}.{name}[{i}]: expected a point [x, y], got {point!r}")
        for v in point:
            _number(section, f"{name}[{i}]", v, -10_000.0, 10_000.0)
        points.append((float(point[0]), float(point[1])))
    return tuple(points)


@dataclass(frozen=True)
class Arena:
    width: float = 600.0  # [px] [paper]
    height: float = 480.0  # [px] [paper]
    # Static wall segments (x0, y0, x1, y1) [px]; the paper's are the top, bottom and left
    # edges, the right side open past the goal line [assumed].
    walls: tuple[tuple[float, float, float, float], ...] = (
        (0.0, 480.0, 600.0, 480.0), (0.0, 0.0, 600.0, 0.0), (0.0, 0.0, 0.0, 480.0))
    # Walls as dots (x, y) [px], each a disc of dot_radius (the authors' funnel of wall dots):
    # the swept contact and the arcs sensor see the discs, the checkpoints contact a check point
    # closer than dot_radius to a dot's centre (or to a wall segment), the points sensor the centres.
    dots: tuple[tuple[float, float], ...] = ()
    dot_radius: float = 5.0

    def __post_init__(self) -> None:
        _positive("arena", "width", self.width)
        _positive("arena", "height", self.height)
        object.__setattr__(self, "dots", _point_list("arena", "dots", self.dots))
        _positive("arena", "dot_radius", self.dot_radius, 100.0)
        walls = tuple(tuple(float(v) for v in w) if isinstance(w, (list, tuple)) else w for w in self.walls)
        for i, wall in enumerate(walls):
            if not isinstance(wall, tuple) or len(wall) != 4:
                raise ValueError(f"scenario arena.walls[{i}]: expected a segment [x0, y0, x1, y1], "
                                 f"got {wall!r}")
            for v in wall:
                _number("arena", f"walls[{i}]", v, -10_000.0, 10_000.0)
            if wall[:2] == wall[2:]:
                raise ValueError(f"scenario arena.walls[{i}]: the segment {wall} has no length")
        object.__setattr__(self, "walls", walls)


@dataclass(frozen=True)
class Box:
    width: float = 60.0  # [px] along the box x axis [paper]
    length: float = 150.0  # [px] along the box y axis [paper]

    def __post_init__(self) -> None:
        _positive("box", "width", self.width)
        _positive("box", "length", self.length)

    @property
    def half_width(self) -> float:
        return self.width / 2

    @property
    def half_length(self) -> float:
        """[px] the moment arm of a corner push."""
        return self.length / 2


@dataclass(frozen=True)
class Obstacle:
    x: float = 300.0  # [px] [assumed]
    y: float = 240.0  # [px] [assumed]
    radius: float = 15.0  # [px] "rather small" [paper], 15 [assumed]

    def __post_init__(self) -> None:
        _number("obstacle", "x", self.x, -10_000.0, 10_000.0)
        _number("obstacle", "y", self.y, -10_000.0, 10_000.0)
        _positive("obstacle", "radius", self.radius)


@dataclass(frozen=True)
class Goal:
    x: float = 500.0  # [px] the goal point of eq. (6) [assumed]
    y: float = 240.0  # [px] [assumed]
    success_x: float = 500.0  # [px] success: a box corner reaches x >= success_x [paper]
    # true: a corner must pass the line, x > success_x (the authors' check points).
    strictly_past: bool = False
    # true: success needs an episode without contact [paper: "without a collision in that step
    # or before"]; false: the goal is tested before contact, a step that does both is a success
    # and pays both rewards (the authors' code).
    contact_voids_success: bool = True

    def __post_init__(self) -> None:
        for name in ("x", "y", "success_x"):
            _number("goal", name, getattr(self, name), -10_000.0, 10_000.0)
        _flag("goal", "strictly_past", self.strictly_past)
        _flag("goal", "contact_voids_success", self.contact_voids_success)


@dataclass(frozen=True)
class Start:
    x: float = 120.0  # [px] [assumed]
    y: float = 240.0  # [px] [assumed]
    theta: float = 0.0  # [deg] the box x axis points at the goal [assumed]

    def __post_init__(self) -> None:
        _number("start", "x", self.x, -10_000.0, 10_000.0)
        _number("start", "y", self.y, -10_000.0, 10_000.0)
        _number("start", "theta", self.theta, -360.0, 360.0)


@dataclass(frozen=True)
class Variation:
    """Layouts drawn per episode (beyond the paper, which keeps one layout): the start pose and
    each obstacle's centre uniform within these half-widths of their nominal places, a layout
    whose start touches an obstacle or a wall, or already reaches the success line, drawn again
    (sim.layouts). All 0: the one fixed layout; such a scenario records no [variation] section,
    so the config.json of a run from before the section still matches its scenario."""

    start_x: float = 0.0  # [px] the start x is drawn from [start.x - start_x, start.x + start_x]
    start_y: float = 0.0  # [px]
    start_theta: float = 0.0  # [deg]
    obstacle_x: float = 0.0  # [px] each obstacle's x from [x - obstacle_x, x + obstacle_x]
    obstacle_y: float = 0.0  # [px]

    def __post_init__(self) -> None:
        for f in fields(self):
            _number("variation", f.name, getattr(self, f.name), 0.0, 180.0 if f.name == "start_theta"
                    else 10_000.0)

    @property
    def fixed(self) -> bool:
        """True: every episode has the nominal layout."""
        return all(getattr(self, f.name) == 0.0 for f in fields(self))


@dataclass(frozen=True)
class Pushes:
    distance: float = 5.0  # [px] one push; two pushes move the box 10 px [paper]
    rotation: float = 10.0  # [deg] one push with a 75 px moment arm; two turn it 20 deg [paper]

    def __post_init__(self) -> None:
        _positive("pushes", "distance", self.distance, 100.0)
        _number("pushes", "rotation", self.rotation, 0.0, 90.0)


@dataclass(frozen=True)
class Sensor:
    range: float = 150.0  # [px] radius of the 8-sector sensor [paper]
    walls_sensed: bool = True  # walls set sector bits s1..s8 [assumed: walls count]
    angle_encoding: str = "paper"  # s9 = theta / 180 - 1 (eq. 5), or "sincos" (2 numbers)
    # Append the box's velocity (box frame, tanh-scaled, 3 numbers) to the observation.
    observe_velocity: bool = False
    # Append the last step's displacement (box frame) and turn, tanh of them over four pushes'
    # (3 numbers, 0 after reset): how far the team moved the box, under any momentum model.
    observe_motion: bool = False
    # Append the size of the team that pushes this episode (the agents not sitting out), over
    # TEAM_SIZE_UNIT (1 number; 12 agents give 1): what a policy shared by any team size
    # cannot otherwise tell.
    observe_team_size: bool = False
    # Give each agent its own index in the team (0 for the first), over TEAM_SIZE_UNIT, as one
    # input after the team's observation: roles for agents that share one network. The team's
    # observation stays one (the batched env's); the learner and the single env append the index.
    observe_agent_index: bool = False
    # Append the box's pose and its nearest obstacle, 7 numbers: the centre over the arena's
    # width and height, the heading's cosine and sine, and the nearest obstacle disc's centre
    # from the box centre (over the width and height) and its radius (over the height); zeros
    # without obstacles. A GPS and compass on the box and a range finder's nearest return:
    # what the planners read, as a sensor [assumed].
    observe_pose: bool = False
    # The obstacles the pose reports, nearest first (by their surface), 3 numbers each: 1, the
    # nearest alone; 2 adds the second nearest (zeros in a layout of one), so that a team meets
    # a second obstacle that it can tell from the first [assumed: the range finder's two
    # nearest returns].
    pose_obstacles: int = 1
    # "arcs": a sector is set by the bearing interval an obstacle disc or a wall covers within
    # range (Fig. 3); "points": by an obstacle's centre or a wall dot within range (the
    # authors' code; wall segments still count by their interval).
    model: str = "arcs"

    def __post_init__(self) -> None:
        _positive("sensor", "range", self.range)
        _choice("sensor", "model", self.model, SENSOR_MODELS)
        _flag("sensor", "walls_sensed", self.walls_sensed)
        _choice("sensor", "angle_encoding", self.angle_encoding, ANGLE_ENCODINGS)
        _flag("sensor", "observe_velocity", self.observe_velocity)
        _flag("sensor", "observe_motion", self.observe_motion)
        _flag("sensor", "observe_team_size", self.observe_team_size)
        _flag("sensor", "observe_agent_index", self.observe_agent_index)
        _flag("sensor", "observe_pose", self.observe_pose)
        _number("sensor", "pose_obstacles", self.pose_obstacles, 1, MAX_POSE_OBSTACLES, integer=True)
        if self.pose_obstacles > 1 and not self.observe_pose:
            raise ValueError("scenario sensor.pose_obstacles: expected 1 without sensor.observe_pose "
                             f"(the obstacles are part of the pose), got {self.pose_obstacles}")


@dataclass(frozen=True)
class Contact:
    # "swept": contact anywhere along the step's motion, box and agent bodies alike;
    # "checkpoints": at the end pose only, a check point (`points`) strictly inside an obstacle
    # disc or closer than arena.dot_radius to a wall dot or segment (the authors' code: a fast
    # box can pass through a wall between dots).
    model: str = "swept"
    # [px] most any box point moves between two samples of the swept test; a graze shallower
    # than about resolution^2 / (8 r) can be missed (0.002 px for the obstacle at 0.5).
    resolution: float = 0.5
    on_contact: str = "terminate"  # end the episode [paper], or "continue" (the penalty each step)
    points: tuple[tuple[float, float], ...] = ()  # check points (box frame) [px]

    def __post_init__(self) -> None:
        _choice("contact", "model", self.model, CONTACT_MODELS)
        object.__setattr__(self, "points", _point_list("contact", "points", self.points))
        if self.model == "checkpoints" and not self.points:
            raise ValueError("scenario contact.points: the checkpoints model needs at least one "
                             "check point [x, y], got none")
        _number("contact", "resolution", self.resolution, 0.01, 100.0)
        _choice("contact", "on_contact", self.on_contact, ON_CONTACT)


@dataclass(frozen=True)
class Reward:
    distance_coef: float = 2.5  # C_d of eq. (6) [paper]
    rotation_offset: float = 0.98  # the constant of eq. (7) [paper]
    collision: float = -900.0  # R_col of eq. (8) [paper]
    goal: float = 900.0  # R_goal of eq. (9) [paper]
    weight_distance: float = 0.6  # w1 of eq. (10) [paper]
    weight_rotation: float = 0.1  # w2 [paper]
    weight_collision: float = 0.1  # w3 [paper]
    weight_goal: float = 0.2  # w4 [paper]
    # R_rot of eq. (7): "goal_angle", cos of the change of the goal angle [paper]; "turn", cos of
    # the box's own turn this step (the authors' code), each less rotation_offset.
    rotation_term: str = "goal_angle"

    def __post_init__(self) -> None:
        _choice("reward", "rotation_term", self.rotation_term, ROTATION_TERMS)
        for f in fields(self):
            if f.name != "rotation_term":
                _number("reward", f.name, getattr(self, f.name), -1e6, 1e6)
        _positive("reward", "distance_coef", self.distance_coef, 1e6)


@dataclass(frozen=True)
class Episode:
    max_steps: int = 500  # steps before truncation [paper]

    def __post_init__(self) -> None:
        _number("episode", "max_steps", self.max_steps, 1, 100_000, integer=True)


@dataclass(frozen=True)
class Momentum:
    # "none" [paper]: at rest between steps; "viscous" / "coulomb": the box glides on and ground
    # friction slows it (sim.kernel, docs/momentum.md). A step lasts pymunk.dt * pymunk.substeps.
    model: str = "none"
    # The fraction of its speed (and spin) a box pushed from rest by two pushes still has at the
    # end of that first step [assumed]; each model is calibrated so that this first step still
    # moves 10 px / turns 20 deg [paper].
    viscous_speed_left: float = 0.5
    coulomb_speed_left: float = 0.5

    def __post_init__(self) -> None:
        _choice("momentum", "model", self.model, MOMENTUM_MODELS)
        _number("momentum", "viscous_speed_left", self.viscous_speed_left, 0.01, 0.99)
        _number("momentum", "coulomb_speed_left", self.coulomb_speed_left, 0.01, 0.99)


@dataclass(frozen=True)
class Agents:
    # [px] side of each agent's square body outside its contact point, queueing outwards; an
    # agent touching the obstacle or a wall is a collision. 0: points on the box outline, as
    # the paper draws them (Fig. 4).
    size: float = 0.0

    def __post_init__(self) -> None:
        _number("agents", "size", self.size, 0.0, 100.0)


@dataclass(frozen=True)
class Pymunk:
    dt: float = 1.0 / 60.0  # [s] one substep; a step lasts dt * substeps (momentum's clock too)
    # Substeps of a step that cannot reach the obstacle or a wall [assumed]; a step that may
    # reach one takes more (max_move).
    substeps: int = 60
    # Fraction of a push's velocity the viscous ground friction leaves at the end of the step.
    rest_fraction: float = 0.2
    friction: float = 0.3  # Coulomb friction of the box on the obstacle and walls
    # [px] most any box point moves in one substep of a step that may reach the obstacle or a
    # wall, so that no corner enters them deeper before the solver sees the contact.
    max_move: float = 0.5

    def __post_init__(self) -> None:
        _number("pymunk", "dt", self.dt, 1e-4, 1.0)
        _number("pymunk", "substeps", self.substeps, 1, 10_000, integer=True)
        _number("pymunk", "rest_fraction", self.rest_fraction, 0.01, 0.99)
        _number("pymunk", "friction", self.friction, 0.0, 100.0)
        _number("pymunk", "max_move", self.max_move, 0.01, 100.0)
        duration = self.dt * self.substeps
        if not 0.01 <= duration <= 100.0:
            raise ValueError(f"scenario pymunk.dt: a step of dt * substeps = {duration:g} s, "
                             f"expected in [0.01, 100] s")


# Most swept-contact resolutions and most pymunk substeps one push may cost (the defaults cost
# 38 of each; a pymunk substep costs about ten contact tests), so that every accepted scenario
# steps in bounded time and memory (docs/reliability.md: a 64-agent pymunk step at 1,000
# substeps per push takes under a second).
MAX_WORK_PER_PUSH = {"contact.resolution": 10_000, "pymunk.max_move": 1_000}


@dataclass(frozen=True)
class Scenario:
    """The world of one reading; sections as in the TOML file."""

    # The name and the description label a world; two scenarios with the same content are equal.
    name: str = field(default="paper", compare=False)
    description: str = field(default="", compare=False)
    arena: Arena = field(default_factory=Arena)
    box: Box = field(default_factory=Box)
    obstacles: tuple[Obstacle, ...] = (Obstacle(),)
    goal: Goal = field(default_factory=Goal)
    start: Start = field(default_factory=Start)
    variation: Variation = field(default_factory=Variation)
    pushes: Pushes = field(default_factory=Pushes)
    sensor: Sensor = field(default_factory=Sensor)
    contact: Contact = field(default_factory=Contact)
    reward: Reward = field(default_factory=Reward)
    episode: Episode = field(default_factory=Episode)
    momentum: Momentum = field(default_factory=Momentum)
    agents: Agents = field(default_factory=Agents)
    pymunk: Pymunk = field(default_factory=Pymunk)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"scenario name: expected a non-empty string, got {self.name!r}")
        if not isinstance(self.obstacles, tuple) or not self.obstacles or not all(
                isinstance(o, Obstacle) for o in self.obstacles):
            raise ValueError(f"scenario obstacle: expected at least one [[obstacle]], got {self.obstacles!r}")
        if self.agents.size > 0 and self.contact.model != "swept":
            raise ValueError("scenario agents.size: agent bodies are modelled by the swept contact, "
                             f"got contact.model {self.contact.model!r}")
        if self.agents.size > 0 and self.momentum.model == "coulomb":
            # Coulomb steps follow a polyline, not the chord that the agents' sweep samples.
            raise ValueError("scenario agents.size: agent bodies are modelled with momentum 'none' or "
                             "'viscous', got momentum.model 'coulomb'")
        reach = math.hypot(self.box.half_width, self.box.half_length)
        path = self.pushes.distance + math.radians(self.pushes.rotation) * reach
        for name, resolution in (("contact.resolution", self.contact.resolution),
                                 ("pymunk.max_move", self.pymunk.max_move)):
            if path / resolution > MAX_WORK_PER_PUSH[name]:
                raise ValueError(f"scenario {name}: a push moves a box point up to {path:g} px, "
                                 f"{path / resolution:.0f} times {name} = {resolution!r}; expected at "
                                 f"most {MAX_WORK_PER_PUSH[name]} (bounded time and memory per step)")

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """(x [px], y [px], theta [deg]) of the box at reset."""
        return (self.start.x, self.start.y, self.start.theta)

    def to_dict(self) -> dict:
        """The resolved scenario as plain data (what config.json records)."""
        data = asdict(self)
        data["obstacle"] = list(data.pop("obstacles"))
        data["arena"]["walls"] = [list(w) for w in self.arena.walls]
        data["arena"]["dots"] = [list(p) for p in self.arena.dots]
        data["contact"]["points"] = [list(p) for p in self.contact.points]
        if self.variation.fixed:
            del data["variation"]  # absent is fixed (the class docstring of Variation)
        if not self.sensor.observe_pose:  # absent is off: the records of runs before it keep their bytes
            del data["sensor"]["observe_pose"]
        if self.sensor.pose_obstacles == 1:  # absent is the nearest alone, as before the field
            del data["sensor"]["pose_obstacles"]
        return data

    def overlay(self, changes: dict, name: str | None = None) -> Scenario:
        """This scenario with the sections of `changes` (as in a TOML file) laid over it."""
        return scenario_from_dict(merge(self.to_dict(), changes), name=name)


def merge(base: dict, changes: dict) -> dict:
    """`base` with `changes` laid over it: tables merge key by key, anything else replaces."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


_SECTION_TYPES = {"arena": Arena, "box": Box, "goal": Goal, "start": Start, "variation": Variation,
                  "pushes": Pushes,
                  "sensor": Sensor, "contact": Contact, "reward": Reward, "episode": Episode,
                  "momentum": Momentum, "agents": Agents, "pymunk": Pymunk}


def _section(name: str, cls: type, values: object) -> object:
    if not isinstance(values, dict):
        raise ValueError(f"scenario [{name}]: expected a table of settings, got {values!r}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"scenario [{name}]: unknown setting(s) {unknown}; expected some of {sorted(known)}")
    if name == "arena" and "walls" in values:
        walls = values["walls"]
        if not isinstance(walls, (list, tuple)):
            raise ValueError(f"scenario arena.walls: expected a list of [x0, y0, x1, y1], got {walls!r}")
        values = {**values, "walls": tuple(tuple(w) if isinstance(w, (list, tuple)) else w for w in walls)}
    return cls(**values)


def scenario_from_dict(data: dict, name: str | None = None) -> Scenario:
    """The Scenario of a TOML table (sections as keys); a ValueError naming the bad key."""
    if not isinstance(data, dict):
        raise ValueError(f"scenario: expected a table of sections, got {data!r}")
    data = dict(data)
    data.pop("based_on", None)
    known = set(_SECTION_TYPES) | {"name", "description", "obstacle"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"scenario: unknown section(s) {unknown}; expected some of {sorted(known)}")
    values: dict = {k: _section(k, _SECTION_TYPES[k], v) for k, v in data.items() if k in _SECTION_TYPES}
    if "obstacle" in data:
        obstacles = data["obstacle"]
        if not isinstance(obstacles, list) or not obstacles:
            raise ValueError(f"scenario [[obstacle]]: expected a list of tables, got {obstacles!r}")
        values["obstacles"] = tuple(_section("obstacle", Obstacle, o) for o in obstacles)
    values["name"] = name if name is not None else data.get("name", "paper")
    values["description"] = data.get("description", "")
    return Scenario(**values)


def scenario_path(name: str) -> Path:
    """The file of a scenario given by name (sim/scenarios/NAME.toml) or by path."""
    if name.endswith(".toml") or "/" in name:
        path = Path(name)
    else:
        path = SCENARIO_DIR / f"{name}.toml"
    if not path.is_file():
        raise ValueError(f"scenario: {name!r} is neither a file nor one of {shipped_scenarios()}")
    return path


def named_as_shipped(scenario: Scenario) -> Scenario:
    """The shipped scenario (sim/scenarios/) equal to `scenario`, with its name, or `scenario`."""
    for name in shipped_scenarios():
        if load_scenario(name) == scenario:
            return load_scenario(name)
    return scenario


def shipped_scenarios() -> list[str]:
    """The names of the scenarios in sim/scenarios/, "paper" first."""
    names = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
    return ["paper"] + [n for n in names if n != "paper"]


def read_scenario_table(name: str, _seen: tuple[Path, ...] = ()) -> dict:
    """The table of a scenario file with its `based_on` chain resolved (overlays laid over bases)."""
    path = scenario_path(name).resolve()
    if path in _seen:
        chain = " -> ".join(str(p) for p in _seen + (path,))
        raise ValueError(f"scenario {_seen[0]}: based_on forms a cycle ({chain})")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"scenario: {path} cannot be parsed ({err})") from None
    data.setdefault("name", path.stem)
    base = data.get("based_on")
    if base is None:
        return data
    if not isinstance(base, str):
        raise ValueError(f"scenario {path}: based_on: expected a scenario name, got {base!r}")
    table = read_scenario_table(base, _seen + (path,))
    table.pop("description", None)
    return merge(table, data)


def load_scenario(scenario: str | Scenario | dict | None = None) -> Scenario:
    """A Scenario from a name ("paper", an overlay's name), a .toml path, a resolved dict (what
    config.json records) or a Scenario; None is "paper"."""
    if scenario is None:
        scenario = "paper"
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, dict):
        return scenario_from_dict(scenario)
    if not isinstance(scenario, str):
        raise ValueError(f"scenario: expected a name, a .toml path or a table, got {scenario!r}")
    return _load_named(scenario)


@functools.lru_cache(maxsize=64)
def _load_named(name: str) -> Scenario:
    """The scenario of a name or path, read once per process (a Scenario is immutable)."""
    table = read_scenario_table(name)
    table.pop("based_on", None)
    return scenario_from_dict(table)


def scenario_json(scenario: Scenario) -> str:
    """A canonical text of the resolved scenario, for comparing two runs' worlds."""
    return json.dumps(scenario.to_dict(), sort_keys=True)


def with_changes(scenario: Scenario, **sections: dict) -> Scenario:
    """`scenario` with some sections' fields changed, e.g. with_changes(s, start={"x": 100})."""
    return scenario.overlay(sections, name=scenario.name)


__all__ = ["ANGLE_ENCODINGS", "CONTACT_MODELS", "MOMENTUM_MODELS", "ON_CONTACT", "ROTATION_TERMS",
           "SENSOR_MODELS", "Agents", "Arena", "Box", "Contact",
           "Episode", "Goal", "Momentum", "Obstacle", "Pushes", "Pymunk", "Reward", "Scenario", "Sensor",
           "Start", "Variation", "load_scenario", "merge", "scenario_json", "with_changes"]
