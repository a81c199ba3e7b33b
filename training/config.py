"""The training config, and the command-line flags generated from it.

Every field of `TrainConfig` and of its `DQNConfig` becomes one flag
(`learning_rate` -> `--learning-rate`) with the field's default and help
text, so `train.py --help` documents every setting and there is one source
of truth for each.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace

from agents.dqn_config import (
    DQN_SETTINGS_SINCE_V1,
    INITS,
    TARGET_UPDATE_UNITS,
    UPDATE_KERNELS,
    DQNConfig,
    documented,
)
from agents.net_shape import FUSED_HIDDEN
from sim.batched import MAX_TEAM_SIZE, PHYSICS
from sim.scenario import Scenario, load_scenario, named_as_shipped, scenario_from_dict
from training.learners import read_learner

CONFIG_VERSION = 1
# train_grid's `loop`, how a lockstep is stepped (not a setting: the same bits either way): auto
# (compiled where training.compiled_lockstep covers the config, else Python), compiled (refused
# where it does not) or python (the reference the tests compare with).
LOOPS = ("auto", "compiled", "python")
MAX_SEED = 2**63 - 1  # torch.Generator.manual_seed takes a signed 64-bit integer
# Most runs (seeds) one command trains [assumed]: each holds its replay memories and env
# row in memory at once, so this bounds the allocation (100x the paper's 10 seeds).
MAX_SEEDS = 1000
# Most episodes per run [assumed]: its metrics rows stay in memory (2000x the paper's 5000).
MAX_EPISODES = 10_000_000


@dataclass(frozen=True)
class TrainConfig:
    """One training job: R seeds of one team size, all with these settings."""

    physics: str = documented("kinematic", "box dynamics: kinematic (the paper's) or pymunk (rigid body)")
    agents: int = documented(4, "team size N, each agent with its own DQN")
    episodes: int = documented(5000, "episodes per run (seed) [paper]")
    # The world: a name of sim/scenarios/ or a .toml path on the command line, a Scenario here
    # (a name, a path or a resolved table is read into one); config.json records its content.
    scenario: Scenario | str = documented(
        "paper", "the world: a scenario name (sim/scenarios/NAME.toml: paper, momentum_viscous, "
                 "obstacle_off_40, ...) or a .toml path (docs/scenarios.md)")
    parameter_sharing: bool = documented(
        False, "one network per team, trained on every agent's minibatch, each agent exploring on "
               "its own; off: every agent its own network [paper]")
    truncation_terminal: bool = documented(
        False, "store a 500-step truncation as terminal (no bootstrap); off: it bootstraps (SPEC.md)")
    team_pool_min: int = documented(
        0, "beyond the paper: K > 0 makes the N agents a pool; each episode a team of m ~ U{K..N} of "
           "them, drawn at random, plays, and the others sit out (no push, no memory, no update; with "
           "parameter_sharing the one network takes the mean gradient of the members who played); "
           "0: all N play every episode [paper]")
    pool_slot_index: bool = documented(
        False, "beyond the paper: with team_pool_min and sensor.observe_agent_index, each member of a "
               "drawn team reads its slot in that team (0..m-1, in the order drawn), as a distilled or "
               "TorchRL pool network does (training.distill); off: member i reads i, its network's "
               "number")
    init_from: str = documented(
        "", "beyond the paper: a directory of runs n{N}_s{seed} whose networks.pt starts each run's "
            "networks (RL fine-tuning, e.g. of a distilled pool), a relative path read from --out "
            "(../distilled beside it), so runs and their source move together; the networks' shape "
            "must be this run's; empty: fresh weights (dqn.init)")
    checkpoint_every: int = documented(100, "episodes of a run between its checkpoints (and one at the end)")
    record_every: int = documented(0, "save every K-th episode of each run as a recording "
                                 "(recordings/episode_NNNNN.npz, for boxpush render --recording); 0: none")
    dqn: DQNConfig = field(default_factory=DQNConfig)

    def __post_init__(self) -> None:
        if self.physics not in PHYSICS:
            raise ValueError(f"physics: expected one of {PHYSICS}, got {self.physics!r}")
        if not isinstance(self.scenario, Scenario):
            object.__setattr__(self, "scenario", load_scenario(self.scenario))
        for name in ("parameter_sharing", "truncation_terminal", "pool_slot_index"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if self.physics == "pymunk" and self.scenario.agents.size > 0:
            raise ValueError("scenario agents.size: agent bodies exist on the kinematic backend only; "
                             "use physics 'kinematic' or a scenario without agent bodies")
        for name in ("agents", "episodes", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        if (isinstance(self.team_pool_min, bool) or not isinstance(self.team_pool_min, int)
                or not 0 <= self.team_pool_min <= self.agents):
            raise ValueError(f"team_pool_min: expected an integer in 0..agents ({self.agents}), "
                             f"got {self.team_pool_min!r}")
        if self.pool_slot_index and self.team_pool_min == 0:
            raise ValueError("pool_slot_index: expected a team pool (team_pool_min > 0), whose members "
                             "read their slot in the drawn team")
        if not isinstance(self.init_from, str):
            raise ValueError(f"init_from: expected a directory path (a string), got {self.init_from!r}")
        if self.init_from and self.parameter_sharing:
            raise ValueError("init_from: expected independent networks (parameter_sharing false): a "
                             "shared network starts from one set of weights")
        if self.agents > MAX_TEAM_SIZE:
            raise ValueError(f"agents: expected a team size in 1..{MAX_TEAM_SIZE}, got {self.agents}")
        if self.episodes > MAX_EPISODES:
            raise ValueError(f"episodes: expected an integer in 1..{MAX_EPISODES}, got {self.episodes}")
        if isinstance(self.record_every, bool) or not isinstance(self.record_every, int) or (
                self.record_every < 0):
            raise ValueError(f"record_every: expected an integer >= 0, got {self.record_every!r}")
        if not isinstance(self.dqn, DQNConfig):
            raise ValueError(f"dqn: expected a DQNConfig, got {self.dqn!r}")
        self.resolved_dqn()  # update_kernel "numba" for a learner the fused kernel does not compute

    def fused_kernel_misfits(self) -> list[str]:
        """The settings of this config that the fused kernel (agents.numba_update) does not
        compute: it trains a dueling network of 16 hidden units per agent or per team (parameter
        sharing), on any of the sensor's inputs, with eq. (3)'s max target.
        The same rule as agents.net_shape.fused_kernel_refusal, in settings; StackedDQN checks
        the latter."""
        return [name for name, fine in (("dqn.double_dqn", not self.dqn.double_dqn),
                                        ("dqn.hidden", self.dqn.hidden == FUSED_HIDDEN)) if not fine]

    def resolved_dqn(self) -> DQNConfig:
        """`dqn` with the update kernel the runs train with: "auto" (the default) is "numba", the
        fused kernel, where it computes the learner (`fused_kernel_misfits` finds nothing) and
        "torch" otherwise; "numba" where it cannot is a ValueError naming the setting.
        config.json records this kernel (TrainConfig.learning_dict)."""
        kernel, misfits = self.dqn.update_kernel, None
        if kernel != "torch":
            misfits = self.fused_kernel_misfits()
        if kernel == "numba" and misfits:
            raise ValueError(f"dqn.update_kernel: 'numba' is compiled for the paper's learner (a "
                             f"dueling network of {FUSED_HIDDEN} hidden units, eq. (3) targets), which "
                             f"{misfits[0]} changes; use update_kernel 'torch' or 'auto'")
        if kernel == "auto":
            kernel = "torch" if misfits else "numba"
        return self.dqn if kernel == self.dqn.update_kernel else replace(self.dqn, update_kernel=kernel)

    def to_dict(self) -> dict:
        """The settings as plain data, the scenario as its resolved table (no name or description:
        what the results depend on)."""
        data = asdict(replace(self, scenario="paper"))
        data["scenario"] = scenario_table(self.scenario)
        return data

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """The config of `to_dict()`'s output; a ValueError naming unknown or bad fields. A
        learner setting of DQN_SETTINGS_SINCE_V1 left out reads as its value there, as
        `learning_dict` leaves it out: a config.json without update_kernel is a torch run."""
        if not isinstance(data, dict) or not isinstance(data.get("dqn", {}), dict):
            raise ValueError(f"expected an object of settings with an object 'dqn', got {data!r}")
        data = dict(data)
        dqn_data = data.pop("dqn", {})
        legacy = {key: data.pop(key) for key in LEGACY_ENV_SETTINGS if key in data}
        if legacy:
            if "scenario" in data:
                raise ValueError(f"setting(s) {sorted(legacy)} belong to the scenario; give them in it")
            data["scenario"] = legacy_scenario(legacy)
        elif isinstance(data.get("scenario"), dict):
            data["scenario"] = named_as_shipped(scenario_from_dict({**data["scenario"], "name": "custom"}))
        unknown = (sorted(set(data) - {f.name for f in fields(cls)})
                   + sorted(f"dqn.{k}" for k in set(dqn_data) - {f.name for f in fields(DQNConfig)}))
        if unknown:
            raise ValueError(f"unknown setting(s) {unknown}")
        return cls(**data, dqn=DQNConfig(**{**DQN_SETTINGS_SINCE_V1, **dqn_data}))

    def learning_dict(self) -> dict:
        """The settings a run's results depend on (not how often it checkpoints), with the
        update kernel resolved (`resolved_dqn`)."""
        data = replace(self, dqn=self.resolved_dqn()).to_dict()
        data.pop("checkpoint_every")
        data.pop("record_every")
        # Learner settings added after runs were committed are left out at their defaults, so
        # those runs' config.json still match.
        for name in SETTINGS_SINCE_V1:
            if data[name] == getattr(TrainConfig, name):
                data.pop(name)
        for name, default in DQN_SETTINGS_SINCE_V1.items():
            if data["dqn"][name] == default:
                data["dqn"].pop(name)
        return data

SETTINGS_SINCE_V1 = ("parameter_sharing", "truncation_terminal", "team_pool_min", "pool_slot_index",
                     "init_from")
# The env settings of config.json files from before scenarios (they are scenario fields now),
# with the paper's values: `legacy_scenario` reads them into the scenario they describe.
LEGACY_ENV_SETTINGS = {"on_contact": "terminate", "angle_encoding": "paper", "momentum": "none",
                       "observe_velocity": False, "obstacle_offset": 0.0, "walls_sensed": True,
                       "agent_size": 0.0}


def scenario_table(scenario: Scenario) -> dict:
    """A scenario's resolved table without its name and description: the world a run's results
    depend on, as config.json records it."""
    table = scenario.to_dict()
    table.pop("name")
    table.pop("description")
    return table


def capped(scenario: Scenario, max_steps: int | None) -> Scenario:
    """`scenario` with its episodes cut at `max_steps` steps (a timeout is no success: only the
    goal is); None: `scenario` as it is. The scenario's own rule bounds the value."""
    if max_steps is None:
        return scenario
    return scenario.overlay({"episode": {"max_steps": max_steps}}, name=scenario.name)


