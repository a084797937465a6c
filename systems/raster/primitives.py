"""Raster primitives shared by the main pass (``kernels.py``) and the shadow pass
(``relief.systems.shadow.kernels``): fixed-point screen coordinates, the point transform, pixel
bounds and exact integer edge functions with the top-left rule, and the banding of a target's
rows (each chunk's row range, clearing rows, splitting rows into bands of equal work).

The kernels that inline these helpers are compiled again after this module changes: their disk
cache follows the modules their files import (:mod:`relief.engine.kernel_cache`).
"""

from __future__ import annotations

import numpy as np

from relief.engine.jit import inline_kernel, kernel
from relief.systems.generation.mesh import CHUNK

SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
HALF_PIXEL = SUBPIXEL // 2

# Guard band: vertices within GUARD * w of the centre are rasterised without x/y clipping;
# beyond, triangles are clipped to the guard band so fixed-point screen coordinates stay small.
GUARD = 4.0

# The shadow map as the main pass reads it: square tiles of TILE x TILE texels, each tile's
# texels side by side in memory (relief.systems.shadow.ShadowMap.tiles).
TILE_BITS = 2
TILE = 1 << TILE_BITS
TILE_MASK = TILE - 1


def tiles_shape(size: int) -> tuple[int, int]:
    """The array holding a ``size`` x ``size`` map in tiles: T rows of T tiles, T = ceil(size /
    TILE), each tile's TILE² texels side by side."""
    n = -(-size // TILE)
    return n, n * TILE * TILE


@inline_kernel
def tile_address(y, x):
    """Where texel (y, x) >= 0 of a map lies in the array of :func:`tiles_shape`: row y // TILE,
    column (x // TILE) TILE² + (y % TILE) TILE + x % TILE, both unsigned (numba tests a signed
    index for being negative). The shadow pass writes its tiles and the main pass reads them
    through this one mapping."""
    return (np.uint64(y >> TILE_BITS),
            np.uint64(((x >> TILE_BITS) << (2 * TILE_BITS)) | ((y & TILE_MASK) << TILE_BITS) | (x & TILE_MASK)))


@inline_kernel
def box_distance(eye, x0, x1, y0, y1, z0, z1):
    """The distance from ``eye`` (3,) to the nearest point of the box [x0, x1] x [y0, y1] x
    [z0, z1] (0 inside it): a level-of-detail node's, or a chunk's."""
    dx = max(x0 - eye[0], 0.0, eye[0] - x1)
    dy = max(y0 - eye[1], 0.0, eye[1] - y1)
    dz = max(z0 - eye[2], 0.0, eye[2] - z1)
    return np.sqrt(dx * dx + dy * dy + dz * dz)

@inline_kernel
def transform_point(m, xyz, i):
    """``m @ (x, y, z, 1)`` for point i of ``xyz``, a (N, 3) float32 array flattened (x, y, z
    side by side), in float64. Flat, the loads' strides are constants to LLVM: a loop over the
    rows of a 2-D view reads them through the view's runtime shape, which its vectoriser cannot
    tell from the stores' (a possible overlap), and leaves scalar."""
    x = np.float64(xyz[3 * i])
    y = np.float64(xyz[3 * i + 1])
    z = np.float64(xyz[3 * i + 2])
    return (m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3],
            m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3],
            m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3],
            m[3, 0] * x + m[3, 1] * y + m[3, 2] * z + m[3, 3])


@inline_kernel
def viewport(x, y, iw, width, height):
    """Clip-space x, y (with ``iw`` = 1 / w) to fixed-point screen coordinates on a
    ``width`` x ``height`` target: x to the right, y down (row 0 at the top)."""
    return (np.int64(np.rint((x * iw * 0.5 + 0.5) * width * SUBPIXEL)),
            np.int64(np.rint((0.5 - y * iw * 0.5) * height * SUBPIXEL)))


