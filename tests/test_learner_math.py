"""The hand-written learner against independent oracles: autograd, finite differences, plain SGD,
torch.optim.Adam and hand-computed TD targets (eqs. 2-4).

Adam's update barely changes when a whole block of gradients is scaled by
a constant, so a test against `nn.Module` + Adam alone cannot see a wrong
gradient; these tests compare the gradient itself, block by block.
"""

import numpy as np
import pytest
import torch

from agents.dqn import (
    DQNConfig,
    NetShape,
    StackedDQN,
    adam_step,
    cross_entropy_and_gradient,
    forward,
    init_params,
    td_loss_and_gradient,
    td_targets,
)
from agents.naive import DuelingQ

SHAPE = NetShape()


def module_grad_blocks(module: DuelingQ) -> dict[str, torch.Tensor]:
    return {"w1": module.body.weight.grad.T, "b1": module.body.bias.grad,
            "w2": module.head.weight.grad.T, "b2": module.head.bias.grad}


def batch(gen: torch.Generator, g: int, b: int, dtype=torch.float32):
    obs = (torch.rand(g, b, 9, generator=gen) * 2 - 1).to(dtype)
    actions = torch.randint(0, 6, (g, b), generator=gen)
    targets = (torch.randn(g, b, generator=gen) * 30).to(dtype)
    return obs, actions, targets


def test_gradient_equals_autograd_block_by_block():
    gen = torch.Generator().manual_seed(0)
    g, b = 5, 32
    params = init_params(SHAPE, gen, g)
    obs, actions, targets = batch(gen, g, b)
    loss, grad = td_loss_and_gradient(SHAPE, params, obs, actions, targets)
    grad_blocks = SHAPE.views(grad)
    for k in range(g):
        module = DuelingQ().load_flat(params[k])
        q = module(obs[k]).gather(1, actions[k][:, None])[:, 0]
        ref_loss = ((targets[k] - q) ** 2).mean()  # eq. (2)
        ref_loss.backward()
        torch.testing.assert_close(loss[k], ref_loss.detach(), rtol=1e-6, atol=0)
        for name, ref in module_grad_blocks(module).items():
            ours = grad_blocks[name][k]
            assert ref.abs().max() > 0, name  # every block carries gradient here
            torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-6 * ref.abs().max().item(),
                                       msg=f"learner {k}, block {name}")


def test_gradient_matches_central_finite_differences():
    """Float64, one learner: dL/dtheta_p = (L(theta + h e_p) - L(theta - h e_p)) / 2h for every p."""
    gen = torch.Generator().manual_seed(1)
    params = init_params(SHAPE, gen, 1).double()
    obs, actions, targets = batch(gen, 1, 16, torch.float64)
    _, grad = td_loss_and_gradient(SHAPE, params, obs, actions, targets)

    def loss_at(p: torch.Tensor) -> float:
        q = forward(SHAPE, p, obs).q.gather(-1, actions.unsqueeze(-1))[..., 0]
        return float(((targets - q) ** 2).mean())

    h = 1e-6
    numeric = torch.empty(SHAPE.n_params, dtype=torch.float64)
    for i in range(SHAPE.n_params):
        step = torch.zeros_like(params)
        step[0, i] = h
        numeric[i] = (loss_at(params + step) - loss_at(params - step)) / (2 * h)
    torch.testing.assert_close(grad[0], numeric, rtol=1e-5, atol=1e-7)


def test_cross_entropy_gradient_equals_autograd_block_by_block():
    """Behaviour cloning's loss (training.distill): the mean over every learner's rows of the
    cross-entropy of Q as logits, each learner's block of its gradient from its own rows alone."""
    gen = torch.Generator().manual_seed(2)
    g, b = 4, 48
    params = init_params(SHAPE, gen, g)
    obs, labels, _ = batch(gen, g, b)
    loss, grad = cross_entropy_and_gradient(SHAPE, params, obs, labels)
    grad_blocks = SHAPE.views(grad)
    modules = [DuelingQ().load_flat(params[k]) for k in range(g)]
    q = torch.stack([module(obs[k]) for k, module in enumerate(modules)])
    ref_loss = torch.nn.functional.cross_entropy(q.reshape(g * b, -1), labels.reshape(-1))
    ref_loss.backward()
    torch.testing.assert_close(loss, ref_loss.detach(), rtol=1e-6, atol=0)
    for k, module in enumerate(modules):
        for name, ref in module_grad_blocks(module).items():
            assert ref.abs().max() > 0, name
            torch.testing.assert_close(grad_blocks[name][k], ref, rtol=1e-5,
                                       atol=1e-6 * ref.abs().max().item(), msg=f"learner {k}, block {name}")


