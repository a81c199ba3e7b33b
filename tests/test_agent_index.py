"""sensor.observe_agent_index: each agent's network reads the team's observation and its own
index in the team, over 12; in the single env, the trainer (acting and learning) and the tests."""

import numpy as np
import pytest
import torch

from agents.dqn import DQNConfig, StackedDQN, greedy_actions
from agents.policy import GreedyTeam, load_networks
from sim import BoxPushingEnv, load_scenario
from sim.kernel import agent_observation_size, observation_size
from training.config import TrainConfig
from training.rundir import run_dir
from training.studies.transfer import evaluate_cell
from training.trainer import train_runs

INDEXED = load_scenario("paper").overlay({"sensor": {"observe_agent_index": True}}, name="indexed")


def test_each_agent_of_the_single_env_reads_the_team_observation_and_its_index():
    assert (observation_size(INDEXED), agent_observation_size(INDEXED)) == (9, 10)
    env = BoxPushingEnv(n_agents=3, scenario=INDEXED)
    obs, _ = env.reset()
    plain, _ = BoxPushingEnv(n_agents=3).reset()
    for i, agent in enumerate(env.possible_agents):
        assert obs[agent].shape == (10,) and env.observation_space(agent).contains(obs[agent])
        assert np.array_equal(obs[agent][:9], plain[agent]) and np.isclose(obs[agent][9], i / 12)
    stepped = env.step({agent: 1 for agent in env.possible_agents})[0]
    assert [float(stepped[a][9]) * 12 for a in env.possible_agents] == pytest.approx([0, 1, 2])


def test_the_trainer_gives_each_learner_its_index_when_acting_and_learning(tmp_path, monkeypatch):
    seen = {"greedy": [], "update": []}
    greedy, update = StackedDQN.greedy, StackedDQN.update

    def watch_greedy(net, obs):
        seen["greedy"].append(obs[:, 0, -1].numpy() * 12)
        return greedy(net, obs)

    def watch_update(net, obs, actions, rewards, next_obs, terminal, rows=None):
        seen["update"].append((obs[..., -1].numpy() * 12, next_obs[..., -1].numpy() * 12))
        return update(net, obs, actions, rewards, next_obs, terminal, rows)

    monkeypatch.setattr(StackedDQN, "greedy", watch_greedy)
    monkeypatch.setattr(StackedDQN, "update", watch_update)
    # The torch update and the Python lockstep, whose calls these patches see (the fused kernel
    # reads the index as an input of its own: tests/test_numba_learner.py compares it with this).
    config = TrainConfig(agents=3, episodes=2, parameter_sharing=True, scenario=INDEXED,
                         dqn=DQNConfig(buffer_size=500, learning_starts=5, update_kernel="torch"))
    train_runs(config, [0], tmp_path, progress=False, loop="python")
    assert seen["greedy"] and all(np.allclose(g, [0, 1, 2]) for g in seen["greedy"])
    assert seen["update"]
    for s, s_next in seen["update"]:  # learner g's minibatch carries g's index, in s and s'
        assert np.allclose(s, np.array([0, 1, 2])[:, None]) and np.allclose(s_next, s)
    nets = load_networks(run_dir(tmp_path, 3, 0))
    assert nets.agent_index and nets.shape.obs_size == 10 and nets.team_obs_size == 9


def test_a_team_of_indexed_networks_acts_on_each_members_index_at_any_size(tmp_path):
    config = TrainConfig(agents=3, episodes=2, parameter_sharing=True, scenario=INDEXED,
                         dqn=DQNConfig(buffer_size=500, learning_starts=5))
    train_runs(config, [1], tmp_path, progress=False)
    nets = load_networks(run_dir(tmp_path, 3, 1))
    obs = np.random.default_rng(0).uniform(-1, 1, size=(64, 9)).astype(np.float32)
    team = GreedyTeam(nets, [0, 1, 2, 0, 1])  # members 3 and 4 read indices 3 and 4
    actions = team(obs)
    for j, member in enumerate(team.members):
        x = torch.from_numpy(np.column_stack([obs, np.full(64, j / 12, dtype=np.float32)]))[None]
        expected = greedy_actions(nets.shape, nets.params[member:member + 1], x)[0].numpy()
        assert np.array_equal(actions[:, j], expected)
    assert evaluate_cell([run_dir(tmp_path, 3, 1)], 5, 0.1, "kinematic", 3, scenario=INDEXED).networks == 1
    with pytest.raises(ValueError, match="agent index False\\), but the networks take 10"):
        evaluate_cell([run_dir(tmp_path, 3, 1)], 3, 0.1, "kinematic", 3,
                      scenario=load_scenario("paper").overlay({"sensor": {"observe_team_size": True}}))



def test_a_transfer_test_gives_member_j_the_index_j_whatever_network_it_holds(tmp_path, monkeypatch):
    from training.studies import transfer

    config = TrainConfig(agents=3, episodes=2, parameter_sharing=True, scenario=INDEXED,
                         dqn=DQNConfig(buffer_size=500, learning_starts=5))
    train_runs(config, [2], tmp_path, progress=False)
    seen = []
    original = transfer.q_values

    def watch(shape, params, x, views=None):
        seen.append(np.unique(x[..., -1].numpy() * 12))
        return original(shape, params, x, views)

    monkeypatch.setattr(transfer, "q_values", watch)
    evaluate_cell([run_dir(tmp_path, 3, 2)], 5, 0.1, "kinematic", 4, scenario=INDEXED)
    assert len(seen) % 5 == 0 and seen  # one pass per member position and step
    for step in range(0, len(seen), 5):
        assert [float(v[0]) for v in seen[step:step + 5]] == pytest.approx([0, 1, 2, 3, 4])
        assert all(v.size == 1 for v in seen[step:step + 5])
