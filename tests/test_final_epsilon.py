"""The final-epsilon table of a sweep (training.reports.final_epsilon): the annealing of each team
size's runs and their training success, read from hand-made metrics.csv files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from training.reports.final_epsilon import final_epsilon_table
from training.trainer import metric_columns


def write_metrics(run: Path, epsilon: np.ndarray, success: np.ndarray, steps: int) -> None:
    run.mkdir(parents=True)
    rows = [",".join(metric_columns(3))]
    for k, (eps, won) in enumerate(zip(epsilon, success)):
        rows.append(f"{k},0.0,{int(won)},0,{steps},{eps},0.0,1.0,1.0,1.0")
    (run / "metrics.csv").write_text("\n".join(rows) + "\n")


def test_each_team_size_gets_its_runs_annealing_and_success(tmp_path):
    episodes = 500
    annealed = np.maximum(1.0 - np.arange(episodes) / 100, 0.005)  # eps_end from episode 100 (99.5)
    still = np.linspace(1.0, 0.5, episodes)  # never reaches eps_end
    success = np.zeros(episodes)
    success[-200:] = 1  # the last 200 all won, the 200 before none
    write_metrics(tmp_path / "n3_s0", annealed, success, steps=10)
    write_metrics(tmp_path / "n3_s1", annealed, np.zeros(episodes), steps=20)
    write_metrics(tmp_path / "n4_s0", still, success, steps=30)
    lines = final_epsilon_table(tmp_path).splitlines()
    assert lines[0] == f"Final epsilon per team size, `{tmp_path}` (annealed: epsilon 0.005)."
    rows = [line for line in lines if line.startswith("| 3 |") or line.startswith("| 4 |")]
    # size 3: two runs, 5000 / 10000 env steps, eps_end reached at episode 100 by both; the last
    # 200 episodes: 100 % and 0 % (mean 50, lowest 0); the 200 before: 0.
    assert rows[0] == "| 3 | 2 | 500 | 5000-10000 | 0.005-0.005 | 100-100 | 50.0 (0.0) | 0.0 |"
    assert rows[1] == "| 4 | 1 | 500 | 15000-15000 | 0.500-0.500 | never | 100.0 (100.0) | 0.0 |"
