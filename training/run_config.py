"""A run directory's `config.json`: read it, check it, and name what differs from the requested run.

The trainer writes `config.json` when a run starts (`version`, `seed`,
`n_agents`, `config`: the settings its results depend on,
`TrainConfig.learning_dict()`, and `checkpoint_every`). Resume and sweep
read it back before any work; every way it can be wrong (unreadable, not
JSON, not an object, another version, seed, team size or setting) is a
ValueError that names the file and the field.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from training.config import CONFIG_VERSION, TrainConfig


def config_differences(saved: object, wanted: dict, prefix: str = "") -> list[str]:
    """'field (run R vs now W)' for every setting of `wanted` that `saved` lacks or holds
    otherwise; nested settings are named with dots (`dqn.learning_rate`)."""
    saved = saved if isinstance(saved, dict) else {}
    found = []
    for key in sorted(set(saved) | set(wanted)):
        ours, theirs = saved.get(key), wanted.get(key)
        if isinstance(ours, dict) and isinstance(theirs, dict):
            found += config_differences(ours, theirs, f"{prefix}{key}.")
        elif ours != theirs:
            found.append(f"{prefix}{key} (run {ours!r} vs now {theirs!r})")
    return found


def read_run_config(path: Path) -> dict:
    """The parsed `config.json` at `path`, or a ValueError naming the file and what is wrong."""
    try:
        data = json.loads(path.read_text())
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a boxpush config.json (not text)") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err.msg} at line {err.lineno}, "
                         f"column {err.colno}); restore it or use another --out") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object with version, seed, n_agents and config, "
                         f"got a {type(data).__name__}")
    for key in ("version", "seed", "n_agents", "config"):
        if key not in data:
            raise ValueError(f"{path}: field {key!r} is missing")
    return data


def read_train_config(path: Path) -> TrainConfig:
    """The TrainConfig a run at `path` (its config.json) was trained with; a ValueError naming
    the file and the field when a setting is unknown or out of its range."""
    data = read_run_config(path)
    try:
        config = TrainConfig.from_dict(data["config"])
    except ValueError as err:
        raise ValueError(f"{path}: field 'config': {err}") from None
    name = data.get("scenario_name")
    if isinstance(name, str) and name and config.scenario.name == "custom":  # a world of its own file
        config = replace(config, scenario=replace(config.scenario, name=name))
    return config


def check_run_config(path: Path, config: TrainConfig, seed: int, finished: bool = False) -> None:
    """A ValueError naming `path` and the fields, unless the run there is `config` with `seed`.
    A `finished` run asked for with update_kernel "auto" may hold either kernel: auto resolves
    when a run starts (agents.net_shape.resolve_update_kernel, whose rule has grown), and the
    run's config.json records what it resolved to, so a finished run is read back as it is."""
    data = read_run_config(path)
    if finished and config.dqn.update_kernel == "auto" and isinstance(data.get("config"), dict):
        recorded = (data["config"].get("dqn") or {}).get("update_kernel", "torch")
        if recorded in ("torch", "numba"):
            config = replace(config, dqn=replace(config.dqn, update_kernel=recorded))
    expected = {"version": CONFIG_VERSION, "seed": seed, "n_agents": config.agents}
    for key, value in expected.items():
        if data[key] != value:
            raise ValueError(f"{path}: field {key!r} is {data[key]!r}, expected {value!r}")
    if not isinstance(data["config"], dict):
        raise ValueError(f"{path}: field 'config' is a {type(data['config']).__name__}, "
                         "expected an object of settings")
    try:  # a config.json from before scenarios reads as the scenario its env settings describe
        saved = TrainConfig.from_dict(data["config"]).learning_dict()
    except (ValueError, TypeError):
        saved = data["config"]  # named setting by setting below
    differences = config_differences(saved, config.learning_dict())
    if differences:
        # A config.json without update_kernel is a torch run (TrainConfig.from_dict): one from
        # before the fused kernel became the default goes on with --update-kernel torch.
        hint = (" (a config.json without dqn.update_kernel was trained with torch: "
                "--update-kernel torch goes on with it)"
                if any(d.startswith("dqn.update_kernel (run None") for d in differences) else "")
        raise ValueError(f"{path}: the run was trained with other settings: "
                         f"{', '.join(differences)}{hint}; use the same settings or another --out")
