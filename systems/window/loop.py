"""The window loop: open the display, show a splash while the first frame compiles, then
events -> update -> draw -> flip -> tick until Esc or the close button.

Everything here touches pygame; the app (``relief.engine.app.run_window``) composes the world
and the schedule and hands them to :func:`run`.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import pygame
import pygame_gui

from relief.engine.errors import ReliefError
from relief.engine.threads import placement
from relief.engine.world import World
from relief.systems.generation.erosion import Cancelled
from relief.systems.window.input import input_system
from relief.systems.window.panel import Panel, panel_system
from relief.systems.window.present import Window, present_system

MAX_FPS = 144


class Pacer:
    """Keeps the loop at most at ``fps`` frames a second: each frame has a deadline one period
    after the last one's, and what is left of it is slept off (no busy loop when idle). A frame
    that overran starts the count again from now instead of hurrying the next ones to catch up.
    pygame's Clock.tick(144) sleeps whole milliseconds (6 for a 6.94 ms period) and ran the
    window at 155-164 fps."""

    def __init__(self, fps: float, now=time.perf_counter, sleep=time.sleep) -> None:
        self.period = 1.0 / fps
        self.now = now
        self.sleep = sleep
        self.deadline: float | None = None

    def tick(self) -> None:
        t = self.now()
        if self.deadline is None or t > self.deadline + self.period:
            self.deadline = t  # the first frame, or one that overran: the next period from now
            return
        self.deadline += self.period
        if self.deadline > t:
            self.sleep(self.deadline - t)

# The window plugin's systems, on top of the app's core schedule (the panel after the core's
# update systems). The preset watcher joins the input stage when a preset file is explored.
SYSTEMS = (("input", input_system), ("update", panel_system), ("present", present_system))


NO_DISPLAY = "`relief render` draws frames without one"


def choose_video_driver(environ=os.environ, platform: str = sys.platform) -> str | None:
    """Before SDL starts on Linux (or another X11/Wayland system): a clear error when there is
    no display at all, and SDL pointed at X11 when only DISPLAY is set, so that it neither
    probes Wayland (whose library prints an XDG_RUNTIME_DIR line of its own) nor hides an
    unreachable DISPLAY behind a question about whether it is set. Returns the driver chosen
    (None: SDL chooses). A driver the user named in SDL_VIDEODRIVER is left alone."""
    if "SDL_VIDEODRIVER" in environ or platform.startswith(("win", "darwin", "emscripten")):
        return None
    if not environ.get("DISPLAY") and not environ.get("WAYLAND_DISPLAY"):
        raise ReliefError("no display to open a window on (neither DISPLAY nor WAYLAND_DISPLAY is set; "
                          f"SDL_VIDEODRIVER names another, such as kmsdrm); {NO_DISPLAY}")
    if environ.get("DISPLAY") and not environ.get("WAYLAND_DISPLAY"):
        environ["SDL_VIDEODRIVER"] = "x11"
        return "x11"
    return None


def open_display(width: int, height: int, title: str) -> pygame.Surface:
    """A resizable window, or a ReliefError that says why there is none."""
    driver = choose_video_driver()
    try:
        pygame.display.init()
        pygame.font.init()
    except pygame.error as exc:
        if driver == "x11":
            raise ReliefError(f"cannot open a window on DISPLAY={os.environ.get('DISPLAY')} ({exc}): is an X "
                              f"server running there? {NO_DISPLAY}") from None
        raise ReliefError(f"cannot open a window: {exc}") from None
    if pygame.display.get_driver() in ("offscreen", "dummy") and "SDL_VIDEODRIVER" not in os.environ:
        # SDL fell back to an invisible display: better to say so than to run unseen.
        raise ReliefError(f"no display to open a window on (SDL found none to use); {NO_DISPLAY}")
    pygame.display.set_caption(title)
    try:
        return pygame.display.set_mode((width, height), pygame.RESIZABLE)
    except pygame.error as exc:
        raise ReliefError(f"cannot open a window: {exc}") from None


def install(world: World, width: int, height: int) -> None:
    """The window plugin's resources, once the display is open: the present step's state, the
    parameter panel and the in-window progress bar."""
    world.insert_resource("window", Window())
    world.insert_resource("panel", Panel(pygame_gui.UIManager((width, height))))
    world.insert_resource("progress_hook", window_progress)


def run(world: World, schedule, max_frames: int | None = None,
        on_frame: Callable[[World, int], None] | None = None) -> None:
    """Run ``schedule`` once a frame on the wall clock until the user quits or ``max_frames``."""
    clock = world.resource("clock")
    frames = 0
    pacer = Pacer(MAX_FPS)
    last = time.perf_counter()
    try:
        while True:
            now = time.perf_counter()
            # Clamp dt so a stalled frame (a drag of the window, a regeneration) does not jump.
            clock.dt_s = min(now - last, 0.1)
            clock.time_s += clock.dt_s
            last = now
            schedule.run(world)
            frames += 1
            if on_frame is not None:
                on_frame(world, frames)
            if frames == 1:  # after the first frame, whose kernels (and the helper's) have compiled
                placement.spread()  # numba's threads one CPU each: see relief.engine.threads
            if world.resource("input").quit or (max_frames is not None and frames >= max_frames):
                break
            pacer.tick()  # sleep off what is left of the frame: no busy loop when idle
    finally:
        placement.restore()


def close() -> None:
    pygame.quit()


def window_progress(label: str, done: int, total: int) -> None:
    """Show a long job's progress in the window between its batches; Esc or closing the window
    cancels it (raises relief.systems.generation.erosion.Cancelled)."""
    screen = pygame.display.get_surface()
    if screen is None:
        return
    for event in pygame.event.get((pygame.QUIT, pygame.KEYDOWN)):
        if event.type == pygame.QUIT or event.key == pygame.K_ESCAPE:
            raise Cancelled
    w, h = screen.get_size()
    width = max(10, min(420, w - 40))
    x, y = (w - width) // 2, h // 2
    pygame.draw.rect(screen, (24, 28, 34), (x - 12, y - 34, width + 24, 64))
    pygame.draw.rect(screen, (70, 74, 80), (x, y, width, 14))
    pygame.draw.rect(screen, (90, 170, 255), (x, y, int(width * done / max(total, 1)), 14))
    font = pygame.font.Font(None, 22)
    screen.blit(font.render(f"{label}: {100 * done // max(total, 1)} %   (Esc cancels)", True, (235, 235, 235)),
                (x, y - 26))
    pygame.display.flip()


def splash(screen: pygame.Surface, text: str) -> None:
    screen.fill((30, 34, 40))
    font = pygame.font.Font(None, 26)
    label = font.render(text, True, (230, 230, 230))
    screen.blit(label, label.get_rect(center=screen.get_rect().center))
    pygame.display.flip()
    pygame.event.pump()
