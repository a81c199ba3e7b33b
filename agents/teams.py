"""Assembling a team of M agents from the N networks trained together (Sec. 4.4, Tables 2-4).

Train N, run M [paper]: for M > N every trained network plays, and each of
the M - N new members gets a copy of one of the N picked at random; for
M < N, M distinct networks are picked at random; for M = N each network
plays once. A fresh assignment is drawn for every episode [assumed: the
paper does not say how often], and members are shuffled over agent slots,
which changes nothing since every agent sees the same state.
"""

from __future__ import annotations

import numpy as np


def assign_networks(n_trained: int, n_run: int, n_episodes: int,
                    rng: np.random.Generator) -> np.ndarray:
    """(n_episodes, n_run) index of the trained network each member runs."""
    for name, value in (("n_trained", n_trained), ("n_run", n_run), ("n_episodes", n_episodes)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
    # A random permutation per episode: its first min(N, M) entries are distinct networks.
    order = np.argsort(rng.random((n_episodes, n_trained)), axis=1)
    if n_run <= n_trained:
        return order[:, :n_run]
    extra = rng.integers(0, n_trained, size=(n_episodes, n_run - n_trained))
    return np.concatenate([order, extra], axis=1)
