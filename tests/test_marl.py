"""The TorchRL recipes (training.marl): VDN, QMIX and MAPPO train a few hundred steps, their masks
drop the padded agents, and their networks export to the DQN layout with the same greedy actions.
Skipped without the interop extra (torchrl); .ci/run runs them with it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

pytest.importorskip("torchrl")

from tensordict import TensorDict  # noqa: E402

from agents.dqn import NetShape, greedy_actions  # noqa: E402
from agents.policy import load_networks  # noqa: E402
from sim.kernel import agent_observation_size, observation_size  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from training.marl import (  # noqa: E402
    SLOTS,
    MarlSettings,
    PoolBoxes,
    _q_learner,
    marl_grid,
    marl_settings,
    q_network_params,
    train_marl,
)
from training.studies.transfer import evaluate_cell  # noqa: E402

POOL_SENSOR = {"sensor": {"observe_pose": True, "observe_team_size": True, "observe_agent_index": True}}


def pool_world():
    base = load_scenario("paper_varied")
    return base.overlay(POOL_SENSOR, name=f"{base.name}+pool")


@pytest.mark.parametrize("algorithm", ["vdn", "qmix", "mappo"])
def test_each_recipe_trains_a_few_hundred_steps_into_a_playable_run(tmp_path, algorithm):
    settings = MarlSettings(algorithm=algorithm, box_steps=440, boxes=22, hidden=16, batch=32, n_steps=10,
                            minibatches=2, epochs=2)
    record = train_marl(settings, pool_world(), 0, tmp_path / "a")
    assert record["log"] and all(np.isfinite(e["success"]) for e in record["log"])
    nets = load_networks(tmp_path / "a")
    assert nets.n_agents == SLOTS and nets.agent_index
    cell = evaluate_cell([tmp_path / "a"], 4, 0.1, "kinematic", 5)
    assert 0.0 <= cell.success <= 1.0 and cell.episodes == 5
    train_marl(settings, pool_world(), 0, tmp_path / "b")  # the same seed: the same bits
    assert (tmp_path / "a" / "networks.pt").read_bytes() == (tmp_path / "b" / "networks.pt").read_bytes()
    assert json.loads((tmp_path / "a" / "marl.json").read_text())["settings"]["algorithm"] == algorithm


def test_the_exported_q_networks_act_as_torchrls():
    world = pool_world()
    d, s = agent_observation_size(world), observation_size(world)
    qnet, net, _, _ = _q_learner(MarlSettings(algorithm="qmix", hidden=16), d, s)
    x = torch.randn(50, SLOTS, d)
    td = TensorDict({"agents": TensorDict({"observation": x}, [50, SLOTS])}, [50])
    theirs = qnet(td)["agents", "action"]
    shape = NetShape(obs_size=d, hidden=16)
    ours = greedy_actions(shape, q_network_params(net, shape), x.transpose(0, 1).contiguous()).T
    assert torch.equal(ours, theirs)


@pytest.mark.parametrize("algorithm", ["vdn", "qmix"])
def test_the_masked_mixer_ignores_the_padded_agents(algorithm):
    """Whatever the padded agents' values, the team's value and the loss are the same."""
    world = pool_world()
    d, s = agent_observation_size(world), observation_size(world)
    _, _, loss, _ = _q_learner(MarlSettings(algorithm=algorithm, hidden=16), d, s)
    mixer = loss.mixer_network
    torch.manual_seed(0)
    q = torch.randn(8, SLOTS, 1)
    mask = torch.arange(SLOTS).expand(8, SLOTS) < torch.arange(2, 10)[:, None]
    state = torch.randn(8, s)
    noisy = torch.where(mask.unsqueeze(-1), q, torch.randn(8, SLOTS, 1) * 100)
    a = mixer(TensorDict({"agents": TensorDict({"chosen_action_value": q, "mask": mask}, [8, SLOTS]),
                          "state": state}, [8]))["chosen_action_value"]
    b = mixer(TensorDict({"agents": TensorDict({"chosen_action_value": noisy, "mask": mask}, [8, SLOTS]),
                          "state": state}, [8]))["chosen_action_value"]
    torch.testing.assert_close(a, b)
    if algorithm == "vdn":
        torch.testing.assert_close(a[:, 0], (q[..., 0] * mask).sum(-1))


def test_the_pool_deals_every_network_a_slot_and_masks_the_idle_ones():
    boxes = PoolBoxes(pool_world(), 22, 0)
    assert sorted(set(boxes.sizes.tolist())) == list(range(2, 13))
    mask = boxes.mask(boxes.slot_of).numpy()
    np.testing.assert_array_equal(mask.sum(1), boxes.sizes)
    x = boxes.inputs(boxes.obs, boxes.slot_of).numpy()
    np.testing.assert_allclose(x[:, :, -1], boxes.slot_of / 12.0)
    actions = np.tile(np.arange(SLOTS) % 6, (22, 1))
    out, slots = boxes.step(actions)
    np.testing.assert_array_equal(slots.shape, (22, SLOTS))
    assert out.obs.shape[0] == 22


def test_bad_settings_and_refused_reruns_name_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"recipe x: marl settings: algorithm: expected one of"):
        marl_settings({"algorithm": "iql"}, "recipe x")
    with pytest.raises(ValueError, match=r"recipe x: unknown key\(s\) \['rounds'\]"):
        marl_settings({"rounds": 3}, "recipe x")
    with pytest.raises(ValueError, match=r"gamma: expected a number in \[0.0, 1.0\], got 1.5"):
        marl_settings({"gamma": 1.5}, "recipe x")
    settings = MarlSettings(algorithm="vdn", box_steps=44, boxes=22, hidden=8, batch=16)
    assert marl_grid(settings, pool_world(), [0], tmp_path, 1, log=lambda m: None) == 1
    assert marl_grid(settings, pool_world(), [0], tmp_path, 1, log=lambda m: None) == 0
    with pytest.raises(ValueError, match=r"n12_s0: trained with other settings \(hidden\)"):
        other = MarlSettings(algorithm="vdn", box_steps=44, boxes=22, hidden=9, batch=16)
        marl_grid(other, pool_world(), [0], tmp_path, 1)


def test_a_transition_keeps_the_state_its_episode_ended_in():
    """s' of a box whose episode ended is the observation it ended on, read with the slots it
    played (not the next episode's first observation, nor its newly dealt slots); r and the
    terminal flag are the step's."""
    from training.marl import team_transitions

    world = load_scenario("paper_varied").overlay({**POOL_SENSOR, "episode": {"max_steps": 3}})
    boxes = PoolBoxes(world, 22, 0)
    for _ in range(3):
        x = boxes.inputs(boxes.obs, boxes.slot_of)
        state = torch.from_numpy(boxes.obs.copy())
        before = boxes.slot_of.copy()
        pushes = np.zeros((22, SLOTS), dtype=np.int64)
        out, step = team_transitions(boxes, x, pushes, boxes.mask(before), state)
    ended = out.truncated | out.terminated
    assert ended.sum() >= 15  # most boxes reached the 3-step cap on this step
    np.testing.assert_array_equal(step["next_state"].numpy(), out.final_obs)
    assert (out.final_obs[ended] != out.obs[ended]).any(axis=1).all()
    assert (boxes.slot_of[ended] != before[ended]).any(axis=1).all()  # new slots dealt
    np.testing.assert_allclose(step["next_obs"].numpy()[:, :, -1], before / 12.0)
    reached = np.broadcast_to(out.final_obs[:, None], (22, SLOTS, out.final_obs.shape[1]))
    np.testing.assert_array_equal(step["next_obs"].numpy()[:, :, :-1], reached)
    np.testing.assert_array_equal(step["reward"].numpy()[:, 0], out.reward.astype(np.float32))
    np.testing.assert_array_equal(step["terminated"].numpy()[:, 0], out.terminated)


def test_a_world_without_the_pools_inputs_is_refused_before_training(tmp_path):
    with pytest.raises(ValueError, match=r"vdn run .*: sensor.observe_agent_index: expected true"):
        train_marl(MarlSettings(algorithm="vdn", box_steps=22), load_scenario("paper_varied"), 0, tmp_path)
    assert not (tmp_path / "networks.pt").exists()
