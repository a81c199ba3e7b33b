"""bench/numba_learner.py's fused Numba update against StackedDQN.update (torch), issue 12.

The two sum in different orders, so they agree to rounding, not to the bit;
ATOL (in the bench) says how close, and why that still catches a wrong term.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("numba")

from agents.dqn import DQNConfig, NetShape, StackedDQN, init_params  # noqa: E402

BENCH = Path(__file__).resolve().parents[1] / "bench" / "numba_learner.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("numba_learner", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # Numba's cache looks the module up by name
    spec.loader.exec_module(module)
    return module


def test_fused_update_matches_torch_after_20_updates(bench):
    setup = bench.Setup(12)
    by_torch, by_numba = setup.net(), setup.net()
    for step in range(20):
        batch = setup.minibatch()
        loss_torch, loss_numba = by_torch.update(*batch), bench.numba_update(by_numba, *batch)
        torch.testing.assert_close(loss_numba, loss_torch, rtol=1e-5, atol=1e-6)
        if (step + 1) % setup.config.target_update_every == 0:  # eq. (3)'s target net moves too
            by_torch.sync_target()
            by_numba.sync_target()
    assert torch.equal(by_numba.adam_steps, by_torch.adam_steps)
    assert not torch.equal(by_numba.params, setup.init)  # it did learn
    for name in ("params", "exp_avg", "target"):
        torch.testing.assert_close(getattr(by_numba, name), getattr(by_torch, name),
                                   rtol=0.0, atol=bench.ATOL, msg=name)
    torch.testing.assert_close(by_numba.exp_avg_sq, by_torch.exp_avg_sq, rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize("change", [{"double_dqn": True}, {"hidden": 8}, {"tied": 2}])
def test_fused_update_refuses_what_it_does_not_compute(bench, change):
    config = DQNConfig(**{k: v for k, v in change.items() if k != "tied"})
    shape = NetShape(hidden=config.hidden)
    net = StackedDQN(config, shape, init_params(shape, torch.Generator().manual_seed(0), 4),
                     tied=change.get("tied", 1))
    with pytest.raises(ValueError, match="fused_update"):
        bench.kernel_args(net, (), None)
