"""The failure gallery of Fig. 8: one motion trace per failure class, in one panel."""

from __future__ import annotations

import numpy as np
import pygame

from render.failures import (
    DEFAULT_RULES,
    FAILURE_CLASSES,
    FAILURE_TITLES,
    OTHER_CLASSES,
    FailureRules,
    classify_all,
)
from render.recording import Recording
from render.trace import draw_trace, trace_summary
from sim.scene import BACKGROUND, STATUS_TEXT, SceneRenderer, surface_to_array

COLUMNS = 3
TITLE_HEIGHT = 24  # [pixels] above each cell
CAPTION_HEIGHT = 20  # [pixels] below each cell
MARGIN = 8  # [pixels] around cells


def gallery_image(recordings: list[Recording], scale: float = 0.5, every: int = 5,
                  rules: FailureRules = DEFAULT_RULES) -> np.ndarray:
    """(H, W, 3) uint8 panel: a cell per class of FAILURE_CLASSES with its first example.

    A cell's title names the class and how many of the failures fell in it;
    a class with no example says so. The last cell counts everything:
    episodes, successes and failures outside Fig. 8's classes.
    """
    if not recordings:
        raise ValueError("recordings: expected at least one episode, got none")
    groups = classify_all(recordings, rules)
    renderer = SceneRenderer(recordings[0].scenario, scale, status=False)
    cell_w, cell_h = renderer.size
    rows = -(-(len(FAILURE_CLASSES) + 1) // COLUMNS)
    pitch_x = cell_w + MARGIN
    pitch_y = TITLE_HEIGHT + cell_h + CAPTION_HEIGHT + MARGIN
    panel = pygame.Surface((COLUMNS * pitch_x + MARGIN, rows * pitch_y + MARGIN))
    panel.fill(BACKGROUND)
    pygame.font.init()
    font = pygame.font.Font(None, 20)
    failures = sum(len(g) for g in groups.values())

    def text(line: str, x: int, y: int) -> None:
        panel.blit(font.render(line, True, STATUS_TEXT, BACKGROUND), (x, y))

    for i, name in enumerate(FAILURE_CLASSES):
        x = MARGIN + (i % COLUMNS) * pitch_x
        y = MARGIN + (i // COLUMNS) * pitch_y
        group = groups[name]
        text(f"{FAILURE_TITLES[name]}  [{len(group)}/{failures}]", x, y + 4)
        cell = renderer.new_surface()
        if group:
            draw_trace(renderer, cell, group[0], every)
            caption = trace_summary(group[0])
        else:
            renderer.draw_static(cell)
            caption = "no episode of this class"
        panel.blit(cell, (x, y + TITLE_HEIGHT))
        text(caption, x, y + TITLE_HEIGHT + cell_h + 3)
    i = len(FAILURE_CLASSES)
    x, y = MARGIN + (i % COLUMNS) * pitch_x, MARGIN + (i // COLUMNS) * pitch_y
    successes = sum(r.success for r in recordings)
    lines = [f"{len(recordings)} episodes", f"{successes} successful", f"{failures} failed"]
    lines += [f"{FAILURE_TITLES[n]}: {len(groups[n])}" for n in OTHER_CLASSES]
    lines += ["first example of each class shown", "rules: render/failures.py"]
    for k, line in enumerate(lines):
        text(line, x, y + 4 + 22 * k)
    return surface_to_array(panel)
