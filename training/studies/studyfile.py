"""The study files' common grammar (studies/*.toml): the file itself, names, tables of known keys,
and the `amendments` list every study file carries. Read by both study kinds: the declared
variants of `boxpush ablate` (training.studies.ablate) and the recipes of `boxpush scale`
(training.studies.scaling)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import tomllib

AMENDMENT_KEYS = ("commit", "date", "change", "why", "results_seen")
COMMIT = re.compile(r"^[0-9a-f]{7,40}$")
DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")
NAME = re.compile(r"^[a-z0-9][a-z0-9_-]{0,63}$")


@dataclass(frozen=True)
class Amendment:
    """A change to a study file after it was declared: where it landed, what and why, and whether
    results of the study had been seen when it was made (then its variants are not pre-declared)."""

    commit: str
    date: str
    change: str
    why: str
    results_seen: bool


def parse_amendments(raw: object, where: str) -> tuple[Amendment, ...]:
    """The study file's `amendments` ([[amendments]] in TOML); every error names the entry and key."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise ValueError(f"{where}: amendments: expected a list of tables ([[amendments]]), got {raw!r}")
    out = []
    for i, item in enumerate(raw):
        here = f"{where}: amendments {i + 1}"
        if not isinstance(item, dict):
            raise ValueError(f"{here}: expected a table, got {item!r}")
        if sorted(item) != sorted(AMENDMENT_KEYS):
            raise ValueError(f"{here}: expected exactly the keys {list(AMENDMENT_KEYS)}, got {sorted(item)}")
        if not isinstance(item["commit"], str) or not COMMIT.match(item["commit"]):
            raise ValueError(f"{here}: commit: expected a git commit (7-40 hex digits), "
                             f"got {item['commit']!r}")
        if not isinstance(item["date"], str) or not DATE.match(item["date"]):
            raise ValueError(f"{here}: date: expected YYYY-MM-DD, got {item['date']!r}")
        for key in ("change", "why"):
            if not isinstance(item[key], str) or not item[key].strip():
                raise ValueError(f"{here}: {key}: expected a sentence, got {item[key]!r}")
        if not isinstance(item["results_seen"], bool):
            raise ValueError(f"{here}: results_seen: expected true or false, got {item['results_seen']!r}")
        out.append(Amendment(item["commit"], item["date"], item["change"].strip(), item["why"].strip(),
                             item["results_seen"]))
    return tuple(out)


def read_study_file(path: Path) -> dict:
    """The raw mapping of a .toml study file (the one format); a ValueError naming the file."""
    if not path.is_file():
        raise ValueError(f"study: {path} is not a file")
    if path.suffix.lower() != ".toml":
        raise ValueError(f"study: {path}: expected a .toml file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"study: {path} cannot be parsed ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"study: {path}: expected a mapping with a list 'variant', got "
                         f"{type(data).__name__}")
    return data


def checked_keys(table: object, allowed: tuple[str, ...], where: str) -> dict:
    if not isinstance(table, dict):
        raise ValueError(f"{where}: expected a table, got {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; expected some of {list(allowed)}")
    return table


def named_table(item: object, allowed: tuple[str, ...], kind: str, index: int, where: str) -> str:
    """The name of the index-th [[kind]] table, its keys checked; a ValueError naming it."""
    checked_keys(item, allowed, f"{where}: {kind}[{index}]")
    name = item.get("name", "")
    if not isinstance(name, str) or not NAME.match(name):
        raise ValueError(f"{where}: {kind}[{index}].name: expected a short lower-case name, got {name!r}")
    return name
