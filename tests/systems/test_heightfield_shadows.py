"""Heightfield shadows: the horizon sweep against a plain ray caster, exact cases, the per-pixel
test in renders (shaded share and acne against the reference) and when the sweep runs."""

import math

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve
from relief.systems.shadow.heightfield import (
    BIG,
    LEVEL_TEXEL_PX,
    ShadowField,
    clearance,
    field_atlas,
    field_levels,
    field_step,
)

from ..shadow_truth import compare, ray_cast_hidden


def _to_light(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), math.sin(e), math.cos(e) * math.sin(a)])


def _samples(y: np.ndarray, cell: float) -> np.ndarray:
    rows, cols = y.shape
    r, c = np.mgrid[0:rows, 0:cols]
    return np.stack([c * cell, y, r * cell], axis=-1).reshape(-1, 3).astype(np.float64)


# Every octant of azimuth (both dominant axes, both signs, and both ways across the mesh's
# diagonals, where the ray crosses a crease inside the cell or not), and the diagonal itself.
AZIMUTHS = (10.0, 35.0, 45.0, 80.0, 100.0, 150.0, 200.0, 250.0, 290.0, 330.0)


@pytest.fixture(scope="module")
def real_ground():
    """96² samples of the shared USGS map, 60 units high: real ridges and valleys."""
    from relief.engine.app import scene_heightmap

    return (scene_heightmap(resolve("usgs-real1"))[100:196, 200:296] * 60.0).astype(np.float32)


@pytest.mark.parametrize("azimuth", AZIMUTHS)
@pytest.mark.parametrize("elevation", [10.0, 25.0])
def test_the_sweep_agrees_with_ray_casting_at_every_sample(real_ground, azimuth, elevation):
    y = real_ground
    to_light = _to_light(azimuth, elevation)
    c = clearance(y, 1.0, to_light)
    truth = ray_cast_hidden(y.astype(np.float64), 1.0, _samples(y, 1.0), to_light, faces=False).reshape(y.shape)
    ours = c < 0
    # The sweep interpolates the shadow's top between samples, so a sample on a shadow's edge
    # may go either way (~1 %); without the creases inside cells it would be 2.7-3.3 % here.
    assert (ours != truth).mean() < 0.02, f"{(ours != truth).mean():.3%} of samples disagree"
    assert abs(ours.mean() - truth.mean()) < 0.01


def test_a_wall_casts_a_shadow_of_the_exact_length_and_depth():
    y = np.zeros((64, 9), np.float32)
    y[10, :] = 6.0  # a wall across the map at row 10
    elevation = 30.0
    c = clearance(y, 1.0, _to_light(270.0, elevation))  # the light towards -z: the shadow falls to +z
    length = 6.0 / math.tan(math.radians(elevation))  # 10.39 cells
    col = c[:, 4]
    hidden = np.flatnonzero(col < 0)
    assert hidden.min() == 11 and hidden.max() == 10 + math.floor(length)
    assert col[0] == BIG and (col[:11] > 0).all()  # the map's edge: nothing upstream; the wall is lit
    # In its shadow a point is as far below the ray from the wall's top as that ray has come down.
    d = np.arange(1, 11)
    np.testing.assert_allclose(col[10 + d], d * math.tan(math.radians(elevation)) - 6.0, atol=1e-5)


def test_lit_slopes_never_shadow_themselves():
    rows, cols = 40, 50
    r, c = np.mgrid[0:rows, 0:cols]
    for azimuth in AZIMUTHS:
        to_light = _to_light(azimuth, 8.0)
        # A plane falling towards the light (facing it), and one rising towards it more gently than the rays.
        for slope in (-0.5, 0.1):  # tan(8°) = 0.14
            y = (slope * (c * to_light[0] + r * to_light[2]) / math.hypot(to_light[0], to_light[2])).astype(np.float32)
            assert (clearance(y, 1.0, to_light) > 0).all(), (azimuth, slope)


