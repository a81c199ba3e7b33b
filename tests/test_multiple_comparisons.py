"""A study difference is a finding only after a multiple-comparison correction (Holm for
the declared family, Benjamini-Hochberg for the exploratory rest), and a study file's amendments
are parsed, checked and shown."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import tomllib

from training.reports.ablate_report import amendment_lines
from training.stats import benjamini_hochberg_adjusted, bootstrap_p_value, holm_adjusted
from training.studies.ablate import comparison_rows, difference_rows, parse_study
from training.studies.scaling import parse_scaling
from training.studies.transfer import TransferCell

# Holm (1979) and Benjamini & Hochberg (1995) by hand for p = (0.01, 0.04, 0.03, 0.005), m = 4:
# sorted 0.005, 0.01, 0.03, 0.04 -> Holm 4*0.005, 3*0.01, 2*0.03, 1*0.04 made non-decreasing
# = 0.02, 0.03, 0.06, 0.06; BH 0.005*4/1, 0.01*4/2, 0.03*4/3, 0.04*4/4 made non-increasing from
# the top = 0.02, 0.02, 0.04, 0.04.
P = [0.01, 0.04, 0.03, 0.005]


def test_holm_by_hand():
    assert holm_adjusted(P) == pytest.approx([0.03, 0.06, 0.06, 0.02])


def test_benjamini_hochberg_by_hand():
    assert benjamini_hochberg_adjusted(P) == pytest.approx([0.02, 0.04, 0.04, 0.02])


def test_adjusted_p_values_are_capped_at_1_and_never_below_the_raw_ones():
    raw = [0.9, 0.5, 0.7, 0.2, 0.04]
    for adjust in (holm_adjusted, benjamini_hochberg_adjusted):
        adjusted = adjust(raw)
        assert all(p <= a <= 1.0 for p, a in zip(raw, adjusted))
    assert holm_adjusted([0.3]) == [0.3] and benjamini_hochberg_adjusted([0.3]) == [0.3]


def test_bootstrap_p_value_counts_the_smaller_tail_with_plus_one():
    # 10 resamples, 2 at or below 0: p = 2 * (2 + 1) / 11
    resampled = np.array([-0.1, 0.0, 0.1, 0.2, 0.3, 0.1, 0.2, 0.4, 0.5, 0.1])
    assert bootstrap_p_value(resampled) == pytest.approx(6 / 11)
    assert bootstrap_p_value(-resampled) == pytest.approx(6 / 11)  # two-sided: symmetric
    assert bootstrap_p_value(np.full(999, 0.3)) == pytest.approx(2 / 1000)  # never 0
    assert bootstrap_p_value(np.zeros(50)) == 1.0  # capped


SIZES = (3, 4)
BASE = {(3, 3): [0.9, 0.7, 0.8, 0.6, 1.0], (3, 4): [0.5, 0.2, 0.4, 0.3, 0.6],
        (4, 3): [0.4, 0.5, 0.1, 0.3, 0.2], (4, 4): [0.8, 0.9, 0.7, 0.9, 0.6]}


def cells(per_run: dict[tuple[int, int], list[float]]) -> list[TransferCell]:
    return [TransferCell(n, m, 0.1, "kinematic", float(np.mean(runs)), 0.0, 1.0, 100, len(runs), tuple(runs))
            for (n, m), runs in per_run.items()]


def study(*extra: dict):
    return parse_study({"team_sizes": list(SIZES), "noises": [0.1], "variant": [
        {"name": "baseline", "kind": "train", "hypothesis": "as today"}, *extra]})


def test_a_shift_on_every_seed_survives_holm_and_a_copy_of_the_reference_does_not():
    shifted = {k: [v + 0.3 if k[0] > k[1] else v for v in runs] for k, runs in BASE.items()}
    s = study({"name": "down_up", "kind": "train", "hypothesis": "a lower triangle"},
              {"name": "copy", "kind": "train", "hypothesis": "nothing changes"},
              {"name": "late", "kind": "train", "hypothesis": "added later", "added_after_results": True})
    results = {"baseline": (cells(BASE), {}), "down_up": (cells(shifted), {}), "copy": (cells(BASE), {}),
               "late": (cells(shifted), {})}
    rows = comparison_rows(s, difference_rows(s, results))
    declared = {r["variant"]: r for r in rows if r["family"] == "declared"}
    # the declared family: the down - up at 10 % of each variant declared before results
    assert set(declared) == {"down_up", "copy"}
    assert all(r["part"] == "down - up" and r["method"] == "holm" for r in declared.values())
    # +0.3 on every seed: every resample's difference is +0.3, p = 2/10001; Holm over 2: 4/10001
    assert float(declared["down_up"]["p_value"]) == pytest.approx(2 / 10001, abs=5e-5)
    assert float(declared["down_up"]["adjusted_p"]) == pytest.approx(4 / 10001, abs=5e-5)
    assert declared["down_up"]["survives"] == "true"
    assert declared["copy"]["p_value"] == "1.0000" and declared["copy"]["survives"] == "false"
    # a variant added after results is exploratory in every part, its down - up too
    late = [r for r in rows if r["variant"] == "late"]
    assert {r["family"] for r in late} == {"exploratory"} and {r["method"] for r in late} == {"benjamini-hochberg"}
    assert next(r for r in late if r["part"] == "down - up")["survives"] == "true"
    assert len(rows) == 3 * 4  # every difference once: 3 variants x 4 parts


AMENDMENT = {"commit": "70575d2", "date": "2026-12-14", "change": "viscous_off_40 added",
             "why": "the two best readings combined", "results_seen": True}


def test_amendments_are_parsed_and_shown():
    s = parse_study({"variant": [{"name": "baseline", "kind": "train", "hypothesis": "h"}],
                     "amendments": [AMENDMENT, {**AMENDMENT, "commit": "895478f", "results_seen": False}]})
    assert [a.commit for a in s.amendments] == ["70575d2", "895478f"]
    text = "\n".join(amendment_lines(s))
    assert "2 amendment(s)" in text and "1 of them after results had been seen" in text
    assert "| 70575d2 | 2026-12-14 | viscous_off_40 added | the two best readings combined | yes |" in text
    none = parse_study({"variant": [{"name": "baseline", "kind": "train", "hypothesis": "h"}]})
    assert "None: every line of the study file stands as it was declared" in "\n".join(amendment_lines(none))


@pytest.mark.parametrize("change, message", [
    ({"commit": "xyz"}, r"amendments 1: commit: expected a git commit"),
    ({"date": "14 Dec"}, r"amendments 1: date: expected YYYY-MM-DD"),
    ({"results_seen": "yes"}, r"amendments 1: results_seen: expected true or false"),
    ({"why": " "}, r"amendments 1: why: expected a sentence"),
    ({"extra": 1}, r"amendments 1: expected exactly the keys"),
])
def test_a_bad_amendment_is_refused_naming_the_entry_and_key(change, message):
    with pytest.raises(ValueError, match=message):
        parse_study({"variant": [{"name": "b", "kind": "train", "hypothesis": "h"}],
                     "amendments": [{**AMENDMENT, **change}]})


def test_the_committed_study_files_carry_their_amendments():
    """Each declared study file was changed after results were seen (variants added, budgets cut):
    its amendments say so, at least one of them with results_seen."""
    root = Path(__file__).resolve().parents[1] / "studies"
    for name in ("paper_readings", "authors_factors", "scaling"):
        data = tomllib.loads((root / f"{name}.toml").read_text())
        parsed = parse_scaling(data) if name == "scaling" else parse_study(data)
        assert any(a.results_seen for a in parsed.amendments), name
        if name != "scaling":  # every variant added after results has its amendment
            late = [v.name for v in parsed.variants if v.added_after_results]
            assert all(any(v in a.change for a in parsed.amendments) for v in late), (name, late)
