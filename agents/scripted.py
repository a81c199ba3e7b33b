"""A scripted team policy: the baseline a designer writes from field-based rules.

Field-based regulation in the spirit of Chen & Jin [11]: the box is drawn
to a waypoint, and the team picks, among every way of spreading its n agents
over the six regions, the one whose predicted next pose lies lowest in that
field, skipping any move whose swept motion would touch the obstacle or a
wall. The waypoints pass the obstacle on the roomier side, then aim at the
goal. It reads the box pose and the scenario rather than the 9-number state,
because 45 deg sectors cannot tell whether the box clears the obstacle.
"""

from __future__ import annotations

import itertools

import numpy as np

from sim.batched import world_of
from sim.kernel import box_sweeps
from sim.regions import N_ACTIONS, push_effects
from sim.scenario import Scenario

MAX_SCRIPTED_AGENTS = 12
# [px] room kept between the box and the obstacle when passing it.
CLEARANCE = 10.0
# [px per deg] cost of a box angle away from the world x axis.
ANGLE_COST = 1.0


def team_compositions(n_agents: int) -> np.ndarray:
    """(K, 6) every way to place n agents on the six regions (counts per region)."""
    if not 1 <= n_agents <= MAX_SCRIPTED_AGENTS:
        raise ValueError(f"n_agents: the scripted policy handles 1..{MAX_SCRIPTED_AGENTS} "
                         f"agents, got {n_agents}")
    rows = [np.bincount(c, minlength=N_ACTIONS)
            for c in itertools.combinations_with_replacement(range(N_ACTIONS), n_agents)]
    return np.array(rows, dtype=np.int64)


def counts_to_actions(counts: np.ndarray) -> np.ndarray:
    """(B, 6) counts -> (B, n) action indices, agent 0 on the lowest region."""
    return np.stack([np.repeat(np.arange(N_ACTIONS), row) for row in counts])


class ScriptedTeam:
    """Greedy field-following team policy for one scenario (its first obstacle) and team size."""

    def __init__(self, scenario: Scenario, n_agents: int) -> None:
        self.scenario = scenario
        self.world = world_of(scenario)
        self.n_agents = n_agents
        self.compositions = team_compositions(n_agents)
        self.motion = self.compositions @ push_effects(scenario)  # (K, 3) box-frame effects
        self._actions = counts_to_actions(self.compositions)

    def route_length(self, poses: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """The field: route length left from candidate centres (B, K, 2) to the goal [px].

        The route runs over W1, before the obstacle on the passing side, and
        W2, past it on the same side, to the goal. A centre counts as past
        W1 once it is level with W1 on the passing side, and past W2 once
        its back face clears the obstacle. The side comes from the current
        poses (B, 3): the side the box is on, else the one with more room.
        """
        sc, spot = self.scenario, self.scenario.obstacles[0]
        pass_gap = sc.box.half_width + spot.radius + CLEARANCE
        before, after = spot.x - pass_gap, spot.x + pass_gap
        room_up = sc.arena.height - spot.y
        side = np.sign(poses[:, 1] - spot.y)
        side = np.where(side == 0, 1.0 if room_up >= spot.y else -1.0, side)[:, None]
        clear_y = spot.y + side * (sc.box.half_length + spot.radius + CLEARANCE)
        goal = np.array([sc.goal.x, sc.goal.y])
        w1 = np.stack(np.broadcast_arrays(before, clear_y), axis=-1)  # (B, 1, 2)
        w2 = np.stack(np.broadcast_arrays(after, clear_y), axis=-1)
        leg2 = np.linalg.norm(w2 - w1, axis=-1)
        leg3 = np.linalg.norm(goal - w2, axis=-1)
        x, y = centres[..., 0], centres[..., 1]
        level = side * (y - clear_y) >= 0.0
        to_w1 = np.linalg.norm(centres - w1, axis=-1) + leg2 + leg3
        to_w2 = np.linalg.norm(centres - w2, axis=-1) + leg3
        to_goal = np.linalg.norm(centres - goal, axis=-1)
        return np.where(x >= after, to_goal, np.where((x >= before) & level, to_w2, to_w1))

    def act(self, obs: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """The `agents.rollout.TeamPolicy` signature; the scripted team reads the poses only."""
        return self(poses)

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        """(B, 3) poses -> (B, n) actions."""
        poses = np.asarray(poses, dtype=np.float64)
        n_boxes, n_moves = poses.shape[0], self.motion.shape[0]
        rad = np.deg2rad(poses[:, 2])[:, None]
        cos, sin = np.cos(rad), np.sin(rad)
        motion = np.empty((n_boxes, n_moves, 3))  # world translation and turn of each move
        motion[..., 0] = cos * self.motion[:, 0] - sin * self.motion[:, 1]
        motion[..., 1] = sin * self.motion[:, 0] + cos * self.motion[:, 1]
        motion[..., 2] = self.motion[:, 2]
        start = np.repeat(poses, n_moves, axis=0)
        obstacle, wall = box_sweeps(self.world, start, motion.reshape(-1, 3))
        safe = ~(obstacle | wall).reshape(n_boxes, n_moves)
        centre = poses[:, None, :2] + motion[..., :2]
        angle = (poses[:, None, 2] + motion[..., 2] + 180.0) % 360.0 - 180.0
        field = self.route_length(poses, centre) + ANGLE_COST * np.abs(angle)
        best = np.argmin(np.where(safe, field, np.inf), axis=1)
        return self._actions[best]
