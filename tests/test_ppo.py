"""The sb3_ppo recipe (training.ppo): its settings and files are checked by name, its evaluation
plays the shared policy as the transfer tables play a team, and (with the interop extra) its
VecEnv is SuperSuit's vector path step for step, its actor is SB3's, and a run is exact."""

import json

import numpy as np
import pytest
import torch

from agents.rollout import run_episodes
from sim.batched import BatchedBoxPushing
from sim.regions import N_ACTIONS
from sim.scenario import load_scenario
from training.ppo import (
    POLICY_FILE,
    PPOSettings,
    action_logits,
    load_policy,
    play_policies,
    policy_actions,
    ppo_settings,
)
from training.studies.scaling import evaluate_ppo_cell
from training.config import capped

TINY = PPOSettings(box_steps=1024, boxes=8, n_steps=32)


def constant_actor(action: int, obs_size: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """An actor whose logits favour `action` whatever it sees: zero hidden weights, a bias."""
    hidden = [(torch.zeros(64, obs_size), torch.zeros(64)), (torch.zeros(64, 64), torch.zeros(64))]
    bias = torch.full((N_ACTIONS,), -5.0)
    bias[action] = 5.0
    return [*hidden, (torch.zeros(N_ACTIONS, 64), bias)]


@pytest.mark.parametrize("change, message", [
    ({"box_steps": 0}, r"sb3_ppo.box_steps: expected an integer >= 1, got 0"),
    ({"boxes": 2.5}, r"sb3_ppo.boxes: expected an integer >= 1"),
    ({"gamma": 1.5}, r"sb3_ppo.gamma: expected a number in \[0.0, 1.0\]"),
    ({"eval_policy": "argmax"}, r"sb3_ppo.eval_policy: expected one of \('sampled', 'greedy'\)"),
    ({"total_timesteps": 10}, r"recipe r: unknown sb3_ppo setting\(s\) \['total_timesteps'\]"),
])
def test_bad_settings_are_refused_by_name(change, message):
    with pytest.raises(ValueError, match=message):
        ppo_settings(change, "recipe r")


def test_the_evaluation_policy_is_not_part_of_a_runs_training():
    assert PPOSettings(eval_policy="greedy").training() == PPOSettings().training()
    assert "eval_policy" not in PPOSettings().training()


def test_greedy_members_all_take_the_most_likely_action():
    logits = np.array([[0.0, 3.0, 1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0, 0.0, 9.0]], dtype=np.float32)
    actions = policy_actions(logits, 4, "greedy", np.random.default_rng(0))
    assert actions.tolist() == [[1, 1, 1, 1], [5, 5, 5, 5]]


def test_sampled_members_draw_from_the_softmax_each_on_its_own():
    logits = np.log(np.array([[0.1, 0.2, 0.3, 0.4, 0.0, 0.0]], dtype=np.float32) + 1e-12)
    actions = policy_actions(np.repeat(logits, 20_000, axis=0), 3, "sampled", np.random.default_rng(1))
    frequencies = np.bincount(actions.ravel(), minlength=N_ACTIONS) / actions.size
    np.testing.assert_allclose(frequencies, [0.1, 0.2, 0.3, 0.4, 0.0, 0.0], atol=0.01)
    # Members draw apart: with one shared draw all three would agree in every row.
    assert (actions[:, 0] != actions[:, 1]).mean() == pytest.approx(1 - 0.3, abs=0.02)


def test_a_policy_plays_the_same_episodes_as_the_team_it_is():
    """A greedy actor that always picks region 2 plays exactly the team that always pushes 2:
    the same layouts, the authors' step cap, the same noise draws."""
    scenario = load_scenario("authors_2019_varied")
    env = BatchedBoxPushing(3, 1, scenario=scenario)
    actor = constant_actor(2, env.obs_size)
    got = play_policies([actor, actor], 4, 0.3, 5, np.random.default_rng(7), scenario, "greedy",
                        max_steps=201, layout_seed=3)
    team_env = BatchedBoxPushing(10, 4, scenario=capped(scenario, 201))
    want = run_episodes(team_env, lambda obs, poses: np.full((len(obs), 4), 2), noise=0.3,
                        rng=np.random.default_rng(7), compact=True, layout_seed=3,
                        layout_episodes=np.arange(10) % 5)
    np.testing.assert_array_equal(got, want.success)


def test_a_cell_is_each_runs_success_with_its_interval(tmp_path):
    """Two runs of 3 agents played by 4 at 50 % noise: each run's success is its own episodes'
    (drawn from the cell's seed (0, trained, run size, noise) as a DQN cell's), the cell their mean."""
    scenario = load_scenario("paper")
    obs_size = BatchedBoxPushing(1, 1, scenario=scenario).obs_size
    runs = []
    for seed in range(2):
        run = tmp_path / f"n3_s{seed}"
        run.mkdir()
        policy = {"format": 1, "n_agents": 3, "obs_size": obs_size, "actor": constant_actor(0, obs_size)}
        torch.save(policy, run / POLICY_FILE)
        runs.append(run)
    cell = evaluate_ppo_cell(runs, 4, 0.5, 40, "greedy", scenario)
    team_env = BatchedBoxPushing(80, 4, scenario=scenario)
    want = run_episodes(team_env, lambda obs, poses: np.zeros((len(obs), 4), dtype=np.int64), noise=0.5,
                        rng=np.random.default_rng([0, 3, 4, 500]), compact=True,
                        layout_episodes=np.arange(80) % 40).success.reshape(2, 40).mean(axis=1)
    assert (cell.train_agents, cell.run_agents, cell.networks, cell.episodes) == (3, 4, 2, 40)
    assert cell.per_run == tuple(want) and cell.success == pytest.approx(want.mean())
    assert 0.0 < cell.success < 1.0 and cell.ci_low <= cell.success <= cell.ci_high


def test_a_missing_corrupt_or_foreign_policy_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"policy.pt: no trained sb3_ppo policy"):
        load_policy(tmp_path)
    (tmp_path / POLICY_FILE).write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"policy.pt: cannot be read as an sb3_ppo policy"):
        load_policy(tmp_path)
    torch.save({"format": 99, "actor": []}, tmp_path / POLICY_FILE)
    with pytest.raises(ValueError, match=r"policy.pt: policy format 99, expected 1"):
        load_policy(tmp_path)


