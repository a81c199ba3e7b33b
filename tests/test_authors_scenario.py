"""The authors' scenario (sim/scenarios/authors_2019.toml) steps as ../shared/AUTHORS_CODE.md says:
cases worked out by hand from those facts, and an independent reading of their wall rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import BatchedBoxPushing, BoxPushingEnv, load_scenario
from sim.kernel import N_SECTORS, check_start

AUTHORS = "authors_2019"
# Two agents on the back face (a2, a3): 10 px straight ahead, no turn.
STRAIGHT = {"agent_0": 1, "agent_1": 2}
# Top and bottom end pushes (a1, a4) cancel: the box stays where it is put.
STAY = {"agent_0": 0, "agent_1": 3}


def authors_dots() -> list[tuple[float, float]]:
    """The wall dots by the seven rules of AUTHORS_CODE.md, in their screen frame, then (x, 480 - y)."""
    rules = [
        lambda x, y: 20 <= x <= 300 and y == 24,
        lambda x, y: 20 <= x <= 300 and y == 456,
        lambda x, y: x == 20 and 24 <= y <= 456,
        lambda x, y: 300 <= x <= 450 and y == int(16 / 25 * x - 168),
        lambda x, y: 300 <= x <= 450 and y == int(-16 / 25 * x + 648),
        lambda x, y: 450 <= x <= 600 and y == 120,
        lambda x, y: 450 <= x <= 600 and y == 360,
    ]
    found: list[list[tuple[int, int]]] = [[] for _ in rules]
    for x in range(601):
        for y in range(481):
            for rule, points in zip(rules, found):
                if rule(x, y):
                    points.append((x, y))
                    break
    joined = [p for points in found for p in points]
    return [(float(x), float(480 - y)) for x, y in joined[::10]]


def sectors_by_atan2(pose, points, sensor_range=150.0) -> np.ndarray:
    """s1..s8 of the points sensor by bearings in degrees (an oracle beside the kernel's octant)."""
    x, y, theta = pose
    bits = np.zeros(N_SECTORS)
    for px, py in points:
        if math.hypot(px - x, py - y) < sensor_range:
            bearing = (math.degrees(math.atan2(py - y, px - x)) - theta) % 360.0
            bits[int(bearing // 45.0)] = 1.0
    return bits


def step(env: BoxPushingEnv, actions: dict) -> dict:
    _, rewards, _, _, infos = env.step(actions)
    return {"reward": rewards["agent_0"], **infos["agent_0"]}


def test_the_wall_dots_are_the_seven_rules_every_tenth_point() -> None:
    scenario = load_scenario(AUTHORS)
    assert scenario.arena.dots == tuple(authors_dots())
    assert len(scenario.arena.dots) == 160
    assert scenario.arena.walls == ()
    # The channel: dots on y = 120 and y = 360 from x = 450 on, nothing between them there.
    channel = [(x, y) for x, y in scenario.arena.dots if x > 450]
    assert {y for _, y in channel} == {120.0, 360.0}


def test_the_24_check_points() -> None:
    points = set(load_scenario(AUTHORS).contact.points)
    side = (75, 56, 37, 18, 0, -18, -37, -56, -75)  # int() of 75 - k * 150 / 8
    expected = {(sx, float(y)) for sx in (-30.0, 30.0) for y in side}
    expected |= {(float(x), sy) for x in (-15, 0, 15) for sy in (-75.0, 75.0)}
    assert points == expected and len(load_scenario(AUTHORS).contact.points) == 24


def test_the_start_observation() -> None:
    scenario = load_scenario(AUTHORS)
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    obs, _ = env.reset()
    # The obstacle centre lies exactly 150 px ahead: not strictly within range, not sensed.
    # The left column of dots (x = 20, 100 px behind) is: bearings from 132 to 228 deg.
    expected = sectors_by_atan2(scenario.start_pose, scenario.arena.dots)
    np.testing.assert_array_equal(expected, [0, 0, 1, 1, 1, 1, 0, 0])
    np.testing.assert_array_equal(obs["agent_0"][:N_SECTORS], expected)
    assert obs["agent_0"][N_SECTORS] == -1.0  # the goal dead ahead: (0 - 180) / 180


def test_a_straight_push_meets_the_obstacle_on_the_11th_step() -> None:
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    env.reset()
    # Each step 10 px nearer the goal: 0.2 * 2.5 * 10 + 0.1 * (cos 0 - 0.98).
    for k in range(1, 11):
        info = step(env, STRAIGHT)
        assert info["box_pose"] == (120.0 + 10 * k, 240.0, 0.0)
        assert not info["contact"] and info["reward"] == pytest.approx(5.002, abs=1e-12)
    # The front face's middle check point reaches x = 260, 10 px from the obstacle centre.
    info = step(env, STRAIGHT)
    assert info["contact"] and not info["success"]
    assert info["reward"] == pytest.approx(5.002 + 0.1 * -900.0, abs=1e-12)
    assert not env.agents  # contact ends the episode


@pytest.mark.parametrize("heading", [0.0, 30.0, 135.0])
def test_the_rotation_reward_is_the_steps_own_turn(heading) -> None:
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    env.reset(options={"box_pose": (250.0, 300.0, heading)})
    info = step(env, {"agent_0": 1, "agent_1": 1})  # two a2 pushes: 10 px and -10 deg
    assert info["box_pose"][2] == pytest.approx((heading - 10.0) % 360.0)
    assert info["reward_rot"] == pytest.approx(math.cos(math.radians(10.0)) - 0.98, abs=1e-12)


@pytest.mark.parametrize("pose", [(200.0, 380.0, 0.0), (150.0, 120.0, 20.0), (400.0, 300.0, 250.0),
                                  (330.0, 240.0, 95.0)])
def test_the_points_sensor_is_the_bearing_of_each_centre(pose) -> None:
    scenario = load_scenario(AUTHORS)
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    obs, _ = env.reset(options={"box_pose": pose})
    centres = list(scenario.arena.dots) + [(o.x, o.y) for o in scenario.obstacles]
    np.testing.assert_array_equal(obs["agent_0"][:N_SECTORS], sectors_by_atan2(pose, centres))


@pytest.mark.parametrize("pose", [(520.0, 240.0, 0.0), (520.0, 240.0, 90.0), (560.0, 250.0, 30.0)])
def test_a_box_parked_in_the_channel_touches_nothing(pose) -> None:
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    env.reset(options={"box_pose": pose})
    info = step(env, STAY)
    assert info["box_pose"] == pytest.approx(pose)
    assert not info["contact"]


def test_a_box_edge_between_two_dots_is_no_contact() -> None:
    # The top edge 4.5 px beyond the row of dots at y = 456 (x = 20, 30, ..., 300), the check
    # points 2.5 px beside the dots: sqrt(2.5^2 + 4.5^2) = 5.15 px > 5 from every dot.
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    env.reset(options={"box_pose": (102.5, 385.5, 0.0)})
    assert not step(env, STAY)["contact"]
    # 1 px lower, the top check points come within 5 px of the dots (sqrt(2.5^2 + 3.5^2) = 4.3).
    env.reset(options={"box_pose": (102.5, 384.5, 0.0)})
    info = step(env, STAY)
    assert info["contact"] and info["reward_col"] == -900.0


def test_success_past_465_with_and_without_a_same_step_contact() -> None:
    env = BoxPushingEnv(n_agents=2, scenario=AUTHORS)
    # Front corners at x = 435 + 30 = 465: not past the line (strictly greater is needed).
    env.reset(options={"box_pose": (425.0, 240.0, 0.0)})
    info = step(env, STRAIGHT)
    assert info["box_pose"][0] == 435.0 and not info["success"] and not info["contact"]
    info = step(env, STRAIGHT)  # x = 445: the corners at 475, past 465
    assert info["success"] and not info["contact"]
    assert info["reward_goal"] == 900.0
    assert info["reward"] == pytest.approx(0.6 * 900 + 0.2 * 2.5 * 10.0 + 0.1 * 0.02, abs=1e-9)
    # The same success while a side check point touches the channel's dots at y = 360: the
    # goal is tested before the contact, the step is a success and pays both rewards.
    env.reset(options={"box_pose": (435.0, 282.0, 0.0)})
    info = step(env, STRAIGHT)  # centre (445, 282): the top points at y = 357, 3 px from the dots
    assert info["contact"] and info["success"]
    assert info["reward_goal"] == 900.0 and info["reward_col"] == -900.0


def test_the_paper_scenario_keeps_contact_voiding_success() -> None:
    # The paper's reading: a contact in the step voids its success (SPEC.md).
    scenario = load_scenario("paper")
    assert scenario.goal.contact_voids_success and not scenario.goal.strictly_past


def test_the_batched_env_agrees_with_the_single_env_in_the_funnel() -> None:
    rng = np.random.default_rng(3)
    actions = rng.integers(0, 6, size=(300, 4, 3))
    batched = BatchedBoxPushing(4, 3, scenario=AUTHORS)
    batched.reset()
    singles = [BoxPushingEnv(n_agents=3, scenario=AUTHORS) for _ in range(4)]
    for env in singles:
        env.reset()
    for row in actions:
        out = batched.step(row)
        for b, env in enumerate(singles):
            if not env.agents:
                env.reset()
            _, rewards, _, _, infos = env.step({f"agent_{i}": int(a) for i, a in enumerate(row[b])})
            assert rewards["agent_0"] == out.reward[b]
            assert infos["agent_0"]["box_pose"] == tuple(out.poses[b])


def test_check_points_scenarios_refuse_agent_bodies_and_empty_points() -> None:
    scenario = load_scenario(AUTHORS)
    with pytest.raises(ValueError, match="agents.size"):
        scenario.overlay({"agents": {"size": 10.0}})
    with pytest.raises(ValueError, match="contact.points"):
        scenario.overlay({"contact": {"points": []}})
    with pytest.raises(ValueError, match=r"arena.dots\[0\]"):
        scenario.overlay({"arena": {"dots": [[1.0, 2.0, 3.0]]}})


def test_a_start_on_a_dot_is_refused() -> None:
    with pytest.raises(ValueError, match="start pose"):
        check_start(load_scenario(AUTHORS).overlay({"start": {"x": 50.0, "y": 100.0}}))


def test_pymunk_builds_the_dots_as_walls() -> None:
    # The rigid box pushed straight ahead stops against the obstacle on the 11th step; pushed
    # sideways it meets the room's dotted top wall.
    env = BoxPushingEnv(n_agents=2, physics="pymunk", scenario=AUTHORS)
    env.reset()
    for k in range(1, 12):
        info = step(env, STRAIGHT)
        assert info["contact"] == (k == 11)
    assert info["box_pose"][0] + 30.0 == pytest.approx(270.0 - 15.0, abs=0.5)
    env.reset(options={"box_pose": (150.0, 300.0, 0.0)})
    for _ in range(30):
        info = step(env, {"agent_0": 3, "agent_1": 3})  # a4 pushes along +y, to the top wall
        if info["contact"]:
            break
    assert info["contact"] and info["box_pose"][1] + 75.0 == pytest.approx(456.0 - 5.0, abs=0.5)


def test_the_scene_draws_the_dots() -> None:
    from sim.scene import WALL, ScreenTransform, render_scene

    scenario = load_scenario(AUTHORS)
    frame = render_scene(scenario, np.array(scenario.start_pose))
    to_screen = ScreenTransform(scenario.arena.height).to_screen
    for dot in scenario.arena.dots[::17]:
        col, row = np.round(to_screen(dot)).astype(int)
        assert tuple(frame[row, col]) == WALL


def test_check_points_touch_a_wall_segment_within_the_dot_radius() -> None:
    # The paper's open rectangle under the authors' contact model (the factor study's
    # paper_checkpoints): the top wall y = 480 is touched by a check point closer than 5 px.
    env = BoxPushingEnv(n_agents=2, scenario="paper_checkpoints")
    env.reset(options={"box_pose": (200.0, 480.0 - 75.0 - 5.5, 0.0)})  # top points 5.5 px below
    assert not step(env, STAY)["contact"]
    env.reset(options={"box_pose": (200.0, 480.0 - 75.0 - 4.5, 0.0)})  # 4.5 px below
    info = step(env, STAY)
    assert info["contact"] and info["reward_col"] == -900.0
