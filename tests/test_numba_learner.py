"""update_kernel "numba" (agents.numba_update's fused kernel) against the torch update.

The two sum in different orders, so they agree to rounding, not to the bit;
ATOL (in agents.numba_update) says how close, and why that still catches a
wrong term. A run trained with the kernel is bit-reproducible on its own, and
config.json records the kernel, so a resume with the other is refused. The
kernel is the default (update_kernel "auto") wherever it computes the learner
(since 0.1.2); a config.json without update_kernel is a torch run.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.dqn import DQNConfig, NetShape, StackedDQN, init_params
from training.config import TrainConfig
from training.rundir import check_run_config

ROOT = Path(__file__).resolve().parents[1]
HAS_NUMBA = importlib.util.find_spec("numba") is not None
needs_numba = pytest.mark.skipif(not HAS_NUMBA, reason="numba, a dependency, is not installed")
BENCH = Path(__file__).resolve().parents[1] / "bench" / "numba_learner.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("numba_learner", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@needs_numba
@pytest.mark.parametrize(("rows", "reward_scale"), [(None, 1.0), (torch.tensor([0, 3, 4, 9, 11]), 1.0),
                                                    (None, 300.0)])
def test_fused_update_matches_torch_after_20_updates(bench, rows, reward_scale):
    """reward_scale 300: rewards of the task's size (a collision is -900 x 0.1, a push about
    15), so TD errors in the hundreds, as late in a run."""
    from agents.numba_update import ATOL

    setup = bench.Setup(12)
    by_torch, by_numba = setup.net(), setup.net("numba")
    for step in range(20):
        obs, actions, rewards, next_obs, terminal = setup.minibatch()
        batch = (obs, actions, rewards * reward_scale, next_obs, terminal)
        if rows is not None:  # some learners only (e.g. runs still filling their memory)
            batch = tuple(x[rows] for x in batch)
        loss_torch, loss_numba = by_torch.update(*batch, rows=rows), by_numba.update(*batch, rows=rows)
        torch.testing.assert_close(loss_numba, loss_torch, rtol=1e-5, atol=1e-6)
        if (step + 1) % setup.config.target_update_every == 0:  # eq. (3)'s target net moves too
            by_torch.sync_target()
            by_numba.sync_target()
    assert torch.equal(by_numba.adam_steps, by_torch.adam_steps)
    assert not torch.equal(by_numba.params, setup.init)  # it did learn
    if rows is not None:  # the others are left exactly as they were
        others = torch.tensor([g for g in range(12) if g not in rows.tolist()])
        assert torch.equal(by_numba.params[others], setup.init[others])
        assert (by_numba.adam_steps[others] == 0).all() and (by_numba.adam_steps[rows] == 20).all()
    for name in ("params", "exp_avg", "target"):
        torch.testing.assert_close(getattr(by_numba, name), getattr(by_torch, name),
                                   rtol=0.0, atol=ATOL, msg=name)
    torch.testing.assert_close(by_numba.exp_avg_sq, by_torch.exp_avg_sq, rtol=1e-4, atol=1e-9)


@needs_numba
@pytest.mark.parametrize(("change", "match"), [({"double_dqn": True}, "double_dqn"),
                                               ({"hidden": 8}, "network of 16 hidden units")])
def test_the_kernel_refuses_what_it_does_not_compute(change, match):
    config = DQNConfig(**change)
    shape = NetShape(hidden=config.hidden)
    with pytest.raises(ValueError, match=f"update_kernel.*{match}"):
        StackedDQN(replace(config, update_kernel="numba"), shape,
                   init_params(shape, torch.Generator().manual_seed(0), 4))


@pytest.mark.parametrize(("change", "name"), [({"double_dqn": True}, "dqn.double_dqn"),
                                             ({"hidden": 32}, "dqn.hidden")])
def test_a_config_the_kernel_cannot_train_is_refused_naming_the_field(change, name):
    with pytest.raises(ValueError, match=f"update_kernel.*{name}"):
        TrainConfig(dqn=DQNConfig(update_kernel="numba", **change))
    with pytest.raises(ValueError, match="dqn.update_kernel: expected one of"):
        DQNConfig(update_kernel="cuda")


@pytest.mark.parametrize("name", ["adam_beta1", "adam_beta2"])
def test_an_adam_beta_of_one_is_refused_naming_the_field(name):
    # At beta 1 a bias correction 1 - beta^t is 0: torch.optim.Adam refuses it, and the fused
    # kernel, compiled with IEEE division (error_model "numpy"), would step by inf.
    with pytest.raises(ValueError, match=rf"dqn.{name}: expected a value in \[0, 1\), got 1.0"):
        DQNConfig(**{name: 1.0})
    assert getattr(DQNConfig(**{name: 0.0}), name) == 0.0


@needs_numba
def test_a_numba_run_repeats_bit_for_bit_and_records_its_kernel(tmp_path):
    from agents.policy import load_networks
    from training.rundir import read_run_config
    from training.trainer import train_runs

    config = TrainConfig(agents=3, episodes=12, dqn=DQNConfig(update_kernel="numba"))
    runs = {name: tmp_path / name / "n3_s0" for name in ("a", "b", "c")}
    first = train_runs(config, [0], tmp_path / "a", progress=False)[0]
    again = train_runs(config, [0], tmp_path / "b", progress=False)[0]
    assert torch.equal(load_networks(runs["a"]).params, load_networks(runs["b"]).params)
    assert all(np.array_equal(first.metrics[k], again.metrics[k]) for k in first.metrics)
    assert read_run_config(runs["a"] / "config.json")["config"]["dqn"]["update_kernel"] == "numba"
    torch_config = replace(config, dqn=DQNConfig(update_kernel="torch"))
    train_runs(torch_config, [0], tmp_path / "c", progress=False)
    assert "update_kernel" not in read_run_config(runs["c"] / "config.json")["config"]["dqn"]
    by_numba, by_torch = load_networks(runs["a"]).params, load_networks(runs["c"]).params
    assert not torch.equal(by_numba, by_torch)  # another sum order: another run
    assert (by_numba - by_torch).abs().max() < 0.05  # but a close one after 12 episodes
    with pytest.raises(ValueError, match="update_kernel"):  # a resume with the other kernel
        train_runs(replace(torch_config, episodes=20), [0], tmp_path / "a", progress=False, resume=True)
    default = replace(config, dqn=DQNConfig())  # auto: the fused kernel, the same run as "numba"
    assert default.learning_dict() == config.learning_dict()
    resumed = train_runs(default, [0], tmp_path / "b", progress=False, resume=True)[0]  # finished: read back
    assert all(np.array_equal(resumed.metrics[k], again.metrics[k]) for k in again.metrics)


@needs_numba
def test_the_kernels_greedy_actions_are_torchs_away_from_ties():
    """StackedDQN.greedy with the kernel: torch's argmax wherever the two best Q values differ by
    more than rounding, and the lowest action of an exact tie (a zero head: all Q equal)."""
    from agents.dqn import greedy_actions, q_values

    shape = NetShape()
    params = init_params(shape, torch.Generator().manual_seed(1), 200) * 3.0
    obs = torch.from_numpy(np.random.default_rng(1).random((200, 5, shape.obs_size), dtype=np.float32))
    net = StackedDQN(DQNConfig(update_kernel="numba"), shape, params)
    by_kernel, by_torch = net.greedy(obs), greedy_actions(shape, params, obs)
    top2 = q_values(shape, params, obs).topk(2, dim=-1).values
    clear = (top2[..., 0] - top2[..., 1]) > 1e-4
    assert clear.float().mean() > 0.99 and torch.equal(by_kernel[clear], by_torch[clear])
    head = shape.offsets["w2"][0]
    flat = params.clone()
    flat[:, head:] = 0.0  # W2 and b2 zero: every Q is 0, a tie of all six actions
    assert (StackedDQN(DQNConfig(update_kernel="numba"), shape, flat).greedy(obs) == 0).all()


@needs_numba
def test_the_kernel_stores_subnormal_adam_moments_as_zero(bench):
    """A dead hidden unit (its pre-activation below 0 for every input) has zero gradients; Adam's
    moments of its parameters decay geometrically into the subnormal range, which the kernel
    stores as 0 (flush to zero, for speed) where torch keeps the subnormal value. The step
    either way is below 1e-30, so the parameters still agree with torch's."""
    from agents.numba_update import ATOL

    setup = bench.Setup(6)
    w1, b1 = setup.shape.offsets["w1"][0], setup.shape.offsets["b1"][0]
    hidden = setup.shape.hidden
    dead = [w1 + i * hidden for i in range(setup.shape.obs_size)] + [b1]  # unit 0's W1 column and bias
    init = setup.init.clone()
    init[:, dead[:-1]] = -1.0  # observations are >= 0, so unit 0's pre-activation is < 0 ...
    init[:, dead[-1]] = -10.0  # ... always
    nets = []
    for kernel in ("torch", "numba"):
        net = StackedDQN(replace(setup.config, update_kernel=kernel), setup.shape, init)
        net.exp_avg[:, dead] = 1e-39  # subnormal float32 moments
        net.exp_avg_sq[:, dead] = 1e-39
        nets.append(net)
    batch = setup.minibatch()
    for net in nets:
        net.update(*batch)
    by_torch, by_numba = nets
    assert (by_torch.exp_avg[:, dead] > 0).all() and (by_torch.exp_avg_sq[:, dead] > 0).all()
    assert (by_numba.exp_avg[:, dead] == 0).all() and (by_numba.exp_avg_sq[:, dead] == 0).all()
    torch.testing.assert_close(by_numba.params, by_torch.params, rtol=0.0, atol=ATOL)
    live = [k for k in range(setup.shape.n_params) if k not in dead]
    assert (by_numba.exp_avg_sq[:, live] > np.finfo(np.float32).tiny).any()  # the others are kept


