"""Present: show the framebuffer in the pygame window, with the HUD.

The framebuffer is wrapped once in a pygame Surface that shares its memory
(``pygame.image.frombuffer``); each frame blits that surface to the window. A new wrapper is
made only when the framebuffer is reallocated (the window was resized).
"""

from __future__ import annotations

import textwrap
import time
from dataclasses import dataclass, field

import numpy as np
import pygame

from engine.world import World

HUD_REFRESH_S = 0.5


@dataclass
class Window:
    """The ``window`` resource: what the present system keeps between frames."""

    frame_array: np.ndarray | None = None
    frame_surface: pygame.Surface | None = None
    font: pygame.font.Font | None = None
    hud_surface: pygame.Surface | None = None
    error_text: str | None = None
    error_surfaces: list[pygame.Surface] = field(default_factory=list)
    hud_frames: int = 0
    hud_since: float = 0.0
    fps: float = 0.0


def wrap_framebuffer(framebuffer: np.ndarray) -> pygame.Surface:
    """A Surface over the framebuffer's own memory: no copy, stays in sync with the array."""
    if framebuffer.dtype != np.uint8 or framebuffer.ndim != 3 or not framebuffer.flags.c_contiguous:
        raise ValueError("the framebuffer must be a C-contiguous (H, W, 3) uint8 array")
    h, w, _ = framebuffer.shape
    return pygame.image.frombuffer(framebuffer, (w, h), "RGB")


def _hud_text(window: Window, world: World) -> str:
    stats = world.resource("frame_stats")
    tris = stats.counters.get("triangles_considered", 0)
    return f"{window.fps:5.1f} fps   {stats.frame_ms:5.1f} ms   {tris:,} triangles"


def present_system(world: World) -> None:
    window: Window = world.resource("window")
    framebuffer = world.resource("framebuffer")
    if window.frame_array is not framebuffer:
        window.frame_surface = wrap_framebuffer(framebuffer)
        window.frame_array = framebuffer
    screen = pygame.display.get_surface()
    screen.blit(window.frame_surface, (0, 0))
    now = time.perf_counter()
    window.hud_frames += 1
    if window.hud_surface is None or now - window.hud_since >= HUD_REFRESH_S:
        if window.hud_since:
            window.fps = window.hud_frames / (now - window.hud_since)
        window.hud_frames = 0
        window.hud_since = now
        if window.font is None:
            window.font = pygame.font.Font(None, 22)
        window.hud_surface = window.font.render(_hud_text(window, world), True, (255, 255, 255), (0, 0, 0))
        window.hud_surface.set_alpha(190)
    screen.blit(window.hud_surface, (8, 8))
    _draw_error(window, world, screen)
    pygame.display.flip()


def _draw_error(window: Window, world: World, screen: pygame.Surface) -> None:
    """The refused preset edit, if any, in a red box at the bottom of the window."""
    error = world.resource("preset_watch").error if world.has_resource("preset_watch") else None
    if error != window.error_text:
        window.error_text = error
        window.error_surfaces = []
        if error:
            width = max(20, screen.get_width() // 9)  # characters a line, roughly
            text = f"preset not reloaded: {error}"
            lines = textwrap.wrap(text, width)[:6]
            window.error_surfaces = [window.font.render(line, True, (255, 255, 255), (150, 20, 20)) for line in lines]
    y = screen.get_height() - 8 - 20 * len(window.error_surfaces)
    for surface in window.error_surfaces:
        screen.blit(surface, (8, y))
        y += 20
