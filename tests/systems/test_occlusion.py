"""render.ao: ambient occlusion, the share of the sky each point of the terrain sees, swept from
the heightmap when the terrain changes, scaling the ambient term only."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule, render_frame
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve
from relief.systems.shadow.heightfield import sky_visibility

SMALL = ["render.width=160", "render.height=120", "render.sky=false", "render.fog=0"]


def test_open_ground_sees_the_whole_sky_and_a_pit_less_at_its_bottom():
    assert np.array_equal(sky_visibility(np.zeros((33, 33), np.float32), 1.0), np.ones((33, 33), np.float32))
    x = np.linspace(-1.0, 1.0, 65)
    bowl = (20.0 * (x[None, :] ** 2 + x[:, None] ** 2)).astype(np.float32)
    v = sky_visibility(bowl, 1.0)
    assert v[32, 32] < 0.75 < 0.9 < v[0, 32]  # the bottom sees a third less sky than the rim
    # a wall on one side hides at most the half of the sky behind it, and less further off
    wall = np.zeros((33, 65), np.float32)
    wall[:, :8] = 60.0
    w = sky_visibility(wall, 1.0)
    assert 0.45 < w[16, 9] < w[16, 30] < w[16, 60] <= 1.0


def test_occlusion_darkens_the_ambient_light_in_valleys_and_only_that():
    dark = ["light.color=[0, 0, 0]"]  # the ambient term alone
    plain = render_frame(resolve(None, [*SMALL, *dark])).astype(int)
    occluded = render_frame(resolve(None, [*SMALL, *dark, "render.ao=1"])).astype(int)
    terrain = np.any(plain != np.array([135, 180, 225]), axis=2)
    assert (occluded <= plain).all()
    assert (occluded[terrain] < plain[terrain]).any(axis=1).mean() > 0.3
    # half the strength, about half the darkening
    half = render_frame(resolve(None, [*SMALL, *dark, "render.ao=0.5"])).astype(int)
    np.testing.assert_allclose((plain - half)[terrain].mean(), 0.5 * (plain - occluded)[terrain].mean(), rtol=0.1)
    # the lit terms are untouched: with no ambient, occlusion changes nothing
    lit = [*SMALL, "light.ambient=0"]
    assert np.array_equal(render_frame(resolve(None, lit)), render_frame(resolve(None, [*lit, "render.ao=1"])))


@pytest.mark.parametrize("shading", ["gouraud", "phong", "flat"])
def test_every_shading_mode_takes_the_occlusion(shading):
    base = [*SMALL, "light.color=[0, 0, 0]", f"render.shading={shading}"]
    plain = render_frame(resolve(None, base)).astype(int)
    occluded = render_frame(resolve(None, [*base, "render.ao=1"])).astype(int)
    assert (occluded <= plain).all() and (occluded < plain).any()


def test_the_sky_is_swept_once_per_terrain_and_follows_the_level_of_detail():
    world = build_world(apply_overrides(resolve(None), [*SMALL, "terrain.size=513", "render.lod.max_error_px=1",
                                                        "render.ao=0.8"], "test"))
    schedule = core_schedule()
    schedule.run(world)
    sky = world.resource("sky_visibility")
    scene = world.resource("scene")
    for _ in range(3):  # the camera moves: new nodes, the same sky
        world.set(scene.camera, "camera", "position",
                  world.get(scene.camera, "camera", "position") + np.array([0.0, -30.0, -50.0]))
        schedule.run(world)
        assert world.resource("sky_visibility") is sky
    mesh = world.get(scene.terrain, "mesh")
    lod = world.get(scene.terrain, "lod")
    live = np.repeat(lod.frame.keys >= 0, mesh.n_vertices // len(lod.frame.keys))
    scale = world.resource("layered")[2][5]
    assert (scale[live] <= 1.0).all() and (scale[live] < 0.9).any()


def test_a_new_terrain_gets_its_own_sky():
    from relief.engine.scene import apply_preset

    first = resolve(None, [*SMALL, "render.ao=1"])
    second = resolve(None, [*SMALL, "render.ao=1", "terrain.seed=7"])
    world = build_world(first)
    schedule = core_schedule()
    schedule.run(world)
    apply_preset(world, second, first)  # as the panel's new-seed button does
    schedule.run(world)
    fresh = build_world(second)
    core_schedule().run(fresh)
    np.testing.assert_array_equal(world.resource("sky_visibility")[2], fresh.resource("sky_visibility")[2])
    # the vertices' ambient scales are the new terrain's (the camera, kept live, frames differently)
    np.testing.assert_array_equal(world.resource("layered").buffers[5], fresh.resource("layered").buffers[5])
