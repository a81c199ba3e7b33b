"""The motion-trace still of Fig. 9: a whole episode in one picture.

The box outline every `every` steps, fading from faint (early) to full
brown (late); the path of the box centre; the start pose as a faint filled
box and the end pose as a filled box with its agents.
"""

from __future__ import annotations

import numpy as np
import pygame

from render.recording import Recording
from sim.scene import BACKGROUND, BOX, SceneRenderer, surface_to_array

PATH = (240, 200, 80)  # the centre path
FIRST_SHADE = 0.3  # weight of the box colour (against the background) of the earliest outline
START_SHADE = 0.45  # weight of the box colour of the filled start pose


def shade(weight: float, color: tuple[int, int, int] = BOX) -> tuple[int, int, int]:
    """`color` mixed with the background: weight 1 is the colour, 0 the background."""
    return tuple(round(b + weight * (c - b)) for b, c in zip(BACKGROUND, color))


def trace_steps(steps: int, every: int) -> np.ndarray:
    """The steps whose outline is drawn: 0, every, 2 every, ..., and always the last."""
    if every < 1:
        raise ValueError(f"every: expected an integer >= 1, got {every!r}")
    return np.unique(np.append(np.arange(0, steps + 1, every), steps))


def draw_trace(renderer: SceneRenderer, surface: pygame.Surface, recording: Recording,
               every: int = 5) -> None:
    """Draw the trace of `recording` onto `surface` (scene included)."""
    renderer.draw_static(surface)
    poses = recording.poses
    renderer.draw_box(surface, poses[0], color=shade(START_SHADE), edge=None)
    drawn = trace_steps(recording.steps, every)
    for i, t in enumerate(drawn):
        weight = FIRST_SHADE + (1 - FIRST_SHADE) * i / max(len(drawn) - 1, 1)
        renderer.draw_box(surface, poses[t], color=shade(weight), filled=False, width=2)
    if len(poses) > 1:
        points = renderer.transform.to_screen(poses[:, :2])
        pygame.draw.lines(surface, PATH, False, [tuple(p) for p in points], 2)
    renderer.draw_box(surface, poses[-1])
    if recording.steps:
        renderer.draw_agents(surface, poses[-1], recording.regions[-1])


def trace_summary(recording: Recording) -> str:
    return (f"{recording.n_agents} agents   {recording.steps} steps   {recording.outcome}   "
            f"return {recording.episode_return:.1f}")


def trace_image(recording: Recording, every: int = 5, scale: float = 1.0,
                status: bool = True) -> np.ndarray:
    """(H, W, 3) uint8 trace still; the status strip sums the episode up."""
    renderer = SceneRenderer(recording.scenario, scale, status=status)
    surface = renderer.new_surface()
    draw_trace(renderer, surface, recording, every)
    renderer.draw_status(surface, trace_summary(recording))
    return surface_to_array(surface)