def test_a_light_straight_above_hides_nothing():
    y = np.random.default_rng(1).random((20, 20)).astype(np.float32) * 10
    assert (clearance(y, 1.0, np.array([0.0, 1.0, 0.0])) == BIG).all()


def test_big_maps_sweep_every_kth_sample():
    assert field_step((4097, 4097)) == 1
    assert field_step((4098, 300)) == 2
    assert field_step((16385, 16385)) == 4
    h = np.random.default_rng(2).random((9, 9)).astype(np.float32)
    f = ShadowField.of_heightmap(h, 2.0, 10.0, 0.5)
    assert f.step == 1 and f.spacing == 2.0
    np.testing.assert_allclose(f.surface, np.maximum(h, 0.5) * 10.0, rtol=1e-6)


def _scene(*overrides, size=(160, 120)):
    base = ["render.shadow_filter=none", "light.direction=[1.0, -0.4, -0.2]",
            f"render.width={size[0]}", f"render.height={size[1]}"]
    return apply_overrides(resolve("default"), [*base, *overrides], "test")


@pytest.mark.parametrize("source", ["default", "usgs-real1"])
def test_renders_shade_what_a_ray_caster_shades_without_acne(source):
    preset = apply_overrides(resolve(source), ["render.shadow_filter=none", "light.direction=[1.0, -0.4, -0.2]",
                                               "render.width=400", "render.height=300"], "test")
    r = compare(preset)
    assert abs(r["shaded_pct"] - r["truth_pct"]) < 1.0, r
    assert r["disagree_pct"] < 4.0, r  # 1.9 and 2.6 %, on shadows' edges
    # Acne: isolated shadowed pixels amid lit ones with no true shadow within a cell. The one or
    # two specks the reference lights are a fraction of a cell from a true shadow.
    assert r["acne"] == 0 and r["edge_specks"] <= 0.0005 * r["pixels"], r
    # The shadow map, on the same scene, is what the heightfield replaced: it fares worse.
    m = compare(apply_overrides(preset, ["render.shadow_method=map"], "test"))
    assert m["disagree_pct"] > r["disagree_pct"] and m["acne"] > 0


@pytest.mark.slow
def test_no_acne_at_3840x2160():
    """At 4K a cell of the USGS map spans several pixels. The few isolated shadowed pixels the ray
    caster lights (22 of 8.3 M) all lie within a cell of a true shadow: thin shadows between
    samples, drawn at the samples' resolution. None is acne on lit ground (the shadow map
    leaves ~190 such specks here)."""
    preset = apply_overrides(resolve("usgs-real1"), ["render.shadow_filter=none", "light.direction=[1.0, -0.4, -0.2]",
                                                     "render.width=3840", "render.height=2160"], "test")
    r = compare(preset, sample=20_000)  # the specks are counted over every pixel
    assert r["acne"] == 0 and r["edge_specks"] <= 5e-6 * 3840 * 2160, r
    assert abs(r["shaded_pct"] - r["truth_pct"]) < 1.0 and r["disagree_pct"] < 4.0, r


@pytest.mark.parametrize("light", [[], ["light.type=point", "light.position=[100, 90, 300]"]],
                         ids=["directional", "point"])
def test_the_level_of_detail_is_shaded_at_the_true_surface(light):
    # Its coarse triangles stand off the full-resolution surface; their pixels are tested (and
    # judged) at the true surface where they are, so the coarse mesh shadows no more.
    lod = compare(_scene("terrain.size=513", "render.lod.max_error_px=1", *light, size=(400, 300)))
    assert abs(lod["shaded_pct"] - lod["truth_pct"]) < 1.0, lod
    assert lod["acne"] == 0 and lod["edge_specks"] <= 0.0005 * lod["pixels"], lod


def _world(*overrides):
    world = build_world(_scene(*overrides))
    schedule = core_schedule()
    schedule.run(world)
    return world, schedule