def tied_pair(obs_size: int = 9):
    """Torch and kernel stacks of 3 tied groups of 4 (parameter sharing), from the same start."""
    shape = NetShape(obs_size=obs_size)
    init = init_params(shape, torch.Generator().manual_seed(2), 3).repeat_interleave(4, dim=0)
    return [StackedDQN(DQNConfig(update_kernel=kernel), shape, init, tied=4) for kernel in ("torch", "numba")]


def assert_close_nets(by_numba: StackedDQN, by_torch: StackedDQN) -> None:
    from agents.numba_update import ATOL

    assert torch.equal(by_numba.adam_steps, by_torch.adam_steps)
    for name in ("params", "exp_avg", "target"):
        torch.testing.assert_close(getattr(by_numba, name), getattr(by_torch, name), rtol=0.0, atol=ATOL,
                                   msg=name)
    torch.testing.assert_close(by_numba.exp_avg_sq, by_torch.exp_avg_sq, rtol=1e-4, atol=1e-9)


@needs_numba
@pytest.mark.parametrize("rows", [None, torch.tensor([0, 2, 3, 8, 9, 10, 11])])
def test_a_tied_groups_kernel_step_is_torchs_mean_gradient_step(bench, rows):
    """Parameter sharing: each group of 4 takes one step with the mean of its learners'
    gradients (rows: a team pool's members who played, the mean over those), and every row of
    the group holds the result; groups without a picked learner are left as they were."""
    setup = bench.Setup(12)
    by_torch, by_numba = tied_pair()
    start = by_numba.params.clone()
    for step in range(20):
        batch = setup.minibatch()
        if rows is not None:
            batch = tuple(x[rows] for x in batch)
        torch.testing.assert_close(by_numba.update(*batch, rows=rows), by_torch.update(*batch, rows=rows),
                                   rtol=1e-5, atol=1e-6)
        if (step + 1) % 5 == 0:
            by_torch.sync_target()
            by_numba.sync_target()
    assert_close_nets(by_numba, by_torch)
    groups = by_numba.params.view(3, 4, -1)
    assert torch.equal(groups, groups[:, :1].expand_as(groups))  # each group is one network
    if rows is not None:  # group 1 (rows 4-7) had no picked learner
        assert torch.equal(by_numba.params[4:8], start[4:8]) and (by_numba.adam_steps[4:8] == 0).all()
    assert not torch.equal(by_numba.params[:4], start[:4])
    with pytest.raises(ValueError, match="rows: expected ascending"):
        by_numba.update(*tuple(x[[3, 1]] for x in setup.minibatch()), rows=torch.tensor([3, 1]))


