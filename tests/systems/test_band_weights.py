"""Materials by height and slope: materials[].blend fades a band into the next across its edge,
materials[].max_slope_deg gives steep ground to another band; the shading and the splat export
use the same weights."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.commands.cli import main
from relief.engine.components import materials_array
from relief.engine.heightmaps import save_heightmap
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve
from relief.systems.generation.mesh import assign_bands
from relief.systems.shading import SLOPE_RAMP_DEG, band_arrays, band_weights_kernel, slope_successors, spans


def _bands(*rows):
    """Bands from (up_to, blend, max_slope_deg[, water]) rows."""
    return materials_array([{"name": f"b{i}", "up_to": r[0], "color": [i * 50, 0, 0], "kd": 0.8, "ks": 0.1,
                             "shininess": 8.0, "water": r[3] if len(r) > 3 else False, "clear_depth": 0.0,
                             "blend": r[1], "max_slope_deg": r[2]} for i, r in enumerate(rows)])


def _weights(bands, heights, slopes_deg):
    heights = np.asarray(heights, np.float32)
    up = np.cos(np.radians(np.asarray(slopes_deg, np.float64))).astype(np.float32)
    out = np.empty((len(heights), len(bands)), np.float32)
    band_weights_kernel(spans(len(heights)), heights, np.ascontiguousarray(up), *band_arrays(bands), out)
    return out


def test_hard_bands_are_the_renderer_s_first_band_rule_even_out_of_order():
    bands = _bands((0.3, 0, 90), (0.2, 0, 90), (0.7, 0, 90), (0.5, 0, 90))  # up_to not sorted
    h = np.random.default_rng(1).random(2000).astype(np.float32)
    w = _weights(bands, h, np.zeros(2000))
    assert set(np.unique(w)) <= {0.0, 1.0}
    assert np.array_equal(w.argmax(axis=1), assign_bands(h, bands["up_to"]))


def test_a_blend_fades_across_the_edge_and_is_hard_outside_it():
    bands = _bands((0.4, 0.1, 90), (1.0, 0, 90))
    w = _weights(bands, [0.30, 0.35, 0.375, 0.40, 0.425, 0.45, 0.50], np.zeros(7))
    np.testing.assert_allclose(w[:, 1], [0, 0, 0.25, 0.5, 0.75, 1, 1], atol=1e-6)
    np.testing.assert_allclose(w.sum(axis=1), 1, atol=1e-6)


def test_steep_ground_goes_to_the_next_band_that_holds_it_fading_over_the_ramp():
    # water, grass (35 degrees), rock (no limit), snow (40): steep grass and steep snow become rock
    bands = _bands((0.2, 0, 90, True), (0.5, 0, 35), (0.8, 0, 90), (1.0, 0, 40))
    assert slope_successors(bands).tolist() == [-1, 2, -1, 2]
    r = SLOPE_RAMP_DEG
    grass = _weights(bands, [0.3] * 4, [10, 35 - r, 35, 35 + r])
    np.testing.assert_allclose(grass[:, 1], [1, 1, 0.5, 0], atol=1e-5)
    np.testing.assert_allclose(grass[:, 2], [0, 0, 0.5, 1], atol=1e-5)
    snow = _weights(bands, [0.9, 0.9], [20, 70])
    assert snow[0, 3] == 1 and snow[1, 2] == pytest.approx(1)
    water = _weights(bands, [0.1], [60])  # water keeps its share however steep the bed
    assert water[0, 0] == 1


def test_a_chain_of_limits_passes_steep_ground_on_until_a_band_holds_it():
    bands = _bands((0.5, 0, 20), (0.7, 0, 45), (1.0, 0, 90))  # grass -> scree -> rock
    w = _weights(bands, [0.3, 0.3, 0.3], [10, 30, 80])
    np.testing.assert_allclose(w, [[1, 0, 0], [0, 1, 0], [0, 0, 1]], atol=1e-5)


def _cliff(tmp_path):
    """A 33x33 map: flat at 0.5 on the west half, a 60-degree-plus wall, flat again at the top."""
    h = np.full((33, 33), 0.45, np.float32)
    h[:, 17:] = 0.55
    h[:, 16] = 0.5
    save_heightmap(tmp_path / "cliff.png", h, bits=16)
    return tmp_path / "cliff.png"


def test_the_shading_colours_steep_faces_with_the_band_that_holds_them(tmp_path):
    # bands: grass (to 0.6, at most 30 degrees), rock; the wall is far steeper than 30 degrees
    overrides = [f"terrain.heightmap={_cliff(tmp_path)}", "terrain.max_height=40", "terrain.cell_size=1",
                 "render.width=32", "render.height=24", "render.fog=0", "light.ambient=0.5",
                 "materials=[{name: grass, up_to: 0.6, color: [0, 200, 0], max_slope_deg: 30},"
                 " {name: rock, up_to: 1.0, color: [200, 0, 0]}]"]
    world = build_world(apply_overrides(resolve(None), overrides, "test"))
    core_schedule().run(world)
    terrain = world.resource("scene").terrain
    mesh = world.get(terrain, "mesh")
    base = world.get(terrain, "vertex_ambient") / np.float32(0.5)
    col = np.arange(mesh.n_vertices) % 33
    steep = np.degrees(np.arccos(mesh.normals[:, 1])) > 30 + SLOPE_RAMP_DEG
    flat = mesh.normals[:, 1] > 0.999
    assert steep.any() and flat.any() and set(col[steep]) <= {15, 16, 17}
    np.testing.assert_allclose(base[steep], np.broadcast_to([200, 0, 0], base[steep].shape), atol=0.05)
    np.testing.assert_allclose(base[flat], np.broadcast_to([0, 200, 0], base[flat].shape), atol=0.05)


def test_the_splat_map_carries_the_renderer_s_blended_weights(tmp_path):
    from PIL import Image

    preset = ["terrain.size=33", "materials.1.blend=0.05", "materials.2.blend=0.1", "materials.2.max_slope_deg=25"]
    out = tmp_path / "splat.png"
    assert main(["export", *(a for k in preset for a in ("--set", k)), "--map", "splat", "-o", str(out)]) == 0
    files = [out, tmp_path / "splat.1.png"]
    units = np.concatenate([np.asarray(Image.open(f).convert("RGBA")).astype(int) for f in files], axis=-1)[..., :5]
    assert (units.sum(axis=-1) == 255).all()
    from relief.engine.app import scene_heightmap
    from relief.systems.generation.mesh import surface_normals

    p = resolve(None, preset)
    h = scene_heightmap(p)
    up = surface_normals(np.maximum(h, np.float32(0.3)), 1.0, p["terrain"]["max_height"])[..., 1]
    bands = materials_array(p["materials"])
    want = np.empty((h.size, 5), np.float32)
    band_weights_kernel(spans(h.size), h.ravel(), np.ascontiguousarray(up.ravel()), *band_arrays(bands), want)
    assert np.abs(units.reshape(-1, 5) - want * 255).max() <= 1.0
    assert ((units > 0) & (units < 255)).any()  # some pixels are mixed


def test_the_level_of_detail_redoes_only_the_nodes_it_built_and_gets_the_same_materials():
    from relief.systems.shading import base_colors

    world = build_world(apply_overrides(resolve("default"), ["terrain.size=513", "render.lod.max_error_px=1",
                                                             "render.width=320", "render.height=240"], "test"))
    schedule = core_schedule()
    schedule.run(world)
    scene = world.resource("scene")
    terrain, cam = scene.terrain, scene.camera
    lod = world.get(terrain, "lod")
    bands = world.get(terrain, "materials")
    level = float(world.get(terrain, "terrain_shape", "water_level"))
    start, end = np.array(world.get(cam, "camera", "position")), np.array([256.0, 60.0, 300.0])
    partial = grown = 0
    for k in range(10):  # fly down from the framed view: nodes come and go, the buffers grow
        capacity = lod.frame.capacity
        world.set(cam, "camera", "position", start + (end - start) * min(k + 1, 8) / 8 + np.array([0, 0, 6.0 * k]))
        schedule.run(world)
        mesh = world.get(terrain, "mesh")
        cache = world.resource("layered")
        assert cache[0] is mesh and cache[4] == mesh.revision
        partial += mesh.rewritten is not None and len(mesh.rewritten) < len(lod.frame.keys)
        grown += lod.frame.capacity > capacity
        live = np.repeat(lod.frame.keys >= 0, mesh.n_vertices // len(lod.frame.keys))
        np.testing.assert_array_equal(cache[2][1][live], base_colors(mesh, bands, level)[live])
    assert partial >= 5 and grown >= 1  # frames that rebuilt a few nodes, and one that grew the buffers
