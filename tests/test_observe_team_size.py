"""sensor.observe_team_size: the number of agents who push, over 12, as one more input; it
follows `set_active`, survives an autoreset, and a team pool's members see each episode's team."""

import numpy as np
import torch

from agents.dqn import DQNConfig
from sim import BatchedBoxPushing, BoxPushingEnv, load_scenario
from sim.kernel import TEAM_SIZE_UNIT, observation_size
from training.config import TrainConfig
from training.rundir import run_dir
from training.stats import read_metrics
from training.trainer import train_runs

COUNTED = load_scenario("paper").overlay({"sensor": {"observe_team_size": True}}, name="counted")
PAPER = load_scenario("paper")


def test_the_team_size_is_the_last_input_and_follows_who_pushes():
    assert observation_size(COUNTED) == 10 and TEAM_SIZE_UNIT == 12.0
    env = BatchedBoxPushing(3, 5, scenario=COUNTED, team_sizes=np.array([2, 5, 3]))
    obs = env.reset()
    assert np.allclose(obs[:, 9], np.array([2, 5, 3]) / 12.0)
    assert np.array_equal(obs[:, :9], BatchedBoxPushing(3, 5, scenario=PAPER).reset())  # the rest as paper
    mask = np.zeros((3, 5), dtype=bool)
    mask[:, :4] = True
    mask[1, :] = True
    env.set_active(mask)
    assert np.allclose(env.observe()[:, 9], np.array([4, 5, 4]) / 12.0)
    assert np.allclose(env.observe(np.array([1]))[:, 9], [5 / 12.0])
    env.set_active(None)
    assert np.allclose(env.observe()[:, 9], 5 / 12.0)
    single, _ = BoxPushingEnv(n_agents=7, scenario=COUNTED).reset()
    assert all(np.isclose(o[9], 7 / 12.0) for o in single.values())


def test_an_autoreset_start_keeps_each_envs_team():
    short = COUNTED.overlay({"episode": {"max_steps": 2}})
    env = BatchedBoxPushing(2, 4, scenario=short, team_sizes=np.array([1, 4]))
    first = env.reset()
    env.step(np.zeros((2, 4), dtype=np.int64))
    out = env.step(np.zeros((2, 4), dtype=np.int64))
    assert out.truncated.all()
    assert np.array_equal(out.obs, first)  # back at the start, each env's team size kept
    assert not np.array_equal(out.final_obs[:, :9], first[:, :9])  # it had moved


def test_a_pool_member_stores_each_episode_with_the_size_of_the_team_that_played_it(tmp_path):
    config = TrainConfig(agents=5, episodes=10, team_pool_min=2, parameter_sharing=True, scenario=COUNTED,
                         dqn=DQNConfig(buffer_size=6000, eps_decay_steps=2000))
    assert config.resolved_dqn().update_kernel == "numba"  # the fused kernel, 10 inputs, shared
    train_runs(config, [3], tmp_path, progress=False)
    d = run_dir(tmp_path, 5, 3)
    m = read_metrics(d / "metrics.csv")
    teams = [[i for i in range(5) if int(mask) >> i & 1] for mask in m["members"]]
    assert len({len(t) for t in teams}) > 1
    replay = torch.load(d / "checkpoint.pt", weights_only=True)["replay"]
    for i in range(5):
        expected = np.concatenate([np.full(int(steps), len(team)) for team, steps in zip(teams, m["steps"])
                                   if i in team])
        stored = replay[i]["data"][:replay[i]["size"], 9].numpy() * 12.0  # s's last input
        assert np.allclose(stored, expected, atol=1e-5)
