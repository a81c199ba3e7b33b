"""Layouts drawn per episode (scenario [variation], sim.layouts): ranges, determinism, the
kernel stepping each env in its own layout exactly as the fixed world of that layout, and the
trainer, the evaluator and the single env drawing the layouts of (seed, episode)."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.rollout import run_episodes
from sim import BatchedBoxPushing, BoxPushingEnv, layouts, load_scenario
from sim.batched import world_of
from sim.kernel import start_problem
from sim.layouts import draw_layout, draw_layouts
from tests.resume import train_killed_then_resumed
from training.config import TrainConfig
from training.rundir import run_dir
from training.trainer import train_grid, train_runs

ROOT = Path(__file__).resolve().parent.parent
SPREAD = {"start_x": 60.0, "start_y": 120.0, "start_theta": 20.0, "obstacle_x": 40.0, "obstacle_y": 80.0}
VARIED = load_scenario("paper").overlay({"variation": SPREAD}, name="varied")
AUTHORS_VARIED = load_scenario("authors_2019").overlay(
    {"variation": {"start_x": 60.0, "start_y": 120.0, "obstacle_y": 40.0}}, name="authors_varied")


def weights(path: Path) -> torch.Tensor:
    return torch.load(path / "networks.pt", weights_only=True)["params"]


def test_a_fixed_scenario_records_no_variation_and_old_configs_still_match():
    assert "variation" not in load_scenario("paper").to_dict()
    assert VARIED.to_dict()["variation"] == SPREAD
    assert load_scenario(VARIED.to_dict()) == VARIED
    # A committed run from before [variation] reads as its fixed scenario.
    saved = json.loads((ROOT / "assets/pretrained/kinematic/n3_s0/config.json").read_text())
    assert TrainConfig.from_dict(saved["config"]).scenario == load_scenario("paper")


@pytest.mark.parametrize("bad, message", [
    ({"start_x": -1.0}, r"variation\.start_x: expected a number in \[0, 10000\]"),
    ({"start_theta": 200.0}, r"variation\.start_theta: expected a number in \[0, 180\]"),
    ({"obstacle_y": "wide"}, r"variation\.obstacle_y: expected a number"),
    ({"spread": 3.0}, r"\[variation\]: unknown setting\(s\) \['spread'\]"),
])
def test_bad_variation_settings_name_the_field(bad, message):
    with pytest.raises(ValueError, match=message):
        load_scenario("paper").overlay({"variation": bad})


@pytest.mark.parametrize("scenario", [VARIED, AUTHORS_VARIED], ids=["paper", "authors_2019"])
def test_drawn_layouts_are_clear_within_their_ranges_and_a_function_of_seed_and_episode(scenario):
    world = world_of(scenario)
    v, start, nominal = scenario.variation, scenario.start, world.circles
    drawn = [draw_layout(scenario, world, seed, e) for seed in (0, 7) for e in range(60)]
    for pose, discs in drawn:
        assert abs(pose[0] - start.x) <= v.start_x and abs(pose[1] - start.y) <= v.start_y
        turn = abs(pose[2] - start.theta % 360.0)
        assert min(turn, 360.0 - turn) <= v.start_theta
        assert np.all(np.abs(discs[:, 0] - nominal[:, 0]) <= v.obstacle_x)
        assert np.all(np.abs(discs[:, 1] - nominal[:, 1]) <= v.obstacle_y)
        assert np.array_equal(discs[:, 2], nominal[:, 2])  # radii stay
        assert start_problem(scenario, tuple(pose.tolist()), discs) is None
    again = draw_layout(scenario, world, 7, 59)
    assert np.array_equal(again[0], drawn[-1][0]) and np.array_equal(again[1], drawn[-1][1])
    starts = np.array([p for p, _ in drawn])
    assert len(np.unique(starts, axis=0)) == len(drawn)  # every (seed, episode) its own
    # The draws spread over the range, not a corner of it.
    assert np.ptp(starts[:, 0]) > v.start_x and np.ptp(starts[:, 1]) > v.start_y


def test_the_layout_memo_changes_no_layout_and_empties_when_full(monkeypatch):
    scenario = load_scenario("paper_varied")
    world = world_of(scenario)
    seeds, episodes = np.array([3, 3, 4, 3, 4, 9]), np.array([0, 1, 0, 0, 1, 1])
    memo: dict = {}
    for _ in range(2):  # filling the memo, then reading it back
        poses, discs = draw_layouts(scenario, world, seeds, episodes, memo)
        for b, (s, e) in enumerate(zip(seeds, episodes)):
            pose, disc = draw_layout(scenario, world, int(s), int(e))
            assert np.array_equal(poses[b], pose) and np.array_equal(discs[b], disc)
    assert sorted(memo) == [(3, 0), (3, 1), (4, 0), (4, 1), (9, 1)]  # each pair drawn once
    monkeypatch.setattr(layouts, "MEMO_SIZE", 4)
    draw_layouts(scenario, world, np.array([1]), np.array([0]), memo)
    assert sorted(memo) == [(1, 0)]


def test_a_range_with_no_clear_start_is_refused_by_name():
    # A corridor 1 px wider than the box: almost no drawn height or heading clears its walls.
    corridor = load_scenario("paper").overlay({
        "arena": {"height": 151.0, "walls": [[0.0, 151.0, 600.0, 151.0], [0.0, 0.0, 600.0, 0.0],
                                             [0.0, 0.0, 0.0, 151.0]]},
        "obstacle": [{"x": 300.0, "y": 75.5, "radius": 15.0}], "goal": {"y": 75.5},
        "start": {"y": 75.5}, "variation": {"start_y": 10000.0, "start_theta": 180.0}}, name="corridor")
    world = world_of(corridor)  # the nominal start is clear
    with pytest.raises(ValueError, match=r"scenario variation: no clear layout in 1000 draws of episode 0"):
        draw_layout(corridor, world, 0, 0)


def test_every_env_steps_in_its_layout_exactly_as_the_fixed_world_of_that_layout():
    """Each env of a varied batch (its own discs in the kernel, autoreset into the next drawn
    layout) must give the bits of a batch on the fixed scenario of that episode's layout."""
    rng = np.random.default_rng(3)
    for scenario in (VARIED, AUTHORS_VARIED):
        varied = BatchedBoxPushing(4, 3, scenario=scenario)
        obs = varied.reset(layout_seeds=[5, 6, 7, 8], episodes=[0, 2, 4, 6])
        worlds = [varied.episode_scenario(b) for b in range(4)]
        fixed = [BatchedBoxPushing(1, 3, scenario=w, autoreset=False) for w in worlds]
        fixed_obs = [f.reset()[0] for f in fixed]
        assert np.array_equal(obs, np.array(fixed_obs))
        restarted = 0
        for _ in range(400):
            actions = rng.integers(0, 6, size=(4, 3))
            out = varied.step(actions)
            for b in range(4):
                ref = fixed[b].step(actions[b:b + 1])
                assert np.array_equal(out.final_obs[b], ref.final_obs[0])
                assert out.reward[b] == ref.reward[0] and np.array_equal(out.poses[b], ref.poses[0])
                assert out.contact[b] == ref.contact[0] and out.success[b] == ref.success[0]
                if out.terminated[b] or out.truncated[b]:
                    restarted += 1
                    world = varied.episode_scenario(b)  # the next episode's layout
                    pose, discs = draw_layout(scenario, varied.world, int(varied.layout_seeds[b]),
                                              int(varied.episodes[b]))
                    assert np.array_equal(np.array(world.start_pose), pose)
                    assert np.array_equal(varied.obstacle_discs[b], discs)
                    fixed[b] = BatchedBoxPushing(1, 3, scenario=world, autoreset=False)
                    assert np.array_equal(out.obs[b], fixed[b].reset()[0])
        assert restarted >= 8  # random pushes end episodes often: the restarts were exercised
        assert varied.episodes.tolist() != [0, 2, 4, 6]


