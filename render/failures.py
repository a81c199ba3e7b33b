"""Failure modes of Fig. 8, as rules on a recorded episode.

Each failed episode gets exactly one class; the rules are tried in this
order and the first that holds wins (thresholds in `FailureRules`):

1. `backwards` (d): the box was pushed backwards or circled. Its centre
   got `backward_px` or more behind its start x at some step, or its heading
   turned a net 360 deg or more from the start (a full circle), however
   the episode ended. The shape of the run is the failure here, so it
   comes before how the run ended.
2. An obstacle hit in the last step (the episode ended on the obstacle):
   - `turning` (b): that step turned the box by `turn_deg` or more, so a
     box edge or corner swung into the obstacle (too much or too little
     torque);
   - `momentum` (a): otherwise, if that step moved the box centre
     `fast_px` or more, the box drove into the obstacle with too much
     momentum;
   - `obstacle_slow`: a slow straight touch; counted, not one of Fig. 8.
3. `wall`: the last step touched a wall (an obstacle hit in the same step
   was taken by rule 2).
4. `timeout` (c): `max_steps` (500) steps without the goal.

A successful episode, or one that has not ended, has no failure class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from render.recording import Recording

# The Fig. 8 classes, in the order of the gallery panel, and the one left over.
FAILURE_CLASSES = ("momentum", "turning", "timeout", "backwards", "wall")
OTHER_CLASSES = ("obstacle_slow",)
FAILURE_TITLES = {
    "momentum": "(a) momentum",
    "turning": "(b) edge hits, turning",
    "timeout": "(c) 500 steps, no goal",
    "backwards": "(d) backwards / circling",
    "wall": "wall hit",
    "obstacle_slow": "slow straight obstacle touch",
}


@dataclass(frozen=True)
class FailureRules:
    """Thresholds of the failure rules; the defaults follow the push calibration."""

    # [px] centre motion of the hitting step that counts as fast: two agents
    # pushing together move the box 10 px [paper], a team of 3-6 can do more.
    fast_px: float = 10.0
    # [deg] turn of the hitting step that counts as turning: one unbalanced
    # corner push turns the box 10 deg [paper].
    turn_deg: float = 10.0
    # [px] how far behind its start x the centre must get to count as pushed backwards.
    backward_px: float = 30.0
    # [deg] net heading change that counts as circling.
    circle_deg: float = 360.0

    def __post_init__(self) -> None:
        for name in ("fast_px", "turn_deg", "backward_px", "circle_deg"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"failure_rules.{name}: expected > 0, got {value!r}")


DEFAULT_RULES = FailureRules()


def step_turns(poses: np.ndarray) -> np.ndarray:
    """(T + 1, 3) poses -> (T,) signed turn of each step [deg], unwrapped to (-180, 180]."""
    return -((-np.diff(poses[:, 2]) + 180.0) % 360.0 - 180.0)


def classify_failure(recording: Recording, rules: FailureRules = DEFAULT_RULES) -> str | None:
    """The failure class of one episode (see the module docstring), or None for no failure."""
    outcome = recording.outcome
    if outcome in ("success", "unfinished"):
        return None
    poses = recording.poses
    turns = step_turns(poses)
    start_x = poses[0, 0]
    if (poses[:, 0].min() <= start_x - rules.backward_px
            or np.abs(np.cumsum(turns)).max(initial=0.0) >= rules.circle_deg):
        return "backwards"
    if outcome == "obstacle":
        if abs(turns[-1]) >= rules.turn_deg:
            return "turning"
        if np.hypot(*(poses[-1, :2] - poses[-2, :2])) >= rules.fast_px:
            return "momentum"
        return "obstacle_slow"
    if outcome == "wall":
        return "wall"
    return "timeout"


def classify_all(recordings: list[Recording], rules: FailureRules = DEFAULT_RULES
                 ) -> dict[str, list[Recording]]:
    """Failed episodes grouped by class, every class present (maybe empty), in gallery order."""
    groups: dict[str, list[Recording]] = {name: [] for name in FAILURE_CLASSES + OTHER_CLASSES}
    for rec in recordings:
        name = classify_failure(rec, rules)
        if name is not None:
            groups[name].append(rec)
    return groups
