"""`boxpush train` / `train.py`: the flags, generated from `TrainConfig`, and what they run."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sim.atomic import check_writable_dir
from training.config import LOOPS, MAX_SEED, add_config_flags, config_from_args, parse_seeds
from training.reports.figures import plot_learning_curves
from training.trainer import train_runs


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
    runs.add_argument("--loop", choices=LOOPS, default="auto",
                      help="how each lockstep is stepped: compiled (training.compiled_lockstep, many "
                           "steps a call) or python (the reference), the same bits; auto (default): "
                           "compiled where it covers the config")
    add_config_flags(parser)
    parser.set_defaults(run=train_main)
    return parser


def train_main(args: argparse.Namespace) -> int:
    if args.seed is not None and args.seeds is not None:
        raise ValueError("seed: give --seed or --seeds, not both")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else [0 if args.seed is None else args.seed]
    if any(not 0 <= s <= MAX_SEED for s in seeds):
        raise ValueError(f"seed: expected an integer in 0..{MAX_SEED}, got {seeds}")
    if args.resume and args.out is None:
        raise ValueError("out: --resume needs the --out directory of the runs to continue")
    config = config_from_args(args)
    args.out = args.out or time.strftime("runs/%Y%m%d-%H%M%S")  # kept for the Ctrl-C hint (cli.main)
    check_writable_dir(args.out, "--out")
    results = train_runs(config, seeds, args.out, progress=not args.no_progress, resume=args.resume,
                         loop=args.loop)
    plot_learning_curves({config.agents: [r.run_dir for r in results]},
                         Path(args.out) / f"learning_curve_n{config.agents}.png")
    return 0