def test_layouts_drawn_ahead_are_the_next_episodes_and_count_once_begun():
    """BatchedBoxPushing.layouts_ahead / layouts_begun (the compiled lockstep begins episodes in
    its own loop): the next layouts of (seed, episode), and an env that began some of them draws
    the one after them next, as if it had stepped through them itself."""
    env = BatchedBoxPushing(3, 3, scenario=VARIED)
    env.reset(layout_seeds=[5, 6, 7], episodes=[0, 2, 4])
    starts, discs = env.layouts_ahead(np.array([2, 0]), 3)
    assert starts.shape == (2, 3, 3) and discs.shape == (2, 3) + env.world.circles.shape
    for k, (b, first) in enumerate(((2, 5), (0, 1))):
        for j in range(3):
            pose, disc = draw_layout(VARIED, env.world, [5, 6, 7][b], first + j)
            assert np.array_equal(starts[k, j], pose) and np.array_equal(discs[k, j], disc)
    env.layouts_begun(np.array([2, 0]), starts, np.array([2, 0]))
    assert env.episodes.tolist() == [0, 2, 6]  # env 0 began none of its layouts ahead
    assert env.episode_scenario(2).start_pose == tuple(starts[0, 1].tolist())


def test_the_pymunk_backend_refuses_a_varied_scenario_by_name():
    with pytest.raises(ValueError, match="scenario variation: the pymunk backend"):
        BatchedBoxPushing(2, 3, physics="pymunk", scenario=VARIED)


