"""`boxpush claims`: every result a text states, checked against the committed data.

A result directory docs/results/R may hold `claims.toml`, one `[[claims]]` table per statement its
notes.md, REPORT.md or the README makes:

    [[claims]]
    id = "diagonal_below_paper"          # cited in prose as <!-- claim: R/ID -->...<!-- end claim -->
    says = "the diagonal at 10 % noise is below the paper's 94.4 % (p. 9, Table 2)"
    stated = "holds"                     # what the prose states: holds, unresolved or false
    test = "below"                       # how the verdict is computed (TESTS)
    value = 0.944                        # the number the test compares with, where it takes one
    [claims.measures.diagonal]           # named measures, each one row or one statistic of a csv
    file = "eval_authors/transfer_summary.csv"
    where = { selection = "all 100 seeds", noise = 0.1, part = "diagonal" }

A measure is a row of a committed csv (`file`, relative to R, and `where`, the values its columns
must hold; numbers compare as numbers), read as its `column` (default: success, difference or
value, whichever the file has) with the row's 95 % interval (ci_low, ci_high) where the file gives
one; or a statistic over the rows `where` selects: `statistic = "count"` of the rows whose `column`
passes `condition` ({below, above, equals}), "mean" of `column`, "width" (ci_high - ci_low of the
one row), or "top_mean" (the mean of the `k` best seeds of a per-seed table, ranked by `rank_by`,
the authors' selection; `training.stats.top_seeds`).

A verdict is computed from the intervals alone, never from the prose:
- holds: the intervals separate in the stated direction (or a point statistic meets its test);
- false: they separate the other way (or the statistic fails);
- unresolved: they overlap, so the data do not decide.
`boxpush claims --all` exits 1 when a verdict is not what the prose states: a claim stated as
holding that computes as unresolved or false, and also a claim the prose calls unresolved that the
data decide. Two measures compare by whether their intervals overlap, which is conservative for
paired designs; where a paired difference is committed (differences.csv), a claim tests that row.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomllib

from sim.atomic import write_text
from training.stats import top_seeds

RESULTS_DIR = Path(__file__).resolve().parents[2] / "docs" / "results"
CLAIMS_FILE = "claims.toml"
VERDICTS = ("holds", "unresolved", "false")
# test: the measures it takes (None: any number, at least two) and whether it takes `value`.
TESTS = {
    "above": (1, True), "below": (1, True), "inside": (1, True), "outside": (1, True),
    "positive": (1, False), "negative": (1, False), "excludes_zero": (1, False),
    "includes_zero": (1, False),
    "greater": (2, False), "order": (None, False), "best": (None, False), "worst": (None, False),
    "equals": (1, True), "between": (1, True), "ratio_between": (2, True), "same": (2, False),
    "finding": (1, False),
}
CORRECTIONS_FILE = "multiple_comparisons.csv"  # beside a study's differences.csv (training.studies.ablate)
STATISTICS = ("row", "count", "mean", "width", "top_mean")
VALUE_COLUMNS = ("success", "difference", "value")
CLAIM_REF = re.compile(r"<!-- claim: ([\w-]+)/([\w-]+) -->(.*?)<!-- end claim -->", flags=re.S)
CLAIMS_BLOCK = re.compile(r"(<!-- generated: claims -->\n)(.*?)(<!-- end generated: claims -->)", flags=re.S)


@dataclass(frozen=True)
class Measured:
    """A measure's value with its 95 % interval (low == high == value for a point statistic)."""

    value: float
    low: float
    high: float
    has_interval: bool
    row: dict | None = None  # the csv row a row measure read, for the "finding" test


@dataclass(frozen=True)
class Verdict:
    result: str
    claim_id: str
    says: str
    stated: str
    verdict: str
    shown: str  # the measured numbers, as prose cites them

    @property
    def agrees(self) -> bool:
        return self.verdict == self.stated


def _number(text: str) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _matches(row: dict, where: dict, where_name: str) -> bool:
    for column, wanted in where.items():
        if column not in row:
            raise ValueError(f"{where_name}: column {column!r} is not in the file (it has {sorted(row)})")
        if not any(_equal(row[column], one) for one in (wanted if isinstance(wanted, list) else [wanted])):
            return False
    return True