@inline_kernel
def _owns_zero(ax, ay, bx, by):
    # Top-left rule for an edge a -> b of a triangle with positive area in y-down coordinates:
    # pixels exactly on the edge belong to it if it is a left edge (going up) or a top edge
    # (horizontal, going right). Reversing the edge flips the answer, so of two triangles
    # sharing an edge exactly one owns the pixels on it.
    dy = by - ay
    return (dy < 0) | ((dy == 0) & (bx > ax))  # no branch: the shadow pass's setup vectorises


@inline_kernel
def next_cell(triangles, screen, t, t_end):
    """The grid cell that starts at triangle ``t`` (< ``t_end``, the end of its chunk), as both
    passes walk a chunk: a triangle (i0, i1, i2) followed by (i0, i3, i1) is a cell, as the
    terrain's meshes list them; a triangle without its pair is drawn alone (``pair`` False, i3 =
    i2). Returns the corners i0..i3, ``pair``, their fixed-point rows y0..y3 on ``screen`` (for
    the band test) and the next cell's first triangle."""
    tu = np.uint64(t)  # unsigned indices: numba tests a signed one for being negative
    i0 = triangles[tu, 0]
    i1 = triangles[tu, 1]
    i2 = triangles[tu, 2]
    i3 = i2
    pair = False
    nu = tu + np.uint64(1)  # the next triangle
    if t + 1 < t_end and triangles[nu, 0] == i0 and triangles[nu, 2] == i1:
        i3 = triangles[nu, 1]
        pair = True
    return (i0, i1, i2, i3, pair, screen[np.uint64(i0), 1], screen[np.uint64(i1), 1], screen[np.uint64(i2), 1],
            screen[np.uint64(i3), 1], t + 2 if pair else t + 1)


@inline_kernel
def cell_areas(xa, ya, xb, yb, xc, yc, xd, yd):
    """Twice the signed areas of a grid cell's two triangles as next_cell names their corners,
    (a, b, c) and (a, d, b), in fixed point: negative where a triangle faces the viewer (the
    camera, or the light), as both passes draw them (as (a, c, b) and (a, b, d))."""
    return ((xb - xa) * (yc - ya) - (yb - ya) * (xc - xa), (xd - xa) * (yb - ya) - (yd - ya) * (xb - xa))


@inline_kernel
def grid_chunk(k, grid_rows, grid_cols):
    """The cells of chunk k of a grid mesh of ``grid_rows`` x ``grid_cols`` vertices, as
    build_mesh lists them (CHUNK x CHUNK cells a chunk from its corner, chunks row by row):
    its rows ``r_lo`` to ``r_hi - 1``, and ``n`` cells a row from column ``c_lo``."""
    across = (grid_cols - 2) // CHUNK + 1  # chunks a row
    r_lo = (k // across) * CHUNK
    c_lo = (k % across) * CHUNK
    return r_lo, min(r_lo + CHUNK, grid_rows - 1), c_lo, min(CHUNK, grid_cols - 1 - c_lo)


@inline_kernel
def row_span(screen, first, n):
    """The lowest and highest fixed-point row of vertices ``first`` to ``first + n`` on ``screen``
    (a grid row's, both passes' batched setups: rows of cells that miss a band are skipped)."""
    lo = screen[np.uint64(first), 1]
    hi = lo
    for i in range(1, n + 1):
        y = screen[np.uint64(first + i), 1]
        lo = min(lo, y)
        hi = max(hi, y)
    return lo, hi


@inline_kernel
def pixel_bounds(x0, y0, x1, y1, x2, y2, width, height):
    """The pixels (i_lo..i_hi, j_lo..j_hi) whose centres (i * SUBPIXEL + HALF_PIXEL) lie in the
    fixed-point triangle's bounding box, clipped to the target; empty when lo > hi."""
    i_lo = max(0, (min(x0, min(x1, x2)) - HALF_PIXEL + SUBPIXEL - 1) >> SUBPIXEL_BITS)
    i_hi = min(width - 1, (max(x0, max(x1, x2)) - HALF_PIXEL) >> SUBPIXEL_BITS)
    j_lo = max(0, (min(y0, min(y1, y2)) - HALF_PIXEL + SUBPIXEL - 1) >> SUBPIXEL_BITS)
    j_hi = min(height - 1, (max(y0, max(y1, y2)) - HALF_PIXEL) >> SUBPIXEL_BITS)
    return i_lo, i_hi, j_lo, j_hi


@inline_kernel
def edge_setup(x0, y0, x1, y1, x2, y2, i_lo, j_lo):
    """Top-left biases and edge functions at pixel (i_lo, j_lo) of a positive-area triangle.

    The edge function of edge p->q at s is (qx - px) * (sy - py) - (qy - py) * (sx - px); e0 is
    the edge opposite vertex 0 (1->2), so e0 / area is vertex 0's barycentric weight. Each
    biased value is >= 0 exactly where the pixel is covered.
    """
    bias0 = np.int64(_owns_zero(x1, y1, x2, y2)) - 1  # 0 if it owns them, else -1
    bias1 = np.int64(_owns_zero(x2, y2, x0, y0)) - 1
    bias2 = np.int64(_owns_zero(x0, y0, x1, y1)) - 1
    px = np.int64(i_lo) * SUBPIXEL + HALF_PIXEL
    py = np.int64(j_lo) * SUBPIXEL + HALF_PIXEL
    e0 = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1) + bias0
    e1 = (x0 - x2) * (py - y2) - (y0 - y2) * (px - x2) + bias1
    e2 = (x1 - x0) * (py - y0) - (y1 - y0) * (px - x0) + bias2
    return bias0, bias1, bias2, e0, e1, e2


