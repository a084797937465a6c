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
    from relief.systems.window.present import HUD_REFRESH_S, Window, hud_tick

    window = Window()
    t = 10.0
    hud_tick(window, t, 0.0)  # the first frame starts the count
    frame_ms = [2.0] * 20 + [50.0] * 5  # a drag: slow frames at the end of the half second
    step = HUD_REFRESH_S * 1.001 / len(frame_ms)  # the 25th frame ends just past the half second
    for ms in frame_ms:
        t += step
        hud_tick(window, t, ms)
    assert window.fps == pytest.approx(len(frame_ms) / HUD_REFRESH_S, rel=0.01)
    assert window.work_ms == pytest.approx(sum(frame_ms) / len(frame_ms))  # not the last frame's 50
    assert window.hud_frames == 0
