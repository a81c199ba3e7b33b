"""`boxpush ablate` and the variant settings it adds.

The tiny study (a train variant, an eval-only variant, a declared but not
implemented one; team sizes 3 and 4; one seed; 30 episodes) runs end to
end once per module; killed midway, it resumes without retraining the runs
that had finished. Each new setting is checked against a hand-computed
case or an independent path (`boxpush evaluate`, the stored replay).
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.dqn import NetShape, init_params, td_targets
from agents.dqn_config import DQNConfig
from sim.batched import BatchedBoxPushing
from sim.scenario import load_scenario
from training import trainer
from training.cli import main
from training.config import TrainConfig
from training.rundir import check_finished_runs
from training.studies.ablate import load_study, parse_study, train_config
from training.studies.transfer import EvalOptions, non_greedy_noise, team_members
from training.trainer import train_runs

ROOT = Path(__file__).resolve().parent.parent
TINY = """
name = "tiny"
team_sizes = [3, 4]
noises = [0.0, 0.1]
eval_episodes = 20

[[variant]]
name = "baseline"
kind = "train"
hypothesis = "SPEC as today."

[[variant]]
name = "fresh"
kind = "eval"
based_on = "baseline"
hypothesis = "Extra members run fresh networks."
eval = { extra_members = "fresh" }

