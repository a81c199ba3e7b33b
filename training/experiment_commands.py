"""`boxpush sweep`, `boxpush evaluate` and `boxpush report`: the paper's experiments end to end."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from training.config import add_config_flags, config_from_args, parse_seeds


def parse_int_list(text: str, name: str) -> list[int]:
    """'3,4,5,6' or '3-6' -> [3, 4, 5, 6]; a ValueError naming `name` otherwise."""
    try:
        values = parse_seeds(text)
    except ValueError:
        raise ValueError(f"{name}: expected integers like '3,4,5,6' or '3-6', got {text!r}") from None
    return values


def parse_float_list(text: str, name: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"{name}: expected numbers like '0,0.1,0.3', got {text!r}") from None


def add_sweep_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "sweep", conflict_handler="resolve", help="train the grid of team sizes x seeds",
        description="Train every team size x seed, one job per team size (its seeds together). "
                    "Finished runs are skipped; a killed sweep resumes exactly.")
    add_config_flags(parser)
    parser.add_argument("--agents", default="3,4,5,6", help="team sizes (default 3,4,5,6)")
    parser.add_argument("--seeds", default="0-9", help="seeds of each team size (default 0-9)")
    parser.add_argument("--out", required=True, help="sweep directory, one n{N}_s{seed} per run")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local worker processes, each single-threaded (default: one per core)")
    parser.add_argument("--ray-address", default=None,
                        help="run the jobs as Ray tasks on this cluster ('local': in-process); "
                             "needs the extra boxpush[ray]")
    parser.set_defaults(run=sweep_main)


def sweep_main(args: argparse.Namespace) -> int:
    import time

    from training.sweep import sweep

    sizes = parse_int_list(args.agents, "agents")
    if any(n < 1 for n in sizes):
        raise ValueError(f"agents: expected team sizes >= 1, got {sizes}")
    args.agents = sizes[0]  # the config's own field; each job sets its team size
    base = config_from_args(args)
    started = time.perf_counter()
    outcomes = sweep(base, sizes, parse_seeds(args.seeds), Path(args.out), workers=args.workers,
                     ray_address=args.ray_address)
    failed = [o for o in outcomes if o.error is not None]
    print(f"sweep: {len(outcomes) - len(failed)} jobs done, {len(failed)} failed, "
          f"wall {time.perf_counter() - started:.0f} s", flush=True)
    return 1 if failed else 0
