"""Shadows: geometric correctness on a box, no acne on lit slopes, change detection, PCF."""

import platform

import numba
import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.heightmaps import save_heightmap
from relief.engine.preset import apply_overrides, defaults, validate
from relief.engine.sources import resolve
from relief.systems.raster.primitives import edge_steps, next_cell, pixel_bounds
from relief.systems.shadow import directional_light_matrix, point_light_matrix
from relief.systems.shadow.kernels import _depth_plane, _depth_rows

SIZE = 101  # samples: x and z from 0 to 100
BOX = (40, 50)  # the box covers samples 40..50 in rows and columns
BOX_HEIGHT = 20.0
PX = 100  # image side: about one pixel per cell
GROUND = [200, 200, 200]
ROOF = [200, 0, 0]


def box_scene(tmp_path, light: dict, shadow_filter="none", size=SIZE, method="heightfield"):
    h = np.zeros((size, size), np.float32)
    h[BOX[0]:BOX[1] + 1, BOX[0]:BOX[1] + 1] = 1.0
    save_heightmap(tmp_path / "box.png", h, bits=16)
    doc = {
        "terrain": {"heightmap": str(tmp_path / "box.png"), "max_height": BOX_HEIGHT, "water_level": None},
        "materials": [
            {"name": "ground", "up_to": 0.5, "color": GROUND, "kd": 0.8, "ks": 0.0},
            {"name": "roof", "up_to": 1.0, "color": ROOF, "kd": 0.8, "ks": 0.0},
        ],
        "camera": {"position": [50, 400, 50], "target": [50, 0, 50], "up": [0, 0, -1], "fov_y": 14.25},
        "light": {"ambient": 0.2, **light},
        "render": {"width": PX, "height": PX, "shadows": True, "shadow_filter": shadow_filter, "shadow_map": 1024,
                   "shadow_method": method, "sky": False, "fog": 0.0},
    }
    return validate(doc, "box test")


def ground_points(world):
    """World (x, z) of every pixel's ray hitting the plane y = 0."""
    cam = world.resource("scene").camera
    view = world.get(cam, "camera", "view_from_world")
    proj = world.get(cam, "camera", "clip_from_view")
    inv = np.linalg.inv(proj @ view)
    j, i = np.mgrid[0:PX, 0:PX]
    ndc = np.stack([(i + 0.5) / PX * 2 - 1, 1 - (j + 0.5) / PX * 2, np.zeros_like(i, float), np.ones_like(i, float)], -1)
    far = ndc @ inv.T
    far = far[..., :3] / far[..., 3:]
    eye = world.get(cam, "camera", "position")
    ray = far - eye
    t = -eye[1] / ray[..., 1]
    return eye + t[..., None] * ray


def ref_shadowed(points, to_light):
    """Does the segment from each ground point towards the light pass through the box?"""
    lo = np.array([BOX[0], 0.0, BOX[0]])
    hi = np.array([BOX[1], BOX_HEIGHT, BOX[1]])
    hit = np.zeros(points.shape[:-1], bool)
    for s in np.linspace(0.0, 1.0, 800):
        q = points + s * to_light(points)
        hit |= np.all((q > lo) & (q < hi), axis=-1)
    return hit


def shift_any(mask, r):
    out = mask.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(mask, dy, 0), dx, 1)
    return out


def check_shadow(world, to_light, tolerance=2):
    frame = world.resource("framebuffer").astype(int)
    gray = (frame[..., 0] == frame[..., 1]) & (frame[..., 1] == frame[..., 2])  # ground, not roof or walls
    rendered = gray & (frame[..., 0] < 100)  # ambient-only ground is 40, lit ground is above 140
    expected = ref_shadowed(ground_points(world), to_light)
    assert expected.sum() > 100  # the scene does cast a sizeable shadow
    inner = ~shift_any(~expected, tolerance)  # expected, at least `tolerance` pixels from its edge
    outer = shift_any(expected, tolerance)
    assert not (gray & inner & ~rendered).any(), "part of the shadow is missing"
    assert not (rendered & ~outer).any(), "shadow where there should be none"
    return rendered


def render(preset):
    world = build_world(preset)
    core_schedule().run(world)
    return world


