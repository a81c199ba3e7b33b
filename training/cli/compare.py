"""`boxpush compare`: the same action sequences on the kinematic and the pymunk backend."""

from __future__ import annotations

import argparse
import time

from sim.atomic import check_writable_dir
from training.reports.compare_figures import plot_comparison
from training.studies import compare
from training.studies.compare import BACKENDS, compare_backends


def add_compare_parser(commands: argparse._SubParsersAction) -> None:
    """Register `boxpush compare`."""
    cmd = commands.add_parser("compare", help="kinematic vs pymunk on the same action sequences",
                              description=compare.__doc__)
    cmd.add_argument("--agents", type=int, default=4, help="team size (default 4)")
    cmd.add_argument("--episodes", type=int, default=1000,
                     help="episodes per backend and noise level for the success rates (default 1000)")
    cmd.add_argument("--random-episodes", type=int, default=200,
                     help="random action sequences replayed on both backends (default 200)")
    cmd.add_argument("--seed", type=int, default=0, help="seed of the random actions and noise")
    cmd.add_argument("--scenario", default=None, metavar="NAME|PATH",
                     help="the world on both backends (docs/scenarios.md; default: the --run's, "
                          "else paper)")
    cmd.add_argument("--run", dest="run_dir", default=None, metavar="DIR",
                     help="a trained run directory (agents.policy.load_policy) to compare too")
    cmd.add_argument("--out", default="runs/compare", help="folder for compare.json/png")
    cmd.set_defaults(run=compare_main)


def compare_main(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    out_dir = check_writable_dir(args.out, "--out")
    report, scenario, panels, series = compare_backends(args.agents, args.episodes, args.random_episodes,
                                                        args.seed, args.scenario, args.run_dir, out_dir)
    plot_comparison(out_dir / "compare.png", scenario, panels, series)
    print_report(report, args.episodes)
    print(f"wrote {out_dir / 'compare.json'} and {out_dir / 'compare.png'} "
          f"[{time.perf_counter() - started:.1f} s]")
    return 0


def print_report(report: dict, episodes: int) -> None:
    for key, div in report["sequences"].items():
        print(f"{key} ({div['episodes']} episodes, {div['steps_compared']} steps on both):")
        at = div["max_position_at"]
        print(f"  pose divergence: max {div['max_position_px']:.3g} px (step {at['step']}, "
              f"episode {at['episode']}), max {div['max_angle_deg']:.3g} deg, "
              f"mean {div['mean_position_px']:.3g} px")
        print(f"  agreement: contact {div['contact_agreement_per_step']:.1%} of steps, "
              f"{div['contact_agreement_per_episode']:.1%} of episodes; success "
              f"{div['success_agreement']:.1%}; outcome and length {div['outcome_agreement']:.1%}")
        print("  outcomes: " + "; ".join(
            f"{b} " + ", ".join(f"{o} {n}" for o, n in c.items() if n)
            for b, c in div["outcomes"].items()))
        for b, gap in div["running_goal_gap_px"].items():
            if gap is not None:
                print(f"  {b}: an episode still running when the sequence ends is "
                      f"{gap:.3g} px short of the goal line")
    for name, rates in report["success"].items():
        print(f"{name} success rate over {episodes} episodes, by random-action rate:")
        print("  " + " " * 10 + "".join(f"{noise:>8}" for noise in rates[BACKENDS[0]]))
        for physics, row in rates.items():
            print(f"  {physics:<10}" + "".join(f"{v:>8.1%}" for v in row.values()))
