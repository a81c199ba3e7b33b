"""`boxpush scale STUDY --out DIR`: the scaling study (training.studies.scaling)."""

from __future__ import annotations

import argparse

from sim.atomic import check_writable_dir
from training.reports.scaling_report import write_scaling_report
from training.studies import scaling
from training.studies.scaling import load_scaling, pick, run_scaling


def add_scale_parser(commands: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = commands.add_parser(
        "scale",
        help="the scaling study: recipes tested at every team size",
        description=scaling.__doc__.split("\n\n")[0],
    )
    parser.add_argument("study", help="a scaling study file (studies/scaling.toml)")
    parser.add_argument("--out", required=True, help="study directory")
    parser.add_argument(
        "--recipes", default="", help="comma-separated recipes to run, a recipe in every arena or "
                                      "ARENA/RECIPE in that arena only (default: all runnable)"
    )
    parser.add_argument("--arenas", default="", help="comma-separated arenas (default: all)")
    parser.add_argument("--workers", type=int, default=1,
                        help="training worker processes (default 1), or the CPUs of --ray-address local")
    parser.add_argument("--ray-address", default=None,
                        help="train the DQN recipes' runs as Ray tasks on this cluster ('local': an "
                             "in-process cluster of --workers CPUs), with the same bits as local "
                             "workers; needs the extra boxpush[ray]")
    parser.set_defaults(run=scale_main)
    return parser


def scale_main(args: argparse.Namespace) -> int:
    study = load_scaling(args.study)
    recipes, arenas = pick(study, args.recipes, args.arenas)
    if args.workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {args.workers}")
    out = check_writable_dir(args.out, "--out")
    results = run_scaling(study, out, args.workers, recipes, arenas, ray_address=args.ray_address)
    print(f"scale: {write_scaling_report(study, out, results)}")
    return 0
