"""The light: orbit animation, "fix light at camera", window keys."""

import math

import numpy as np
import pygame
import pytest

from relief.engine.app import build_world, core_schedule, run_window
from relief.engine.preset import apply_overrides, defaults
from relief.engine.transform import orbit_angles
from relief.systems.light import KEY_FIX_LIGHT, KEY_TOGGLE_ORBIT


def small(*overrides):
    return apply_overrides(defaults(), ["terrain.size=33", "render.width=64", "render.height=48",
                                        "render.shadow_map=128", *overrides], "test")


def run_at(world, schedule, t):
    world.resource("clock").time_s = t
    schedule.run(world)


def light_azimuth_elevation(world):
    lt = world.resource("scene").light
    to_light = -np.asarray(world.get(lt, "light", "direction"))
    _, azimuth, elevation = orbit_angles(to_light, np.zeros(3))
    return azimuth, math.degrees(elevation)


@pytest.mark.parametrize("clockwise", [False, True])
def test_directional_orbit_turns_once_per_period_at_its_elevation(clockwise):
    world = build_world(small("light.orbit.enabled=true", "light.orbit.period_s=8", "light.orbit.elevation_deg=20",
                              f"light.orbit.clockwise={str(clockwise).lower()}"))
    schedule = core_schedule()
    run_at(world, schedule, 0.0)  # builds the terrain
    run_at(world, schedule, 0.0)  # the orbit starts here
    az0, el0 = light_azimuth_elevation(world)
    assert el0 == pytest.approx(20.0)
    run_at(world, schedule, 2.0)  # a quarter period later
    az1, el1 = light_azimuth_elevation(world)
    turn = (az1 - az0 + math.pi) % (2 * math.pi) - math.pi
    assert turn == pytest.approx(math.pi / 2 if clockwise else -math.pi / 2)
    assert el1 == pytest.approx(20.0)
    run_at(world, schedule, 8.0)  # a full period: back where it started
    assert light_azimuth_elevation(world)[0] == pytest.approx(az0)


def test_point_light_orbits_the_terrain_centre_at_constant_radius():
    world = build_world(small("light.type=point", "light.orbit.enabled=true", "light.orbit.period_s=4"))
    schedule = core_schedule()
    run_at(world, schedule, 0.0)
    run_at(world, schedule, 0.0)
    lt = world.resource("scene").light
    centre = world.get(lt, "light", "orbit.centre").copy()
    mesh = world.get(world.resource("scene").terrain, "mesh")
    np.testing.assert_allclose(centre[[0, 2]], [16.0, 16.0])  # the middle of a 33-sample map
    r0 = np.linalg.norm(world.get(lt, "light", "position") - centre)
    shadow = world.get(lt, "shadow")
    passes = shadow.passes
    for t in (0.5, 1.0, 3.3):
        run_at(world, schedule, t)
        assert np.linalg.norm(world.get(lt, "light", "position") - centre) == pytest.approx(r0)
    assert shadow.passes == passes + 3  # the shadow map follows the light every frame
    assert mesh.n_vertices == 33 * 33


def test_orbit_is_time_based_not_frame_based():
    a = build_world(small("light.orbit.enabled=true"))
    b = build_world(small("light.orbit.enabled=true"))
    sa, sb = core_schedule(), core_schedule()
    for world, schedule, times in ((a, sa, [0.0, 0.0, 3.0]), (b, sb, [0.0, 0.0, 0.5, 1.0, 1.7, 2.2, 3.0])):
        for t in times:
            run_at(world, schedule, t)
    np.testing.assert_allclose(light_azimuth_elevation(a), light_azimuth_elevation(b))


def test_fix_light_at_camera_key_for_both_light_types():
    for kind in ("directional", "point"):
        world = build_world(small(f"light.type={kind}", "light.orbit.enabled=true"))
        schedule = core_schedule()
        run_at(world, schedule, 0.0)
        scene = world.resource("scene")
        shadow = world.get(scene.light, "shadow")
        passes = shadow.passes
        world.resource("input").press(KEY_FIX_LIGHT)
        run_at(world, schedule, 0.0)
        cam_pos = world.get(scene.camera, "camera", "position")
        forward = world.get(scene.camera, "camera", "target") - cam_pos
        if kind == "point":
            np.testing.assert_allclose(world.get(scene.light, "light", "position"), cam_pos)
        else:
            d = world.get(scene.light, "light", "direction")
            np.testing.assert_allclose(d / np.linalg.norm(d), forward / np.linalg.norm(forward), atol=1e-12)
        assert not world.get(scene.light, "light", "orbit.enabled")  # fixing the light stops the orbit
        assert shadow.passes == passes + 1  # and the shadow map is rebuilt in the same frame


def test_keys_match_pygame_and_space_toggles_the_orbit_in_the_window():
    assert (KEY_TOGGLE_ORBIT, KEY_FIX_LIGHT) == (pygame.K_SPACE, pygame.K_l)
    seen = []

    def on_frame(world, n):
        lt = world.resource("scene").light
        seen.append((bool(world.get(lt, "light", "orbit.enabled")), world.get(lt, "light", "direction").copy()))
        if n in (2, 5):
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_SPACE, mod=0, unicode=" ", scancode=44))
        world.resource("clock").time_s += 0.5  # as if half a second passed per frame

    run_window(small(), max_frames=8, on_frame=on_frame)
    enabled = [e for e, _ in seen]
    assert enabled == [False, False, True, True, True, False, False, False]
    assert not np.allclose(seen[3][1], seen[4][1])  # orbiting: the light moved
    assert np.allclose(seen[6][1], seen[7][1])  # stopped: it stays
