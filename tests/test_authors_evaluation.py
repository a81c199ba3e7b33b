"""The authors' evaluation protocol beside ours: cyclic teams, a step cap, the top-k seed selection,
and the seed-bootstrap intervals of the cells and of the summaries down, up, diagonal, down - up.

The authors' facts (docs/assumptions.md): member k of a team of M runs network k mod N; test
episodes are capped at 200 steps (their loop stops after 201); a cell is the mean and std of the
50 of 100 seeds that rank best by success at 10 %, then 30 %, then 50 % noise (pandas' stable
sort, so full ties keep seed order).
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from agents.policy import GreedyTeam, load_networks
from agents.rollout import run_episodes
from sim import BatchedBoxPushing, load_scenario
from training.cli import main
from training.stats import bootstrap_interval, top_seeds
from training.studies.ablate import eval_options
from training.studies.transfer import (
    SELECTED_COLUMNS,
    SUMMARY_FILE,
    TRANSFER_COLUMNS,
    EvalOptions,
    TransferCell,
    capped,
    estimate_cells,
    evaluate_cell,
    play_transfer,
    summarise,
    team_members,
    write_evaluation,
)

PRETRAINED = Path(__file__).resolve().parents[1] / "assets" / "pretrained" / "kinematic"
# Greedy at noise 0 in 3s, n3_s0 reaches the goal at step 32 and n3_s3 never (500 steps, no
# contact); the env is deterministic (measured with GreedyTeam and run_episodes).
GOAL_STEP = 32
NOISES = (0.0, 0.1, 0.3, 0.5)


# --- cyclic teams ------------------------------------------------------------------------------

@pytest.mark.parametrize(("n_trained", "run_agents", "expected"), [
    (3, 6, [0, 1, 2, 0, 1, 2]),  # the authors' 3 -> 6: networks 1, 2, 3, 1, 2, 3
    (4, 6, [0, 1, 2, 3, 0, 1]),
    (5, 3, [0, 1, 2]),  # M < N: the first M
    (6, 6, [0, 1, 2, 3, 4, 5]),
])
def test_cyclic_member_k_runs_network_k_mod_n_and_draws_nothing(n_trained, run_agents, expected):
    rng = np.random.default_rng(7)
    before = rng.bit_generator.state
    members = team_members(n_trained, run_agents, 5, EvalOptions(assignment="cyclic"), rng)
    assert members.tolist() == [expected] * 5
    assert rng.bit_generator.state == before  # deterministic: no draw


def test_cyclic_with_the_other_readings():
    rng = np.random.default_rng(0)
    fresh = team_members(3, 5, 2, EvalOptions(assignment="cyclic", extra_members="fresh"), rng)
    assert fresh.tolist() == [[0, 1, 2, 3, 4]] * 2  # 3 and 4: the run's fresh networks
    same = team_members(4, 3, 2, EvalOptions(assignment="cyclic", members="same"), rng)
    assert same.tolist() == [[0, 0, 0]] * 2


def test_cyclic_reaches_the_batched_evaluation_and_the_cell():
    """play_transfer and evaluate_cell play the cyclic team, each episode as that team alone."""
    nets = load_networks(PRETRAINED / "n3_s0")
    options = EvalOptions(assignment="cyclic")
    for run_agents in (2, 4, 6):
        members, success = play_transfer([nets], run_agents, 0.0, "kinematic", 3,
                                         np.random.default_rng(0), options)
        assert members.tolist() == [list(np.arange(run_agents) % 3)] * 3
        alone = run_episodes(BatchedBoxPushing(1, run_agents), GreedyTeam(nets, np.arange(run_agents) % 3))
        assert success.tolist() == [bool(alone.success[0] & ~alone.contact[0])] * 3
        cell = evaluate_cell([PRETRAINED / "n3_s0"], run_agents, 0.0, "kinematic", 3, options=options)
        assert cell.per_run == (float(success[0]),)


def test_the_study_eval_options_take_the_authors_readings():
    assert eval_options({"assignment": "cyclic", "max_steps": 200}, "variant x") == EvalOptions(
        assignment="cyclic", max_steps=200)
    for bad in (0, "200", True):
        with pytest.raises(ValueError, match="eval.max_steps: expected an integer >= 1"):
            EvalOptions(max_steps=bad)


# --- the step cap ------------------------------------------------------------------------------

def test_the_cap_ends_an_episode_and_a_timeout_fails():
    never = load_networks(PRETRAINED / "n3_s3")
    cap = capped(load_scenario("paper"), 50)
    assert cap.episode.max_steps == 50 and load_scenario("paper").episode.max_steps == 500
    stats = run_episodes(BatchedBoxPushing(1, 3, scenario=cap), GreedyTeam(never, np.arange(3)))
    assert stats.steps.tolist() == [50] and not stats.success[0]
    assert capped(cap, None) is cap


def test_a_team_that_needs_more_steps_than_the_cap_fails():
    run = [PRETRAINED / "n3_s0"]
    assert evaluate_cell(run, 3, 0.0, "kinematic", 2).per_run == (1.0,)
    assert evaluate_cell(run, 3, 0.0, "kinematic", 2,
                         options=EvalOptions(max_steps=GOAL_STEP)).per_run == (1.0,)
    assert evaluate_cell(run, 3, 0.0, "kinematic", 2,
                         options=EvalOptions(max_steps=GOAL_STEP - 1)).per_run == (0.0,)


# --- the top-k selection -----------------------------------------------------------------------

# Successes of six seeds (rows, in seed order) at noise 0, 10 %, 30 %, 50 % (columns), in eighths
# so every mean is exact. Ranked by 10 %, then 30 %, then 50 %, then seed: 5, 1, 3, 0, 2, 4.
# Seeds 1 and 5 tie at 10 % and 30 %, and 50 % puts 5 first; seeds 0 and 2 tie at every ranked
# level, and the lower seed, 0, comes first (they differ at noise 0, which ranks nothing);
# seed 4, best at 30 % and 50 %, is last at 10 %.
HAND = np.array([
    [1.0, 0.750, 0.500, 0.250],  # seed 0
    [1.0, 0.875, 0.125, 0.125],  # seed 1
    [0.0, 0.750, 0.500, 0.250],  # seed 2
    [1.0, 0.750, 0.625, 0.000],  # seed 3
    [1.0, 0.250, 1.000, 1.000],  # seed 4
    [0.0, 0.875, 0.125, 0.375],  # seed 5
])


def cells_of(tables: dict[tuple[int, int], np.ndarray], noises=NOISES) -> list[TransferCell]:
    """TransferCells of (trained, running): (seeds, levels) per-seed success tables."""
    cells = []
    for (n, m), table in tables.items():
        for j, noise in enumerate(noises):
            mean, low, high = bootstrap_interval(table[:, j])
            cells.append(TransferCell(n, m, noise, "kinematic", mean, low, high, 500, len(table),
                                      tuple(float(v) for v in table[:, j])))
    return cells


def test_top_seeds_rank_by_the_lowest_noise_then_the_next_then_the_seed():
    assert top_seeds(HAND, [1, 2, 3], 6).tolist() == [[5, 1, 3, 0, 2, 4]]
    assert top_seeds(HAND, [1], 6).tolist() == [[1, 5, 0, 2, 3, 4]]  # 10 % alone: ties in seed order
    # Within a resample the selection is made again; a seed drawn twice can be kept twice.
    rows = np.array([[4, 4, 2, 0, 0, 1], [3, 3, 3, 3, 3, 3]])
    assert top_seeds(HAND, [1, 2, 3], 3, rows).tolist() == [[1, 0, 0], [3, 3, 3]]
    with pytest.raises(ValueError, match=r"k: expected 1\.\.6"):
        top_seeds(HAND, [1, 2, 3], 7)


def test_top_k_cells_are_the_mean_and_std_of_the_kept_seeds_worked_by_hand():
    cells = cells_of({(3, 3): HAND})
    top4 = {e.cell.noise: e for e in estimate_cells(cells, 4)}  # seeds 5, 1, 3, 0
    assert [top4[p].success for p in NOISES] == [0.75, 0.8125, 0.34375, 0.1875]
    # numpy's population std (ddof 0), as the authors' np.std: sqrt(mean of squared deviations).
    assert top4[0.0].std == pytest.approx(np.sqrt(3 / 16))  # 0, 1, 1, 1 (seed 2 instead: mean 0.5)
    assert top4[0.1].std == pytest.approx(1 / 16)  # .875, .875, .75, .75
    assert top4[0.3].std == pytest.approx(np.sqrt(51) / 32)  # .125, .125, .625, .5
    assert top4[0.5].std == pytest.approx(np.sqrt(5) / 16)  # .375, .125, 0, .25
    assert all(e.selected == 4 for e in top4.values())
    top1 = {e.cell.noise: e.success for e in estimate_cells(cells, 1)}  # seed 5, not seed 1
    assert [top1[p] for p in NOISES] == [0.0, 0.875, 0.125, 0.375]
    every = estimate_cells(cells, None)
    assert [e.success for e in every] == [c.success for c in cells]  # the plain mean, to the bit
    with pytest.raises(ValueError, match=r"top: expected 1\.\.6 \(the seeds of trained size 3\), got 7"):
        estimate_cells(cells, 7)


def test_noise_zero_ranks_only_where_it_is_the_only_level():
    at_zero = cells_of({(3, 3): HAND[:, :1]}, noises=(0.0,))
    assert estimate_cells(at_zero, 4)[0].success == 1.0  # seeds 0, 1, 3, 4 all succeed
    positive = cells_of({(3, 3): HAND[:, 1:]}, noises=NOISES[1:])  # the authors' three levels
    assert [e.success for e in estimate_cells(positive, 4)] == [0.8125, 0.34375, 0.1875]


# --- intervals ---------------------------------------------------------------------------------

def grid(n_seeds: int, seed: int = 3) -> dict[tuple[int, int], np.ndarray]:
    """Per-seed successes of trained x running 3, 4 at the four noise levels."""
    rng = np.random.default_rng(seed)
    return {(n, m): rng.integers(0, 21, size=(n_seeds, len(NOISES))) / 20 for n in (3, 4) for m in (3, 4)}


def intervals(cells, top):
    estimates = estimate_cells(cells, top)
    return ([(e.success, *e.interval()) for e in estimates],
            [(s.success, s.ci_low, s.ci_high) for s in summarise(estimates)])


@pytest.mark.parametrize("top", [None, 5])
def test_intervals_contain_the_point_estimate(top):
    by_cell, by_summary = intervals(cells_of(grid(10)), top)
    assert len(by_summary) == 4 * 4  # noise levels x (diagonal, down, up, down - up)
    for value, low, high in by_cell + by_summary:
        assert low <= value <= high
    assert any(low < high for _, low, high in by_summary)


def test_the_top_k_interval_selects_again_in_each_resample():
    """Three perfect seeds of ten: their own resamples always average 1, but a resample of all ten
    seeds often holds fewer than three of them, and then a worse seed is among its top three."""
    table = np.repeat(np.array([[1.0], [1.0], [1.0], [0.5], [0.5], [0.0], [0.0], [0.0], [0.0], [0.0]]),
                      2, axis=1)
    estimate = estimate_cells(cells_of({(3, 3): table}, noises=(0.1, 0.3)), 3)[0]
    low, high = estimate.interval()
    assert estimate.success == high == 1.0 and low == 0.5
    # Below 1 exactly when fewer than 3 of the 10 draws are perfect seeds: P(Binomial(10, 0.3) < 3).
    assert (estimate.resampled < 1.0).mean() == pytest.approx(0.3828, abs=0.01)


def test_intervals_shrink_with_more_seeds():
    """The same spread of seeds, four times as many of them (and a top-k keeping the same share)."""
    few, many = grid(10), {key: np.tile(table, (4, 1)) for key, table in grid(10).items()}
    for top_few, top_many in ((None, None), (5, 20)):
        narrow, wide = intervals(cells_of(many), top_many), intervals(cells_of(few), top_few)
        for part in (0, 1):
            widths = [(w[2] - w[1], n[2] - n[1]) for w, n in zip(wide[part], narrow[part])]
            assert all(n <= w for w, n in widths)
            assert sum(n for _, n in widths) < 0.7 * sum(w for w, _ in widths)


def test_intervals_are_reproducible_bit_for_bit(tmp_path):
    cells = cells_of(grid(10))
    for top in (None, 5):
        assert intervals(cells, top) == intervals(cells, top)
    for name in ("a", "b"):
        write_evaluation(cells, tmp_path / name, None, 5, "a protocol line.", seeds_of(cells))
    for file in ("transfer.csv", "transfer_top5.csv", SUMMARY_FILE, "transfer_per_seed.csv"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes()


def test_the_plain_cell_interval_is_the_bootstrap_of_before():
    """bootstrap_interval still draws as it did, so the committed tables' intervals replay."""
    values = grid(10)[(3, 4)][:, 1]
    means = values[np.random.default_rng(0).integers(0, 10, size=(10_000, 10))].mean(axis=1)
    assert bootstrap_interval(values) == (values.mean(), *np.quantile(means, [0.025, 0.975]))


