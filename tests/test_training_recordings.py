"""train.py --record-every K: every K-th episode saved as a recording, results unchanged."""

from dataclasses import replace

import numpy as np
import pytest

from agents.dqn import DQNConfig
from render.recording import Recording
from sim.scenario import load_scenario
from training.config import TrainConfig
from training.stats import read_metrics
from training.trainer import train_runs

BASE = TrainConfig(agents=2, episodes=5, checkpoint_every=5, dqn=DQNConfig(buffer_size=200))


def test_every_kth_episode_is_recorded_and_nothing_else_changes(tmp_path):
    plain = tmp_path / "plain"
    recorded = tmp_path / "recorded"
    train_runs(BASE, [0, 1], plain, progress=False)
    train_runs(replace(BASE, record_every=2), [0, 1], recorded, progress=False)
    for seed in (0, 1):
        run = f"n2_s{seed}"
        for name in ("metrics.csv", "networks.pt"):
            assert (plain / run / name).read_bytes() == (recorded / run / name).read_bytes()
        files = sorted(p.name for p in (recorded / run / "recordings").iterdir())
        assert files == ["episode_00000.npz", "episode_00002.npz", "episode_00004.npz"]
        metrics = read_metrics(recorded / run / "metrics.csv")
        for name in files:
            rec = Recording.load(recorded / run / "recordings" / name)
            episode = int(name[8:13])
            assert rec.steps == metrics["steps"][episode]
            assert rec.episode_return == pytest.approx(metrics["return"][episode])
            assert rec.success == bool(metrics["success"][episode])
            np.testing.assert_array_equal(rec.poses[0], [120.0, 240.0, 0.0])


def test_recordings_hold_the_scenario_the_run_trained_in(tmp_path):
    scenario = load_scenario("obstacle_off_60").overlay({"start": {"x": 110.0, "y": 230.0}},
                                                        name="moved_start")
    train_runs(replace(BASE, episodes=2, checkpoint_every=2, record_every=1, scenario=scenario), [0],
               tmp_path, progress=False)
    recordings = sorted((tmp_path / "n2_s0" / "recordings").iterdir())
    assert [p.name for p in recordings] == ["episode_00000.npz", "episode_00001.npz"]
    for path in recordings:
        rec = Recording.load(path)
        assert rec.scenario == scenario and rec.scenario.name == "moved_start"
        np.testing.assert_array_equal(rec.poses[0], [110.0, 230.0, 0.0])


def test_record_every_is_checked():
    with pytest.raises(ValueError, match="record_every"):
        replace(BASE, record_every=-1)
