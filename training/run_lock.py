"""One writer per run directory: an OS file lock held while a run trains.

`train` and `train --resume` (and every sweep job) hold an exclusive
`fcntl.flock` on each of their run directories for as long as they write
there. The lock is taken on the directory itself, so it adds no file to
the run; the kernel releases it when the process exits, however it exits
(SIGKILL included), so a killed run never leaves a stale lock behind. A
second writer is refused before it reads or writes anything.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def run_dir_lock(directory: str | os.PathLike) -> Iterator[Path]:
    """Hold the lock of `directory` (created if missing) for the block; a ValueError if another
    process holds it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)  # not inherited by child processes
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"out: run directory {directory} is in use by another boxpush train "
                             "or resume; wait for it to finish, or choose another --out") from None
        yield directory
    finally:
        os.close(fd)  # closing the only descriptor releases the lock
