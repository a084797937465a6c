"""Shadow pass kernels: the terrain's depth as seen from the light, into the shadow map.

The light's clip space comes from an orthographic (directional light) or perspective (point
light) projection fitted to the terrain. Depth is NDC z mapped to [0, 1], which is linear on the
shadow map's screen for both projections, so the pass interpolates it with the same barycentric
weights and exact fixed-point edge functions as the main pass.

Each triangle's depth is pushed away from the light by a slope-scaled bias (like
``glPolygonOffset(factor, units)``): the depth change across one texel, times ``slope_factor``,
plus ``constant``. Lit slopes then pass their own shadow test (no acne), and the offset stays
small where the surface faces the light, so shadows stay attached to what casts them.

Only faces turned towards the light are drawn. The terrain is a heightfield: a ray from a point
on it towards the light, once it leaves the surface, can only be blocked where it enters the
surface again from above — through a face turned towards the light. (A point on a face turned
away is unlit by its N·L anyway.) That halves the work when the light is low.

Once the light holds still, :func:`light_classes_kernel` finds the triangles whose every pixel
the main pass would find lit (or hidden), so that it skips their tests.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from relief.engine.jit import (
    begin_share,
    chunk_size,
    claim_slot,
    end_share,
    inline_kernel,
    parallel_kernel,
    row_chunk,
    store_whole,
    try_band,
    uncounted_kernel,
    vector_kernel,
)
from relief.systems.generation.mesh import CHUNK
from relief.systems.raster.primitives import (
    GUARD,
    HALF_PIXEL,
    SUBPIXEL,
    TILE,
    cell_areas,
    clear_rows,
    edge_setup,
    edge_steps,
    grid_chunk,
    next_cell,
    pixel_bounds,
    row_span,
    store_edges,
    tile_address,
    transform_point,
    viewport,
)

MAX_SLOPE_BIAS = 0.01  # depth units: edge-on triangles would otherwise get an unbounded offset


@parallel_kernel
def light_vertex_kernel(ranges, world_pos, light_from_world, size, light_tex, screen, depth, usable):
    """Transform the vertices in ``ranges`` ((M, 2) int64 [start, end)) to the light's clip
    space and onto the shadow map.

    light_tex : (N, 4) float32 out, homogeneous texel position (U, V, D, W) for the main pass's
        per-pixel test: texel (U / W, V / W), depth D / W in [0, 1]
    screen : (N, 2) int64 out, fixed-point texel coordinates; depth : (N,) float32 out
    usable : (N,) bool out, False behind the light or far outside the map
    """
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        _light_vertex_span(ranges[s, 0], ranges[s, 1], world_pos, light_from_world, size, light_tex, screen, depth,
                           usable)
    chunk_size(old)


@vector_kernel
def _light_vertex_span(start, end, world_pos, light_from_world, size, light_tex, screen, depth, usable):
    """Vertices ``start`` to ``end - 1`` of :func:`light_vertex_kernel`, a kernel of its own, over
    views from the span's start, without a branch, so that the loop vectorises
    (:data:`relief.engine.jit.vector_kernel`): light_vertex_kernel 0.89-0.91x on topdown-300
    (one process, alternating). A vertex that is not usable gets 0s and depth 1. Flat arrays and
    a product for the screen position, as :func:`relief.systems.raster.kernels._vertex_span`
    (whose loop had stayed scalar without them): light_vertex_kernel 0.611x more (topdown-300,
    a moving light, one process, alternating, the same outputs)."""
    pos = world_pos[start:end].reshape(-1)
    out_tex = light_tex[start:end].reshape(-1)
    out_screen = screen[start:end].reshape(-1)
    out_depth = depth[start:end]
    out_usable = usable[start:end]
    for k in range(out_depth.shape[0]):
        cx, cy, cz, cw = transform_point(light_from_world, pos, k)
        out_tex[4 * k] = (cx * 0.5 + cw * 0.5) * size
        out_tex[4 * k + 1] = (cw * 0.5 - cy * 0.5) * size
        out_tex[4 * k + 2] = cz * 0.5 + cw * 0.5
        out_tex[4 * k + 3] = cw
        ok = (cw > 0.0) & (cz >= -cw) & (abs(cx) <= GUARD * cw) & (abs(cy) <= GUARD * cw)
        out_usable[k] = ok
        iw = 1.0 / cw
        sx, sy = viewport(cx, cy, iw, size, size)
        kept = np.int64(ok)  # 0 or 1
        out_screen[2 * k] = sx * kept
        out_screen[2 * k + 1] = sy * kept
        out_depth[k] = cz * iw * 0.5 + 0.5 if ok else 1.0


@intrinsic
def _four_texels(typingctx, target, j, i, f0, f1, f2, f0_dx, f1_dx, f2_dx, g0, g1, g2, g0_dx, g1_dx, g2_dx, p, p_dx, q,
                 q_dx):
    """Texels (j, i) to (j, i + 3) of ``target`` ((H, W) float32, C order, i + 3 < W) as
    :func:`_depth_rows`'s four-texel loop draws them, in one vector step: texel k is covered
    by triangle 1 where ``(f0 | f1 | f2) + k * step >= 0`` (its three edge functions, stepped
    by ``f*_dx`` a texel), else by triangle 2 (``g*``), and takes that triangle's depth, ``p``
    (float32) plus ``p_dx`` k times (or ``q``, ``q_dx``), where nearer than the texel's; else it
    keeps its value. The same float32 sums, comparisons and NaN behaviour as the scalar loop, so
    the same map to the bit (tests), in one load and one store of four texels instead of four
    of each and four branches (numba leaves LLVM's SLP vectoriser off, since numba #8705, so the
    unrolled loop stayed scalar). The store writes all four texels back
    (:func:`relief.engine.jit.store_whole`), not as a masked store. The pass 0.760x on
    topdown-300 against the scalar loop (one process, alternating, a moving light)."""
    ints = (f0, f1, f2, f0_dx, f1_dx, f2_dx, g0, g1, g2, g0_dx, g1_dx, g2_dx)
    if not (isinstance(target, types.Array) and target.dtype == types.float32 and target.ndim == 2
            and target.layout == "C" and all(isinstance(x, types.Integer) for x in (j, i, *ints))
            and all(x == types.float32 for x in (p, p_dx, q, q_dx))):
        return None

    def codegen(context, builder, signature, args):
        array_type = signature.args[0]
        array = context.make_array(array_type)(context, builder, args[0])
        row, column = (context.cast(builder, a, t, types.intp) for a, t in zip(args[1:3], signature.args[1:3], strict=True))
        first = cgutils.get_item_pointer(context, builder, array_type, array, [row, column], wraparound=False)
        i32, i64 = ir.IntType(32), ir.IntType(64)
        ints4, floats4 = ir.VectorType(i64, 4), ir.VectorType(ir.FloatType(), 4)
        e = [context.cast(builder, a, t, types.int64) for a, t in zip(args[3:15], signature.args[3:15], strict=True)]

        def splat(x):
            v = builder.insert_element(ir.Constant(ints4, ir.Undefined), x, ir.Constant(i32, 0))
            return builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(i32, 4), [0, 0, 0, 0]))

        def covered(e0, e1, e2, d0, d1, d2):  # the lanes' (e0 | e1 | e2) >= 0, e + k d as k additions give
            k = ir.Constant(ints4, [0, 1, 2, 3])
            lanes = [builder.add(splat(a), builder.mul(k, splat(d))) for a, d in ((e0, d0), (e1, d1), (e2, d2))]
            return builder.icmp_signed(">=", builder.or_(builder.or_(lanes[0], lanes[1]), lanes[2]),
                                       ir.Constant(ints4, [0, 0, 0, 0]))

        def depths(z, dz):  # z, z + dz, (z + dz) + dz, ...: the scalar loop's float32 sums, in order
            v = ir.Constant(floats4, ir.Undefined)
            for k in range(4):
                v = builder.insert_element(v, z, ir.Constant(i32, k))
                z = builder.fadd(z, dz) if k < 3 else z
            return v

        in1 = covered(*e[0:6])
        in2 = covered(*e[6:12])
        address = builder.bitcast(first, floats4.as_pointer())
        old = builder.load(address, align=4)
        v = builder.select(in1, depths(args[15], args[16]), builder.select(in2, depths(args[17], args[18]), old))
        store_whole(builder, builder.select(builder.fcmp_ordered("<", v, old), v, old), address, 4)  # not masked
        return context.get_dummy_value()

    return types.none(target, j, i, *ints, p, p_dx, q, q_dx), codegen


@inline_kernel
def _depth_plane(x0, y0, d0, x1, y1, d1, x2, y2, d2, slope_factor, constant, i_lo, j_lo):
    """Triangle (x0, y0)(x1, y1)(x2, y2) with positive area: edge setup at texel (i_lo, j_lo)
    and its biased depth plane there (value, per-texel x and y steps)."""
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    inv_area = 1.0 / np.float64(area)
    ddx = ((d1 - d0) * (y2 - y0) - (d2 - d0) * (y1 - y0)) * inv_area * SUBPIXEL
    ddy = ((d2 - d0) * (x1 - x0) - (d1 - d0) * (x2 - x0)) * inv_area * SUBPIXEL
    offset = np.float32(min(slope_factor * max(abs(ddx), abs(ddy)), MAX_SLOPE_BIAS) + constant)
    bias0, bias1, bias2, e0, e1, e2 = edge_setup(x0, y0, x1, y1, x2, y2, i_lo, j_lo)
    d = (np.float64(e0 - bias0) * d0 + np.float64(e1 - bias1) * d1 + np.float64(e2 - bias2) * d2) * inv_area + offset
    return e0, e1, e2, d, ddx, ddy


@inline_kernel
def _depth_rows(i_lo, i_hi, j_lo, j_hi, f0_row, f1_row, f2_row, f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy, g0_row,
                g1_row, g2_row, g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy, p_row, p_dx, p_dy, q_row, q_dx, q_dy, narrow,
                target):
    """The texels (i_lo..i_hi, j_lo..j_hi) of a grid cell's box, a cell's two triangles sharing
    an edge in one pass: triangle 1's edge functions ``f*`` and depth ``p`` (float64 at the row's
    start, ``p_dx`` float32 a texel, ``p_dy`` float64 a row), triangle 2's ``g*`` and ``q``
    (edge functions -1, steps 0 for a triangle not drawn). Each texel is tested against both
    (the top-left rule gives a texel on the shared edge to exactly one), and each writes its own
    biased depth plane where nearer. One pass per cell instead of two tiny ones halves the loop
    overhead, which dominates with triangles of a few texels: topdown-300's 1024² map, 2
    threads, 5.2 -> 4.0 ms; the map is the same.

    With ``narrow``, a cell at most four texels wide (every one of topdown-300's, at every light
    direction of its orbit; the default scene's with a 1024² map) is drawn four texels a row
    from its box's first column, whatever its width: one vector step a row
    (:func:`_four_texels`), whose texels choose their depth (or keep the map's) rather than
    branch to it. The row's end no longer mispredicts, nor the coverage test; the columns past
    the box are covered by neither triangle and keep their values, so the map is the same, to
    the bit. As an unrolled scalar loop: the pass 0.898-0.957x on topdown-300 (one process,
    alternating, a moving light), for 1.5 s more of cold compile (medians of 4); as the vector
    step, 0.760x against that loop. (The same loop in the main pass's known-colour fill, four
    pixels a row for cells two or three wide, ran 1.083x, and as a vector step 1.06-1.19x: its
    pixels cost a division and three colours each.)"""
    size_x = target.shape[1]
    four = narrow and i_hi - i_lo < 4 and i_lo + 3 < size_x  # four texels a row, the last ones maybe past the box
    for j in range(j_lo, j_hi + 1):
        f0 = f0_row
        f1 = f1_row
        f2 = f2_row
        g0 = g0_row
        g1 = g1_row
        g2 = g2_row
        p = np.float32(p_row)
        q = np.float32(q_row)
        jr = np.uint64(j)  # unsigned indices: numba tests a signed one for being negative
        if four:  # the same sums and choices as the general loop's, four texels at once
            _four_texels(target, jr, np.uint64(i_lo), f0, f1, f2, f0_dx, f1_dx, f2_dx, g0, g1, g2, g0_dx, g1_dx, g2_dx,
                         p, p_dx, q, q_dx)
        else:
            for i in range(i_lo, i_hi + 1):
                iu = np.uint64(i)
                if (f0 | f1 | f2) >= 0:
                    if p < target[jr, iu]:
                        target[jr, iu] = p
                elif (g0 | g1 | g2) >= 0:
                    if q < target[jr, iu]:
                        target[jr, iu] = q
                f0 += f0_dx
                f1 += f1_dx
                f2 += f2_dx
                g0 += g0_dx
                g1 += g1_dx
                g2 += g2_dx
                p += p_dx
                q += q_dx
        f0_row += f0_dy
        f1_row += f1_dy
        f2_row += f2_dy
        g0_row += g0_dy
        g1_row += g1_dy
        g2_row += g2_dy
        p_row += p_dy
        q_row += q_dy



# A row of grid cells set up at once (:func:`_grid_setup`), CHUNK cells a field in a band's
# scratch rows: the int64 fields, then the float64 ones.
I_LO, I_HI, J_LO, J_HI, F0, F1, F2, F0_DX, F1_DX, F2_DX, F0_DY, F1_DY, F2_DY, G0, G1, G2, G0_DX, G1_DX, G2_DX, G0_DY, \
    G1_DY, G2_DY, USE, XA, YA, XB, YB, XC, YC, XD, YD = range(31)
INT_FIELDS = 31
P, P_DX, P_DY, Q, Q_DX, Q_DY, DA, DB, DC, DD = range(10)
FLOAT_FIELDS = 10


@inline_kernel
def _store_depth_setup(xa, ya, da, xb, yb, db, xc, yc, dc, xd, yd, dd, use1, use2, size_x, size_y, slope_factor,
                       constant, ints, floats, c):
    """Field c of a batch (``f * CHUNK + c`` of ``ints`` and ``floats``): what :func:`_depth_rows`
    needs for the cell of triangle (a, b, c) if ``use1`` and (a, d, b) if ``use2`` (a lone
    triangle passes False), each drawn where it faces the light, on a band of ``size_x`` x
    ``size_y`` texels (``y*`` from the band's first row): the box of the four corners' texels,
    each triangle's edge functions at its corner (as (a, c, b) and (a, b, d): positive areas) and
    biased depth plane (:func:`_depth_plane`). Chosen by integer products rather than branches, so that a loop of
    these vectorises; a cell with no triangle to draw gets ``J_HI`` -1."""
    area1, area2 = cell_areas(xa, ya, xb, yb, xc, yc, xd, yd)
    area2 *= np.int64(use2)
    i_lo, i_hi, j_lo, j_hi = pixel_bounds(min(xa, xb), min(ya, yb), xc, yc, xd, yd, size_x, size_y)
    i_lo2, i_hi2, j_lo2, j_hi2 = pixel_bounds(max(xa, xb), max(ya, yb), xc, yc, xd, yd, size_x, size_y)
    i_lo = min(i_lo, i_lo2)
    i_hi = max(i_hi, i_hi2)
    j_lo = min(j_lo, j_lo2)
    j_hi = max(j_hi, j_hi2)
    f0, f1, f2, p, p_dx, p_dy = _depth_plane(xa, ya, da, xc, yc, dc, xb, yb, db, slope_factor, constant, i_lo,
                                             j_lo)
    f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy = edge_steps(xa, ya, xc, yc, xb, yb)
    g0, g1, g2, q, q_dx, q_dy = _depth_plane(xa, ya, da, xb, yb, db, xd, yd, dd, slope_factor, constant, i_lo,
                                             j_lo)
    g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy = edge_steps(xa, ya, xb, yb, xd, yd)
    one = np.int64(area1 < 0) * np.int64(use1)  # triangle 1 is drawn (usable, it faces the light)
    two = np.int64(area2 < 0)
    # an undrawn triangle covers nothing: edge functions -1, steps 0 (its depths unread)
    ints[I_LO * CHUNK + c] = i_lo
    ints[I_HI * CHUNK + c] = i_hi
    ints[J_LO * CHUNK + c] = j_lo
    ints[J_HI * CHUNK + c] = (j_hi + 1) * (one | two) - 1
    store_edges(ints, c, one, F0, F0_DX, F0_DY, f0, f1, f2, f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy)
    store_edges(ints, c, two, G0, G0_DX, G0_DY, g0, g1, g2, g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy)
    floats[P * CHUNK + c] = p
    floats[P_DX * CHUNK + c] = np.float32(p_dx)
    floats[P_DY * CHUNK + c] = p_dy
    floats[Q * CHUNK + c] = q
    floats[Q_DX * CHUNK + c] = np.float32(q_dx)
    floats[Q_DY * CHUNK + c] = q_dy


@vector_kernel
def _grid_setup(screen, depth, first, n, cols, shift, size_x, size_y, slope_factor, constant, ints, floats):
    """:func:`_store_depth_setup` for the ``n`` (<= CHUNK) cells of a grid mesh's row from vertex
    ``first`` (cell c's corners ``first + c``, the next, and the two below them, ``cols``
    vertices on), on a band ``shift`` fixed-point rows down the map whose size is ``size_x`` x
    ``size_y``. Without a branch, over views from the row's start, so that LLVM computes four
    cells an instruction or more."""
    top = screen[first:first + n + 1].reshape(-1)
    bottom = screen[first + cols:first + cols + n + 1].reshape(-1)
    top_depth = depth[first:first + n + 1]
    bottom_depth = depth[first + cols:first + cols + n + 1]
    for c in range(n):
        # the cell's triangles (a, e, b) and (a, d, e), as next_cell names their corners a, b, c, d
        _store_depth_setup(top[2 * c], top[2 * c + 1] - shift, top_depth[c], bottom[2 * c + 2],
                           bottom[2 * c + 3] - shift, bottom_depth[c + 1], top[2 * c + 2], top[2 * c + 3] - shift,
                           top_depth[c + 1], bottom[2 * c], bottom[2 * c + 1] - shift, bottom_depth[c], True, True,
                           size_x, size_y, slope_factor, constant, ints, floats, c)


@vector_kernel
def _cells_setup(n, size_x, size_y, slope_factor, constant, ints, floats):
    """:func:`_store_depth_setup` for the ``n`` cells of a batch whose corners' texel positions
    (from the band's first row) and depths are in its fields already (``XA`` ... ``YD``,
    ``DA`` ... ``DD``, ``USE``: 1 if triangle 1 is usable, + 2 if triangle 2 is: any mesh's
    cells, gathered by the band's walk over a chunk): a
    loop over contiguous fields, which vectorises as :func:`_grid_setup`'s does."""
    for c in range(n):
        # the depths are float32 (held in float64 fields, exactly): the setup subtracts them in float32
        _store_depth_setup(ints[XA * CHUNK + c], ints[YA * CHUNK + c], np.float32(floats[DA * CHUNK + c]),
                           ints[XB * CHUNK + c], ints[YB * CHUNK + c], np.float32(floats[DB * CHUNK + c]),
                           ints[XC * CHUNK + c], ints[YC * CHUNK + c], np.float32(floats[DC * CHUNK + c]),
                           ints[XD * CHUNK + c], ints[YD * CHUNK + c], np.float32(floats[DD * CHUNK + c]),
                           (ints[USE * CHUNK + c] & 1) != 0, (ints[USE * CHUNK + c] & 2) != 0, size_x, size_y,
                           slope_factor, constant, ints, floats, c)


@inline_kernel
def _draw_cell(ints, floats, c, narrow, band):
    """Cell c of a batch (:func:`_store_depth_setup`) into ``band`` (:func:`_depth_rows`)."""
    j_lo = ints[J_LO * CHUNK + c]
    j_hi = ints[J_HI * CHUNK + c]
    if j_hi < j_lo:
        return
    _depth_rows(ints[I_LO * CHUNK + c], ints[I_HI * CHUNK + c], j_lo, j_hi, ints[F0 * CHUNK + c], ints[F1 * CHUNK + c],
                ints[F2 * CHUNK + c], ints[F0_DX * CHUNK + c], ints[F1_DX * CHUNK + c], ints[F2_DX * CHUNK + c],
                ints[F0_DY * CHUNK + c], ints[F1_DY * CHUNK + c], ints[F2_DY * CHUNK + c], ints[G0 * CHUNK + c],
                ints[G1 * CHUNK + c], ints[G2 * CHUNK + c], ints[G0_DX * CHUNK + c], ints[G1_DX * CHUNK + c],
                ints[G2_DX * CHUNK + c], ints[G0_DY * CHUNK + c], ints[G1_DY * CHUNK + c], ints[G2_DY * CHUNK + c],
                floats[P * CHUNK + c], np.float32(floats[P_DX * CHUNK + c]), floats[P_DY * CHUNK + c],
                floats[Q * CHUNK + c], np.float32(floats[Q_DX * CHUNK + c]), floats[Q_DY * CHUNK + c], narrow,
                band)


@uncounted_kernel
def _chunk_cells(k, grid_rows, grid_cols, triangles, t, t_end, screen, depth, usable, inside, shift, slope_factor,
                 constant, narrow, ints, floats, band):
    """Chunk k, its triangles ``t`` to ``t_end - 1``, into ``band``, in batches of cells set up
    at once before their texels are drawn (:func:`_depth_rows`); with ``inside`` every vertex is
    usable, else the walk reads their ``usable`` flags (a grid mesh's chunk then passes
    ``grid_cols`` 0). A grid
    mesh's (``grid_cols`` > 0: ``grid_rows`` x ``grid_cols`` vertices, the chunk's cells CHUNK
    x CHUNK from its corner, as :func:`relief.systems.generation.mesh.build_mesh` lists them) a
    row of cells at a time, straight from the vertices (:func:`_grid_setup`), rows of cells
    whose corners all lie above or below the band's rows skipped; any other chunk's (a frame
    mesh's node) as the walk over its triangles gathers up to CHUNK cells that reach the band
    and face the light (:func:`_cells_setup`). The same map as cell by cell (tests).

    Cell by cell, the setup (two depth planes, six edge functions, the box; branches on which
    triangles face the light) was about 45 % of the pass, the texels 30 %. Set up four cells
    an instruction: the pass 0.66-0.76x on topdown-300 with a moving light (0.65x on one
    thread; one process, every frame drawn by both, alternating; the same map), the row skip
    0.95x of that; a 2049² map's frame mesh, gathered, 0.70x, a point light's map (the default
    scene, chunks cut by its frustum) 0.89x. A kernel of its own rather than inlined into the
    band's: the same speed, 1-2 s less of cold compile; with the cell-by-cell fill gone from the
    band, the pass compiles in 7.2-7.4 s (4.1-4.3 s cell by cell, the same host)."""
    size_y, size_x = band.shape
    row_lo = shift + HALF_PIXEL  # centre of the band's first row
    row_hi = shift + np.int64(size_y) * SUBPIXEL - HALF_PIXEL  # and of its last
    grid = grid_cols > 0
    r_lo, r_hi, c_lo, n_c = grid_chunk(k, grid_rows, grid_cols) if grid else (0, 0, 0, 0)
    r = r_lo
    y_lo, y_hi = row_span(screen, r_lo * grid_cols + c_lo, n_c) if grid else (np.int64(0), np.int64(0))
    while (r < r_hi) if grid else (t < t_end):
        m = 0
        if grid:
            below_lo, below_hi = row_span(screen, (r + 1) * grid_cols + c_lo, n_c)
            if max(y_hi, below_hi) >= row_lo and min(y_lo, below_lo) <= row_hi:  # the row of cells reaches the band
                _grid_setup(screen, depth, r * grid_cols + c_lo, n_c, grid_cols, shift, size_x, size_y, slope_factor,
                            constant, ints, floats)
                m = n_c
            y_lo = below_lo
            y_hi = below_hi
            r += 1
        else:
            while t < t_end and m < CHUNK:
                a, b, c, d, pair, ya, yb, yc, yd, t = next_cell(triangles, screen, t, t_end)
                if max(max(ya, yb), max(yc, yd)) < row_lo or min(min(ya, yb), min(yc, yd)) > row_hi:
                    continue  # misses this band
                au = np.uint64(a)  # unsigned indices: numba tests a signed one for being negative
                bu = np.uint64(b)
                cu = np.uint64(c)
                du = np.uint64(d)
                # A triangle with a vertex behind a point light cannot cast onto what the map covers.
                use1 = inside or (usable[au] and usable[bu] and usable[cu])
                use2 = pair and (inside or (usable[au] and usable[du] and usable[bu]))
                xa = screen[au, 0]
                xb = screen[bu, 0]
                xc = screen[cu, 0]
                xd = screen[du, 0]
                # cell_areas' two areas, each only where its triangle is usable: with both always
                # computed (the helper) a frame mesh's pass ran 1.03-1.045x (three runs)
                if (not (use1 and (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa) < 0)
                        and not (use2 and (xd - xa) * (yb - ya) - (yd - ya) * (xb - xa) < 0)):
                    continue  # neither triangle is drawn: unusable, or turned away from the light
                mu = np.uint64(m)
                ints[XA * CHUNK + mu] = xa
                ints[YA * CHUNK + mu] = ya - shift
                ints[XB * CHUNK + mu] = xb
                ints[YB * CHUNK + mu] = yb - shift
                ints[XC * CHUNK + mu] = xc
                ints[YC * CHUNK + mu] = yc - shift
                ints[XD * CHUNK + mu] = xd
                ints[YD * CHUNK + mu] = yd - shift
                ints[USE * CHUNK + mu] = np.int64(use1) + 2 * np.int64(use2)
                floats[DA * CHUNK + mu] = depth[au]
                floats[DB * CHUNK + mu] = depth[bu]
                floats[DC * CHUNK + mu] = depth[cu]
                floats[DD * CHUNK + mu] = depth[du]
                m += 1
            _cells_setup(m, size_x, size_y, slope_factor, constant, ints, floats)
        for c in range(m):
            _draw_cell(ints, floats, c, narrow, band)


@uncounted_kernel
def _shadow_band(p, triangles, chunk_start, chunk_end, chunk_rows, bounds, screen, depth, usable, slope_factor,
                 constant, narrow, row_texels, target, grid, ints, floats):
    """Band ``p`` of :func:`shadow_raster_kernel`, a serial kernel of its own (the house pattern,
    :data:`relief.engine.jit.uncounted_kernel`): the two compile from an empty cache in 5.3 s,
    against 10.9 s for the band inside the parallel loop (medians of 3); the pass as fast
    (1.006x, one process, alternating)."""
    lo = bounds[p]
    hi = bounds[p + 1]
    if lo >= hi:
        return
    clear_rows(target, lo, hi, row_texels)
    band = target[lo:hi]
    shift = np.int64(lo) * SUBPIXEL
    row_lo = np.int64(lo) * SUBPIXEL + HALF_PIXEL  # centre of the band's first row
    row_hi = np.int64(hi) * SUBPIXEL - HALF_PIXEL  # and of its last
    for k in range(chunk_start.shape[0]):
        if chunk_rows[k, 1] < row_lo or chunk_rows[k, 0] > row_hi:
            continue
        # every vertex usable (none of their flags to read) where the chunk lies inside the light's view
        inside = chunk_rows[k, 2] == 1
        _chunk_cells(k, grid[0] if inside else 0, grid[1] if inside else 0, triangles, chunk_start[k], chunk_end[k],
                     screen, depth, usable, inside, shift, slope_factor, constant, narrow, ints[p], floats[p], band)


@parallel_kernel
def shadow_raster_kernel(triangles, chunk_start, chunk_end, chunk_rows, bounds, screen, depth, usable,
                         slope_factor, constant, narrow, row_texels, target, claims, team, grid, ints, floats):
    """Draw every triangle's biased light-space depth into ``target`` ((S, S) float32, cleared
    here to +inf).

    The map is split into bands of rows (:func:`relief.engine.jit.bands`, dealt to the threads): band p is rows ``bounds[p]`` to
    ``bounds[p + 1] - 1`` (split by :func:`~relief.systems.raster.primitives.band_split_kernel`, so that the
    bands' work is about equal). Each thread counts the texels the last pass covered in each of
    its rows (``row_texels``, for the next split), clears its band and draws every triangle that
    reaches it, clipped to it, skipping whole chunks whose ``chunk_rows`` miss it. Threads never
    write the same texel, and there is no per-thread copy of the map to clear and merge.
    ``chunk_rows`` (K, 3) is :func:`~relief.systems.raster.primitives.chunk_rows_kernel`'s, its third column
    1 where the chunk's box lies inside the light's frustum: every vertex of it is usable, and
    the pass reads none of their flags (0.952-0.982x, one process, alternating, a moving light).
    ``narrow`` (True but in tests) draws cells at most four texels wide four texels a row
    (:func:`_depth_rows`): the same map. The chunks are drawn in batches of cells set up at once
    (:func:`_chunk_cells`), a grid mesh's inside the light's view a row of cells at a time
    (``grid`` (2,) int64, its vertex rows and columns,
    :func:`relief.systems.generation.mesh.grid_shape`; 0s for a frame mesh), in the band's
    rows of ``ints`` ((P, INT_FIELDS CHUNK) int64) and ``floats`` ((P, FLOAT_FIELDS CHUNK)
    float64). ``claims`` ((CLAIMS_HEAD + P,) int64,
    :func:`relief.engine.jit.reset_claims`) and ``team`` (:func:`relief.engine.jit.begin_share`)
    deal the bands to the threads, as the main pass's (:func:`_shadow_share`).
    """
    old = chunk_size(1)  # shares go to whichever thread is free
    for _ in prange(claims[1]):
        _shadow_share(triangles, chunk_start, chunk_end, chunk_rows, bounds, screen, depth, usable, slope_factor,
                      constant, narrow, row_texels, target, claims, team, grid, ints, floats)
    chunk_size(old)


@uncounted_kernel
def _shadow_share(triangles, chunk_start, chunk_end, chunk_rows, bounds, screen, depth, usable, slope_factor,
                  constant, narrow, row_texels, target, claims, team, grid, ints, floats):
    """One thread's share of :func:`shadow_raster_kernel`: the bands it is first to claim
    (:func:`~relief.engine.jit.try_band`), each drawn whole (:func:`_shadow_band`), then its CPU
    lent to a thread that has lost its own until every thread is done
    (:func:`~relief.engine.jit.end_share`)."""
    n_bands = bounds.shape[0] - 1
    me = begin_share(team)
    slot = claim_slot(claims)
    for j in range(n_bands):
        p = try_band(claims, slot, n_bands, j)
        if p >= 0:
            _shadow_band(p, triangles, chunk_start, chunk_end, chunk_rows, bounds, screen, depth, usable,
                         slope_factor, constant, narrow, row_texels, target, grid, ints, floats)
    end_share(team, me, claims[1])


@parallel_kernel
def tile_kernel(depth, tiles):
    """Copy the map ``depth`` (S, S) float32 into ``tiles`` (:func:`~relief.systems.raster.primitives.tiles_shape`),
    texel (y, x) to :func:`~relief.systems.raster.primitives.tile_address` — a row of tiles a
    row, each tile's texels side by side — the texels past the map's edge +inf (lit, as points
    outside the map are). The main pass reads the map so:
    neighbouring pixels read texels a few apart in both directions, and along a row of the
    screen that is rows of the map apart for most lights, a cache line each in the plain layout.
    """
    size = depth.shape[0]
    n = tiles.shape[0]
    old = chunk_size(row_chunk(n))  # rows of tiles go to whichever thread is free
    for ty in prange(n):
        for tx in range(n):  # tile by tile: its row of the array is written in order
            for j in range(ty * TILE, (ty + 1) * TILE):
                for i in range(tx * TILE, (tx + 1) * TILE):
                    row, column = tile_address(j, i)
                    tiles[row, column] = depth[j, i] if j < size and i < size else np.float32(np.inf)
    chunk_size(old)


@parallel_kernel
def _pad_kernel(depth, radius, padded):
    size = depth.shape[0]
    old = chunk_size(row_chunk(size))  # rows go to whichever thread is free
    for j in prange(size):
        for i in range(size):
            padded[j + radius, i + radius] = depth[j, i]
    chunk_size(old)


@parallel_kernel
def _rows_kernel(padded, radius, rows_min, rows_max):
    n, size = rows_min.shape
    old = chunk_size(row_chunk(n))  # rows go to whichever thread is free
    for j in prange(n):
        for i in range(size):
            lo = padded[j, i]
            hi = lo
            for k in range(1, 2 * radius + 1):
                v = padded[j, i + k]
                lo = v if v < lo else lo
                hi = v if v > hi else hi
            rows_min[j, i] = lo
            rows_max[j, i] = hi
    chunk_size(old)


@parallel_kernel
def _cols_kernel(rows_min, rows_max, radius, block):
    size = block.shape[0]
    old = chunk_size(row_chunk(size))  # rows go to whichever thread is free
    for j in prange(size):
        for i in range(size):
            lo = rows_min[j, i]
            hi = rows_max[j, i]
            for k in range(1, 2 * radius + 1):
                a = rows_min[j + k, i]
                b = rows_max[j + k, i]
                lo = a if a < lo else lo
                hi = b if b > hi else hi
            block[j, i, 0] = lo
            block[j, i, 1] = hi
    chunk_size(old)


class BlockMinMax:
    """Min and max of a shadow map over the (2r + 1)² block around each texel, texels outside
    the map counting as +inf (lit): a separable pass over a copy padded with +inf, so the inner
    loops have no bounds checks. Buffers are allocated once per map size and radius."""

    def __init__(self, size: int, radius: int) -> None:
        self.size = size
        self.radius = radius
        n = size + 2 * radius
        self.padded = np.full((n, n), np.inf, np.float32)
        self.rows_min = np.empty((n, size), np.float32)
        self.rows_max = np.empty((n, size), np.float32)

    def __call__(self, depth: np.ndarray, block: np.ndarray) -> None:
        _pad_kernel(depth, self.radius, self.padded)
        _rows_kernel(self.padded, self.radius, self.rows_min, self.rows_max)
        _cols_kernel(self.rows_min, self.rows_max, self.radius, block)


# Margins of :func:`light_classes_kernel`, far beyond the main pass's rounding: a pixel's
# interpolated texel position is within about 1e-3 texel of the exact one on a 1024² map, its
# depth within about 1e-6 (a weighted mean of the corners' depths in [0, 1], relative errors of
# a few float32 roundings).
CLASS_TEXEL_MARGIN = 1.0 / 16.0
CLASS_DEPTH_MARGIN = 1e-5
MIN_CLASS_AREA = 1e-6  # texels²: a triangle seen edge-on from the light is left to its pixels


@parallel_kernel
def light_classes_kernel(triangles, chunk_start, chunk_end, first, last, light_tex, depth, radius, classes):
    """Each triangle's lit fraction where every pixel of it gets the same one from the main
    pass's test (:func:`relief.systems.raster.kernels.shadow_factor`): ``classes[t]`` 1 where
    every tap of every pixel passes, 0 where every one fails, -1 (its pixels test one by one)
    otherwise; for the triangles of chunks ``first`` to ``last - 1`` (chunk k's are
    ``chunk_start[k]`` to ``chunk_end[k] - 1``). For a directional light's map (W = 1):
    ``light_tex`` (N, 4) the vertices' texel positions and depths, ``depth`` (S, S) the biased
    map, ``radius`` the PCF radius.

    Exact, not a guess. A pixel reads the (2r + 1)² texels around the texel its point falls in,
    so texel T is read by the points of the triangle in the square of side 2r + 1 centred on T
    (:func:`_light_class`): every T nearer the light than none of those points' depths (all
    lit), or every T inside the map and nearer than all of them (all hidden). Margins cover the
    main pass's rounding."""
    old = chunk_size(1)  # pieces go to whichever thread is free
    size = depth.shape[0]
    for n in prange(last - first):
        k = first + n
        for t in range(chunk_start[k], chunk_end[k]):
            classes[t] = _light_class(triangles, light_tex, depth, size, radius, t)
    chunk_size(old)


@inline_kernel
def _corner(light_tex, i):
    """Vertex i's texel position (u, v) and depth on a directional light's map, in float64."""
    iu = np.uint64(i)
    return np.float64(light_tex[iu, 0]), np.float64(light_tex[iu, 1]), np.float64(light_tex[iu, 2])


@inline_kernel
def _light_class(triangles, light_tex, depth, size, radius, t):
    """:func:`light_classes_kernel` for triangle ``t``: 1, 0 or -1. The depths of its points in
    a texel's square are bounded by its depth plane's value at the square's centre, give or
    take the plane's slope over the square, and by its corners' depths. (The exact extremes
    over the square's intersection with the triangle classed 2% more of topdown-300's
    triangles, for twice the time.)"""
    tu = np.uint64(t)
    u0, v0, d0 = _corner(light_tex, triangles[tu, 0])
    u1, v1, d1 = _corner(light_tex, triangles[tu, 1])
    u2, v2, d2 = _corner(light_tex, triangles[tu, 2])
    mixed = np.float32(-1.0)
    area = (u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0)
    if not (abs(area) >= MIN_CLASS_AREA):  # also NaN
        return mixed
    ddu = ((d1 - d0) * (v2 - v0) - (d2 - d0) * (v1 - v0)) / area
    ddv = ((d2 - d0) * (u1 - u0) - (d1 - d0) * (u2 - u0)) / area
    m = CLASS_TEXEL_MARGIN
    half = radius + 0.5 + m  # a point reading texel T lies within this of T's centre, both ways
    reach = (abs(ddu) + abs(ddv)) * half
    d_lo = min(d0, min(d1, d2)) - CLASS_DEPTH_MARGIN
    d_hi = max(d0, max(d1, d2)) + CLASS_DEPTH_MARGIN
    x_lo = np.int64(np.floor(min(u0, min(u1, u2)) - m)) - radius
    x_hi = np.int64(np.floor(max(u0, max(u1, u2)) + m)) + radius
    y_lo = np.int64(np.floor(min(v0, min(v1, v2)) - m)) - radius
    y_hi = np.int64(np.floor(max(v0, max(v1, v2)) + m)) + radius
    # The edge functions, >= 0 inside (e0 opposite vertex 0), and how far each can rise over
    # the square: a texel whose square lies wholly outside an edge is read by no pixel.
    s = 1.0 if area > 0.0 else -1.0
    a0, b0 = s * (v1 - v2), s * (u2 - u1)  # e0 = a0 (u - u1) + b0 (v - v1)
    a1, b1 = s * (v2 - v0), s * (u0 - u2)  # e1 = a1 (u - u2) + b1 (v - v2)
    a2, b2 = s * (v0 - v1), s * (u1 - u0)  # e2 = a2 (u - u0) + b2 (v - v0)
    r0 = half * (abs(a0) + abs(b0))
    r1 = half * (abs(a1) + abs(b1))
    r2 = half * (abs(a2) + abs(b2))
    # texels outside the map count as lit: they cannot spoil "all lit", and forbid "all hidden"
    lit = True
    hidden = x_lo >= 0 and y_lo >= 0 and x_hi < size and y_hi < size
    for y in range(max(y_lo, 0), min(y_hi, size - 1) + 1):
        cv = y + 0.5
        for x in range(max(x_lo, 0), min(x_hi, size - 1) + 1):
            cu = x + 0.5
            if (a0 * (cu - u1) + b0 * (cv - v1) + r0 < 0.0 or a1 * (cu - u2) + b1 * (cv - v2) + r1 < 0.0
                    or a2 * (cu - u0) + b2 * (cv - v0) + r2 < 0.0):
                continue
            texel = np.float64(depth[np.uint64(y), np.uint64(x)])
            centre = d0 + ddu * (cu - u0) + ddv * (cv - v0)
            if min(centre + reach, d_hi) > texel:
                lit = False
            if max(centre - reach, d_lo) <= texel:
                hidden = False
            if not (lit or hidden):
                return mixed
    if lit:
        return np.float32(1.0)
    if hidden:
        return np.float32(0.0)
    return mixed