def test_bad_layout_seeds_and_episodes_are_refused_by_name():
    env = BatchedBoxPushing(3, 3, scenario=VARIED)
    with pytest.raises(ValueError, match=r"layout_seeds: expected one integer >= 0 or 3"):
        env.reset(layout_seeds=[1, 2])
    with pytest.raises(ValueError, match=r"episodes: expected one integer >= 0 or 3"):
        env.reset(episodes=-1)


def test_the_single_env_plays_the_layouts_of_its_seed_episode_after_episode():
    env = BoxPushingEnv(n_agents=3, scenario=VARIED)
    world = world_of(VARIED)
    firsts = []
    for seed in (4, None, None, 4):
        _, infos = env.reset(seed=seed)
        firsts.append(infos["agent_0"]["box_pose"])
    expected = [tuple(draw_layout(VARIED, world, 4, e)[0].tolist()) for e in (0, 1, 2, 0)]
    assert firsts == expected
    with pytest.raises(ValueError, match="seed: expected an integer >= 0"):
        env.reset(seed=-3)


def test_the_evaluator_plays_the_same_layouts_in_every_run_of_a_cell():
    env = BatchedBoxPushing(6, 3, scenario=VARIED)
    stats = run_episodes(env, lambda obs, poses: np.zeros((len(obs), 3), dtype=np.int64),
                         layout_seed=2, layout_episodes=np.arange(6) % 3)
    starts = stats.trajectories[0]
    assert np.array_equal(starts[:3], starts[3:])  # episode e of each of the two runs
    assert len(np.unique(starts[:3], axis=0)) == 3
    world = world_of(VARIED)
    assert np.array_equal(starts[1], draw_layout(VARIED, world, 2, 1)[0])


QUICK = dict(agents=3, episodes=8, checkpoint_every=3)


def quick_config(**overrides) -> TrainConfig:
    from agents.dqn import DQNConfig

    return TrainConfig(**{**QUICK, **overrides}, scenario=VARIED, dqn=DQNConfig(buffer_size=300,
                                                                                eps_decay_steps=2000))


