"""Faults: a save that fails or is killed leaves the previous file intact; odd window sizes and
slow frames do not break the loop."""

import errno
import os
import signal
import subprocess
import sys
import tempfile
import textwrap

import numpy as np
import pygame
import pytest

from relief.engine.app import run_window
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write
from relief.engine.preset import apply_overrides, defaults


def test_disk_full_keeps_the_previous_file(tmp_path):
    target = tmp_path / "h.png"
    target.write_bytes(b"previous")

    def fill_disk(f):
        f.write(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(ReliefError, match="No space left on device"):
        atomic_write(target, fill_disk)
    assert target.read_bytes() == b"previous"
    assert sorted(os.listdir(tmp_path)) == ["h.png"]


def test_unwritable_folder_is_one_clear_error(tmp_path, monkeypatch):
    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    with pytest.raises(ReliefError, match="cannot write: Permission denied"):
        atomic_write(tmp_path / "x.png", lambda f: f.write(b"x"))


def test_a_process_killed_mid_write_leaves_the_previous_file(tmp_path):
    target = tmp_path / "big.npy"
    target.write_bytes(b"the previous export")
    script = textwrap.dedent(f"""
        import sys, time
        from relief.engine.files import atomic_write
        def slow(f):
            for _ in range(1000):
                f.write(b"x" * (1 << 20))
                f.flush()
                print("writing", flush=True)
                time.sleep(0.01)
        atomic_write({str(target)!r}, slow)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    for _ in range(5):
        assert proc.stdout.readline().strip() == "writing"  # well into the write
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    proc.stdout.close()
    assert target.read_bytes() == b"the previous export"


def test_window_survives_a_1x1_resize_minimising_and_a_slow_frame():
    import time

    sizes = {}

    def on_frame(world, n):
        sizes[n] = world.resource("framebuffer").shape
        if n == 1:
            pygame.event.post(pygame.event.Event(pygame.VIDEORESIZE, w=1, h=1, size=(1, 1)))
        elif n == 3:
            pygame.event.post(pygame.event.Event(pygame.WINDOWMINIMIZED))
            time.sleep(0.6)  # a frame that takes far longer than usual
        elif n == 4:
            pygame.event.post(pygame.event.Event(pygame.WINDOWRESTORED))
            pygame.event.post(pygame.event.Event(pygame.VIDEORESIZE, w=80, h=60, size=(80, 60)))
        if n == 4:
            sizes["dt"] = world.resource("clock").dt_s  # the frame after the slow one

    preset = apply_overrides(defaults(), ["terrain.size=33", "render.width=64", "render.height=48",
                                          "render.shadow_map=128"], "t")
    world = run_window(preset, max_frames=6, on_frame=on_frame)
    assert sizes[2] == (1, 1, 3) and sizes[6] == (60, 80, 3)
    assert sizes["dt"] <= 0.1  # the slow frame was clamped: motion does not jump
    assert not np.isnan(world.resource("depth")).any()
