"""The RL libraries people already use, run for real on boxpush with no wrapper of its own.

The PettingZoo and Gymnasium contract parts need only the core dependencies;
the client runs (SB3, SuperSuit, TorchRL, RecordVideo) need the `interop`
extra and are skipped without it (CI installs it). The client runs execute
the files under examples/ that the README and docs/interop.md show, so their
snippets are the tested ones.
"""

import copy
import gc
import pickle
import runpy
import types
import warnings
import weakref
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_seed_test, render_test, seed_test, state_test

import sim
from sim import BoxPushingEnv

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
START_OBS = [0, 0, 0, 1, 1, 0, 0, 0, -1]  # start pose: only the left wall is sensed, theta = 0
REWARD_KEYS = ("reward_dis", "reward_rot", "reward_col", "reward_goal")
WEIGHTS = (0.6, 0.1, 0.1, 0.2)  # eq. (10)


def run_example(name: str, cwd: Path, monkeypatch) -> dict:
    monkeypatch.chdir(cwd)  # RecordVideo writes videos/ beside the script's working directory
    return runpy.run_path(str(EXAMPLES / name), run_name="__main__")


# --- PettingZoo: state, module convention, AEC -------------------------------------------------


def test_state_space_holds_the_pose_and_pettingzoo_state_test_passes():
    env = BoxPushingEnv(n_agents=4)
    env.reset()
    env.step({"agent_0": 1, "agent_1": 2, "agent_2": 1, "agent_3": 2})  # a2 + a3 twice: 20 px along +x
    np.testing.assert_array_equal(env.state(), [140.0, 240.0, 0.0])
    assert env.state_space.contains(env.state())
    assert not env.state_space.contains(np.array([140.0, 240.0, 360.5]))  # theta lives in [0, 360)
    state_test(sim.env(n_agents=4), sim.parallel_env(n_agents=4))


def seeded_module(seed: int) -> types.SimpleNamespace:
    """sim's parallel_env/env with seeded action spaces, so the random actions of
    max_cycles_test are the same on every run (unseeded, random teams of 4 touch a wall
    within its 4 cycles and end early in 0.08 % of episodes: 317 of 400,000)."""

    def seed_spaces(par_env):
        for i, agent in enumerate(par_env.possible_agents):
            par_env.action_space(agent).seed(seed + i)
        return par_env

    def aec(**kwargs):
        aec_env = sim.env(**kwargs)
        seed_spaces(aec_env.unwrapped)
        return aec_env

    return types.SimpleNamespace(parallel_env=lambda **kwargs: seed_spaces(sim.parallel_env(**kwargs)),
                                 env=aec)


