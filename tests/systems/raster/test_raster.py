"""The rasterizer: tiny exact rasters, coverage properties, depth, interpolation, clipping."""

import platform

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from relief.engine.transform import look_at, perspective
from relief.systems.raster import draw_triangles
from relief.systems.raster.primitives import SUBPIXEL

W = H = 8
# clip = (x, y, 0, z): with world (ndc_x * d, ndc_y * d, d) a vertex lands at its ndc at depth d.
SCREEN = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]])


def at_pixels(pts, depth=1.0, width=W, height=H):
    """World positions that project to pixel coordinates ``pts`` (x right, y down) at ``depth``."""
    pts = np.asarray(pts, np.float64)
    depth = np.broadcast_to(np.asarray(depth, np.float64), (len(pts),))
    ndc_x = 2 * pts[:, 0] / width - 1
    ndc_y = 1 - 2 * pts[:, 1] / height
    return np.stack([ndc_x * depth, ndc_y * depth, depth], axis=1).astype(np.float32)


def coverage(pts, tri=(0, 1, 2), width=W, height=H, **kw):
    pos = at_pixels(pts, width=width, height=height)
    _, depth = draw_triangles(pos, np.array([tri]), np.full((len(pts), 3), 255.0), SCREEN, width, height, **kw)
    return np.isfinite(depth)


