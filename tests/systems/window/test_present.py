"""Present: the window shows the framebuffer's own memory."""

import numpy as np
import pygame
import pytest


def test_present_wraps_the_framebuffer_without_copying():
    from relief.systems.window.present import wrap_framebuffer

    pygame.display.init()
    try:
        fb = np.zeros((4, 5, 3), np.uint8)
        surface = wrap_framebuffer(fb)
        fb[2, 3] = (10, 20, 30)
        assert tuple(surface.get_at((3, 2)))[:3] == (10, 20, 30)
        with pytest.raises(ValueError):
            wrap_framebuffer(np.zeros((4, 5, 3), np.float32))
    finally:
        pygame.display.quit()
