"""An on-screen window for frames: the only place that initialises a display."""

from __future__ import annotations

import numpy as np
import pygame


class Window:
    """Shows (H, W, 3) frames; opened on the first `show`, closed by `close`."""

    def __init__(self, title: str = "boxpush", fps: float = 20.0) -> None:
        self.title = title
        self.fps = fps
        self._screen: pygame.Surface | None = None
        self._clock: pygame.time.Clock | None = None

    def show(self, frame: np.ndarray) -> None:
        height, width = frame.shape[:2]
        if self._screen is None or self._screen.get_size() != (width, height):
            try:
                pygame.display.init()
                self._screen = pygame.display.set_mode((width, height))
            except pygame.error as err:
                raise RuntimeError(f"render_mode='human' needs a display ({err}); "
                                   "use render_mode='rgb_array' to render headless") from err
            pygame.display.set_caption(self.title)
            self._clock = pygame.time.Clock()
        pygame.surfarray.blit_array(self._screen, frame.transpose(1, 0, 2))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            pygame.display.quit()
            self._screen = None
