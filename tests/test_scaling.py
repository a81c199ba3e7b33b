"""The scaling study runner (training.studies.scaling, `boxpush scale`): the declared study parses, a tiny
study trains, tests every run size and held-out layout, summarises with intervals, resumes from
its tables, and refuses bad declarations by name."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from training.cli import main as cli_main
from training.reports.scaling_report import seed_note, write_scaling_report
from training.studies import scaling
from training.studies.scaling import (
    SCALING_COLUMNS,
    SUMMARY_COLUMNS,
    goal_verdict,
    load_scaling,
    parse_scaling,
    worst_cell,
)
from training.studies.transfer import CellEstimate, TransferCell
from training.timings import read_timings

ROOT = Path(__file__).resolve().parent.parent

TINY = {
    "name": "tiny", "run_sizes": [2, 3, 4], "noises": [0.0, 0.1], "seeds": "0-1", "eval_episodes": 3,
    "goal": {"noise": 0.1, "every_run_size": 0.9, "held_out": 0.8},
    "arena": [{"name": "paper", "train": "paper_varied", "held_out": ["heldout_paper_two_obstacles"],
               "settings": {"episodes": 4, "dqn": {"buffer_size": 200, "eps_decay_steps": 500}}}],
    "recipe": [{"name": "baseline", "train_sizes": [3], "hypothesis": "a tiny check"},
               {"name": "motion", "train_sizes": [2], "hypothesis": "an input laid over every layout",
                "scenario_changes": {"sensor": {"observe_motion": True}}},
               {"name": "later", "train_sizes": [3], "hypothesis": "declared only", "kind": "sb3_ppo",
                "status": "not_implemented"}],
}


PPO = {"name": "x", "train_sizes": [3], "hypothesis": "h", "kind": "sb3_ppo"}
DISTILL = {"name": "x", "train_sizes": [12], "hypothesis": "h", "kind": "distill",
           "scenario_changes": {"sensor": {"observe_pose": True, "observe_team_size": True,
                                           "observe_agent_index": True}}}


def read_rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_the_declared_study_parses_with_its_runnable_recipes():
    study = load_scaling(ROOT / "studies/scaling.toml")
    assert [r.name for r in study.recipes if r.runnable] == [
        "baseline", "parameter_sharing", "team_pool", "sharing_and_pool", "pool_motion", "sharing_motion",
        "sharing_pool_motion", "team_size_input", "agent_index", "sb3_ppo", "sb3_ppo_greedy", "sb3_ppo_4x",
        "distill_dagger", "distill_dagger_long", "distill_finetune", "vdn", "qmix", "mappo", "vdn_4x",
        "mappo_4x", "distill_dagger_wide", "distill_dagger_spread", "distill_dagger_two",
        "distill_dagger_two_random", "distill_dagger_two_random_lr", "distill_dagger_two_random_more",
        "distill_dagger_two_random_more_sampled", "distill_dagger_wide_sampled"]
    distill = next(r for r in study.recipes if r.name == "distill_dagger")
    assert study.recipe_seeds(distill, "paper") == tuple(range(5)) and distill.distill().rounds == 4
    wide = next(r for r in study.recipes if r.name == "distill_dagger_wide")
    assert [study.recipe_seeds(wide, a) for a in ("paper", "authors")] == [tuple(range(10)),
                                                                           tuple(range(5))]
    greedy = next(r for r in study.recipes if r.name == "sb3_ppo_greedy")
    assert greedy.runs_name == "sb3_ppo" and greedy.ppo().eval_policy == "greedy"
    assert study.run_sizes == tuple(range(2, 13)) and study.seeds == tuple(range(10))
    assert [a.train for a in study.arenas] == ["paper_varied", "authors_2019_varied"]
    pool = next(r for r in study.recipes if r.name == "team_pool")
    config = study.config(pool, study.arenas[1], 8)
    assert (config.agents, config.team_pool_min, config.episodes, config.dqn.train_every) == (8, 2, 8000, 5)
    assert not config.scenario.variation.fixed


@pytest.mark.parametrize("change, message", [
    ({"recipe": [{"name": "x", "train_sizes": [3]}]}, r"recipe x: hypothesis: expected a sentence"),
    ({"recipe": [{"name": "x", "train_sizes": [], "hypothesis": "h"}]}, r"recipe x: train_sizes"),
    ({"arena": [{"name": "p", "train": "nowhere"}]}, r"arena p: scenario: 'nowhere' is neither"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "kind": "a2c"}]},
     r"recipe x: kind: expected one of \('dqn', 'sb3_ppo', 'distill', 'torchrl'\), got 'a2c'"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "kind": "sb3_ppo",
                  "settings": {"boxes": 0}}]},
     r"recipe x: settings: sb3_ppo.boxes: expected an integer >= 1"),
    ({"recipe": [PPO, {**PPO, "name": "y", "runs_of": "z"}]},
     r"recipe y: runs_of: expected an earlier recipe, one of \['x'\], got 'z'"),
    ({"recipe": [PPO, {**PPO, "name": "y", "runs_of": "x", "settings": {"box_steps": 2 * 64 * 128}}]},
     r"recipe y: runs_of 'x': expected the same train_sizes, seeds, arenas, scenario_changes and training"),
    ({"recipe": [PPO, {**PPO, "name": "y", "runs_of": "x", "settings": {"eval_policy": "greedy"},
                       "train_sizes": [4]}]}, r"recipe y: runs_of 'x': expected the same train_sizes"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h"},
                 {"name": "y", "train_sizes": [3], "hypothesis": "h", "runs_of": "x"}]},
     r"recipe y: runs_of: expected two sb3_ppo or two distill recipes \(got 'dqn' and 'dqn'\)"),
    ({"recipe": [DISTILL, {**DISTILL, "name": "y", "runs_of": "x", "settings": {"rounds": 4}}]},
     r"recipe y: runs_of 'x': expected the same train_sizes, seeds, arenas, scenario_changes and training"),
    ({"recipe": [DISTILL, {**DISTILL, "name": "y", "runs_of": "x", "seeds": "0-2"}]},
     r"recipe y: runs_of 'x': expected the same train_sizes, seeds"),
    ({"recipe": [DISTILL, {**DISTILL, "name": "y", "runs_of": "x", "eval": {"actions": "softmax"}}]},
     r"recipe y in arena paper: eval: eval.actions: expected one of \('greedy', 'sampled'\), got 'softmax'"),
    ({"recipe": [PPO, {**PPO, "name": "y", "runs_of": "x"}, {**PPO, "name": "z", "runs_of": "y"}]},
     r"recipe z: runs_of: 'y' plays 'x''s runs; name 'x'"),
    ({"recipe": [PPO, {**PPO, "name": "y", "runs_of": "x",
                       "scenario_changes": {"sensor": {"observe_motion": True}}}]},
     r"recipe y: runs_of 'x': expected the same train_sizes, seeds, arenas, scenario_changes"),
    ({"recipe": [{"name": "y", "train_sizes": [3], "hypothesis": "h", "init_from": "x"},
                 {"name": "x", "train_sizes": [3], "hypothesis": "h"}]},
     r"recipe y: init_from: expected an earlier recipe with networks, one of \[\], got 'x'"),
    ({"recipe": [PPO, {"name": "y", "train_sizes": [3], "hypothesis": "h", "init_from": "x"}]},
     r"recipe y: init_from: expected an earlier recipe with networks, one of \[\], got 'x'"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h"},
                 {**PPO, "name": "y", "init_from": "x"}]},
     r"recipe y: init_from: expected a DQN recipe \(kind 'dqn'\)"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h"},
                 {"name": "y", "train_sizes": [4], "hypothesis": "h", "init_from": "x"}]},
     r"recipe y: init_from 'x': expected its train_sizes \[3\], seeds and arenas"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "arenas": ["funnel"]}]},
     r"recipe x: arenas: expected a list of the arenas \['paper'\], got \['funnel'\]"),
    ({"recipe": [{**PPO, "scenario_changes": {"sensor": {"observe_agent_index": True}}}]},
     r"recipe x: sensor.observe_agent_index in arena paper: one shared PPO policy"),
    ({"recipe": [PPO], "arena": [{**TINY["arena"][0], "eval": {"noise": "non_greedy"}}]},
     r"recipe x: arena paper's eval.noise 'non_greedy': an sb3_ppo recipe is played with noise 'uniform'"),
    ({"recipe": [PPO], "arena": [{**TINY["arena"][0], "eval": {"extra_members": "explore"}}]},
     r"recipe x: arena paper's eval.extra_members 'explore'"),
    ({"recipe": [{**PPO, "eval": {"actions": "sampled"}}]},
     r"recipe x: arena paper's eval.actions 'sampled': an sb3_ppo recipe is played with actions 'greedy'"),
    ({"recipe": [{**PPO, "settings": {"box_steps": 1000}}]},
     r"recipe x: settings: sb3_ppo.box_steps: expected a multiple of boxes x n_steps \(64 x 128: whole "
     r"rollouts\), got 1000"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h",
                  "scenario_changes": {"sensor": {"sees": True}}}]}, r"recipe x: scenario_changes: .*'sees'"),
    ({"goal": {"noise": 0.3}}, r"goal.noise: expected one of the noises"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "settings": {"gama": 1}}]},
     r"unknown field 'gama'"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "arena_seeds": {"funnel": "0-4"}}]},
     r"recipe x: arena_seeds: expected arenas the recipe runs in, one of \['paper'\], got 'funnel'"),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "arena_seeds": {"paper": "4-0"}}]},
     r"recipe x: arena_seeds: paper: seeds: expected seeds in 0\.\."),
    ({"recipe": [{"name": "x", "train_sizes": [3], "hypothesis": "h", "arena_seeds": "0-4"}]},
     r"recipe x: arena_seeds: expected a table of arena = seeds, got '0-4'"),
    ({"colour": 1}, r"unknown key\(s\) \['colour'\]"),
])
def test_bad_declarations_are_refused_by_name(change, message):
    with pytest.raises(ValueError, match=message):
        parse_scaling({**TINY, **change})


def estimate(n: int, m: int, success: float, resampled: list[float]) -> CellEstimate:
    cell = TransferCell(n, m, 0.1, "kinematic", success, 0.0, 1.0, 10, 2, (success, success))
    return CellEstimate(cell, success, 0.0, 2, np.array(resampled))


def test_the_worst_cell_is_the_best_train_sizes_minimum_over_run_sizes():
    estimates = [estimate(3, 2, 0.9, [0.9, 0.8]), estimate(3, 9, 0.4, [0.5, 0.3]),
                 estimate(6, 2, 0.7, [0.6, 0.7]), estimate(6, 9, 0.6, [0.7, 0.5])]
    value, resampled = worst_cell(estimates, 0.1)
    assert value == 0.6  # size 6's worst (0.6) beats size 3's (0.4)
    assert resampled.tolist() == [0.6, 0.5]  # in each resample: max over sizes of their minimum


def test_the_goal_verdict_follows_the_intervals():
    def rows(worst, held):
        return [{"part": "worst", "ci_low": worst[0], "ci_high": worst[1]},
                {"part": "held_out", "ci_low": held[0], "ci_high": held[1]}]
    goal = {"every_run_size": 0.9, "held_out": 0.8}
    assert goal_verdict(rows((0.91, 0.99), (0.85, 0.9)), goal) == "met"
    assert goal_verdict(rows((0.5, 0.89), (0.85, 0.9)), goal) == "missed"
    assert goal_verdict(rows((0.85, 0.95), (0.85, 0.9)), goal) == "unresolved"


def test_a_tiny_study_trains_tests_every_size_and_layout_and_resumes(tmp_path, monkeypatch):
    study = parse_scaling(TINY)
    report = write_scaling_report(study, tmp_path, scaling.run_scaling(study, tmp_path, log=lambda m: None))
    assert report.read_text().startswith("# tiny")
    assert (tmp_path / "runs/paper/baseline/n3_s1/networks.pt").is_file()
    every = read_rows(tmp_path / "scaling.csv")
    assert list(every[0]) == list(SCALING_COLUMNS)
    cells = [c for c in every if c["recipe"] == "baseline"]
    motion = [c for c in every if c["recipe"] == "motion"]
    assert len(motion) == len(cells) and {c["train_agents"] for c in motion} == {"2"}
    recorded = json.loads((tmp_path / "runs/paper/motion/n2_s0/config.json").read_text())
    assert recorded["config"]["scenario"]["sensor"]["observe_motion"] is True
    assert recorded["config"]["dqn"]["update_kernel"] == "numba"  # 12 inputs: fused too
    train = [c for c in cells if c["layout"] == "train"]
    held = [c for c in cells if c["layout"] == "heldout_paper_two_obstacles"]
    assert sorted({(c["run_agents"], c["noise"]) for c in train}) == [
        (m, p) for m in ("2", "3", "4") for p in ("0.0", "0.1")]
    assert [c["run_agents"] for c in held] == ["2", "3", "4"] and {c["noise"] for c in held} == {"0.1"}
    for c in cells:
        assert float(c["ci_low"]) <= float(c["success"]) <= float(c["ci_high"]) and c["networks"] == "2"
    summary = [r for r in read_rows(tmp_path / "summary.csv") if r["recipe"] == "baseline"]
    assert list(summary[0]) == [*SUMMARY_COLUMNS, "goal"]
    assert [r["part"] for r in summary] == ["diagonal", "down", "up", "worst", "held_out"]
    worst = min(float(c["success"]) for c in train if c["noise"] == "0.1")
    assert float(summary[3]["success"]) == pytest.approx(worst, abs=5e-5)
    assert "later" in report.read_text() and "not implemented yet" in report.read_text()
    # How far from the goal: the worst cell's size and its points short of 90, the weakest layout.
    at = min((c for c in train if c["noise"] == "0.1"), key=lambda c: float(c["success"]))["run_agents"]
    held_mean = 100 * sum(float(c["success"]) for c in held) / len(held)
    gap = (f"| baseline | paper | {100 * worst:.1f} | {at} | {90 - 100 * worst:+.1f} | "
           f"{100 * float(summary[4]['success']):.1f} | {80 - 100 * float(summary[4]['success']):+.1f} | "
           f"heldout_paper_two_obstacles ({held_mean:.1f}) |")
    assert gap in report.read_text()
    assert (tmp_path / "figures/heatmap_paper_baseline.png").read_bytes()[:4] == b"\x89PNG"
    # A second call trains nothing and plays nothing: the runs are finished, the tables stored.
    before = (tmp_path / "scaling.csv").read_bytes()

    def no_play(*args, **kwargs):
        raise AssertionError("a stored table was played again")

    monkeypatch.setattr("training.studies.scaling.evaluate_cell", no_play)
    scaling.run_scaling(study, tmp_path, log=lambda m: None)
    assert (tmp_path / "scaling.csv").read_bytes() == before
    # A stored table of other seeds than the recipe's (its seeds changed) is played again.
    fewer = parse_scaling({**TINY, "seeds": "0"})
    with pytest.raises(AssertionError, match="a stored table was played again"):
        scaling.table_cells(fewer, fewer.recipes[0], fewer.arenas[0], tmp_path / "runs/paper/baseline",
                            "train", tmp_path / "tables/paper/baseline/train", lambda m: None)
    # Each stage's wall time was kept once (the second call did nothing), and the report sums them.
    train_times = read_timings(tmp_path / "runs/paper/baseline")
    assert [(e["command"], e["runs"]) for e in train_times] == [("scale train", 2)]
    table_times = [read_timings(tmp_path / "tables/paper/baseline" / layout)
                   for layout in ("train", "heldout_paper_two_obstacles")]
    assert [[e["cells"] for e in t] for t in table_times] == [[6], [3]]
    walls = scaling.stage_walls(study, tmp_path, [("baseline", "paper")])["baseline", "paper"]
    assert walls["train"] == train_times[0]["wall_s"] > 0
    assert walls["tables"] == pytest.approx(sum(t[0]["wall_s"] for t in table_times))
    assert f"| baseline | paper | {walls['train']:.0f} s | {walls['tables']:.0f} s |" in report.read_text()


def test_a_recipe_named_with_its_arena_runs_in_that_arena_only():
    named = ("baseline", "paper/sharing_and_pool")
    runs = [(a, r) for a in ("paper", "authors") for r in ("baseline", "sharing_and_pool", "team_pool")
            if scaling.chosen(named, a, r)]
    assert runs == [("paper", "baseline"), ("paper", "sharing_and_pool"), ("authors", "baseline")]
    assert scaling.chosen((), "authors", "team_pool")  # none named: every recipe


def test_the_cli_takes_a_recipe_in_one_arena_and_names_a_wrong_one(tmp_path, capsys):
    assert cli_main(["scale", str(ROOT / "studies/scaling.toml"), "--out", str(tmp_path),
                     "--recipes", "authors/magic"]) == 2
    assert "--recipes: unknown ['authors/magic']" in capsys.readouterr().err


def test_the_cli_names_unknown_recipes(tmp_path, capsys):
    assert cli_main(["scale", str(ROOT / "studies/scaling.toml"), "--out", str(tmp_path),
                     "--recipes", "baseline,magic"]) == 2
    assert "--recipes: unknown ['magic']" in capsys.readouterr().err


def networks_bytes(runs: Path) -> dict[str, bytes]:
    return {str(p.relative_to(runs)): p.read_bytes() for p in sorted(runs.rglob("networks.pt"))}


def test_a_recipe_trained_as_ray_tasks_gives_the_networks_of_local_workers(tmp_path):
    """`boxpush scale --ray-address local` trains through the sweep's runner: the same bits."""
    pytest.importorskip("ray")
    study = parse_scaling({**TINY, "recipe": TINY["recipe"][:1]})  # baseline: train size 3, seeds 0-1
    scaling.train_recipe(study, study.recipes[0], study.arenas[0], tmp_path / "workers", 2,
                         log=lambda m: None)
    said = []
    scaling.train_recipe(study, study.recipes[0], study.arenas[0], tmp_path / "ray", 2,
                         log=said.append, ray_address="local")
    assert any("on Ray at local" in line for line in said), said  # Ray ran the jobs
    local, on_ray = networks_bytes(tmp_path / "workers"), networks_bytes(tmp_path / "ray")
    assert sorted(local) == ["n3_s0/networks.pt", "n3_s1/networks.pt"]
    assert on_ray == local
    # Resumable as the sweep is: a second call finds the runs finished and trains nothing.
    scaling.train_recipe(study, study.recipes[0], study.arenas[0], tmp_path / "ray", 2,
                         log=lambda m: pytest.fail(f"trained again: {m}") if "done" in m else None,
                         ray_address="local")
    assert networks_bytes(tmp_path / "ray") == local


