"""Present: show the framebuffer in the pygame window, with the HUD.

Each frame the framebuffer's RGB bytes are written straight into the window's 32-bit pixels by
a parallel kernel (:func:`copy_frame`): 0.72 against 1.24 ms for pygame's blit from a 24-bit
surface at 1920 x 1080, 0.19 against 0.27 ms at 800 x 600 (one process, alternating blocks,
medians; the same bytes). A surface of another format gets the blit from a Surface that shares the
framebuffer's memory (``pygame.image.frombuffer``), wrapped once and again only when the
framebuffer is reallocated (the window was resized).
"""

from __future__ import annotations

import textwrap
import time
from dataclasses import dataclass, field

import numpy as np
import pygame
from numba import prange

from relief.engine.jit import chunk_size, parallel_kernel, row_chunk, vector_kernel
from relief.engine.world import World
from relief.systems.camera import readout
from relief.systems.window.controls import HELP
from relief.systems.window.minimap import Minimap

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
    captured: bool = False  # the pointer is captured (fly mode)
    minimap: Minimap = field(default_factory=Minimap)
    help_surface: pygame.Surface | None = None
    message_text: str = ""
    message_surface: pygame.Surface | None = None
    hud_frames: int = 0
    hud_since: float = 0.0
    hud_work_ms: float = 0.0  # the frames' own time since hud_since
    fps: float = 0.0
    work_ms: float = 0.0  # the mean frame time over the same frames as fps


def wrap_framebuffer(framebuffer: np.ndarray) -> pygame.Surface:
    """A Surface over the framebuffer's own memory: no copy, stays in sync with the array."""
    if framebuffer.dtype != np.uint8 or framebuffer.ndim != 3 or not framebuffer.flags.c_contiguous:
        raise ValueError("the framebuffer must be a C-contiguous (H, W, 3) uint8 array")
    h, w, _ = framebuffer.shape
    return pygame.image.frombuffer(framebuffer, (w, h), "RGB")


@vector_kernel
def _pack_row(rgb, out, r_shift, g_shift, b_shift, fill):
    """One row: the RGB bytes ``rgb`` (3 W,) packed into the 32-bit pixels ``out`` (W,)."""
    for i in range(out.shape[0]):
        out[i] = ((np.uint32(rgb[3 * i]) << r_shift) | (np.uint32(rgb[3 * i + 1]) << g_shift)
                  | (np.uint32(rgb[3 * i + 2]) << b_shift) | fill)


@parallel_kernel
def pack_kernel(framebuffer, pixels, r_shift, g_shift, b_shift, fill):
    """Write the (H, W, 3) uint8 ``framebuffer`` into ``pixels``, a 32-bit surface's rows (rows
    of its pitch, uint32), channel c shifted left by its shift, ``fill`` or-ed in (the alpha
    mask: opaque), over the rows and columns both have; rows go to whichever thread is free."""
    h = min(framebuffer.shape[0], pixels.shape[0])
    w = min(framebuffer.shape[1], pixels.shape[1])
    old = chunk_size(row_chunk(h))
    for j in prange(h):
        _pack_row(framebuffer[j].reshape(-1)[:3 * w], pixels[j, :w], np.uint32(r_shift), np.uint32(g_shift),
                  np.uint32(b_shift), np.uint32(fill))
    chunk_size(old)


def packable(surface: pygame.Surface) -> bool:
    """Whether :func:`copy_frame` can write ``surface``'s pixels itself: 4 bytes a pixel, each of
    R, G and B one whole byte, its own memory (not a subsurface), and the kernel compiled or
    cached (a first launch blits until its helper has cached it:
    :func:`relief.systems.raster.kernels.may_compile`)."""
    from relief.systems.raster.kernels import may_compile

    if surface.get_bytesize() != 4 or surface.get_parent() is not None or not may_compile(pack_kernel):
        return False
    masks = surface.get_masks()
    shifts = surface.get_shifts()
    return all(masks[c] == 0xFF << shifts[c] and shifts[c] % 8 == 0 for c in range(3))


