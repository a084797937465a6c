"""The app end to end: change detection, framing, camera control, headless and windowed runs."""

import numpy as np
import pygame
import pytest

from relief.engine.app import build_world, core_schedule, render_frame, run_window
from relief.engine.preset import apply_overrides, defaults
from relief.engine.transform import orbit_angles


def small(*overrides):
    # a flat background without haze: the tests tell terrain from sky by its colour
    return apply_overrides(defaults(), ["terrain.size=65", "render.width=96", "render.height=72", "render.sky=false",
                                        "render.fog=0", *overrides], "test")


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


def test_the_window_can_tell_a_first_launch_from_a_later_one():
    # The splash says "Compiling..." only when the kernels' on-disk cache is missing.
    from relief.engine.jit import cache_is_warm
    from relief.systems.generation.noise import _perlin_points_kernel, perlin

    perlin(np.zeros(2), np.zeros(2))  # compiled (or loaded) and cached now
    assert cache_is_warm(_perlin_points_kernel) is True
    assert cache_is_warm(object()) is None


def test_a_first_launch_says_when_its_first_frame_is_drawn(monkeypatch, capsys):
    from relief.engine.app import warmup

    class Finished:  # a helper that has compiled its share already
        def early(self, world):
            pass

        def system(self, world):
            pass

    seen = []
    monkeypatch.setattr(warmup, "start", lambda: Finished())
    run_window(small(), max_frames=2, on_frame=lambda world, n: seen.append((n, capsys.readouterr().err)))
    # said once, as the first frame is up (before the caller's hook for it runs)
    assert seen[0][0] == 1 and seen[0][1].startswith("relief: first frame after ")
    assert "compiled once: later launches load the renderer from the cache" in seen[0][1]
    assert seen[1] == (2, "")
    monkeypatch.setattr(warmup, "start", lambda: None)  # a warm cache: no helper, nothing to say
    run_window(small(), max_frames=1)
    assert "first frame" not in capsys.readouterr().err
