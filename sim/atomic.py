"""Atomic file writes: a result is either the old file or the complete new one, never half.

Every result, checkpoint, figure and recording of boxpush is written
through here: to a temp file beside the target, then renamed over it
(`os.replace` is atomic on one file system), so a killed run leaves no
broken file and a failed run never replaces a finished result. A SIGKILL
between the two leaves the temp file (`.{stem}.{8 random characters}{suffix}`,
hidden); readers skip such files (`is_temp_file`), and whoever owns the
directory again removes them (`remove_stale_temps`, on resume).
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path

# tempfile.mkstemp's names: prefix + 8 characters of [a-z0-9_] + suffix.
TEMP_NAME = re.compile(r"^\..+\.[a-z0-9_]{8}(\.[^.]*)?$")


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temp path beside `path` (same suffix, so writers that read it pick the format);
    renamed over `path` only if the block finishes, removed otherwise."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically, flushed to disk before the rename."""
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_files(files: Mapping[str | os.PathLike, bytes]) -> list[Path]:
    """Write several files that form one result (transfer.csv + transfer.md): every temp file is
    written and flushed before the first rename, so a failed write (a full disk) replaces none."""
    with ExitStack() as renames:  # each atomic_path renames as the stack closes, after all writes
        for path, data in files.items():
            tmp = renames.enter_context(atomic_path(path))
            with open(tmp, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
    return [Path(path) for path in files]


def is_temp_file(path: str | os.PathLike) -> bool:
    """Whether `path` is named as the temp file of an atomic write (never a finished result)."""
    return TEMP_NAME.match(Path(path).name) is not None


def remove_stale_temps(directory: str | os.PathLike) -> list[Path]:
    """Remove the temp files that killed atomic writes left in `directory` (not below it);
    the removed paths. Only for a directory no other process writes to (training.run_lock)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    stale = sorted(p for p in directory.iterdir() if p.is_file() and is_temp_file(p))
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def check_writable_dir(directory: str | os.PathLike, name: str) -> Path:
    """`directory` if results can be written in it (it exists, or can be created); a ValueError
    naming the flag `name` otherwise. Checked before any work, so no run fails at its end."""
    directory = Path(directory)
    existing = directory
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        what = "is" if existing == directory else f"would be inside {existing}, which is"
        raise ValueError(f"{name}: {directory} {what} a file, expected a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise ValueError(f"{name}: cannot write in {existing} (read-only or no permission)")
    return directory