def copy_frame(framebuffer: np.ndarray, surface: pygame.Surface) -> None:
    """Put the framebuffer at the top left of a :func:`packable` surface (clipped to it, as a
    blit would), its pixels opaque."""
    r_shift, g_shift, b_shift, _ = surface.get_shifts()
    buffer = surface.get_buffer()  # the surface stays locked while this lives
    try:
        pixels = np.frombuffer(buffer, np.uint32).reshape(surface.get_height(), surface.get_pitch() // 4)
        pack_kernel(framebuffer, pixels, r_shift, g_shift, b_shift, surface.get_masks()[3])
        del pixels
    finally:
        del buffer


def _hud_text(window: Window, world: World) -> str:
    stats = world.resource("frame_stats")
    tris = stats.counters.get("triangles_considered", 0)
    controls = world.resource("controls")
    mode = ("walk" if controls.walk else "fly") if controls.fly else "orbit"
    nodes = f" ({stats.counters['lod_nodes']:,} LOD nodes)" if world.resource("settings").lod_max_error_px > 0 else ""
    return f"{hud_figures(window)}   {tris:,} triangles{nodes}   {mode}   H: help"


def hud_figures(window: Window) -> str:
    """The HUD's fps and mean frame time, or dashes until the first half second is measured (a
    big map's first frames would show 0.0 fps and 0.0 ms)."""
    if window.fps == 0.0:
        return "  --- fps     --- ms"
    return f"{window.fps:5.1f} fps   {window.work_ms:5.1f} ms"


def _systems_lines(world: World, width_px: int) -> list[str]:
    """T: the systems' milliseconds, wrapped to the window's width (they were cut off at 800 px)."""
    if not world.resource("controls").show_systems:
        return []
    stats = world.resource("frame_stats")
    items = [f"{name} {ms:.1f}" for name, ms in stats.systems_ms.items() if ms >= 0.05]
    return textwrap.wrap("  ".join(items), max(20, (width_px - 16) // 8)) or ["(no system above 0.05 ms)"]


def _help_surface(font: pygame.font.Font) -> pygame.Surface:
    keys = [font.render(key, True, (255, 230, 150)) for key, _ in HELP]
    whats = [font.render(what, True, (255, 255, 255)) for _, what in HELP]
    column = max(k.get_width() for k in keys) + 24
    width = column + max(w.get_width() for w in whats) + 24
    surface = pygame.Surface((width, 22 * len(HELP) + 16), pygame.SRCALPHA)
    surface.fill((0, 0, 0, 185))
    for k, (key, what) in enumerate(zip(keys, whats, strict=True)):
        surface.blit(key, (12, 8 + 22 * k))
        surface.blit(what, (column, 8 + 22 * k))
    return surface


def hud_tick(window: Window, now: float, frame_ms: float) -> None:
    """Count a frame (``frame_ms`` of its own work); every HUD_REFRESH_S, set the fps and the
    mean frame time over the same frames, so the two figures agree (the ms were the last frame's,
    which during a drag disagreed with the half second's fps), and restart the count."""
    window.hud_frames += 1
    window.hud_work_ms += frame_ms
    if window.hud_since == 0.0:
        window.hud_since, window.hud_frames, window.hud_work_ms = now, 0, 0.0
    elif now - window.hud_since >= HUD_REFRESH_S:
        window.fps = window.hud_frames / (now - window.hud_since)
        window.work_ms = window.hud_work_ms / window.hud_frames
        window.hud_since, window.hud_frames, window.hud_work_ms = now, 0, 0.0


def present_system(world: World) -> None:
    window: Window = world.resource("window")
    framebuffer = world.resource("framebuffer")
    if window.frame_array is not framebuffer:
        window.frame_surface = wrap_framebuffer(framebuffer)
        window.frame_array = framebuffer
    screen = pygame.display.get_surface()
    if packable(screen):
        copy_frame(framebuffer, screen)
    else:
        screen.blit(window.frame_surface, (0, 0))
    if window.hud_surface is None or window.hud_frames == 0:  # new figures since the last frame
        if window.font is None:
            window.font = pygame.font.Font(None, 22)
        texts = [_hud_text(window, world), readout(world), *_systems_lines(world, screen.get_width())]
        lines = [window.font.render(text, True, (255, 255, 255), (0, 0, 0)) for text in texts]
        window.hud_surface = pygame.Surface((max(line.get_width() for line in lines), 20 * len(lines)))
        for k, line in enumerate(lines):
            window.hud_surface.blit(line, (0, 20 * k))
        window.hud_surface.set_alpha(190)
    screen.blit(window.hud_surface, (8, 8))
    controls = world.resource("controls")
    if controls.fly != window.captured:  # capture the pointer for mouse look, release it after
        window.captured = controls.fly
        pygame.event.set_grab(controls.fly)
        pygame.mouse.set_visible(not controls.fly)
        pygame.mouse.set_relative_mode(controls.fly)
    if controls.message and world.resource("clock").time_s < controls.message_until:
        if controls.message != window.message_text:
            window.message_text = controls.message
            window.message_surface = window.font.render(controls.message, True, (255, 255, 255), (20, 60, 110))
        screen.blit(window.message_surface, (8, 12 + window.hud_surface.get_height()))
    if controls.show_help:
        if window.help_surface is None:
            window.help_surface = _help_surface(pygame.font.Font(None, 22))
        rect = window.help_surface.get_rect(center=screen.get_rect().center)
        screen.blit(window.help_surface, rect)
    if controls.show_minimap:
        window.minimap.draw(world, screen)
    _draw_error(window, world, screen)
    if world.has_resource("panel"):
        panel = world.resource("panel")
        panel.manager.update(world.resource("clock").dt_s)
        if panel.visible:
            panel.manager.draw_ui(screen)
    pygame.display.flip()
    # This frame's own work, flip included. (frame_ms is the previous frame's: it put the first
    # frame's seconds of set-up into the first half second's mean, 59 fps beside 62 ms.)
    now = time.perf_counter()
    hud_tick(window, now, (now - world.resource("frame_stats").started) * 1e3)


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


class OffscreenPresent:
    """The present step without a window: the framebuffer into a display-format surface, as
    :func:`present_system` puts it into the window's."""

    def __init__(self, fb: np.ndarray) -> None:
        self._fb = fb
        self._source = wrap_framebuffer(fb)
        self._target = pygame.Surface((fb.shape[1], fb.shape[0]), depth=32)
        self._packable = packable(self._target)

    def __call__(self) -> float:
        t0 = time.perf_counter()
        if self._packable:
            copy_frame(self._fb, self._target)
        else:
            self._target.blit(self._source, (0, 0))
        return (time.perf_counter() - t0) * 1e3