def _equal(have: str, wanted) -> bool:
    """A csv cell against a claims.toml value: booleans as csv writes them (true/false or True/False),
    numbers as numbers, the rest as text."""
    if isinstance(wanted, bool):
        return have.lower() == str(wanted).lower()
    if isinstance(wanted, (int, float)):
        return _number(have) is not None and math.isclose(float(have), wanted, rel_tol=0, abs_tol=1e-9)
    return have == str(wanted)


def read_rows(path: Path, name: str) -> list[dict]:
    if not path.is_file():
        raise ValueError(f"{name}: no file {path}")
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _value_column(row: dict, spec: dict, name: str) -> str:
    column = spec.get("column")
    if column is None:
        column = next((c for c in VALUE_COLUMNS if c in row), None)
    if column is None or column not in row:
        raise ValueError(f"{name}.column: expected a column of the file ({sorted(row)}), got {column!r}")
    return column


def measure(result_dir: Path, spec: dict, name: str) -> Measured:
    """The value (and interval) a measure table of a claim names, from the file it names."""
    if not isinstance(spec, dict) or "file" not in spec:
        raise ValueError(f"{name}: expected a table with file = '...' (a csv under {result_dir})")
    statistic = spec.get("statistic", "row")
    if statistic not in STATISTICS:
        raise ValueError(f"{name}.statistic: expected one of {', '.join(STATISTICS)}, got {statistic!r}")
    rows = read_rows(result_dir / spec["file"], f"{name}.file")
    where = spec.get("where", {})
    chosen = [r for r in rows if _matches(r, where, f"{name}.where")] if rows else []
    if statistic in ("row", "width"):
        if len(chosen) != 1:
            raise ValueError(f"{name}.where: expected one row of {spec['file']}, {len(chosen)} match {where}")
        row = chosen[0]
        value = float(row[_value_column(row, spec, name)])
        if "ci_low" in row and _number(row["ci_low"]) is not None:
            low, high = float(row["ci_low"]), float(row["ci_high"])
            if statistic == "width":
                return Measured(high - low, high - low, high - low, False)
            return Measured(value, low, high, True, row)
        if statistic == "width":
            raise ValueError(f"{name}.statistic: width needs a row with ci_low and ci_high")
        return Measured(value, value, value, False, row)
    if not chosen:
        raise ValueError(f"{name}.where: no row of {spec['file']} matches {where}")
    column = _value_column(chosen[0], spec, name)
    values = np.array([float(r[column]) for r in chosen])
    if statistic == "mean":
        v = float(values.mean())
    elif statistic == "count":
        condition = spec.get("condition", {})
        passes = np.ones(len(values), dtype=bool)
        for key, bound in condition.items():
            if key == "below":
                passes &= values < bound
            elif key == "above":
                passes &= values > bound
            elif key == "equals":
                passes &= np.isclose(values, bound, rtol=0, atol=1e-9)
            else:
                raise ValueError(f"{name}.condition: expected below, above or equals, got {key!r}")
        v = float(passes.sum())
    else:  # top_mean: the authors' selection, recomputed from every seed's success
        k = spec.get("k")
        rank_by = spec.get("rank_by")
        if not isinstance(k, int) or not isinstance(rank_by, list) or not rank_by:
            raise ValueError(f"{name}: top_mean needs k (an integer) and rank_by (a list of noise levels)")
        noise = spec.get("noise")
        if noise is None:
            raise ValueError(f"{name}.noise: top_mean needs the noise level whose mean it reports")
        seeds = sorted({int(r["seed"]) for r in chosen})
        levels = sorted({float(r["noise"]) for r in chosen})
        table = np.full((len(seeds), len(levels)), np.nan)
        for r in chosen:
            table[seeds.index(int(r["seed"])), levels.index(float(r["noise"]))] = float(r[column])
        if np.isnan(table).any() or any(p not in levels for p in rank_by) or noise not in levels:
            raise ValueError(f"{name}: the rows chosen do not give every seed at every level "
                             f"({levels}) that rank_by {rank_by} and noise {noise} need")
        kept = top_seeds(table, [levels.index(p) for p in rank_by], k)[0]
        v = float(table[kept, levels.index(noise)].mean())
    return Measured(v, v, v, False)


