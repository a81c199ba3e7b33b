"""The Q-network's sizes and flat parameter layout, and which learners the fused kernel computes.

`NetShape` lives here, apart from the torch code of agents.dqn and the Numba
code of agents.numba_update, so both import it and neither imports the other
(agents.dqn loads agents.numba_update only when a learner uses the kernel).
Nothing here imports torch or numba: training.config resolves the update
kernel of a config with `resolve_update_kernel` and `boxpush --help` stays quick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sim.regions import N_ACTIONS

if TYPE_CHECKING:
    import torch

    from agents.dqn_config import DQNConfig


@dataclass(frozen=True)
class NetShape:
    """Sizes of one Q-network and where each tensor sits in its flat parameter row."""

    obs_size: int = 9
    hidden: int = 16
    n_actions: int = N_ACTIONS

    @property
    def n_out(self) -> int:
        return 1 + self.n_actions  # V and the advantages

    @property
    def offsets(self) -> dict[str, tuple[int, tuple[int, ...]]]:
        d, h, o = self.obs_size, self.hidden, self.n_out
        out, start = {}, 0
        for name, shape in (("w1", (d, h)), ("b1", (h,)), ("w2", (h, o)), ("b2", (o,))):
            out[name] = (start, shape)
            start += math.prod(shape)
        return out

    @property
    def n_params(self) -> int:
        start, shape = self.offsets["b2"]
        return start + math.prod(shape)

    def views(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Views [G, *shape] of each tensor inside flat [G, P] parameters (no copy)."""
        g = flat.shape[0]
        return {name: flat[:, s:s + math.prod(shape)].view(g, *shape)
                for name, (s, shape) in self.offsets.items()}


# The hidden size agents.numba_update's kernel is compiled for (a literal there), of a dueling
# network of N_ACTIONS advantages; its number of inputs is free.
FUSED_HIDDEN = 16


def fused_kernel_refusal(config: DQNConfig, shape: NetShape) -> str | None:
    """Why the fused kernel (update_kernel "numba") does not compute this learner, naming the
    setting; None where it does: eq. (3)'s max target, FUSED_HIDDEN hidden units and N_ACTIONS
    actions, any number of inputs, one network per agent or tied groups (parameter sharing)."""
    if config.double_dqn:
        return ("dqn.update_kernel: 'numba' computes eq. (3)'s max target only, got double_dqn true; "
                "use update_kernel 'torch' or 'auto'")
    if shape.hidden != FUSED_HIDDEN or shape.n_actions != N_ACTIONS:
        return (f"dqn.update_kernel: 'numba' is compiled for the paper's network of {FUSED_HIDDEN} hidden "
                f"units and {N_ACTIONS} actions, got {shape}; use update_kernel 'torch' or 'auto'")
    return None


def resolve_update_kernel(config: DQNConfig, shape: NetShape) -> str:
    """The update kernel a learner runs: "auto" is "numba" where `fused_kernel_refusal` finds
    nothing and "torch" otherwise; "torch" stays "torch"; "numba" it cannot compute is a
    ValueError naming the setting."""
    if config.update_kernel == "torch":
        return "torch"
    refusal = fused_kernel_refusal(config, shape)
    if config.update_kernel == "auto":
        return "torch" if refusal else "numba"
    if refusal:
        raise ValueError(refusal)
    return "numba"
