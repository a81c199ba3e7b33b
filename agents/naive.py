"""One agent's dueling Q-network as plain `nn.Module`s: the design of one network object per agent.

It is the reference the stacked learner (agents.dqn) is tested against and
the baseline bench/learner.py measures it against; training never uses it.
"""

from __future__ import annotations

import torch
from torch import nn

from agents.net_shape import NetShape


class DuelingQ(nn.Module):
    """9 -> 16 ReLU -> V (1) and A (6); Q = V + A - mean(A) [paper]."""

    def __init__(self, obs_size: int = 9, hidden: int = 16, n_actions: int = 6) -> None:
        super().__init__()
        self.body = nn.Linear(obs_size, hidden)
        self.head = nn.Linear(hidden, 1 + n_actions)

    def load_flat(self, row: torch.Tensor) -> DuelingQ:
        """Take one learner's flat parameters [P] in the agents.dqn layout (W stored (in, out),
        the transpose of nn.Linear.weight); returns self."""
        v = NetShape(self.body.in_features, self.body.out_features, self.head.out_features - 1).views(
            row.unsqueeze(0))
        with torch.no_grad():
            self.body.weight.copy_(v["w1"][0].T)
            self.body.bias.copy_(v["b1"][0])
            self.head.weight.copy_(v["w2"][0].T)
            self.head.bias.copy_(v["b2"][0])
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.head(torch.relu(self.body(x)))
        adv = out[:, 1:]
        return out[:, :1] + adv - adv.mean(-1, keepdim=True)