[[variant]]
name = "bodies"
kind = "train"
status = "not_implemented"
hypothesis = "Not built."
"""
ARGS = ["--seeds", "0", "--episodes", "30"]


def read_rows(path: Path) -> list[dict]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny study, run once through the CLI: (study file, its directory)."""
    base = tmp_path_factory.mktemp("ablate")
    study = base / "tiny.toml"
    study.write_text(TINY)
    assert main(["ablate", str(study), "--out", str(base / "out"), *ARGS]) == 0
    return study, base / "out"


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_tiny_study_rows_are_the_transfer_cells(tiny):
    """Each row's diag / down / up are the cells of its transfer.csv (sizes 3, 4: down is the
    cell 4 -> 3, up 3 -> 4), and greedy_seeds counts the same-size runs that succeed at noise 0."""
    _, out = tiny
    rows = {r["variant"]: r for r in read_rows(out / "ablations.csv")}
    assert list(rows) == ["baseline", "fresh", "bodies"]
    for name, table in (("baseline", "default"), ("fresh", "fresh")):
        cells = {(int(c["train_agents"]), int(c["run_agents"]), float(c["noise"])): float(c["success"])
                 for c in read_rows(out / "tables" / "baseline" / table / "transfer.csv")}
        assert len(cells) == 8
        row = rows[name]
        for noise, key in ((0.0, "0"), (0.1, "10")):
            assert float(row[f"diag_{key}"]) == pytest.approx((cells[3, 3, noise] + cells[4, 4, noise]) / 2)
            assert float(row[f"down_{key}"]) == pytest.approx(cells[4, 3, noise])
            assert float(row[f"up_{key}"]) == pytest.approx(cells[3, 4, noise])
        assert row["diag_30"] == "" and row["seeds"] == "1" and row["episodes"] == "30"
        won = sum(cells[n, n, 0.0] > 0.5 for n in (3, 4))
        assert row["greedy_seeds"] == f"{won}/2"
    # 30 episodes leave epsilon near its start: the row says so.
    last = [float(read_rows(out / "runs" / "baseline" / f"n{n}_s0" / "metrics.csv")[-1]["epsilon"])
            for n in (3, 4)]
    assert float(rows["baseline"]["final_epsilon"]) == pytest.approx(max(last), abs=1e-4)
    assert float(rows["baseline"]["final_epsilon"]) > 0.9
    assert rows["bodies"]["status"] == "not_implemented" and rows["bodies"]["diag_10"] == ""
    report = (out / "REPORT.md").read_text()
    assert "**paper**" in report and "not implemented" in report and "transfer_fresh.png" in report
    assert (out / "figures" / "transfer_baseline.png").stat().st_size > 1000
    inter = read_rows(out / "interactions.csv")
    assert [(r["train_variant"], r["eval_variant"]) for r in inter] == [("baseline", "default"),
                                                                      ("baseline", "fresh")]
    assert inter[1]["up"] == rows["fresh"]["up_10"]


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_the_default_table_is_what_boxpush_evaluate_gives(tiny, tmp_path):
    """`boxpush evaluate` on the variant's runs reproduces its table bit for bit."""
    _, out = tiny
    assert main(["evaluate", str(out / "runs" / "baseline"), "--run-agents", "3,4", "--noise", "0,0.1",
                 "--episodes", "20", "--out", str(tmp_path)]) == 0
    ours = (out / "tables" / "baseline" / "default" / "transfer.csv").read_bytes()
    assert (tmp_path / "transfer.csv").read_bytes() == ours


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_tables_played_in_two_processes_are_the_same_bits(tiny, tmp_path):
    """--workers 2 plays the cells in two processes: every table byte for byte as in one."""
    study, out = tiny
    assert main(["ablate", str(study), "--out", str(tmp_path), *ARGS, "--workers", "2",
                 "--networks", f"baseline={out / 'runs' / 'baseline'}"]) == 0
    for table in ("default", "fresh"):
        ours = (tmp_path / "tables" / "baseline" / table / "transfer.csv").read_bytes()
        assert ours == (out / "tables" / "baseline" / table / "transfer.csv").read_bytes()
    assert (tmp_path / "interactions.csv").read_bytes() == (out / "interactions.csv").read_bytes()


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_fresh_extra_members_change_only_the_upper_triangle(tiny):
    """extra_members = fresh touches only M > N: every other cell equals the default's."""
    _, out = tiny
    default = read_rows(out / "tables" / "baseline" / "default" / "transfer.csv")
    fresh = read_rows(out / "tables" / "baseline" / "fresh" / "transfer.csv")
    for a, b in zip(default, fresh):
        if int(a["run_agents"]) <= int(a["train_agents"]):
            assert a == b


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_a_rerun_retrains_and_replays_nothing(tiny, monkeypatch):
    study, out = tiny
    kept = ("networks.pt", "checkpoint.pt", "metrics.csv", "config.json", "transfer.csv", "meta.json")
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.name in kept}
    assert len(before) == 2 * 4 + 2 * 2  # two runs, two tables
    monkeypatch.setattr("training.studies.ablate.train_grid", lambda *a, **k: pytest.fail("retrained"))
    monkeypatch.setattr("training.studies.ablate.evaluate_cell", lambda *a, **k: pytest.fail("replayed"))
    assert main(["ablate", str(study), "--out", str(out), *ARGS]) == 0
    assert {p: p.stat().st_mtime_ns for p in before} == before


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_killed_midway_it_resumes_without_retraining_finished_runs(tiny, tmp_path):
    """SIGKILL once the first run (4 agents, trained first) has its networks; the resumed study
    keeps that run's files untouched and ends with the uninterrupted study's ablations.csv."""
    study, reference = tiny
    out = tmp_path / "out"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    cmd = [sys.executable, "-m", "training.cli", "ablate", str(study), "--out", str(out), *ARGS]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = out / "runs" / "baseline" / "n4_s0" / "networks.pt"
    deadline = time.monotonic() + 120
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert first.exists() and not (out / "ablations.csv").exists()  # killed midway
    kept = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in first.parent.iterdir()}
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    # The kill lands once the first run has its networks; under load the second may finish
    # before it does. Either way the finished runs are skipped, not trained again.
    finished = re.search(r"baseline: (\d+) runs already finished, skipped", done.stdout)
    assert finished and int(finished.group(1)) >= 1, done.stdout
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in kept} == kept
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in read_rows(out / "ablations.csv")]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"}
                     for r in read_rows(reference / "ablations.csv")]


# --- the study file -----------------------------------------------------------------------

def test_the_committed_study_declares_its_18_readings_and_one_late_combination():
    study = load_study(ROOT / "studies" / "paper_readings.toml")
    kinds = {v.name: (v.kind, v.status) for v in study.variants}
    assert len(kinds) == 19  # the 18 declared before results, and one combination added after
    assert [v.name for v in study.variants if v.added_after_results] == ["viscous_off_40"]
    assert study.variant("viscous_off_40").settings == {"scenario": "viscous_off_40"}
    assert [n for n, (_, s) in kinds.items() if s == "not_implemented"] == []
    assert study.variant("agent_bodies").settings == {"scenario": "agent_bodies"}
    assert study.variant("team_pool").settings == {"learner": "team_pool"}
    # Each reading is a file whose settings are those the committed runs recorded as flags.
    viscous_off = load_scenario("viscous_off_40")
    assert viscous_off.momentum.model == "viscous" and viscous_off.obstacles[0].y == 280.0
    assert train_config(study.variant("team_pool"), 4, 5000).team_pool_min == 3
    keras = train_config(study.variant("keras_defaults"), 4, 5000).dqn
    assert (keras.init, keras.learning_starts) == ("glorot", 1000)
    assert {n for n, (k, _) in kinds.items() if k == "eval"} == {
        "noise_non_greedy", "assignment_per_seed", "extra_fresh", "homogeneous"}
    assert all(v.hypothesis for v in study.variants)