@inline_kernel
def edge_steps(x0, y0, x1, y1, x2, y2):
    """How the edge functions of :func:`edge_setup` change per pixel to the right (the three
    ``_dx``) and per row down (the three ``_dy``)."""
    return ((y1 - y2) * SUBPIXEL, (y2 - y0) * SUBPIXEL, (y0 - y1) * SUBPIXEL,
            (x2 - x1) * SUBPIXEL, (x0 - x2) * SUBPIXEL, (x1 - x0) * SUBPIXEL)


@inline_kernel
def store_edges(ints, c, drawn, row, dx, dy, e0, e1, e2, e0_dx, e1_dx, e2_dx, e0_dy, e1_dy, e2_dy):
    """A triangle's three edge functions at its box's corner and their steps into cell c of a
    batch set up at once (both passes: a field f of cell c at ``f * CHUNK + c`` of ``ints``), in
    fields ``row`` to ``row + 2``, ``dx`` to ``dx + 2`` and ``dy`` to ``dy + 2``; with ``drawn``
    0 (the triangle is not drawn) edge functions of -1, which cover nothing, and steps of 0."""
    ints[row * CHUNK + c] = (e0 + 1) * drawn - 1
    ints[(row + 1) * CHUNK + c] = (e1 + 1) * drawn - 1
    ints[(row + 2) * CHUNK + c] = (e2 + 1) * drawn - 1
    ints[dx * CHUNK + c] = e0_dx * drawn
    ints[(dx + 1) * CHUNK + c] = e1_dx * drawn
    ints[(dx + 2) * CHUNK + c] = e2_dx * drawn
    ints[dy * CHUNK + c] = e0_dy * drawn
    ints[(dy + 1) * CHUNK + c] = e1_dy * drawn
    ints[(dy + 2) * CHUNK + c] = e2_dy * drawn