def legacy_scenario(settings: dict) -> Scenario:
    """The scenario of a pre-scenario config.json's env settings: the paper's with those laid
    over it (momentum "viscous" -> momentum.model, obstacle_offset -> the obstacle's y, ...)."""
    values = {**LEGACY_ENV_SETTINGS, **settings}
    paper = load_scenario("paper")
    spot = paper.obstacles[0]
    offset = values["obstacle_offset"]
    if isinstance(offset, bool) or not isinstance(offset, (int, float)):
        raise ValueError(f"obstacle_offset: expected a number of px, got {offset!r}")
    scenario = paper.overlay({
        "contact": {"on_contact": values["on_contact"]},
        "sensor": {"angle_encoding": values["angle_encoding"], "observe_velocity": values["observe_velocity"],
                   "walls_sensed": values["walls_sensed"]},
        "momentum": {"model": values["momentum"]},
        "agents": {"size": values["agent_size"]},
        "obstacle": [{"x": spot.x, "y": spot.y + offset, "radius": spot.radius}],
    }, name="legacy")
    return named_as_shipped(scenario)  # momentum_viscous, obstacle_off_40, ... where it is one


_TYPES = {"int": int, "float": float, "str": str, "bool": bool}
_CHOICES = {"physics": PHYSICS, "init": INITS, "update_kernel": UPDATE_KERNELS,
            "target_update_unit": TARGET_UPDATE_UNITS}