@pytest.mark.parametrize("change, message", [
    ({"kind": "both"}, "kind: expected one of"),
    ({"settings": {"momentun": "viscous"}}, "unknown field 'momentun'"),
    ({"settings": {"scenario": "sticky"}}, "scenario: 'sticky' is neither a file nor one of"),
    ({"settings": {"learner": "sticky"}}, "learner: 'sticky' is neither a file nor one of"),
    ({"settings": {"init": "zeros"}}, "dqn.init: expected one of"),
    ({"hypothesis": ""}, "hypothesis: expected one non-empty line"),
    ({"colour": 1}, "unknown key(s) ['colour']"),
    ({"name": "Bad Name"}, "name: expected lower-case"),
])
def test_a_bad_train_variant_is_refused_naming_the_key(change, message):
    variant = {"name": "v", "kind": "train", "hypothesis": "h", **change}
    with pytest.raises(ValueError) as err:
        parse_study({"variant": [variant]})
    assert message in str(err.value)


@pytest.mark.parametrize("change, message", [
    ({"based_on": ""}, "based_on: expected the name of the train variant"),
    ({"based_on": "nothing"}, "based_on 'nothing' is no train variant"),
    ({"based_on": "v", "eval": {"noise": "gaussian"}}, "eval.noise: expected one of"),
    ({"based_on": "v", "eval": {"team": "same"}}, "unknown option(s) ['team']"),
    ({"based_on": "v", "settings": {"scenario": "momentum_viscous"}}, "not settings"),
    ({"based_on": "off"}, "based_on 'off' is not implemented"),
])
def test_a_bad_eval_variant_is_refused_naming_the_key(change, message):
    variants = [{"name": "v", "kind": "train", "hypothesis": "h"},
                {"name": "off", "kind": "train", "hypothesis": "h", "status": "not_implemented"},
                {"name": "e", "kind": "eval", "hypothesis": "h", **change}]
    with pytest.raises(ValueError) as err:
        parse_study({"variant": variants})
    assert message in str(err.value) and "'e'" in str(err.value)


def test_a_study_that_is_not_toml_is_refused_naming_the_file(tmp_path):
    """TOML is the one study format: a .json or .yaml file gets one clear error, no import."""
    for name in ("s.json", "s.yaml"):
        (tmp_path / name).write_text("{}")
        with pytest.raises(ValueError, match=rf"{name}: expected a \.toml file"):
            load_study(tmp_path / name)


