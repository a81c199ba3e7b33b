"""The kill-and-resume half of the trainer's resume tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from training import trainer
from training.config import TrainConfig
from training.rundir import run_dir
from training.trainer import train_runs


def train_killed_then_resumed(config: TrainConfig, seed: int, out: Path, kill_after: int) -> Path:
    """Run (config.agents, seed) trained into `out`, killed (KeyboardInterrupt) once it has played
    `kill_after` episodes, then resumed from its last checkpoint to the end; its directory."""
    original = trainer._Lockstep.bookkeep

    def killed(team, plan, step, bar):
        original(team, plan, step, bar)
        if any(run.episode >= kill_after for run in team.live):
            raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(trainer._Lockstep, "bookkeep", killed)
        with pytest.raises(KeyboardInterrupt):
            train_runs(config, [seed], out, progress=False)
    train_runs(config, [seed], out, progress=False, resume=True)
    return run_dir(out, config.agents, seed)
