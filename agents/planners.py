"""Centralized planners, the anchors a learned team is measured against: the scripted field team
(agents.scripted) and a search that uses the batched kinematic step itself as its forward model.

The search team plans for every env of a batched env at once, every step again (receding
horizon). For each env it tries every candidate team composition (how many agents push each of
the six regions), each under `samples` draws of the action noise the episode runs with (each
agent pushing a random region with probability `noise`), steps all the copies with the compiled
kinematic step (sim.kernel.step_batch: the same walls, obstacles, contact model and step cap
the episode runs in), and takes the composition whose copies fare best on average. A copy's
value is how far the box centre still has to go to the success line around the arena's
obstacles (a wavefront distance over a grid of the arena, every obstacle, wall and wall dot grown
by the box's half width, which the box overlaps in any heading, and each cell priced up near
them so the box keeps room where it has some) plus the field team's heading cost; a copy whose
episode ended without success (a contact that terminates it, the step cap) counts DEAD_COST
below staying put, a success as nothing left to go. The field team reads the nominal obstacle;
the search reads each episode's layout.
"""

from __future__ import annotations

import itertools

import numpy as np

from agents.scripted import ANGLE_COST, ScriptedTeam, counts_to_actions, team_compositions
from sim.batched import BatchedBoxPushing
from sim.kernel import (
    N_OUT,
    OUT_SUCCESS,
    OUT_TERMINATED,
    OUT_TRUNCATED,
    X,
    Y,
    dot_table,
    step_batch,
    wall_table,
)
from sim.regions import N_ACTIONS

PLANNERS = ("field", "search")
GRID = 5.0  # [px] cell of the distance field [assumed]: the step moves the box 5 px per push
# The field's price of passing close to an obstacle [assumed]: a cell whose clearance (the box
# centre's distance to the nearest obstacle, wall or dot, less the box's half width) is c costs
# 1 + CLOSE_COST * exp(-c / CLOSE_SCALE) times its length, so that under action noise the box
# keeps room where it has some, and still finds the only way through a narrow gap.
CLOSE_COST = 8.0
CLOSE_SCALE = 30.0  # [px]
# Draws of the action noise per candidate move [assumed]: on 60 episodes of the authors' funnel
# at 10 % noise, 16 gave 93 % success at 4 and 12 agents, 48 gave 98 % (3x the time).
SAMPLES = 32
# [assumed] teams up to this size try every composition (126 at 4); larger ones, the splits below
FULL_COMPOSITIONS = 4
DEAD = -np.inf
DEAD_COST = 1000.0  # [px] what a dead end costs a noisy sample's value, below staying put [assumed]


def candidate_compositions(n_agents: int) -> np.ndarray:
    """(K, 6) the compositions the search expands: every one for small teams; for larger ones the
    whole team on one region, or split between two regions in every proportion (the moves that
    translate or turn the box most, and every mix of two of them)."""
    if n_agents <= FULL_COMPOSITIONS:
        return team_compositions(n_agents)
    rows = [np.eye(N_ACTIONS, dtype=np.int64)[r] * n_agents for r in range(N_ACTIONS)]
    for a, b in itertools.combinations(range(N_ACTIONS), 2):
        for k in range(1, n_agents):
            row = np.zeros(N_ACTIONS, dtype=np.int64)
            row[a], row[b] = k, n_agents - k
            rows.append(row)
    return np.array(rows, dtype=np.int64)