# --- with Stable-Baselines3 and SuperSuit (the interop extra) ---------------------------------


def test_the_team_vec_env_is_supersuits_vector_path_step_for_step():
    ss = pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    import sim
    from training.ppo import team_vec_env

    n, copies = 3, 2
    ours = team_vec_env(copies, n, load_scenario("paper"))
    theirs = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(sim.parallel_env(n_agents=n)), copies,
                                   num_cpus=1, base_class="stable_baselines3")
    ours.seed(0)
    np.testing.assert_array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(120):
        actions = rng.integers(0, N_ACTIONS, size=copies * n)
        obs, reward, done, infos = ours.step(actions)
        obs_ss, reward_ss, done_ss, infos_ss = theirs.step(actions)
        np.testing.assert_array_equal(obs, obs_ss)
        np.testing.assert_allclose(reward, reward_ss, rtol=1e-6)
        np.testing.assert_array_equal(done, done_ss)
        for mine, its in zip(infos, infos_ss):
            if "terminal_observation" in its:
                np.testing.assert_array_equal(mine["terminal_observation"], its["terminal_observation"])
        ends += int(done.sum())
    assert ends > 0  # random pushes end episodes (contact), so resets were compared too


def test_the_actor_computes_sb3s_action_distribution():
    pytest.importorskip("stable_baselines3")
    from training.ppo import actor_weights, build_ppo, team_vec_env

    env = team_vec_env(4, 3, load_scenario("paper_varied"))
    model = build_ppo(TINY, env, seed=0)
    model.learn(TINY.box_steps * 3)  # trained weights, not the initial ones
    obs = torch.from_numpy(env.reset())
    with torch.no_grad():
        want = model.policy.get_distribution(obs).distribution.logits
        got = torch.log_softmax(action_logits(actor_weights(model.policy), obs), dim=1)
    torch.testing.assert_close(got, want)
    greedy = policy_actions(got.numpy(), 1, "greedy", np.random.default_rng(0))[:, 0]
    np.testing.assert_array_equal(greedy, model.predict(obs.numpy(), deterministic=True)[0])


def test_a_run_is_exact_kept_when_finished_and_refused_under_other_settings(tmp_path):
    pytest.importorskip("stable_baselines3")
    from training.ppo import train_ppo

    scenario = load_scenario("paper_varied")
    first = train_ppo(TINY, scenario, 3, 1, tmp_path / "a")
    second = train_ppo(TINY, scenario, 3, 1, tmp_path / "b")
    for name in (POLICY_FILE, "metrics.csv", "ppo_config.json"):
        assert (first / name).read_bytes() == (second / name).read_bytes()
    other = train_ppo(TINY, scenario, 3, 2, tmp_path / "c")
    assert (other / POLICY_FILE).read_bytes() != (first / POLICY_FILE).read_bytes()  # the seed counts
    stamp = (first / POLICY_FILE).stat().st_mtime_ns
    train_ppo(PPOSettings(**{**TINY.training(), "eval_policy": "greedy"}), scenario, 3, 1, first)
    assert (first / POLICY_FILE).stat().st_mtime_ns == stamp  # finished: not trained again
    with pytest.raises(ValueError, match=r"a finished sb3_ppo run of other settings \(\['settings'\]\)"):
        train_ppo(PPOSettings(box_steps=2048, boxes=8, n_steps=32), scenario, 3, 1, first)
    rows = (first / "metrics.csv").read_text().splitlines()
    assert rows[0] == "timesteps,episodes,success_rate,mean_return"
    assert [int(r.split(",")[0]) for r in rows[1:]] == [768 * k for k in range(1, 5)]  # 8 boxes x 3 x 32
    assert json.loads((first / "ppo_config.json").read_text())["settings"]["box_steps"] == 1024
    assert not (first / "config.json").exists()  # no DQN tool takes it for a TrainConfig


