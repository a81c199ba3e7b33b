"""The release a user installed, and texts that speak to users: `boxpush --version` prints
pyproject.toml's version, and no tracked text points at an issue tracker's numbers."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import tomllib
from pathlib import Path

import pytest

from training.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
ISSUE_NUMBER = re.compile(r"\bissues? [0-9]+", re.IGNORECASE)


def test_version_prints_the_release_of_pyproject():
    release = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as stop:
        build_parser().parse_args(["--version"])
    assert stop.value.code == 0
    assert out.getvalue().strip() == f"boxpush {release}"


def tracked_texts() -> list[Path]:
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / n for n in names.split() if n.endswith((".py", ".md", ".toml", ".sh", ".txt", ".cfg"))
            or n in (".ci/run",)]


def test_no_text_names_an_issue_number():
    found = []
    for path in tracked_texts():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
            if ISSUE_NUMBER.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:80]}")
    assert found == []


def test_the_search_finds_an_issue_number():
    number = "2" + "3"  # not spelled out here, or this file would be found too
    assert ISSUE_NUMBER.search(f"the scaling study of Issue {number}")
    assert ISSUE_NUMBER.search(f"issues {number} and 20")
    assert not ISSUE_NUMBER.search("tissue 3") and not ISSUE_NUMBER.search("the issue")
