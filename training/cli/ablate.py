"""`boxpush ablate STUDY --out DIR`: a declared study of readings of the paper (training.studies.ablate)."""

from __future__ import annotations

import argparse
import time

from training.reports.ablate_report import report_study
from training.studies.ablate import plan_from_flags, run_study


def add_ablate_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "ablate", help="a declared study of readings of the paper: train and evaluate each variant",
        description="Run every variant of STUDY (a TOML file; see docs/ablations.md): train "
                    "variants as sweeps, then each variant's transfer tables; DIR/ablations.csv, "
                    "DIR/interactions.csv and DIR/REPORT.md. A killed study resumes where it stopped.")
    parser.add_argument("study", help="the study file (e.g. studies/paper_readings.toml)")
    parser.add_argument("--out", required=True, help="study directory")
    parser.add_argument("--seeds", default="0-4", help="seeds of every train variant (default 0-4)")
    parser.add_argument("--update-kernel", default="auto", choices=["auto", "torch", "numba"],
                        help="the learner update of the train variants (default auto; the committed "
                             "study's runs were trained with torch: --update-kernel torch plays them)")
    parser.add_argument("--episodes", type=int, default=5000,
                        help="training episodes per run, unless a variant sets its own (default 5000)")
    parser.add_argument("--eval-episodes", type=int, default=None,
                        help="episodes per seed and transfer cell (default: the study's eval_episodes)")
    parser.add_argument("--noises", default=None,
                        help="noise levels of the tables, e.g. 0,0.1 (default: the study's noises)")
    parser.add_argument("--variants", default="",
                        help="comma-separated variants to run (default all declared ones; the eval "
                             "variants' base variants are trained too)")
    parser.add_argument("--networks", action="append", default=[], metavar="VARIANT=DIR",
                        help="use the finished runs in DIR as train variant VARIANT's networks "
                             "(their config.json must be the variant's); repeatable")
    parser.add_argument("--no-interactions", action="store_true",
                        help="skip the train variant x eval variant table")
    parser.add_argument("--force", action="store_true",
                        help="replay and replace stored tables that were played with other settings")
    workers = parser.add_mutually_exclusive_group()
    workers.add_argument("--workers", type=int, default=1,
                         help="local training processes, each single-threaded, and as many processes "
                              "playing the tables' cells (default 1: in this one)")
    workers.add_argument("--ray-address", default=None,
                         help="train as Ray tasks on this cluster ('local': in-process)")
    parser.set_defaults(run=ablate_main)


def ablate_main(args: argparse.Namespace) -> int:
    plan = plan_from_flags(args)
    started = time.perf_counter()
    results = run_study(plan)
    report_study(plan, results)
    ran = results.tabulated
    print(f"ablate: {ran} of {len(results.variants)} variants tabulated in {time.perf_counter() - started:.0f} s "
          f"-> {plan.out / 'ablations.csv'}, {plan.out / 'REPORT.md'}", flush=True)
    return 0