def ref_coverage(pts, width=W, height=H):
    """Slow reference: exact integer edge functions at pixel centres, top-left rule, front faces
    only (counter-clockwise on screen)."""
    p = [(int(round(x * SUBPIXEL)), int(round(y * SUBPIXEL))) for x, y in pts]
    (x0, y0), (x1, y1), (x2, y2) = p
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    mask = np.zeros((height, width), bool)
    if area >= 0:
        return mask
    v = [p[0], p[2], p[1]]  # clockwise in y-down numbers: positive area

    def owns(a, b):
        dy = b[1] - a[1]
        return dy < 0 or (dy == 0 and b[0] > a[0])

    for j in range(height):
        for i in range(width):
            px, py = i * SUBPIXEL + SUBPIXEL // 2, j * SUBPIXEL + SUBPIXEL // 2
            inside = True
            for a, b in ((v[1], v[2]), (v[2], v[0]), (v[0], v[1])):
                e = (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
                if e < 0 or (e == 0 and not owns(a, b)):
                    inside = False
            mask[j, i] = inside
    return mask


def test_hand_drawn_halves_of_a_square():
    upper = coverage([(0, 0), (0, 8), (8, 0)])
    lower = coverage([(8, 0), (0, 8), (8, 8)])
    i, j = np.meshgrid(np.arange(8), np.arange(8))
    # Centres on the shared diagonal (i + j = 7) belong to the lower-right triangle only.
    assert np.array_equal(upper, i + j < 7)
    assert np.array_equal(lower, i + j >= 7)
    assert upper.sum() == 28 and lower.sum() == 36


def test_a_small_triangle_exactly():
    got = coverage([(1.0, 1.0), (2.5, 6.5), (6.5, 3.0)])
    want = np.array([
        [0, 0, 0, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0, 0, 0],
        [0, 1, 1, 1, 1, 0, 0, 0],
        [0, 0, 1, 1, 1, 1, 0, 0],
        [0, 0, 1, 1, 1, 0, 0, 0],
        [0, 0, 1, 1, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0, 0, 0],
    ], bool)
    assert np.array_equal(got, ref_coverage([(1.0, 1.0), (2.5, 6.5), (6.5, 3.0)]))
    assert np.array_equal(got, want)


def test_back_faces_and_degenerate_triangles_are_not_drawn():
    assert coverage([(0, 0), (8, 0), (0, 8)]).sum() == 0  # clockwise on screen
    assert coverage([(0, 0), (4, 4), (8, 8)]).sum() == 0


subpixel = st.integers(-2 * SUBPIXEL, 10 * SUBPIXEL).map(lambda v: v / SUBPIXEL)
point = st.tuples(subpixel, subpixel)


@given(st.tuples(point, point, point))
def test_kernel_matches_the_slow_reference(pts):
    assert np.array_equal(coverage(list(pts)), ref_coverage(list(pts)))


@st.composite
def fans(draw):
    """A convex polygon (sub-pixel vertices) fanned from an interior point."""
    n = draw(st.integers(3, 9))
    angles = sorted(draw(st.lists(st.floats(0, 2 * np.pi, exclude_max=True), min_size=n, max_size=n, unique=True)))
    cx, cy = draw(st.floats(2.5, 5.5)), draw(st.floats(2.5, 5.5))
    r = draw(st.floats(1.0, 6.0))
    snap = lambda v: round(v * SUBPIXEL) / SUBPIXEL  # noqa: E731
    ring = [(snap(cx + r * np.cos(a)), snap(cy - r * np.sin(a))) for a in angles]  # counter-clockwise on screen
    centre = (snap(cx), snap(cy))
    return centre, ring


@given(fans())
def test_shared_edges_cover_every_pixel_exactly_once(fan):
    centre, ring = fan
    total = np.zeros((H, W), int)
    for k in range(len(ring)):
        tri = [centre, ring[k], ring[(k + 1) % len(ring)]]
        total += coverage(tri)
    assert total.max() <= 1  # no pixel drawn twice
    # No cracks: every pixel covered by the union (computed in one draw) is covered once.
    pos = at_pixels([centre, *ring])
    tris = np.array([[0, 1 + k, 1 + (k + 1) % len(ring)] for k in range(len(ring))])
    _, depth = draw_triangles(pos, tris, np.full((len(pos), 3), 9.0), SCREEN, W, H)
    assert np.array_equal(np.isfinite(depth), total == 1)


def test_a_grid_mesh_has_no_cracks_or_overlaps():
    rng = np.random.default_rng(5)
    rows, cols, width, height = 9, 11, 64, 48
    gx, gy = np.meshgrid(np.linspace(-3, width + 3, cols), np.linspace(-3, height + 3, rows))
    gx += rng.uniform(-2, 2, gx.shape)
    gy += rng.uniform(-2, 2, gy.shape)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    total = np.zeros((height, width), int)
    for r in range(rows - 1):
        for c in range(cols - 1):
            a, b, d, e = r * cols + c, r * cols + c + 1, (r + 1) * cols + c, (r + 1) * cols + c + 1
            for tri in ((a, e, b), (a, d, e)):  # the terrain split, front-facing on screen
                t = [tuple(pts[i]) for i in tri]
                total += coverage(t, width=width, height=height)
    assert total.min() == 1 and total.max() == 1


def _both_dispatches(monkeypatch, draw):
    """``draw()`` by numba's loop over the bands (cells in pairs) and by the process's own
    threads (triangles one by one)."""
    from relief.systems.raster.kernels import DISPATCH

    out = []
    for threads in (False, True):
        monkeypatch.setitem(DISPATCH, "threads", threads)
        out.append(tuple(a.copy() for a in draw()))
    return out


def _jittered_grid(rng, rows, cols, margin, width, height, jitter):
    """A rows x cols grid of points from ``margin`` pixels inside the screen's edges (outside
    when negative), each moved by up to ``jitter`` pixels, at random depths: the points, their
    world positions and each cell's two triangles in the terrain's order, (a, e, b) then
    (a, d, e)."""
    gx, gy = np.meshgrid(np.linspace(margin, width - margin, cols), np.linspace(margin, height - margin, rows))
    pts = np.stack([(gx + rng.uniform(-jitter, jitter, gx.shape)).ravel(),
                    (gy + rng.uniform(-jitter, jitter, gy.shape)).ravel()], axis=1)
    pos = at_pixels(pts, depth=rng.uniform(1.0, 9.0, len(pts)), width=width, height=height)
    tris = []
    for r in range(rows - 1):
        for c in range(cols - 1):
            a, b, d, e = r * cols + c, r * cols + c + 1, (r + 1) * cols + c, (r + 1) * cols + c + 1
            tris += [(a, e, b), (a, d, e)]
    return pts, pos, np.ascontiguousarray(tris, np.int32)


@pytest.mark.parametrize("flat", [False, True])
@pytest.mark.parametrize("jitter", [1.0, 6.0])
def test_a_grid_cell_drawn_as_a_pair_matches_its_triangles_drawn_one_by_one(monkeypatch, flat, jitter):
    """A cell's two triangles in the mesh's order, (a, e, b) then (a, d, e), are drawn in one pass
    by numba's loop (_fill_pair) and one by one by a first launch's threads (_fill_triangle):
    the same picture to the bit (colours interpolated over the corners, depth, flat colours, the
    top-left rule on the shared edge) and the same g-buffer for per-pixel shading. With a big
    jitter some cells fold over (back faces, overlapping cells) and corners fall off the screen."""
    rng = np.random.default_rng(int(jitter))
    width, height = 64, 48
    pts, pos, tris = _jittered_grid(rng, 13, 15, -3, width, height, jitter)
    colors = rng.uniform(0, 255, (len(tris) if flat else len(pts), 3)).astype(np.float32)
    (c1, d1), (c2, d2) = _both_dispatches(
        monkeypatch, lambda: draw_triangles(pos, tris, colors, SCREEN, width, height, flat=flat, parts=3))
    assert np.isfinite(d1).mean() > 0.5
    assert np.array_equal(d1, d2) and np.array_equal(c1, c2)
    if not flat:  # per-pixel shading's g-buffer: each pixel's triangle and its weights
        (t1, w1, s1), (t2, w2, s2) = _both_dispatches(monkeypatch, lambda: deferred_gbuffer(pos, tris, width, height))
        drawn = np.isfinite(d1)
        assert np.array_equal(t1[drawn], t2[drawn]) and np.array_equal(w1[drawn], w2[drawn])
        assert len(np.unique(t1[drawn])) > 100


@pytest.mark.parametrize("shading", ["gouraud", "flat", "phong"])
@pytest.mark.parametrize("jitter", [1.0, 6.0])
def test_a_grid_meshs_cells_set_up_a_row_at_a_time_draw_what_cell_by_cell_and_one_by_one_draw(
        monkeypatch, shading, jitter):
    """The pair fill sets up a batch of cells at once: a grid mesh's row of a chunk read
    straight from the vertices (kernels._pair_setup_row), any other chunk's cells as its walk
    gathers them (_pair_setup_cells). Both give the picture (and per-pixel shading's g-buffer)
    the triangles drawn one by one give, to the bit, in every band split; with a big jitter
    cells fold over (back faces, overlaps) and some lie wholly above or below a band."""
    from relief.systems.generation.mesh import spans
    from relief.systems.raster import RasterBuffers
    from relief.systems.raster.kernels import DISPATCH, vertex_kernel

    rng = np.random.default_rng(int(jitter) + len(shading))
    width, height = 64, 48
    rows, cols = 13, 15  # 12 x 14 cells: one chunk, listed as build_mesh lists a chunk's cells
    pts, pos, tris = _jittered_grid(rng, rows, cols, 2, width, height, jitter)
    flat, deferred = shading == "flat", shading == "phong"
    colors = rng.uniform(0, 255, (len(tris) if flat else len(pts), 3)).astype(np.float32)

    def draw(grid, parts):
        buffers = RasterBuffers.one_chunk(len(pos), len(tris), height, parts)
        buffers.chunk_rows[0, 2] = 1  # inside the view: numba's loop draws its cells in pairs
        buffers.grid = np.array(grid, np.int64)
        buffers.fit_gbuffer(height, width)
        ranges = spans(len(pos))
        vertex_kernel(ranges, pos, SCREEN, width, height, buffers.clip, buffers.screen, buffers.inv_w, buffers.outcode)
        none = buffers.no_colors
        color = np.zeros((height, width, 3), np.uint8)
        depth = np.full((height, width), np.inf, np.float32)
        buffers.draw(tris, np.zeros(1, np.int32), ranges, none if flat else colors, none, colors if flat else none,
                     none, flat, None, 0, np.inf, np.zeros(3, np.int64), color, depth, deferred=deferred)
        return (color, depth, *(a.copy() for a in buffers.gbuffer)) if deferred else (color, depth)

    monkeypatch.setitem(DISPATCH, "threads", True)
    want = draw((0, 0), 1)  # one by one, by the first launch's band kernel
    monkeypatch.setitem(DISPATCH, "threads", False)
    assert np.isfinite(want[1]).mean() > 0.5
    drawn = np.isfinite(want[1])
    for grid in ((rows, cols), (0, 0)):
        for parts in (1, 3, 7):
            got = draw(grid, parts)
            for a, b in zip(got[:2], want[:2], strict=True):
                assert np.array_equal(a, b), (grid, parts)
            for a, b in zip(got[2:], want[2:], strict=True):  # the g-buffer where a triangle was drawn
                assert np.array_equal(a[drawn], b[drawn]), (grid, parts)


@pytest.mark.parametrize("size", [8, 6])
def test_a_cell_tested_against_a_hard_shadow_map_pixel_by_pixel_matches_its_triangles_one_by_one(monkeypatch, size):
    """Cells whose pixels each test a directional light's map (no class known, radius 0): the
    pair fill's loop that chooses each corner's lit or ambient colour draws what the triangles
    drawn one by one draw with shadow_factor, to the bit — for points on the map, past each of
    its edges (lit) and, with a size not a multiple of the tile's, in the tiles' padding."""
    from relief.systems.generation.mesh import spans
    from relief.systems.raster import RasterBuffers
    from relief.systems.raster.kernels import vertex_kernel
    from relief.systems.shadow import ShadowMap

    rng = np.random.default_rng(size)
    width, height = 64, 48
    pts, pos, tris = _jittered_grid(rng, 9, 11, 2, width, height, 1.5)
    shadow = ShadowMap(size, rng.uniform(0.3, 0.7, (size, size)).astype(np.float32))
    shadow.retile()
    shadow.block = np.zeros((size, size, 2), np.float32)  # read for soft shadows only
    # the map's texel positions run from 2.5 texels before it to 2.5 past it, both ways
    u = (pts[:, 0] / width * (size + 5) - 2.5).astype(np.float32)
    v = (pts[:, 1] / height * (size + 5) - 2.5).astype(np.float32)
    shadow.receiver_tex = np.stack([u, v, rng.uniform(0.0, 1.0, len(pts)), np.ones(len(pts))], 1).astype(np.float32)
    lit = rng.uniform(100, 255, (len(pts), 3)).astype(np.float32)
    ambient = rng.uniform(0, 90, (len(pts), 3)).astype(np.float32)

    def draw():
        buffers = RasterBuffers.one_chunk(len(pos), len(tris), height, 3)
        buffers.chunk_rows[0, 2] = 1  # inside the view: numba's loop draws its cells in pairs
        ranges = spans(len(pos))
        vertex_kernel(ranges, pos, SCREEN, width, height, buffers.clip, buffers.screen, buffers.inv_w, buffers.outcode)
        color = np.zeros((height, width, 3), np.uint8)
        depth = np.full((height, width), np.inf, np.float32)
        none = buffers.no_colors
        buffers.draw(tris, np.zeros(1, np.int32), ranges, lit, ambient, none, none, False, shadow, 0, np.inf,
                     np.zeros(3, np.int64), color, depth)
        return color, depth

    (c1, d1), (c2, d2) = _both_dispatches(monkeypatch, draw)
    assert np.isfinite(d1).mean() > 0.7
    assert np.array_equal(d1, d2) and np.array_equal(c1, c2)
    drawn = np.isfinite(d1)
    dark = (c1.max(axis=2) < 95) & drawn  # ambient colours lie below 90, lit ones above 100
    assert 0.1 < dark.sum() / drawn.sum() < 0.9  # both kinds of pixel, and lit ones past the map's edges:
    assert not dark[:, :width // 8].any() and not dark[:, -width // 8:].any()


def deferred_gbuffer(pos, tris, width, height):
    """What the rasterizer leaves for per-pixel shading: (H, W) triangle, (H, W, 2) weights of its
    vertices 0 and 1, (H, W) lit fraction."""
    from relief.systems.generation.mesh import spans
    from relief.systems.raster import RasterBuffers
    from relief.systems.raster.kernels import vertex_kernel

    buffers = RasterBuffers.one_chunk(len(pos), len(tris), height, 3)
    buffers.fit_gbuffer(height, width)
    ranges = spans(len(pos))
    vertex_kernel(ranges, pos, SCREEN, width, height, buffers.clip, buffers.screen, buffers.inv_w, buffers.outcode)
    none = buffers.no_colors
    depth = np.full((height, width), np.inf, np.float32)
    buffers.draw(np.ascontiguousarray(tris, np.int32), np.zeros(1, np.int32), ranges, none, none, none, none, False,
                 None, 0, np.inf, np.zeros(3, np.int64), np.empty((height, width, 3), np.uint8), depth, deferred=True)
    return buffers.gbuffer


@st.composite
def layered(draw):
    n = draw(st.integers(2, 6))
    depths = draw(st.lists(st.integers(1, 1000), min_size=n, max_size=n, unique=True))
    tris = []
    for d in depths:
        pts = draw(st.lists(point, min_size=3, max_size=3))
        tris.append((pts, d))
    return tris, draw(st.permutations(range(n)))


def layered_mesh(tris):
    """Positions, triangles and colours of the layered() triangles, each drawn with both windings
    so that every triangle is front-facing one way."""
    pos, idx, col = [], [], []
    for k, (pts, d) in enumerate(tris):
        base = len(pos)
        pos.extend(at_pixels(pts, depth=d / 10.0))
        idx.extend([(base, base + 1, base + 2), (base, base + 2, base + 1)])
        col.extend([(k * 40.0, 255.0 - k * 40.0, 7.0)] * 3)
    return np.array(pos), np.array(idx), np.array(col)


@given(layered())
def test_the_nearest_fragment_wins_whatever_the_order(case):
    tris, order = case
    pos, idx, col = layered_mesh(tris)
    c1, d1 = draw_triangles(pos, idx, col, SCREEN, W, H)
    perm = np.concatenate([[2 * o, 2 * o + 1] for o in order])
    c2, d2 = draw_triangles(pos, idx[perm], col, SCREEN, W, H)
    c3, d3 = draw_triangles(pos, idx[perm], col, SCREEN, W, H, parts=2)
    assert np.array_equal(c1, c2) and np.array_equal(d1, d2)
    assert np.array_equal(c1, c3) and np.array_equal(d1, d3)
    # And the depth is the minimum over the covering triangles.
    want = np.full((H, W), np.inf)
    for pts, d in tris:
        cov = ref_coverage(pts) | ref_coverage([pts[0], pts[2], pts[1]])
        want[cov] = np.minimum(want[cov], d / 10.0)
    np.testing.assert_allclose(d1, want, rtol=1e-6)


def test_perspective_correct_interpolation():
    width, height = 64, 48
    view = look_at([0, 3, 6], [0, 0, -4], [0, 1, 0])
    proj = perspective(60, width / height, 0.1, 100)
    m = proj @ view
    # A floor quad from z = 2 to z = -20 whose red channel goes 0 -> 220 with z.
    pos = np.array([[-10, 0, 2], [10, 0, 2], [10, 0, -20], [-10, 0, -20]], np.float32)
    red = np.array([0, 0, 220, 220], np.float32)
    col = np.stack([red, np.zeros(4), np.zeros(4)], axis=1)
    color, depth = draw_triangles(pos, np.array([[0, 1, 2], [0, 2, 3]]), col, m, width, height)
    inv = np.linalg.inv(m)
    eye = np.array([0, 3, 6.0])
    checked = 0
    for j in range(0, height, 5):
        for i in range(0, width, 5):
            if not np.isfinite(depth[j, i]):
                continue
            ndc = np.array([(i + 0.5) / width * 2 - 1, 1 - (j + 0.5) / height * 2, 0.0, 1.0])
            p = inv @ ndc
            ray = p[:3] / p[3] - eye
            t = -eye[1] / ray[1]  # hit the plane y = 0
            hit = eye + t * ray
            want_red = (2 - hit[2]) / 22 * 220
            assert abs(int(color[j, i, 0]) - want_red) <= 1.0, (i, j)
            view_depth = -(view @ np.array([*hit, 1.0]))[2]
            assert depth[j, i] == pytest.approx(view_depth, rel=1e-4)
            checked += 1
    assert checked > 20


def test_near_plane_clipping_keeps_the_part_in_front():
    width, height = 40, 30
    view = look_at([0, 1, 0], [0, 1, -1], [0, 1, 0])
    m = perspective(90, width / height, 0.5, 100) @ view
    # A floor triangle that reaches behind the camera.
    pos = np.array([[-50, 0, 10], [50, 0, 10], [0, 0, -50]], np.float32)
    color, depth = draw_triangles(pos, np.array([[0, 1, 2]]), np.full((3, 3), 100.0), m, width, height)
    assert np.isfinite(depth[height - 1]).all()  # the floor fills the bottom row
    assert not np.isfinite(depth[: height // 2 - 1]).any()  # nothing above the horizon
    finite = depth[np.isfinite(depth)]
    assert finite.min() >= 0.5 - 1e-4 and not np.isnan(depth).any()


def test_a_huge_triangle_through_the_guard_band_fills_the_screen():
    pts = [(-5000.0, -5000.0), (-5000.0, 9000.0), (9000.0, -5000.0)]
    assert coverage(pts).all()


def test_far_plane_drops_fragments():
    assert coverage([(0, 0), (0, 8), (8, 0)], far=0.5).sum() == 0
    assert coverage([(0, 0), (0, 8), (8, 0)], far=1.5).sum() == 28


def test_flat_colours_are_exact():
    pos = at_pixels([(0, 0), (0, 8), (8, 0)], depth=[1.0, 3.0, 7.0])
    color, _ = draw_triangles(pos, np.array([[0, 1, 2]]), np.array([[12.4, 200.6, 99.5]]), SCREEN, W, H, flat=True)
    covered = color[0, 0]
    assert covered.tolist() == [12, 201, 100]
    assert (color[np.array([[i + j < 7 for i in range(8)] for j in range(8)])] == covered).all()


@given(layered(), st.integers(2, 11))
def test_bands_of_rows_change_nothing(case, parts):
    # Each thread draws one band of rows; a triangle that crosses a band edge is drawn by both
    # bands, clipped to each. The picture must be the same as drawn by one thread (more bands
    # than rows included: some are empty).
    pos, idx, col = layered_mesh(case[0])
    c1, d1 = draw_triangles(pos, idx, col, SCREEN, W, H)
    c2, d2 = draw_triangles(pos, idx, col, SCREEN, W, H, parts=parts)
    assert np.array_equal(c1, c2) and np.array_equal(d1, d2)


def test_band_split_balances_triangles_and_pixels():
    from relief.systems.raster.primitives import TRIANGLE_COST, band_split_kernel

    height = 100
    # Two chunks: 300 triangles over rows 0-9, 100 over rows 50-99; no pixels last frame.
    rows = np.array([[0, 9 * SUBPIXEL], [50 * SUBPIXEL, 99 * SUBPIXEL]], np.int64)
    visible = np.array([0, 1], np.int32)
    cum = np.array([0, 300, 400], np.int64)
    pixels = np.zeros(height, np.int64)
    cost = np.empty(height + 1)
    bounds = np.empty(3, np.int64)
    band_split_kernel(rows, visible, 2, cum, pixels, cost, bounds)
    # Half the work (200 of 400 triangles) lies in rows 0-6.
    assert bounds[0] == 0 and bounds[2] == height and 6 <= bounds[1] <= 8
    # Pixels count too: 10 000 covered pixels in the last 10 rows pull the split down.
    pixels[90:] = 1000
    band_split_kernel(rows, visible, 2, cum, pixels, cost, bounds)
    assert TRIANGLE_COST * 400 < 10_000  # so more than half the work is in rows 90-99
    assert 90 < bounds[1] < 100
    # Bounds never decrease and cover every row, however many bands.
    bounds = np.empty(9, np.int64)
    band_split_kernel(rows, visible, 2, cum, pixels, cost, bounds)
    assert bounds[0] == 0 and bounds[-1] == height and (np.diff(bounds) >= 0).all()


def test_a_frame_is_the_same_on_one_thread_and_on_two():
    import numba

    from relief.engine.app import render_frame
    from relief.engine.preset import apply_overrides
    from relief.engine.sources import resolve

    preset = apply_overrides(resolve(None, [], (160, 120)), ["render.shadows=true"], "test")
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = render_frame(preset).copy()
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = render_frame(preset).copy()
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(one, two)


def _frame_both_ways(monkeypatch, overrides):
    """A frame of the default scene with ``overrides``, drawn by numba's parallel loop (every
    launch but a first: a grid cell's two triangles in one pass) and by the process's own threads
    (a first launch: triangles one by one), and the raster buffers of the last."""
    from relief.engine.app import build_world, core_schedule
    from relief.engine.preset import apply_overrides
    from relief.engine.sources import resolve
    from relief.systems.raster.kernels import DISPATCH

    preset = apply_overrides(resolve(None, [], (160, 120)), overrides, "test")
    frames = []
    for threads in (False, True):
        monkeypatch.setitem(DISPATCH, "threads", threads)
        world = build_world(preset)
        core_schedule().run(world)
        frames.append(world.resource("framebuffer").copy())
    return frames, world.resource("raster_buffers")


LOW = ["camera.position=[6, 9, 6]", "camera.target=[40, 2, 40]", "camera.near=0.5"]  # over a 65² map


@pytest.mark.parametrize("overrides", [
    ["render.shading=gouraud"],
    ["render.shading=flat", "render.shadow_method=map", "render.shadow_filter=none"],
    ["render.shading=gouraud", "render.shadow_method=map", "render.shadow_filter=none"],  # no class known yet
    ["render.shading=phong", "render.shadow_filter=pcf5"],
    ["render.shading=gouraud", "render.lod.max_error_px=1", "terrain.size=513"],  # LOD nodes and their skirts
    ["render.shading=gouraud", "terrain.size=65", *LOW],  # triangles through the near plane and the guard band
    ["render.shading=phong", "render.shadow_method=map", "terrain.size=65", *LOW],
], ids=["gouraud", "flat-map", "gouraud-map", "phong-soft", "lod", "near-gouraud", "near-phong-map"])
def test_a_frame_is_the_same_whichever_threads_deal_the_bands(monkeypatch, overrides):
    """numba's parallel loop (every launch but a first, cells in pairs) and the process's own
    threads (a first launch, while the loop compiles in the helper; triangles alone) draw the
    same picture, to the bit, whatever the shading, shadows, level of detail and clipping."""
    from relief.systems.raster.kernels import NEEDS_CLIP

    (by_numba, by_threads), buffers = _frame_both_ways(monkeypatch, ["render.shadows=true", *overrides])
    assert np.array_equal(by_threads, by_numba)
    assert len(np.unique(by_numba.reshape(-1, 3), axis=0)) > 200  # a real picture, not a flat one
    if "camera.near=0.5" in overrides:
        assert np.any(buffers.outcode & NEEDS_CLIP)  # the clipping path was drawn, both ways


@pytest.mark.parametrize("overrides, some_outside", [
    ([], False),  # the whole map in view
    (["render.lod.max_error_px=1", "terrain.size=513"], False),  # a frame mesh's nodes, with their skirts
    (["camera.position=[200, 40, -60]", "camera.target=[120, 0, 120]"], True),  # a low view: chunks off the sides
    (["terrain.size=129", "camera.position=[20, 30, 20]", "camera.target=[80, 0, 80]", "camera.near=0.5"], True),
], ids=["default", "lod", "oblique", "near"])
def test_a_chunk_marked_inside_the_view_has_no_vertex_to_clip_or_cull(overrides, some_outside):
    """chunk_rows_kernel marks a chunk whose box lies inside the view frustum (the pair fill then
    reads none of its outcodes, and draws the others as a first launch does): every vertex of a
    marked chunk's triangles has outcode 0; views with chunks through the near plane or off the
    screen mark the others 0."""
    from relief.engine.app import build_world, core_schedule
    from relief.engine.preset import apply_overrides
    from relief.engine.sources import resolve

    world = build_world(apply_overrides(resolve(None, [], (160, 120)), overrides, "test"))
    core_schedule().run(world)
    mesh = world.get(world.single("terrain_shape"), "mesh")
    buffers = world.resource("raster_buffers")
    visible = buffers.visible[:buffers.n_visible]
    inside = visible[buffers.chunk_rows[visible, 2] == 1]
    assert 0 < len(inside)
    assert (len(inside) < len(visible)) == some_outside
    for k in inside:
        corners = mesh.triangles[mesh.chunk_start[k]:mesh.chunk_end[k]].ravel()
        assert not np.any(buffers.outcode[corners]), f"chunk {k} marked inside has a vertex outside the view"


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="reads x86 code")
def test_the_pair_fills_batches_of_cells_are_set_up_with_vector_arithmetic():
    """The pair fill's setups of a grid row and of a gathered batch compile to packed (vector)
    code, the inverse areas divided several cells at once: read by index inside the loop (a
    gather), the batch's setup stayed scalar and a frame mesh's raster took 1.1-1.4x as long."""
    import numba

    from relief.systems.generation.mesh import CHUNK
    from relief.systems.raster.kernels import PAIR_FLOAT_FIELDS, PAIR_INT_FIELDS, _pair_setup_cells, _pair_setup_row

    cols = 40
    rng = np.random.default_rng(5)
    screen = rng.integers(0, 64 * 256, (3 * cols, 2)).astype(np.int64)
    for kernel, args in ((_pair_setup_row, (screen, 1, CHUNK, cols, 0, 64, 48, 0, 48)), (_pair_setup_cells, (CHUNK, 64, 48, 0, 48))):
        ints = rng.integers(0, 64 * 256, PAIR_INT_FIELDS * CHUNK).astype(np.int64)
        options = {k: v for k, v in kernel.targetoptions.items() if k not in ("cache", "nopython")}  # cached: unreadable
        fresh = numba.njit(**options)(kernel.py_func)
        fresh(*args, ints, np.zeros(PAIR_FLOAT_FIELDS * CHUNK, np.float32))
        assert "vdivps" in "".join(fresh.inspect_asm().values()), kernel.__name__


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="reads x86 code")
def test_the_vertex_stages_loops_compile_to_vector_arithmetic():
    """The camera's and the light's vertex spans compile to packed (vector) float64 arithmetic:
    written over 2-D views, or with ``sx if keep else 0``, their loops stayed scalar and the
    stages took 1.35x and 1.64x as long (issue 16, topdown-300)."""
    import numba

    from relief.systems.raster.kernels import _vertex_span
    from relief.systems.shadow.kernels import _light_vertex_span

    n = 64
    pos = np.random.default_rng(0).random((n, 3), dtype=np.float32)
    m = np.eye(4)
    m[3, 2] = 0.1
    spans = ((_vertex_span, (0, n, pos, m, 800, 600, np.zeros((n, 4), np.float32), np.zeros((n, 2), np.int64),
                             np.zeros(n, np.float32), np.zeros(n, np.uint8))),
             (_light_vertex_span, (0, n, pos, m, 1024, np.zeros((n, 4), np.float32), np.zeros((n, 2), np.int64),
                                   np.zeros(n, np.float32), np.zeros(n, np.bool_))))
    for span, args in spans:
        fresh = numba.njit(nogil=True, _nrt=False, error_model="numpy")(span.py_func)  # cached code cannot be read
        fresh(*args)
        code = "".join(fresh.inspect_asm().values())
        assert "mulpd" in code, span.__name__
