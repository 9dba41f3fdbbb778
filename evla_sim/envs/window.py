"""The ``render_mode="human"`` window: the wrist camera's last render, shown with pygame.

Gymnasium's convention for ``"human"`` is that the env draws itself during ``reset()`` and
``step()`` at ``metadata["render_fps"]`` and ``render()`` returns None (Gymnasium's
``Env.render`` docs). pygame is the ``human`` extra (``pip install 'evla-sim[human]'``); it is
imported when such an env is made, so a missing install is an error at ``gymnasium.make``, not at
the first ``reset()``. Headless machines can use SDL's dummy video driver
(``SDL_VIDEODRIVER=dummy``) or, better, ``render_mode="rgb_array"`` and the Rerun viewer.
"""

from __future__ import annotations

import os

import numpy as np
from gymnasium.error import DependencyNotInstalled


def import_pygame():
    """pygame, or DependencyNotInstalled naming the extra that installs it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        raise DependencyNotInstalled(
            "render_mode='human' shows the wrist camera in a pygame window, and pygame is not installed: "
            "pip install 'evla-sim[human]' (or use render_mode='rgb_array')"
        ) from None
    return pygame


class HumanWindow:
    """A pygame window sized to the camera (``width`` x ``height`` pixels), redrawn at most
    ``fps`` times a second of wall time (Gymnasium's ``render_fps``)."""

    def __init__(self, width: int, height: int, fps: float, title: str):
        self.pygame = import_pygame()
        self.size, self.fps, self.title = (int(width), int(height)), float(fps), title
        self._screen = None
        self._clock = None

    def show(self, frame: np.ndarray) -> None:
        """Draw ``frame`` ((H, W, 3) uint8 RGB) and keep the window responsive."""
        pg = self.pygame
        if self._screen is None:
            pg.init()
            pg.display.set_caption(self.title)
            self._screen = pg.display.set_mode(self.size)
            self._clock = pg.time.Clock()
        pg.event.pump()
        surface = pg.surfarray.make_surface(np.ascontiguousarray(np.swapaxes(frame, 0, 1)))
        self._screen.blit(surface, (0, 0))
        pg.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self.pygame.display.quit()
            self._screen = None