def test_cli_errors_are_one_line_rc_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[variant]]\nname = 'x'\n")
    assert main(["ablate", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "kind: expected one of" in err
    good = tmp_path / "tiny.toml"
    good.write_text(TINY)
    assert main(["ablate", str(good), "--out", str(tmp_path / "o"), "--variants", "bodies"]) == 2
    assert "declared not_implemented" in capsys.readouterr().err
    assert main(["ablate", str(good), "--out", str(tmp_path / "o"), "--networks", "fresh=."]) == 2
    assert "--networks: expected TRAIN_VARIANT=DIR" in capsys.readouterr().err
    assert not (tmp_path / "o" / "ablations.csv").exists()


# --- the variant settings -----------------------------------------------------------------

def test_a_config_json_from_before_scenarios_reads_as_the_world_it_was_trained_in():
    """Committed runs' config.json hold the env settings as flags (on_contact, momentum, ...):
    they read as the paper's scenario with those laid over it, and equal the config a new run
    of the same world and learner records (the scenario's content, the resolved kernel)."""
    saved = json.loads((ROOT / "assets/pretrained/kinematic/n3_s0/config.json").read_text())["config"]
    assert "scenario" not in saved and saved["on_contact"] == "terminate"
    old = TrainConfig.from_dict(saved)
    assert old.scenario == load_scenario("paper") and old.dqn.update_kernel == "torch"
    assert old.learning_dict() == TrainConfig(agents=3, dqn=DQNConfig(update_kernel="torch")).learning_dict()
    assert TrainConfig.from_dict(old.learning_dict()) == old  # the new form reads back the same
    assert TrainConfig(agents=3).learning_dict()["dqn"]["update_kernel"] == "numba"  # the default
    momentum = json.loads((ROOT / "assets/pretrained/momentum-viscous/n4_s0/config.json").read_text())
    assert TrainConfig.from_dict(momentum["config"]).scenario.name == "momentum_viscous"
    with pytest.raises(ValueError, match="belong to the scenario"):
        TrainConfig.from_dict({**old.learning_dict(), "momentum": "viscous"})
    changed = TrainConfig(agents=3, scenario="walls_not_sensed",
                          dqn=DQNConfig(double_dqn=True)).learning_dict()
    assert changed["scenario"]["sensor"]["walls_sensed"] is False and changed["dqn"]["double_dqn"] is True
    assert "update_kernel" not in changed["dqn"]  # auto: torch for double DQN, left out as before


def test_double_dqn_target_values_the_online_argmax_with_the_target_net():
    """Hand-computed: obs 1, hidden 1, w1 = 1, b1 = 0, so h = 1 and Q = V + A - mean(A) = w2 + b2.
    Online A = (0, 5, 0, 0, 0, 0) picks a' = 1; target A = (9, 1, 0, 0, 0, 0), V = 0."""
    shape = NetShape(obs_size=1, hidden=1)

    def net(advantages):
        return torch.tensor([[1.0, 0.0, 0.0, *advantages, *([0.0] * 7)]])  # w1, b1, w2 (V, A), b2

    online, target = net([0, 5, 0, 0, 0, 0]), net([9, 1, 0, 0, 0, 0])
    obs, r, term = torch.ones(1, 1, 1), torch.tensor([[2.0]]), torch.zeros(1, 1)
    plain = td_targets(shape, target, r, obs, term, 0.5)
    double = td_targets(shape, target, r, obs, term, 0.5, online_params=online)
    assert plain.item() == pytest.approx(2 + 0.5 * (9 - 10 / 6))
    assert double.item() == pytest.approx(2 + 0.5 * (1 - 10 / 6))
    assert td_targets(shape, target, r, obs, torch.ones(1, 1), 0.5, online_params=online).item() == 2.0


def test_glorot_init_has_zero_biases_and_fills_its_bound():
    shape = NetShape()
    views = shape.views(init_params(shape, torch.Generator().manual_seed(0), 200, "glorot"))
    assert not views["b1"].any() and not views["b2"].any()
    for name, fan_in, fan_out in (("w1", 9, 16), ("w2", 16, 7)):
        bound = math.sqrt(6 / (fan_in + fan_out))
        w = views[name]
        assert w.abs().max() <= bound and w.abs().max() > 0.98 * bound
        assert abs(w.mean().item()) < 0.02 and w.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.05)
    torch_views = shape.views(init_params(shape, torch.Generator().manual_seed(0), 200))
    assert torch_views["b1"].abs().max() > 0.3  # nn.Linear's biases are not zero


def test_truncation_terminal_stores_the_500th_step_as_terminal(tmp_path, monkeypatch):
    stored, ends = [], []
    real_add, real_step = trainer.RunReplay.add, BatchedBoxPushing.step

    def add(rep, runs, obs, act, rew, nxt, term):
        stored.append(term.copy())
        return real_add(rep, runs, obs, act, rew, nxt, term)

    def step(env, actions):
        out = real_step(env, actions)
        ends.append((bool(out.truncated[0]), bool(out.terminated[0])))
        return out

    monkeypatch.setattr(trainer.RunReplay, "add", add)
    monkeypatch.setattr(BatchedBoxPushing, "step", step)
    config = TrainConfig(agents=3, episodes=2, scenario="contact_continue", truncation_terminal=True,
                         dqn=DQNConfig(buffer_size=600))
    train_runs(config, [4], tmp_path, progress=False, loop="python")  # its store, watched
    truncated = [t for t, _ in ends]
    assert sum(truncated) >= 1
    assert [bool(s[0]) for s in stored] == [t or d for t, d in ends]


def sector_bits(scenario, pose) -> np.ndarray:
    """s1..s8 of one pose in `scenario`, through the env's public reset."""
    return BatchedBoxPushing(1, 1, scenario=scenario).reset(pose)[0, :8].astype(bool)


def test_walls_not_sensed_leaves_only_the_obstacle_in_the_sector_bits():
    """The box at (120, 60): the bottom wall (y = 0) lies within 150 px, the obstacle (300, 240)
    does not (255 px); rotated to 0 deg the wall is below, sectors 5 and 6 (225..315 deg)."""
    pose = (120.0, 60.0, 0.0)
    seen = sector_bits("paper", pose)
    assert seen[5] and seen[6]
    assert not sector_bits("walls_not_sensed", pose).any()
    near = (220.0, 240.0, 0.0)  # obstacle 80 px ahead: sector 0 or 7 still sees it
    no_walls = load_scenario("paper").overlay({"arena": {"walls": []}})
    np.testing.assert_array_equal(sector_bits("walls_not_sensed", near), sector_bits(no_walls, near))


def test_a_scenario_overlay_moves_the_obstacle_in_the_trainers_env(tmp_path, monkeypatch):
    made = []
    real = BatchedBoxPushing.__init__

    def init(env, *a, **k):
        real(env, *a, **k)
        made.append(env.scenario)

    monkeypatch.setattr(BatchedBoxPushing, "__init__", init)
    train_runs(TrainConfig(agents=3, episodes=1, scenario="obstacle_off_40"), [0], tmp_path, progress=False)
    spot = made[0].obstacles[0]
    assert (spot.x, spot.y) == (300.0, 280.0) and made[0].sensor.walls_sensed
    saved = json.loads((tmp_path / "n3_s0" / "config.json").read_text())
    assert saved["scenario_name"] == "obstacle_off_40"
    assert saved["config"]["scenario"]["obstacle"][0]["y"] == 280.0  # the content, not only the name
    with pytest.raises(ValueError, match="scenario: 'obstacle_off_999' is neither a file"):
        TrainConfig(scenario="obstacle_off_999")


def test_team_members_per_reading():
    rng = np.random.default_rng(0)
    per_seed = team_members(4, 3, 50, EvalOptions(assignment="per_seed"), rng)
    assert per_seed.shape == (50, 3) and (per_seed == per_seed[0]).all() and len(set(per_seed[0])) == 3
    same = team_members(4, 6, 50, EvalOptions(members="same"), rng)
    assert (same == same[:, :1]).all() and len(set(same[:, 0])) > 1 and same.max() < 4
    fresh = team_members(3, 5, 50, EvalOptions(extra_members="fresh"), rng)
    assert (np.sort(fresh[:, :3], axis=1) == [0, 1, 2]).all() and (fresh[:, 3:] == [3, 4]).all()
    assert (team_members(3, 2, 5, EvalOptions(extra_members="fresh"), rng) < 3).all()


def test_non_greedy_noise_always_deviates_and_uniformly():
    rng = np.random.default_rng(1)
    greedy = np.tile(np.arange(6), (4000, 1))
    noisy = non_greedy_noise(greedy, 1.0, rng)
    assert not (noisy == greedy).any()
    counts = np.array([[np.sum(noisy[:, a] == b) for b in range(6)] for a in range(6)])
    off = counts[~np.eye(6, dtype=bool)]
    assert np.all(np.abs(off - 800) < 120)  # 4000 / 5 each, binomial sd ~ 25
    assert (non_greedy_noise(greedy, 0.0, rng) == greedy).all()


def test_tied_learners_update_as_one_network_on_all_their_minibatches():
    """Parameter sharing: 3 tied learners with minibatches of 8 each move exactly as one learner
    on the 24 transitions together (the mean of 3 means of 8 is the mean of 24)."""
    from agents.dqn import StackedDQN

    shape, cfg = NetShape(), DQNConfig()
    gen = torch.Generator().manual_seed(3)
    one = init_params(shape, gen, 1)
    obs, next_obs = torch.rand(3, 8, 9, generator=gen), torch.rand(3, 8, 9, generator=gen)
    actions = torch.randint(0, 6, (3, 8), generator=gen)
    rewards, terminal = torch.randn(3, 8, generator=gen), (torch.rand(3, 8, generator=gen) < 0.2).float()
    tied = StackedDQN(cfg, shape, one.expand(3, -1), tied=3)
    alone = StackedDQN(cfg, shape, one)
    for _ in range(3):
        tied.update(obs, actions, rewards, next_obs, terminal)
        alone.update(obs.reshape(1, 24, 9), actions.reshape(1, 24), rewards.reshape(1, 24),
                     next_obs.reshape(1, 24, 9), terminal.reshape(1, 24))
    for row in tied.params:
        torch.testing.assert_close(row, alone.params[0], rtol=0, atol=1e-6)
    assert not torch.equal(alone.params[0], one[0])
    with pytest.raises(ValueError, match="tied"):
        StackedDQN(cfg, shape, init_params(shape, gen, 4), tied=3)


def test_parameter_sharing_trains_one_network_per_team(tmp_path):
    from agents.policy import load_networks

    config = TrainConfig(agents=3, episodes=3, parameter_sharing=True, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0], tmp_path, progress=False)
    params = load_networks(tmp_path / "n3_s0").params
    assert torch.equal(params[0], params[1]) and torch.equal(params[0], params[2])
    unshared = TrainConfig(agents=3, episodes=3, dqn=DQNConfig(buffer_size=300))
    train_runs(unshared, [0], tmp_path / "own", progress=False)
    own = load_networks(tmp_path / "own" / "n3_s0").params
    assert not torch.equal(own[0], own[1])


