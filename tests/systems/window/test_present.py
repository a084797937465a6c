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


def _blitted(fb, surface):
    """What pygame's blit of the framebuffer makes of ``surface`` (a copy of it)."""
    from relief.systems.window.present import wrap_framebuffer

    out = surface.copy()
    out.blit(wrap_framebuffer(fb), (0, 0))
    return out


@pytest.mark.parametrize("size", [(7, 5), (9, 4), (5, 8)])  # the same, wider and shorter, narrower and taller
@pytest.mark.parametrize("kind", ["xrgb", "xbgr", "argb"])
def test_the_frame_is_packed_into_32_bit_pixels_as_a_blit_would(kind, size):
    from relief.systems.window.present import copy_frame, packable

    pygame.display.init()
    try:
        if kind == "xrgb":
            surface = pygame.Surface(size, depth=32)
        elif kind == "xbgr":
            surface = pygame.Surface(size, 0, 32, (0xFF, 0xFF00, 0xFF0000, 0))
        else:
            surface = pygame.Surface(size, pygame.SRCALPHA, 32)
        surface.fill((1, 2, 3, 4))  # what the frame does not cover stays
        rng = np.random.default_rng(len(kind) + size[0])
        fb = rng.integers(0, 256, (5, 7, 3), np.uint8)  # (H, W, 3): 7 x 5
        assert packable(surface)
        want = _blitted(fb, surface)
        copy_frame(fb, surface)
        got = pygame.image.tobytes(surface, "RGBA")
        assert got == pygame.image.tobytes(want, "RGBA")
        w, h = min(7, size[0]), min(5, size[1])
        rgb = np.frombuffer(got, np.uint8).reshape(size[1], size[0], 4)
        np.testing.assert_array_equal(rgb[:h, :w, :3], fb[:h, :w])
    finally:
        pygame.display.quit()


def test_other_surfaces_get_the_blit(monkeypatch):
    import relief.systems.raster.kernels as rk
    from relief.systems.window.present import OffscreenPresent, packable

    pygame.display.init()
    try:
        assert not packable(pygame.Surface((4, 4), depth=24))
        assert not packable(pygame.Surface((4, 4), depth=16))
        assert not packable(pygame.Surface((8, 8), depth=32).subsurface((1, 1, 4, 4)))
        monkeypatch.setitem(rk.DISPATCH, "threads", True)  # a first launch, its helper not done yet
        monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda dispatcher: False)
        assert not packable(pygame.Surface((4, 4), depth=32))
        fb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), np.uint8)
        present = OffscreenPresent(fb)  # blits
        present()
        assert pygame.image.tobytes(present._target, "RGB") == fb.tobytes()
    finally:
        pygame.display.quit()


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_the_pacer_keeps_the_cap_and_does_not_hurry_after_a_stall():
    from relief.systems.window.loop import Pacer

    clock = FakeClock()
    pacer = Pacer(144, clock.now, clock.sleep)
    pacer.tick()  # the first frame sets the beat
    start = clock.t
    for _ in range(144 * 3):
        clock.t += 0.001  # a 1 ms frame: the rest is slept off, to the period, not to the millisecond
        pacer.tick()
    assert 144 * 3 / (clock.t - start) == pytest.approx(144, rel=1e-3)
    clock.t += 0.2  # a stalled frame
    pacer.tick()
    slept = len(clock.slept)
    clock.t += 0.001
    pacer.tick()  # the next frame keeps the period from the stall's end: no burst of short frames
    assert len(clock.slept) == slept + 1 and clock.slept[-1] == pytest.approx(1 / 144 - 0.001)


def test_the_hud_fps_and_ms_cover_the_same_frames():
    from relief.systems.window.present import HUD_REFRESH_S, Window, hud_figures, hud_tick

    window = Window()
    t = 10.0
    hud_tick(window, t, 0.0)  # the first frame starts the count
    assert hud_figures(window) == "  --- fps     --- ms"  # nothing measured yet: no 0.0 fps
    frame_ms = [2.0] * 20 + [50.0] * 5  # a drag: slow frames at the end of the half second
    step = HUD_REFRESH_S * 1.001 / len(frame_ms)  # the 25th frame ends just past the half second
    for ms in frame_ms:
        t += step
        hud_tick(window, t, ms)
    assert window.fps == pytest.approx(len(frame_ms) / HUD_REFRESH_S, rel=0.01)
    assert window.work_ms == pytest.approx(sum(frame_ms) / len(frame_ms))  # not the last frame's 50
    assert window.hud_frames == 0
    assert hud_figures(window) == f"{window.fps:5.1f} fps   {window.work_ms:5.1f} ms"


def test_sdl_is_pointed_at_the_display_there_is_or_refused_before_it_starts():
    from relief.engine.errors import ReliefError
    from relief.systems.window.loop import choose_video_driver

    with pytest.raises(ReliefError, match="neither DISPLAY nor WAYLAND_DISPLAY is set"):
        choose_video_driver({}, "linux")
    env = {"DISPLAY": ":0"}
    assert choose_video_driver(env, "linux") == "x11" and env["SDL_VIDEODRIVER"] == "x11"
    assert choose_video_driver({"WAYLAND_DISPLAY": "wayland-0", "DISPLAY": ":0"}, "linux") is None
    assert choose_video_driver({"SDL_VIDEODRIVER": "dummy"}, "linux") is None  # the user's choice
    assert choose_video_driver({}, "darwin") is None and choose_video_driver({}, "win32") is None


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="DISPLAY and WAYLAND_DISPLAY are Linux's")
@pytest.mark.parametrize("display, said", [(None, "neither DISPLAY nor WAYLAND_DISPLAY is set"),
                                           (":987", "cannot open a window on DISPLAY=:987")])
def test_explore_without_a_reachable_display_is_one_line(display, said):
    """No SDL line of its own (XDG_RUNTIME_DIR) before ours, and no question whether DISPLAY
    is set when it is."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER", "XDG_RUNTIME_DIR")}
    if display is not None:
        env["DISPLAY"] = display
    proc = subprocess.run([sys.executable, "-m", "relief.engine.commands.cli", "explore"], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert said in proc.stderr
