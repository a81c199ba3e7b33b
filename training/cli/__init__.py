"""The `boxpush` command line."""

from __future__ import annotations

import argparse
import shlex
import sys
from importlib.metadata import version

from agents.planners import PLANNERS
from sim.batched import MAX_TEAM_SIZE
from training.cli.ablate import add_ablate_parser
from training.cli.anchors import add_anchors_parser
from training.cli.claims import add_claims_parser
from training.cli.compare import add_compare_parser
from training.cli.experiments import add_evaluate_parser, add_report_parser, add_sweep_parser
from training.cli.regenerate import add_regenerate_parser
from training.cli.render import add_render_parser
from training.cli.scale import add_scale_parser
from training.cli.train import add_train_parser
from training.config import MAX_SEED
from training.studies.evaluation import MAX_SCRIPTED_EPISODES, scripted_summary


def scripted_main(args: argparse.Namespace) -> int:
    """Run the scripted team policy and print what it achieves."""
    if not 1 <= args.agents <= MAX_TEAM_SIZE:
        raise ValueError(f"--agents: expected a team size in 1..{MAX_TEAM_SIZE}, got {args.agents}")
    if not 1 <= args.episodes <= MAX_SCRIPTED_EPISODES:
        raise ValueError(f"--episodes: expected an integer in 1..{MAX_SCRIPTED_EPISODES}, "
                         f"got {args.episodes}")
    if not 0.0 <= args.noise <= 1.0:
        raise ValueError(f"--noise: expected a probability in [0, 1], got {args.noise:g}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed: expected an integer in 0..{MAX_SEED}, got {args.seed}")
    print(scripted_summary(args.agents, args.episodes, args.physics, args.scenario, args.noise, args.seed,
                           args.planner))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="boxpush", description=__doc__)
    parser.add_argument("--version", action="version", version=f"boxpush {version('boxpush')}",
                        help="print the installed release (pyproject.toml's version) and exit")
    commands = parser.add_subparsers(dest="command", required=True)
    scripted = commands.add_parser("scripted", help="run the scripted baseline team policy")
    scripted.add_argument("--agents", type=int, default=4, help="team size (default 4)")
    scripted.add_argument("--episodes", type=int, default=1000, help="episodes (default 1000)")
    scripted.add_argument("--noise", type=float, default=0.0,
                          help="probability that an agent acts at random (default 0)")
    scripted.add_argument("--seed", type=int, default=0, help="seed of the action noise")
    scripted.add_argument("--physics", default="kinematic", choices=["kinematic", "pymunk"])
    scripted.add_argument("--scenario", default="paper", metavar="NAME|PATH",
                          help="the world (docs/scenarios.md; default paper)")
    scripted.add_argument("--planner", default="field", choices=PLANNERS,
                          help="field: the greedy field team; search: a lookahead over team "
                               "compositions under the noise, the env's step as its model (agents.planners)")
    scripted.set_defaults(run=scripted_main)
    add_compare_parser(commands)
    add_train_parser(commands)
    add_render_parser(commands)
    add_sweep_parser(commands)
    add_evaluate_parser(commands)
    add_report_parser(commands)
    add_ablate_parser(commands)
    add_scale_parser(commands)
    add_anchors_parser(commands)
    add_claims_parser(commands)
    add_regenerate_parser(commands)
    return parser


def interrupted_message(args: argparse.Namespace, argv: list[str]) -> str:
    """What a Ctrl-C leaves and how to go on: every file written so far is complete (sim.atomic)."""
    if args.command == "train":
        words = list(argv)
        if args.out is not None and not any(w == "--out" or w.startswith("--out=") for w in words):
            words += ["--out", args.out]  # the default runs/<timestamp> train_main chose
        if "--resume" not in words:
            words.append("--resume")
        return f"interrupted; resume with: boxpush {shlex.join(words)}"
    if args.command in ("sweep", "ablate"):  # finished runs and tables are skipped, started ones continued
        return f"interrupted; resume with: boxpush {shlex.join(argv)}"
    return "interrupted; the files written so far are complete, run the command again to finish"


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; a refused input (ValueError) or a refusing system (OSError: a file in
    the way, read-only, full disk) is one line on stderr, never a traceback."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except ValueError as err:
        print(f"boxpush {args.command}: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"boxpush {args.command}: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"boxpush {args.command}: {interrupted_message(args, argv)}", file=sys.stderr)
        return 130
