"""Greedy team policies from trained networks.

- `load_policy(run_dir) -> TeamPolicy`: the team of one run
  (`OUT/n{N}_s{seed}`), agent i acting greedily on its own network i.
- `load_networks(run_dir) -> Networks`: the N trained networks of a run as
  stacked parameters [N, P], for assembling teams of another size M:
  `GreedyTeam(networks, members)` with `members` a sequence of M indices
  into 0..N-1 (repeats allowed: M > N gives some networks to two agents).

    nets = load_networks("runs/x/n4_s0")
    team = GreedyTeam(nets, [0, 1, 2, 3, 1])      # a team of 5 from 4 networks
    actions = team(obs, poses)                     # (B, 5) ints 0..5

A `TeamPolicy` is `(obs (B, D), poses (B, 3)) -> actions (B, M)`
(`agents.rollout`); these policies read only `obs`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from agents.dqn import NetShape, greedy_actions
from agents.rollout import TeamPolicy
from sim.kernel import agent_observation_size, with_agent_index
from sim.scenario import Scenario

NETWORKS_FILE = "networks.pt"
NETWORKS_KIND = "boxpush-networks"


@dataclass(frozen=True)
class Networks:
    """The N online networks of one trained run."""

    params: torch.Tensor  # [N, P] flat parameters, the layout of agents.dqn.NetShape
    shape: NetShape
    angle_encoding: str  # the observation the networks were trained on
    seed: int
    # sensor.observe_agent_index: each network reads the team's observation and its agent's index
    # in the team (sim.kernel.with_agent_index), so shape.obs_size is the team's plus one.
    agent_index: bool = False
    # (smallest, largest) team these networks were trained to play together (a pool of team
    # sizes: training.distill, training.marl); None: any size (the transfer study assembles them).
    team_sizes: tuple[int, int] | None = None

    def check_team_size(self, n_agents: int, where: str = "run_agents") -> None:
        """A ValueError naming `where` unless a team of n_agents is one these networks trained for."""
        if self.team_sizes is not None and not self.team_sizes[0] <= n_agents <= self.team_sizes[1]:
            low, high = self.team_sizes
            raise ValueError(f"{where}: expected a team size in {low}..{high}, the pool these networks "
                             f"were trained on, got {n_agents}")

    @property
    def team_obs_size(self) -> int:
        """The size of the team's observation (the env's) these networks act on."""
        return self.shape.obs_size - (1 if self.agent_index else 0)

    def observation_mismatch(self, scenario: Scenario, owner: str = "the networks") -> str | None:
        """Why these networks cannot act in `scenario` (its observation's size, angle encoding or
        agent index differ), naming both sides; None where they can."""
        size, angle, index = (agent_observation_size(scenario), scenario.sensor.angle_encoding,
                              scenario.sensor.observe_agent_index)
        if (self.shape.obs_size, self.angle_encoding, self.agent_index) == (size, angle, index):
            return None
        return (f"{scenario.name!r} observes {size} numbers (angle {angle}, agent index {index}), but "
                f"{owner} take {self.shape.obs_size} (angle {self.angle_encoding}, agent index "
                f"{self.agent_index})")

    @property
    def n_agents(self) -> int:
        return self.params.shape[0]

    def act(self, member: int, obs: np.ndarray) -> int:
        """The greedy action of network `member` on one agent's own observation (what the single
        env gives that agent: with sensor.observe_agent_index, its index included): a
        decentralized agent, reading nothing of the others."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape != (self.shape.obs_size,):
            raise ValueError(f"obs: expected one agent's observation of {self.shape.obs_size} numbers, "
                             f"got shape {x.shape}")
        if not 0 <= member < self.n_agents:
            raise ValueError(f"member: expected a network index in 0..{self.n_agents - 1}, got {member}")
        with torch.no_grad():
            action = greedy_actions(self.shape, self.params[member:member + 1],
                                    torch.from_numpy(x)[None, None])
        return int(action[0, 0])


def load_networks(run_dir: Path | str) -> Networks:
    """The final networks of `run_dir` (a directory holding networks.pt, or the file itself)."""
    path = Path(run_dir)
    path = path / NETWORKS_FILE if path.is_dir() else path
    if not path.exists():
        raise ValueError(f"run_dir: {path} does not exist; is the run finished?")
    try:
        data = torch.load(path, weights_only=True)
    except Exception as err:  # truncated or foreign file
        raise ValueError(f"networks {path}: cannot be read ({type(err).__name__}: {err})") from None
    if not isinstance(data, dict) or data.get("kind") != NETWORKS_KIND:
        raise ValueError(f"networks {path}: not a boxpush networks file")
    shape = NetShape(obs_size=data["obs_size"], hidden=data["hidden"], n_actions=data["n_actions"])
    params = data["params"]
    if params.shape != (data["n_agents"], shape.n_params):
        raise ValueError(f"networks {path}: params {tuple(params.shape)}, expected "
                         f"({data['n_agents']}, {shape.n_params})")
    sizes = data.get("team_sizes")
    return Networks(params, shape, data["angle_encoding"], data["seed"], bool(data.get("agent_index", False)),
                    None if sizes is None else (int(sizes[0]), int(sizes[1])))


class GreedyTeam:
    """M agents, member j acting greedily on network members[j] (ties: lowest action); networks
    trained with the agent index read j as member j's."""

    def __init__(self, networks: Networks, members: Sequence[int] | None = None) -> None:
        members = list(range(networks.n_agents)) if members is None else [int(m) for m in members]
        if not members or any(not 0 <= m < networks.n_agents for m in members):
            raise ValueError(f"members: expected indices in 0..{networks.n_agents - 1}, got {members}")
        networks.check_team_size(len(members), "members")
        self.networks = networks
        self.members = members
        self._params = networks.params[torch.tensor(members)].contiguous()

    @property
    def n_agents(self) -> int:
        return len(self.members)

    def __call__(self, obs: np.ndarray, poses: np.ndarray | None = None) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.networks.team_obs_size:
            raise ValueError(f"obs: expected (B, {self.networks.team_obs_size}), got {obs.shape}")
        x = np.broadcast_to(obs, (self.n_agents,) + obs.shape)
        if self.networks.agent_index:  # member j reads its index j
            x = with_agent_index(x, np.arange(self.n_agents)[:, None])
        x = torch.from_numpy(np.ascontiguousarray(x))
        with torch.no_grad():
            greedy = greedy_actions(self.networks.shape, self._params, x)  # [M, B]
        return greedy.T.numpy().astype(np.int64)


def load_policy(run_dir: Path | str) -> TeamPolicy:
    """The greedy team of one run, each agent on its own trained network."""
    return GreedyTeam(load_networks(run_dir))
