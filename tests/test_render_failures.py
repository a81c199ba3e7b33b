"""Recordings (file format, recorders) and the Fig. 8 failure rules on constructed episodes."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest

from agents.rollout import run_episodes
from agents.scripted import ScriptedTeam
from render.failures import FAILURE_CLASSES, FailureRules, classify_all, classify_failure, step_turns
from render.gallery import gallery_image
from render.recording import Recorder, Recording
from sim.batched import BatchedBoxPushing
from sim.scenario import load_scenario
from sim.scene import BOX
from training.cli import main
from training.studies.recordings import record_episodes

SCENARIO = load_scenario("paper")


def episode(poses, end: str, n_agents: int = 4) -> Recording:
    """A constructed episode through `poses`; `end` is success/obstacle/wall/both/timeout."""
    poses = np.asarray(poses, dtype=np.float64)
    steps = len(poses) - 1
    obstacle = np.zeros(steps, dtype=bool)
    wall = np.zeros(steps, dtype=bool)
    obstacle[-1] = end in ("obstacle", "both")
    wall[-1] = end in ("wall", "both")
    return Recording(SCENARIO, poses, np.full((steps, n_agents), 2), np.zeros(steps), obstacle, wall,
                     success=end == "success", truncated=end == "timeout")


def line(start, step, n: int) -> np.ndarray:
    """n + 1 poses from `start`, adding `step` (dx, dy, dtheta) each time."""
    return np.asarray(start, dtype=np.float64) + np.arange(n + 1)[:, None] * np.asarray(step)


def test_momentum_fast_straight_into_the_obstacle():
    assert classify_failure(episode(line((120, 240, 0), (15, 0, 0), 8), "obstacle")) == "momentum"


def test_turning_an_edge_hits_while_the_box_turns():
    poses = np.vstack([line((120, 300, 0), (10, 0, 0), 10), [[225, 300, 20]]])
    assert classify_failure(episode(poses, "obstacle")) == "turning"


def test_turn_threshold_and_speed_threshold_are_the_rules():
    slow = episode(line((120, 240, 0), (5, 0, 0), 20), "obstacle")
    assert classify_failure(slow) == "obstacle_slow"
    assert classify_failure(slow, FailureRules(fast_px=5.0)) == "momentum"
    small_turn = np.vstack([line((120, 300, 0), (10, 0, 0), 10), [[230, 300, 5]]])
    assert classify_failure(episode(small_turn, "obstacle")) == "momentum"
    assert classify_failure(episode(small_turn, "obstacle"), FailureRules(turn_deg=5.0)) == "turning"


def test_turn_across_zero_degrees_is_unwrapped():
    poses = np.array([[200, 300, 350.0], [205, 300, 0.0], [210, 300, 10.0]])
    np.testing.assert_allclose(step_turns(poses), [10.0, 10.0])
    assert classify_failure(episode(poses, "obstacle")) == "turning"


def test_timeout_is_500_steps_without_the_goal():
    jitter = np.tile([[150, 240, 0], [155, 240, 0]], (250, 1))
    poses = np.vstack([[[150, 240, 0]], jitter])
    rec = episode(poses, "timeout")
    assert rec.steps == 500 and classify_failure(rec) == "timeout"


def test_backwards_pushed_behind_the_start():
    poses = line((120, 240, 0), (-10, 0, 0), 4)  # 40 px behind the start, then the left wall
    assert classify_failure(episode(poses, "wall")) == "backwards"
    assert classify_failure(episode(poses, "timeout")) == "backwards"
    # 20 px back is within the default 30 px allowance.
    assert classify_failure(episode(line((120, 240, 0), (-10, 0, 0), 2), "wall")) == "wall"


def test_backwards_includes_circling_a_full_turn():
    poses = line((200, 350, 0), (0, 0, 10), 40)  # 400 deg of turning in place
    poses[:, 2] %= 360.0
    assert classify_failure(episode(poses, "timeout")) == "backwards"
    assert classify_failure(episode(poses[:30], "timeout")) == "timeout"  # 290 deg is not a circle


def test_wall_hit_and_obstacle_precedence():
    up = line((150, 300, 0), (0, 15, 0), 6)
    assert classify_failure(episode(up, "wall")) == "wall"
    assert classify_failure(episode(line((120, 240, 0), (15, 0, 0), 8), "both")) == "momentum"


def test_success_and_unfinished_are_not_failures():
    assert classify_failure(episode(line((120, 240, 0), (10, 0, 0), 30), "success")) is None
    assert classify_failure(episode(line((120, 240, 0), (10, 0, 0), 3), "running")) is None


def test_rules_reject_bad_thresholds():
    with pytest.raises(ValueError, match="failure_rules.fast_px"):
        FailureRules(fast_px=0.0)


def test_recording_round_trip(tmp_path):
    rec = record_episodes(BatchedBoxPushing(1, 3), lambda obs, poses: np.ones((1, 3), dtype=np.int64),
                          meta={"policy": "a2 always"})[0]
    path = rec.save(tmp_path / "sub" / "ep.npz")
    back = Recording.load(path)
    for name in ("poses", "regions", "rewards", "obstacle_contact", "wall_contact", "reward_terms"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rec, name))
    assert (back.success, back.truncated, back.meta, back.scenario) == (
        rec.success, rec.truncated, rec.meta | {"env": 0, "episode": 0}, rec.scenario)
    assert (back.regions == 2).all() and back.outcome == rec.outcome
    assert path.stat().st_size < 20_000
    assert not list(path.parent.glob("*.tmp"))


def test_recording_keeps_its_scenario(tmp_path):
    scenario = load_scenario("obstacle_off_60")
    env = BatchedBoxPushing(1, 2, scenario=scenario)
    rec = record_episodes(env, lambda obs, poses: np.ones((1, 2), dtype=np.int64))[0]
    assert rec.scenario is scenario
    back = Recording.load(rec.save(tmp_path / "ep.npz"))
    assert back.scenario == scenario and back.scenario.name == "obstacle_off_60"
    assert back.scenario.obstacles[0].y == 300.0


def test_a_version_1_recording_with_a_flat_layout_is_still_read(tmp_path):
    rec = episode(line((120, 240, 0), (10, 0, 0), 3), "obstacle")
    path = rec.save(tmp_path / "ep.npz")
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    header = json.loads(str(arrays["header"]))
    del header["scenario"]
    header["version"] = 1
    header["layout"] = {"arena_width": 600.0, "arena_height": 480.0, "walls": ["top", "bottom"],
                        "walls_sensed": False, "obstacle_y": 300.0, "goal_x": 520.0,
                        "max_steps": 300, "agent_size": 0.0}
    arrays["header"] = np.array(json.dumps(header))
    old = tmp_path / "old.npz"
    np.savez_compressed(old, **arrays)
    back = Recording.load(old)
    expected = SCENARIO.overlay({
        "arena": {"walls": [[0.0, 480.0, 600.0, 480.0], [0.0, 0.0, 600.0, 0.0]]},
        "sensor": {"walls_sensed": False}, "obstacle": [{"x": 300.0, "y": 300.0, "radius": 15.0}],
        "goal": {"x": 520.0, "success_x": 520.0}, "episode": {"max_steps": 300}}, name="paper")
    assert back.scenario == expected
    np.testing.assert_array_equal(back.poses, rec.poses)
    assert back.outcome == "obstacle"
    header["version"] = 7
    arrays["header"] = np.array(json.dumps(header))
    np.savez_compressed(old, **arrays)
    with pytest.raises(ValueError, match="recording format version 7, expected 1 or 2"):
        Recording.load(old)


def test_recording_checks_shapes_and_files(tmp_path):
    with pytest.raises(ValueError, match="recording.rewards"):
        Recording(SCENARIO, np.zeros((4, 3)), np.ones((3, 2)), np.zeros(2), np.zeros(3), np.zeros(3),
                  False, False)
    with pytest.raises(ValueError, match="regions 1..6"):
        Recording(SCENARIO, np.zeros((2, 3)), np.zeros((1, 2)), np.zeros(1), np.zeros(1), np.zeros(1),
                  False, False)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a boxpush recording"):
        Recording.load(bad)


def test_record_episodes_matches_run_episodes():
    n, noise = 4, 0.3
    env = BatchedBoxPushing(16, n)
    team = ScriptedTeam(env.scenario, n)
    policy = lambda obs, poses: team(poses)  # noqa: E731
    stats = run_episodes(env, policy, noise, np.random.default_rng(7))
    recs = record_episodes(BatchedBoxPushing(16, n), policy, noise, np.random.default_rng(7))
    for e, rec in enumerate(recs):
        assert rec.steps == stats.steps[e]
        assert rec.success == stats.success[e]
        assert rec.contact.any() == stats.contact[e]
        assert rec.episode_return == pytest.approx(stats.returns[e])
        np.testing.assert_array_equal(rec.poses, stats.trajectories[: rec.steps + 1, e])


def test_recorder_hands_back_episodes_as_they_end_under_autoreset():
    env = BatchedBoxPushing(2, 2)
    recorder = Recorder(env, envs=[1])
    env.reset()
    recorder.start()
    finished = []
    actions = np.array([[1, 2], [0, 0]])  # env 1: a1 twice, straight down to the bottom wall
    for _ in range(60):
        finished += recorder.add(actions, env.step(actions))
    assert len(finished) >= 2 and all(r.meta["env"] == 1 for r in finished)
    assert [r.meta["episode"] for r in finished] == list(range(len(finished)))
    for rec in finished:
        assert rec.outcome == "wall" and (rec.regions == 1).all()
        np.testing.assert_array_equal(rec.poses[0], SCENARIO.start_pose)


def test_gallery_draws_one_trace_per_class():
    recs = [
        episode(line((120, 240, 0), (15, 0, 0), 8), "obstacle"),
        episode(np.vstack([line((120, 300, 0), (10, 0, 0), 10), [[225, 300, 20]]]), "obstacle"),
        episode(np.vstack([[[150, 240, 0]], np.tile([[150, 240, 0], [155, 240, 0]], (250, 1))]),
                "timeout"),
        episode(line((120, 240, 0), (-10, 0, 0), 4), "wall"),
        episode(line((150, 300, 0), (0, 15, 0), 6), "wall"),
        episode(line((120, 240, 0), (10, 0, 0), 30), "success"),
    ]
    groups = classify_all(recs)
    assert [len(groups[name]) for name in FAILURE_CLASSES] == [1, 1, 1, 1, 1]
    image = gallery_image(recs, scale=0.5)
    assert image.dtype == np.uint8 and image.ndim == 3
    # Five trace cells in a 3-column grid: each holds the box colour.
    cell_w = (image.shape[1] - 8) // 3
    cell_h = (image.shape[0] - 8) // 2
    for i in range(len(FAILURE_CLASSES)):
        r, c = divmod(i, 3)
        cell = image[8 + r * cell_h: 8 + (r + 1) * cell_h, 8 + c * cell_w: 8 + (c + 1) * cell_w]
        assert (cell == BOX).all(axis=-1).sum() > 100, FAILURE_CLASSES[i]


def test_render_command_end_to_end(tmp_path, capsys):
    gif, trace, gallery, rec = (tmp_path / n for n in ("ep.gif", "trace.png", "failures.png", "ep.npz"))
    rc = main(["render", "--policy", "scripted", "--agents", "6", "--noise", "0.5", "--seed", "1",
               "--episodes", "40", "--out", str(gif), "--trace", str(trace), "--failures", str(gallery),
               "--save-recording", str(rec)])
    assert rc == 0
    recording = Recording.load(rec)
    assert recording.n_agents == 6 and recording.meta["noise"] == 0.5
    assert iio.imread(gif, index=None).shape[0] == recording.steps + 1
    assert iio.imread(trace).shape == (502, 600, 3)
    assert iio.imread(gallery).ndim == 3
    assert "failures of 40 episodes" in capsys.readouterr().out
    # Saved recordings render without a policy: one as a GIF, a folder as a gallery.
    again = tmp_path / "again.gif"
    assert main(["render", "--recording", str(rec), "--out", str(again)]) == 0
    np.testing.assert_array_equal(iio.imread(again, index=None), iio.imread(gif, index=None))
    assert main(["render", "--failures", str(gallery), "--recordings", str(tmp_path)]) == 0


def test_render_command_errors(tmp_path, capsys):
    assert main(["render", "--policy", "scripted"]) == 2
    assert "nothing to write" in capsys.readouterr().err
    assert main(["render", "--out", str(tmp_path / "x.gif")]) == 2
    assert "--policy scripted" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "missing"), "--out", str(tmp_path / "x.gif")]) == 2
    assert main(["render", "--policy", "scripted", "--out", str(tmp_path / "x.avi")]) == 2


def test_render_command_on_a_trained_run(tmp_path):
    out = tmp_path / "runs"
    assert main(["train", "--agents", "3", "--episodes", "2", "--out", str(out), "--no-progress"]) == 0
    run_dir = out / "n3_s0"
    gif = tmp_path / "run.gif"
    assert main(["render", str(run_dir), "--out", str(gif), "--noise", "0.1"]) == 0
    frames = iio.imread(gif, index=None)
    assert frames.shape[1:] == (502, 600, 3) and frames.shape[0] >= 2
    assert main(["render", str(run_dir), "--agents", "4", "--out", str(gif)]) == 2


def test_from_steps_equals_the_recorder():
    env = BatchedBoxPushing(3, 2, autoreset=False)
    recorder = Recorder(env)
    env.reset()
    recorder.start()
    actions, steps, by_recorder = [], [], []
    joint = np.array([[1, 2], [1, 1], [0, 3]])  # straight on, turning, pushing the ends
    while not env.done.any():
        out = env.step(joint)
        actions.append(joint)
        steps.append(out)
        by_recorder += recorder.add(joint, out)
    first = by_recorder[0]
    rec = Recording.from_steps(env.scenario, SCENARIO.start_pose, actions, steps, env=first.meta["env"])
    for name in ("poses", "regions", "rewards", "obstacle_contact", "wall_contact", "reward_terms"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(first, name))
    assert (rec.success, rec.truncated, rec.outcome) == (first.success, first.truncated, first.outcome)
    with pytest.raises(ValueError, match="at least one step"):
        Recording.from_steps(env.scenario, SCENARIO.start_pose, [], [])
