"""Wall times of sweeps and evaluations, kept beside their results for the report."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

from sim.atomic import write_text

TIMINGS_FILE = "timings.json"


def machine() -> str:
    """A one-line description of this machine."""
    return (f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}")


def measured_on() -> dict:
    """Where and when a figure is measured, for the benchmarks' --json output: the machine, the
    UTC time and the 1-minute load average at the start (above 0 means something else ran)."""
    return {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "load_1min": round(os.getloadavg()[0], 2)}


def record_timing(directory: str | Path, command: str, wall_s: float, **details: object) -> None:
    """Append one entry to DIR/timings.json, atomically."""
    path = Path(directory) / TIMINGS_FILE
    entries = read_timings(directory)
    entries.append({"command": command, "wall_s": round(wall_s, 1), "machine": machine(),
                    "finished": time.strftime("%Y-%m-%d %H:%M:%S"), **details})
    write_text(path, json.dumps(entries, indent=2) + "\n")


def read_timings(directory: str | Path) -> list[dict]:
    """The entries of DIR/timings.json; none when the file is missing."""
    path = Path(directory) / TIMINGS_FILE
    if not path.exists():
        return []
    try:
        entries = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"timings: {path} is not valid JSON ({err})") from None
    if not isinstance(entries, list):
        raise ValueError(f"timings: {path} should hold a list of entries")
    return entries