@pytest.mark.parametrize("method", ["heightfield", "map"])
@pytest.mark.parametrize("direction", [[1.0, -1.0, 0.0], [-0.5, -0.8, 0.6]])
def test_directional_shadow_of_a_box_matches_geometry(tmp_path, direction, method):
    world = render(box_scene(tmp_path, {"type": "directional", "direction": direction}, method=method))
    d = np.asarray(direction) / np.linalg.norm(direction)
    check_shadow(world, lambda p: -d * 100.0)


def test_point_light_shadow_of_a_box_matches_geometry(tmp_path):
    light = np.array([20.0, 45.0, 38.0])
    world = render(box_scene(tmp_path, {"type": "point", "position": light.tolist()}))
    check_shadow(world, lambda p: light - p)


@pytest.mark.parametrize("method", ["heightfield", "map"])
def test_soft_shadows_have_penumbra_and_the_same_extent(tmp_path, method):
    direction = [1.0, -1.0, 0.0]
    d = np.asarray(direction) / np.linalg.norm(direction)
    hard = render(box_scene(tmp_path, {"type": "directional", "direction": direction}, "none", method=method))
    soft = render(box_scene(tmp_path, {"type": "directional", "direction": direction}, "pcf5", method=method))
    check_shadow(soft, lambda p: -d * 100.0, tolerance=3)
    levels_hard = set(np.unique(hard.resource("framebuffer")[..., 1]))
    levels_soft = set(np.unique(soft.resource("framebuffer")[..., 1]))
    assert len(levels_soft - levels_hard) >= 3  # in-between shades along the shadow's edges


@pytest.mark.parametrize("light", [
    {"type": "directional", "direction": [-1.0, -0.6, 0.0]},  # 31 degrees over the ramp's crest
    {"type": "point", "position": [160.0, 50.0, 50.0]},
])
@pytest.mark.parametrize("shadow_filter", ["none", "pcf3", "pcf5"])
@pytest.mark.parametrize("method", ["heightfield", "map"])
def test_no_acne_on_a_lit_slope(tmp_path, light, shadow_filter, method):
    # A ramp rising towards +x, lit from +x: every point sees the light, none may be shadowed.
    c = np.arange(SIZE, dtype=np.float32)
    h = np.tile(0.1 + 0.8 * c / (SIZE - 1), (SIZE, 1))
    save_heightmap(tmp_path / "ramp.png", h, bits=16)
    preset = apply_overrides(defaults(), [
        f"terrain.heightmap={tmp_path / 'ramp.png'}", "terrain.max_height=30", "terrain.water_level=null",
        "materials=[{name: g, up_to: 1.0, color: [200, 200, 200], kd: 0.8, ks: 0.0}]",
        "render.width=120", "render.height=90", f"render.shadow_filter={shadow_filter}",
        f"light={light}".replace("'", ""), "light.ambient=0.2", f"render.shadow_method={method}",
    ], "ramp")
    world = render(preset)
    frame = world.resource("framebuffer").astype(int)
    terrain = np.isfinite(world.resource("depth"))
    assert terrain.mean() > 0.2
    shaded = terrain & (frame[..., 0] < 45)  # ambient only is 40; lit is far above
    assert shaded.sum() == 0
    if method == "heightfield" and light["type"] == "directional":  # and none is even dimmed (a map's PCF may)
        off = render(apply_overrides(preset, ["render.shadows=false"], "ramp")).resource("framebuffer").astype(int)
        assert np.abs(frame - off).max() <= 1


@pytest.mark.parametrize("method", ["heightfield", "map"])
def test_static_light_skips_the_shadow_pass_and_a_moving_one_reruns_it(tmp_path, method):
    world = build_world(box_scene(tmp_path, {"type": "directional", "direction": [1.0, -1.0, 0.0]}, method=method))
    schedule = core_schedule()
    schedule.run(world)
    lt = world.resource("scene").light
    shadow = world.get(lt, "shadow")
    assert shadow.passes == 1
    cam = world.resource("scene").camera
    for _ in range(3):  # the camera moves, the light does not
        world.set(cam, "camera", "position", world.get(cam, "camera", "position") + np.array([1.0, 0.0, 0.0]))
        schedule.run(world)
    assert shadow.passes == 1
    world.set(lt, "light", "direction", [1.0, -1.2, 0.1])
    schedule.run(world)
    assert shadow.passes == 2