def test_cross_entropy_gradient_matches_central_finite_differences():
    """Float64, two learners, every parameter of each: dL/dtheta_p as a central difference of the
    loss over both learners' rows (a learner's rows move its own block alone)."""
    gen = torch.Generator().manual_seed(3)
    params = init_params(SHAPE, gen, 2).double()
    obs, labels, _ = batch(gen, 2, 12, torch.float64)
    _, grad = cross_entropy_and_gradient(SHAPE, params, obs, labels)

    def loss_at(p: torch.Tensor) -> float:
        q = forward(SHAPE, p, obs).q
        return float(torch.nn.functional.cross_entropy(q.reshape(24, -1), labels.reshape(-1)))

    h = 1e-6
    numeric = torch.empty_like(params)
    for k in range(2):
        for i in range(SHAPE.n_params):
            step = torch.zeros_like(params)
            step[k, i] = h
            numeric[k, i] = (loss_at(params + step) - loss_at(params - step)) / (2 * h)
    torch.testing.assert_close(grad, numeric, rtol=1e-5, atol=1e-7)


def test_stacked_sgd_equals_separate_modules_with_sgd():
    """Plain SGD moves each parameter by lr * its gradient, so a scaled gradient block cannot pass."""
    gen = torch.Generator().manual_seed(2)
    g, lr = 4, 0.01
    params = init_params(SHAPE, gen, g)
    modules = [DuelingQ().load_flat(params[k]) for k in range(g)]
    optims = [torch.optim.SGD(m.parameters(), lr=lr) for m in modules]
    for _ in range(25):
        obs, actions, targets = batch(gen, g, 32)
        _, grad = td_loss_and_gradient(SHAPE, params, obs, actions, targets)
        params = params - lr * grad
        for k, (module, optim) in enumerate(zip(modules, optims)):
            optim.zero_grad()
            q = module(obs[k]).gather(1, actions[k][:, None])[:, 0]
            ((targets[k] - q) ** 2).mean().backward()
            optim.step()
    for k, module in enumerate(modules):
        ref = DuelingQ().load_flat(params[k])  # ours, as a module, to compare tensor by tensor
        for ours, theirs in zip(ref.parameters(), module.parameters()):
            torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-5)


def test_adam_step_equals_torch_optim_adam():
    cfg = DQNConfig()
    gen = torch.Generator().manual_seed(3)
    g = 3
    params = torch.randn(g, SHAPE.n_params, generator=gen)
    reference = params.clone().requires_grad_(True)
    optim = torch.optim.Adam([reference], lr=cfg.learning_rate, betas=(cfg.adam_beta1, cfg.adam_beta2),
                             eps=cfg.adam_eps)
    exp_avg, exp_avg_sq = torch.zeros_like(params), torch.zeros_like(params)
    steps = torch.zeros(g, dtype=torch.int64)
    for _ in range(30):
        grad = torch.randn(g, SHAPE.n_params, generator=gen) * 10
        steps = steps + 1
        adam_step(cfg, params, grad, exp_avg, exp_avg_sq, steps)
        optim.zero_grad()
        reference.grad = grad.clone()
        optim.step()
    torch.testing.assert_close(params, reference.detach(), rtol=1e-6, atol=1e-7)


