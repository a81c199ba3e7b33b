"""The learner's settings and schedule (Table 1: epsilon, which steps learn), with no torch import.

The command line builds its flags from `DQNConfig` (training.config); keeping
it apart from the torch code in agents.dqn lets `boxpush --help` start at once.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np


def documented(default: object, text: str) -> object:
    """A dataclass field whose `--help` text is `text` (training.config makes the flags)."""
    return field(default=default, metadata={"help": text})


INITS = ("torch", "glorot", "authors")
UPDATE_KERNELS = ("auto", "torch", "numba")
TARGET_UPDATE_UNITS = ("steps", "updates")
NOT_NUMBERS = ("double_dqn", "init", "update_kernel", "target_update_unit")  # the settings that are no number
# Learner settings added after runs were committed: left out of a run's config.json at
# these values (TrainConfig.learning_dict), and a config.json without them reads as these
# (TrainConfig.from_dict), so those runs still match. update_kernel's is "torch", what every
# run before the fused default trained with, not its default: a new run's config.json
# records the kernel it resolved to ("numba" wherever the fused kernel computes the learner).
DQN_SETTINGS_SINCE_V1 = {"double_dqn": False, "init": "torch", "update_kernel": "torch",
                         "eps_decay_starts": 0, "target_update_unit": "steps"}


@dataclass(frozen=True)
class DQNConfig:
    """The learner of SPEC.md; every default is the paper's Table 1 unless marked [assumed]."""

    hidden: int = documented(16, "hidden ReLU units of each Q-network [paper]")
    buffer_size: int = documented(2000, "replay memory per agent, transitions [paper]")
    batch_size: int = documented(32, "minibatch per agent and update [paper]")
    gamma: float = documented(0.99, "discount factor [paper]")
    learning_rate: float = documented(1e-3, "Adam learning rate [paper]")
    adam_beta1: float = documented(0.9, "Adam beta1 [assumed: torch default]")
    adam_beta2: float = documented(0.999, "Adam beta2 [assumed: torch default]")
    adam_eps: float = documented(1e-8, "Adam epsilon [assumed: torch default]")
    eps_start: float = documented(1.0, "epsilon-greedy start value [paper]")
    eps_end: float = documented(0.005, "epsilon-greedy final value [paper]")
    eps_decay_steps: int = documented(
        100_000, "env steps of one run over which epsilon falls linearly [paper]")
    eps_decay_starts: int = documented(
        0, "env steps of a run before epsilon starts to fall (eps_start until then); 0: from the "
           "first step [paper]; the authors' code: 2000, its random warm-up")
    target_update_every: int = documented(
        5, "env steps (or learning calls: target_update_unit) between copies of online to target net "
           "[paper: 5 env steps]")
    target_update_unit: str = documented(
        "steps", "what target_update_every counts: steps, the run's env steps [paper], or updates, "
                 "its learning calls (the authors' code: every 200)")
    learning_starts: int = documented(
        32, "env steps of a run before its agents start updating, so a minibatch can be drawn [assumed]")
    train_every: int = documented(1, "env steps between updates (one minibatch per agent each) [assumed]")
    double_dqn: bool = documented(False, "double-DQN targets: the online net picks a', the target net "
                                         "values it (van Hasselt 2016); off: eq. (3)'s max [paper]")
    init: str = documented("torch", "initial weights: torch (nn.Linear's U(+-1/sqrt(fan_in)), biases too), "
                                    "glorot (Glorot-uniform weights, zero biases: keras' defaults) or "
                                    "authors (N(0, 0.3) weights, biases 0.1: the authors' code)")
    update_kernel: str = documented(
        "auto", "the update's arithmetic: numba (one fused kernel, 2-5x faster than torch, equal to "
                "it to rounding, not to the bit; 16 hidden units and eq. (3) targets only, any inputs, "
                "shared parameters too), torch (the reference), or auto: numba where it computes the "
                "learner, torch otherwise (double_dqn, hidden != 16); config.json records the kernel "
                "a run resolved to")

    def __post_init__(self) -> None:
        if not isinstance(self.double_dqn, bool):
            raise ValueError(f"dqn.double_dqn: expected true or false, got {self.double_dqn!r}")
        if self.init not in INITS:
            raise ValueError(f"dqn.init: expected one of {INITS}, got {self.init!r}")
        if self.update_kernel not in UPDATE_KERNELS:
            raise ValueError(f"dqn.update_kernel: expected one of {UPDATE_KERNELS}, "
                             f"got {self.update_kernel!r}")
        if self.target_update_unit not in TARGET_UPDATE_UNITS:
            raise ValueError(f"dqn.target_update_unit: expected one of {TARGET_UPDATE_UNITS}, "
                             f"got {self.target_update_unit!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in NOT_NUMBERS:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"dqn.{f.name}: expected a finite number, got {value!r}")
            if f.type in ("int", int) and not isinstance(value, int):
                raise ValueError(f"dqn.{f.name}: expected an integer, got {value!r}")
        for name in ("hidden", "buffer_size", "batch_size", "eps_decay_steps", "target_update_every",
                     "train_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"dqn.{name}: expected an integer >= 1, got {getattr(self, name)!r}")
        # Sizes [assumed] that keep a run's memory bounded: its replay holds 80 + 8 N bytes per
        # transition (agents.dqn.RunReplay), 112 MB for 10^6 (500x the paper's 2000) and 4 agents.
        for name, most in (("hidden", 1024), ("buffer_size", 1_000_000), ("batch_size", 4096)):
            if getattr(self, name) > most:
                raise ValueError(f"dqn.{name}: expected an integer in 1..{most}, got {getattr(self, name)!r}")
        if self.learning_starts < 1:
            raise ValueError(f"dqn.learning_starts: expected >= 1, got {self.learning_starts!r}")
        if self.eps_decay_starts < 0:
            raise ValueError(f"dqn.eps_decay_starts: expected an integer >= 0, got {self.eps_decay_starts!r}")
        for name in ("gamma", "eps_start", "eps_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"dqn.{name}: expected a value in [0, 1], got {getattr(self, name)!r}")
        for name in ("adam_beta1", "adam_beta2"):  # as torch.optim.Adam: at 1 a bias correction is 0
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"dqn.{name}: expected a value in [0, 1), got {getattr(self, name)!r}")
        if self.learning_rate <= 0 or self.adam_eps <= 0:
            bad = "learning_rate" if self.learning_rate <= 0 else "adam_eps"
            raise ValueError(f"dqn.{bad}: expected > 0, got {getattr(self, bad)!r}")
        float32_max = float(np.finfo(np.float32).max)  # the learner computes in float32
        if self.learning_rate > float32_max:
            raise ValueError(f"dqn.learning_rate: expected at most {float32_max:.3g} (float32), "
                             f"got {self.learning_rate!r}")
        if self.eps_end > self.eps_start:
            raise ValueError(f"dqn.eps_end: expected <= eps_start ({self.eps_start}), got {self.eps_end}")

    def to_dict(self) -> dict:
        return asdict(self)


def epsilon(config: DQNConfig, step: np.ndarray | int) -> np.ndarray:
    """Epsilon after `step` env steps of a run: eps_start for the first eps_decay_starts steps,
    then linear annealing to eps_end over eps_decay_steps env steps [paper: from step 0]."""
    decaying = np.maximum(np.asarray(step, dtype=np.float64) - config.eps_decay_starts, 0.0)
    frac = np.minimum(decaying / config.eps_decay_steps, 1.0)
    return config.eps_start + frac * (config.eps_end - config.eps_start)


def learns_at(config: DQNConfig, step: np.ndarray | int) -> np.ndarray:
    """Whether a run's agents update right after its env step number `step` (counted from 1):
    once it has taken learning_starts steps, every train_every-th step."""
    step = np.asarray(step)
    return (step >= config.learning_starts) & (step % config.train_every == 0)


def learning_calls(config: DQNConfig, steps: np.ndarray | int) -> np.ndarray:
    """How many times a run's agents have updated in its first `steps` env steps: the steps s in
    1..steps where `learns_at(config, s)`. Derived from the step count, so a resumed run (its
    checkpoint holds the steps) counts on exactly."""
    every = config.train_every
    return np.maximum(np.asarray(steps) // every - (config.learning_starts - 1) // every, 0)
