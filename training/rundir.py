"""A run directory `n{N}_s{seed}/`: its files, its stored config, the world it was trained in, and
the checks that it is complete and what it says it is.

Every module that reads a run reads it through these functions, so each question (which runs a
sweep directory holds, which scenario a run was trained in, whether its networks are its team
size's) is answered once. The trainer writes `config.json` when a run starts (`version`, `seed`,
`n_agents`, `config`: the settings its results depend on,
`TrainConfig.learning_dict()`, and `checkpoint_every`). Resume and sweep
read it back before any work; every way it can be wrong (unreadable, not
JSON, not an object, another version, seed, team size or setting) is a
ValueError that names the file and the field.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import replace
from pathlib import Path

import torch

from agents.net_shape import NetShape
from agents.policy import NETWORKS_FILE, NETWORKS_KIND, load_networks
from sim.atomic import write_bytes
from sim.scenario import Scenario
from training.config import CONFIG_VERSION, TrainConfig

CONFIG = "config.json"
METRICS = "metrics.csv"
RUN_NAME = re.compile(r"^n(\d+)_s(\d+)$")


def run_config_bytes(config: TrainConfig, seed: int, n_agents: int) -> bytes:
    """config.json's bytes for a run of `config` with seed `seed` and `n_agents` networks."""
    info = {"version": CONFIG_VERSION, "seed": seed, "n_agents": n_agents,
            "scenario_name": config.scenario.name,
            "config": config.learning_dict(), "checkpoint_every": config.checkpoint_every}
    return (json.dumps(info, indent=2) + "\n").encode()


def torch_bytes(obj: object) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def write_networks(out: Path, scenario: Scenario, seed: int, shape: NetShape, params: torch.Tensor,
                   team_sizes: tuple[int, int]) -> None:
    """networks.pt in the trainer's format (agents.policy reads it), each network reading its
    agent's index, and a config.json naming the world, so `boxpush evaluate` and `render` play a
    run trained another way (distilled, TorchRL) like a trained DQN run."""
    out.mkdir(parents=True, exist_ok=True)
    base = TrainConfig()
    config = replace(base, agents=params.shape[0], scenario=scenario,
                     dqn=replace(base.dqn, hidden=shape.hidden))
    write_bytes(out / CONFIG, run_config_bytes(config, seed, params.shape[0]))
    data = {"kind": NETWORKS_KIND, "version": CONFIG_VERSION, "n_agents": params.shape[0], "seed": seed,
            "obs_size": shape.obs_size, "hidden": shape.hidden, "n_actions": shape.n_actions,
            "angle_encoding": scenario.sensor.angle_encoding, "params": params.clone(),
            "agent_index": scenario.sensor.observe_agent_index, "team_sizes": list(team_sizes)}
    write_bytes(out / NETWORKS_FILE, torch_bytes(data))


def arena_mismatch(trained: Scenario, scenario: Scenario) -> str | None:
    """Why networks that read the box's pose (sensor.observe_pose), trained in `trained`, cannot
    play in `scenario`: another arena's size or goal, which the pose is read against; None where
    they can (held-out layouts of their own arena, or networks without the pose)."""
    if not trained.sensor.observe_pose:
        return None
    for name, ours, theirs in (("arena.width", trained.arena.width, scenario.arena.width),
                               ("arena.height", trained.arena.height, scenario.arena.height),
                               ("goal", trained.goal, scenario.goal)):
        if ours != theirs:
            return (f"{name}: the networks read the pose in the arena of {trained.name!r} ({ours}), "
                    f"not {scenario.name!r}'s ({theirs}); play them in their own arena")
    return None


def run_dir(out_dir: Path | str, n_agents: int, seed: int) -> Path:
    return Path(out_dir) / f"n{n_agents}_s{seed}"


def discover_runs(sweep_dir: str | Path, needs: str = METRICS) -> dict[int, list[Path]]:
    """{team size: run dirs sorted by seed} for every `n{N}_s{seed}` holding the file `needs`."""
    found: dict[int, list[tuple[int, Path]]] = {}
    for path in sorted(Path(sweep_dir).iterdir()):
        match = RUN_NAME.match(path.name)
        if match and (path / needs).is_file():
            found.setdefault(int(match[1]), []).append((int(match[2]), path))
    return {n: [p for _, p in sorted(runs)] for n, runs in sorted(found.items())}


def trained_config(run: str | Path) -> TrainConfig:
    """The TrainConfig a run was trained with, from its config.json; the defaults (the paper's
    kinematic world) for a run without one, as the committed networks of the first sweeps are."""
    path = Path(run) / CONFIG
    return read_train_config(path) if path.exists() else TrainConfig()


def runs_scenario(runs: list[Path]) -> Scenario:
    """The scenario the runs were trained in; a ValueError naming the runs if they disagree."""
    found = {run: trained_config(run).scenario for run in runs}
    first = found[runs[0]]
    for run, scenario in found.items():
        if scenario != first:
            raise ValueError(f"runs: {run} was trained in scenario {scenario.name!r}, but {runs[0]} in "
                             f"{first.name!r} (another world); evaluate runs of one scenario together")
    return first


def check_finished_runs(out: Path, base: TrainConfig, team_sizes: list[int], seeds: list[int],
                        what: str) -> None:
    """A ValueError unless `out` holds a finished run of `base`'s settings for every team size and
    seed (`what` names them in the message). A run may be longer than `base.episodes`: a run
    trained on until epsilon annealed keeps its own length."""
    missing = []
    for n in team_sizes:
        for seed in seeds:
            d = run_dir(out, n, seed)
            if not (d / NETWORKS_FILE).exists() or not (d / CONFIG).exists():
                missing.append((n, seed))
                continue
            episodes = read_run_config(d / CONFIG)["config"]["episodes"]
            check_run_config(d / CONFIG, replace(base, agents=n, episodes=episodes), seed)
    if missing:
        raise ValueError(f"--networks: {out} lacks finished runs (team size, seed) {missing} of {what}")


def check_networks(runs: dict[int, list[Path]]) -> None:
    """Every run's networks.pt can be read and holds as many networks as its name n{N}_s{seed} says,
    and the config.json of the runs of one size can be read and agree on the scenario."""
    for n, paths in runs.items():
        for run in paths:
            nets = load_networks(run)
            if nets.n_agents != n:
                raise ValueError(f"sweep_dir: {run / NETWORKS_FILE} holds {nets.n_agents} agents' "
                                 f"networks, but its directory name {run.name} says {n}")
        runs_scenario(paths)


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
