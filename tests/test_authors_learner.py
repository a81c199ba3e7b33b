"""The authors' learner schedule (agents/learners/authors_2019.toml): a late epsilon decay, target
copies counted in learning calls, the N(0, 0.3) init, and runs of it that are exact and resumable."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.dqn import NetShape, init_params
from agents.dqn_config import DQNConfig, epsilon, learning_calls, learns_at
from training import trainer
from training.config import TrainConfig, add_config_flags, config_from_args
from training.learners import read_learner
from training.rundir import run_dir
from training.stats import read_metrics
from training.trainer import train_runs

ROOT = Path(__file__).resolve().parents[1]
# The overlay's learner with a warm-up short enough for a few episodes, and a target copy
# every 7 learning calls (every 35 env steps), so a short run copies many times.
QUICK = dict(learning_starts=100, eps_decay_starts=100, eps_decay_steps=2000, target_update_every=7)


def authors_config(episodes: int = 3, **dqn) -> TrainConfig:
    """TrainConfig of the overlay, as `--learner authors_2019` lays it under explicit settings."""
    settings = read_learner("authors_2019")
    assert set(settings) == {"dqn"}  # learner settings only
    return TrainConfig(agents=3, episodes=episodes, checkpoint_every=2,
                       dqn=DQNConfig(**{**settings["dqn"], **dqn}))


def weights(path: Path) -> torch.Tensor:
    return torch.load(path / "networks.pt", weights_only=True)["params"]


# --- epsilon ----------------------------------------------------------------------------------

def test_epsilon_holds_during_the_warm_up_then_falls_over_its_decay_steps():
    cfg = DQNConfig(eps_decay_starts=2000)  # 1.0 -> 0.005 over 100,000 steps
    steps = np.array([0, 1999, 2000, 2001, 52000, 102000, 200000])
    # By hand: 1 - 0.995 * (t - 2000) / 100000 between 2000 and 102000.
    expected = [1.0, 1.0, 1.0, 1.0 - 0.995e-5, 0.5025, 0.005, 0.005]
    np.testing.assert_allclose(epsilon(cfg, steps), expected, rtol=1e-12, atol=0)
    assert epsilon(cfg, 1999) == 1.0 and epsilon(cfg, 2000) == 1.0 and epsilon(cfg, 2001) < 1.0


def test_no_decay_start_gives_the_committed_runs_epsilon_bits():
    steps = np.arange(0, 130_000, 7)
    old = 1.0 + np.minimum(steps / 100_000, 1.0) * (0.005 - 1.0)  # the schedule before eps_decay_starts
    assert np.array_equal(epsilon(DQNConfig(), steps), old)


# --- the learning schedule and target copies -----------------------------------------------------

def test_learning_calls_count_the_steps_that_learn():
    cfg = DQNConfig(learning_starts=7, train_every=3)
    learns = learns_at(cfg, np.arange(1, 60))
    assert np.flatnonzero(learns)[:4].tolist() == [8, 11, 14, 17]  # steps 9, 12, 15, 18
    assert learning_calls(cfg, np.arange(0, 60)).tolist() == [0] + np.cumsum(learns).tolist()
    authors = DQNConfig(learning_starts=2000, train_every=5)
    assert learning_calls(authors, [1999, 2000, 2004, 2005, 3000]).tolist() == [0, 1, 1, 2, 201]


@pytest.mark.parametrize("unit", ["updates", "steps"])
def test_the_target_is_copied_after_every_kth_learning_call(tmp_path, monkeypatch, unit):
    """learning_starts 7, train_every 3: the run learns after steps 9, 12, 15, ...; a copy every 4
    learning calls comes after steps 18, 30, 42, ..., one every 4 env steps after steps 4, 8, 12, ...
    The target equals the online net exactly where no learning call came since the last copy."""
    seen = []  # (steps, target == online) after every sync
    original = trainer._Lockstep.sync

    def watched(team):
        original(team)
        assert team.net.kernel == "numba"
        if not seen:  # nothing has learned yet: the target is still the authors' init
            assert torch.equal(NetShape().views(team.net.target)["b1"], torch.full((3, 16), 0.1))
        seen.append((int(team.t[0]), torch.equal(team.net.target, team.net.params)))

    monkeypatch.setattr(trainer._Lockstep, "sync", watched)
    config = TrainConfig(agents=3, episodes=3, dqn=DQNConfig(
        buffer_size=100, learning_starts=7, train_every=3, target_update_every=4, target_update_unit=unit,
        init="authors"))
    train_runs(config, [0], tmp_path, progress=False, loop="python")  # the lockstep's sync, watched
    steps, equal = map(np.array, zip(*seen))
    assert steps.tolist() == list(range(1, len(steps) + 1)) and len(steps) > 60
    learned = learns_at(config.dqn, steps)
    copied = (learned & (learning_calls(config.dqn, steps) % 4 == 0) if unit == "updates"
              else steps % 4 == 0)
    # Equal where the last copy (after its step's update) is no older than the last update.
    last_learned = np.maximum.accumulate(np.where(learned, steps, 0))
    last_copied = np.maximum.accumulate(np.where(copied, steps, 0))
    assert equal.tolist() == (last_copied >= last_learned).tolist()
    if unit == "updates":
        assert [s for s, e in zip(steps, equal) if e and s >= 9][:4] == [18, 19, 20, 30]


# --- the authors' init -------------------------------------------------------------------------

def test_authors_init_is_normal_with_std_0_3_and_biases_0_1_from_the_generator():
    shape = NetShape()
    params = init_params(shape, torch.Generator().manual_seed(0), 200, "authors")
    views = shape.views(params)
    for name in ("b1", "b2"):
        assert torch.equal(views[name], torch.full_like(views[name], 0.1)), name
    for name in ("w1", "w2"):
        w = views[name]
        assert w.std().item() == pytest.approx(0.3, rel=0.03), name
        assert abs(w.mean().item()) < 0.01 and w.abs().max() > 3 * 0.3, name  # normal tails, not uniform
    assert torch.equal(params, init_params(shape, torch.Generator().manual_seed(0), 200, "authors"))
    assert not torch.equal(params, init_params(shape, torch.Generator().manual_seed(1), 200, "authors"))


# --- the overlay -------------------------------------------------------------------------------

def test_the_overlay_sets_the_authors_schedule_under_explicit_flags():
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    args = parser.parse_args(["--learner", "authors_2019", "--learning-starts", "64"])
    dqn = config_from_args(args).resolved_dqn()
    assert (dqn.buffer_size, dqn.learning_starts, dqn.train_every, dqn.target_update_every,
            dqn.target_update_unit, dqn.eps_decay_steps, dqn.eps_decay_starts, dqn.init) == (
        1000, 64, 5, 200, "updates", 100_000, 2000, "authors")
    assert dqn.update_kernel == "numba"  # the fused kernel computes the authors' learner


def test_an_authors_run_is_exact_and_runs_on_the_fused_kernel(tmp_path):
    config = authors_config(**QUICK)
    for out in ("a", "b"):
        train_runs(config, [4], tmp_path / out, progress=False)
    a, b = run_dir(tmp_path / "a", 3, 4), run_dir(tmp_path / "b", 3, 4)
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert torch.equal(weights(a), weights(b))
    recorded = json.loads((a / "config.json").read_text())["config"]["dqn"]
    assert {k: recorded[k] for k in ("update_kernel", "init", "target_update_unit", "eps_decay_starts")} == {
        "update_kernel": "numba", "init": "authors", "target_update_unit": "updates", "eps_decay_starts": 100}
    assert TrainConfig.from_dict(json.loads((a / "config.json").read_text())["config"]).dqn == \
        config.resolved_dqn()


def test_a_killed_authors_run_resumes_to_the_same_bits(tmp_path, monkeypatch):
    """Killed after episode 3 (its checkpoint at 2), the resumed run must count its learning calls
    on from the checkpoint's steps: a target copy out of place changes every update after it."""
    config = authors_config(episodes=5, **QUICK)
    train_runs(config, [1], tmp_path / "full", progress=False)
    original = trainer._Lockstep.bookkeep

    def killed_after_three(team, plan, step, bar):
        original(team, plan, step, bar)
        if any(run.episode >= 3 for run in team.live):
            raise KeyboardInterrupt

    monkeypatch.setattr(trainer._Lockstep, "bookkeep", killed_after_three)
    with pytest.raises(KeyboardInterrupt):
        train_runs(config, [1], tmp_path / "killed", progress=False)
    monkeypatch.setattr(trainer._Lockstep, "bookkeep", original)
    killed = run_dir(tmp_path / "killed", 3, 1)
    resumed_at = torch.load(killed / "checkpoint.pt", weights_only=True)["steps"]
    full = run_dir(tmp_path / "full", 3, 1)
    total = int(read_metrics(full / "metrics.csv")["steps"].sum())
    calls_then, calls_at_end = learning_calls(config.dqn, [resumed_at, total])
    assert calls_then % 7 != 0 and calls_at_end // 7 > calls_then // 7  # resumed between two copies
    train_runs(config, [1], tmp_path / "killed", progress=False, resume=True)
    assert (full / "metrics.csv").read_bytes() == (killed / "metrics.csv").read_bytes()
    assert torch.equal(weights(full), weights(killed))


