"""Every stated result is a row of a claims.toml whose verdict is computed from the
committed data; `boxpush claims --all` fails when a verdict is not what the text states, when a
text is stale, and names the claim and the field of a bad claims file."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from training.cli import main
from training.reports.claims import Measured, check_result, decide, measure
from training.stats import top_seeds

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def point(x: float) -> Measured:
    return Measured(x, x, x, False)


def ranged(value: float, low: float, high: float) -> Measured:
    return Measured(value, low, high, True)


def test_every_committed_claim_computes_as_its_text_states_and_no_text_is_stale(capsys):
    assert main(["claims", "--all"]) == 0, capsys.readouterr().out
    out = capsys.readouterr().out
    assert "verdicts as the texts state" in out and "stale" not in out


@pytest.mark.parametrize("test, measured, value, verdict", [
    ("above", [ranged(0.6, 0.5, 0.7)], 0.4, "holds"),
    ("above", [ranged(0.6, 0.5, 0.7)], 0.55, "unresolved"),
    ("above", [ranged(0.6, 0.5, 0.7)], 0.8, "false"),
    ("below", [ranged(0.6, 0.5, 0.7)], 0.944, "holds"),
    ("below", [ranged(0.9, 0.85, 0.97)], 0.944, "unresolved"),
    ("excludes_zero", [ranged(-0.1, -0.2, -0.01)], None, "holds"),
    ("excludes_zero", [ranged(0.1, -0.02, 0.2)], None, "unresolved"),
    ("includes_zero", [ranged(0.1, 0.02, 0.2)], None, "false"),
    ("greater", [ranged(0.7, 0.63, 0.76), ranged(0.52, 0.44, 0.60)], None, "holds"),
    ("greater", [ranged(0.52, 0.44, 0.60), ranged(0.7, 0.63, 0.76)], None, "false"),
    ("greater", [ranged(0.94, 0.91, 0.96), ranged(0.90, 0.80, 0.96)], None, "unresolved"),
    # "best": the first above every other; one overlap leaves it unresolved
    ("best", [ranged(0.6, 0.53, 0.70), ranged(0.5, 0.47, 0.52), ranged(0.3, 0.2, 0.4)], None, "holds"),
    ("best", [ranged(0.6, 0.53, 0.70), ranged(0.56, 0.48, 0.60), ranged(0.3, 0.2, 0.4)], None, "unresolved"),
    ("worst", [ranged(0.1, 0.07, 0.11), ranged(0.3, 0.2, 0.4), ranged(0.5, 0.4, 0.6)], None, "holds"),
    ("worst", [ranged(0.5, 0.45, 0.55), ranged(0.3, 0.2, 0.4)], None, "false"),
    ("order", [ranged(0.9, 0.85, 0.95), ranged(0.5, 0.4, 0.6), ranged(0.1, 0.0, 0.2)], None, "holds"),
    ("equals", [point(3.0)], 3, "holds"),
    ("equals", [point(4.0)], 3, "false"),
    ("between", [point(0.33)], [0.30, 0.37], "holds"),
    ("ratio_between", [point(9.8), point(29.4)], [0.30, 0.37], "holds"),
    ("ratio_between", [point(7.0), point(29.4)], [0.30, 0.37], "false"),
])
def test_verdicts_come_from_the_intervals(test, measured, value, verdict):
    assert decide(test, measured, value) == verdict


def results_copy(tmp_path: Path, *names: str) -> Path:
    """A docs/results tree under tmp_path holding copies of the named results (and what their
    claims read beside them), for `boxpush claims --root`."""
    root = tmp_path / "docs" / "results"
    for name in names:
        shutil.copytree(RESULTS / name, root / name, ignore=shutil.ignore_patterns("figures", "*.png", "*.gif"))
    return root


def test_a_doctored_cell_flips_a_verdict_and_fails_the_check(tmp_path, capsys):
    root = results_copy(tmp_path, "kinematic")
    assert main(["claims", "--all", "--root", str(root)]) == 0
    capsys.readouterr()
    # The committed down - up at 10 % holds 0 (-7.2 [-17.8, +3.1]), which the text calls
    # unresolved; a table whose interval lies above 0 decides it.
    summary = root / "kinematic" / "transfer_summary.csv"
    lines = summary.read_text().splitlines()
    hit = [i for i, line in enumerate(lines) if ",0.1,down - up," in line]
    assert hit, "the kinematic summary has its 10 % down - up row"
    for i in hit:
        cells = lines[i].split(",")
        cells[-4:-1] = ["0.2000", "0.1000", "0.3000"]  # success, ci_low, ci_high
        lines[i] = ",".join(cells)
    summary.write_text("\n".join(lines) + "\n")
    assert main(["claims", "--all", "--root", str(root)]) == 1
    out = capsys.readouterr().out
    assert "kinematic/gap_unresolved computes holds, stated unresolved" in out


def test_a_sentence_stated_as_holding_that_computes_unresolved_fails_the_check(tmp_path, capsys):
    root = results_copy(tmp_path, "authors_2019", "authors_factors")  # a claim reads the factor study's
    claims = root / "authors_2019" / "claims.toml"
    # Over the best 50 the 3 -> 6 and 6 -> 3 cells overlap: "3 -> 6 beats 6 -> 3" is unresolved there.
    text = claims.read_text().replace(
        'id = "three_to_six_against_six_to_three_top50"\nsays = "over the best 50 the same two cells do not '
        'separate"\nstated = "unresolved"',
        'id = "three_to_six_against_six_to_three_top50"\nsays = "over the best 50 the same two cells do not '
        'separate"\nstated = "holds"')
    assert text != claims.read_text()
    claims.write_text(text)
    assert main(["claims", "authors_2019", "--root", str(root)]) == 1
    assert "three_to_six_against_six_to_three_top50 computes unresolved, stated holds" in capsys.readouterr().out


def test_a_stale_number_in_a_text_fails_and_write_renders_it_from_the_data(tmp_path, capsys):
    root = results_copy(tmp_path, "kinematic")
    notes = root / "kinematic" / "notes.md"
    fresh = notes.read_text()
    stale = fresh.replace("<!-- claim: kinematic/gap_unresolved -->-7.2 [-17.8, +3.1]<!-- end claim -->",
                          "<!-- claim: kinematic/gap_unresolved -->-4.0 [-15.0, +7.0]<!-- end claim -->")
    assert stale != fresh
    notes.write_text(stale)
    assert main(["claims", "--all", "--root", str(root)]) == 1
    assert "stale" in capsys.readouterr().out
    assert main(["claims", "--all", "--write", "--root", str(root)]) == 0
    assert notes.read_text() == fresh


def write_claim(root: Path, body: str) -> Path:
    result = root / "toy"
    result.mkdir(parents=True)
    (result / "table.csv").write_text("variant,part,success,ci_low,ci_high\na,diagonal,0.5,0.4,0.6\n")
    (result / "claims.toml").write_text("[[claims]]\n" + body)
    return result


GOOD = ('id = "toy_claim"\nsays = "a is above 30 %"\nstated = "holds"\ntest = "above"\nvalue = 0.3\n'
        'measures.a = { file = "table.csv", where = { variant = "a", part = "diagonal" } }\n')


@pytest.mark.parametrize("change, message", [
    (('"table.csv"', '"missing.csv"'), r"claims\[0\] \(toy_claim\)\.measures\.a\.file: no file .*missing\.csv"),
    (('part = "diagonal"', 'phase = "diagonal"'), r"\(toy_claim\)\.measures\.a\.where: column 'phase' is not in the file"),
    (('variant = "a"', 'variant = "b"'), r"\(toy_claim\)\.measures\.a\.where: expected one row of table\.csv, 0 match"),
    (('part = "diagonal" }', 'part = "diagonal" }, column = "gap"'), r"\(toy_claim\)\.measures\.a\.column: expected a column"),
    (('test = "above"', 'test = "bigger"'), r"\(toy_claim\)\.test: expected one of above"),
    (('stated = "holds"', 'stated = "likely"'), r"\(toy_claim\)\.stated: expected one of holds, unresolved, false"),
    (("value = 0.3", 'value = "a third"'), r"\(toy_claim\)\.value: test above takes a number"),
])
def test_a_bad_claim_is_refused_in_one_line_naming_the_claim_and_field(tmp_path, capsys, change, message):
    result = write_claim(tmp_path / "docs" / "results", GOOD.replace(*change))
    with pytest.raises(ValueError, match=message):
        check_result(result)
    assert main(["claims", "toy", "--root", str(result.parent)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "toy_claim" in err and "Traceback" not in err


def test_the_good_toy_claim_holds(tmp_path):
    [verdict] = check_result(write_claim(tmp_path, GOOD))
    assert (verdict.verdict, verdict.shown) == ("holds", "50.0 [40.0, 60.0]")


def test_top_mean_recomputes_the_authors_selection_from_a_per_seed_table(tmp_path):
    """The mean of the k best seeds ranked by 10 %, then 30 %: seeds 2 and 0 tie at 10 % and 2 wins
    at 30 %; the 50 % cell is the mean of the same kept seeds, not of that level's best."""
    rows = ["train_agents,run_agents,noise,physics,seed,success"]
    per_seed = {0.1: [0.9, 0.2, 0.9, 0.5], 0.3: [0.1, 0.8, 0.7, 0.6], 0.5: [0.0, 1.0, 0.3, 0.9]}
    for noise, successes in per_seed.items():
        rows += [f"3,6,{noise},kinematic,{seed},{s}" for seed, s in enumerate(successes)]
    (tmp_path / "per_seed.csv").write_text("\n".join(rows) + "\n")
    spec = {"file": "per_seed.csv", "where": {"train_agents": 3, "run_agents": 6}, "statistic": "top_mean",
            "k": 2, "rank_by": [0.1, 0.3], "noise": 0.5}
    got = measure(tmp_path, spec, "m")
    kept = top_seeds(np.array([per_seed[p] for p in (0.1, 0.3, 0.5)]).T, [0, 1], 2)[0]
    assert sorted(kept.tolist()) == [0, 2]  # 0.9 and 0.9 at 10 %, seed 1 and 3 out
    assert got.value == pytest.approx((0.0 + 0.3) / 2)


def test_a_finding_is_a_difference_that_survives_the_correction(tmp_path):
    (tmp_path / "differences.csv").write_text(
        "variant,reference,noise,part,difference,ci_low,ci_high,verdict\n"
        "x,base,0.1,down - up,0.2,0.05,0.35,finding\n")
    claim = ('id = "x_finding"\nsays = "x moves down - up"\nstated = "holds"\ntest = "finding"\n'
             'measures.d = { file = "differences.csv", where = { variant = "x", part = "down - up" } }\n')
    (tmp_path / "claims.toml").write_text("[[claims]]\n" + claim)
    header = "variant,reference,noise,part,difference,p_value,family,method,adjusted_p,survives\n"
    for survives, verdict in (("true", "holds"), ("false", "unresolved")):
        (tmp_path / "multiple_comparisons.csv").write_text(
            header + f"x,base,0.1,down - up,0.2,0.004,declared,holm,0.03,{survives}\n")
        assert check_result(tmp_path)[0].verdict == verdict