def test_shadows_off_draws_no_shadow(tmp_path):
    preset = box_scene(tmp_path, {"type": "directional", "direction": [1.0, -1.0, 0.0]})
    preset["render"]["shadows"] = False
    world = render(preset)
    frame = world.resource("framebuffer").astype(int)
    gray = (frame[..., 0] == frame[..., 1]) & (frame[..., 1] == frame[..., 2])
    p = ground_points(world)
    # Away from the box's walls (whose feet face away from the light on one side).
    open_ground = ~np.all((p[..., [0, 2]] > BOX[0] - 2) & (p[..., [0, 2]] < BOX[1] + 2), axis=-1)
    assert gray[open_ground].all()
    assert not (open_ground & (frame[..., 0] < 100)).any()
    assert not world.has(world.resource("scene").light, "shadow")


def test_light_projections_cover_the_terrain():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([100.0, 30.0, 60.0])
    corners = np.array([[x, y, z, 1.0] for x in (0, 100) for y in (0, 30) for z in (0, 60)])
    for m in (directional_light_matrix(np.array([-0.3, -1.0, 0.2]), lo, hi),
              point_light_matrix(np.array([50.0, 120.0, 30.0]), lo, hi)):
        clip = corners @ m.T
        ndc = clip[:, :3] / clip[:, 3:]
        assert (clip[:, 3] > 0).all()
        assert (np.abs(ndc) <= 1.0 + 1e-9).all()
    # Tight: the orthographic box touches the terrain's box on both sides.
    ortho = directional_light_matrix(np.array([0.0, -1.0, 0.0]), lo, hi)
    ndc = (corners @ ortho.T)[:, :2]
    assert np.abs(ndc).max() > 0.99


def _map_scene(*overrides):
    """A small world drawn once with a shadow map: (world, its mesh, the light's ShadowMap)."""
    world = build_world(apply_overrides(resolve(None, [], (64, 48)), ["render.shadows=true", "render.shadow_method=map",
                                                                       *overrides], "t"))
    core_schedule().run(world)
    scene = world.resource("scene")
    return world, world.get(scene.terrain, "mesh"), world.get(scene.light, "shadow")


def _draw_map(world, mesh, shadow, bounds=None, rows=None, usable=None, narrow=True, row_texels=None, target=None,
              grid=True):
    """The shadow pass's kernel on the scene's light-space vertices, into ``target`` (a new map
    by default), with its band ``bounds``, chunk ``rows`` and ``usable`` flags unless given;
    without ``grid``, every chunk drawn cell by cell (as a frame mesh's are)."""
    from relief.engine.jit import CLAIMS_HEAD, new_team, num_threads, reset_claims
    from relief.systems.generation.mesh import CHUNK, grid_shape
    from relief.systems.shadow import CONSTANT_BIAS, _slope_factor
    from relief.systems.shadow.kernels import FLOAT_FIELDS, INT_FIELDS, shadow_raster_kernel

    target = np.empty_like(shadow.depth) if target is None else target
    bounds = shadow._bounds if bounds is None else np.array(bounds, np.int64)
    claims = np.zeros(CLAIMS_HEAD + len(bounds) - 1, np.int64)
    reset_claims(claims, num_threads())
    shadow_raster_kernel(mesh.triangles, mesh.chunk_start, mesh.chunk_end,
                         shadow._chunk_rows if rows is None else rows,
                         bounds, shadow._screen,
                         shadow._depth_v, shadow._usable if usable is None else usable,
                         _slope_factor(world.resource("settings").pcf_radius), CONSTANT_BIAS, narrow,
                         np.zeros(shadow.size, np.int64) if row_texels is None else row_texels, target,
                         claims, new_team(), grid_shape(mesh) if grid else np.zeros(2, np.int64),
                         np.empty((len(bounds) - 1, INT_FIELDS * CHUNK), np.int64),
                         np.empty((len(bounds) - 1, FLOAT_FIELDS * CHUNK), np.float64))
    return target


