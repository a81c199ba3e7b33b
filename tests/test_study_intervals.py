"""Intervals on study differences: every study difference carries a paired seed-bootstrap interval and a
verdict, evaluate writes its summary as data, and a stored table is reused from wherever its
networks lie but never for other networks."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from training.studies.ablate import difference_rows, networks_digest, parse_study, same_table
from training.studies.transfer import (
    SUMMARY_COLUMNS,
    TransferCell,
    estimate_cells,
    summarise,
    summary_rows,
)

SIZES = (3, 4)
STUDY = {"team_sizes": list(SIZES), "noises": [0.1], "variant": [
    {"name": "baseline", "kind": "train", "hypothesis": "as today"},
    {"name": "same", "kind": "train", "hypothesis": "the baseline again"},
    {"name": "better_down", "kind": "train", "hypothesis": "down + 30 points"},
    {"name": "probe", "kind": "eval", "based_on": "same", "hypothesis": "an eval reading"},
    {"name": "own_reference", "kind": "train", "hypothesis": "against same", "reference": "same"},
]}


def cells(per_run: dict[tuple[int, int], list[float]]) -> list[TransferCell]:
    """Cells at noise 0.1 with the given per-seed successes."""
    return [TransferCell(n, m, 0.1, "kinematic", float(np.mean(runs)), 0.0, 1.0, 100, len(runs), tuple(runs))
            for (n, m), runs in per_run.items()]


BASE = {(3, 3): [0.9, 0.7, 0.8, 0.6, 1.0], (3, 4): [0.5, 0.2, 0.4, 0.3, 0.6],
        (4, 3): [0.4, 0.5, 0.1, 0.3, 0.2], (4, 4): [0.8, 0.9, 0.7, 0.9, 0.6]}


def test_a_variant_equal_to_its_reference_differs_by_exactly_0_and_is_unresolved():
    study = parse_study(STUDY)
    results = {"baseline": (cells(BASE), {}), "same": (cells(BASE), {})}
    rows = difference_rows(study, results)
    assert {r["variant"] for r in rows} == {"same"}
    for row in rows:  # paired resamples of identical tables: every resample's difference is 0
        assert (float(row["difference"]), float(row["ci_low"]), float(row["ci_high"])) == (0, 0, 0)
        assert row["verdict"] == "unresolved"


def test_a_shift_of_every_seed_is_a_finding_whose_interval_is_the_shift():
    """Down cells 0.3 higher on every seed: paired, every resample's down - up differs by +0.3, so
    the interval is [0.3, 0.3]; the diagonal is unchanged (exactly 0, unresolved)."""
    study = parse_study(STUDY)
    shifted = {k: [v + 0.3 if k[0] > k[1] else v for v in runs] for k, runs in BASE.items()}
    rows = {r["part"]: r for r in difference_rows(study, {"baseline": (cells(BASE), {}),
                                                          "better_down": (cells(shifted), {})})}
    for part in ("down", "down - up"):
        assert [float(rows[part][k]) for k in ("difference", "ci_low", "ci_high")] == pytest.approx([0.3] * 3)
        assert rows[part]["verdict"] == "finding"
    assert float(rows["up"]["difference"]) == 0 and rows["up"]["verdict"] == "unresolved"
    assert rows["diagonal"]["verdict"] == "unresolved"


def test_a_noisy_difference_straddling_0_is_unresolved_and_its_interval_holds_the_point():
    study = parse_study(STUDY)
    rng = np.random.default_rng(3)
    noisy = {k: list(np.clip(np.array(runs) + rng.normal(0, 0.2, 5), 0, 1)) for k, runs in BASE.items()}
    rows = difference_rows(study, {"baseline": (cells(BASE), {}), "better_down": (cells(noisy), {})})
    gap = next(r for r in rows if r["part"] == "down - up")
    low, point, high = float(gap["ci_low"]), float(gap["difference"]), float(gap["ci_high"])
    assert low <= point <= high and low < 0 < high
    assert gap["verdict"] == "unresolved"


def test_eval_variants_are_compared_with_their_train_variant_and_reference_overrides():
    study = parse_study(STUDY)
    results = {name: (cells(BASE), {}) for name in ("baseline", "same", "probe", "own_reference")}
    references = {r["variant"]: r["reference"] for r in difference_rows(study, results)}
    assert references == {"same": "baseline", "probe": "same", "own_reference": "same"}


def test_a_reference_that_is_no_variant_is_refused_naming_it():
    bad = {**STUDY, "variant": [*STUDY["variant"][:1],
                                {"name": "x", "kind": "train", "hypothesis": "h", "reference": "nothing"}]}
    with pytest.raises(ValueError, match="variant 'x': reference 'nothing' is no variant"):
        parse_study(bad)


def test_the_summary_csv_holds_the_summary_numbers():
    summaries = {"all 5 seeds": summarise(estimate_cells(cells(BASE), None))}
    rows = list(csv.DictReader(io.StringIO(
        "\n".join([",".join(SUMMARY_COLUMNS)] + [",".join(str(r[c]) for c in SUMMARY_COLUMNS)
                                                 for r in summary_rows(summaries)]))))
    found = {r["part"]: r for r in rows}
    assert set(found) == {"diagonal", "down", "up", "down - up"}
    assert float(found["diagonal"]["success"]) == pytest.approx(np.mean(BASE[3, 3] + BASE[4, 4]), abs=1e-4)
    assert float(found["down - up"]["success"]) == pytest.approx(np.mean(BASE[4, 3]) - np.mean(BASE[3, 4]),
                                                                 abs=1e-4)
    for r in rows:
        assert float(r["ci_low"]) <= float(r["success"]) + 1e-9 <= float(r["ci_high"]) + 2e-9


def test_a_stored_table_is_reused_from_another_place_but_not_for_other_networks(tmp_path):
    for place in ("a", "b"):
        for n in SIZES:
            run = tmp_path / place / f"n{n}_s0"
            run.mkdir(parents=True)
            (run / "networks.pt").write_bytes(f"nets {n}".encode())
    digest_a, digest_b = (networks_digest(tmp_path / p, SIZES, [0]) for p in ("a", "b"))
    assert digest_a == digest_b  # the same bytes in two places
    meta = {"train_variant": "v", "eval_episodes": 100, "runs": str(tmp_path / "a"), "networks_sha256": digest_a}
    assert same_table({**meta, "runs": "runs/elsewhere"}, meta) == []
    legacy = {k: v for k, v in meta.items() if k != "networks_sha256"}  # stored before digests
    assert same_table(legacy, meta) == []
    (tmp_path / "b" / "n4_s0" / "networks.pt").write_bytes(b"other networks")
    other = networks_digest(tmp_path / "b", SIZES, [0])
    assert other != digest_a
    assert same_table({**meta, "networks_sha256": other}, meta) == ["networks_sha256"]
    assert same_table({**meta, "eval_episodes": 1000}, meta) == ["eval_episodes"]
