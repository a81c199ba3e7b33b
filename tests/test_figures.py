import csv

import imageio.v3 as iio
import numpy as np

from training.reports.figures import (
    plot_agent_distances,
    plot_learning_curves,
    plot_success_rates,
    plot_transfer_heatmaps,
)
from training.rundir import discover_runs


def fake_run(path, n_agents, seed, episodes=400):
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True)
    fields = ["episode", "return", "success", "contact", "steps", "epsilon", "loss"] + [
        f"distance_{i}" for i in range(n_agents)]
    with (path / "metrics.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(fields)
        for e in range(episodes):
            success = int(rng.random() < e / episodes)
            writer.writerow([e, 700 * success - 90 * (1 - success), success, 1 - success, 50, 0.1, 1.0]
                            + list(rng.integers(0, 40, n_agents)))


def test_figures_from_a_sweep_dir(tmp_path):
    for n in (3, 4):
        for seed in (0, 1):
            fake_run(tmp_path / f"n{n}_s{seed}", n, seed)
    (tmp_path / "n5_s0").mkdir()  # no metrics: not a run
    runs = discover_runs(tmp_path)
    assert list(runs) == [3, 4] and [p.name for p in runs[4]] == ["n4_s0", "n4_s1"]
    for plot in (plot_learning_curves, plot_success_rates, plot_agent_distances):
        out = plot(runs, tmp_path / f"{plot.__name__}.png")
        image = iio.imread(out)
        assert image.ndim == 3 and image.shape[0] > 200
        assert len(np.unique(image.reshape(-1, image.shape[2]), axis=0)) > 20  # something drawn


def test_heatmaps(tmp_path):
    ours = {0.1: np.full((4, 4), 50.0)}
    ours[0.1][0, 1] = np.nan
    out = plot_transfer_heatmaps(ours, {0.1: np.eye(4) * 90}, [3, 4, 5, 6], tmp_path / "h.png")
    assert iio.imread(out).shape[0] > 200