def test_the_sweep_runs_when_the_light_moves_and_not_when_the_camera_does():
    world, schedule = _world()
    lt = world.resource("scene").light
    field = world.get(lt, "shadow")
    assert isinstance(field, ShadowField) and field.passes == 1
    cam = world.resource("scene").camera
    pos = world.get(cam, "camera", "position").copy()
    world.set(cam, "camera", "position", pos + np.array([5.0, 0.0, 0.0]))
    schedule.run(world)
    assert world.get(lt, "shadow").passes == 1
    world.set(lt, "light", "direction", [0.8, -0.5, 0.3])
    schedule.run(world)
    assert world.get(lt, "shadow").passes == 2


def test_a_point_light_is_swept_too_and_keeps_its_shadow_map_with_the_map_method():
    from relief.systems.shadow import ShadowField, ShadowMap

    world, schedule = _world("light.type=point", "light.position=[40, 90, 40]")
    lt = world.resource("scene").light
    assert isinstance(world.get(lt, "shadow"), ShadowField) and world.get(lt, "shadow").point
    passes = world.get(lt, "shadow").passes
    world.set(lt, "light", "position", [60.0, 90.0, 40.0])  # the light moves: swept again
    schedule.run(world)
    assert world.get(lt, "shadow").passes == passes + 1
    world, _ = _world("light.type=point", "light.position=[40, 90, 40]", "render.shadow_method=map")
    assert isinstance(world.get(world.resource("scene").light, "shadow"), ShadowMap)


def test_soft_edges_leave_level_lit_ground_wholly_lit():
    flat = "terrain.max_height=0.001"  # level ground: nothing casts a shadow
    for filt in ("pcf3", "pcf5"):
        on, _ = _world(flat, f"render.shadow_filter={filt}")
        off, _ = _world(flat, f"render.shadow_filter={filt}", "render.shadows=false")
        diff = np.abs(on.resource("framebuffer").astype(np.int16) - off.resource("framebuffer").astype(np.int16))
        assert diff.max() <= 1


def test_soft_edges_widen_with_the_distance_to_what_casts_them():
    def penumbra(wall: float) -> np.ndarray:
        y = np.zeros((200, 5), np.float32)
        y[5, :] = wall  # a wall across the map; the light at 20° towards -z
        field = ShadowField(1, 1.0, y, np.empty_like(y), block=np.empty((*y.shape, 4), np.float32))
        field.light(_to_light(270.0, 20.0), 2)
        bottom, top = field.block[:, 2, 0], field.block[:, 2, 1]  # under the disk's lower and upper edge
        assert (bottom <= top).all()
        return np.flatnonzero((bottom < 0) & (top >= 0))  # part of the disk seen

    t, w = math.radians(20.0), math.radians(3.0)
    for wall in (10.0, 20.0):  # the penumbra runs from wall / tan(20° + 3°) to wall / tan(20° - 3°)
        rows = penumbra(wall)
        assert abs(rows.min() - 5 - wall / math.tan(t + w)) <= 1 and abs(rows.max() - 5 - wall / math.tan(t - w)) <= 1
        assert (np.diff(rows) == 1).all()


def test_soft_edges_blend_between_lit_and_shadowed():
    hard, _ = _world()
    soft, _ = _world("render.shadow_filter=pcf5")
    lit, _ = _world("render.shadows=false")
    a, b, c = (w.resource("framebuffer").astype(np.int16) for w in (hard, soft, lit))
    between = (np.abs(b - a).max(-1) > 2) & (np.abs(b - c).max(-1) > 2)
    assert between.mean() > 0.005  # penumbra pixels: neither the hard shadow nor the lit colour


