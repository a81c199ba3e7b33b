"""Planner distillation (training.distill), the pose sensor it reads, and decentralized execution:
an agent's action is a function of its own input alone."""

from __future__ import annotations

import json
import math
import shutil
import types

import numpy as np
import pytest
import torch

from agents.dqn import NetShape, init_params, sampled_actions
from agents.policy import load_networks
from sim.batched import BatchedBoxPushing
from sim.env import observation_space_of
from sim.kernel import agent_observation_size, observation_size, pose_size
from sim.scenario import load_scenario
from training import distill
from training.distill import (
    DistillSettings,
    check_world,
    distill_grid,
    distill_run,
    distill_settings,
    learner_actions,
    team_inputs,
)
from training.studies import transfer
from training.studies.transfer import EvalOptions, evaluate_cell

POOL_SENSOR = {"sensor": {"observe_pose": True, "observe_team_size": True, "observe_agent_index": True}}


def pool_world(name: str = "paper_varied"):
    base = load_scenario(name)
    return base.overlay(POOL_SENSOR, name=f"{base.name}+pool")


def test_the_pose_sensor_reads_the_box_and_its_nearest_obstacle():
    world = pool_world()
    env = BatchedBoxPushing(3, 4, scenario=world)
    obs = env.reset(layout_seeds=0, episodes=np.arange(3))
    assert observation_size(world) == 9 + 1 + pose_size(world.sensor) == 17 and obs.shape == (3, 17)
    _, state, discs = env.kernel_arrays()
    w, h = world.arena.width, world.arena.height
    pose = obs[:, 10:]
    np.testing.assert_allclose(pose[:, 0], state[:, 0] / w, rtol=1e-6)
    np.testing.assert_allclose(pose[:, 1], state[:, 1] / h, rtol=1e-6)
    np.testing.assert_allclose(pose[:, 2], np.cos(np.radians(state[:, 2])), atol=1e-6)
    np.testing.assert_allclose(pose[:, 3], np.sin(np.radians(state[:, 2])), atol=1e-6)
    np.testing.assert_allclose(pose[:, 4], (discs[:, 0, 0] - state[:, 0]) / w, rtol=1e-5)
    np.testing.assert_allclose(pose[:, 5], (discs[:, 0, 1] - state[:, 1]) / h, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(pose[:, 6], discs[:, 0, 2] / h, rtol=1e-6)
    assert observation_space_of(world).contains(np.append(obs[0], np.float32(0.25)))


def test_the_pose_sensor_picks_the_nearest_of_two_obstacles():
    world = load_scenario("heldout_paper_two_obstacles").overlay(POOL_SENSOR)
    env = BatchedBoxPushing(1, 2, scenario=world)
    obs = env.reset(layout_seeds=0, episodes=[0])
    _, state, discs = env.kernel_arrays()
    gaps = np.hypot(discs[0, :, 0] - state[0, 0], discs[0, :, 1] - state[0, 1]) - discs[0, :, 2]
    near = int(np.argmin(gaps))
    assert discs.shape[1] == 2
    assert obs[0, -3] == pytest.approx((discs[0, near, 0] - state[0, 0]) / world.arena.width, rel=1e-5)


def test_the_pose_reports_the_two_nearest_obstacles_nearest_first():
    """sensor.pose_obstacles = 2: the nearest disc's 3 numbers, then the other's, at poses on
    either side of the two discs (the nearest is the first at two of them, the second at two);
    in a layout of one the second slot reads zeros and the rest is the pose of pose_obstacles =
    1, bit for bit."""
    two = {"sensor": dict(POOL_SENSOR["sensor"], pose_obstacles=2)}
    world = load_scenario("heldout_paper_two_obstacles").overlay(two)
    assert observation_size(world) == 9 + 1 + 4 + 6 and pose_size(world.sensor) == 10
    env = BatchedBoxPushing(4, 6, scenario=world)
    poses = np.array([[150.0, 100.0, 0.0], [260.0, 100.0, 0.0], [450.0, 150.0, 0.0], [300.0, 360.0, 0.0]])
    obs = env.reset(poses=poses)
    _, state, discs = env.kernel_arrays()
    gaps = np.hypot(discs[:, :, 0] - poses[:, None, 0], discs[:, :, 1] - poses[:, None, 1]) - discs[:, :, 2]
    order = np.argsort(gaps, axis=1)
    assert order[:, 0].tolist() == [0, 0, 1, 1]
    w, h = world.arena.width, world.arena.height
    for slot in range(2):
        disc = discs[np.arange(4), order[:, slot]]
        got = obs[:, 14 + 3 * slot:17 + 3 * slot]
        np.testing.assert_allclose(got[:, 0], (disc[:, 0] - poses[:, 0]) / w, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got[:, 1], (disc[:, 1] - poses[:, 1]) / h, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(got[:, 2], disc[:, 2] / h, rtol=1e-6)
    one = load_scenario("paper_varied").overlay(two)
    single = BatchedBoxPushing(3, 4, scenario=one).reset(layout_seeds=0, episodes=np.arange(3))
    nearest = BatchedBoxPushing(3, 4, scenario=pool_world()).reset(layout_seeds=0, episodes=np.arange(3))
    np.testing.assert_array_equal(single[:, :17], nearest)
    np.testing.assert_array_equal(single[:, 17:], 0.0)
    assert observation_space_of(world).contains(np.append(obs[0], np.float32(0.25)))


def test_pose_obstacles_is_refused_outside_one_or_two_and_without_the_pose():
    with pytest.raises(ValueError, match=r"sensor\.pose_obstacles: expected an integer in \[1, 2\], got 3"):
        load_scenario("paper").overlay({"sensor": {"observe_pose": True, "pose_obstacles": 3}})
    with pytest.raises(ValueError, match=r"sensor\.pose_obstacles: expected 1 without sensor\.observe_pose"):
        load_scenario("paper").overlay({"sensor": {"pose_obstacles": 2}})
    assert "pose_obstacles" not in load_scenario("paper").overlay(POOL_SENSOR).to_dict()["sensor"]


def test_an_agents_action_is_a_function_of_its_own_input_alone():
    """Decentralized execution: perturbing every other agent's input leaves an agent's action as
    it was, while its own input moves it."""
    world = pool_world()
    shape = NetShape(obs_size=agent_observation_size(world), hidden=64)
    params = init_params(shape, torch.Generator().manual_seed(3), 12)
    env = BatchedBoxPushing(64, 5, scenario=world)
    x = team_inputs(env.reset(layout_seeds=0, episodes=np.arange(64)), 5)
    members = np.array([7, 0, 3, 11, 5])
    base = learner_actions(shape, params, members, x)
    rng = np.random.default_rng(0)
    moved_own = 0
    for agent in range(5):
        others = x.copy()
        for j in range(5):
            if j != agent:
                others[j] = rng.normal(size=others[j].shape).astype(np.float32) * 3.0
        after = learner_actions(shape, params, members, others)
        np.testing.assert_array_equal(after[:, agent], base[:, agent])
        own = x.copy()
        own[agent] = rng.normal(size=own[agent].shape).astype(np.float32) * 3.0
        moved_own += int((learner_actions(shape, params, members, own)[:, agent] != base[:, agent]).sum())
    assert moved_own > 0


def test_an_agent_reads_its_own_index():
    x = team_inputs(np.zeros((2, 17), dtype=np.float32), 4)
    assert x.shape == (4, 2, 18)
    np.testing.assert_allclose(x[:, 0, -1], np.arange(4) / 12.0)


def test_a_distilled_run_learns_the_planner_and_plays_like_a_trained_run(tmp_path):
    """Two rounds on a few boxes: the learner agrees with the planner on most labels by the
    second round, the run is a networks file that evaluate_cell plays, and the same seed gives
    the same bits."""
    settings = DistillSettings(pool_min=2, pool_agents=4, rounds=1, envs=4, steps=40, hidden=32,
                               train_steps=300, batch=256, planner_samples=4)
    world = pool_world()
    record = distill_run(settings, world, 0, tmp_path / "a")
    rounds = record["rounds"]
    assert [r["round"] for r in rounds] == [0, 1]
    labels_round0 = sum(m * settings.envs * settings.steps for m in settings.pool)
    assert rounds[0]["labels"] == labels_round0 and rounds[1]["labels"] == 2 * labels_round0
    assert rounds[1]["agreement"] > 0.4  # chance: about 1/6
    nets = load_networks(tmp_path / "a")
    assert nets.n_agents == 4 and nets.agent_index and nets.shape.hidden == 32
    cell = evaluate_cell([tmp_path / "a"], 3, 0.1, "kinematic", 20)
    assert cell.success > 0.3  # random pushes succeed in none of 20 (test_planners' baseline)
    distill_run(settings, world, 0, tmp_path / "b")
    assert (tmp_path / "a" / "networks.pt").read_bytes() == (tmp_path / "b" / "networks.pt").read_bytes()
    saved = json.loads((tmp_path / "a" / "distill.json").read_text())
    assert saved["settings"]["rounds"] == 1 and math.isfinite(saved["rounds"][-1]["loss"])


def test_a_finished_run_of_other_settings_is_refused(tmp_path):
    settings = DistillSettings(pool_agents=3, rounds=0, envs=2, steps=5, hidden=8, train_steps=2,
                               planner_samples=1)
    world = pool_world()
    assert distill_grid(settings, world, [0], tmp_path, 1, log=lambda m: None) == 1
    assert distill_grid(settings, world, [0], tmp_path, 1, log=lambda m: None) == 0  # finished: skipped
    other = DistillSettings(pool_agents=3, rounds=0, envs=2, steps=5, hidden=8, train_steps=3,
                            planner_samples=1)
    with pytest.raises(ValueError, match=r"n3_s0: trained with other settings \(train_steps\)"):
        distill_grid(other, world, [0], tmp_path, 1)


def test_a_record_from_before_a_setting_existed_reads_it_at_its_default(tmp_path):
    settings = DistillSettings(pool_agents=3, rounds=0, envs=2, steps=5, hidden=8, train_steps=2,
                               planner_samples=1)
    distill_grid(settings, pool_world(), [0], tmp_path, 1, log=lambda m: None)
    record = tmp_path / "n3_s0" / "distill.json"
    data = json.loads(record.read_text())
    del data["settings"]["train_obstacle_x"], data["settings"]["train_obstacle_y"]
    record.write_text(json.dumps(data))
    assert distill_grid(settings, pool_world(), [0], tmp_path, 1, log=lambda m: None) == 0
    wider = DistillSettings(pool_agents=3, rounds=0, envs=2, steps=5, hidden=8, train_steps=2,
                            planner_samples=1, train_obstacle_x=90.0)
    with pytest.raises(ValueError, match=r"trained with other settings \(train_obstacle_x\)"):
        distill_grid(wider, pool_world(), [0], tmp_path, 1)


def test_the_training_layouts_draw_the_obstacle_from_the_range_set_and_the_run_records_it(tmp_path):
    settings = DistillSettings(pool_agents=3, rounds=0, envs=2, steps=5, hidden=8, train_steps=2,
                               planner_samples=1, train_obstacle_x=100.0)
    world = settings.training_world(pool_world())
    assert (world.variation.obstacle_x, world.variation.obstacle_y) == (100.0, 40.0)  # y: the arena's
    assert DistillSettings().training_world(pool_world()) == pool_world()
    distill_grid(settings, pool_world(), [0], tmp_path, 1, log=lambda m: None)
    recorded = json.loads((tmp_path / "n3_s0" / "config.json").read_text())["config"]["scenario"]
    assert recorded["variation"]["obstacle_x"] == 100.0


def test_second_layouts_play_half_of_each_rounds_boxes_with_the_recipes_sensor(tmp_path, monkeypatch):
    two = {"sensor": dict(POOL_SENSOR["sensor"], pose_obstacles=2)}
    world = pool_world().overlay(two)
    settings = DistillSettings(pool_agents=3, rounds=1, envs=5, steps=4, hidden=8, train_steps=2,
                               planner_samples=1, second_layouts="paper_two_varied")
    (first, boxes), (second, half) = settings.worlds(world)
    assert (first, boxes, half) == (world, 3, 2)
    assert len(second.obstacles) == 2 and second.sensor == world.sensor
    assert second.variation.obstacle_y == 20.0  # the second scenario's own layouts
    played = []

    class Recording(distill.BatchedBoxPushing):
        def __init__(self, n_envs, n_agents, scenario):
            played.append((n_envs, n_agents, len(scenario.obstacles)))
            super().__init__(n_envs, n_agents, scenario=scenario)

    monkeypatch.setattr(distill, "BatchedBoxPushing", Recording)
    record = distill_run(settings, world, 0, tmp_path / "n3_s0")
    assert played == [(3, 2, 1), (2, 2, 2), (3, 3, 1), (2, 3, 2)] * 2  # 2 rounds x sizes 2, 3 x worlds
    assert [r["labels"] for r in record["rounds"]] == [100, 200]  # (3 + 2 boxes) x 4 steps x (2 + 3 agents)
    assert record["settings"]["second_layouts"] == "paper_two_varied"


def test_second_layouts_of_another_arena_or_with_one_box_are_refused_by_field():
    with pytest.raises(ValueError, match=r"second_layouts: 'authors_2019_varied''s arena differs from the "
                                         r"training scenario"):
        DistillSettings(second_layouts="authors_2019_varied").worlds(pool_world())
    with pytest.raises(ValueError, match=r"second_layouts: scenario: 'nowhere' is neither a file nor"):
        DistillSettings(second_layouts="nowhere").worlds(pool_world())
    with pytest.raises(ValueError, match=r"envs: expected >= 2 with second_layouts"):
        DistillSettings(envs=1, second_layouts="paper_two_varied")
    with pytest.raises(ValueError, match=r"second_layouts: expected a scenario name, got 3"):
        DistillSettings(second_layouts=3)


@pytest.mark.parametrize("settings, message", [
    ({"train_obstacle_y": -5.0}, r"train_obstacle_y: expected a number of px >= 0, got -5.0"),
    ({"rounds": -1}, r"rounds: expected an integer >= 0, got -1"),
    ({"pool_agents": 13}, r"pool_min, pool_agents: expected 2 <= pool_min <= pool_agents <= 12"),
    ({"noise": 2.0}, r"noise: expected a probability in \[0, 1\], got 2.0"),
    ({"epochs": 3}, r"recipe x: unknown key\(s\) \['epochs'\]"),
    ({"hidden": 0}, r"hidden: expected an integer >= 1, got 0"),
])
def test_bad_settings_are_refused_by_name(settings, message):
    with pytest.raises(ValueError, match=message):
        distill_settings(settings, "recipe x")


def test_a_world_without_the_pools_inputs_is_refused_by_field():
    with pytest.raises(ValueError, match=r"sensor.observe_pose: expected true"):
        check_world(load_scenario("paper_varied").overlay(
            {"sensor": {"observe_team_size": True, "observe_agent_index": True}}), "recipe x")


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A distilled run of the pool 2-3, in a sweep directory (n3_s0)."""
    out = tmp_path_factory.mktemp("tiny")
    settings = DistillSettings(pool_agents=3, rounds=0, envs=2, steps=5, hidden=8, train_steps=2,
                               planner_samples=1)
    distill_grid(settings, pool_world(), [0], out, 1, log=lambda m: None)
    return out


def test_a_team_outside_the_pool_or_another_arena_is_refused_by_field(tiny_run):
    run = tiny_run / "n3_s0"
    assert load_networks(run).team_sizes == (2, 3)
    with pytest.raises(ValueError, match=r"run_agents: expected a team size in 2..3, the pool these"):
        evaluate_cell([run], 4, 0.1, "kinematic", 2)
    with pytest.raises(ValueError, match=r"scenario goal: the networks read the pose in the arena of"):
        evaluate_cell([run], 2, 0.1, "kinematic", 2, scenario=pool_world("authors_2019_varied"))
    held_out = load_scenario("heldout_paper_two_obstacles").overlay(POOL_SENSOR)
    assert 0.0 <= evaluate_cell([run], 2, 0.1, "kinematic", 2, scenario=held_out).success <= 1.0


def test_the_command_line_refuses_a_size_outside_the_pool_in_one_line(tiny_run, tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "training.cli", "evaluate", str(tiny_run), "--run-agents",
                           "2-5", "--episodes", "2", "--noise", "0.1", "--out", str(tmp_path / "t")],
                          capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    last = done.stderr.strip().splitlines()
    assert last == ["boxpush evaluate: --run-agents: expected a team size in 2..3, the pool these networks "
                    "were trained on, got 4"], done.stderr


def test_evaluate_plays_sampled_actions_says_so_and_refuses_other_rules(tiny_run, tmp_path, capsys):
    from training.cli import main

    assert main(["evaluate", str(tiny_run), "--run-agents", "3", "--episodes", "4", "--noise", "0.1",
                 "--actions", "sampled", "--out", str(tmp_path / "s")]) == 0
    assert "actions drawn from the softmax" in (tmp_path / "s" / "transfer_summary.md").read_text()
    capsys.readouterr()
    assert main(["evaluate", str(tiny_run), "--run-agents", "3", "--actions", "softmax",
                 "--out", str(tmp_path / "t")]) == 2
    refused = capsys.readouterr().err.strip()
    assert refused == "boxpush evaluate: --actions: expected one of greedy, sampled, got 'softmax'"
    assert not (tmp_path / "t").exists()


def test_one_agent_acts_on_its_own_observation_as_the_team_does(tiny_run):
    """Networks.act (the PettingZoo view's agent) gives the action GreedyTeam gives that member."""
    from agents.policy import GreedyTeam
    from sim.env import BoxPushingEnv

    nets = load_networks(tiny_run / "n3_s0")
    env = BoxPushingEnv(n_agents=3, scenario=pool_world())
    obs, _ = env.reset(seed=1)
    team = GreedyTeam(nets, [2, 0, 1])
    together = team(obs["agent_0"][None, :-1], None)[0]
    alone = [nets.act(member, obs[agent]) for member, agent in zip([2, 0, 1], env.agents)]
    assert alone == together.tolist()
    with pytest.raises(ValueError, match=r"obs: expected one agent's observation of 18 numbers"):
        nets.act(0, obs["agent_0"][:-1])
    with pytest.raises(ValueError, match=r"members: expected a team size in 2..3"):
        GreedyTeam(nets, [0])


def test_sampled_actions_follow_the_softmax_of_the_outputs():
    q = torch.tensor([[2.0, 1.0, 0.0, -1.0, 0.5, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 30.0]])
    draws = sampled_actions(q.expand(100_000, -1, -1), np.random.default_rng(0))  # [100000, 2]
    frequencies = np.bincount(draws[:, 0].numpy(), minlength=6) / 100_000
    np.testing.assert_allclose(frequencies, torch.softmax(q[0].double(), -1).numpy(), atol=0.004)
    assert (draws[:, 1] == 5).all()  # a certain choice is the greedy one
    again = sampled_actions(q.expand(100_000, -1, -1), np.random.default_rng(0))
    assert torch.equal(draws, again)


def certain_copy(run, directory):
    """A copy of `run` whose output layer is 10^4 times larger: the same greedy actions, and a
    softmax that puts all its mass on them."""
    shutil.copytree(run, directory)
    data = torch.load(run / "networks.pt", weights_only=True)
    head = (data["hidden"] + 1) * (data["n_actions"] + 1)  # W2 and b2, the last of the flat params
    data["params"][:, -head:] *= 1e4
    torch.save(data, directory / "networks.pt")
    return directory


def first_actions(monkeypatch, run, run_agents, options):
    """(episodes, run_agents) actions of an evaluation team on its first observations: the team
    that play_transfer builds, handed the start of every episode instead of played."""
    seen = {}

    def first_step(env, team, **kwargs):
        seen["actions"] = team(env.reset(layout_seeds=0, episodes=np.arange(env.n_envs)), None)
        return types.SimpleNamespace(success=np.zeros(env.n_envs, dtype=bool))

    monkeypatch.setattr(transfer, "run_episodes", first_step)
    evaluate_cell([run], run_agents, 0.0, "kinematic", 200, options=options)
    return seen["actions"]


def test_a_sampling_team_draws_each_members_action_from_its_own_network_on_its_own_input(
        tiny_run, tmp_path, monkeypatch):
    """The sampled team's wiring is the greedy team's: where each network's softmax is certain
    the two act alike, member by member; where it is not (a barely trained network), the draws
    often leave the greedy choice; and the same cell draws the same actions."""
    sampled = EvalOptions(actions="sampled")
    certain = certain_copy(tiny_run / "n3_s0", tmp_path / "certain")
    for m in (2, 3):
        greedy = first_actions(monkeypatch, certain, m, EvalOptions())
        np.testing.assert_array_equal(first_actions(monkeypatch, certain, m, sampled), greedy)
    loose = first_actions(monkeypatch, tiny_run / "n3_s0", 3, sampled)
    greedy = first_actions(monkeypatch, tiny_run / "n3_s0", 3, EvalOptions())
    assert 0.2 < (loose != greedy).mean() < 0.95  # near-uniform logits of an untrained-ish net
    np.testing.assert_array_equal(first_actions(monkeypatch, tiny_run / "n3_s0", 3, sampled), loose)


def test_render_plays_any_size_of_the_pool_and_refuses_others(tiny_run, tmp_path, monkeypatch, capsys):
    from training.cli import main

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    trace = tmp_path / "two.png"
    assert main(["render", str(tiny_run / "n3_s0"), "--agents", "2", "--trace", str(trace)]) == 0
    assert trace.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "2 agents" in capsys.readouterr().out
    assert main(["render", str(tiny_run / "n3_s0"), "--agents", "4", "--trace", str(trace)]) == 2
    assert "--agents: expected a team size in 2..3" in capsys.readouterr().err
