"""sim.jit_cache: a cached compiled function is compiled again when a module it compiles in
changes (Numba alone keys the cache on the function's own file)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

USER = """
from numba import njit

import frozen
from sim.jit_cache import invalidate_stale


@njit(cache=True)
def read():
    return frozen.VALUE


{guard}
"""


def run_read(tmp_path: Path) -> int:
    """user.read() in a new process (-B: no .pyc, whose mtime check could miss an edit within a second)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).parents[1])])}
    done = subprocess.run([sys.executable, "-B", "-c", "import user; print(user.read())"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, check=True)
    return int(done.stdout)


@pytest.mark.parametrize("guarded", [True, False])
def test_a_function_compiled_with_another_modules_constant_sees_its_edit(tmp_path, guarded):
    """Unguarded, the second process loads the machine code of VALUE = 1 (what the guard is
    for: the test shows the hazard is real); guarded, it compiles VALUE = 2."""
    guard = "invalidate_stale(globals(), [frozen])" if guarded else ""
    (tmp_path / "user.py").write_text(USER.format(guard=guard))
    (tmp_path / "frozen.py").write_text("VALUE = 1\n")
    assert run_read(tmp_path) == 1
    (tmp_path / "frozen.py").write_text("VALUE = 2\n")
    assert run_read(tmp_path) == (2 if guarded else 1)
    assert run_read(tmp_path) == (2 if guarded else 1)  # and stays so, from the cache