@pytest.mark.parametrize("source, position", [("default", "[20, 70, 128]"), ("usgs-real1", "[30, 90, 250]")])
def test_a_point_light_shades_what_a_ray_caster_shades_without_acne(source, position):
    # The ray caster follows each pixel's own ray to the light. The point light's sweep shades
    # within a point of it (default 28.8 % against 28.5 %); its shadow map, which misses the
    # occluders a texel or two from what they hide at a grazing light, shaded 11 %.
    preset = apply_overrides(resolve(source), ["render.shadow_filter=none", "light.type=point",
                                               f"light.position={position}", "render.width=400",
                                               "render.height=300"], "test")
    r = compare(preset)
    assert r["pixels"] > 10000 and r["truth_pct"] > 5.0, r
    assert abs(r["shaded_pct"] - r["truth_pct"]) < 1.0, r
    assert r["disagree_pct"] < 4.0, r
    assert r["acne"] == 0 and r["edge_specks"] <= 0.0005 * r["pixels"], r
    # the shadow map (shadow_method map) has no acne either, but leaks
    m = compare(apply_overrides(preset, ["render.shadow_method=map"], "test"))
    assert m["acne"] <= 0.0005 * m["pixels"], m
    assert m["disagree_pct"] > r["disagree_pct"], m


def test_a_point_light_s_sweep_agrees_with_ray_casting_at_every_sample(real_ground):
    from relief.systems.shadow.heightfield import ShadowField

    from ..shadow_truth import ray_cast_hidden_point

    y = real_ground
    top = float(y.max())
    field = ShadowField.of_heightmap(y / top, 1.0, top, None, point=True)
    rows, cols = y.shape
    # over the map, and beyond its edge (rays that leave it)
    for light in ([0.3 * cols, 1.6 * top, 0.4 * rows], [1.3 * cols, 1.2 * top, 0.5 * rows]):
        field.light_point(np.array(light), 0)
        truth = ray_cast_hidden_point(y.astype(np.float64), 1.0, _samples(y, 1.0), np.array(light),
                                      faces=False).reshape(y.shape)
        ours = field.block[..., 0] < 0
        assert 0.05 < truth.mean() < 0.95
        assert (ours != truth).mean() < 0.02, f"{(ours != truth).mean():.3%} of samples disagree"
        assert abs(ours.mean() - truth.mean()) < 0.01


def test_the_point_light_reference_is_the_directional_one_for_a_far_light():
    from ..shadow_truth import ray_cast_hidden_point, surface_at, surface_heights

    world = build_world(_scene())
    core_schedule().run(world)
    y, cell = surface_heights(world)
    rng = np.random.default_rng(0)
    x, z = rng.uniform(0, 256, 3000), rng.uniform(0, 256, 3000)
    points = np.stack([x, surface_at(y, cell, x, z), z], axis=1)
    to_light = np.array([-1.0, 0.4, 0.2]) / np.linalg.norm([-1.0, 0.4, 0.2])
    far = ray_cast_hidden_point(y, cell, points, np.array([128.0, 0.0, 128.0]) + 1e6 * to_light)
    assert 0.1 < far.mean() < 0.9 and np.array_equal(far, ray_cast_hidden(y, cell, points, to_light))


# -- the coarser levels a field keeps for the level of detail ------------------------------------
@pytest.fixture(scope="module")
def wide_ground():
    """300 x 271 samples of the shared USGS map (normalised): three levels of a field."""
    from relief.engine.app import scene_heightmap

    return np.ascontiguousarray(scene_heightmap(resolve("usgs-real1"))[150:450, 100:371], np.float32)


def _field(h, soft, point=False, pyramid=True, light=(0.7, 0.45, -0.3)):
    f = ShadowField.of_heightmap(h, 1.5, 30.0, None, point=point, pyramid=pyramid)
    if point:
        f.light_point(np.array([40.0, 80.0, 150.0]), soft)
    else:
        to_light = np.asarray(light, np.float64)
        f.light(to_light / np.linalg.norm(to_light), soft)
    return f


