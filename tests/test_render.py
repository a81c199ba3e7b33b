"""The renderer: scene pixels, frames, GIFs, the trace still; it never touches the simulation."""

from __future__ import annotations

import importlib.util

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from agents.scripted import ScriptedTeam
from render.animation import recording_frames, write_animation, write_image
from render.recording import Recording
from render.trace import trace_image, trace_steps
from sim.batched import BatchedBoxPushing
from sim.env import BoxPushingEnv
from sim.kernel import box_vertices
from sim.scenario import load_scenario
from sim.scene import (
    AGENT,
    AGENT_SIZE,
    BACKGROUND,
    BOX,
    GOAL,
    OBSTACLE,
    STATUS_HEIGHT,
    WALL,
    ScreenTransform,
    agent_squares,
    render_scene,
)
from training.studies.recordings import record_episodes

SCENARIO = load_scenario("paper")


def pixel(frame: np.ndarray, x: float, y: float) -> tuple[int, ...]:
    """The colour at world point (x, y) of a scale-1 frame (y up)."""
    col, row = ScreenTransform(SCENARIO.arena.height).to_screen((x, y)).astype(int)
    return tuple(int(v) for v in frame[row, col])


def scripted_recording(n_agents: int = 4, noise: float = 0.0, seed: int = 0) -> Recording:
    env = BatchedBoxPushing(1, n_agents)
    team = ScriptedTeam(env.scenario, n_agents)
    return record_episodes(env, lambda obs, poses: team(poses), noise, np.random.default_rng(seed))[0]


@pytest.fixture(scope="module")
def episode() -> Recording:
    return scripted_recording()


def test_y_flip_is_one_transform():
    t = ScreenTransform(480.0, scale=2.0)
    np.testing.assert_allclose(t.to_screen([(0, 0), (600, 480), (10, 400)]),
                               [(0, 960), (1200, 0), (20, 160)])


def test_scene_colours_at_box_obstacle_and_goal():
    frame = render_scene(SCENARIO, np.array([120.0, 240.0, 0.0]), np.array([2, 3]))
    assert frame.shape == (480, 600, 3) and frame.dtype == np.uint8
    assert pixel(frame, 120, 240) == BOX
    assert pixel(frame, 100, 300) == BOX  # inside the 60 x 150 box, off-centre
    assert pixel(frame, 300, 240) == OBSTACLE
    assert pixel(frame, 300 + 12, 240) == OBSTACLE  # radius 15
    assert pixel(frame, 300 + 18, 240) == BACKGROUND
    assert pixel(frame, 500, 240) == GOAL  # the goal dot
    assert pixel(frame, 500 + 9, 240) == GOAL  # an arm of its "+"
    assert pixel(frame, 200, 100) == BACKGROUND
    # Walls: top, bottom and left edges, the right side open.
    assert tuple(frame[1, 300]) == WALL and tuple(frame[478, 300]) == WALL
    assert tuple(frame[240, 1]) == WALL
    assert tuple(frame[100, 598]) == BACKGROUND
    # The goal line is dotted: white and background alternate along x = 500.
    column = frame[20:200, 500]
    assert (column == GOAL).all(axis=1).any() and (column == BACKGROUND).all(axis=1).any()
    # Agents of regions a2 and a3 stand behind the back face, near its two corners.
    assert pixel(frame, 84, 310) == AGENT and pixel(frame, 84, 170) == AGENT
    assert pixel(frame, 84, 240) == BACKGROUND