def add_config_flags(parser: argparse.ArgumentParser, cls: type = TrainConfig) -> None:
    """One flag per config field, nested dataclasses flattened (their names do not clash)."""
    defaults = cls()
    if cls is TrainConfig:
        parser.add_argument("--learner", default=None, metavar="NAME|PATH",
                            help="a learner reading (agents/learners/NAME.toml: double_dqn, "
                                 "parameter_sharing, team_pool, ...) laid under the flags given")
    for f in fields(cls):
        value = getattr(defaults, f.name)
        if f.name == "scenario":  # a name or a path, read by load_scenario
            parser.add_argument("--scenario", default="paper", metavar="NAME|PATH",
                                help=f"{f.metadata.get('help', '')} (default paper)")
            continue
        if is_dataclass(value):
            group = parser.add_argument_group(f"{f.name} ({type(value).__name__})")
            add_config_flags(group, type(value))
            continue
        kind = _TYPES[f.type if isinstance(f.type, str) else f.type.__name__]
        if kind is bool:  # --observe-velocity / --no-observe-velocity
            parser.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, default=value,
                                action=argparse.BooleanOptionalAction,
                                help=f"{f.metadata.get('help', '')} (default {value})")
            continue
        shown = f"{value:g}" if isinstance(value, float) and not math.isclose(value, 0.0) else value
        parser.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, type=kind, default=value,
                            choices=_CHOICES.get(f.name),
                            metavar=None if f.name in _CHOICES else kind.__name__.upper(),
                            help=f"{f.metadata.get('help', '')} (default {shown})")


