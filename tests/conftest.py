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