def test_td_targets_by_hand():
    """Zero weights, b2 = (V, A1..A6): Q = V + A - mean(A) for every state, so max_a' Q is known."""
    target = torch.zeros(1, SHAPE.n_params)
    SHAPE.views(target)["b2"][0] = torch.tensor([2.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    # Q = 2 + A - 3.5 = (-0.5, 0.5, ..., 4.5): max 4.5.
    rewards = torch.tensor([[10.0, -900.0, 900.0, 0.5]])
    terminal = torch.tensor([[0.0, 1.0, 1.0, 0.0]])
    next_obs = torch.rand(1, 4, 9)
    y = td_targets(SHAPE, target, rewards, next_obs, terminal, gamma=0.99)
    torch.testing.assert_close(y, torch.tensor([[10.0 + 0.99 * 4.5, -900.0, 900.0, 0.5 + 0.99 * 4.5]]))


def test_dueling_head_mean_q_is_v():
    """Q = V + A - mean(A) [paper: dueling DQN], so the mean over actions of Q is V (output column 0)."""
    gen = torch.Generator().manual_seed(4)
    params = init_params(SHAPE, gen, 3)
    obs = torch.rand(3, 7, 9, generator=gen)
    fwd = forward(SHAPE, params, obs)
    p = SHAPE.views(params)
    v = (torch.baddbmm(p["b2"].unsqueeze(1), fwd.hidden, p["w2"]))[..., 0]
    torch.testing.assert_close(fwd.q.mean(-1), v, rtol=0, atol=1e-6)
    torch.testing.assert_close(fwd.hidden, torch.relu(torch.baddbmm(p["b1"].unsqueeze(1), obs, p["w1"])))
    assert (fwd.q.std(-1) > 0).all()  # the advantages are not all equal


def test_update_is_adam_on_the_td_gradient_against_the_target_net():
    """StackedDQN.update = td_targets (target net) -> gradient (online net) -> one Adam step, by
    the torch reference (the fused default kernel agrees to rounding: tests/test_numba_learner.py)."""
    cfg = DQNConfig(update_kernel="torch")
    gen = torch.Generator().manual_seed(5)
    g = 3
    net = StackedDQN(cfg, SHAPE, init_params(SHAPE, gen, g))
    net.target = init_params(SHAPE, gen, g)  # a target that differs from the online net
    net._refresh()
    obs, actions, _ = batch(gen, g, 32)
    rewards, next_obs = torch.randn(g, 32, generator=gen), torch.rand(g, 32, 9, generator=gen)
    terminal = (torch.rand(g, 32, generator=gen) < 0.3).float()
    before = net.params.clone()
    y = td_targets(SHAPE, net.target, rewards, next_obs, terminal, cfg.gamma)
    loss_ref, grad = td_loss_and_gradient(SHAPE, before, obs, actions, y)
    expected = before.clone()
    first = torch.ones(g, dtype=torch.int64)
    adam_step(cfg, expected, grad, torch.zeros_like(grad), torch.zeros_like(grad), first)
    loss = net.update(obs, actions, rewards, next_obs, terminal)
    torch.testing.assert_close(loss, loss_ref, rtol=0, atol=0)
    torch.testing.assert_close(net.params, expected, rtol=0, atol=0)
    assert net.adam_steps.tolist() == [1] * g
    # The first Adam step moves every parameter with a nonzero gradient by about lr.
    moved = (net.params - before).abs()[grad != 0]
    np.testing.assert_allclose(moved.numpy(), cfg.learning_rate, rtol=1e-2)


@pytest.mark.parametrize("rows", [[1], [0, 2]])
def test_update_of_some_rows_equals_update_of_those_learners_alone(rows):
    cfg = DQNConfig()
    gen = torch.Generator().manual_seed(6)
    init = init_params(SHAPE, gen, 3)
    some, alone = StackedDQN(cfg, SHAPE, init), StackedDQN(cfg, SHAPE, init[rows])
    idx = torch.tensor(rows)
    for _ in range(3):
        obs, actions, _ = batch(gen, len(rows), 32)
        rewards, next_obs = torch.randn(len(rows), 32, generator=gen), torch.rand(len(rows), 32, 9)
        terminal = torch.zeros(len(rows), 32)
        some.update(obs, actions, rewards, next_obs, terminal, rows=idx)
        alone.update(obs, actions, rewards, next_obs, terminal)
    for name in StackedDQN.STATE:
        assert torch.equal(getattr(some, name)[idx], getattr(alone, name)), name


def test_sync_target_of_some_rows_copies_only_those():
    """Runs at different step counts (a resumed run beside a fresh one) sync their targets apart."""
    gen = torch.Generator().manual_seed(7)
    net = StackedDQN(DQNConfig(), SHAPE, init_params(SHAPE, gen, 3))
    net.params += 1.0  # online nets moved away from their targets
    before = net.target.clone()
    net.sync_target(torch.tensor([1]))
    assert torch.equal(net.target[1], net.params[1])
    assert torch.equal(net.target[[0, 2]], before[[0, 2]])
    net.sync_target()
    assert torch.equal(net.target, net.params)


def test_adam_step_counts_are_exact_integers():
    """A float32 count would stop growing at 2^24 updates and freeze Adam's bias correction."""
    net = StackedDQN(DQNConfig(), SHAPE, init_params(SHAPE, torch.Generator().manual_seed(8), 2))
    assert net.adam_steps.dtype == torch.int64
    gen = torch.Generator().manual_seed(9)
    for _ in range(3):
        obs, actions, _ = batch(gen, 2, 32)
        net.update(obs, actions, torch.zeros(2, 32), obs, torch.zeros(2, 32))
    assert net.adam_steps.tolist() == [3, 3] and net.adam_steps.dtype == torch.int64


def test_relu_gradient_at_exactly_zero_is_zero_as_in_torch():
    """A hidden unit with pre-activation exactly 0 (zero input, zero bias) passes no gradient."""
    params = init_params(SHAPE, torch.Generator().manual_seed(10), 1)
    SHAPE.views(params)["b1"][0, :4] = 0.0  # units 0-3: pre = 0 for a zero observation
    obs = torch.zeros(1, 8, 9)
    actions, targets = torch.arange(8).remainder(6).unsqueeze(0), torch.full((1, 8), 50.0)
    _, grad = td_loss_and_gradient(SHAPE, params, obs, actions, targets)
    module = DuelingQ().load_flat(params[0])
    q = module(obs[0]).gather(1, actions[0][:, None])[:, 0]
    ((targets[0] - q) ** 2).mean().backward()
    assert (module.body.bias.grad[:4] == 0).all()
    torch.testing.assert_close(SHAPE.views(grad)["b1"][0], module.body.bias.grad, rtol=1e-5, atol=1e-7)