def test_a_tiny_study_trains_once_and_plays_the_runs_sampled_and_greedy(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from training.studies import scaling
    from training.studies.scaling import parse_scaling, run_scaling

    played = []  # (policy, step cap) of every cell played
    evaluate = scaling.evaluate_ppo_cell

    def spy(runs, run_agents, noise, episodes, policy, scenario, max_steps=None, seed=0):
        played.append((policy, max_steps))
        return evaluate(runs, run_agents, noise, episodes, policy, scenario, max_steps, seed)

    monkeypatch.setattr(scaling, "evaluate_ppo_cell", spy)

    settings = {"box_steps": 256, "boxes": 4, "n_steps": 16}
    study = parse_scaling({
        "run_sizes": [2, 4], "noises": [0.0, 0.1], "seeds": "0-1", "eval_episodes": 3,
        "goal": {"noise": 0.1, "every_run_size": 0.9, "held_out": 0.8},
        "arena": [{"name": "paper", "train": "paper_varied", "held_out": ["heldout_paper_two_obstacles"],
                   "eval": {"assignment": "cyclic", "max_steps": 50}}],
        "recipe": [{"name": "ppo", "train_sizes": [3], "hypothesis": "h", "kind": "sb3_ppo",
                    "settings": settings},
                   {"name": "ppo_greedy", "train_sizes": [3], "hypothesis": "h", "kind": "sb3_ppo",
                    "runs_of": "ppo", "settings": {**settings, "eval_policy": "greedy"}}],
    })
    run_scaling(study, tmp_path, workers=1, log=lambda m: None)
    assert sorted(p.name for p in (tmp_path / "runs/paper").iterdir()) == ["ppo"]  # trained once
    assert sorted(p.name for p in (tmp_path / "runs/paper/ppo").glob("n*")) == ["n3_s0", "n3_s1"]
    rows = (tmp_path / "scaling.csv").read_text().splitlines()
    by_recipe = [r.split(",")[0] for r in rows[1:]]
    # each recipe: 2 run sizes x 2 noises in training layouts, 2 run sizes held out
    assert by_recipe.count("ppo") == 6 and by_recipe.count("ppo_greedy") == 6
    assert played == [("sampled", 50)] * 6 + [("greedy", 50)] * 6  # each its own way, the arena's cap
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.glob("runs/paper/ppo/n*/policy.pt")}
    run_scaling(study, tmp_path, workers=1, log=lambda m: None)  # finished: read back, not trained
    assert stamps == {p: p.stat().st_mtime_ns for p in tmp_path.glob("runs/paper/ppo/n*/policy.pt")}


def test_a_timeout_is_marked_for_sb3_to_bootstrap_and_a_contact_is_not():
    pytest.importorskip("stable_baselines3")
    from training.ppo import team_vec_env

    env = team_vec_env(2, 3, capped(load_scenario("paper"), 3))
    env.seed(0)
    first = env.reset()
    for step in range(3):  # 3 pushes of a3 move the box far from every wall and the obstacle
        obs, _, done, infos = env.step(np.full(6, 2))
        assert done.tolist() == [step == 2] * 6
    assert all(info["TimeLimit.truncated"] and not info["is_success"] for info in infos)
    np.testing.assert_array_equal(obs, first)  # the next episode's start
    assert not np.array_equal(infos[0]["terminal_observation"], first[0])  # the pose it reached
    env = team_vec_env(1, 2, load_scenario("paper"))
    env.seed(0)
    env.reset()
    for _ in range(100):  # a2 + a3 push straight on, into the obstacle on the start-goal line
        _, _, done, infos = env.step(np.array([1, 2]))
        if done[0]:
            break
    assert done.all() and infos[0]["TimeLimit.truncated"] is False


def test_training_boxes_draw_layouts_apart_from_the_evaluations():
    pytest.importorskip("stable_baselines3")
    from training.ppo import TRAIN_LAYOUT_BASE, team_vec_env

    env = team_vec_env(4, 2, load_scenario("paper_varied"))
    env.seed(3)
    env.reset()
    np.testing.assert_array_equal(env.env.layout_seeds, TRAIN_LAYOUT_BASE * 4 + np.arange(4))


def test_a_run_is_renamed_into_place_policy_last_and_a_broken_config_is_named(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    import os

    from training.ppo import train_ppo

    renamed = []
    replace = os.replace

    def recording(src, dst):
        renamed.append(os.path.basename(dst))
        replace(src, dst)

    monkeypatch.setattr(os, "replace", recording)
    run = train_ppo(TINY, load_scenario("paper"), 3, 0, tmp_path / "run")
    assert renamed[-1] == POLICY_FILE and sorted(renamed) == ["metrics.csv", POLICY_FILE, "ppo_config.json"]
    (run / "ppo_config.json").write_text("{")  # a finished run whose settings file was cut short
    with pytest.raises(ValueError, match=r"ppo_config.json: a finished sb3_ppo run's settings cannot be "
                                         r"read"):
        train_ppo(TINY, load_scenario("paper"), 3, 0, run)