def test_ray_refuses_the_ppo_recipes_before_any_work(tmp_path):
    study = parse_scaling({**TINY, "recipe": [{**PPO, "settings": {"boxes": 1}}]})
    with pytest.raises(ValueError,
                       match=r"--ray-address: the sb3_ppo, distill and torchrl recipe\(s\) \['x'\] train on "):
        scaling.run_scaling(study, tmp_path, ray_address="local", log=lambda m: None)
    assert not any(tmp_path.iterdir())


def test_a_recipe_with_init_from_starts_from_that_recipes_runs_in_the_same_arena(tmp_path):
    frozen = {"learning_starts": 10**6, "eps_start": 0.0, "eps_end": 0.0}  # no update, greedy
    study = parse_scaling({**TINY, "recipe": [
        {"name": "base", "train_sizes": [3], "hypothesis": "h"},
        {"name": "tuned", "train_sizes": [3], "hypothesis": "h", "init_from": "base", "settings": frozen}]})
    runs = tmp_path / "runs" / "paper"
    for recipe in study.recipes:
        scaling.train_recipe(study, recipe, study.arenas[0], runs / recipe.name, workers=1, log=lambda m: None)
    for seed in study.seeds:
        base, tuned = (torch.load(runs / name / f"n3_s{seed}" / "networks.pt")["params"] for name in ("base", "tuned"))
        assert torch.equal(base, tuned)
    recorded = json.loads((runs / "tuned" / "n3_s0" / "config.json").read_text())["config"]
    assert recorded["init_from"] == "../base"  # beside it: the study's runs move as one