@kernel
def chunk_rows_kernel(chunk_min, chunk_max, clip_from_world, size, rows):
    """The fixed-point row range ``rows[k, 0:2] = (lo, hi)`` of a ``size``-row target that chunk
    k's bounding box can reach through ``clip_from_world`` (every row if part of the box is
    behind the eye), ``rows`` (K, 3) int64. The main pass and the shadow pass use it to skip
    chunks outside a band.

    ``rows[k, 2]`` is 1 where the whole box lies inside the view frustum,
    every corner by a margin of 1e-7 w: every vertex in it then has outcode 0 (the frustum's
    tests are linear in the position, so what holds at a box's corners holds inside it, and the
    margin is some nine orders above the rounding of the vertex stage's float64 transform):
    neither pass reads theirs (the main pass's outcodes, the shadow pass's usable flags, which
    the light's frustum implies)."""
    m = clip_from_world
    for k in range(chunk_min.shape[0]):
        lo = np.inf
        hi = -np.inf
        inside = True
        for corner in range(8):
            x = chunk_max[k, 0] if corner & 1 else chunk_min[k, 0]
            y = chunk_max[k, 1] if corner & 2 else chunk_min[k, 1]
            z = chunk_max[k, 2] if corner & 4 else chunk_min[k, 2]
            cx = m[0, 0] * x + m[0, 1] * y + m[0, 2] * z + m[0, 3]
            cy = m[1, 0] * x + m[1, 1] * y + m[1, 2] * z + m[1, 3]
            cz = m[2, 0] * x + m[2, 1] * y + m[2, 2] * z + m[2, 3]
            cw = m[3, 0] * x + m[3, 1] * y + m[3, 2] * z + m[3, 3]
            if not (cw > 0.0):
                lo = -np.inf
                hi = np.inf
                inside = False
                break
            margin = 1e-7 * cw
            if not (cw - abs(cx) > margin and cw - abs(cy) > margin and cw - abs(cz) > margin):
                inside = False
            v = (0.5 - cy / cw * 0.5) * size * SUBPIXEL
            lo = min(lo, v)
            hi = max(hi, v)
        rows[k, 0] = np.int64(max(lo, -1e15)) - SUBPIXEL
        rows[k, 1] = np.int64(min(hi, 1e15)) + SUBPIXEL
        rows[k, 2] = 1 if inside else 0


@inline_kernel
def clear_rows(depth, lo, hi, counts):
    """Set rows lo..hi-1 of a depth buffer to +inf, first counting each row's finite values
    into ``counts`` (what the last frame covered there, for the next band split)."""
    for j in range(lo, hi):
        count = 0
        for i in range(depth.shape[1]):
            count += np.int64(depth[j, i] < np.inf)
            depth[j, i] = np.inf
        counts[j] = count


# Relative cost of a triangle's setup against one covered pixel, for balancing the bands.
TRIANGLE_COST = 4.0


@kernel
def band_split_kernel(chunk_rows, visible, n_visible, cum, row_pixels, cost, bounds):
    """Split the target's rows into ``len(bounds) - 1`` bands of about equal work: each visible
    chunk's triangles spread over the rows it reaches, plus the pixels each row covered in the
    previous frame (``row_pixels``). Writes ``bounds`` (first row of each band, then the row
    count); ``cost`` is (H + 1,) float64 scratch."""
    height = row_pixels.shape[0]
    parts = bounds.shape[0] - 1
    for j in range(height + 1):
        cost[j] = 0.0
    for n in range(n_visible):
        k = visible[n]
        r0 = min(max(chunk_rows[k, 0] >> SUBPIXEL_BITS, 0), height - 1)
        r1 = min(max(chunk_rows[k, 1] >> SUBPIXEL_BITS, 0), height - 1)
        per_row = TRIANGLE_COST * (cum[n + 1] - cum[n]) / (r1 - r0 + 1)
        cost[r0] += per_row
        cost[r1 + 1] -= per_row
    run = 0.0
    total = 0.0
    for j in range(height):
        run += cost[j]
        cost[j] = run + row_pixels[j]
        total += cost[j]
    bounds[0] = 0
    acc = 0.0
    p = 1
    for j in range(height):
        acc += cost[j]
        while p < parts and acc >= total * p / parts:
            bounds[p] = j + 1
            p += 1
    while p < parts:
        bounds[p] = height
        p += 1
    bounds[parts] = height