def test_a_varied_grid_trains_each_run_as_alone_and_resumes_to_the_same_bits(tmp_path):
    config = quick_config()
    train_grid(config, [(3, 1), (4, 2)], tmp_path / "grid", progress=False)
    train_runs(config, [1], tmp_path / "alone", progress=False)
    a, b = run_dir(tmp_path / "grid", 3, 1), run_dir(tmp_path / "alone", 3, 1)
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert torch.equal(weights(a), weights(b))
    k = train_killed_then_resumed(config, 1, tmp_path / "killed", 5)  # after the checkpoint at 3, mid-way
    assert (a / "metrics.csv").read_bytes() == (k / "metrics.csv").read_bytes()
    assert torch.equal(weights(a), weights(k))
    recorded = json.loads((a / "config.json").read_text())["config"]["scenario"]["variation"]
    assert recorded == SPREAD


def test_recordings_of_a_varied_run_draw_each_episodes_own_layout(tmp_path):
    from render.recording import Recording

    train_runs(quick_config(episodes=4, record_every=1), [0], tmp_path, progress=False)
    recs = [Recording.load(p) for p in sorted((run_dir(tmp_path, 3, 0) / "recordings").glob("*.npz"))]
    assert len(recs) == 4
    world = world_of(VARIED)
    for e, rec in enumerate(recs):
        pose, discs = draw_layout(VARIED, world, 0, e)
        assert np.array_equal(rec.poses[0], pose)
        assert rec.scenario.variation.fixed
        assert [(o.x, o.y) for o in rec.scenario.obstacles] == [tuple(d[:2]) for d in discs.tolist()]


@pytest.mark.parametrize("held_out, trained", [
    ("heldout_paper_obstacle_off_90", "paper_varied"), ("heldout_paper_two_obstacles", "paper_varied"),
    ("heldout_authors_obstacle_off_70", "authors_2019_varied"),
    ("heldout_authors_narrow_funnel", "authors_2019_varied")])
def test_held_out_layouts_are_fixed_and_outside_what_the_varied_scenarios_draw(held_out, trained):
    held, train = load_scenario(held_out), load_scenario(trained)
    assert held.variation.fixed and not train.variation.fixed
    nominal, v = train.obstacles[0], train.variation
    inside = [abs(o.x - nominal.x) <= v.obstacle_x and abs(o.y - nominal.y) <= v.obstacle_y
              for o in held.obstacles]
    if held.arena == train.arena:
        assert len(held.obstacles) != len(train.obstacles) or not any(inside)
    else:  # the narrower funnel: the same obstacle, a channel 40 px narrower
        channel = sorted({y for x, y in held.arena.dots if x >= 458.0})
        assert channel == [140.0, 340.0] and held.obstacles == train.obstacles
    BatchedBoxPushing(2, 3, scenario=held).reset()  # a clear start


@pytest.mark.parametrize("family, contains", [("paper_two_varied", False), ("paper_two_random", True)])
def test_the_two_obstacle_families_hold_the_held_out_places_as_their_files_state(family, contains):
    """paper_two_varied is the held-out layout's mirror family, its places outside the ranges
    (the held-out layout unseen as a placement); paper_two_random draws either arrangement, the
    held-out places inside its ranges (unseen as a layout only): the two recipes' declarations."""
    train, held = load_scenario(family), load_scenario("heldout_paper_two_obstacles")
    v = train.variation
    inside = [abs(h.x - o.x) <= v.obstacle_x and abs(h.y - o.y) <= v.obstacle_y
              for h, o in zip(held.obstacles, train.obstacles)]
    assert inside == [contains, contains]
    world = world_of(train)
    drawn = np.stack([draw_layout(train, world, 0, e)[1] for e in range(200)])
    line = train.goal.y  # the start-goal line
    below_then_above = (drawn[:, 0, 1] < line) & (drawn[:, 1, 1] > line)
    above_then_below = (drawn[:, 0, 1] > line) & (drawn[:, 1, 1] < line)
    if contains:  # both arrangements, each in a good share of the draws
        assert below_then_above.mean() > 0.15 and above_then_below.mean() > 0.15
    else:  # the mirror arrangement alone
        assert above_then_below.all() and not below_then_above.any()