def test_arena_seeds_train_and_play_those_seeds_in_that_arena_alone(tmp_path, monkeypatch):
    two = {**TINY, "arena": [TINY["arena"][0], {**TINY["arena"][0], "name": "other"}],
           "recipe": [{"name": "r", "train_sizes": [3], "hypothesis": "h", "arena_seeds": {"other": "1"}}]}
    study = parse_scaling(two)
    assert [study.recipe_seeds(study.recipes[0], a.name) for a in study.arenas] == [(0, 1), (1,)]
    assert seed_note(study) == "r 2 (other 1)"  # elsewhere the study's 2
    assert seed_note(parse_scaling(TINY)) == "none"
    swept = []

    def fake_sweep(base, sizes, seeds, runs, **kwargs):
        swept.append((runs.name, seeds))
        raise StopIteration

    monkeypatch.setattr(scaling, "sweep", fake_sweep)
    for arena in study.arenas:
        with pytest.raises(StopIteration):
            scaling.train_recipe(study, study.recipes[0], arena, tmp_path / arena.name, 1, log=lambda m: None)
    assert swept == [("paper", [0, 1]), ("other", [1])]


def test_second_layouts_are_checked_in_the_arenas_a_distill_recipe_runs_in_alone():
    """paper_two_varied lies in the paper's arena: a distill recipe of the authors' funnel may not
    learn from it, one declared for the paper's arena only parses beside that funnel."""
    pose = {"sensor": {"observe_pose": True, "observe_team_size": True, "observe_agent_index": True}}
    distilled = {"name": "d", "train_sizes": [12], "hypothesis": "h", "kind": "distill",
                 "scenario_changes": pose, "settings": {"second_layouts": "paper_two_varied"}}
    funnel = {"name": "funnel", "train": "authors_2019_varied", "settings": {}}
    both = {**TINY, "arena": [TINY["arena"][0], funnel], "recipe": [distilled]}
    with pytest.raises(ValueError, match=r"recipe d in arena funnel: distill settings: second_layouts: "
                                         r"'paper_two_varied''s arena differs"):
        parse_scaling(both)
    study = parse_scaling({**both, "recipe": [{**distilled, "arenas": ["paper"]}]})
    assert study.recipes[0].distill().second_layouts == "paper_two_varied"