def test_module_convention_max_cycles():
    max_cycles_test(seeded_module(0))
    par_env = sim.parallel_env(n_agents=2, max_cycles=3)
    par_env.reset()
    hold = {"agent_0": 0, "agent_1": 3}  # a1 + a4 cancel: nothing but the step count ends it
    truncations = [all(par_env.step(hold)[3].values()) for _ in range(3)]
    assert truncations == [False, False, True]


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"max_cycles": 0}, r"max_cycles: expected an integer >= 1, got 0"),
    ({"max_cycles": 2.5}, r"max_cycles: expected an integer >= 1, got 2\.5"),
])
def test_bad_max_cycles(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.parallel_env(**kwargs)


def test_max_cycles_is_the_scenarios_step_cap_and_keeps_the_rest():
    # The step cap lives in the scenario (episode.max_steps): max_cycles overrides it, nothing else.
    par_env = sim.parallel_env(n_agents=2, max_cycles=7, scenario="obstacle_off_60")
    assert par_env.scenario == sim.load_scenario("obstacle_off_60").overlay({"episode": {"max_steps": 7}})
    assert par_env.scenario.name == "obstacle_off_60"
    assert sim.parallel_env(n_agents=2).scenario.episode.max_steps == 500  # the paper's, untouched
    with pytest.raises(TypeError):
        sim.parallel_env(max_steps=10)  # the old flat keyword is gone: the scenario holds it


def test_aec_env_passes_pettingzoo_api_seed_and_render_tests():
    api_test(sim.env(n_agents=3), num_cycles=100)
    seed_test(sim.env, num_cycles=50)
    parallel_seed_test(sim.parallel_env, num_cycles=50)
    render_test(sim.env)  # "human" too: SDL_VIDEODRIVER=dummy (conftest) gives it a window


# --- PettingZoo env: copies, close, lifetime, flat info ------------------------------------------


@pytest.mark.parametrize("physics", ["kinematic", "pymunk"])
def test_pickle_and_deepcopy_after_render_continue_identically(physics):
    env = BoxPushingEnv(n_agents=4, physics=physics, render_mode="rgb_array")
    env.reset()
    env.step({agent: 1 for agent in env.agents})
    frame = env.render()  # builds the renderer (pygame fonts, not picklable)
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    rng = np.random.default_rng(3)
    for _ in range(10):
        actions = {agent: int(rng.integers(6)) for agent in env.agents}
        expected = env.step(actions)
        for other in copies:
            got = other.step(actions)
            assert got[0]["agent_0"].tobytes() == expected[0]["agent_0"].tobytes()
            assert got[4]["agent_0"]["box_pose"] == expected[4]["agent_0"]["box_pose"]
        if not env.agents:
            break
    np.testing.assert_array_equal(copies[0].render(), env.render())  # renderer rebuilt on demand
    assert not np.array_equal(env.render(), frame)  # the box moved: the frame is of the new pose


def test_step_after_close_raises_until_reset():
    env = BoxPushingEnv(n_agents=2)
    env.reset()
    env.close()
    with pytest.raises(RuntimeError, match=r"step\(\) after close\(\): call reset\(\) first"):
        env.step({"agent_0": 0, "agent_1": 0})
    # A closed env may be reset and used again, as Gymnasium's envs can.
    env.reset()
    env.step({"agent_0": 1, "agent_1": 2})  # a2 + a3: 10 px along +x
    np.testing.assert_array_equal(env.state(), [130.0, 240.0, 0.0])


def test_gymnasium_async_vector_env_takes_a_rendered_view():
    view = gym.make(sim.ENV_ID, n_agents=4, render_mode="rgb_array")
    view.reset(seed=0)
    view.render()
    # The async vector env pickles the env functions (and so the rendered env) to its workers,
    # after closing the env it probed its spaces on.
    vec_env = gym.vector.AsyncVectorEnv([lambda: view, lambda: view])
    try:
        obs, _ = vec_env.reset(seed=0)
        np.testing.assert_array_equal(obs, np.tile(START_OBS, (2, 1)))
        _, rewards, _, _, _ = vec_env.step(np.array([[1, 2, 1, 2], [0, 3, 0, 3]]))
    finally:
        vec_env.close()
    # a2 + a3 twice: 20 px along +x, R_dis = 50 and R_rot = cos 0 - 0.98; a1 + a4 cancel: R_rot only.
    np.testing.assert_allclose(rewards, [0.6 * 50 + 0.1 * 0.02, 0.1 * 0.02])


def test_no_cache_keeps_an_env_alive():
    env = BoxPushingEnv(n_agents=2)
    assert env.action_space("agent_0") is env.action_space("agent_0")  # one object per agent
    env.observation_space("agent_1")
    alive = weakref.ref(env)
    del env
    gc.collect()
    assert alive() is None


def test_info_values_are_flat_numbers():
    env = BoxPushingEnv(n_agents=2)
    _, infos = env.reset()
    assert infos["agent_0"]["region"] == -1
    _, _, _, _, step_infos = env.step({"agent_0": 1, "agent_1": 2})
    for info in (infos["agent_1"], step_infos["agent_1"]):
        assert set(info) == {"box_pose", "contact", "success", "region", *REWARD_KEYS}
        for key, value in info.items():
            assert np.asarray(value).dtype.kind in "biuf", key  # numbers or a flat array of them
    assert step_infos["agent_1"]["region"] == 3


# --- Gymnasium view ------------------------------------------------------------------------------


def test_view_render_modes_and_unknown_keywords():
    assert gym.make(sim.ENV_ID, render_mode=None).render_mode is None
    env = gym.make(sim.ENV_ID, n_agents=3, render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["rgb_array", "human"] and env.metadata["render_fps"] == 20
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (502, 600, 3) and frame.dtype == np.uint8
    expected = BoxPushingEnv(n_agents=3, render_mode="rgb_array")
    expected.reset()
    np.testing.assert_array_equal(frame, expected.render())
    with pytest.raises(TypeError, match=r"unknown keyword argument\(s\) \['n_agent'\]"):
        gym.make(sim.ENV_ID, n_agent=3)


def test_is_success_only_on_the_last_step():
    env = gym.make(sim.ENV_ID, n_agents=4).unwrapped
    # Front face at 430 px, clear of the obstacle: a2 + a3 twice moves 20 px a step, the face
    # reaches 510 >= 500 on the 4th step.
    env.reset(options={"box_pose": (400.0, 100.0, 0.0)})
    infos = [env.step(np.array([1, 2, 1, 2]))[4] for _ in range(4)]
    assert ["is_success" in info for info in infos] == [False, False, False, True]
    assert infos[-1]["is_success"] is True and infos[-1]["success"] is True
    env.reset(options={"box_pose": (250.0, 240.0, 0.0)})  # front face 280 -> 300 hits the obstacle
    _, _, terminated, _, info = env.step(np.array([1, 2, 1, 2]))
    assert terminated and info["is_success"] is False and info["contact"] is True


def test_python_api_example(tmp_path, monkeypatch):
    example = run_example("python_api.py", tmp_path, monkeypatch)
    # Four agents on a2: 4 x 5 px along +x and 4 x 10 deg clockwise (SPEC's table).
    assert example["infos"]["agent_0"]["box_pose"] == (140.0, 240.0, 320.0)
    assert example["infos"]["agent_0"]["reward_dis"] == pytest.approx(20 * 2.5)  # eq. (6)
    assert example["env"].scenario.episode.max_steps == 500
    assert isinstance(example["aec_env"].unwrapped, BoxPushingEnv)
    assert example["out"].obs.shape == (1000, 9)


# --- the clients, run for real (interop extra) ---------------------------------------------------


def test_sb3_make_vec_env_and_ppo(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3's checker warns on what would degrade its algorithms
        check_env(sim.BoxPushTeamEnv(n_agents=4, render_mode="rgb_array"))
    example = run_example("sb3_ppo.py", tmp_path, monkeypatch)
    # make_vec_env's first try passes render_mode="rgb_array"; it fell back on nothing.
    assert example["vec_env"].get_attr("render_mode") == ["rgb_array"] * 4
    assert example["actions"].shape == (4, 4)
    assert set(np.unique(example["actions"])) <= set(range(6))
    assert example["model"].num_timesteps == 2048
    # A random-ish policy ends episodes well within 2048 steps; each fed info["is_success"].
    assert len(example["successes"]) > 0


def test_supersuit_vector_path_into_sb3(tmp_path, monkeypatch):
    pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    example = run_example("supersuit_sb3.py", tmp_path, monkeypatch)
    assert example["vec_env"].num_envs == 8
    per_copy = example["actions"].reshape(2, 4)
    # Parameter sharing: the agents of a copy see the same state, so the greedy policy gives each
    # the same region.
    assert (per_copy == per_copy[:, :1]).all()


def test_supersuit_copies_an_env_that_has_rendered():
    ss = pytest.importorskip("supersuit")
    pytest.importorskip("stable_baselines3")
    par_env = sim.parallel_env(n_agents=4, render_mode="rgb_array")
    par_env.reset()
    par_env.render()
    # concat_vec_envs_v1 cloudpickles the env once per copy.
    vec_env = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(par_env), 2, num_cpus=1,
                                    base_class="stable_baselines3")
    obs = vec_env.reset()
    np.testing.assert_array_equal(obs, np.tile(START_OBS, (8, 1)))
    vec_env.close()


def test_torchrl_wrapper_specs_and_rollout(tmp_path, monkeypatch):
    pytest.importorskip("torchrl")
    rollout = run_example("torchrl_rollout.py", tmp_path, monkeypatch)["rollout"]
    info = rollout["next", "agent", "info"]
    assert rollout["next", "agent", "reward"].shape == (100, 4, 1)
    # eq. (10) from the info terms, through TorchRL's tensors: the info reached it intact.
    terms = np.stack([info[key].numpy() for key in REWARD_KEYS], axis=-1)
    np.testing.assert_allclose(rollout["next", "agent", "reward"][..., 0].numpy(), terms @ WEIGHTS,
                               rtol=1e-5, atol=1e-4)
    assert (rollout["agent", "info", "region"][0] == -1).all()  # the reset's info: no push yet
    regions = info["region"].numpy()
    np.testing.assert_array_equal(regions, rollout["agent", "action"].numpy() + 1)


def test_record_video_writes_every_frame(tmp_path, monkeypatch):
    pytest.importorskip("moviepy")
    iio = pytest.importorskip("imageio.v2")
    example = run_example("record_video.py", tmp_path, monkeypatch)
    video = tmp_path / "videos" / "rl-video-episode-0.mp4"
    reader = iio.get_reader(video)
    frames = [frame for frame in reader]  # list(reader) asks len(), which is inf for a stream
    assert reader.get_meta_data()["fps"] == 20  # the env's render_fps
    # The reset frame and one per step; moviepy 1.x's writer may repeat the last frame when the
    # clip's duration n / fps rounds up (seen once: 38 frames decoded as 39).
    assert len(frames) - (example["step"] + 2) in (0, 1)
    start = BoxPushingEnv(n_agents=4, render_mode="rgb_array")
    start.reset()
    expected = start.render().astype(float)
    assert frames[0].shape == expected.shape
    # H.264 is lossy: the first frame is the start scene within a few grey levels, and far from
    # the last (the box moved).
    assert np.abs(frames[0] - expected).mean() < 3.0
    assert np.abs(frames[-1] - expected).mean() > np.abs(frames[0] - expected).mean()


def test_readme_shows_each_example_verbatim():
    readme = (ROOT / "README.md").read_text() + (ROOT / "docs" / "interop.md").read_text()
    for path in sorted(EXAMPLES.glob("*.py")):
        assert path.read_text().strip() in readme, (
            f"README.md or docs/interop.md does not show {path.name} as it is")
