"""Learner readings as files: agents/learners/NAME.toml sets learner settings of a run.

A learner overlay holds TrainConfig learner fields (`parameter_sharing`,
`truncation_terminal`, `team_pool_min`) at its top and DQNConfig fields under
`[dqn]`, as a scenario file holds the world's (docs/scenarios.md). `boxpush
train --learner double_dqn` and a study variant's `learner = "double_dqn"`
lay it under the settings given beside it: an explicit setting wins. A run's
config.json records the resolved settings, not the file's name.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import tomllib

from agents.dqn_config import DQNConfig

LEARNER_DIR = Path(__file__).resolve().parent.parent / "agents" / "learners"
# The TrainConfig fields a learner overlay may set: how the agents learn, not the world or the run.
LEARNER_FIELDS = ("parameter_sharing", "truncation_terminal", "team_pool_min")


def shipped_learners() -> list[str]:
    return sorted(p.stem for p in LEARNER_DIR.glob("*.toml"))


def read_learner(name: str) -> dict:
    """{field: value, "dqn": {field: value}} of a learner overlay given by name or .toml path;
    a ValueError naming the file and the unknown field."""
    path = Path(name) if name.endswith(".toml") or "/" in name else LEARNER_DIR / f"{name}.toml"
    if not path.is_file():
        raise ValueError(f"learner: {name!r} is neither a file nor one of {shipped_learners()}")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"learner: {path} cannot be parsed ({err})") from None
    data.pop("description", None)
    dqn = data.pop("dqn", {})
    dqn_fields = {f.name for f in fields(DQNConfig)}
    unknown = sorted(set(data) - set(LEARNER_FIELDS)) + sorted(f"dqn.{k}" for k in set(dqn) - dqn_fields)
    if unknown:
        raise ValueError(f"learner {path}: unknown setting(s) {unknown}; expected some of "
                         f"{list(LEARNER_FIELDS)} and dqn.{{{', '.join(sorted(dqn_fields))}}}")
    return {**data, "dqn": dqn}
