"""RL fine-tuning of a pool (scaling recipe distill_finetune): each member of a drawn team reads
its slot in that team (TrainConfig.pool_slot_index), and a run starts from another run's
networks (TrainConfig.init_from)."""

from pathlib import Path

import numpy as np
import pytest
import torch

from agents.dqn import DQNConfig
from agents.policy import GreedyTeam, load_networks
from sim.kernel import TEAM_SIZE_UNIT
from sim.scenario import load_scenario
from tests.resume import train_killed_then_resumed
from training.config import TrainConfig
from training.rundir import run_dir
from training.stats import read_metrics
from training.trainer import train_runs

SLOTTED = load_scenario("paper").overlay(
    {"sensor": {"observe_agent_index": True, "observe_team_size": True}}, name="slotted")
POOL = TrainConfig(agents=5, episodes=12, checkpoint_every=4, team_pool_min=2, pool_slot_index=True,
                   scenario=SLOTTED, dqn=DQNConfig(buffer_size=5000, eps_decay_steps=2000))


def members_of(mask: float) -> list[int]:
    return [i for i in range(8) if int(mask) >> i & 1]


def stored_inputs(run: Path, member: int) -> tuple[np.ndarray, np.ndarray]:
    """Member `member`'s remembered s and s' (its memory in order, the buffer never full)."""
    replay = torch.load(run / "checkpoint.pt", weights_only=True)["replay"][member]
    data = replay["data"][:replay["size"]].numpy()
    d = (data.shape[1] - 2) // 2
    return data[:, :d], data[:, d:2 * d]


def test_each_member_of_a_drawn_team_reads_its_slot_and_the_team_fills_slots_0_to_m_minus_1(tmp_path):
    train_runs(POOL, [0], tmp_path, progress=False, loop="python")
    d = run_dir(tmp_path, 5, 0)
    m = read_metrics(d / "metrics.csv")
    teams = [members_of(mask) for mask in m["members"]]
    at = {i: 0 for i in range(5)}  # where each member's memory of the next episode begins
    memories = {i: stored_inputs(d, i) for i in range(5)}
    drawn_order = 0
    for team, steps in zip(teams, m["steps"].astype(int)):
        slots = []
        for i in team:
            s, s_next = memories[i][0][at[i]:at[i] + steps], memories[i][1][at[i]:at[i] + steps]
            at[i] += steps
            index, size = s[:, -1] * TEAM_SIZE_UNIT, s[:, -2] * TEAM_SIZE_UNIT
            assert np.array_equal(s_next[:, -1], s[:, -1])  # s' carries the slot of its s
            assert np.all(index == index[0]) and np.allclose(size, len(team))
            slots.append(round(float(index[0])))
        assert sorted(slots) == list(range(len(team)))  # one member per slot 0..m-1
        drawn_order += slots != sorted(slots)
    assert drawn_order > 3  # a team's slots follow the order drawn, not the members' numbers


def test_a_killed_slot_index_run_resumes_to_the_same_bits(tmp_path):
    train_runs(POOL, [1], tmp_path / "full", progress=False)
    b = train_killed_then_resumed(POOL, 1, tmp_path / "killed", 6)
    a = run_dir(tmp_path / "full", 5, 1)
    assert (a / "metrics.csv").read_bytes() == (b / "metrics.csv").read_bytes()
    assert (a / "networks.pt").read_bytes() == (b / "networks.pt").read_bytes()


def test_a_slot_index_run_plays_only_the_team_sizes_of_its_pool(tmp_path):
    train_runs(POOL, [0], tmp_path, progress=False)
    nets = load_networks(run_dir(tmp_path, 5, 0))
    assert nets.team_sizes == (2, 5)
    GreedyTeam(nets, [4, 0])
    with pytest.raises(ValueError, match=r"members: expected a team size in 2..5"):
        GreedyTeam(nets, [3])


def test_init_from_starts_each_run_from_the_networks_of_its_size_and_seed(tmp_path):
    train_runs(POOL, [0, 1], tmp_path / "source", progress=False)
    # No update (learning never starts), no exploration: the networks stay what they started as.
    frozen = TrainConfig(agents=5, episodes=3, team_pool_min=2, pool_slot_index=True, scenario=SLOTTED,
                         init_from="../source",  # read from --out
                         dqn=DQNConfig(learning_starts=10**6, eps_start=0.0, eps_end=0.0))
    train_runs(frozen, [1, 0], tmp_path / "tuned", progress=False)
    for seed in (0, 1):
        source = load_networks(run_dir(tmp_path / "source", 5, seed)).params
        assert torch.equal(load_networks(run_dir(tmp_path / "tuned", 5, seed)).params, source)
    assert not torch.equal(load_networks(run_dir(tmp_path / "source", 5, 0)).params,
                           load_networks(run_dir(tmp_path / "source", 5, 1)).params)
    # Each member acted greedily on the input it remembers, its slot included.
    tuned = run_dir(tmp_path / "tuned", 5, 0)
    nets = load_networks(tuned)
    replay = torch.load(tuned / "checkpoint.pt", weights_only=True)["replay"]
    for member in range(5):
        s, _ = stored_inputs(tuned, member)
        acted = replay[member]["actions"][:len(s), 0].numpy()
        assert [nets.act(member, x) for x in s] == acted.tolist()


def test_init_from_refuses_missing_or_misshapen_networks(tmp_path):
    train_runs(POOL, [0], tmp_path / "source", progress=False)
    missing = TrainConfig(agents=5, episodes=2, team_pool_min=2, pool_slot_index=True, scenario=SLOTTED,
                          init_from=str(tmp_path / "source"))
    with pytest.raises(ValueError, match=r"init_from: .*n5_s3.* does not exist"):
        train_runs(missing, [3], tmp_path / "a", progress=False)
    wider = TrainConfig(agents=5, episodes=2, team_pool_min=2, pool_slot_index=True, scenario=SLOTTED,
                        init_from=str(tmp_path / "source"), dqn=DQNConfig(hidden=32))
    with pytest.raises(ValueError, match=r"init_from: .* 5 networks of 11 inputs and 16 hidden units, but "
                                         r"this run trains 5 of 11 and 32"):
        train_runs(wider, [0], tmp_path / "b", progress=False)
    (run_dir(tmp_path / "source", 5, 0) / "networks.pt").write_bytes(b"not torch")
    with pytest.raises(ValueError, match=r"init_from: networks .* cannot be read"):
        train_runs(missing, [0], tmp_path / "c", progress=False)
    assert not (tmp_path / "c" / "n5_s0" / "config.json").exists()  # refused before anything is written


def test_slot_and_init_settings_are_checked(tmp_path):
    with pytest.raises(ValueError, match=r"pool_slot_index: expected a team pool \(team_pool_min > 0\)"):
        TrainConfig(agents=4, pool_slot_index=True, scenario=SLOTTED)
    with pytest.raises(ValueError, match=r"init_from: expected independent networks"):
        TrainConfig(agents=4, parameter_sharing=True, init_from="runs/x")
    unindexed = TrainConfig(agents=4, episodes=2, team_pool_min=2, pool_slot_index=True)
    with pytest.raises(ValueError, match=r"pool_slot_index: expected a world whose agents read their index"):
        train_runs(unindexed, [0], tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"loop: the compiled lockstep does not cover pool_slot_index"):
        train_runs(POOL, [0], tmp_path / "compiled", progress=False, loop="compiled")
