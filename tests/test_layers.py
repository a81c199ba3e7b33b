"""The rooms of the package (docs/package.md) hold what they say: imports at the top of a module, so
that import-linter sees every dependency; a command line that only parses and prints; and every
`boxpush` command and flag the README shows still there."""

from __future__ import annotations

import ast
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from training.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("sim", "agents", "render", "training")
EXTRAS = ("ray", "stable_baselines3", "torchrl", "tensordict", "supersuit")  # optional extras: imported where used
# The deliberate on-demand imports outside training/ (file: modules), each loaded only when a run
# needs it: pygame for drawing and for a window (a headless training run never loads it), pymunk for
# the pymunk backend, and the fused learner's Numba module for update_kernel "numba".
ON_DEMAND = {
    "sim/env.py": {"sim.scene", "sim.window"},
    "sim/batched.py": {"sim.pymunk_dynamics"},
    "agents/dqn.py": {"agents"},
}
MAX_COMMAND_LINES = 30  # a subcommand's body: parse, call one function below, print


def function_imports(path: Path) -> list[str]:
    """The modules imported inside a function of `path`."""
    found = []

    def walk(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if in_function and isinstance(child, ast.Import):
                found.extend(alias.name for alias in child.names)
            elif in_function and isinstance(child, ast.ImportFrom):
                found.append(child.module or "")
            walk(child, in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef))

    walk(ast.parse(path.read_text()), False)
    return found


def modules() -> list[Path]:
    return sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.py"))


def test_imports_are_at_the_top_except_extras_and_the_named_on_demand_ones():
    late = {}
    for path in modules():
        name = str(path.relative_to(ROOT))
        kept = {m for m in function_imports(path) if m.split(".")[0] not in EXTRAS}
        if kept:
            late[name] = kept
    assert late == ON_DEMAND


def test_the_count_sees_an_import_inside_a_function(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import os\n\ndef f():\n    import json\n    from sim import scenario\n")
    assert function_imports(module) == ["json", "sim"]


def command_bodies() -> dict[str, int]:
    """{file:function: lines} of every `*_main` of training/cli."""
    bodies = {}
    for path in sorted((ROOT / "training" / "cli").glob("*.py")):
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and node.name.endswith("_main"):
                bodies[f"{path.name}:{node.name}"] = node.end_lineno - node.lineno
    return bodies


def test_every_subcommand_only_parses_calls_and_prints():
    bodies = command_bodies()
    assert len(bodies) >= 11  # scripted, compare, train, render, sweep, evaluate, report, ablate, scale, ...
    assert {k: v for k, v in bodies.items() if v > MAX_COMMAND_LINES} == {}


def readme_commands() -> list[list[str]]:
    """Every `boxpush ...` and `train.py ...` command line of the README's code blocks."""
    text = (ROOT / "README.md").read_text()
    lines = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            words = shlex.split(line, comments=True) if line else []
            for i, word in enumerate(words):
                if word.endswith("boxpush") or word.endswith("train.py"):
                    lines.append(["train"] * word.endswith("train.py") + words[i + 1:])
                    break
    return lines


def help_text(argv: list[str]) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as stop:
        build_parser().parse_args([*argv, "--help"])
    assert stop.value.code == 0, argv
    return out.getvalue()


def test_every_readme_command_and_flag_is_there():
    commands = readme_commands()
    assert len({c[0] for c in commands if c}) >= 5, commands  # the README shows the main commands
    for words in commands:
        subcommand = [w for w in words[:1] if not w.startswith("-")]
        text = help_text(subcommand)
        for flag in (w.split("=")[0] for w in words if w.startswith("--")):
            assert flag in text, f"README: `{' '.join(words)}`: {flag} is not a flag of {subcommand}"