def test_the_papers_triangles_are_its_table_2_cells():
    """Table 2 (noise 10 %), SPEC.md: diagonal 94.2, 99.9, 88.8, 94.6; below it 65.0, 80.6, 90.6,
    99.2, 97.9, 96.0; above it 5.7, 0.0, 0.1, 0.0, 0.1, 0.0."""
    from training.reports.ablate_report import paper_triangles

    diag, down, up = paper_triangles(0.1, [3, 4, 5, 6])
    assert diag == pytest.approx((94.2 + 99.9 + 88.8 + 94.6) / 400)
    assert down == pytest.approx((65.0 + 80.6 + 90.6 + 99.2 + 97.9 + 96.0) / 600)
    assert up == pytest.approx((5.7 + 0.0 + 0.1 + 0.0 + 0.1 + 0.0) / 600)
    assert paper_triangles(0.1, [3, 4]) == pytest.approx((0.9705, 0.65, 0.057))
    assert paper_triangles(0.0, [3, 4]) is None  # the paper has no noise-0 table


@pytest.mark.slow  # the tiny study trains (about 10 s): CI runs it with the slow checks
def test_a_moved_study_directory_resumes_and_no_interactions_writes_no_table(tiny, tmp_path, monkeypatch):
    import shutil

    study, out = tiny
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    (moved / "interactions.csv").unlink()
    monkeypatch.setattr("training.studies.ablate.train_grid", lambda *a, **k: pytest.fail("retrained"))
    monkeypatch.setattr("training.studies.ablate.evaluate_cell", lambda *a, **k: pytest.fail("replayed"))
    assert main(["ablate", str(study), "--out", str(moved), *ARGS, "--no-interactions"]) == 0
    assert not (moved / "interactions.csv").exists()
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in read_rows(moved / "ablations.csv")]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in read_rows(out / "ablations.csv")]
    assert "Readings interact" not in (moved / "REPORT.md").read_text()


def test_networks_of_a_variant_run_longer_are_taken_and_other_settings_refused(tmp_path):
    # A variant run on until epsilon annealed keeps its own length (its row states it).
    coulomb, viscous = "momentum_coulomb", "momentum_viscous"
    train_runs(TrainConfig(agents=3, episodes=3, scenario=coulomb), [0], tmp_path, progress=False)
    check_finished_runs(tmp_path, TrainConfig(episodes=2, scenario=coulomb), [3], [0], "variant coulomb")
    with pytest.raises(ValueError, match="scenario.momentum.model"):
        check_finished_runs(tmp_path, TrainConfig(episodes=2, scenario=viscous), [3], [0], "variant viscous")
    with pytest.raises(ValueError, match=r"lacks finished runs \(team size, seed\) \[\(3, 1\)\]"):
        check_finished_runs(tmp_path, TrainConfig(episodes=2, scenario=coulomb), [3], [0, 1], "variant coulomb")
