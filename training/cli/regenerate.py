"""`boxpush regenerate NAME`: a committed result's tables rebuilt from its networks (training.studies.manifest)."""

from __future__ import annotations

import argparse
from pathlib import Path

from training.studies import manifest
from training.studies.manifest import every_manifest, regenerate


def add_regenerate_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "regenerate", help="rebuild a committed result's tables from its networks, compare byte for byte",
        description=manifest.__doc__.split("\n\n")[1].replace("\n", " "))
    parser.add_argument("name", nargs="?", metavar="NAME",
                        help="a result (docs/results/R) or one of its tables; --list names them")
    parser.add_argument("--out", default=None,
                        help="scratch directory of the rebuilt tables (default runs/regenerate/NAME); "
                             "the committed files are never written")
    parser.add_argument("--list", action="store_true", help="every result and table, and exit")
    parser.set_defaults(run=regenerate_main)


def regenerate_main(args: argparse.Namespace) -> int:
    if args.list:
        for m in every_manifest():
            print(f"{m.result}: {m.question}")
            for t in m.tables:
                took = "" if t.minutes is None else f" (about {t.minutes:g} min on 2 cores)"
                print(f"  {t.name}: boxpush {' '.join(t.argv)}{took}")
        return 0
    if args.name is None:
        raise ValueError("NAME: expected a result or a table (boxpush regenerate --list names them)")
    out = Path(args.out if args.out is not None else f"runs/regenerate/{args.name}").resolve()
    return 0 if regenerate(args.name, out) else 1
