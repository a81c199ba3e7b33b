"""Committed results regenerate from the committed networks. One cell of each kind of
table is played again from assets/pretrained/ and must equal its committed CSV row byte for byte
(`bash scripts/regenerate.sh RESULT` does whole tables); slow: CI runs them with the slow checks."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from training.rundir import discover_runs
from training.studies.transfer import TRANSFER_COLUMNS, EvalOptions, csv_table, evaluate_cell

ROOT = Path(__file__).resolve().parent.parent
ASSETS = ROOT / "assets" / "pretrained"
RESULTS = ROOT / "docs" / "results"


def committed_row(table: Path, n: int, m: int, noise: float) -> str:
    """The CSV line of cell n -> m at `noise`, as the committed file holds it."""
    lines = table.read_bytes().decode().splitlines(keepends=True)
    for line, row in zip(lines[1:], csv.DictReader(io.StringIO("".join(lines)))):
        if (int(row["train_agents"]), int(row["run_agents"]), float(row["noise"])) == (n, m, noise):
            return line
    raise AssertionError(f"{table}: no cell {n} -> {m} at noise {noise}")


def replayed_row(networks: Path, n: int, m: int, noise: float, episodes: int, seeds=None,
                 options: EvalOptions = EvalOptions()) -> str:
    runs = discover_runs(networks, needs="networks.pt")[n]
    if seeds is not None:
        runs = [r for r in runs if int(r.name.split("_s")[1]) in seeds]
    cell = evaluate_cell(runs, m, noise, "kinematic", episodes, options=options)
    return csv_table(TRANSFER_COLUMNS, [cell.row()]).decode().splitlines(keepends=True)[1]


@pytest.mark.slow
def test_a_cell_of_the_kinematic_grids_tables_replays_byte_for_byte():
    table = RESULTS / "kinematic" / "transfer.csv"
    assert replayed_row(ASSETS / "kinematic", 5, 3, 0.1, 1000) == committed_row(table, 5, 3, 0.1)


@pytest.mark.slow
def test_a_cell_of_the_authors_reading_tested_their_way_replays_byte_for_byte():
    table = RESULTS / "authors_2019" / "eval_authors" / "transfer.csv"
    options = EvalOptions(assignment="cyclic", max_steps=201)
    assert (replayed_row(ASSETS / "authors_2019", 6, 3, 0.1, 500, options=options)
            == committed_row(table, 6, 3, 0.1))


@pytest.mark.slow
def test_a_cell_of_a_study_table_replays_byte_for_byte():
    """The paper-readings study's parameter_sharing table (5 seeds, 100 episodes) and a training
    factor of the authors' study (10 seeds, 500 episodes, their protocol), each from assets/."""
    meta = json.loads((RESULTS / "ablations" / "tables" / "parameter_sharing" / "default" / "meta.json").read_text())
    table = RESULTS / "ablations" / "tables" / "parameter_sharing" / "default" / "transfer.csv"
    assert (replayed_row(ASSETS / "ablations" / "parameter_sharing", 6, 4, 0.1, meta["eval_episodes"],
                         seeds=meta["seeds"]) == committed_row(table, 6, 4, 0.1))
    factor = RESULTS / "authors_factors" / "tables" / "authors_rotation_10" / "default"
    meta = json.loads((factor / "meta.json").read_text())
    options = EvalOptions(**meta["eval"])
    assert (replayed_row(ASSETS / "authors_factors" / "authors_rotation_10", 4, 6, 0.1, meta["eval_episodes"],
                         options=options) == committed_row(factor / "transfer.csv", 4, 6, 0.1))


@pytest.mark.slow
def test_a_cell_of_the_scaling_study_replays_byte_for_byte():
    """The scaling study's team pool, its 8 networks in teams of 12 at 10 % noise in the varied
    arena (every run the same drawn layouts), and in a held-out layout, from assets/."""
    from sim.scenario import load_scenario

    runs = discover_runs(ASSETS / "scaling" / "paper" / "team_pool", needs="networks.pt")[8]
    tables = RESULTS / "scaling" / "tables" / "paper" / "team_pool"
    for layout, scenario in (("train", "paper_varied"), ("heldout_paper_two_obstacles", None)):
        cell = evaluate_cell(runs, 12, 0.1, "kinematic", 100, scenario=load_scenario(scenario or layout))
        row = csv_table(TRANSFER_COLUMNS, [cell.row()]).decode().splitlines(keepends=True)[1]
        assert row == committed_row(tables / layout / "transfer.csv", 8, 12, 0.1), layout


@pytest.mark.slow
@pytest.mark.parametrize("run", ["authors_2019/n3_s0", "authors_2019/n6_s7"])
def test_a_committed_run_of_the_fused_learner_retrains_bit_for_bit(run, tmp_path):
    """Trained again from its config.json, a committed run of the fused (numba) learner gives its
    networks.pt again bit for bit. Its arithmetic is the same on every x86-64 target Numba compiles
    for (the learner and the step have no fast-math; the generic target and this machine's AVX2
    train the same bits), and the authors' initial weights (torch's `normal_`, biases filled) were
    drawn alike under every ATen CPU capability tried. Not replayed here: runs of the default
    init, whose `uniform_` draws other numbers under another capability, and the committed
    kinematic grid's torch-learner runs, whose matmuls and kernels follow the CPU too: they
    retrain to their bits only on a CPU like the one that trained them (docs/training.md)."""
    import torch

    from training import trainer
    from training.rundir import read_train_config

    committed = ASSETS / run
    config = read_train_config(committed / "config.json")
    assert config.dqn.update_kernel == "numba"
    seed = int(committed.name.split("_s")[1])
    trainer.train_runs(config, [seed], tmp_path, progress=False)
    ours = torch.load(tmp_path / committed.name / "networks.pt", weights_only=True)["params"]
    assert torch.equal(ours, torch.load(committed / "networks.pt", weights_only=True)["params"])