def test_committed_runs_read_as_their_schedule_and_record_nothing_new():
    """Every committed config.json from before the new settings leaves them out and reads as
    eps_decay_starts 0 and target_update_unit "steps"; the authors' reading records its own; each
    writes back the same dqn table."""
    files = [*sorted(ROOT.glob("assets/pretrained/**/config.json")),
             *sorted(ROOT.glob("docs/results/**/config.json"))]
    assert len(files) > 100
    for path in files:
        recorded = json.loads(path.read_text())["config"]
        config = TrainConfig.from_dict(recorded)
        # The authors' learner: its reading's runs, the factor study's authors arm but "our
        # learner", its SPEC arm's "authors learner", and the scaling study's authors arena.
        parts = path.parts
        factor = parts[parts.index("authors_factors") + 1] if "authors_factors" in parts else ""
        authors = "authors_2019" in path.parts or (
            factor.startswith("authors_") and factor != "authors_our_learner") or (
            factor == "spec_authors_learner") or ("scaling" in path.parts and "authors" in path.parts)
        # Distilled and TorchRL runs train no DQN: their config.json names the world and the shape.
        trained_otherwise = any((path.parent / f).exists() for f in ("distill.json", "marl.json"))
        authors = authors and not trained_otherwise
        expected = (2000, "updates") if authors else (0, "steps")
        assert (config.dqn.eps_decay_starts, config.dqn.target_update_unit) == expected, path
        assert ("eps_decay_starts" in recorded["dqn"]) == authors, path
        assert config.learning_dict()["dqn"] == recorded["dqn"], path


@pytest.mark.parametrize("change, message", [
    ({"eps_decay_starts": -1}, r"dqn.eps_decay_starts: expected an integer >= 0, got -1"),
    ({"eps_decay_starts": 2.5}, r"dqn.eps_decay_starts: expected an integer, got 2.5"),
    ({"target_update_unit": "episodes"}, r"dqn.target_update_unit: expected one of \('steps', 'updates'\)"),
    ({"init": "normal"}, r"dqn.init: expected one of \('torch', 'glorot', 'authors'\)"),
])
def test_bad_settings_name_the_field(change, message):
    with pytest.raises(ValueError, match=message):
        DQNConfig(**change)
