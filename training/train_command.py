"""`boxpush train` / `train.py`: the flags, generated from `TrainConfig`, and what they run."""

from __future__ import annotations

import argparse
import time

from training.config import add_config_flags, config_from_args, parse_seeds


def add_train_parser(commands: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = commands.add_parser(
        "train", help="train independent dueling DQNs (R seeds of one team size together)",
        description="Train one run per seed of N agents, each agent its own dueling DQN, on the "
                    "shared reward. Defaults are the paper's (Table 1).")
    runs = parser.add_argument_group("runs")
    runs.add_argument("--seed", type=int, default=None, help="one seed (default 0)")
    runs.add_argument("--seeds", type=str, default=None,
                      help="several seeds trained together: '0-9', '0,3,5' or '0-3,7'")
    runs.add_argument("--out", type=str, default=None,
                      help="output directory, one run dir n{N}_s{seed} per seed (default runs/<timestamp>)")
    runs.add_argument("--resume", action="store_true",
                      help="continue the runs in --out from their checkpoints, exactly")
    runs.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_config_flags(parser)
    parser.set_defaults(run=train_main)
    return parser


def train_main(args: argparse.Namespace) -> int:
    from training.trainer import train_runs

    if args.seed is not None and args.seeds is not None:
        raise ValueError("seed: give --seed or --seeds, not both")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else [0 if args.seed is None else args.seed]
    if any(s < 0 for s in seeds):
        raise ValueError(f"seed: expected >= 0, got {seeds}")
    if args.resume and args.out is None:
        raise ValueError("out: --resume needs the --out directory of the runs to continue")
    out = args.out or time.strftime("runs/%Y%m%d-%H%M%S")
    config = config_from_args(args)
    train_runs(config, seeds, out, progress=not args.no_progress, resume=args.resume)
    return 0
