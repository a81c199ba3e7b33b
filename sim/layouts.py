"""Layouts drawn per episode: the start pose and the obstacles' centres of `scenario.variation`.

Episode e of an env row whose layout seed is s plays the layout drawn from the
stream `np.random.default_rng([s, e])`: a pure function of (seed, episode), so
a run resumed from a checkpoint, a row of any batch and the single env see the
same layouts, and every cell of a transfer table plays the same E layouts (a
paired comparison of the trained networks). A draw whose start pose touches an
obstacle or a wall, leaves the arena's rectangle or already reaches the
success line, is drawn again from the same stream (rejection keeps the distribution uniform over the clear
layouts).
"""

from __future__ import annotations

import numpy as np

from sim.kernel import World, box_vertices, start_problem
from sim.scenario import Scenario

# Draws of one episode's layout before the variation is declared impossible: a range in which
# a clear start is this rare is a scenario error, not bad luck.
MAX_DRAWS = 1000
MEMO_SIZE = 65536  # layouts kept by draw_layouts' memo (about 100 bytes each with one obstacle)


def _check_index(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
    return int(value)


def _inside_arena(scenario: Scenario, pose: np.ndarray) -> bool:
    """Whether the box at `pose` lies within the arena's rectangle (a wide range must not start
    it outside the walls, where nothing stops it)."""
    corners = box_vertices(scenario, pose)
    return bool((corners >= 0.0).all() and (corners[:, 0] <= scenario.arena.width).all()
                and (corners[:, 1] <= scenario.arena.height).all())


def draw_layout(scenario: Scenario, world: World, seed: int, episode: int) -> tuple[np.ndarray, np.ndarray]:
    """(start pose (3,): x, y [px], theta [deg] in [0, 360); obstacle discs (C, 3)) of episode
    `episode` of layout seed `seed`; the nominal layout where the scenario has no variation."""
    seed, episode = _check_index("layout seed", seed), _check_index("episode", episode)
    nominal = np.array(scenario.start_pose, dtype=np.float64)
    nominal[2] %= 360.0
    if scenario.variation.fixed:
        return nominal, world.circles.copy()
    v = scenario.variation
    n = len(scenario.obstacles)
    half = np.concatenate([[v.start_x, v.start_y, v.start_theta], np.tile([v.obstacle_x, v.obstacle_y], n)])
    rng = np.random.default_rng([seed, episode])
    for _ in range(MAX_DRAWS):
        offsets = half * rng.uniform(-1.0, 1.0, size=half.size)
        pose = np.array(scenario.start_pose, dtype=np.float64) + offsets[:3]
        pose[2] %= 360.0
        discs = world.circles.copy()
        discs[:, :2] += offsets[3:].reshape(n, 2)
        if _inside_arena(scenario, pose) and start_problem(scenario, tuple(pose.tolist()), discs) is None:
            return pose, discs
    raise ValueError(f"scenario variation: no clear layout in {MAX_DRAWS} draws of episode {episode} "
                     f"(seed {seed}); expected ranges in which the start pose mostly clears the "
                     "obstacles and walls and stays short of the success line")


def draw_layouts(scenario: Scenario, world: World, seeds: np.ndarray, episodes: np.ndarray,
                 memo: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(poses (K, 3), discs (K, C, 3)) of the K (seed, episode) pairs, as `draw_layout`.

    `memo` (a dict the caller keeps for one scenario) holds layouts already drawn: a transfer
    cell plays the same layouts for every run of the cell, so each is drawn once, not once per
    run. A layout is a pure function of its pair, so the memo changes no value. It is emptied
    when it holds MEMO_SIZE layouts (training draws each pair once and would only fill it)."""
    if memo is None:
        memo = {}
    elif len(memo) > MEMO_SIZE:
        memo.clear()
    drawn = []
    for s, e in zip(seeds.tolist(), episodes.tolist()):
        layout = memo.get((s, e))
        if layout is None:
            layout = memo[s, e] = draw_layout(scenario, world, s, e)
        drawn.append(layout)
    if not drawn:
        return np.zeros((0, 3)), np.zeros((0,) + world.circles.shape)
    return np.stack([p for p, _ in drawn]), np.stack([d for _, d in drawn])
