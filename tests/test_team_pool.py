"""The team pool (study variant team_pool): a team drawn per episode from a pool of N networks."""

import numpy as np
import pytest
import torch

from agents.dqn import DQNConfig, NetShape, StackedDQN, init_params
from tests.resume import train_killed_then_resumed
from training import trainer
from training.config import TrainConfig
from training.rundir import run_dir
from training.stats import read_metrics
from training.trainer import train_runs

POOL = TrainConfig(agents=5, episodes=12, checkpoint_every=4, team_pool_min=2,
                   dqn=DQNConfig(buffer_size=5000, eps_decay_steps=2000))


def members_of(mask: float) -> list[int]:
    return [i for i in range(8) if int(mask) >> i & 1]


def test_each_episode_a_drawn_team_plays_and_the_others_store_nothing(tmp_path):
    train_runs(POOL, [0], tmp_path, progress=False)
    d = run_dir(tmp_path, 5, 0)
    m = read_metrics(d / "metrics.csv")
    teams = [members_of(mask) for mask in m["members"]]
    assert all(2 <= len(team) <= 5 for team in teams)
    assert len({tuple(t) for t in teams}) > 3  # the teams really vary
    for i in range(5):
        sat_out = np.array([i not in team for team in teams])
        assert sat_out.any() and (~sat_out).any()
        assert (m[f"distance_{i}"][sat_out] == 0).all()  # a member who sits out does not move
        # Its memory holds exactly the steps of the episodes it played (the buffer never fills).
        replay = torch.load(d / "checkpoint.pt", weights_only=True)["replay"][i]
        assert replay["size"] == int(m["steps"][~sat_out].sum())


def test_a_member_who_sat_out_is_not_updated(tmp_path, monkeypatch):
    updated = []
    original = trainer.StackedDQN.update_from_replay  # the trainer's one update call, either kernel

    def watch(net, replay, runs, agents, indices, rows=None, agent_index=None):
        updated.append(rows.tolist())
        return original(net, replay, runs, agents, indices, rows, agent_index)

    monkeypatch.setattr(trainer.StackedDQN, "update_from_replay", watch)
    config = TrainConfig(agents=4, episodes=4, team_pool_min=1,
                         dqn=DQNConfig(buffer_size=500, learning_starts=1))  # an update every step
    train_runs(config, [2], tmp_path, progress=False, loop="python")  # its update call, watched
    m = read_metrics(run_dir(tmp_path, 4, 2) / "metrics.csv")
    expected = [members_of(mask) for mask, steps in zip(m["members"], m["steps"]) for _ in range(int(steps))]
    assert updated == expected
    assert len({tuple(rows) for rows in updated}) > 1


def test_a_killed_pool_run_resumes_to_the_same_bits(tmp_path):
    train_runs(POOL, [1], tmp_path / "full", progress=False)
    b = train_killed_then_resumed(POOL, 1, tmp_path / "killed", 6)  # after the checkpoint at episode 4
    a = run_dir(tmp_path / "full", 5, 1)
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert torch.equal(torch.load(a / "networks.pt")["params"], torch.load(b / "networks.pt")["params"])


def test_pool_settings_are_checked():
    with pytest.raises(ValueError, match=r"team_pool_min: expected an integer in 0..agents \(3\)"):
        TrainConfig(agents=3, team_pool_min=4)


def test_tied_members_who_played_move_their_whole_group_as_one_network_on_their_minibatches():
    """Sharing with a pool: of two tied groups of 4, members 1 and 3 of the first and member 4 of
    the second update. Each group moves exactly as one learner on its played members'
    transitions together (a mean of equal-size means is the mean of the union), every member of
    the group alike, the sat-out members' minibatches unused."""
    shape, cfg = NetShape(), DQNConfig(update_kernel="torch")
    gen = torch.Generator().manual_seed(5)
    two = init_params(shape, gen, 2)
    tied = StackedDQN(cfg, shape, two.repeat_interleave(4, dim=0), tied=4)
    first, second = StackedDQN(cfg, shape, two[:1]), StackedDQN(cfg, shape, two[1:])
    rows = torch.tensor([1, 3, 4])
    for _ in range(3):
        obs, next_obs = torch.rand(3, 8, 9, generator=gen), torch.rand(3, 8, 9, generator=gen)
        actions = torch.randint(0, 6, (3, 8), generator=gen)
        rewards, terminal = torch.randn(3, 8, generator=gen), (torch.rand(3, 8, generator=gen) < 0.2).float()
        loss = tied.update(obs, actions, rewards, next_obs, terminal, rows=rows)
        first_loss = first.update(obs[:2].reshape(1, 16, 9), actions[:2].reshape(1, 16),
                                  rewards[:2].reshape(1, 16), next_obs[:2].reshape(1, 16, 9),
                                  terminal[:2].reshape(1, 16))
        second.update(obs[2:], actions[2:], rewards[2:], next_obs[2:], terminal[2:])
        torch.testing.assert_close(loss[:2].mean(), first_loss[0], rtol=1e-6, atol=0)
    for g in range(4):
        torch.testing.assert_close(tied.params[g], first.params[0], rtol=0, atol=1e-6)
        torch.testing.assert_close(tied.params[4 + g], second.params[0], rtol=0, atol=1e-6)
        assert torch.equal(tied.params[g], tied.params[0]) and torch.equal(tied.params[4 + g], tied.params[4])
    assert (tied.adam_steps == 3).all()
    assert not torch.equal(tied.params[0], two[0])


def test_a_shared_pool_trains_one_network_on_the_members_who_played_and_resumes_to_the_same_bits(tmp_path):
    shared = TrainConfig(agents=5, episodes=12, checkpoint_every=4, team_pool_min=2, parameter_sharing=True,
                         dqn=DQNConfig(buffer_size=5000, eps_decay_steps=2000))
    train_runs(shared, [1], tmp_path / "full", progress=False)
    d = run_dir(tmp_path / "full", 5, 1)
    params = torch.load(d / "networks.pt")["params"]
    assert all(torch.equal(params[0], params[i]) for i in range(1, 5))
    m = read_metrics(d / "metrics.csv")
    assert len({len(members_of(mask)) for mask in m["members"]}) > 1  # teams of several sizes
    b = train_killed_then_resumed(shared, 1, tmp_path / "killed", 6)
    assert (d / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert torch.equal(params, torch.load(b / "networks.pt")["params"])
    unshared = run_dir(tmp_path / "own", 5, 1)
    train_runs(POOL, [1], tmp_path / "own", progress=False)
    own = torch.load(unshared / "networks.pt")["params"]
    assert not torch.equal(own[0], own[1])  # without sharing the members differ