def _segment_distance(px: np.ndarray, py: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance of each point to the nearest wall segment (inf without walls)."""
    best = np.full(px.shape, np.inf)
    for x0, y0, x1, y1 in walls[:, :4]:
        dx, dy = x1 - x0, y1 - y0
        length2 = dx * dx + dy * dy
        t = np.clip(((px - x0) * dx + (py - y0) * dy) / length2, 0.0, 1.0) if length2 > 0 else 0.0
        best = np.minimum(best, np.hypot(px - (x0 + t * dx), py - (y0 + t * dy)))
    return best


class DistanceField:
    """The box centre's distance to the success line around the obstacles, on a GRID-px grid of
    one scenario's arena, for any number of obstacle layouts at once (B, rows, cols)."""

    def __init__(self, scenario) -> None:
        arena = scenario.arena
        self.scenario = scenario
        self.cols = int(np.ceil(max(arena.width, scenario.goal.success_x) / GRID)) + 2
        self.rows = int(np.ceil(arena.height / GRID)) + 1
        self.x = np.arange(self.cols) * GRID
        self.y = np.arange(self.rows) * GRID
        py, px = np.meshgrid(self.y, self.x, indexing="ij")
        reach = scenario.box.half_width  # the box covers this disc around its centre in any heading
        walls = wall_table(scenario.arena.walls)
        room = _segment_distance(px, py, walls)
        for x, y, r in dot_table(scenario):
            room = np.minimum(room, np.hypot(px - x, py - y) - r)
        self.static_room = room - reach  # > 0 where the box centre can be
        self.goal = px >= scenario.goal.success_x
        self.reach = reach
        self._px, self._py = px, py

    def fields(self, discs: np.ndarray) -> np.ndarray:
        """(B, rows, cols) distances [px] for obstacle layouts discs (B, C, 3); inf where the box
        centre cannot be."""
        room = np.repeat(self.static_room[None], len(discs), axis=0)
        for c in range(discs.shape[1]):
            x, y, r = (discs[:, c, k][:, None, None] for k in range(3))
            room = np.minimum(room, np.hypot(self._px[None] - x, self._py[None] - y) - r - self.reach)
        clear = room > 0.0
        price = 1.0 + CLOSE_COST * np.exp(-np.maximum(room, 0.0) / CLOSE_SCALE)
        dist = np.where(self.goal[None] & clear, 0.0, np.inf)
        steps = [(dy, dx, GRID * np.hypot(dy, dx)) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
        while True:  # a wavefront: each pass relaxes every cell from its eight neighbours
            before = dist
            dist = dist.copy()
            for dy, dx, cost in steps:
                shifted = np.full_like(dist, np.inf)
                shifted[:, max(dy, 0):self.rows + min(dy, 0), max(dx, 0):self.cols + min(dx, 0)] = \
                    dist[:, max(-dy, 0):self.rows + min(-dy, 0), max(-dx, 0):self.cols + min(-dx, 0)]
                np.minimum(dist, shifted + cost * price, out=dist)
            dist = np.where(clear, dist, np.inf)
            if np.array_equal(dist, before):
                return dist

    def lookup(self, fields: np.ndarray, rows: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The distance at centres (x, y) in the field of layout `rows` (nearest cell; inf outside)."""
        col = np.rint(x / GRID).astype(np.int64)
        row = np.rint(y / GRID).astype(np.int64)
        inside = (col >= 0) & (col < self.cols) & (row >= 0) & (row < self.rows)
        out = np.full(x.shape, np.inf)
        out[inside] = fields[rows[inside], row[inside], col[inside]]
        past = x >= self.scenario.goal.success_x
        return np.where(past, 0.0, out)


class SearchTeam:
    """A one-step lookahead over every candidate composition under the action noise, scored by the
    distance field, replanned every step, for every env of `env` (the `agents.rollout.TeamPolicy`
    signature; it reads the env's own state and layouts)."""

    def __init__(self, env: BatchedBoxPushing, noise: float = 0.0, samples: int = SAMPLES,
                 seed: int = 0) -> None:
        if env.physics != "kinematic" or env.scenario.momentum.model != "none":
            raise ValueError("planner search: its forward model is the kinematic step without "
                             f"momentum; got physics {env.physics!r}, momentum "
                             f"{env.scenario.momentum.model!r}")
        if not 0.0 <= noise <= 1.0 or samples < 1:
            raise ValueError(f"planner search: expected a noise in [0, 1] and samples >= 1, got {noise}, "
                             f"{samples}")
        self.env = env
        # Without noise every sample is the same move: one is enough.
        self.noise, self.samples = noise, samples if noise > 0 else 1
        self.rng = np.random.default_rng(seed)
        self.n_agents = env.n_agents
        self.compositions = candidate_compositions(env.n_agents)
        self._actions = counts_to_actions(self.compositions)
        self.field = DistanceField(env.scenario)
        self._discs: np.ndarray | None = None
        self._fields: np.ndarray | None = None

    def _layout_fields(self, discs: np.ndarray) -> np.ndarray:
        """The distance fields of the envs' current layouts, recomputed only where one changed."""
        if self._discs is None or self._discs.shape != discs.shape:
            self._discs, self._fields = discs.copy(), self.field.fields(discs)
            return self._fields
        changed = np.flatnonzero((self._discs != discs).any(axis=(1, 2)))
        if changed.size:
            self._fields[changed] = self.field.fields(discs[changed])
            self._discs[changed] = discs[changed]
        return self._fields

    def value(self, out: np.ndarray, rows: np.ndarray, fields: np.ndarray) -> np.ndarray:
        """A leaf's value: the success line's distance and the heading cost, negated; DEAD for an
        episode that ended without success, +inf for a success."""
        angle = (out[:, 2] + 180.0) % 360.0 - 180.0
        v = -self.field.lookup(fields, rows, out[:, 0], out[:, 1]) - ANGLE_COST * np.abs(angle)
        ended = (out[:, OUT_TERMINATED] != 0.0) | (out[:, OUT_TRUNCATED] != 0.0)
        v = np.where(ended & (out[:, OUT_SUCCESS] == 0.0), DEAD, v)
        return np.where(out[:, OUT_SUCCESS] != 0.0, np.inf, v)

    def noisy_values(self, world, state, discs, fields) -> np.ndarray:
        """(B, K) each first composition's mean value over `samples` draws of the action noise
        (each agent pushes a random region with probability `noise`), a dead end counting
        DEAD_COST below the start's own value."""
        n_envs, k, m = state.shape[0], len(self.compositions), self.samples
        rows = np.repeat(np.arange(n_envs), k * m)
        moves = np.tile(np.repeat(np.arange(k), m), n_envs)
        actions = self._actions[moves].copy()
        flip = self.rng.random(actions.shape) < self.noise
        actions[flip] = self.rng.integers(0, N_ACTIONS, size=int(flip.sum()))
        states = np.repeat(state, k * m, axis=0)
        out = np.empty((len(rows), N_OUT))
        obs_buf = np.empty((len(rows), self.env.obs_size), dtype=np.float32)
        step_batch(world, states, discs[rows], actions, obs_buf, out, False)
        value = self.value(out, rows, fields)
        here = -self.field.lookup(fields, np.arange(n_envs), state[:, X], state[:, Y])
        floor = np.repeat(here - DEAD_COST, k * m)
        value = np.where(value == DEAD, floor, value)
        value = np.where(out[:, OUT_SUCCESS] != 0.0, 0.0, value)  # the line reached: nothing left to go
        return value.reshape(n_envs, k, m).mean(axis=2)

    def act(self, obs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        world, state, discs = self.env.kernel_arrays()
        values = self.noisy_values(world, state, discs, self._layout_fields(discs))
        return self._actions[np.argmax(values, axis=1)]


def make_planner(name: str, env: BatchedBoxPushing, noise: float = 0.0, seed: int = 0):
    """The team policy of planner `name` for the envs of `env` (the search plans under the action
    noise `noise` the episodes run with); a ValueError naming the field."""
    if name == "field":
        return ScriptedTeam(env.scenario, env.n_agents).act
    if name == "search":
        return SearchTeam(env, noise=noise, seed=seed).act
    raise ValueError(f"--planner: expected one of {', '.join(PLANNERS)}, got {name!r}")