@numba.njit(inline="always")
def _fill_depth_pair(xa, ya, da, xb, yb, db, xc, yc, dc, xd, yd, dd, use1, use2, slope_factor, constant, narrow,
                     target):
    """The shadow pass's cell as it drew it before its batches (the tests' reference, with
    :func:`_cell_by_cell`). Triangles (a, b, c) if ``use1`` and (a, d, b) if ``use2`` — a grid cell's two triangles,
    sharing edge a-b — in one pass over their common bounding box: each texel is tested against
    both (the top-left rule gives a texel on the shared edge to exactly one), and each writes its
    own biased depth plane. A lone triangle passes ``use2`` False. One pass per cell instead of
    two tiny ones halves the loop overhead, which dominates with triangles of a few texels:
    topdown-300's 1024² map, 2 threads, 5.2 -> 4.0 ms; the map is the same.
    """
    area1 = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa) if use1 else np.int64(0)
    area2 = (xd - xa) * (yb - ya) - (yd - ya) * (xb - xa) if use2 else np.int64(0)
    if area1 >= 0 and area2 >= 0:
        return
    size_y, size_x = target.shape
    i_lo, i_hi, j_lo, j_hi = pixel_bounds(min(xa, xb), min(ya, yb), xc, yc, xd, yd, size_x, size_y)
    i_lo2, i_hi2, j_lo2, j_hi2 = pixel_bounds(max(xa, xb), max(ya, yb), xc, yc, xd, yd, size_x, size_y)
    i_lo = min(i_lo, i_lo2)
    i_hi = max(i_hi, i_hi2)
    j_lo = min(j_lo, j_lo2)
    j_hi = max(j_hi, j_hi2)
    if i_lo > i_hi or j_lo > j_hi:
        return
    # Triangle 1 as (a, c, b), triangle 2 as (a, b, d): positive areas.
    f0_row = f1_row = f2_row = g0_row = g1_row = g2_row = np.int64(-1)
    f0_dx = f1_dx = f2_dx = f0_dy = f1_dy = f2_dy = np.int64(0)
    g0_dx = g1_dx = g2_dx = g0_dy = g1_dy = g2_dy = np.int64(0)
    p_row = q_row = 0.0
    p_dx = q_dx = np.float32(0.0)
    p_dy = q_dy = 0.0
    if area1 < 0:
        f0_row, f1_row, f2_row, p_row, px, p_dy = _depth_plane(xa, ya, da, xc, yc, dc, xb, yb, db, slope_factor,
                                                               constant, i_lo, j_lo)
        p_dx = np.float32(px)
        f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy = edge_steps(xa, ya, xc, yc, xb, yb)
    if area2 < 0:
        g0_row, g1_row, g2_row, q_row, qx, q_dy = _depth_plane(xa, ya, da, xb, yb, db, xd, yd, dd, slope_factor,
                                                               constant, i_lo, j_lo)
        q_dx = np.float32(qx)
        g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy = edge_steps(xa, ya, xb, yb, xd, yd)
    _depth_rows(i_lo, i_hi, j_lo, j_hi, f0_row, f1_row, f2_row, f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy, g0_row,
                g1_row, g2_row, g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy, p_row, p_dx, p_dy, q_row, q_dx, q_dy, narrow,
                target)


@numba.njit
def _cell_by_cell(triangles, chunk_start, chunk_end, screen, depth, usable, slope_factor, constant, target):
    """The whole map drawn cell by cell, as the pass drew every chunk before its batches (and
    the chunks the light's frustum cuts until they joined them): each cell's usable triangles
    facing the light, over their box's texels by the general loop (no four-texel step)."""
    for k in range(chunk_start.shape[0]):
        t = chunk_start[k]
        while t < chunk_end[k]:
            a, b, c, d, pair, ya, yb, yc, yd, t = next_cell(triangles, screen, t, chunk_end[k])
            use1 = usable[a] and usable[b] and usable[c]
            use2 = pair and usable[a] and usable[d] and usable[b]
            if use1 or use2:
                _fill_depth_pair(screen[a, 0], ya, depth[a], screen[b, 0], yb, depth[b], screen[c, 0], yc, depth[c],
                                 screen[d, 0], yd, depth[d], use1, use2, slope_factor, constant, False, target)


