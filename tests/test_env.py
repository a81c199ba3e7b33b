"""BoxPushingEnv: the PettingZoo contract, episode ends, determinism, bad input."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import sim
from sim import BoxPushingEnv


@pytest.mark.parametrize("n_agents", [1, 3, 6])
def test_parallel_api(backend, n_agents):
    parallel_api_test(BoxPushingEnv(n_agents=n_agents, physics=backend[0]), num_cycles=600)


def test_spaces_and_first_observation():
    env = BoxPushingEnv(n_agents=4)
    obs, infos = env.reset(seed=3)
    assert env.agents == ["agent_0", "agent_1", "agent_2", "agent_3"]
    assert env.observation_space("agent_0").shape == (9,)
    assert env.action_space("agent_2").n == 6
    # At the start pose only the left wall (120 px behind) is sensed; theta = 0.
    np.testing.assert_array_equal(obs["agent_1"], [0, 0, 0, 1, 1, 0, 0, 0, -1])
    assert obs["agent_1"].dtype == np.float32
    assert infos["agent_0"]["box_pose"] == (120.0, 240.0, 0.0)
    assert infos["agent_0"]["region"] == -1  # no push yet; a number, so tensor clients take it


def test_info_carries_pose_region_and_terms():
    env = BoxPushingEnv(n_agents=2)
    env.reset()
    _, _, _, _, infos = env.step({"agent_0": 0, "agent_1": 5})
    assert infos["agent_0"]["region"] == 1 and infos["agent_1"]["region"] == 6
    assert {"reward_dis", "reward_rot", "reward_col", "reward_goal"} <= set(infos["agent_1"])
    # a1 + a6: 5 px along -y and 5 px along -x with a 10 deg counter-clockwise turn.
    np.testing.assert_allclose(infos["agent_0"]["box_pose"], (115.0, 235.0, 10.0))


def test_truncation_at_exactly_500_steps():
    env = BoxPushingEnv(n_agents=4)
    env.reset()
    hold = {"agent_0": 0, "agent_1": 3, "agent_2": 0, "agent_3": 3}  # a1 + a4 cancel
    for step in range(1, 501):
        _, _, term, trunc, _ = env.step(hold)
        assert not any(term.values())
        assert all(trunc.values()) == (step == 500)
    assert env.agents == []


def test_200_step_seeded_rollouts_are_identical(backend):
    def rollout():
        env = BoxPushingEnv(n_agents=3, physics=backend[0])
        rng = np.random.default_rng(7)
        obs, _ = env.reset(seed=7)
        trace = [obs["agent_0"]]
        for _ in range(200):
            if not env.agents:
                obs, _ = env.reset(seed=7)
            actions = {a: int(rng.integers(6)) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(actions)
            trace += [obs["agent_0"], [rew["agent_0"]], infos["agent_0"]["box_pose"]]
        return np.concatenate([np.ravel(t) for t in trace])

    first, second = rollout(), rollout()
    assert first.tobytes() == second.tobytes()


@pytest.mark.parametrize(
    ("actions", "error", "match"),
    [
        ({"agent_0": 6, "agent_1": 0}, ValueError, r"agent_0.*0\.\.5.*got 6"),
        ({"agent_0": -1, "agent_1": 0}, ValueError, r"agent_0.*got -1"),
        ({"agent_0": 1.0, "agent_1": 0}, ValueError, r"agent_0.*integer"),
        ({"agent_0": True, "agent_1": 0}, ValueError, r"agent_0.*integer"),
        ({"agent_0": "a1", "agent_1": 0}, ValueError, r"agent_0.*integer"),
        ({"agent_0": 1}, ValueError, r"missing.*agent_1"),
        ({"agent_0": 1, "agent_1": 2, "agent_9": 0}, ValueError, r"unknown.*agent_9"),
        ([1, 2], ValueError, r"dict"),
    ],
)
def test_bad_actions(actions, error, match):
    env = BoxPushingEnv(n_agents=2)
    env.reset()
    with pytest.raises(error, match=match):
        env.step(actions)


def test_step_before_reset_and_after_the_end():
    env = BoxPushingEnv(n_agents=4)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step({f"agent_{i}": 0 for i in range(4)})
    env.reset(options={"box_pose": (250.0, 240.0, 0.0)})
    env.step({"agent_0": 1, "agent_1": 2, "agent_2": 1, "agent_3": 2})  # runs into the obstacle
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({f"agent_{i}": 0 for i in range(4)})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"n_agents": 0}, "n_agents"), ({"n_agents": 2.0}, "n_agents"),
     ({"physics": "box2d"}, "physics"), ({"render_mode": "ascii"}, "render_mode"),
     ({"scenario": {"contact": {"on_contact": "bounce"}}}, "contact.on_contact"),
     ({"scenario": {"sensor": {"angle_encoding": "deg"}}}, "sensor.angle_encoding"),
     ({"scenario": {"box": {"width": -1}}}, "box.width"),
     ({"scenario": {"obstacle": [{"x": 300.0, "y": 240.0, "radius": 0}]}}, "obstacle.radius"),
     ({"scenario": "paperr"}, "paperr")],
)
def test_bad_construction(kwargs, match):
    with pytest.raises(ValueError, match=match):
        BoxPushingEnv(**kwargs)


@pytest.mark.parametrize("old", ["on_contact", "angle_encoding", "momentum", "observe_velocity", "box_width"])
def test_the_old_layout_keywords_are_scenario_fields_now(old):
    with pytest.raises(TypeError, match=old):
        BoxPushingEnv(**{old: "x"})


def test_the_observation_space_follows_the_scenario():
    for name, size in (("paper", 9), ("angle_sincos", 10), ("observe_velocity", 12)):
        env = BoxPushingEnv(n_agents=2, scenario=name)
        obs, _ = env.reset()
        assert env.observation_space("agent_1").shape == (size,) and obs["agent_0"].shape == (size,)
        assert env.observation_space("agent_0").contains(obs["agent_0"])
        assert env.scenario.name == name


def test_parallel_env_max_cycles_overrides_the_step_cap():
    env = sim.parallel_env(max_cycles=3, n_agents=2, scenario="contact_continue")
    assert env.scenario.episode.max_steps == 3 and env.scenario.contact.on_contact == "continue"
    env.reset()
    for _ in range(3):
        _, _, term, trunc, _ = env.step({"agent_0": 0, "agent_1": 3})
    assert all(trunc.values()) and not any(term.values())
    with pytest.raises(ValueError, match="max_cycles"):
        sim.parallel_env(max_cycles=0)


@pytest.mark.parametrize("pose", [(1.0, 2.0), (1.0, 2.0, np.nan), "start"])
def test_bad_reset_pose(pose):
    with pytest.raises(ValueError, match="box_pose"):
        BoxPushingEnv().reset(options={"box_pose": pose})


def test_unknown_reset_option_is_named_in_a_warning():
    with pytest.warns(UserWarning, match="'pose'"):
        BoxPushingEnv().reset(options={"pose": (1, 2, 3)})


def test_continue_mode_keeps_going_through_contact():
    env = BoxPushingEnv(n_agents=4, scenario="contact_continue")
    env.reset(options={"box_pose": (250.0, 240.0, 0.0)})
    push = {"agent_0": 1, "agent_1": 2, "agent_2": 1, "agent_3": 2}
    _, rew, term, _, infos = env.step(push)
    assert infos["agent_0"]["contact"] and not any(term.values())
    assert rew["agent_0"] == pytest.approx(30.002 - 90.0)
    _, _, _, _, infos = env.step(push)  # still overlapping: penalised again
    assert infos["agent_0"]["contact"]
    assert infos["agent_0"]["box_pose"][0] == pytest.approx(290.0)  # passes through [paper]
