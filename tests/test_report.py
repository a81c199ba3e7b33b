"""boxpush report on a tiny finished sweep: every section, figure and number is there."""

import shutil

import numpy as np

from training.cli import main
from training.reports.report import matrix, triangle_means


def test_triangles():
    table = np.array([[90.0, 5.0, 0.0], [80.0, 95.0, 1.0], [70.0, 60.0, 85.0]])
    down, same, up = triangle_means(table)
    assert down == np.mean([80.0, 70.0, 60.0]) and up == 2.0 and same == 90.0


def test_matrix_from_rows():
    rows = [{"noise": 0.1, "physics": "kinematic", "train_agents": 3, "run_agents": 4, "success": 0.25}]
    table = matrix(rows, 0.1, [3, 4])
    assert table[0, 1] == 25.0 and np.isnan(table[0, 0])


def test_report_end_to_end(tiny_sweep, tmp_path):
    work = tmp_path / "sweep"
    shutil.copytree(tiny_sweep, work)
    assert main(["evaluate", str(work), "--run-agents", "2,3", "--noise", "0,0.1", "--episodes", "3",
                 "--out", str(work)]) == 0
    assert main(["evaluate", str(work), "--run-agents", "2,3", "--noise", "0.1", "--episodes", "2",
                 "--physics", "pymunk", "--out", str(work / "cross_pymunk")]) == 0
    (work / "notes.md").write_text("The numbers differ because these networks are untrained.")
    out = tmp_path / "report"
    assert main(["report", str(work), "--out", str(out)]) == 0
    text = (out / "REPORT.md").read_text()
    for needle in ("# boxpush results: kinematic", "## Training (Figs. 10-11)", "| 2 | 2 | 8 |",
                   "### Noise 10%", "### Noise 0% (not in the paper)",
                   "lower-triangle", "Run on **pymunk**", "`evaluate`:", "## Analysis",
                   "untrained", "figures/episode_n3.gif", "figures/failures.png"):
        assert needle in text, needle
    for name in ("fig10_learning_curves.png", "fig11_agent_distances.png", "training_success.png",
                 "transfer_heatmaps.png", "episode_n2.gif", "trace_n3.png", "failures.png"):
        assert (out / "figures" / name).stat().st_size > 1000, name


def test_report_names_the_scenario_of_the_runs_and_of_each_cross_evaluation(tmp_path):
    work = tmp_path / "sweep"
    assert main(["sweep", "--agents", "2,3", "--seeds", "0", "--episodes", "4", "--checkpoint-every", "2",
                 "--buffer-size", "200", "--scenario", "obstacle_off_60", "--out", str(work),
                 "--workers", "1"]) == 0
    evaluate = ["evaluate", str(work), "--run-agents", "2,3", "--noise", "0", "--episodes", "2"]
    assert main([*evaluate, "--out", str(work)]) == 0
    assert main([*evaluate, "--scenario", "paper", "--out", str(work / "cross_paper")]) == 0
    # A cross evaluation from before scenarios: its timings.json names the momentum it ran with.
    shutil.copytree(work / "cross_paper", work / "cross_old")
    timings = work / "cross_old" / "timings.json"
    timings.write_text(timings.read_text().replace('"scenario": "paper"', '"momentum": "none"'))
    out = tmp_path / "report"
    assert main(["report", str(work), "--out", str(out), "--no-media"]) == 0
    text = (out / "REPORT.md").read_text()
    assert text.startswith("# boxpush results: kinematic, scenario obstacle_off_60\n")
    assert "Run on **kinematic, scenario paper** (`cross_paper/transfer.csv`)" in text
    assert "Run on **kinematic, momentum none** (`cross_old/transfer.csv`)" in text
