"""The README's Python example runs as printed: the shipped team of 12 networks plays a team of 7
in the PettingZoo view, then the other envs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_python_example_runs(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Use it from Python\n\n```python\n(.*?)```", text, re.S)
    assert block, "README.md: no python block under 'Use it from Python'"
    exec(compile(block[1], "README.md", "exec"), {})  # noqa: S102 - the README's own code
    printed = capsys.readouterr().out
    assert "7 agents: success" in printed