@pytest.mark.parametrize("shape", [(257, 257), (300, 200)])
def test_the_atlas_keeps_level_zero_as_it_was_and_each_level_apart(shape):
    levels = field_levels(shape)
    assert levels == (3 if shape == (257, 257) else 2)  # down to LEVEL_MIN_SAMPLES on the shorter side
    assert field_atlas(shape, 1)[1] == shape  # one level: the field alone, as without the level of detail
    rects, (rows, cols) = field_atlas(shape, levels)
    assert tuple(rects[0]) == (0, 0, *shape)
    taken = np.zeros((rows, cols), np.int64)
    for level, (r0, c0, n_r, n_c) in enumerate(rects):
        assert (n_r, n_c) == ((shape[0] - 1) // 2 ** level + 1, (shape[1] - 1) // 2 ** level + 1)
        # with its border of one sample (none above or left of level 0), inside the atlas
        top, left = max(r0 - 1, 0), max(c0 - 1, 0)
        assert r0 + n_r + 1 <= rows and c0 + n_c + 1 <= cols
        taken[top:r0 + n_r + 1, left:c0 + n_c + 1] += 1
    assert taken.max() == 1  # no two levels (nor their borders) overlap


@pytest.mark.parametrize("soft, point", [(0, False), (1, False), (0, True), (2, True)])
def test_a_coarse_level_is_the_field_at_its_stride_facing_away_only_where_all_below_does(wide_ground, soft, point):
    h = wide_ground
    light = (0.9, 0.2, -0.3)  # low: some cells of level 1 face away whole
    f = _field(h, soft, point, light=light)
    assert f.levels == 3
    flat = _field(h, soft, point, pyramid=False, light=light)
    np.testing.assert_array_equal(f.cells, flat.block)  # level 0 as the field alone has it
    for level in range(1, f.levels):
        r0, c0, n_r, n_c = f.rects[level]
        s = 2 ** level
        got = f.block[r0:r0 + n_r, c0:c0 + n_c]
        want = flat.block[::s, ::s]
        clear = [0, 1] if soft else [0]  # soft: the clearances under the disk's bottom and top edge
        np.testing.assert_array_equal(got[..., clear], want[..., clear])
        if not soft:
            # hard: channel 1 says which of a cell's triangles face the light (1 upper, + 2 lower);
            # a coarse cell faces away only where the four finer cells under it all do
            fr0, fc0, f_r, f_c = f.rects[level - 1]
            finer = f.block[fr0:fr0 + f_r, fc0:fc0 + f_c, 1]
            for i, j in np.ndindex(n_r - 1, n_c - 1):
                under = finer[2 * i:min(2 * i + 2, f_r - 1), 2 * j:min(2 * j + 2, f_c - 1)]
                assert got[i, j, 1] == (3.0 if under.max() > 0 else 0.0), (level, i, j)
            if level == 1:
                assert (got[:, :, 1] == 0).any() and (got[:, :, 1] == 3).any()
        # the border repeats the level's edge
        np.testing.assert_array_equal(f.block[r0 - 1, c0:c0 + n_c], got[0])
        np.testing.assert_array_equal(f.block[r0 + n_r, c0:c0 + n_c], got[-1])
        np.testing.assert_array_equal(f.block[r0:r0 + n_r, c0 - 1], got[:, 0])
        np.testing.assert_array_equal(f.block[r0:r0 + n_r, c0 + n_c], got[:, -1])


def test_placed_on_a_level_a_point_reads_what_that_level_alone_gives(wide_ground):
    """A node's vertices placed on level L of the atlas: every point of its triangles is lit as a
    field of level L's samples alone lights it (and level 0 as the field itself)."""
    from relief.systems.raster.kernels import field_factor

    h = wide_ground
    for soft in (0, 1):
        f = _field(h, soft)
        rows, cols = f.surface.shape
        rng = np.random.default_rng(soft)
        # four groups of 3 vertices, each group a triangle somewhere on the map, on levels 0, 1, 0, 1
        pos = np.zeros((12, 3), np.float32)
        pos[:, 0] = rng.uniform(0, (cols - 1) * f.spacing, 12)
        pos[:, 2] = rng.uniform(0, (rows - 1) * f.spacing, 12)
        pos[-1, 0], pos[-1, 2] = (cols - 1) * f.spacing, (rows - 1) * f.spacing  # the far corner
        group_level = np.array([0, 1, 0, 1], np.int64)
        f.place(pos, np.array([[0, 5], [5, 12]], np.int64), 3, group_level)  # spans that split a group
        split = f.receiver_tex.copy()
        f.place(pos, np.array([[0, 12]], np.int64), 3, group_level)
        assert np.array_equal(split, f.receiver_tex)
        for g, level in enumerate(group_level):
            s = 2 ** level
            r0, c0, n_r, n_c = f.rects[level]
            alone = np.ascontiguousarray(f.block[r0:r0 + n_r, c0:c0 + n_c])
            for w in rng.dirichlet(np.ones(3), 20).astype(np.float32):
                tex = w @ f.receiver_tex[3 * g:3 * g + 3, :2]
                # the vertices on level L's grid (a side not 2^k + 1 long stops short of the map's edge)
                u = np.float32(w @ np.minimum(pos[3 * g:3 * g + 3, 0] / (f.spacing * s), n_c - 1))
                v = np.float32(w @ np.minimum(pos[3 * g:3 * g + 3, 2] / (f.spacing * s), n_r - 1))
                want = field_factor(u, v, alone, bool(soft))
                got = field_factor(np.float32(tex[0]), np.float32(tex[1]), f.block, bool(soft))
                assert got == pytest.approx(want, abs=2e-3), (soft, g, level)


def test_nodes_read_coarser_levels_the_farther_they_are():
    f = _field(np.random.default_rng(4).random((513, 513)).astype(np.float32), 1)
    assert f.levels == 4
    pixel = 2.0 * math.tan(math.radians(30.0)) / 720  # a pixel per unit of distance (60° over 720 rows)
    near = f.spacing * LEVEL_TEXEL_PX / pixel  # where a level-0 sample stands LEVEL_TEXEL_PX pixels wide
    eye = np.zeros(3)
    lo = np.array([[-1.0, 0, 0], [0.5, 0, 0], [1.99, 0, 0], [2.01, 0, 0], [4.01, 0, 0], [1e9, 0, 0]]) * [near, 1, 1]
    levels = f.node_levels(lo, lo + [near, 1, 1], eye, pixel)
    # level L once its samples, 2^L apart, stand within LEVEL_TEXEL_PX pixels at the box's
    # nearest point; the eye inside a box: level 0; beyond the last level: the last
    assert levels.tolist() == [0, 0, 0, 1, 2, 3]


def test_the_level_of_detail_keeps_the_field_s_levels_and_the_full_mesh_does_not():
    world, schedule = _world("terrain.size=513", "render.lod.max_error_px=1", "render.width=400", "render.height=300")
    field = world.get(world.resource("scene").light, "shadow")
    assert field.levels == field_levels(field.surface.shape) > 1
    levels = field.placed_levels
    assert levels is not None and levels.min() == 0 and levels.max() >= 1  # near nodes fine, far ones coarse
    cam = world.resource("scene").camera
    target = world.get(cam, "camera", "target").copy()
    pos = world.get(cam, "camera", "position").copy()
    world.set(cam, "camera", "position", target + (pos - target) * 3.0)  # back away: coarser
    schedule.run(world)
    farther = world.get(world.resource("scene").light, "shadow").placed_levels
    assert world.get(world.resource("scene").light, "shadow").passes == field.passes  # no new sweep
    live = world.get(world.resource("scene").terrain, "mesh").chunk_end > 0
    assert farther[live].mean() > levels[live].mean()
    world, _ = _world()
    field = world.get(world.resource("scene").light, "shadow")
    assert field.levels == 1 and field.block.shape[:2] == field.surface.shape and field.placed_levels is None


HIGH_SUN, LOW_SUN = "light.direction=[1.0, -0.6, -0.2]", "light.direction=[1.0, -0.1, -0.2]"
NEAR = ["camera.position=[256, 90, 560]", "camera.target=[256, 10, 300]"]  # small nodes, many of them


@pytest.mark.parametrize("overrides, found", [
    (["render.shadow_filter=none", HIGH_SUN, *NEAR], 1.0),
    (["render.shadow_filter=pcf3", LOW_SUN, *NEAR], 0.0),
    (["render.shadow_filter=none", LOW_SUN, "render.lod.max_error_px=0"], 0.0),
    (["render.shadow_filter=pcf3", HIGH_SUN, "render.lod.max_error_px=0"], 1.0),
    (["light.type=point", "light.position=[100, 100, 300]", "render.lod.max_error_px=0"], 1.0)],
    ids=["lod-hard", "lod-soft-low-sun", "full-mesh-hard-low-sun", "full-mesh-soft", "point-soft"])
def test_chunks_found_lit_or_hidden_are_what_each_of_their_pixels_would_find(overrides, found):
    """A chunk classified lit (hidden) throughout is drawn without a test per pixel: every point
    of it must test lit (hidden), and the picture must be the one every pixel testing gives."""
    from relief.systems.raster.kernels import field_factor

    world, schedule = _world("terrain.size=513", "render.lod.max_error_px=1", "render.width=320",
                             "render.height=240", *overrides)
    field = world.get(world.resource("scene").light, "shadow")
    mesh = world.get(world.resource("scene").terrain, "mesh")
    light = field.chunk_light_for(mesh)
    assert light is not None
    live = mesh.chunk_end > mesh.chunk_start
    assert (light[live] == found).any() and (light[live] < 0).any()
    soft = field.disk_degrees > 0
    levels = field.placed_levels if field.placed_levels is not None else np.zeros(len(light), np.int64)
    rng = np.random.default_rng(7)
    checked = 0
    for k in np.flatnonzero(live & (light >= 0)):
        s = 2 ** int(levels[k])
        r0, c0, n_r, n_c = field.rects[levels[k]]
        for x, z in rng.uniform(mesh.chunk_min[k, [0, 2]], mesh.chunk_max[k, [0, 2]], (40, 2)):
            u = np.float32(min(np.float32(x) / np.float32(field.spacing * s), n_c - 1) + c0)
            v = np.float32(min(np.float32(z) / np.float32(field.spacing * s), n_r - 1) + r0)
            assert field_factor(u, v, field.block, soft) == light[k], (k, x, z)
            checked += 1
    assert checked >= 40
    picture = world.resource("framebuffer").copy()
    # the same frame with every pixel testing its light
    field._classified = ()
    world.mark_changed("shadow")
    schedule.run(world)
    assert field.chunk_light_for(mesh) is None
    np.testing.assert_array_equal(world.resource("framebuffer"), picture)


def test_a_new_sweep_finds_the_chunks_light_again():
    world, schedule = _world("terrain.size=513", "render.lod.max_error_px=0", "render.width=320", "render.height=240",
                             HIGH_SUN)
    field = world.get(world.resource("scene").light, "shadow")
    mesh = world.get(world.resource("scene").terrain, "mesh")
    before = field.chunk_light_for(mesh).copy()
    world.set(world.resource("scene").light, "light", "direction", [1.0, -0.1, -0.2])  # low: more hidden
    schedule.run(world)
    after = field.chunk_light_for(world.get(world.resource("scene").terrain, "mesh"))
    assert after is not None and (after == 0).sum() > (before == 0).sum() and (after == 1).sum() < (before == 1).sum()