@needs_numba
def test_the_kernel_reads_the_agents_index_as_torch_does(bench):
    """sensor.observe_agent_index: each network reads the team's 9 observations and its agent's
    index; the kernel reads the index as a tenth input, torch appends it to s and s'."""
    setup = bench.Setup(12)
    by_torch, by_numba = tied_pair(obs_size=10)
    runs = np.repeat(np.arange(setup.n_runs), setup.n_agents)
    agents = np.tile(np.arange(setup.n_agents), setup.n_runs)
    for _ in range(10):
        idx = setup.rng.integers(0, setup.config.buffer_size, (12, setup.config.batch_size))
        losses = [net.update_from_replay(setup.replay, runs, agents, idx, agent_index=agents)
                  for net in (by_torch, by_numba)]
        torch.testing.assert_close(losses[1], losses[0], rtol=1e-5, atol=1e-6)
    assert_close_nets(by_numba, by_torch)
    read, zero = tied_pair(obs_size=10)[1], tied_pair(obs_size=10)[1]  # the index is an input
    read.update_from_replay(setup.replay, runs, agents, idx, agent_index=agents)
    zero.update_from_replay(setup.replay, runs, agents, idx, agent_index=np.zeros(12, dtype=np.int64))
    assert not torch.equal(read.params, zero.params)
    with pytest.raises(ValueError, match="agent_index: a network of 10 inputs reads 9 observations"):
        read.update_from_replay(setup.replay, runs, agents, idx)


