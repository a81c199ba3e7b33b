"""`boxpush sweep`, `boxpush evaluate` and `boxpush report`: the paper's experiments end to end."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from agents.planners import PLANNERS
from sim.atomic import check_writable_dir
from sim.batched import MAX_TEAM_SIZE
from training.config import MAX_SEED, add_config_flags, config_from_args, parse_seeds
from training.reports.figures import plot_sweep_curves
from training.reports.report import write_report
from training.studies.anchors import evaluate_planner
from training.studies.evaluation import (
    MAX_EVALUATE_EPISODES,
    Evaluation,
    check_max_steps,
    evaluate_sweep,
    refuse_results,
)
from training.studies.transfer import (
    EVAL_CHOICES,
    EvalOptions,
)
from training.sweep import sweep
from training.timings import read_timings, record_timing

REPORT_FILE = "REPORT.md"


def parse_int_list(text: str, name: str) -> list[int]:
    """'3,4,5,6' or '3-6' -> [3, 4, 5, 6]; a ValueError naming `name` otherwise."""
    try:
        values = parse_seeds(text)
    except ValueError:
        raise ValueError(f"{name}: expected integers like '3,4,5,6' or '3-6', got {text!r}") from None
    return values


def parse_team_sizes(text: str, name: str) -> list[int]:
    """Team sizes like '3,4,5,6' or '3-6', each in 1..MAX_TEAM_SIZE; a ValueError naming `name`."""
    sizes = parse_int_list(text, name)
    if any(not 1 <= n <= MAX_TEAM_SIZE for n in sizes):
        raise ValueError(f"{name}: expected team sizes in 1..{MAX_TEAM_SIZE}, got {text!r}")
    return sizes


def parse_selection(text: str) -> int | None:
    """--select: 'all' -> None (every seed); 'top:K' -> K (each cell's K best seeds)."""
    if text == "all":
        return None
    kind, _, count = text.partition(":")
    if kind == "top" and count.isdigit() and int(count) >= 1:
        return int(count)
    raise ValueError(f"--select: expected 'all' or 'top:K' with an integer K >= 1 (e.g. top:50), "
                     f"got {text!r}")


def parse_float_list(text: str, name: str) -> list[float]:
    try:
        return [float(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"{name}: expected numbers like '0,0.1,0.3', got {text!r}") from None


def add_sweep_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "sweep", conflict_handler="resolve", help="train the grid of team sizes x seeds",
        description="Train every team size x seed: one job per worker, its runs (every team size, "
                    "the seeds dealt out) trained together as one stack. Finished runs are skipped; "
                    "a killed sweep resumes exactly. A run in --out that was started with other "
                    "settings is refused, naming the differing fields.")
    add_config_flags(parser)
    parser.add_argument("--agents", default="3,4,5,6", help="team sizes (default 3,4,5,6)")
    parser.add_argument("--seeds", default="0-9", help="seeds of each team size (default 0-9)")
    parser.add_argument("--out", required=True, help="sweep directory, one n{N}_s{seed} per run")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="local worker processes, each single-threaded (default: one per core)")
    parser.add_argument("--ray-address", default=None,
                        help="run the jobs as Ray tasks on this cluster ('local': in-process); "
                             "needs the extra boxpush[ray]")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (the per-job lines still print)")
    parser.set_defaults(run=sweep_main)


def sweep_main(args: argparse.Namespace) -> int:
    sizes = parse_team_sizes(args.agents, "--agents")
    seeds = parse_seeds(args.seeds)
    if args.workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {args.workers}")
    check_writable_dir(args.out, "--out")
    read_timings(args.out)  # a broken timings.json fails now, not after the sweep
    args.agents = sizes[0]  # the config's own field; each job sets its team size
    base = config_from_args(args)
    started = time.perf_counter()
    outcomes = sweep(base, sizes, seeds, Path(args.out), workers=args.workers,
                     ray_address=args.ray_address, progress=not args.no_progress)
    plot_sweep_curves(Path(args.out), sizes, seeds)
    failed = sum(len(o.failed) for o in outcomes)
    trained = sum(len(o.runs) for o in outcomes) - failed
    wall = time.perf_counter() - started
    if outcomes:
        record_timing(args.out, "sweep", wall, physics=base.physics, scenario=base.scenario.name,
                      episodes=base.episodes,
                      team_sizes=sizes, seeds=args.seeds, workers=args.workers,
                      ray=args.ray_address, failed=failed)
    print(f"sweep: {trained} runs done, {failed} failed, wall {wall:.0f} s", flush=True)
    return 1 if failed else 0


