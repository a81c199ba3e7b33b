"""Evaluation throughput: one transfer cell (the committed kinematic networks of team size 4,
10 seeds, played by teams of --run-agents at 10 % noise) in a fixed and a varied scenario, with
the env's layout memo (sim.layouts.draw_layouts, the default) and without it.

Run: .venv/bin/python bench/evaluate.py [--episodes 100] [--run-agents 6] [--repeats 3] [--json]
Without the memo every run of a cell draws the cell's layouts again, and every auto-reset draws
the next one (the scaling study's cost before the memo). Each figure is the best of --repeats.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import sim.batched
from sim.scenario import load_scenario
from training.studies.ablate import eval_options
from training.studies.transfer import evaluate_cell
from training.timings import measured_on

ROOT = Path(__file__).resolve().parents[1]


class NoMemo(dict):
    """A memo that keeps nothing: every layout drawn anew."""

    def __setitem__(self, key, value) -> None:
        pass


def seconds_per_cell(scenario: str, episodes: int, run_agents: int, repeats: int, memo: bool) -> float:
    runs = [ROOT / f"assets/pretrained/kinematic/n4_s{s}" for s in range(10)]
    world = load_scenario(scenario)
    original = sim.batched.BatchedBoxPushing.reset

    def reset_without_memo(env, *args, **kwargs):
        env._layout_memo = NoMemo()
        return original(env, *args, **kwargs)

    if not memo:
        sim.batched.BatchedBoxPushing.reset = reset_without_memo
    try:
        best = float("inf")
        for _ in range(repeats):
            started = time.perf_counter()
            evaluate_cell(runs, run_agents, 0.1, "kinematic", episodes, options=eval_options({}, "bench"),
                          scenario=world)
            best = min(best, time.perf_counter() - started)
        return best
    finally:
        sim.batched.BatchedBoxPushing.reset = original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--run-agents", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    seconds_per_cell("paper", 5, args.run_agents, 1, True)  # compile and load once
    figures = {"machine": measured_on(), "python": platform.python_version(), "episodes": args.episodes,
               "run_agents": args.run_agents}
    for scenario in ("paper", "paper_varied"):
        for memo in (False, True):
            key = f"{scenario}_{'memo' if memo else 'no_memo'}_s"
            seconds = seconds_per_cell(scenario, args.episodes, args.run_agents, args.repeats, memo)
            figures[key] = round(seconds, 3)
    if args.json:
        print(json.dumps(figures))
        return
    print(f"one cell: 10 runs x {args.episodes} episodes, teams of {args.run_agents}, 10 % noise")
    for scenario in ("paper", "paper_varied"):
        before, after = figures[f"{scenario}_no_memo_s"], figures[f"{scenario}_memo_s"]
        print(f"  {scenario:13s} without memo {before:7.3f} s   with memo {after:7.3f} s   "
              f"({before / after:.2f}x)")


if __name__ == "__main__":
    main()