def test_a_recipe_declared_for_some_arenas_runs_in_those_only(tmp_path, monkeypatch):
    two = {**TINY, "arena": [TINY["arena"][0], {**TINY["arena"][0], "name": "other"}],
           "recipe": [{"name": "here", "train_sizes": [3], "hypothesis": "h", "arenas": ["other"]}]}
    study = parse_scaling(two)
    assert [a.name for a in study.arenas if study.recipes[0].runs_in(a.name)] == ["other"]
    trained = []

    def fake_train(study, recipe, arena, runs, workers, log, ray_address):
        trained.append(arena.name)
        raise StopIteration  # far enough: which arena it would train in

    monkeypatch.setattr(scaling, "train_recipe", fake_train)
    with pytest.raises(StopIteration):
        scaling.run_scaling(study, tmp_path, log=lambda m: None)
    assert trained == ["other"]


def test_a_recipes_eval_is_laid_over_its_arenas_where_its_cells_are_played(tmp_path, monkeypatch):
    study = parse_scaling({**TINY, "arena": [{**TINY["arena"][0], "eval": {"assignment": "per_seed"}}],
                           "recipe": [DISTILL, {**DISTILL, "name": "y", "runs_of": "x",
                                                "eval": {"actions": "sampled"}}]})
    played = []

    def record(runs, run_agents, noise, physics, episodes, options, scenario):
        played.append(options)
        return TransferCell(12, run_agents, noise, physics, 0.5, 0.4, 0.6, episodes, len(runs), (0.5, 0.5))

    monkeypatch.setattr("training.studies.scaling.evaluate_cell", record)
    for recipe, actions in zip(study.recipes, ("greedy", "sampled")):
        played.clear()
        scaling.table_cells(study, recipe, study.arenas[0], tmp_path / "runs", "train",
                            tmp_path / recipe.name, lambda m: None)
        assert played and {(o.actions, o.assignment) for o in played} == {(actions, "per_seed")}