def _separate(a: Measured, b: Measured) -> str:
    """a above b: holds where a's interval lies above b's, false where below, else unresolved."""
    if a.low > b.high:
        return "holds"
    if a.high < b.low:
        return "false"
    return "unresolved"


def _point(x: float) -> Measured:
    return Measured(x, x, x, False)


def decide(test: str, measured: list[Measured], value) -> str:
    """The verdict of `test` on the measures (in their order) and the claim's `value`."""
    first = measured[0]
    if test in ("above", "positive"):
        return _separate(first, _point(0.0 if test == "positive" else value))
    if test in ("below", "negative"):
        return _separate(_point(0.0 if test == "negative" else value), first)
    if test == "excludes_zero":
        return "holds" if first.low > 0 or first.high < 0 else "unresolved"
    if test == "includes_zero":  # the prose says the data do not separate from 0
        return "holds" if first.low <= 0 <= first.high else "false"
    if test == "inside":
        return "holds" if first.low <= value <= first.high else "false"
    if test == "outside":
        return "false" if first.low <= value <= first.high else "holds"
    if test == "equals":
        return "holds" if math.isclose(first.value, value, rel_tol=0, abs_tol=1e-9) else "false"
    if test == "between":
        return "holds" if value[0] <= first.value <= value[1] else "false"
    if test == "ratio_between":
        ratio = first.value / measured[1].value
        return "holds" if value[0] <= ratio <= value[1] else "false"
    if test == "same":  # two point statistics, e.g. a table and its recomputation
        return "holds" if math.isclose(first.value, measured[1].value, rel_tol=0, abs_tol=1e-9) else "false"
    if test == "greater":
        return _separate(measured[0], measured[1])
    if test == "order":
        pairs = list(zip(measured, measured[1:]))
    elif test == "best":  # the first above every other
        pairs = [(first, other) for other in measured[1:]]
    else:  # worst: the first below every other
        pairs = [(other, first) for other in measured[1:]]
    verdicts = [_separate(a, b) for a, b in pairs]
    if "false" in verdicts:
        return "false"
    return "holds" if all(v == "holds" for v in verdicts) else "unresolved"


def survives(result_dir: Path, measures: dict, measured: Measured, name: str) -> str:
    """The "finding" test: a difference (a row of a study's differences.csv) holds only where the
    multiple-comparison correction beside it (CORRECTIONS_FILE) keeps it; else it is unresolved,
    whatever its interval."""
    spec = next(iter(measures.values()))
    row = measured.row
    keys = ("variant", "reference", "noise", "part")
    if row is None or any(k not in row for k in keys):
        raise ValueError(f"{name}: the finding test takes one row of a differences.csv (with {', '.join(keys)})")
    path = (result_dir / spec["file"]).parent / CORRECTIONS_FILE
    rows = [r for r in read_rows(path, f"{name}.file (its {CORRECTIONS_FILE})")
            if all(r[k] == row[k] for k in keys)]
    if len(rows) != 1:
        raise ValueError(f"{name}: {path} holds {len(rows)} rows for {[row[k] for k in keys]}, expected one")
    return "holds" if rows[0]["survives"] == "true" else "unresolved"


def _fmt(m: Measured, scale: float, signed: bool, digits: int) -> str:
    def one(x: float) -> str:
        return f"{scale * x:+.{digits}f}" if signed else f"{scale * x:.{digits}f}"

    return f"{one(m.value)} [{one(m.low)}, {one(m.high)}]" if m.has_interval else one(m.value)