# --- the default kernel (since 0.1.2) --------------------------------------------------------

def test_a_fresh_config_trains_with_the_fused_kernel_and_records_it():
    config = TrainConfig()
    assert config.dqn.update_kernel == "auto"
    assert config.resolved_dqn().update_kernel == "numba"
    assert config.learning_dict()["dqn"]["update_kernel"] == "numba"
    shape = NetShape()
    assert StackedDQN(DQNConfig(), shape, init_params(shape, torch.Generator(), 2)).kernel == "numba"


@pytest.mark.parametrize("change", [{"parameter_sharing": True}, {"scenario": "angle_sincos"},
                                    {"scenario": "observe_velocity"}, {"team_pool_min": 2}])
def test_auto_is_the_kernel_for_shared_networks_and_other_inputs(change):
    """The kernel's input width is free and it takes a tied group's step: the learner readings
    of the scaling study train with it by default, and config.json records it."""
    config = TrainConfig(**change)
    assert config.resolved_dqn().update_kernel == "numba"
    assert config.learning_dict()["dqn"]["update_kernel"] == "numba"


@pytest.mark.parametrize("change", [{"dqn": DQNConfig(double_dqn=True)}, {"dqn": DQNConfig(hidden=8)}])
def test_auto_is_torch_where_the_kernel_does_not_compute_the_learner(change):
    """The declared rule (agents.net_shape.resolve_update_kernel): torch for the settings the
    kernel does not compute; config.json then leaves update_kernel out, as every torch run."""
    config = TrainConfig(**change)
    assert config.resolved_dqn().update_kernel == "torch"
    assert "update_kernel" not in config.learning_dict()["dqn"]


@pytest.mark.parametrize(("shape", "tied", "kernel"), [(NetShape(), 1, "numba"), (NetShape(), 2, "numba"),
                                                       (NetShape(hidden=8), 1, "torch"),
                                                       (NetShape(obs_size=10), 1, "numba")])
def test_a_learner_on_auto_takes_the_kernel_the_rule_gives(shape, tied, kernel):
    net = StackedDQN(DQNConfig(), shape, init_params(shape, torch.Generator().manual_seed(0), 4), tied=tied)
    assert net.kernel == kernel and (net._kernel is not None) == (kernel == "numba")


def test_a_committed_run_reads_as_a_torch_run(tmp_path):
    """Every config.json committed before the fused default leaves update_kernel out: each reads
    back as torch and reads back the same again in the new form (the scenario's table); the
    authors' reading and the factor study's runs, trained after it, record the fused kernel they
    resolved to; a new default run is another run, refused with the way on (--update-kernel torch)."""
    files = [*sorted(ROOT.glob("assets/pretrained/**/config.json")),
             *sorted(ROOT.glob("docs/results/**/config.json"))]
    assert len(files) > 100
    for path in files:
        data = json.loads(path.read_text())
        # Runs trained after the fused default resolve the kernel: numba where it computes the
        # learner (recorded), torch where it does not (the scaling study's shared networks: left
        # out, torch being what a config without the field reads as).
        config = TrainConfig.from_dict(data["config"])
        after = "authors_2019" in path.parts or "authors_factors" in path.parts or "scaling" in path.parts
        # Shared networks trained before the kernel computed them (16 Dec) resolved to torch.
        shared_before = (config.parameter_sharing and "sharing_and_pool" in path.parts
                         and "paper" in path.parts)
        fused = after and not config.fused_kernel_misfits() and not shared_before
        assert ("update_kernel" in data["config"]["dqn"]) == fused, path
        assert config.dqn.update_kernel == ("numba" if fused else "torch"), path
        assert TrainConfig.from_dict(config.learning_dict()) == config, path
    path = ROOT / "assets/pretrained/kinematic/n3_s0/config.json"
    check_run_config(path, TrainConfig(agents=3, dqn=DQNConfig(update_kernel="torch")), 0)
    with pytest.raises(ValueError, match="update_kernel.*--update-kernel torch"):
        check_run_config(path, TrainConfig(agents=3), 0)