def _reference_map(world, mesh, shadow):
    """The scene's map as :func:`_cell_by_cell` draws it."""
    from relief.systems.shadow import CONSTANT_BIAS, _slope_factor

    target = np.full(shadow.depth.shape, np.inf, np.float32)
    _cell_by_cell(mesh.triangles, mesh.chunk_start, mesh.chunk_end, shadow._screen, shadow._depth_v, shadow._usable,
                  _slope_factor(world.resource("settings").pcf_radius), CONSTANT_BIAS, target)
    return target


@pytest.mark.parametrize("terrain, texels, light", [
    (65, 1024, "light.direction=[-0.6, -0.5, 0.35]"),  # cells about 16 texels: drawn by the general loop
    (257, 640, "light.direction=[-0.6, -0.5, 0.35]"),  # two or three texels: four a row
    (100, 512, "light.direction=[0.3, -0.9, -0.2]"),  # chunks cut short at the far edges (99 cells a side)
    (129, 256, "light.direction=[0.95, -0.2, 0.1]"),  # a low light: many cells turned away, some edge-on
])
def test_cells_set_up_in_batches_draw_the_map_cell_by_cell_draws(terrain, texels, light):
    """The pass sets up batches of cells before it draws their texels: a grid mesh's chunk inside
    the light's view a row of cells at a time (kernels._grid_setup), any other chunk's as the
    walk gathers them (_cells_setup; here with the grid unsaid, or every chunk marked as cut by
    the light's frustum, its vertices' flags read). Each gives the map, to the bit, that the
    pass drew cell by cell before (the reference above), for any split into bands, including
    bands that cut chunks and cells."""
    from relief.systems.generation.mesh import grid_shape

    world, mesh, shadow = _map_scene(f"terrain.size={terrain}", f"render.shadow_map={texels}", light)
    assert tuple(grid_shape(mesh)) == (mesh.rows, mesh.cols) and (shadow._chunk_rows[:, 2] == 1).all()
    want = _reference_map(world, mesh, shadow)
    assert np.isfinite(want).mean() > 0.3
    cut = shadow._chunk_rows.copy()
    cut[:, 2] = 0  # as if the light's frustum cut every chunk: each vertex's flag read
    for bounds in ([0, texels], [0, 1, texels // 3, texels // 3 + 5, texels]):
        for kw in ({}, {"grid": False}, {"rows": cut}):
            got = _draw_map(world, mesh, shadow, bounds=bounds, target=np.zeros((texels, texels), np.float32), **kw)
            assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), (bounds, kw)


def test_a_point_lights_map_drawn_in_batches_is_the_one_cell_by_cell_draws():
    """A point light low over the terrain: its frustum cuts some chunks, whose cells the walk
    gathers by their vertices' usable flags (a triangle with a vertex behind the light is not
    drawn); the map the cell-by-cell pass drew."""
    world, mesh, shadow = _map_scene("terrain.size=129", "render.shadow_map=256", "light.type=point",
                                     "light.position=[20, 6, 30]")
    assert not shadow._usable.all() and (shadow._chunk_rows[:, 2] == 0).any()
    want = _reference_map(world, mesh, shadow)
    assert np.isfinite(want).mean() > 0.03  # the light's wide frustum: the terrain is a small part of it
    for bounds in ([0, shadow.size], [0, 5, 100, shadow.size]):
        got = _draw_map(world, mesh, shadow, bounds=bounds, target=np.zeros_like(want))
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), bounds


