"""Explore like a game: pan, zoom to the cursor, fly and walk, keys, saving and dropping files."""

import numpy as np
import pygame
import pytest

from relief.engine.app import build_world, core_schedule, run_window
from relief.engine.heightmaps import load_heightmap, save_heightmap
from relief.engine.preset import apply_overrides, defaults, load_preset_file
from relief.systems.camera import KEY_W, KEYS_SHIFT, ground_height
from relief.systems.window.controls import KEY_F, KEY_F1, KEY_F12, KMOD_CTRL


def small(*overrides):
    return apply_overrides(defaults(), ["terrain.size=65", "render.width=96", "render.height=72",
                                        "render.shadow_map=128", *overrides], "test")


def ready():
    world = build_world(small())
    schedule = core_schedule()
    schedule.run(world)
    return world, schedule


def cam(world):
    c = world.resource("scene").camera
    return world.get(c, "camera", "position").copy(), world.get(c, "camera", "target").copy()


def test_key_codes_match_pygame():
    assert (KEY_F, KEY_F1, KEY_F12, KMOD_CTRL) == (pygame.K_f, pygame.K_F1, pygame.K_F12, pygame.KMOD_CTRL)
    assert KEY_W == pygame.K_w and KEYS_SHIFT == (pygame.K_LSHIFT, pygame.K_RSHIFT)


def test_pan_moves_camera_and_target_together():
    world, schedule = ready()
    p0, t0 = cam(world)
    world.resource("input").pan_dx = 30.0
    schedule.run(world)
    p1, t1 = cam(world)
    np.testing.assert_allclose(p1 - p0, t1 - t0, atol=1e-9)
    assert np.linalg.norm(p1 - p0) > 1.0


def test_zoom_keeps_the_point_under_the_cursor():
    from relief.systems.camera import _point_under_cursor

    world, schedule = ready()
    cursor = (30, 50)
    before = _point_under_cursor(world, cursor)
    assert before is not None
    inp = world.resource("input")
    inp.cursor, inp.zoom_steps = cursor, 2.0
    p0, _ = cam(world)
    schedule.run(world)
    p1, _ = cam(world)
    after = _point_under_cursor(world, cursor)
    assert np.linalg.norm(p1 - before) < np.linalg.norm(p0 - before)  # closer to that point
    assert np.linalg.norm(after - before) < 1.5  # and it is still under the cursor


def fly_for(dts, *keys):
    world, schedule = ready()
    world.resource("controls").fly = True
    world.resource("input").keys_down.update(keys)
    start, _ = cam(world)
    for dt in dts:
        world.resource("clock").dt_s = dt
        schedule.run(world)
    return world, start


def test_fly_speed_is_time_based():
    a, start_a = fly_for([0.1], KEY_W)
    b, start_b = fly_for([0.025] * 4, KEY_W)
    da = np.linalg.norm(cam(a)[0] - start_a)
    db = np.linalg.norm(cam(b)[0] - start_b)
    assert da > 0.5 and db == pytest.approx(da, rel=1e-6)
    c, start_c = fly_for([0.1], KEY_W, KEYS_SHIFT[0])
    assert np.linalg.norm(cam(c)[0] - start_c) == pytest.approx(4 * da, rel=1e-6)


def test_walk_stops_at_the_edge_of_the_map():
    """Walking past the map's edge (toward -x here) stops at it instead of walking into the sky."""
    world, schedule = ready()
    controls = world.resource("controls")
    controls.fly = controls.walk = True
    world.resource("input").keys_down.update({KEY_W, KEYS_SHIFT[0]})
    mesh = world.get(world.resource("scene").terrain, "mesh")
    c = world.resource("scene").camera
    world.set(c, "camera", "position", [3.0, 50.0, 32.0])
    world.set(c, "camera", "target", [-7.0, 50.0, 32.0])
    for _ in range(20):
        world.resource("clock").dt_s = 0.1
        schedule.run(world)
    p, t = cam(world)
    assert p[0] == pytest.approx(0.0) and p[2] == pytest.approx(32.0)
    assert p[1] == pytest.approx(ground_height(mesh, p[0], p[2]) + controls.walk_height, abs=1e-6)
    assert t[0] < p[0]  # still looking the way it walked