def check_claim(result: str, result_dir: Path, item: object, where: str, seen: set[str]) -> Verdict:
    if not isinstance(item, dict):
        raise ValueError(f"{where}: expected a table, got {item!r}")
    claim_id = item.get("id")
    if not isinstance(claim_id, str) or not re.fullmatch(r"[\w-]+", claim_id):
        raise ValueError(f"{where}.id: expected a name of letters, digits, _ and -, got {claim_id!r}")
    if claim_id in seen:
        raise ValueError(f"{where}.id: {claim_id!r} is used twice")
    seen.add(claim_id)
    where = f"{where} ({claim_id})"
    unknown = set(item) - {"id", "says", "stated", "test", "value", "measures", "format"}
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}")
    stated = item.get("stated")
    if stated not in VERDICTS:
        raise ValueError(f"{where}.stated: expected one of {', '.join(VERDICTS)}, got {stated!r}")
    test = item.get("test")
    if test not in TESTS:
        raise ValueError(f"{where}.test: expected one of {', '.join(TESTS)}, got {test!r}")
    arity, takes_value = TESTS[test]
    measures = item.get("measures")
    if not isinstance(measures, dict) or not measures:
        raise ValueError(f"{where}.measures: expected named measure tables")
    if (arity is not None and len(measures) != arity) or (arity is None and len(measures) < 2):
        raise ValueError(f"{where}.measures: test {test} takes {arity or 'two or more'} measure(s), "
                         f"got {len(measures)}")
    value = item.get("value")
    if takes_value:
        pair = test in ("between", "ratio_between")
        ok = (isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value)
              if pair else isinstance(value, (int, float)) and not isinstance(value, bool))
        if not ok:
            raise ValueError(f"{where}.value: test {test} takes {'[low, high]' if pair else 'a number'}, "
                             f"got {value!r}")
    elif value is not None:
        raise ValueError(f"{where}.value: test {test} takes no value")
    fmt = item.get("format", {})
    scale, signed, digits = fmt.get("scale", 100), fmt.get("signed", False), fmt.get("digits", 1)
    measured = {name: measure(result_dir, spec, f"{where}.measures.{name}")
                for name, spec in measures.items()}
    verdict = (survives(result_dir, measures, next(iter(measured.values())), f"{where}.measures")
               if test == "finding" else decide(test, list(measured.values()), value))
    if len(measured) == 1:
        shown = _fmt(next(iter(measured.values())), scale, signed, digits)
    else:
        shown = "; ".join(f"{name} {_fmt(m, scale, signed, digits)}" for name, m in measured.items())
    return Verdict(result, claim_id, str(item.get("says", "")), stated, verdict, shown)


def check_result(result_dir: Path) -> list[Verdict]:
    """Every claim of `result_dir`/claims.toml with its verdict, in the file's order."""
    path = result_dir / CLAIMS_FILE
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"result: no {CLAIMS_FILE} in {result_dir}") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML ({err})") from None
    items = data.get("claims")
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: expected [[claims]] tables")
    seen: set[str] = set()
    return [check_claim(result_dir.name, result_dir, item, f"{path}: claims[{k}]", seen)
            for k, item in enumerate(items)]


def claims_table(verdicts: list[Verdict]) -> str:
    """The markdown table a REPORT.md shows: each claim, what it says, the numbers, the verdict."""
    lines = ["| claim | says | measured | verdict | the text states |", "|---|---|---|---|---|"]
    for v in verdicts:
        mark = v.verdict if v.agrees else f"**{v.verdict}**"
        lines.append(f"| `{v.claim_id}` | {v.says} | {v.shown} | {mark} | {v.stated} |")
    return "\n".join(lines)


def claims_block(verdicts: list[Verdict]) -> str:
    """The body of a REPORT.md's `<!-- generated: claims -->` block."""
    held = sum(v.agrees for v in verdicts)
    return (f"Each statement of this result's texts, its verdict computed from the committed files "
            f"by `boxpush claims` ({CLAIMS_FILE}): holds where the 95 % intervals separate in the "
            f"stated direction, false where they separate the other way, unresolved where they "
            f"overlap. {held} of {len(verdicts)} verdicts are what the texts state.\n\n"
            + claims_table(verdicts))


def expand_references(text: str, verdicts: dict[tuple[str, str], Verdict], where: str) -> str:
    """`text` with every `<!-- claim: R/ID -->...<!-- end claim -->` holding that claim's numbers."""
    def one(match: re.Match) -> str:
        key = (match[1], match[2])
        if key not in verdicts:
            raise ValueError(f"{where}: claim {match[1]}/{match[2]} is in no {CLAIMS_FILE}")
        return f"<!-- claim: {match[1]}/{match[2]} -->{verdicts[key].shown}<!-- end claim -->"

    return CLAIM_REF.sub(one, text)