def test_a_frame_meshs_shadow_map_drawn_in_gathered_batches_is_the_one_cell_by_cell_draws():
    """With the level of detail, the map is drawn from its caster mesh, a frame mesh whose
    chunks are nodes (skirts and all): gathered in batches, the map the cell-by-cell fill gives."""
    world, _, shadow = _map_scene("terrain.size=257", "render.lod.max_error_px=2", "render.shadow_map=512",
                                  "light.direction=[-0.6, -0.5, 0.35]")
    caster = world.get(world.resource("scene").terrain, "shadow_caster")
    assert caster.vertex_group and (shadow._chunk_rows[:caster.n_chunks, 2] == 1).any()
    size = shadow.size
    want = _reference_map(world, caster, shadow)
    assert np.isfinite(want).mean() > 0.2
    for bounds in ([0, size], [0, 3, size // 2, size]):
        got = _draw_map(world, caster, shadow, bounds=bounds, target=np.zeros((size, size), np.float32))
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), bounds


def test_the_shadow_map_is_the_same_however_its_rows_are_split():
    # One band per thread, split by estimated work: any split must give the same map.
    world, mesh, shadow = _map_scene("terrain.size=65")
    want = shadow.depth.copy()
    size = shadow.size
    assert np.isfinite(want).mean() > 0.2
    for bounds in ([0, size], [0, 1, size], [0, size // 3, size // 3, size], [0, 7, 300, 301, size]):
        got = np.zeros_like(want)
        texels = np.zeros(size, np.int64)
        _draw_map(world, mesh, shadow, bounds=bounds, row_texels=texels, target=got)
        assert np.array_equal(got, want), bounds
        _draw_map(world, mesh, shadow, bounds=bounds, row_texels=texels, target=got)
        assert (texels == np.isfinite(want).sum(axis=1)).all()  # what the next split weighs


@pytest.mark.parametrize("terrain, texels, widths_drawn", [(257, 640, (2, 3)), (257, 1100, (4, 5))])
def test_narrow_cells_drawn_four_texels_a_row_give_the_map_the_general_loop_gives(terrain, texels, widths_drawn):
    """The shadow pass draws a cell at most four texels wide four texels a row, past its box
    (``narrow``): the same map, to the bit, as the loop over its box's texels alone; on a map
    whose cells are two or three texels wide, and on one whose cells are four (narrow) or five
    (drawn by the general loop) wide."""
    from relief.systems.raster.primitives import HALF_PIXEL, SUBPIXEL_BITS

    world, mesh, shadow = _map_scene(f"terrain.size={terrain}", f"render.shadow_map={texels}",
                                     "light.direction=[-0.6, -0.5, 0.35]")
    x = shadow._screen[mesh.triangles.astype(np.int64), 0].reshape(-1, 6)  # each cell's corners' fixed-point columns
    widths = ((x.max(axis=1) - HALF_PIXEL) >> SUBPIXEL_BITS) - ((x.min(axis=1) - HALF_PIXEL - 1) >> SUBPIXEL_BITS)
    counts = np.bincount(np.minimum(widths, 5), minlength=6)  # 5: five or more
    assert all(counts[w] > 1000 for w in widths_drawn), counts
    maps = [_draw_map(world, mesh, shadow, bounds=[0, texels // 3, texels], narrow=narrow,
                      target=np.zeros((texels, texels), np.float32)) for narrow in (True, False)]
    assert np.isfinite(maps[0]).mean() > 0.3
    np.testing.assert_array_equal(maps[0], maps[1])


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="reads x86 code")
def test_a_row_of_grid_cells_is_set_up_with_vector_arithmetic():
    """kernels._grid_setup's loop compiles to packed (vector) code: its depth planes' divisions
    four or more cells at once. Scalar (a branch, a 2-D view, an index numba tests for being
    negative), the shadow pass lost what the batched setup gained."""
    import numba

    from relief.systems.generation.mesh import CHUNK
    from relief.systems.shadow.kernels import FLOAT_FIELDS, INT_FIELDS, _grid_setup

    cols = 40
    rng = np.random.default_rng(3)
    screen = rng.integers(0, 64 * 256, (3 * cols, 2)).astype(np.int64)
    options = {k: v for k, v in _grid_setup.targetoptions.items() if k not in ("cache", "nopython")}  # cached: unreadable
    fresh = numba.njit(**options)(_grid_setup.py_func)
    fresh(screen, rng.random(3 * cols).astype(np.float32), 1, CHUNK, cols, 0, 64, 64, 2.0, 1e-4,
          np.zeros(INT_FIELDS * CHUNK, np.int64), np.zeros(FLOAT_FIELDS * CHUNK, np.float64))
    assert "vdivpd" in "".join(fresh.inspect_asm().values())


def _four_texels_in_python(target, j, i, f0, f1, f2, f0_dx, f1_dx, f2_dx, g0, g1, g2, g0_dx, g1_dx, g2_dx, p, p_dx,
                           q, q_dx):
    """What the shadow pass's vector step (kernels._four_texels) must do: the scalar loop."""
    for k in range(4):
        old = target[j, i + k]
        v = p if (f0 | f1 | f2) >= 0 else (q if (g0 | g1 | g2) >= 0 else old)
        target[j, i + k] = v if v < old else old
        f0, f1, f2, g0, g1, g2 = f0 + f0_dx, f1 + f1_dx, f2 + f2_dx, g0 + g0_dx, g1 + g1_dx, g2 + g2_dx
        p, q = np.float32(p + p_dx), np.float32(q + q_dx)


def test_the_four_texel_vector_step_draws_what_the_scalar_loop_draws():
    """The shadow pass's four texels a row in one vector step (an LLVM intrinsic): the same bits
    as the scalar loop, for edge functions that cross zero anywhere in the four, either triangle
    or neither covering a texel, depths summed in float32 one texel after another, and texels
    that hold +inf, NaN or a nearer depth, or depths that are NaN."""
    import numba

    from relief.systems.shadow.kernels import _four_texels

    @numba.njit
    def step(target, j, i, e, depths):
        _four_texels(target, np.uint64(j), np.uint64(i), e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8], e[9],
                     e[10], e[11], depths[0], depths[1], depths[2], depths[3])

    rng = np.random.default_rng(16)
    for trial in range(3000):
        target = rng.random((3, 7), dtype=np.float32)
        target[rng.integers(3), rng.integers(7)] = [np.inf, np.nan, 0.0][trial % 3]
        e = rng.integers(-700, 700, 12).astype(np.int64)
        depths = (rng.random(4) * [1.0, 0.1, 1.0, 0.1]).astype(np.float32)
        if trial % 11 == 0:
            depths[2 * (trial % 2)] = np.nan
        want = target.copy()
        _four_texels_in_python(want, 1, 2, *(int(x) for x in e), *depths)
        step(target, 1, 2, e, depths)
        assert np.array_equal(target.view(np.uint32), want.view(np.uint32)), (trial, e, depths)
    if platform.machine() in ("x86_64", "AMD64"):  # written back whole, not as a masked store (slow on AMD)
        code = "".join(step.inspect_asm().values())
        assert "vmovups" in code and "maskmov" not in code


def test_a_narrow_cell_at_the_maps_right_edge_is_drawn_inside_the_map(monkeypatch):
    """A cell two texels wide whose box ends at the map's last column is drawn by the general
    loop: four texels a row from its first column would reach past the row (numba does not
    check; the pure-Python fill, with the scalar loop for the vector step, raises IndexError
    there)."""
    from relief.systems.generation.mesh import CHUNK
    from relief.systems.raster.primitives import SUBPIXEL
    from relief.systems.shadow import kernels

    monkeypatch.setattr(kernels, "_four_texels", _four_texels_in_python)  # what the pure-Python fill calls
    monkeypatch.setattr(kernels, "_depth_rows", kernels._depth_rows.py_func)

    def fx(v):
        return int(round(v * SUBPIXEL))

    a, b, c, d = (6.1, 0.1), (7.9, 3.9), (7.9, 0.1), (6.1, 3.9)  # texel columns 6 and 7 of 8
    ints = np.zeros(kernels.INT_FIELDS * CHUNK, np.int64)
    floats = np.zeros(kernels.FLOAT_FIELDS * CHUNK, np.float64)
    kernels._store_depth_setup.py_func(fx(a[0]), fx(a[1]), np.float32(0.3), fx(b[0]), fx(b[1]), np.float32(0.5),
                                       fx(c[0]), fx(c[1]), np.float32(0.4), fx(d[0]), fx(d[1]), np.float32(0.4), True,
                                       True, 8, 4, 2.0, 2e-4, ints, floats, 0)
    maps = []
    for narrow in (True, False):
        target = np.full((4, 8), np.inf, np.float32)
        kernels._draw_cell.py_func(ints, floats, 0, narrow, target)
        maps.append(target)
    assert np.isfinite(maps[0][:, 6:]).all() and np.isinf(maps[0][:, :6]).all()
    np.testing.assert_array_equal(maps[0], maps[1])


@pytest.mark.parametrize("light, some_outside", [
    (["light.direction=[-0.6, -0.5, 0.35]"], False),
    (["light.type=point", "light.position=[20, 6, 30]"], True),
])
def test_a_chunk_marked_inside_the_lights_view_has_every_vertex_usable(light, some_outside):
    """The shadow pass reads no usable flag of a chunk whose box lies inside the light's frustum
    (chunk_rows_kernel's third column): every vertex of such a chunk's triangles is usable; a
    point light low over the terrain marks the chunks its frustum cuts 0."""
    world, mesh, shadow = _map_scene("terrain.size=129", "render.shadow_map=256", *light)
    inside = np.flatnonzero(shadow._chunk_rows[:, 2] == 1)
    assert 0 < len(inside)
    assert (len(inside) < mesh.n_chunks) == some_outside
    for k in inside:
        corners = mesh.triangles[mesh.chunk_start[k]:mesh.chunk_end[k]].ravel()
        assert shadow._usable[corners].all(), f"chunk {k} marked inside has a vertex the light cannot use"
    if some_outside:
        assert not shadow._usable.all()
    # The pass reads the flags of the chunks not marked, and of those only: with every vertex
    # flagged unusable, it draws the marked chunks alone.
    unusable = np.zeros_like(shadow._usable)
    rows = shadow._chunk_rows.copy()
    rows[:, 2] = 0
    assert np.isinf(_draw_map(world, mesh, shadow, rows=rows, usable=unusable)).all()
    rows[:, 2] = 1
    if not some_outside:  # every chunk inside: the map the pass drew
        np.testing.assert_array_equal(_draw_map(world, mesh, shadow, rows=rows, usable=unusable), shadow.depth)


@pytest.mark.parametrize("size", [64, 1001])
def test_the_main_pass_reads_the_map_in_tiles_texel_for_texel(size):
    """ShadowMap.tiles holds every texel of the map where shadow_factor looks for it, and +inf
    (lit) past the map's edge when the size is not a multiple of the tile's."""
    from relief.systems.raster.kernels import _texel
    from relief.systems.raster.primitives import TILE
    from relief.systems.shadow import ShadowMap

    rng = np.random.default_rng(size)
    shadow = ShadowMap(size, rng.random((size, size)).astype(np.float32))
    shadow.depth[rng.random((size, size)) < 0.1] = np.inf  # texels nothing was drawn on
    shadow.retile()
    n = -(-size // TILE)
    assert shadow.tiles.shape == (n, n * TILE * TILE)
    texel = _texel.py_func
    ys, xs = np.meshgrid(np.arange(n * TILE), np.arange(n * TILE), indexing="ij")
    got = np.array([texel(shadow.tiles, int(y), int(x)) for y, x in zip(ys.ravel(), xs.ravel(), strict=True)]).reshape(ys.shape)
    np.testing.assert_array_equal(got[:size, :size], shadow.depth)
    assert np.isinf(got[size:, :]).all() and np.isinf(got[:, size:]).all()


@pytest.mark.parametrize("radius", [0, 1, 2])
def test_the_shadow_test_on_tiles_matches_the_plain_map(radius):
    """shadow_factor over the tiled map against the same test written over the plain (S, S)
    map, for points inside, on and beyond the map's edges (lit there), every PCF radius."""
    from relief.systems.raster.kernels import shadow_factor
    from relief.systems.shadow import ShadowMap
    from relief.systems.shadow.kernels import BlockMinMax

    size = 61
    rng = np.random.default_rng(radius)
    shadow = ShadowMap(size, rng.random((size, size)).astype(np.float32))
    shadow.retile()
    block = np.empty((size, size, 2), np.float32)
    BlockMinMax(size, max(radius, 1))(shadow.depth, block)
    test = shadow_factor.py_func
    for _ in range(3000):
        u, v = rng.uniform(-4, size + 4, 2).astype(np.float32)
        d = np.float32(rng.random())
        iu, iv = int(np.floor(u)), int(np.floor(v))
        taps = [shadow.depth[y, x] if 0 <= y < size and 0 <= x < size else np.inf
                for y in range(iv - radius, iv + radius + 1) for x in range(iu - radius, iu + radius + 1)]
        want = np.float32(sum(d <= t for t in taps)) / np.float32(len(taps))
        assert test(u, v, d, shadow.tiles, block, radius) == want, (u, v, d)
