"""The app end to end: change detection, framing, camera control, headless and windowed runs."""

import numpy as np
import pygame
import pytest

from relief.engine.app import build_world, core_schedule, render_frame, run_window
from relief.engine.preset import apply_overrides, defaults
from relief.engine.transform import orbit_angles


def small(*overrides):
    return apply_overrides(defaults(), ["terrain.size=65", "render.width=96", "render.height=72", *overrides], "test")


def test_generation_runs_only_when_its_settings_change():
    world = build_world(small())
    schedule = core_schedule()
    schedule.run(world)
    terrain = world.resource("scene").terrain
    h0, m0 = world.get(terrain, "heightmap"), world.get(terrain, "mesh")
    schedule.run(world)
    schedule.run(world)
    assert world.get(terrain, "heightmap") is h0 and world.get(terrain, "mesh") is m0

    world.set(terrain, "terrain_shape", "max_height", 80.0)  # reshape: new mesh, same heightmap
    schedule.run(world)
    assert world.get(terrain, "heightmap") is h0
    m1 = world.get(terrain, "mesh")
    assert m1 is not m0 and m1.world_pos[:, 1].max() == pytest.approx(80.0)

    world.set(terrain, "terrain_noise", "seed", 9)  # new noise: new heightmap and mesh
    schedule.run(world)
    assert world.get(terrain, "heightmap") is not h0
    assert not np.array_equal(world.get(terrain, "heightmap"), h0)
    assert world.get(terrain, "mesh") is not m1


def test_shading_is_skipped_when_nothing_changed():
    world = build_world(small())
    schedule = core_schedule()
    schedule.run(world)
    terrain = world.resource("scene").terrain
    colors = world.get(terrain, "vertex_colors")
    colors[:] = -1.0  # poison: a shading run would overwrite it
    schedule.run(world)
    assert (colors == -1.0).all()
    world.mark_changed("camera")
    schedule.run(world)
    assert (colors >= 0).all()


def test_auto_framing_shows_the_whole_terrain():
    world = build_world(small())
    core_schedule().run(world)
    cam = world.resource("scene").camera
    m = world.get(cam, "camera", "clip_from_view") @ world.get(cam, "camera", "view_from_world")
    mesh = world.get(world.resource("scene").terrain, "mesh")
    clip = np.c_[mesh.world_pos, np.ones(mesh.n_vertices)] @ m.T
    ndc = clip[:, :3] / clip[:, 3:]
    assert (clip[:, 3] > 0).all() and (np.abs(ndc[:, :2]) < 1).all()
    assert np.abs(ndc[:, 0]).max() > 0.6  # and fills a good part of the frame


def test_render_frame_draws_terrain_over_the_sky():
    frame = render_frame(small())
    assert frame.shape == (72, 96, 3) and frame.dtype == np.uint8
    sky = np.all(frame == np.array(defaults()["render"]["background"], np.uint8), axis=-1)
    assert 0.1 < sky.mean() < 0.9


def test_flat_and_gouraud_differ_but_cover_the_same_pixels():
    g = render_frame(small())
    f = render_frame(small("render.shading=flat"))
    sky = np.array(defaults()["render"]["background"], np.uint8)
    assert np.array_equal(np.all(g == sky, axis=-1), np.all(f == sky, axis=-1))
    assert not np.array_equal(g, f)


@pytest.mark.parametrize("camera", [
    ["camera.position=[32, 5, 32]", "camera.target=[40, 5, 40]"],  # inside the hills
    ["camera.position=[32, -30, 32]", "camera.target=[32, 0, 40]"],  # under the terrain
    ["camera.position=[1.0e+6, 1.0e+6, 1.0e+6]", "camera.target=[32, 0, 32]", "camera.far=1.0e+9"],  # far away
    ["camera.position=[32, 100, 32]", "camera.target=[32, 0, 32]"],  # straight down, up = +y
    ["camera.position=[32, 0.2, -0.3]", "camera.target=[32, 0.2, 5]", "camera.near=0.01"],  # grazing
])
def test_any_camera_renders_without_nan_or_crash(camera):
    world = build_world(small(*camera))
    core_schedule().run(world)
    depth = world.resource("depth")
    assert not np.isnan(depth).any()
    assert (depth[np.isfinite(depth)] > 0).all()


def test_orbit_and_zoom_control():
    world = build_world(small())
    schedule = core_schedule()
    schedule.run(world)
    cam = world.resource("scene").camera
    target = world.get(cam, "camera", "target").copy()
    d0, yaw0, _ = orbit_angles(world.get(cam, "camera", "position"), target)
    inp = world.resource("input")
    inp.orbit_dx = 100.0
    schedule.run(world)
    d1, yaw1, _ = orbit_angles(world.get(cam, "camera", "position"), target)
    assert d1 == pytest.approx(d0) and yaw1 != pytest.approx(yaw0)
    inp.orbit_dx, inp.orbit_dy = 0.0, 1e5  # drag far past the pole: pitch stays below it
    schedule.run(world)
    _, _, pitch = orbit_angles(world.get(cam, "camera", "position"), target)
    assert np.degrees(pitch) <= 89.0 + 1e-9
    inp.orbit_dy, inp.zoom_steps = 0.0, 3.0
    schedule.run(world)
    d2, _, _ = orbit_angles(world.get(cam, "camera", "position"), target)
    assert d2 < d0


def _post(event_type, **attrs):
    pygame.event.post(pygame.event.Event(event_type, **attrs))


def test_window_loop_orbits_zooms_resizes_and_quits():
    log = {}

    def on_frame(world, n):
        cam = world.resource("scene").camera
        target = world.get(cam, "camera", "target")
        log[n] = orbit_angles(world.get(cam, "camera", "position"), target)
        if n == 1:
            _post(pygame.MOUSEMOTION, pos=(50, 50), rel=(40, 0), buttons=(1, 0, 0))
        elif n == 2:
            _post(pygame.MOUSEMOTION, pos=(60, 50), rel=(40, 0), buttons=(0, 0, 0))  # no button: no orbit
        elif n == 3:
            _post(pygame.MOUSEWHEEL, x=0, y=2, precise_x=0.0, precise_y=2.0, flipped=False)
        elif n == 4:
            _post(pygame.VIDEORESIZE, w=120, h=50, size=(120, 50))
        elif n == 6:
            _post(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="\x1b", scancode=41)

    world = run_window(small(), max_frames=50, on_frame=on_frame)
    assert max(log) == 7  # Esc posted after frame 6 ends the loop at frame 7
    assert log[2][1] != pytest.approx(log[1][1])  # the drag changed the yaw
    assert log[3][1] == pytest.approx(log[2][1])  # moving without a button did not
    assert log[4][0] < log[3][0]  # the wheel zoomed in
    assert world.resource("framebuffer").shape == (50, 120, 3)
    assert world.resource("window").frame_surface.get_size() == (120, 50)
    assert world.resource("frame_stats").frame == 7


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


def test_window_reloads_the_preset_file_and_keeps_the_scene_on_a_bad_edit(tmp_path):
    import os
    import time

    from relief.engine.preset import load_preset_file
    from relief.systems.window.reload import PresetWatch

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


def test_the_window_can_tell_a_first_launch_from_a_later_one():
    # The splash says "Compiling..." only when the kernels' on-disk cache is missing.
    from relief.engine.jit import cache_is_warm
    from relief.systems.generation.noise import _perlin_points_kernel, perlin

    perlin(np.zeros(2), np.zeros(2))  # compiled (or loaded) and cached now
    assert cache_is_warm(_perlin_points_kernel) is True
    assert cache_is_warm(object()) is None