def test_scene_draws_the_scenarios_obstacles_walls_and_success_line():
    scenario = SCENARIO.overlay({
        "arena": {"walls": [[0.0, 480.0, 600.0, 480.0], [0.0, 0.0, 600.0, 0.0]]},  # no left wall
        "obstacle": [{"x": 300.0, "y": 300.0, "radius": 15.0}, {"x": 400.0, "y": 120.0, "radius": 20.0}],
        "goal": {"success_x": 540.0}}, name="drawn")
    frame = render_scene(scenario, np.array([120.0, 240.0, 0.0]))
    assert pixel(frame, 300, 300) == OBSTACLE and pixel(frame, 400 + 17, 120) == OBSTACLE
    assert pixel(frame, 300, 240) == BACKGROUND  # the paper's obstacle is not there
    assert tuple(frame[1, 300]) == WALL and tuple(frame[478, 300]) == WALL
    assert tuple(frame[240, 1]) == BACKGROUND  # the left edge is open
    column = frame[20:200, 540]
    assert (column == GOAL).all(axis=1).any() and (column == BACKGROUND).all(axis=1).any()
    assert not (frame[20:200, 500] == GOAL).all(axis=1).any()  # no dotted line at x = 500


def test_y_up_box_high_in_the_world_is_high_on_screen():
    frame = render_scene(SCENARIO, np.array([120.0, 390.0, 0.0]))
    rows = np.flatnonzero((frame[:, 120] == BOX).all(axis=1))
    assert rows.min() >= 480 - 390 - 75 - 1 and rows.max() <= 480 - 390 + 75 + 1


def test_rotated_box_fills_its_corners():
    pose = np.array([250.0, 300.0, 30.0])
    frame = render_scene(SCENARIO, pose)
    corners = box_vertices(SCENARIO, pose)
    inner = pose[:2] + 0.8 * (corners - pose[:2])  # points well inside, near each corner
    for x, y in inner:
        assert pixel(frame, x, y) == BOX


def test_agents_sharing_a_region_stand_side_by_side():
    pose = np.array([200.0, 240.0, 0.0])
    for region in range(1, 7):
        squares = agent_squares(SCENARIO, pose, np.full(4, region))
        centres = squares.mean(axis=1)
        gaps = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
        assert (gaps[~np.eye(4, dtype=bool)] >= AGENT_SIZE - 1e-9).all()  # no overlap
    frame = render_scene(SCENARIO, pose, np.array([2, 2, 2]))
    assert (frame == AGENT).all(axis=-1).sum() == pytest.approx(3 * AGENT_SIZE**2, rel=0.3)


def test_status_strip_and_scale_set_the_frame_shape():
    pose = np.array([120.0, 240.0, 0.0])
    frame = render_scene(SCENARIO, pose, status="step 0")
    assert frame.shape == (480 + STATUS_HEIGHT, 600, 3)
    assert (frame[480:] != BACKGROUND).any(axis=-1).sum() > 20  # the text is drawn
    assert render_scene(SCENARIO, pose, scale=0.5).shape == (240, 300, 3)


def test_env_rgb_array_frames_read_the_state_only():
    env = BoxPushingEnv(n_agents=4, render_mode="rgb_array")
    env.reset(options={"box_pose": (150, 260, 10)})
    env.step({a: 1 for a in env.agents})
    state = env.state()
    frame = env.render()
    assert frame.shape == (480 + STATUS_HEIGHT, 600, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(env.state(), state)
    assert pixel(frame, *state[:2]) == BOX
    np.testing.assert_array_equal(env.render(), frame)  # rendering twice changes nothing
    env.close()


def test_env_frames_show_the_agents_of_the_last_step():
    env = BoxPushingEnv(n_agents=4, render_mode="rgb_array")
    env.reset()
    is_agent = lambda frame: (frame == AGENT).all(axis=-1).sum()  # noqa: E731
    assert is_agent(env.render()) == 0  # nobody has pushed yet
    env.step({"agent_0": 1, "agent_1": 1, "agent_2": 2, "agent_3": 2})  # back face corners
    frame = env.render()
    assert is_agent(frame) > 4 * 50  # four 10 px squares
    # All stand behind the back face, x = 140 - 30 once the box moved 20 px.
    _, xs = np.nonzero((frame[:480] == AGENT).all(axis=-1))
    assert xs.max() < 140 - 30
    env.reset()
    assert is_agent(env.render()) == 0


def test_env_render_mode_is_checked():
    with pytest.raises(ValueError, match="render_mode"):
        BoxPushingEnv(render_mode="video")
    assert "rgb_array" in BoxPushingEnv.metadata["render_modes"]


def test_frames_do_not_mutate_the_recording(episode):
    before = {name: np.copy(getattr(episode, name)) for name in ("poses", "regions", "rewards")}
    frames = recording_frames(episode)
    assert len(frames) == episode.steps + 1
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(episode, name), value)
    assert pixel(frames[-1], *episode.poses[-1, :2]) == BOX


