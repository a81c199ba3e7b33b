"""The stacked learner equals G separate nn.Module + torch.optim.Adam learners."""

import numpy as np
import pytest
import torch

from agents.dqn import DQNConfig, NetShape, RunReplay, StackedDQN, epsilon, init_params, q_values
from agents.naive import DuelingQ


def module_flat(module, shape):
    flat = torch.empty(1, shape.n_params)
    v = shape.views(flat)
    v["w1"][0] = module.body.weight.detach().T
    v["b1"][0] = module.body.bias.detach()
    v["w2"][0] = module.head.weight.detach().T
    v["b2"][0] = module.head.bias.detach()
    return flat[0]


def random_batch(gen, g, b, d):
    obs = torch.rand(g, b, d, generator=gen) * 2 - 1
    nxt = torch.rand(g, b, d, generator=gen) * 2 - 1
    act = torch.randint(0, 6, (g, b), generator=gen)
    rew = torch.randn(g, b, generator=gen) * 50
    term = (torch.rand(g, b, generator=gen) < 0.2).float()
    return obs, act, rew, nxt, term


def test_batched_update_equals_separate_nn_module_adam_learners():
    """The torch reference against nn.Module + Adam (the fused default kernel agrees with the
    reference to rounding: tests/test_numba_learner.py)."""
    torch.manual_seed(0)
    cfg, shape = DQNConfig(update_kernel="torch"), NetShape()
    g, updates, sync_every = 7, 40, cfg.target_update_every
    gen = torch.Generator().manual_seed(3)
    stacked = StackedDQN(cfg, shape, init_params(shape, gen, g))
    nets, targets, optims = [], [], []
    for k in range(g):
        net, tgt = DuelingQ(), DuelingQ()
        net.load_flat(stacked.params[k])
        tgt.load_flat(stacked.target[k])
        nets.append(net)
        targets.append(tgt)
        optims.append(torch.optim.Adam(net.parameters(), lr=cfg.learning_rate))
    for step in range(updates):
        obs, act, rew, nxt, term = random_batch(gen, g, cfg.batch_size, shape.obs_size)
        losses = stacked.update(obs, act, rew, nxt, term)
        for k in range(g):
            with torch.no_grad():
                y = rew[k] + cfg.gamma * (1 - term[k]) * targets[k](nxt[k]).max(-1).values
            q = nets[k](obs[k]).gather(1, act[k][:, None])[:, 0]
            loss = ((y - q) ** 2).mean()  # eq. (2)
            optims[k].zero_grad()
            loss.backward()
            optims[k].step()
            assert abs(loss.item() - losses[k].item()) <= 1e-5 * max(1.0, loss.item())
        if (step + 1) % sync_every == 0:
            stacked.sync_target()
            for k in range(g):
                targets[k].load_state_dict(nets[k].state_dict())
    moved = (stacked.params - init_params(shape, torch.Generator().manual_seed(3), g)).abs().max()
    assert moved > 1e-2  # the test really trained
    for k in range(g):
        ref = module_flat(nets[k], shape)
        assert (stacked.params[k] - ref).abs().max().item() < 1e-6, k
        assert (stacked.target[k] - module_flat(targets[k], shape)).abs().max().item() < 1e-6


def test_q_values_match_module():
    shape = NetShape()
    gen = torch.Generator().manual_seed(1)
    params = init_params(shape, gen, 3)
    obs = torch.rand(3, 5, 9, generator=gen)
    q = q_values(shape, params, obs)
    for k in range(3):
        net = DuelingQ()
        net.load_flat(params[k])
        torch.testing.assert_close(q[k], net(obs[k]), rtol=0, atol=1e-6)
    # The dueling head removes mean(A): the mean over actions of Q is V, output column 0.
    v = shape.views(params)
    out = torch.baddbmm(v["b2"].unsqueeze(1), torch.relu(torch.baddbmm(v["b1"].unsqueeze(1), obs, v["w1"])),
                        v["w2"])
    torch.testing.assert_close(q.mean(-1), out[..., 0], rtol=0, atol=1e-6)


@pytest.mark.parametrize("kernel", ["torch", "numba"])
@pytest.mark.parametrize("subset", [[0], [2, 5], [1, 3, 4, 6]])
def test_learner_bits_do_not_depend_on_the_other_learners(subset, kernel):
    """A learner updated alone, in a subset or among all G gives identical bits, by either kernel."""
    cfg, shape = DQNConfig(update_kernel=kernel), NetShape()
    g = 7
    gen = torch.Generator().manual_seed(5)
    init = init_params(shape, gen, g)
    full, part, alone = (StackedDQN(cfg, shape, init) for _ in range(3))
    rows = torch.tensor(subset)
    alone.keep(rows)
    for _ in range(12):
        batch = random_batch(gen, g, cfg.batch_size, shape.obs_size)
        full.update(*batch)
        part.update(*(x[rows] for x in batch), rows=rows)
        alone.update(*(x[rows] for x in batch))
    assert torch.equal(full.params[rows], part.params[rows])
    assert torch.equal(full.params[rows], alone.params)
    assert torch.equal(full.exp_avg_sq[rows], alone.exp_avg_sq)
    others = torch.tensor([k for k in range(g) if k not in subset])
    assert torch.equal(part.params[others], init[others])  # not updated, untouched
    assert torch.equal(part.adam_steps[others], torch.zeros(len(others), dtype=torch.int64))


def test_epsilon_schedule():
    cfg = DQNConfig()
    np.testing.assert_allclose(epsilon(cfg, [0, 50_000, 100_000, 250_000]), [1.0, 0.5025, 0.005, 0.005])


def test_replay_ring_buffer_and_per_agent_sampling():
    rep = RunReplay(n_runs=2, n_agents=3, capacity=4, obs_size=2)
    for t in range(6):
        obs = np.full((2, 2), t, dtype=np.float32)
        rep.add(np.array([0, 1]), obs, np.array([[t % 6, 1, 2], [3, 4, 5]]), np.array([t, -t]),
                obs + 1, np.array([False, True]))
    assert rep.size.tolist() == [4, 4] and rep.cursor.tolist() == [2, 2]
    assert rep.obs[0, :, 0].tolist() == [4, 5, 2, 3]  # the oldest two were overwritten
    idx = np.array([[0, 1], [2, 2], [3, 0], [1, 1], [0, 0], [2, 3]])  # learner (run k, agent i): row 3 k + i
    obs, act, rew, nxt, term = rep.sample(np.repeat([0, 1], 3), np.tile([0, 1, 2], 2), idx)
    assert obs.shape == (6, 2, 2) and act.shape == (6, 2)
    assert act[0].tolist() == [4, 5]  # run 0, agent 0, slots 0 and 1: its own actions
    assert act[1].tolist() == [1, 1] and act[5].tolist() == [5, 5]
    assert rew[2].tolist() == [3.0, 4.0] and term[3].tolist() == [1.0, 1.0]


@pytest.mark.parametrize("field,value", [("gamma", 1.5), ("batch_size", 0), ("learning_rate", -1.0),
                                         ("buffer_size", 2.5), ("eps_end", 2.0)])
def test_bad_dqn_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"dqn.{field}"):
        DQNConfig(**{field: value})