def add_evaluate_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "evaluate", help="transfer matrix: networks trained with N agents run teams of M, with noise",
        description="Tables 2-4: every trained team size of a sweep directory runs teams of each "
                    "--run-agents size at each --noise level.")
    parser.add_argument("sweep_dir", nargs="?", default=None,
                        help="a sweep directory (n{N}_s{seed} runs with networks.pt); none with --planner")
    parser.add_argument("--planner", choices=PLANNERS, default=None,
                        help="play a planner's team instead of trained networks: field (the scripted "
                             "team) or search (agents.planners), in --scenario (default paper); writes "
                             "OUT/anchors.csv with Wilson intervals")
    parser.add_argument("--run-agents", default="3,4,5,6", help="running team sizes (default 3,4,5,6)")
    parser.add_argument("--noise", default="0,0.1,0.3,0.5",
                        help="probabilities of a random action per agent (default 0,0.1,0.3,0.5)")
    parser.add_argument("--episodes", type=int, default=1000,
                        help="episodes per trained network set, i.e. per seed (default 1000; the "
                             "authors play 500)")
    parser.add_argument("--assignment", default="per_episode",
                        help="which trained network each member runs: per_episode, a random draw "
                             "every episode (default); per_seed, one draw per seed; cyclic, member k "
                             "runs network k mod N, the authors' loader (3 -> 6: 1,2,3,1,2,3; "
                             "M <= N: the first M)")
    parser.add_argument("--extra-members", default="copy",
                        help="the members past N of a team of M > N: copy, trained networks as the "
                             "assignment gives them (default); fresh, untrained networks from the runs' "
                             "own init; explore, a uniformly random action every step")
    parser.add_argument("--actions", default="greedy",
                        help="how a member picks its action from its network's outputs: greedy, the "
                             "largest (default); sampled, a draw from their softmax (for distilled "
                             "networks, whose outputs are the logits of the planner's choice)")
    parser.add_argument("--max-steps", type=int, default=None, metavar="STEPS",
                        help="end each episode after STEPS steps, a failure (the authors: 200); "
                             "default: the scenario's episode.max_steps (500)")
    parser.add_argument("--select", default="all", metavar="all|top:K",
                        help="besides the mean over all seeds (all, default), top:K also writes "
                             "transfer_top{K}.csv: each cell over its K best seeds, ranked by success "
                             "at the lowest noise above 0, ties by the next, then the lower seed (the "
                             "authors' top:50 of 100)")
    parser.add_argument("--physics", default="kinematic", choices=["kinematic", "pymunk"],
                        help="dynamics to run on; may differ from the training's")
    parser.add_argument("--scenario", default=None, metavar="NAME|PATH",
                        help="the world to run in (default: the runs' own, from config.json), e.g. "
                             "paper for momentum networks without momentum")
    parser.add_argument("--seed", type=int, default=0, help="seed of assignments and noise")
    parser.add_argument("--out", required=True,
                        help="directory for transfer.csv, transfer.md, transfer_summary.md (and "
                             "transfer_top{K}.csv)")
    parser.add_argument("--force", action="store_true",
                        help="replace the results that --out already holds (a transfer_top*.csv of "
                             "another selection is removed)")
    parser.set_defaults(run=evaluate_main)


def evaluate_main(args: argparse.Namespace) -> int:
    # Every argument, path and run is checked before the first episode.
    sizes = parse_team_sizes(args.run_agents, "--run-agents")
    noises = parse_float_list(args.noise, "--noise")
    if any(not 0.0 <= p <= 1.0 for p in noises):
        raise ValueError(f"--noise: expected probabilities in [0, 1], got {noises}")
    if not 1 <= args.episodes <= MAX_EVALUATE_EPISODES:
        raise ValueError(f"--episodes: expected an integer in 1..{MAX_EVALUATE_EPISODES}, "
                         f"got {args.episodes}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed: expected an integer in 0..{MAX_SEED}, got {args.seed}")
    check_max_steps(args.max_steps)
    for flag in ("assignment", "extra_members", "actions"):
        if getattr(args, flag) not in EVAL_CHOICES[flag]:
            raise ValueError(f"--{flag.replace('_', '-')}: expected one of {', '.join(EVAL_CHOICES[flag])}, "
                             f"got {getattr(args, flag)!r}")
    if (args.planner is None) == (args.sweep_dir is None):
        raise ValueError("sweep_dir: expected a sweep directory or --planner NAME, one of the two")
    if args.planner is not None:
        print(evaluate_planner(args.planner, args.scenario or "paper", sizes, noises, args.episodes,
                               check_writable_dir(args.out, "--out"), args.seed, args.max_steps), flush=True)
        return 0
    options = EvalOptions(assignment=args.assignment, max_steps=args.max_steps,
                          extra_members=args.extra_members, actions=args.actions)
    plan = Evaluation(sizes, noises, args.physics, args.episodes, args.seed, options,
                      parse_selection(args.select), args.select, args.scenario)
    out = check_writable_dir(args.out, "--out")
    print(evaluate_sweep(args.sweep_dir, out, plan, args.force), flush=True)
    return 0


def add_report_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "report", help="REPORT.md of a sweep directory: figures, tables beside the paper's",
        description="Write DIR/REPORT.md (or OUT/REPORT.md) with Figs. 10-11, Tables 2-4 beside the "
                    "paper's, the lower-triangle finding, the cross-dynamics table, motion traces "
                    "and the failure gallery.")
    parser.add_argument("dir", help="sweep directory holding the runs and transfer.csv")
    parser.add_argument("--out", default=None, help="where REPORT.md and figures/ go (default DIR)")
    parser.add_argument("--no-media", action="store_true", help="skip the GIFs and the failure gallery")
    parser.add_argument("--force", action="store_true", help="replace the REPORT.md that OUT holds")
    parser.set_defaults(run=report_main)


def report_main(args: argparse.Namespace) -> int:
    directory = Path(args.dir)
    if not directory.exists():
        raise ValueError(f"dir: {directory} does not exist")
    if not directory.is_dir():
        raise ValueError(f"dir: {directory} is a file, expected a sweep directory")
    out = check_writable_dir(args.out if args.out is not None else directory, "--out")
    refuse_results(out, (REPORT_FILE,), args.force)
    print(f"wrote {write_report(directory, out, media=not args.no_media)}")
    return 0
