"""`boxpush compare` end to end on a tiny budget, and its replay arithmetic."""

import json

import matplotlib.image as mpimg
import numpy as np

from sim.scenario import load_scenario
from training.cli import main
from training.studies.compare import compare_sequence, replay


def test_compare_cli_writes_numbers_and_a_png(tmp_path, capsys):
    rc = main(["compare", "--episodes", "4", "--random-episodes", "3", "--out", str(tmp_path)])
    assert rc == 0
    report = json.loads((tmp_path / "compare.json").read_text())
    scripted = report["sequences"]["scripted episode"]
    # Free space: the calibrated pymunk box follows the kinematic one to rounding.
    assert scripted["max_position_px"] < 1e-9 and scripted["max_angle_deg"] < 1e-9
    assert scripted["contact_agreement_per_step"] == 1.0
    assert set(report["success"]["scripted"]) == {"kinematic", "pymunk"}
    assert list(report["success"]["scripted"]["pymunk"]) == ["0%", "10%", "30%", "50%"]
    assert report["success"]["scripted"]["kinematic"]["0%"] == 1.0
    assert "pose divergence" in capsys.readouterr().out
    image = mpimg.imread(tmp_path / "compare.png")
    assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 1000
    assert image[..., :3].std() > 0.05  # drawn on, not blank


def test_contact_splits_the_backends_only_after_it_happens():
    # From the start pose straight at the obstacle, 10 px a step: contact in step 14.
    actions = np.tile(np.array([1, 2]), (20, 1, 1))
    scenario = load_scenario("contact_continue")
    kin = replay("kinematic", actions, scenario)
    div, runs = compare_sequence(actions, scenario)
    assert div["max_position_px"] > 5.0  # kinematic passes through, pymunk is stopped
    first = int(np.argmax(kin.contact[:, 0]))
    assert first == 13
    before = runs["pymunk"].poses[: first + 1, 0] - kin.poses[: first + 1, 0]
    assert np.abs(before).max() < 1e-9
    assert runs["pymunk"].contact[first:, 0].all()


def test_compare_takes_a_trained_run(tmp_path):
    assert main(["train", "--agents", "3", "--episodes", "3", "--out", str(tmp_path / "t"),
                 "--no-progress"]) == 0
    out = tmp_path / "cmp"
    assert main(["compare", "--run", str(tmp_path / "t" / "n3_s0"), "--episodes", "2",
                 "--random-episodes", "1", "--out", str(out)]) == 0
    report = json.loads((out / "compare.json").read_text())
    trained = report["sequences"]["trained episode"]
    assert trained["steps_compared"] >= 1
    assert set(report["success"]) == {"scripted", "trained"}
    assert mpimg.imread(out / "compare.png").shape[1] > 1500  # one more panel


def test_compare_plays_the_scenario_it_is_given(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "--scenario", "momentum_viscous", "--episodes", "2",
                 "--random-episodes", "20", "--out", str(out)]) == 0
    report = json.loads((out / "compare.json").read_text())
    assert (report["scenario"], report["momentum"]) == ("momentum_viscous", "viscous")
    free = [key for key in report["sequences"] if "in free space" in key]
    assert len(free) == 1  # momentum adds the free-space sequences
    assert report["sequences"][free[0]]["steps_compared"] >= 1
    capsys.readouterr()
    assert main(["compare", "--scenario", "no_such_world", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("boxpush compare: ") and "'no_such_world'" in err[0]
