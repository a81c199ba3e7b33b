"""`boxpush claims`: every stated result's verdict computed from the committed data (training.reports.claims)."""

from __future__ import annotations

import argparse
from pathlib import Path

from training.reports import claims
from training.reports.claims import RESULTS_DIR, run_claims


def add_claims_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("claims", help="check each stated result against the committed data",
                                 description=claims.__doc__.splitlines()[0])
    parser.add_argument("results", nargs="*", metavar="R",
                        help="result names (docs/results/R) or directories holding a claims.toml")
    parser.add_argument("--all", action="store_true", help="every docs/results/R with a claims.toml; "
                        "exit 1 if a verdict is not what the texts state, or a text is stale")
    parser.add_argument("--write", action="store_true",
                        help="write the verdicts into the REPORT.md claims blocks and the claim "
                             "references of notes.md, REPORT.md and README.md")
    parser.add_argument("--root", default=str(RESULTS_DIR), help=argparse.SUPPRESS)
    parser.set_defaults(run=claims_main)


def claims_main(args: argparse.Namespace) -> int:
    return run_claims(Path(args.root), args.results, args.all, args.write)