def all_results(root: Path = RESULTS_DIR) -> list[Path]:
    return sorted(p.parent for p in root.glob(f"*/{CLAIMS_FILE}"))


def render(text: str, where: str, verdicts: dict[tuple[str, str], Verdict], report_of: str | None) -> str:
    """`text` with its claim references expanded and, for the REPORT.md of result `report_of`,
    its claims block (appended as a "## Claims" section where it has none)."""
    new = expand_references(text, verdicts, where)
    mine = [v for v in verdicts.values() if v.result == report_of]
    if not mine:
        return new
    block = claims_block(mine)
    if CLAIMS_BLOCK.search(new):
        return CLAIMS_BLOCK.sub(lambda m: m.group(1) + block + "\n" + m.group(3), new)
    return (new.rstrip("\n") + "\n\n## Claims\n\n<!-- generated: claims -->\n" + block
            + "\n<!-- end generated: claims -->\n")


def every_verdict(root: Path) -> dict[tuple[str, str], Verdict]:
    return {(v.result, v.claim_id): v for d in all_results(root) for v in check_result(d)}


def rendered_texts(verdicts: dict[tuple[str, str], Verdict], texts: list[Path]) -> dict[Path, str]:
    """{file: its text as the claims render it}: the REPORT.md claims blocks and every reference."""
    return {path: render(path.read_text(), str(path), verdicts,
                         path.parent.name if path.name == "REPORT.md" else None) for path in texts}


def claims_section(result_dir: Path, text: str) -> str:
    """A REPORT.md's `text` as a report writer leaves it: with the claims of `result_dir` (when it
    has a claims.toml) and the references to the claims of every result beside it expanded."""
    if not (result_dir / CLAIMS_FILE).is_file():
        return text
    verdicts = every_verdict(result_dir.parent)
    verdicts |= {(v.result, v.claim_id): v for v in check_result(result_dir)}
    return render(text, str(result_dir / "REPORT.md"), verdicts, result_dir.name)


def claim_texts(root: Path) -> list[Path]:
    """The texts that state results: every result's notes.md and REPORT.md, the results digest
    (docs/results/README.md) and the front-page README."""
    texts = [p for r in all_results(root) for p in (r / "notes.md", r / "REPORT.md") if p.is_file()]
    readmes = [root / "README.md", root.parents[1] / "README.md"]
    return texts + [p for p in readmes if p.is_file()]


def run_claims(root: Path, results: list[str], check_all: bool, write: bool, echo=print) -> int:
    """Check the claims of `results` (names or directories) or, with `check_all`, of every result
    and text; with `write`, render the texts. Prints each verdict through `echo`; the exit status:
    1 when a verdict is not what a text states or a text is stale, else 0."""
    if check_all == bool(results):
        raise ValueError("results: name results (R ...) or pass --all, not both or neither")
    dirs = (all_results(root) if check_all
            else [Path(r) if Path(r).is_dir() else root / r for r in results])
    verdicts = {}
    for d in dirs:
        for v in check_result(d):
            verdicts[(v.result, v.claim_id)] = v
            echo(f"{v.result:<18} {v.claim_id:<34} {v.verdict:<10} (stated {v.stated}) {v.shown}")
    wrong = [v for v in verdicts.values() if not v.agrees]
    texts = claim_texts(root) if check_all else [p for d in dirs for p in (d / "notes.md", d / "REPORT.md")
                                                  if p.is_file()]
    stale = []
    if check_all or write:
        every = verdicts if check_all else every_verdict(root) | verdicts
        fresh = rendered_texts(every, texts)
        if write:
            for path, text in fresh.items():
                if text != path.read_text():
                    write_text(path, text)
                    echo(f"claims: wrote {path}")
        else:
            stale = [str(p) for p, text in fresh.items() if text != p.read_text()]
            if stale:
                echo(f"claims: stale text(s), rewrite with boxpush claims --all --write: {', '.join(stale)}")
    disagreements = ", ".join(f"{v.result}/{v.claim_id} computes {v.verdict}, stated {v.stated}"
                              for v in wrong)
    echo(f"claims: {len(verdicts) - len(wrong)} of {len(verdicts)} verdicts as the texts state"
          + (f": {disagreements}" if wrong else ""))
    return 1 if wrong or stale else 0