def config_from_args(args: argparse.Namespace, cls: type = TrainConfig) -> object:
    """The config whose fields are the parsed flags of `add_config_flags`; with --learner, the
    learner file's settings where the flag was left at its default."""
    values = {}
    for f in fields(cls):
        default = getattr(cls(), f.name)
        nested = is_dataclass(default) and f.name != "scenario"
        values[f.name] = config_from_args(args, type(default)) if nested else getattr(args, f.name)
    config = cls(**values)
    learner = getattr(args, "learner", None) if cls is TrainConfig else None
    if learner is not None:
        settings = read_learner(learner)
        dqn = {k: v for k, v in settings.pop("dqn").items()
               if getattr(config.dqn, k) == getattr(DQNConfig(), k)}
        top = {k: v for k, v in settings.items() if getattr(config, k) == getattr(TrainConfig(), k)}
        config = replace(config, **top, dqn=replace(config.dqn, **dqn))
    return config


def parse_seeds(text: str) -> list[int]:
    """'3' -> [3]; '0-9' -> [0..9]; '0,2,5-7' -> [0, 2, 5, 6, 7]; at most MAX_SEEDS seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            first, last = -1, -1
        if first < 0 or last < first or last > MAX_SEED:
            raise ValueError(f"seeds: expected seeds in 0..{MAX_SEED} like '3', '0-9' or '0,2,5-7', "
                             f"got {text!r}")
        if len(seeds) + last - first + 1 > MAX_SEEDS:  # before the list is built
            raise ValueError(f"seeds: expected at most {MAX_SEEDS} seeds, got {text!r}")
        seeds.extend(range(first, last + 1))
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: a seed repeats in {text!r}")
    return seeds


def settings_table(cls: type, table: dict, where: str, noun: str = "key(s)"):
    """A settings dataclass `cls` from a recipe's table: a ValueError naming `where` and the
    unknown keys, or the field the dataclass refuses."""
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ValueError(f"{where}: unknown {noun} {unknown}; expected some of {sorted(known)}")
    try:
        return cls(**table)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def config_from_settings(settings: dict, agents: int, episodes: int, where: str) -> TrainConfig:
    """The one TrainConfig of a study variant or a scaling recipe: the defaults with `settings` (any
    flag of `boxpush train`; DQNConfig fields flat, `double_dqn = true`, or under `dqn`; a
    `learner` overlay, training.learners, under them). `episodes` in settings overrides `episodes`;
    a bad setting is a ValueError starting with `where`."""
    train_fields = {f.name for f in fields(TrainConfig)} - {"dqn", "agents"}
    dqn_fields = {f.name for f in fields(DQNConfig)}
    top, dqn = {"agents": agents, "episodes": episodes}, {}
    settings = dict(settings)
    if "learner" in settings:  # a learner overlay (training.learners) under the settings given
        try:
            learner = read_learner(settings.pop("learner"))
        except ValueError as err:
            raise ValueError(f"{where}: settings: {err}") from None
        dqn.update(learner.pop("dqn"))
        top.update(learner)
    for key, value in settings.items():
        if key == "dqn" and isinstance(value, dict):
            dqn.update(value)
        elif key in train_fields:
            top[key] = value
        elif key in dqn_fields:
            dqn[key] = value
        else:
            raise ValueError(f"{where}: settings: unknown field {key!r}; expected a field "
                             f"of TrainConfig ({sorted(train_fields)}) or DQNConfig ({sorted(dqn_fields)})")
    try:
        return TrainConfig(**top, dqn=DQNConfig(**dqn))
    except TypeError as err:
        raise ValueError(f"{where}: settings: {err}") from None
    except ValueError as err:
        raise ValueError(f"{where}: settings: {err}") from None
