"""Shared fixtures: the dynamics backends every contract test runs on."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

# (physics, position tolerance [px], angle tolerance [deg]) of the action table.
BACKENDS = [pytest.param(("kinematic", 1e-9, 1e-9), id="kinematic"),
            pytest.param(("pymunk", 0.5, 1.0), id="pymunk")]


@pytest.fixture(params=BACKENDS, scope="session")
def backend(request):
    return request.param


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory):
    """A finished sweep of 2 and 3 agents x seeds 0, 1, 8 episodes each (untrained networks)."""
    from agents.dqn import DQNConfig
    from training.config import TrainConfig
    from training.sweep import sweep

    out = tmp_path_factory.mktemp("sweep")
    config = TrainConfig(episodes=8, checkpoint_every=4, dqn=DQNConfig(buffer_size=300))
    sweep(config, [2, 3], [0, 1], out, workers=1, log=lambda _: None)
    return out