@pytest.mark.parametrize("top", [None, 3])
def test_a_constant_table_gives_degenerate_intervals(top):
    cells = cells_of({key: np.full((8, len(NOISES)), 0.3) for key in grid(8)})
    by_cell, by_summary = intervals(cells, top)
    for value, low, high in by_cell:
        assert low == value == high == pytest.approx(0.3)
    for value, low, high in by_summary:
        assert low == value == high
    assert {s.success for s in summarise(estimate_cells(cells, top)) if s.part == "down - up"} == {0.0}


# --- writers and the command --------------------------------------------------------------------

def seeds_of(cells):
    """Seeds 10, 11, ... of every trained size: names that are not the runs' positions."""
    return {c.train_agents: list(range(10, 10 + len(c.per_run))) for c in cells}


def test_the_per_seed_table_recomputes_the_top_selection(tmp_path):
    """transfer_per_seed.csv holds what the top-k table ranks: its rows give each cell's kept seeds
    (ranked by the levels above 0, lowest first) and so the top table's success, and the means over
    every seed give transfer.csv's."""
    cells = cells_of(grid(8))
    write_evaluation(cells, tmp_path, None, 3, "The protocol.", seeds_of(cells))
    with (tmp_path / "transfer_per_seed.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == sum(len(c.per_run) for c in cells)
    by_cell = {}
    for r in rows:
        by_cell.setdefault((int(r["train_agents"]), int(r["run_agents"])), {}).setdefault(
            int(r["seed"]), {})[float(r["noise"])] = float(r["success"])
    with (tmp_path / "transfer_top3.csv").open() as handle:
        top_rows = list(csv.DictReader(handle))
    for row in top_rows:
        seeds = by_cell[(int(row["train_agents"]), int(row["run_agents"]))]
        levels = sorted(p for p in NOISES if p > 0)
        ranked = sorted(seeds, key=lambda s: tuple(-seeds[s][p] for p in levels) + (s,))[:3]
        assert float(row["success"]) == pytest.approx(np.mean([seeds[s][float(row["noise"])] for s in ranked]))
    for cell in cells:
        seeds = by_cell[(cell.train_agents, cell.run_agents)]
        assert cell.success == pytest.approx(np.mean([seeds[s][cell.noise] for s in seeds]))
    with pytest.raises(ValueError, match="seeds: trained size 3 names 2 seeds"):
        write_evaluation(cells, tmp_path / "short", None, 3, "The protocol.", {**seeds_of(cells), 3: [0, 1]})

def test_the_top_table_and_the_summary(tmp_path):
    cells = cells_of({(3, 3): HAND, (3, 4): HAND[::-1], (4, 3): HAND})
    write_evaluation(cells, tmp_path, None, 4, "The protocol.", seeds_of(cells))
    with (tmp_path / "transfer.csv").open() as handle:
        assert tuple(csv.DictReader(handle).fieldnames) == TRANSFER_COLUMNS
    with (tmp_path / "transfer_top4.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == SELECTED_COLUMNS
    row = next(r for r in rows if (r["train_agents"], r["run_agents"], r["noise"]) == ("3", "3", "0.3"))
    assert (float(row["success"]), int(row["selected"]), int(row["networks"])) == (0.34375, 4, 6)
    text = (tmp_path / SUMMARY_FILE).read_text()
    assert text.startswith("# Transfer summary\n\nThe protocol.\n")
    assert "| seeds | diagonal (1 cells) | down (1 cells) | up (1 cells) | down - up (2 cells) |" in text
    assert "| all 6 seeds | " in text and "| top 4 of 6 | " in text


@pytest.fixture
def two_seeds(tmp_path) -> Path:
    sweep = tmp_path / "sweep"
    for run in ("n3_s0", "n3_s3"):
        shutil.copytree(PRETRAINED / run, sweep / run)
    return sweep


def read_rows(path: Path) -> list[dict]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_evaluate_plays_the_authors_protocol(two_seeds, tmp_path, capsys):
    out = tmp_path / "eval"
    base = ["evaluate", str(two_seeds), "--run-agents", "3", "--noise", "0,0.1", "--episodes", "3",
            "--assignment", "cyclic", "--out", str(out)]
    assert main([*base, "--max-steps", str(GOAL_STEP - 1), "--select", "top:1"]) == 0
    at_zero = [r for r in read_rows(out / "transfer.csv") if r["noise"] == "0.0"]
    assert [float(r["success"]) for r in at_zero] == [0.0]  # seed 0's 32 steps are over the cap
    written = {p.name for p in out.iterdir()}
    assert {"transfer.csv", "transfer.md", SUMMARY_FILE, "transfer_top1.csv"} <= written
    assert "assignment cyclic, extra members copy, episodes capped at 31 steps" in (out / SUMMARY_FILE).read_text()
    capsys.readouterr()
    assert main([*base, "--max-steps", str(GOAL_STEP)]) == 2  # refused: results held
    assert "transfer_top1.csv" in capsys.readouterr().err
    assert main([*base, "--max-steps", str(GOAL_STEP), "--force"]) == 0
    at_zero = [r for r in read_rows(out / "transfer.csv") if r["noise"] == "0.0"]
    assert [float(r["success"]) for r in at_zero] == [0.5]
    assert not (out / "transfer_top1.csv").exists()  # another selection's table is not left behind


def test_evaluate_plays_500_episodes(two_seeds, tmp_path):
    out = tmp_path / "eval"
    assert main(["evaluate", str(two_seeds), "--run-agents", "3", "--noise", "0.1", "--episodes", "500",
                 "--max-steps", "40", "--out", str(out)]) == 0
    assert [r["episodes"] for r in read_rows(out / "transfer.csv")] == ["500"]


@pytest.mark.parametrize(("args", "message"), [
    (["--select", "top:3"], "--select: top:3 keeps 3 seeds of each trained size, but size 3 has 2"),
    (["--select", "best"], "--select: expected 'all' or 'top:K'"),
    (["--select", "top:0"], "--select: expected 'all' or 'top:K'"),
    (["--assignment", "round_robin"], "--assignment: expected one of per_episode, per_seed, cyclic"),
    (["--max-steps", "0"], "--max-steps: expected a step count a scenario takes"),
])
def test_evaluate_refuses_bad_flags(two_seeds, tmp_path, capsys, args, message):
    assert main(["evaluate", str(two_seeds), "--out", str(tmp_path / "e"), *args]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


# --- the extra members of a larger team ----------------------------------------------------------

def test_exploring_extra_members_touch_only_the_extra_members():
    """extra_members = explore: a team of M <= N plays exactly as copies do; past N the extra
    members act at random, so 3 -> 6 differs from copies and its success is no longer the
    deterministic greedy team's all-or-nothing."""
    nets = load_networks(PRETRAINED / "n3_s0")
    copy, explore = EvalOptions(assignment="cyclic"), EvalOptions(assignment="cyclic", extra_members="explore")
    for run_agents in (2, 3):
        _, with_copies = play_transfer([nets], run_agents, 0.0, "kinematic", 20, np.random.default_rng(1), copy)
        _, exploring = play_transfer([nets], run_agents, 0.0, "kinematic", 20, np.random.default_rng(1), explore)
        np.testing.assert_array_equal(with_copies, exploring)
    _, with_copies = play_transfer([nets], 6, 0.0, "kinematic", 40, np.random.default_rng(1), copy)
    _, exploring = play_transfer([nets], 6, 0.0, "kinematic", 40, np.random.default_rng(1), explore)
    assert with_copies.all() or not with_copies.any()  # greedy and deterministic: one outcome
    assert 0 < exploring.sum() < exploring.size  # random extras: some episodes succeed, some fail


def test_fresh_extra_members_start_from_the_runs_own_init():
    """A run trained from the authors' N(0, 0.3) init fills its extra members from that init."""
    from training.studies.transfer import run_init

    authors = Path(__file__).resolve().parents[1] / "assets" / "pretrained" / "authors_2019"
    assert run_init([authors / "n3_s0", authors / "n3_s1"]) == "authors"
    assert run_init([PRETRAINED / "n3_s0"]) == "torch"
    with pytest.raises(ValueError, match="initial weights"):
        run_init([authors / "n3_s0", PRETRAINED / "n3_s0"])


def test_a_goal_tested_before_contact_counts_in_the_evaluation():
    """In the authors' scenario a step that reaches the goal and touches a dot is a success, in
    the evaluation as in the env (their success is tested before their contact)."""
    scenario = load_scenario("authors_2019").overlay({"start": {"x": 430.0, "y": 272.0}})
    env = BatchedBoxPushing(1, 4, scenario=scenario)

    def diagonal(obs, poses):  # a2 + a3: 10 px ahead; a4 + a4: 10 px up, to the channel's dots
        return np.array([[1, 2, 3, 3]])

    stats = run_episodes(env, diagonal)
    assert stats.steps[0] == 1 and stats.contact[0] and stats.success[0]
