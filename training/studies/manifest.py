"""A committed result's manifest, `docs/results/R/result.toml`: the commands that produced it, its
networks' directory, its study file, and each table that can be rebuilt from the committed networks.

`boxpush regenerate NAME` (and `scripts/regenerate.sh NAME`) plays again one table (NAME = the
table's name) or every table of a result (NAME = R) into a scratch directory and compares every committed
`transfer*.csv` / `transfer*.md` with its rebuilt twin byte for byte. Adding a result means adding
its directory with this one file; nothing else lists the results.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import tomllib

from training.studies.studyfile import checked_keys

ROOT = Path(__file__).resolve().parents[2]
RESULTS_DIR = ROOT / "docs" / "results"
MANIFEST_FILE = "result.toml"
MANIFEST_KEYS = ("question", "produced_by", "networks", "study", "tables")
TABLE_KEYS = ("name", "dir", "argv", "networks", "rebuilt", "minutes")
COMPARED = ("transfer*.csv", "transfer*.md")  # the table files a rebuild must reproduce


@dataclass(frozen=True)
class Table:
    """One table of a result, rebuilt by `boxpush ARGV` with {networks} and {out} filled in."""
    name: str
    result: str
    committed: Path  # the committed directory of the table
    argv: tuple[str, ...]
    networks: str
    rebuilt: str  # where under the scratch directory the rebuilt table lands
    minutes: float | None

    def command(self, out: Path) -> list[str]:
        return [a.replace("{networks}", self.networks).replace("{out}", str(out)) for a in self.argv]


@dataclass(frozen=True)
class Manifest:
    result: str
    question: str
    produced_by: tuple[str, ...]
    networks: str
    study: str
    tables: tuple[Table, ...]


def _text(data: dict, key: str, where: str, default: str | None = None) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise ValueError(f"{where}: {key}: expected a string, got {value!r}")
    return value


def read_manifest(result_dir: Path) -> Manifest:
    """The checked manifest of `result_dir`; a ValueError naming the file and the key."""
    path = result_dir / MANIFEST_FILE
    where = str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{where}: no manifest; every docs/results/R has one") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{where} cannot be parsed ({err})") from None
    checked_keys(data, MANIFEST_KEYS, where)
    produced = data.get("produced_by")
    if not isinstance(produced, list) or not produced or not all(isinstance(c, str) for c in produced):
        raise ValueError(f"{where}: produced_by: expected a list of command lines, got {produced!r}")
    networks = _text(data, "networks", where, "")
    for key in ("networks", "study"):
        named = _text(data, key, where, "")
        if named and not (ROOT / named).exists():
            raise ValueError(f"{where}: {key}: {named} does not exist")
    tables = []
    for i, item in enumerate(data.get("tables", [])):
        here = f"{where}: tables[{i}]"
        checked_keys(item, TABLE_KEYS, here)
        argv = item.get("argv")
        if not isinstance(argv, list) or not argv or not all(isinstance(a, str) for a in argv):
            raise ValueError(f"{here}: argv: expected a list of boxpush arguments, got {argv!r}")
        minutes = item.get("minutes")
        if minutes is not None and not isinstance(minutes, int | float):
            raise ValueError(f"{here}: minutes: expected a number, got {minutes!r}")
        tables.append(Table(_text(item, "name", here), result_dir.name,
                            result_dir / _text(item, "dir", here, "."), tuple(argv),
                            _text(item, "networks", here, networks), _text(item, "rebuilt", here, "."),
                            minutes))
    return Manifest(result_dir.name, _text(data, "question", where), tuple(produced), networks,
                    _text(data, "study", where, ""), tuple(tables))


def every_manifest(root: Path = RESULTS_DIR) -> list[Manifest]:
    return [read_manifest(d) for d in sorted(root.iterdir()) if d.is_dir()]


def tables_named(name: str, root: Path = RESULTS_DIR) -> list[Table]:
    """The table called `name`, else every table of the result `name` (a table's name comes first:
    `kinematic` is the 1000-episode table alone, as before manifests); a ValueError listing both."""
    manifests = every_manifest(root)
    found = [t for m in manifests for t in m.tables if t.name == name]
    if found:
        return found
    for manifest in manifests:
        if manifest.result == name:
            if not manifest.tables:
                raise ValueError(f"NAME: result {name!r} has no table to rebuild from committed networks")
            return list(manifest.tables)
    names = [t.name for m in manifests for t in m.tables] + [m.result for m in manifests if m.tables]
    raise ValueError(f"NAME: expected a table or a result, one of {sorted(set(names))}, got {name!r}")


def compare_tables(committed: Path, rebuilt: Path) -> list[tuple[Path, bool]]:
    """(committed file, identical?) for every table file the committed directory holds."""
    files = sorted(f for pattern in COMPARED for f in committed.glob(pattern))
    return [(f, (rebuilt / f.name).is_file() and (rebuilt / f.name).read_bytes() == f.read_bytes())
            for f in files]


def regenerate(name: str, out: Path, echo=print, root: Path = RESULTS_DIR) -> bool:
    """Rebuild the tables `name` names into `out` (one subdirectory per table) and compare them
    with the committed files; True when every one is identical. Each table runs as its own
    `boxpush` process, as a user's command would."""
    boxpush = str(Path(sys.executable).parent / "boxpush")
    same = True
    for table in tables_named(name, root):
        scratch = out / table.name
        scratch.mkdir(parents=True, exist_ok=True)
        command = table.command(scratch)
        echo(f"regenerate: {table.name}: boxpush {' '.join(command)}")
        if subprocess.run([boxpush, *command], cwd=ROOT).returncode != 0:  # its own error printed above
            raise ValueError(f"NAME: table {table.name!r}: `boxpush {command[0]}` failed; nothing compared")
        compared = compare_tables(table.committed, scratch / table.rebuilt)
        if not compared:
            echo(f"new: {table.committed} holds nothing to compare with")
        for path, identical in compared:
            echo(f"identical: {path.relative_to(ROOT)}" if identical else
                 f"DIFFERS:   {path.relative_to(ROOT)} (rebuilt: {scratch / table.rebuilt / path.name})")
            same &= identical
    return same
