"""The training config, and the command-line flags generated from it.

Every field of `TrainConfig` and of its `DQNConfig` becomes one flag
(`learning_rate` -> `--learning-rate`) with the field's default and help
text, so `train.py --help` documents every setting and there is one source
of truth for each.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass

from agents.dqn_config import DQN_SETTINGS_SINCE_V1, INITS, UPDATE_KERNELS, DQNConfig, documented
from sim.batched import MAX_TEAM_SIZE
from sim.dynamics import MOMENTUM, ON_CONTACT
from sim.layout import Layout
from sim.sensors import ANGLE_ENCODINGS

PHYSICS = ("kinematic", "pymunk")
CONFIG_VERSION = 1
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
    on_contact: str = documented(
        "terminate", "what a contact does: terminate the episode [paper] or continue")
    angle_encoding: str = documented("paper", "s9 as the paper's theta/180 - 1, or sincos (10 numbers)")
    momentum: str = documented("none", "ground friction: none (at rest between steps [paper]), viscous or "
                                  "coulomb (the box glides on; docs/momentum.md)")
    observe_velocity: bool = documented(False, "append the box's velocity (3 numbers in (-1, 1)) to "
                                          "the agents' observation")
    parameter_sharing: bool = documented(
        False, "one network per team, trained on every agent's minibatch, each agent exploring on "
               "its own; off: every agent its own network [paper]")
    truncation_terminal: bool = documented(
        False, "store a 500-step truncation as terminal (no bootstrap); off: it bootstraps (SPEC.md)")
    obstacle_offset: float = documented(
        0.0, "[px] the obstacle moved this far along +y off the start-goal line (layout.obstacle_y)")
    walls_sensed: bool = documented(True, "walls set sector bits s1..s8 [assumed]; off: only the obstacle")
    agent_size: float = documented(
        0.0, "[px] agents as squares of this side outside their contact points, queueing outwards; "
             "an agent touching the obstacle or a wall is a collision (kinematic; 0: points [paper])")
    team_pool_min: int = documented(
        0, "beyond the paper: K > 0 makes the N agents a pool; each episode a team of m ~ U{K..N} of "
           "them, drawn at random, plays, and the others sit out (no push, no memory, no update); 0: "
           "all N play every episode [paper]")
    checkpoint_every: int = documented(100, "episodes of a run between its checkpoints (and one at the end)")
    record_every: int = documented(0, "save every K-th episode of each run as a recording "
                                 "(recordings/episode_NNNNN.npz, for boxpush render --recording); 0: none")
    dqn: DQNConfig = field(default_factory=DQNConfig)

    def __post_init__(self) -> None:
        if self.physics not in PHYSICS:
            raise ValueError(f"physics: expected one of {PHYSICS}, got {self.physics!r}")
        if self.on_contact not in ON_CONTACT:
            raise ValueError(f"on_contact: expected one of {ON_CONTACT}, got {self.on_contact!r}")
        if self.momentum not in MOMENTUM:
            raise ValueError(f"momentum: expected one of {MOMENTUM}, got {self.momentum!r}")
        for name in ("observe_velocity", "parameter_sharing", "truncation_terminal", "walls_sensed"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if (isinstance(self.obstacle_offset, bool) or not isinstance(self.obstacle_offset, (int, float))
                or not -240.0 <= self.obstacle_offset <= 240.0):
            raise ValueError(f"obstacle_offset: expected a number of px in [-240, 240] (inside the "
                             f"arena), got {self.obstacle_offset!r}")
        if (isinstance(self.agent_size, bool) or not isinstance(self.agent_size, (int, float))
                or not 0.0 <= self.agent_size <= 100.0):
            raise ValueError(f"agent_size: expected a number of px in [0, 100], got {self.agent_size!r}")
        if self.angle_encoding not in ANGLE_ENCODINGS:
            raise ValueError(f"angle_encoding: expected one of {ANGLE_ENCODINGS}, "
                             f"got {self.angle_encoding!r}")
        for name in ("agents", "episodes", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
        if (isinstance(self.team_pool_min, bool) or not isinstance(self.team_pool_min, int)
                or not 0 <= self.team_pool_min <= self.agents):
            raise ValueError(f"team_pool_min: expected an integer in 0..agents ({self.agents}), "
                             f"got {self.team_pool_min!r}")
        if self.team_pool_min and self.parameter_sharing:
            raise ValueError("team_pool_min: a team pool trains each member on its own episodes; "
                             "it cannot be combined with parameter_sharing")
        if self.agents > MAX_TEAM_SIZE:
            raise ValueError(f"agents: expected a team size in 1..{MAX_TEAM_SIZE}, got {self.agents}")
        if self.episodes > MAX_EPISODES:
            raise ValueError(f"episodes: expected an integer in 1..{MAX_EPISODES}, got {self.episodes}")
        if isinstance(self.record_every, bool) or not isinstance(self.record_every, int) or (
                self.record_every < 0):
            raise ValueError(f"record_every: expected an integer >= 0, got {self.record_every!r}")
        if not isinstance(self.dqn, DQNConfig):
            raise ValueError(f"dqn: expected a DQNConfig, got {self.dqn!r}")
        if self.dqn.update_kernel == "numba":  # agents.numba_update: one network per agent, 9 inputs
            for name, fine in (("parameter_sharing", not self.parameter_sharing),
                               ("angle_encoding", self.angle_encoding == "paper"),
                               ("observe_velocity", not self.observe_velocity),
                               ("dqn.double_dqn", not self.dqn.double_dqn),
                               ("dqn.hidden", self.dqn.hidden == 16)):
                if not fine:
                    raise ValueError(f"dqn.update_kernel: 'numba' is compiled for the paper's learner "
                                     f"(one 9 -> 16 -> 7 network per agent, eq. (3) targets), which "
                                     f"{name} changes; use update_kernel 'torch'")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """The config of `to_dict()`'s output; a ValueError naming unknown or bad fields."""
        if not isinstance(data, dict) or not isinstance(data.get("dqn", {}), dict):
            raise ValueError(f"expected an object of settings with an object 'dqn', got {data!r}")
        data = dict(data)
        dqn_data = data.pop("dqn", {})
        unknown = (sorted(set(data) - {f.name for f in fields(cls)})
                   + sorted(f"dqn.{k}" for k in set(dqn_data) - {f.name for f in fields(DQNConfig)}))
        if unknown:
            raise ValueError(f"unknown setting(s) {unknown}")
        return cls(**data, dqn=DQNConfig(**dqn_data))

    def learning_dict(self) -> dict:
        """The settings a run's results depend on (not how often it checkpoints)."""
        data = self.to_dict()
        data.pop("checkpoint_every")
        data.pop("record_every")
        # Settings added after runs were committed are left out at their
        # defaults, so those runs' config.json still match (and read back as
        # momentum "none", which is how they were trained).
        for name in ENV_SETTINGS_SINCE_V1:
            if data[name] == getattr(TrainConfig, name):
                data.pop(name)
        for name, default in DQN_SETTINGS_SINCE_V1.items():
            if data["dqn"][name] == default:
                data["dqn"].pop(name)
        return data

    def env_options(self) -> dict:
        """The keyword arguments of `BatchedBoxPushing` that this config sets (besides the team)."""
        return {"physics": self.physics, "on_contact": self.on_contact,
                "angle_encoding": self.angle_encoding, "momentum": self.momentum,
                "observe_velocity": self.observe_velocity,
                "obstacle_y": Layout.obstacle_y + self.obstacle_offset,
                "walls_sensed": self.walls_sensed, "agent_size": float(self.agent_size)}


ENV_SETTINGS_SINCE_V1 = ("momentum", "observe_velocity", "parameter_sharing", "truncation_terminal",
                         "obstacle_offset", "walls_sensed", "agent_size", "team_pool_min")
_TYPES = {"int": int, "float": float, "str": str, "bool": bool}
_CHOICES = {"physics": PHYSICS, "on_contact": ON_CONTACT, "angle_encoding": ANGLE_ENCODINGS,
            "momentum": MOMENTUM, "init": INITS, "update_kernel": UPDATE_KERNELS}


def add_config_flags(parser: argparse.ArgumentParser, cls: type = TrainConfig) -> None:
    """One flag per config field, nested dataclasses flattened (their names do not clash)."""
    defaults = cls()
    for f in fields(cls):
        value = getattr(defaults, f.name)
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
    """The config whose fields are the parsed flags of `add_config_flags`."""
    values = {}
    for f in fields(cls):
        default = getattr(cls(), f.name)
        nested = is_dataclass(default)
        values[f.name] = config_from_args(args, type(default)) if nested else getattr(args, f.name)
    return cls(**values)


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
