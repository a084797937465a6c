"""Live preset reload in the window: a good edit applies only what changed, a bad one is shown
and changes nothing."""

import os
import time

import numpy as np
import pytest

from relief.engine.app import run_window
from relief.engine.preset import load_preset_file
from relief.systems.window.reload import PresetWatch


def test_window_reloads_the_preset_file_and_keeps_the_scene_on_a_bad_edit(tmp_path):
    path = tmp_path / "live.yaml"
    path.write_text("terrain: {size: 33, seed: 1}\nrender: {width: 64, height: 48, shadow_map: 128}\n")
    watch = PresetWatch(path)
    seen = {}

    def edit(text, n):
        path.write_text(text)
        os.utime(path, ns=(time.time_ns() + n * 10**9, time.time_ns() + n * 10**9))  # a new stamp
        watch.next_check = 0.0

    def on_frame(world, n):
        terrain = world.resource("scene").terrain
        seen[n] = (world.get(terrain, "heightmap").copy(), watch.error, watch.reloads,
                   world.get(world.resource("scene").camera, "camera", "position").copy())
        if n == 2:
            edit("terrain: {size: 33, seed: 2}\nrender: {width: 64, height: 48, shadow_map: 128}\n", 1)
        elif n == 4:
            edit("terrain: {size: 33, seed: [oops\n", 2)
        elif n == 6:
            edit("terrain: {size: 33, seed: 2}\nlight: {ambient: 0.5}\nrender: {width: 64, height: 48, shadow_map: 128}\n", 3)

    world = run_window(load_preset_file(path), max_frames=8, on_frame=on_frame, watch=watch)
    assert not np.array_equal(seen[2][0], seen[3][0])  # the new seed regenerated the terrain
    assert seen[3][2] == 1 and seen[3][1] is None
    assert "YAML syntax error" in seen[5][1]  # the bad edit is reported ...
    assert np.array_equal(seen[5][0], seen[3][0])  # ... and the scene is kept
    assert seen[7][1] is None and seen[7][2] == 2  # a good edit clears the error
    assert np.array_equal(seen[7][0], seen[3][0])  # only the light changed: same terrain
    np.testing.assert_allclose(seen[7][3], seen[3][3])  # and the camera stayed where it was
    assert world.get(world.resource("scene").light, "light", "ambient") == pytest.approx(0.5)
