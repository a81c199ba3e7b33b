"""`boxpush anchors STUDY --out DIR`: the planners at every run size of a study (training.studies.anchors)."""

from __future__ import annotations

import argparse

from sim.atomic import check_writable_dir
from training.studies import anchors
from training.studies.anchors import check_planners, run_anchors
from training.studies.scaling import load_scaling, pick


def add_anchors_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("anchors", help="the planners (field, search) at every team size of a study",
                                 description=anchors.__doc__.split("\n\n")[0])
    parser.add_argument("study", help="a scaling study file (studies/scaling.toml)")
    parser.add_argument("--out", required=True, help="directory of anchors.csv")
    parser.add_argument("--planners", default="field,search", help="comma-separated planners (default both)")
    parser.add_argument("--episodes", type=int, default=300, help="episodes per cell (default 300)")
    parser.add_argument("--arenas", default="", help="comma-separated arenas (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="layout and noise seed (default 0)")
    parser.set_defaults(run=anchors_main)


def anchors_main(args: argparse.Namespace) -> int:
    study = load_scaling(args.study)
    planners = check_planners(args.planners)
    _, arenas = pick(study, "", args.arenas)
    out = check_writable_dir(args.out, "--out")
    print(f"anchors: {run_anchors(study, planners, args.episodes, out, args.seed, arenas)}")
    return 0
