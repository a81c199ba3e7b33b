"""The TorchRL recipes of the scaling study: value factorization (VDN, QMIX) and MAPPO, over the
team pool 2-12, centralized training and decentralized execution (the interop extra).

A run trains 12 agents' networks in `boxes` boxes whose team sizes cycle through the pool (the
batched env's `team_sizes`: box b pushes with its first 2 + b % 11 agent slots). Each episode
every box deals its networks to its slots anew (a permutation per box), so that every network
learns every index and team size, as the study's evaluation draws any m of the 12 for a team
of m. Agent tensors are padded to 12 with a mask ("agents", "mask"), the layout TorchRL's
PettingZoo wrapper uses (../shared/TORCHRL_NOTES.md). Each network reads its own input: the
team's observation (the 9-number state, the team size, sensor.observe_pose) and its slot's index.

- vdn / qmix: per-agent Q-networks (torchrl.modules.MultiAgentMLP, one set of parameters per
  agent), a mixer (VDNMixer: the sum; QMixer: a monotonic mixing net conditioned on the state)
  behind a mask that zeroes the padded agents' values before mixing, QMixerLoss with TD(0)
  targets through the target networks (SoftUpdate), epsilon-greedy exploration, a replay of the
  team's transitions; truncated episodes bootstrap from the observation they ended on.
- mappo: one actor shared by the agents on their own inputs (torchrl.modules.MLP, Categorical),
  a centralized critic that reads the state (the team's observation), ClipPPOLoss with
  MultiAgentGAE advantages masked to the playing agents and normalized over them.

A finished run is written as a boxpush networks file (agents.policy): Q-network k as network k,
the shared actor as 12 copies, each with a zero state value and its outputs as the advantages,
so its greedy action (argmax) is the network's, and the run plays through `boxpush evaluate`,
`render` and the study's cells like a trained DQN run.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.distributions import Categorical

from agents.dqn import NetShape
from sim.atomic import write_text
from sim.batched import BatchedBoxPushing
from sim.kernel import agent_observation_size, observation_size, with_agent_index
from sim.regions import N_ACTIONS
from sim.scenario import Scenario
from training.config import settings_table
from training.distill import check_world
from training.rundir import write_networks
from training.sweep import train_seed_runs

ALGORITHMS = ("vdn", "qmix", "mappo")
POOL = tuple(range(2, 13))
SLOTS = 12
FIRST_EPISODE = 10**6  # the training layouts' first episode index: none of the evaluation's
MARL_FILE = "marl.json"  # the settings and each logged stretch's success


@dataclass(frozen=True)
class MarlSettings:
    """A TorchRL run's settings (a scaling recipe's `settings` table)."""

    algorithm: str = "vdn"
    box_steps: int = 65_536  # steps of every box together (the env's batch steps x boxes)
    boxes: int = 22  # two boxes per team size 2-12
    hidden: int = 64
    lr: float = 5e-4
    gamma: float = 0.99
    # vdn / qmix
    buffer: int = 50_000  # team transitions kept
    batch: int = 256
    epsilon_fraction: float = 0.5  # of the run over which epsilon falls from 1 to epsilon_end
    epsilon_end: float = 0.05
    tau: float = 0.005  # the target networks' soft update
    mixing_embed: int = 32  # QMixer's hidden size
    # mappo
    n_steps: int = 64  # rollout length per box
    epochs: int = 4
    minibatches: int = 4
    clip: float = 0.2
    entropy: float = 0.01
    lmbda: float = 0.95

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"marl settings: algorithm: expected one of {ALGORITHMS}, "
                             f"got {self.algorithm!r}")
        for name in ("box_steps", "boxes", "hidden", "buffer", "batch", "mixing_embed", "n_steps", "epochs",
                     "minibatches"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"marl settings: {name}: expected an integer >= 1, got {value!r}")
        for name, low, high in (("lr", 0.0, 1.0), ("gamma", 0.0, 1.0), ("epsilon_fraction", 0.0, 1.0),
                                ("epsilon_end", 0.0, 1.0), ("tau", 0.0, 1.0), ("clip", 0.0, 1.0),
                                ("entropy", 0.0, 1.0), ("lmbda", 0.0, 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ValueError(f"marl settings: {name}: expected a number in [{low}, {high}], "
                                 f"got {value!r}")


def marl_settings(settings: dict, where: str) -> MarlSettings:
    """MarlSettings from a settings table; a ValueError naming `where` and the key."""
    return settings_table(MarlSettings, settings, where)


class PoolBoxes:
    """`boxes` boxes of the pool's team sizes, each dealing its 12 networks to its slots per episode.

    Tensors are in network order: row k of a box is network k, playing slot slot_of[b, k]
    (index slot_of / 12), active where that slot pushes (slot < the box's team size)."""

    def __init__(self, scenario: Scenario, boxes: int, seed: int) -> None:
        self.sizes = np.array([POOL[b % len(POOL)] for b in range(boxes)])
        self.env = BatchedBoxPushing(boxes, SLOTS, scenario=scenario, team_sizes=self.sizes)
        self.rng = np.random.default_rng([seed, 11])
        self.slot_of = np.stack([self.rng.permutation(SLOTS) for _ in range(boxes)])
        self.obs = self.env.reset(layout_seeds=seed, episodes=FIRST_EPISODE + np.arange(boxes))

    def inputs(self, team_obs: np.ndarray, slot_of: np.ndarray) -> torch.Tensor:
        """[B, 12, D + 1] each network's own input: the team's observation and its slot's index."""
        stacked = np.broadcast_to(team_obs[:, None, :], (len(team_obs), SLOTS, team_obs.shape[1]))
        return torch.from_numpy(np.ascontiguousarray(with_agent_index(stacked, slot_of)))

    def mask(self, slot_of: np.ndarray) -> torch.Tensor:
        """[B, 12] bool: the networks whose slot pushes."""
        return torch.from_numpy(slot_of < self.sizes[:, None])

    def step(self, network_actions: np.ndarray):
        """Step with each network's action (B, 12); returns (the step, the slots the step was taken
        with), and deals new slots to the boxes whose episode ended."""
        actions = np.empty_like(network_actions)
        np.put_along_axis(actions, self.slot_of, network_actions, axis=1)
        out = self.env.step(actions)
        before = self.slot_of.copy()
        for b in np.flatnonzero(out.terminated | out.truncated):
            self.slot_of[b] = self.rng.permutation(SLOTS)
        self.obs = out.obs
        return out, before


def _q_learner(settings: MarlSettings, obs_size: int, state_size: int):
    """(the agents' Q-networks with their greedy QValueModule, the MultiAgentMLP inside it, QMixerLoss,
    its SoftUpdate)."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MultiAgentMLP, QMixer, QValueModule, SafeSequential, VDNMixer
    from torchrl.objectives import SoftUpdate, ValueEstimators
    from torchrl.objectives.multiagent import QMixerLoss

    net = MultiAgentMLP(obs_size, N_ACTIONS, SLOTS, centralized=False, share_params=False, device="cpu",
                        depth=1, num_cells=settings.hidden, activation_class=nn.ReLU)
    qnet = SafeSequential(
        TensorDictModule(net, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")]),
        QValueModule(action_value_key=("agents", "action_value"), action_space="categorical",
                     out_keys=[("agents", "action"), ("agents", "action_value"),
                               ("agents", "chosen_action_value")]))
    if settings.algorithm == "vdn":
        mixer = VDNMixer(n_agents=SLOTS, device="cpu")
    else:
        mixer = QMixer(state_shape=(state_size,), mixing_embed_dim=settings.mixing_embed, n_agents=SLOTS,
                       device="cpu")
    masked = TensorDictModule(MaskedMixer(mixer),
                              in_keys=[("agents", "chosen_action_value"), "state", ("agents", "mask")],
                              out_keys=["chosen_action_value"])
    loss = QMixerLoss(qnet, masked, delay_value=True, action_space="categorical")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=settings.gamma)
    return qnet, net, loss, SoftUpdate(loss, tau=settings.tau)


class MaskedMixer(nn.Module):
    """A TorchRL mixer over 12 agent slots with the padded ones' values zeroed: VDN's sum drops
    them, and QMixer, linear in the values before its ELU, too (../shared/TORCHRL_NOTES.md)."""

    def __init__(self, mixer: nn.Module) -> None:
        super().__init__()
        self.mixer = mixer

    def forward(self, values: torch.Tensor, state: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        values = values * mask.unsqueeze(-1).to(values.dtype)
        return self.mixer(values, state) if self.mixer.needs_state else self.mixer(values)


def _transitions(rows: dict, index: torch.Tensor):
    """The TensorDict of replay rows `index` in the keys QMixerLoss reads."""
    from tensordict import TensorDict

    b = len(index)
    pick = {k: v[index] for k, v in rows.items()}
    return TensorDict({
        "agents": TensorDict({"observation": pick["obs"], "action": pick["action"], "mask": pick["mask"]},
                             [b, SLOTS]),
        "state": pick["state"],
        "next": TensorDict({
            "agents": TensorDict({"observation": pick["next_obs"], "mask": pick["next_mask"]}, [b, SLOTS]),
            "state": pick["next_state"], "reward": pick["reward"], "done": pick["terminated"],
            "terminated": pick["terminated"]}, [b]),
    }, [b])


def _start(settings: MarlSettings, scenario: Scenario, seed: int) -> tuple[PoolBoxes, int, int]:
    """A run's boxes, seeded torch (the networks draw their first weights from it), and the sizes
    of an agent's input and of the state."""
    torch.manual_seed(seed)
    boxes = PoolBoxes(scenario, settings.boxes, seed)
    return boxes, agent_observation_size(scenario), observation_size(scenario)


def team_transitions(boxes: PoolBoxes, x: torch.Tensor, actions: np.ndarray, mask: torch.Tensor,
                     state: torch.Tensor):
    """Step the boxes with each network's action; (the step, its team transitions (s, a, r, s')
    in the replay's keys). s' is the observation the step reached (`final_obs`, not the next
    episode's first where one ended), read with the slots the step was taken in."""
    out, slots = boxes.step(actions)
    return out, {
        "obs": x, "action": torch.from_numpy(actions), "mask": mask, "state": state,
        "next_obs": boxes.inputs(out.final_obs, slots), "next_mask": mask,
        "next_state": torch.from_numpy(out.final_obs.copy()),
        "reward": torch.from_numpy(out.reward.astype(np.float32))[:, None],
        "terminated": torch.from_numpy(out.terminated)[:, None]}


def train_value_factorization(settings: MarlSettings, scenario: Scenario, seed: int):
    """VDN or QMIX for `settings.box_steps` box steps; (the Q-networks' MultiAgentMLP, the record)."""
    from tensordict import TensorDict

    boxes, d, s = _start(settings, scenario, seed)
    qnet, net, loss, updater = _q_learner(settings, d, s)
    optimizer = torch.optim.Adam(loss.parameters(), lr=settings.lr)
    cap = settings.buffer
    rows = {"obs": torch.zeros(cap, SLOTS, d), "action": torch.zeros(cap, SLOTS, dtype=torch.long),
            "mask": torch.zeros(cap, SLOTS, dtype=torch.bool), "state": torch.zeros(cap, s),
            "next_obs": torch.zeros(cap, SLOTS, d), "next_mask": torch.zeros(cap, SLOTS, dtype=torch.bool),
            "next_state": torch.zeros(cap, s), "reward": torch.zeros(cap, 1),
            "terminated": torch.zeros(cap, 1, dtype=torch.bool)}
    gen = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng([seed, 13])
    steps = settings.box_steps // settings.boxes
    written, record = 0, {"settings": asdict(settings), "seed": seed, "log": []}
    successes = ended = 0
    for t in range(steps):
        epsilon = max(settings.epsilon_end, 1.0 - t / max(1.0, settings.epsilon_fraction * steps))
        x = boxes.inputs(boxes.obs, boxes.slot_of)
        state = torch.from_numpy(boxes.obs.copy())
        mask = boxes.mask(boxes.slot_of)
        with torch.no_grad():
            greedy = qnet(TensorDict({"agents": TensorDict({"observation": x}, [len(x), SLOTS])},
                                     [len(x)]))["agents", "action"].numpy()
        explore = rng.random(greedy.shape) < epsilon
        actions = np.where(explore, rng.integers(0, N_ACTIONS, size=greedy.shape), greedy)
        out, step = team_transitions(boxes, x, actions, mask, state)
        successes += int(out.success.sum())
        ended += int((out.terminated | out.truncated).sum())
        index = torch.from_numpy((written + np.arange(len(x))) % cap)
        for key, value in step.items():
            rows[key][index] = value
        written += len(x)
        if written >= settings.batch:
            sample = torch.randint(0, min(written, cap), (settings.batch,), generator=gen)
            value = loss(_transitions(rows, sample))["loss"]
            optimizer.zero_grad()
            value.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 10.0)
            optimizer.step()
            updater.step()
        if (t + 1) % max(1, steps // 8) == 0:
            entry = {"box_steps": (t + 1) * settings.boxes, "episodes": ended,
                     "success": round(successes / max(ended, 1), 4), "epsilon": round(epsilon, 3)}
            record["log"].append(entry)
            successes = ended = 0
    return net, record


def _ppo_learner(settings: MarlSettings, obs_size: int, state_size: int):
    """(the shared actor, its ProbabilisticActor, ClipPPOLoss with MultiAgentGAE masked to the
    playing agents)."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value.advantages import MultiAgentGAE

    actor_net = MLP(in_features=obs_size, out_features=N_ACTIONS, depth=1, num_cells=settings.hidden,
                    activation_class=nn.ReLU)
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[("agents", "observation")], out_keys=[("agents", "logits")]),
        in_keys=[("agents", "logits")], out_keys=[("agents", "action")], distribution_class=Categorical,
        return_log_prob=True, log_prob_key=("agents", "action_log_prob"))
    critic = TensorDictModule(CentralCritic(state_size, settings.hidden), in_keys=["state"],
                              out_keys=[("agents", "state_value")])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=settings.clip, entropy_coeff=settings.entropy,
                       normalize_advantage=False)
    loss.set_keys(advantage=("agents", "advantage"), value_target=("agents", "value_target"),
                  value=("agents", "state_value"), sample_log_prob=("agents", "action_log_prob"),
                  action=("agents", "action"), reward="reward", done="done", terminated="terminated")
    loss.loss_mask_key = ("agents", "mask")
    gae = MultiAgentGAE(gamma=settings.gamma, lmbda=settings.lmbda, value_network=critic, agent_dim=-2)
    gae.set_keys(value=("agents", "state_value"), advantage=("agents", "advantage"),
                 value_target=("agents", "value_target"), valid=("agents", "mask"))
    return actor_net, actor, loss, gae


class CentralCritic(nn.Module):
    """The centralized critic: the team's value from the state, one copy per agent slot."""

    def __init__(self, state_size: int, hidden: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(state_size, hidden), nn.Tanh(), nn.Linear(hidden, hidden),
                                 nn.Tanh(), nn.Linear(hidden, 1))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net(state).unsqueeze(-2).expand(*state.shape[:-1], SLOTS, 1)


def train_mappo(settings: MarlSettings, scenario: Scenario, seed: int):
    """MAPPO for `settings.box_steps` box steps; (the shared actor's MLP, the record)."""
    from tensordict import TensorDict

    boxes, d, s = _start(settings, scenario, seed)
    actor_net, actor, loss, gae = _ppo_learner(settings, d, s)
    optimizer = torch.optim.Adam(loss.parameters(), lr=settings.lr)
    gen = torch.Generator().manual_seed(seed)
    n, t_len = settings.boxes, settings.n_steps
    record = {"settings": asdict(settings), "seed": seed, "log": []}
    iterations = max(1, settings.box_steps // (n * t_len))
    for it in range(iterations):
        steps, successes, ended = [], 0, 0
        for _ in range(t_len):
            x = boxes.inputs(boxes.obs, boxes.slot_of)
            agents = TensorDict({"observation": x, "mask": boxes.mask(boxes.slot_of)}, [n, SLOTS])
            td = TensorDict({"agents": agents, "state": torch.from_numpy(boxes.obs.copy())}, [n])
            with torch.no_grad():
                actor(td)
            out, slots = boxes.step(td["agents", "action"].numpy())
            td["next"] = TensorDict({
                "agents": TensorDict({"observation": boxes.inputs(out.final_obs, slots),
                                      "mask": boxes.mask(slots)}, [n, SLOTS]),
                "state": torch.from_numpy(out.final_obs.copy()),
                "reward": torch.from_numpy(out.reward.astype(np.float32))[:, None],
                "done": torch.from_numpy(out.terminated | out.truncated)[:, None],
                "terminated": torch.from_numpy(out.terminated)[:, None]}, [n])
            steps.append(td)
            successes += int(out.success.sum())
            ended += int((out.terminated | out.truncated).sum())
        batch = torch.stack(steps, dim=1)  # [boxes, T]
        with torch.no_grad():
            gae(batch)
        flat = batch.reshape(-1)
        mask = flat["agents", "mask"]
        adv = flat["agents", "advantage"]
        played = adv[mask]
        # Normalized over the playing agents only: the loss's own normalization ignores the mask.
        normal = (adv - played.mean()) / (played.std() + 1e-8)
        flat["agents", "advantage"] = torch.where(mask.unsqueeze(-1), normal, torch.zeros_like(adv))
        size = len(flat) // settings.minibatches
        for _ in range(settings.epochs):
            order = torch.randperm(len(flat), generator=gen)
            for k in range(settings.minibatches):
                parts = loss(flat[order[k * size:(k + 1) * size]])
                value = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                optimizer.zero_grad()
                value.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimizer.step()
        if (it + 1) % max(1, iterations // 8) == 0:
            entry = {"box_steps": (it + 1) * n * t_len, "episodes": ended,
                     "success": round(successes / max(ended, 1), 4)}
            record["log"].append(entry)
    return actor_net, record


def q_network_params(net, shape: NetShape) -> torch.Tensor:
    """[12, P] the MultiAgentMLP's per-agent Q-networks in agents.dqn's dueling layout: a zero
    state value and the Q values as the advantages (Q - mean(Q) has the same argmax)."""
    p = net.params.flatten_keys()
    w1, b1 = p["0.weight"].detach(), p["0.bias"].detach()  # [K, H, D], [K, H]
    w2, b2 = p["2.weight"].detach(), p["2.bias"].detach()  # [K, A, H], [K, A]
    return dueling_rows(shape, w1, b1, w2, b2)


def dueling_rows(shape: NetShape, w1, b1, w2, b2) -> torch.Tensor:
    """[K, P] flat dueling parameters of K one-hidden-layer networks (torch Linear layouts)."""
    k = w1.shape[0]
    flat = torch.zeros(k, shape.n_params)
    views = shape.views(flat)
    views["w1"].copy_(w1.transpose(1, 2))
    views["b1"].copy_(b1)
    views["w2"][:, :, 1:].copy_(w2.transpose(1, 2))  # column 0: V = 0
    views["b2"][:, 1:].copy_(b2)
    return flat


def train_marl(settings: MarlSettings, scenario: Scenario, seed: int, out: Path) -> dict:
    """Train one run into `out` (networks.pt, config.json, marl.json); returns marl.json's record."""
    check_world(scenario, f"{settings.algorithm} run {out}")
    torch.set_num_threads(1)
    started = time.perf_counter()
    shape = NetShape(obs_size=agent_observation_size(scenario), hidden=settings.hidden)
    if settings.algorithm == "mappo":
        actor, record = train_mappo(settings, scenario, seed)
        layers = [m for m in actor.modules() if isinstance(m, nn.Linear)]
        params = dueling_rows(shape, *(t.detach()[None].expand(SLOTS, *t.shape) for m in layers
                                       for t in (m.weight, m.bias)))
    else:
        net, record = train_value_factorization(settings, scenario, seed)
        params = q_network_params(net, shape)
    record["wall_s"] = round(time.perf_counter() - started, 1)
    record["success"] = record["log"][-1]["success"]  # the last logged stretch's, exploring
    write_networks(Path(out), scenario, seed, shape, params, (POOL[0], POOL[-1]))
    write_text(Path(out) / MARL_FILE, json.dumps(record, indent=1) + "\n")
    return record


def marl_grid(settings: MarlSettings, scenario: Scenario, seeds: list[int], runs: Path, workers: int,
              log=print) -> int:
    """Train every seed not yet finished in runs/n12_s{seed} (training.sweep.train_seed_runs)."""
    return train_seed_runs(train_marl, MARL_FILE, settings, scenario, seeds, runs, SLOTS, workers, log,
                           f"{settings.algorithm} ({settings.box_steps:,} box steps)")