def test_walk_keeps_a_height_above_the_ground():
    world, schedule = ready()
    controls = world.resource("controls")
    controls.fly = controls.walk = True
    world.resource("input").keys_down.add(KEY_W)
    mesh = world.get(world.resource("scene").terrain, "mesh")
    # Start over the middle of the map, looking along +x.
    c = world.resource("scene").camera
    world.set(c, "camera", "position", [10.0, 50.0, 32.0])
    world.set(c, "camera", "target", [20.0, 50.0, 32.0])
    for _ in range(5):
        world.resource("clock").dt_s = 0.05
        schedule.run(world)
        p, _ = cam(world)
        assert p[1] == pytest.approx(ground_height(mesh, p[0], p[2]) + controls.walk_height, abs=1e-6)


def test_orbit_never_goes_below_the_ground():
    world, schedule = ready()
    mesh = world.get(world.resource("scene").terrain, "mesh")
    inp = world.resource("input")
    for _ in range(4):
        inp.orbit_dy = -5000.0  # drag hard towards and past the horizon
        inp.zoom_steps = 6.0
        schedule.run(world)
        p, _ = cam(world)
        assert p[1] >= ground_height(mesh, p[0], p[2])


def test_window_keys_files_and_drops(tmp_path):
    good = tmp_path / "drop.png"
    save_heightmap(good, np.tile(np.linspace(0, 1, 40, dtype=np.float32), (40, 1)))
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    log = {}

    def key(k, mod=0):
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=k, mod=mod, unicode="", scancode=0))

    def on_frame(world, n):
        controls = world.resource("controls")
        terrain = world.resource("scene").terrain
        heights = world.get(terrain, "heightmap")
        log[n] = dict(fly=controls.fly, help=controls.show_help, message=controls.message,
                      shape=heights.shape, heights=heights.copy(), camera=cam(world))
        if n == 1:
            world.insert_resource("save_folder", tmp_path)
            key(pygame.K_f)
        elif n == 2:
            key(pygame.K_ESCAPE)  # leaves fly mode, does not quit
        elif n == 3:
            key(pygame.K_h)
            key(pygame.K_s, pygame.KMOD_LCTRL)
            key(pygame.K_F12)
        elif n == 4:
            key(pygame.K_p, pygame.KMOD_LCTRL)
        elif n == 5:
            pygame.event.post(pygame.event.Event(pygame.DROPFILE, file=str(bad)))
        elif n == 6:
            pygame.event.post(pygame.event.Event(pygame.DROPFILE, file=str(good)))

    run_window(small(), max_frames=9, on_frame=on_frame)
    assert log[2]["fly"] and not log[3]["fly"] and max(log) == 9
    assert log[4]["help"]
    assert sorted(p.name for p in tmp_path.glob("relief-*")) == [
        "relief-heightmap-001.png", "relief-preset-001.yaml", "relief-screenshot-001.png"]
    saved_heights = load_heightmap(tmp_path / "relief-heightmap-001.png")
    np.testing.assert_allclose(saved_heights, log[3]["heights"], atol=0.5 / 65535 + 1e-7)  # 16-bit, exact
    assert "not opened" in log[6]["message"] and log[6]["shape"] == (65, 65)  # the bad drop kept the terrain
    assert log[7]["shape"] == (40, 40) and "opened drop.png" in log[7]["message"]
    saved = load_preset_file(tmp_path / "relief-preset-001.yaml")
    np.testing.assert_allclose(saved["camera"]["position"], log[4]["camera"][0], atol=1e-5)
    np.testing.assert_allclose(saved["camera"]["target"], log[4]["camera"][1], atol=1e-5)
    assert saved["description"].startswith("saved from relief explore")  # not the original's, now stale


def test_names_never_overwrite(tmp_path):
    from relief.systems.window.controls import free_name

    (tmp_path / "relief-screenshot-001.png").write_bytes(b"x")
    assert free_name("relief-screenshot", ".png", tmp_path).name == "relief-screenshot-002.png"


def test_light_keys_say_what_they_did_and_the_timings_wrap():
    from relief.engine.keys import KEY_L, KEY_SPACE
    from relief.systems.window.present import _systems_lines

    world, schedule = ready()
    controls = world.resource("controls")
    for key, said in ((KEY_SPACE, "light orbit on"), (KEY_SPACE, "light orbit off"), (KEY_L, "light fixed at")):
        world.resource("input").press(key, 0)
        schedule.run(world)
        assert controls.message.startswith(said)
        world.resource("input").clear()
    controls.show_systems = True
    world.mark_changed("camera")  # every per-view system runs
    schedule.run(world)
    lines = _systems_lines(world, 200)
    assert len(lines) > 1 and all(len(line) <= (200 - 16) // 8 for line in lines)
    assert "raster" in " ".join(lines)