def test_gif_has_steps_plus_one_frames_and_loops(episode, tmp_path):
    path = write_animation(tmp_path / "episode.gif", recording_frames(episode), fps=20)
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == episode.steps + 1
    with Image.open(path) as im:
        assert im.info["loop"] == 0
        assert im.info["duration"] == 50  # [ms] at 20 fps
        assert im.n_frames == episode.steps + 1


def test_gif_refuses_identical_consecutive_frames(tmp_path):
    frame = render_scene(SCENARIO, np.array([120.0, 240.0, 0.0]))
    with pytest.raises(ValueError, match="identical"):
        write_animation(tmp_path / "same.gif", [frame, frame.copy()])
    with pytest.raises(ValueError, match=".gif or .mp4"):
        write_animation(tmp_path / "x.avi", [frame])


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path, monkeypatch):
    # Run whether or not imageio-ffmpeg is installed (the interop extra brings it): hide it.
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *args: None if name == "imageio_ffmpeg" else find_spec(name, *args))
    frame = render_scene(SCENARIO, np.array([120.0, 240.0, 0.0]))
    with pytest.raises(ValueError, match="imageio-ffmpeg"):
        write_animation(tmp_path / "x.mp4", [frame])


def test_mp4_with_ffmpeg_holds_every_frame(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    frames = [render_scene(SCENARIO, np.array([120.0 + 10 * k, 240.0, 0.0])) for k in range(5)]
    path = write_animation(tmp_path / "x.mp4", frames, fps=20)
    decoded = iio.imread(path, plugin="FFMPEG")
    assert decoded.shape == (5, *frames[0].shape)
    # H.264 is lossy: each decoded frame is its own frame within a few grey levels, not its neighbour.
    errors = np.abs(decoded.astype(float) - np.stack(frames)).mean(axis=(1, 2, 3))
    assert (errors < 3.0).all()
    assert np.abs(decoded[0].astype(float) - frames[4]).mean() > 2 * errors.max()


def test_trace_png_shows_the_box_colour_along_the_path(episode, tmp_path):
    every = 5
    image = iio.imread(write_image(tmp_path / "trace.png", trace_image(episode, every)))
    assert image.shape == (480 + STATUS_HEIGHT, 600, 3)
    bg = np.array(BACKGROUND)
    drawn = trace_steps(episode.steps, every)
    assert drawn[0] == 0 and drawn[-1] == episode.steps
    for t in drawn:
        # The outline of step t passes through its edge midpoints; look for a
        # box-coloured pixel (a shade of brown: r > g > b, brighter than the
        # background) within 2 px of the midpoint of each long face.
        corners = box_vertices(SCENARIO, episode.poses[t])
        for a, b in ((0, 3), (1, 2)):
            x, y = (corners[a] + corners[b]) / 2
            col, row = int(round(x)), int(round(480 - y))
            patch = image[row - 2:row + 3, col - 2:col + 3].reshape(-1, 3).astype(int)
            brown = ((patch[:, 0] > patch[:, 1]) & (patch[:, 1] > patch[:, 2])
                     & (patch[:, 0] > bg[0] + 25))
            assert brown.any(), f"no box colour at step {t}, face midpoint ({x:.0f}, {y:.0f})"
    # The end pose is a filled box.
    end = episode.poses[-1]
    inside = np.array([pixel(image, end[0] + dx, end[1] + dy)
                       for dx in (-20, -10, 10, 20) for dy in (-60, -30, 30, 60)])
    assert (inside == BOX).all(axis=1).mean() >= 0.8
