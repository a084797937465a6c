"""The rasterizer's numba kernels: vertex stage, chunk culling, banding, triangle fill.

Coordinate spaces, in pipeline order (names as in tinyrenderer):

``world_pos`` --(clip_from_world)--> ``clip`` (x, y, z, w) --(/w)--> ``ndc`` in [-1, 1]
--(viewport)--> ``screen``: pixels, x to the right, y *down* (row 0 at the top), held in
fixed point with ``SUBPIXEL_BITS`` fractional bits so edge functions are exact integers.

Fill rule: a pixel is covered when its centre is strictly inside the triangle, or exactly on a
top or left edge (Direct3D's rule). Edges shared by two triangles are therefore drawn exactly
once: no cracks, no double-drawn pixels.

Depth is the view-space distance ``w``, reconstructed per pixel from the screen-linear
``1/w``; attributes are interpolated perspective-correctly (``attr/w`` is screen-linear).
The depth buffer is cleared to +inf and a fragment wins with a strictly smaller depth.

With shadows, each pixel also interpolates its position in the light's clip space, looks it up
in the shadow map (with percentage-closer filtering over a (2r+1)² block of texels) and blends
between the interpolated lit and ambient-only colours by the lit fraction. The light position
is carried in homogeneous shadow-map texel coordinates (U, V, D, W), so a directional light
(W = 1) needs no division per pixel. A chunk or a triangle known to be lit or hidden throughout
(the heightfield's chunk summary, a still light's triangle classes) skips the test: its pixels
take that fraction, which is what each would have found.

Threads never share a pixel: each draws one band of rows of the target (bands split so that
their work is about equal), every triangle that reaches its band clipped to it.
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
    kernel,
    num_threads,
    parallel_kernel,
    reset_claims,
    try_band,
    uncounted_kernel,
    vector_kernel,
)
from relief.engine.threads import run_on_threads
from relief.systems.generation.mesh import CHUNK

from .primitives import (
    GUARD,
    HALF_PIXEL,
    SUBPIXEL,
    TILE,
    box_distance,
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

OUT_LEFT = 1
OUT_RIGHT = 2
OUT_BOTTOM = 4
OUT_TOP = 8
OUT_NEAR = 16
OUT_FAR = 32
OUT_GUARD = 64
OUT_FRUSTUM = OUT_LEFT | OUT_RIGHT | OUT_BOTTOM | OUT_TOP | OUT_NEAR | OUT_FAR
NEEDS_CLIP = OUT_NEAR | OUT_GUARD

# The main pass asks for the shadow-map texels of the cell this many cells ahead in its chunk
# (_prefetch_cell), so that they are in the cache when that cell's pixels test them.
PREFETCH_CELLS = 12
MAX_POLY = 16  # a triangle clipped by 5 planes has at most 8 vertices

# Per-vertex varyings, premultiplied by 1/w so that they interpolate linearly on screen.
V_LIT = 0  # lit colour (r, g, b)
V_AMB = 3  # ambient-only colour (r, g, b), for pixels the shadow map hides
V_LIGHT = 6  # homogeneous position on the shadow map: texel U, V, depth D, and W
N_VARY = 10
N_CLIP = 4 + N_VARY  # a clipped polygon's vertex: clip x, y, z, w, then the raw varyings



@parallel_kernel
def vertex_kernel(ranges, world_pos, clip_from_world, width, height, clip, screen, inv_w, outcode):
    """Transform the vertices in ``ranges`` to clip space, classify them, project the ones that
    need no clipping.

    Parameters
    ----------
    ranges : (M, 2) int64, vertex ranges [start, end) (``Mesh.work_spans``)
    world_pos : (N, 3) float32
    clip_from_world : (4, 4) float64
    width, height : int, target size in pixels
    clip : (N, 4) float32, out
    screen : (N, 2) int64, out: fixed-point pixel coordinates (valid where no NEEDS_CLIP bit)
    inv_w : (N,) float32, out: 1 / w_clip (valid where no NEEDS_CLIP bit)
    outcode : (N,) uint8, out: OUT_* bits
    """
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        _vertex_span(ranges[s, 0], ranges[s, 1], world_pos, clip_from_world, width, height, clip, screen, inv_w,
                     outcode)
    chunk_size(old)


@vector_kernel
def _vertex_span(start, end, world_pos, clip_from_world, width, height, clip, screen, inv_w, outcode):
    """Vertices ``start`` to ``end - 1`` of :func:`vertex_kernel`, a kernel of its own, over
    views from the span's start, without a branch, so that the loop vectorises
    (:data:`relief.engine.jit.vector_kernel`): vertex_kernel 0.86-0.93x on topdown-300 (one
    process, alternating). A vertex that needs clipping gets 0s. The 2-D arrays are read and
    written flat, and the screen position is zeroed by a product rather than a choice (numba
    lowers ``sx if keep else 0`` to control flow), or the loop stays scalar: the vertex system
    0.759x (topdown-300, one process, alternating, the same outputs)."""
    pos = world_pos[start:end].reshape(-1)
    out_clip = clip[start:end].reshape(-1)
    out_screen = screen[start:end].reshape(-1)
    out_inv_w = inv_w[start:end]
    out_code = outcode[start:end]
    for k in range(out_inv_w.shape[0]):
        cx, cy, cz, cw = transform_point(clip_from_world, pos, k)
        out_clip[4 * k] = cx
        out_clip[4 * k + 1] = cy
        out_clip[4 * k + 2] = cz
        out_clip[4 * k + 3] = cw
        g = GUARD * cw
        code = ((cx < -cw) * OUT_LEFT | (cx > cw) * OUT_RIGHT | (cy < -cw) * OUT_BOTTOM | (cy > cw) * OUT_TOP
                | ((cz < -cw) | (not (cw > 0.0))) * OUT_NEAR | (cz > cw) * OUT_FAR
                | (not ((abs(cx) <= g) & (abs(cy) <= g))) * OUT_GUARD)
        out_code[k] = code
        keep = (code & NEEDS_CLIP) == 0
        iw = 1.0 / cw
        sx, sy = viewport(cx, cy, iw, width, height)
        kept = np.int64(keep)  # 0 or 1
        out_screen[2 * k] = sx * kept
        out_screen[2 * k + 1] = sy * kept
        out_inv_w[k] = iw if keep else 0.0


@kernel
def cull_chunks_kernel(chunk_min, chunk_max, chunk_start, chunk_end, planes, visible, cum):
    """Keep the chunks whose bounding box is not wholly outside a frustum plane.

    Writes the visible chunk ids to ``visible`` and the running triangle count to ``cum``
    (``cum[k]`` triangles come before visible chunk ``k``); returns how many are visible.
    """
    n = 0
    cum[0] = 0
    for k in range(chunk_min.shape[0]):
        inside = True
        for p in range(planes.shape[0]):
            a = planes[p, 0]
            b = planes[p, 1]
            c = planes[p, 2]
            # The box corner furthest along the plane normal.
            px = chunk_max[k, 0] if a >= 0.0 else chunk_min[k, 0]
            py = chunk_max[k, 1] if b >= 0.0 else chunk_min[k, 1]
            pz = chunk_max[k, 2] if c >= 0.0 else chunk_min[k, 2]
            if a * px + b * py + c * pz + planes[p, 3] < 0.0:
                inside = False
                break
        if inside:
            visible[n] = k
            cum[n + 1] = cum[n] + (chunk_end[k] - chunk_start[k])
            n += 1
    return n


NEAR_BUCKETS = 1024  # distance classes of near_first_kernel's order


@kernel
def near_first_kernel(chunk_min, chunk_max, chunk_start, chunk_end, eye, visible, n_visible, dist, bucket, ids,
                      counts, cum):
    """Reorder the first ``n_visible`` chunk ids of ``visible`` nearest first, by the distance
    from ``eye`` to each chunk's box in NEAR_BUCKETS classes up to the farthest (within a class
    in the order they came, so the order is the same on every run), and rewrite ``cum`` to
    match (:func:`cull_chunks_kernel`).

    Drawn nearest first, a pixel's nearest surface comes early and the fragments behind it fail
    the depth test before they are shaded and shadowed. A counting sort: no library sort to
    compile on a first launch (numba's took 2 s). Scratch: ``dist`` (K,) float32, ``bucket`` and
    ``ids`` (K,) int32, ``counts`` (NEAR_BUCKETS + 1,) int64.
    """
    far = np.float32(0.0)
    for n in range(n_visible):
        k = visible[n]
        dist[n] = box_distance(eye, chunk_min[k, 0], chunk_max[k, 0], chunk_min[k, 1], chunk_max[k, 1],
                               chunk_min[k, 2], chunk_max[k, 2])
        far = max(far, dist[n])
    scale = np.float32(NEAR_BUCKETS) / far if far > np.float32(0.0) else np.float32(0.0)
    for b in range(NEAR_BUCKETS + 1):
        counts[b] = 0
    for n in range(n_visible):
        bucket[n] = np.int32(min(dist[n] * scale, np.float32(NEAR_BUCKETS - 1)))
        counts[bucket[n] + 1] += 1
    for b in range(NEAR_BUCKETS):
        counts[b + 1] += counts[b]  # where each class starts
    for n in range(n_visible):
        ids[counts[bucket[n]]] = visible[n]
        counts[bucket[n]] += 1
    for n in range(n_visible):
        k = ids[n]
        visible[n] = k
        cum[n + 1] = cum[n] + (chunk_end[k] - chunk_start[k])


@parallel_kernel
def varyings_kernel(ranges, inv_w, lit, ambient, light_tex, use_colors, use_shadows, vary):
    """Premultiply the varyings of each vertex in ``ranges`` by its 1/w. A vertex that needs
    clipping has 1/w 0 from the vertex stage and gets 0s, which the fill never reads (the
    clipper interpolates the raw values)."""
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        _varyings_span(ranges[s, 0], ranges[s, 1], inv_w, lit, ambient, light_tex, use_colors, use_shadows, vary)
    chunk_size(old)


@vector_kernel
def _varyings_span(start, end, inv_w, lit, ambient, light_tex, use_colors, use_shadows, vary):
    """Vertices ``start`` to ``end - 1`` of :func:`varyings_kernel`, a kernel of its own, over
    flattened views from the span's start (:data:`relief.engine.jit.vector_kernel`)."""
    w = inv_w[start:end]
    out = vary[start:end].reshape(-1)
    col = lit[start:end].reshape(-1)
    dark = ambient[start:end].reshape(-1)
    tex = light_tex[start:end].reshape(-1)
    for k in range(w.shape[0]):
        iw = w[k]
        o = N_VARY * k
        if use_colors:
            out[o + V_LIT] = col[3 * k] * iw
            out[o + V_LIT + 1] = col[3 * k + 1] * iw
            out[o + V_LIT + 2] = col[3 * k + 2] * iw
            if use_shadows:
                out[o + V_AMB] = dark[3 * k] * iw
                out[o + V_AMB + 1] = dark[3 * k + 1] * iw
                out[o + V_AMB + 2] = dark[3 * k + 2] * iw
        if use_shadows:
            out[o + V_LIGHT] = tex[4 * k] * iw
            out[o + V_LIGHT + 1] = tex[4 * k + 1] * iw
            out[o + V_LIGHT + 2] = tex[4 * k + 2] * iw
            out[o + V_LIGHT + 3] = tex[4 * k + 3] * iw


@inline_kernel
def _texel(tiles, y, x):
    """Texel (y, x) >= 0 of a shadow map held in tiles (:attr:`relief.systems.shadow.ShadowMap.tiles`,
    :func:`~.primitives.tile_address`)."""
    row, column = tile_address(y, x)
    return tiles[row, column]


@intrinsic
def _prefetch(typingctx, array, row, column):
    """Ask the CPU to bring element (row, column) of a 2-D C array into its caches (a hint:
    no load, no fault, whatever the indices)."""
    if not (isinstance(array, types.Array) and array.ndim == 2 and array.layout == "C"):
        return None

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        r, c = (context.cast(builder, a, t, types.intp) for a, t in zip(args[1:], signature.args[1:], strict=True))
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [r, c], wraparound=False)
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]),
                                            "llvm.prefetch.p0")
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return types.none(array, row, column), codegen


@inline_kernel
def _prefetch_cell(triangles, light_tex, tiles, t):
    """Ask for the tiles of a directional light's map under the first and second corners of
    triangle ``t`` (a grid cell's opposite corners: the cell's first and last rows of texels),
    whose pixels will read them soon (:func:`_prefetch`; nothing for a corner off the map's
    near sides or at a non-finite place)."""
    tu = np.uint64(t)
    for k in range(2):
        w = np.uint64(triangles[tu, k])
        u = light_tex[w, 0]
        v = light_tex[w, 1]
        if np.float32(0.0) <= u < np.float32(1 << 24) and np.float32(0.0) <= v < np.float32(1 << 24):
            row, column = tile_address(np.int64(v), np.int64(u))
            _prefetch(tiles, row, column)


@inline_kernel
def shadow_factor(u, v, d, tiles, block, radius):
    """Lit fraction of a point at shadow-map texel position (u, v) with light depth d: 1 lit,
    0 hidden.

    The shadow map holds biased depths in [0, 1]; texel (iu, iv) covers u in [iu, iu + 1).
    ``tiles`` holds it in square tiles (:attr:`relief.systems.shadow.ShadowMap.tiles`): texels
    near each other on the map, which a frame's neighbouring pixels read, share cache lines
    whichever way the light falls across the screen. Points outside the map are lit.
    ``radius`` r > 0 averages the test over (2r + 1)² texels (percentage-closer filtering);
    ``block[..., 0]`` and ``block[..., 1]`` hold the map's min and max over each such block,
    which settle the common cases (all lit, all hidden) in one lookup — exactly, since every tap
    then agrees.
    """
    size = block.shape[0] if radius > 0 else tiles.shape[0] * TILE  # tiles: (T, T TILE²)
    iu = np.int64(np.floor(u))
    iv = np.int64(np.floor(v))
    if radius == 0:
        # tiles past the map's edge hold +inf (lit), as points outside it are
        if iu < 0 or iv < 0 or iu >= size or iv >= size:
            return np.float32(1.0)
        return np.float32(1.0) if d <= _texel(tiles, iv, iu) else np.float32(0.0)
    lit = 0
    if iu - radius >= 0 and iv - radius >= 0 and iu + radius < size and iv + radius < size:
        if d <= block[iv, iu, 0]:
            return np.float32(1.0)
        if d > block[iv, iu, 1]:
            return np.float32(0.0)
        for y in range(iv - radius, iv + radius + 1):  # inside the map: no bounds checks, no branches
            for x in range(iu - radius, iu + radius + 1):
                lit += np.int64(d <= _texel(tiles, y, x))
    else:
        for y in range(iv - radius, iv + radius + 1):
            for x in range(iu - radius, iu + radius + 1):
                if x < 0 or y < 0 or x >= size or y >= size or d <= _texel(tiles, y, x):
                    lit += 1
    n = (2 * radius + 1) * (2 * radius + 1)
    return np.float32(lit) / np.float32(n)


@inline_kernel
def field_factor(u, v, cells, soft):
    """Lit fraction of a point at (u, v) on a heightfield shadow's grid (column, row).

    ``cells[r, c, 0]`` holds the sample's clearance below the light (world units, >= 0 lit),
    ``cells[r, c, 1]`` with ``soft`` the clearance below the top edge of the light's disk
    (channel 0 is then below its bottom edge), with hard edges which of its cell's triangles,
    as the mesh splits the cell, face the light: 1 for the upper (r, c)(r, c+1)(r+1, c+1), plus
    2 for the lower (r, c)(r+1, c)(r+1, c+1) (two channels, not four: a big map's field is read
    from memory every frame, and half the bytes cost half the time).
    The clearances, interpolated over the point's triangle, give 1 (lit) or 0 (hidden), or with
    ``soft`` the share of the disk above the horizon, as the clearance goes from the top edge's
    to the bottom's. Hard edges hide a point on a face turned away outright (the face shadows
    itself, as a ray caster sees it); soft edges leave that to the shading's N·L, whose vertex
    normals fade it smoothly — a hard cut there would draw the mesh's triangles as dark teeth
    along every shadow's edge.
    """
    rows = cells.shape[0]
    cols = cells.shape[1]
    c = min(max(np.int64(np.floor(u)), 0), cols - 2)
    r = min(max(np.int64(np.floor(v)), 0), rows - 2)
    fu = min(max(u - np.float32(c), np.float32(0.0)), np.float32(1.0))
    fv = min(max(v - np.float32(r), np.float32(0.0)), np.float32(1.0))
    # The two triangles in one formula, the middle corner and the facing bit picked without a
    # branch (which of them a pixel falls in is a coin toss: a branch on it mispredicted half
    # the time): above the diagonal (fu >= fv) the corners (r, c), (r, c+1), (r+1, c+1) with
    # weights 1 - fu, fu - fv, fv; below, (r, c), (r+1, c), (r+1, c+1) with 1 - fv, fv - fu, fu.
    upper = fu >= fv
    big = max(fu, fv)
    small = min(fu, fv)
    mr = r + np.int64(1 - upper)
    mc = c + np.int64(upper)
    if not soft and (np.int64(cells[r, c, 1]) & (2 - np.int64(upper))) == 0:
        return np.float32(0.0)
    w00 = np.float32(1.0) - big
    wm = big - small
    lo = w00 * cells[r, c, 0] + wm * cells[mr, mc, 0] + small * cells[r + 1, c + 1, 0]
    if lo >= np.float32(0.0):
        return np.float32(1.0)
    if not soft:
        return np.float32(0.0)
    hi = w00 * cells[r, c, 1] + wm * cells[mr, mc, 1] + small * cells[r + 1, c + 1, 1]
    if hi <= np.float32(0.0):
        return np.float32(0.0)
    return hi / (hi - lo)


@inline_kernel
def _fill_triangle(screen, inv_w, vary, a, b, c, t, tri_lit, tri_amb, flat, shadows, affine,
                   shadow_map, block, radius, field, soft, fixed, far, color, depth, deferred, clipped, tri_id, bary,
                   shade, row_lo, row_hi):
    """Fill triangle (a, b, c) — rows of ``screen`` (fixed point), ``inv_w`` and ``vary`` —
    into rows ``row_lo`` to ``row_hi - 1`` of color/depth. ``t`` indexes ``tri_lit``/``tri_amb``
    when ``flat``. With ``field`` the shadow test is a heightfield's (:func:`field_factor`);
    ``fixed`` >= 0 is every pixel's lit fraction, known for the whole chunk (no test), < 0 none.

    With ``deferred`` (per-pixel shading) no colour is written: the pixel's triangle ``t``, its
    perspective-correct barycentric weights of the triangle's first two vertices and its lit
    fraction go to ``tri_id`` (H, W) int32, ``bary`` (H, W, 2) float32 and ``shade`` (H, W) float32
    for the shading to resolve. A ``clipped`` piece of a triangle carries those weights in its
    lit-colour varyings (:func:`_clip_polygon`); a whole one has them from its corners' 1/w.

    Front faces have negative signed area here (counter-clockwise in OpenGL's y-up window
    coordinates); back faces and degenerate triangles are skipped.
    """
    # Unsigned indices: numba tests a signed index for being negative, at every load and store.
    a = np.uint64(a)
    b = np.uint64(b)
    c = np.uint64(c)
    x0 = screen[a, 0]
    y0 = screen[a, 1]
    x1 = screen[b, 0]
    y1 = screen[b, 1]
    x2 = screen[c, 0]
    y2 = screen[c, 1]
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    if area >= 0:
        return
    # Swap vertices b and c so the area is positive and every edge function is >= 0 inside.
    b, c = c, b
    x1, x2 = x2, x1
    y1, y2 = y2, y1
    area = -area
    height, width = depth.shape
    i_lo, i_hi, j_lo, j_hi = pixel_bounds(x0, y0, x1, y1, x2, y2, width, height)
    j_lo = max(j_lo, row_lo)
    j_hi = min(j_hi, row_hi - 1)
    if i_lo > i_hi or j_lo > j_hi:
        return
    bias0, bias1, bias2, e0_row, e1_row, e2_row = edge_setup(x0, y0, x1, y1, x2, y2, i_lo, j_lo)
    e0_dx, e1_dx, e2_dx, e0_dy, e1_dy, e2_dy = edge_steps(x0, y0, x1, y1, x2, y2)
    inv_area = np.float32(1.0) / np.float32(area)
    far32 = np.float32(far)
    iw0 = inv_w[a]
    iw1 = inv_w[b]
    iw2 = inv_w[c]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    rounding = np.float32(0.5)
    # The triangle's varyings in locals: loads from `vary` inside the pixel loop could not be
    # hoisted by the compiler (the loop stores to other float32 arrays).
    u0 = u1 = u2 = v0 = v1 = v2 = d0 = d1 = d2 = q0 = q1 = q2 = zero
    if shadows:
        u0, u1, u2 = vary[a, V_LIGHT], vary[b, V_LIGHT], vary[c, V_LIGHT]
        v0, v1, v2 = vary[a, V_LIGHT + 1], vary[b, V_LIGHT + 1], vary[c, V_LIGHT + 1]
        d0, d1, d2 = vary[a, V_LIGHT + 2], vary[b, V_LIGHT + 2], vary[c, V_LIGHT + 2]
        q0, q1, q2 = vary[a, V_LIGHT + 3], vary[b, V_LIGHT + 3], vary[c, V_LIGHT + 3]
    lr0 = lr1 = lr2 = lg0 = lg1 = lg2 = lb0 = lb1 = lb2 = zero
    ar0 = ar1 = ar2 = ag0 = ag1 = ag2 = ab0 = ab1 = ab2 = zero
    if flat:
        lr0, lg0, lb0 = tri_lit[np.uint64(t), 0], tri_lit[np.uint64(t), 1], tri_lit[np.uint64(t), 2]
        ar0, ag0, ab0 = tri_amb[np.uint64(t), 0], tri_amb[np.uint64(t), 1], tri_amb[np.uint64(t), 2]
    elif deferred and not clipped:
        # The weights of the triangle's vertices 0 and 1 (a, and c since the swap) as varyings.
        lr0 = iw0
        lg2 = iw2
    else:
        lr0, lr1, lr2 = vary[a, V_LIT], vary[b, V_LIT], vary[c, V_LIT]
        lg0, lg1, lg2 = vary[a, V_LIT + 1], vary[b, V_LIT + 1], vary[c, V_LIT + 1]
        lb0, lb1, lb2 = vary[a, V_LIT + 2], vary[b, V_LIT + 2], vary[c, V_LIT + 2]
        if shadows:
            ar0, ar1, ar2 = vary[a, V_AMB], vary[b, V_AMB], vary[c, V_AMB]
            ag0, ag1, ag2 = vary[a, V_AMB + 1], vary[b, V_AMB + 1], vary[c, V_AMB + 1]
            ab0, ab1, ab2 = vary[a, V_AMB + 2], vary[b, V_AMB + 2], vary[c, V_AMB + 2]
    for j in range(j_lo, j_hi + 1):
        jr = np.uint64(j)
        e0 = e0_row
        e1 = e1_row
        e2 = e2_row
        for i in range(i_lo, i_hi + 1):
            ir = np.uint64(i)
            if (e0 | e1 | e2) >= 0:
                w0 = np.float32(e0 - bias0) * inv_area
                w1 = np.float32(e1 - bias1) * inv_area
                w2 = np.float32(e2 - bias2) * inv_area
                iw = w0 * iw0 + w1 * iw1 + w2 * iw2
                z = one / iw
                if z < depth[jr, ir] and z <= far32:
                    depth[jr, ir] = z
                    lit = one
                    if shadows and fixed >= zero:
                        lit = fixed
                    elif shadows:
                        # Homogeneous texel position; with `affine` (directional light) W is 1.
                        q = z
                        if not affine:
                            q = z / ((w0 * q0 + w1 * q1 + w2 * q2) * z)
                        if field:
                            lit = field_factor((w0 * u0 + w1 * u1 + w2 * u2) * q, (w0 * v0 + w1 * v1 + w2 * v2) * q,
                                               block, soft)
                        else:
                            lit = shadow_factor((w0 * u0 + w1 * u1 + w2 * u2) * q, (w0 * v0 + w1 * v1 + w2 * v2) * q,
                                                (w0 * d0 + w1 * d1 + w2 * d2) * q, shadow_map, block, radius)
                    if deferred:
                        tri_id[jr, ir] = t
                        bary[jr, ir, 0] = (w0 * lr0 + w1 * lr1 + w2 * lr2) * z
                        bary[jr, ir, 1] = (w0 * lg0 + w1 * lg1 + w2 * lg2) * z
                        shade[jr, ir] = lit
                    else:
                        # Weights are >= 0 and colours lie in [0, 255], so interpolated colours do
                        # too: no clamp needed before rounding.
                        if flat:
                            r, g, bl = lr0, lg0, lb0
                            if lit < one:
                                r = ar0 + lit * (r - ar0)
                                g = ag0 + lit * (g - ag0)
                                bl = ab0 + lit * (bl - ab0)
                        elif lit == one:
                            r = (w0 * lr0 + w1 * lr1 + w2 * lr2) * z
                            g = (w0 * lg0 + w1 * lg1 + w2 * lg2) * z
                            bl = (w0 * lb0 + w1 * lb1 + w2 * lb2) * z
                        else:
                            r = (w0 * ar0 + w1 * ar1 + w2 * ar2) * z
                            g = (w0 * ag0 + w1 * ag1 + w2 * ag2) * z
                            bl = (w0 * ab0 + w1 * ab1 + w2 * ab2) * z
                            if lit > zero:
                                r += lit * ((w0 * lr0 + w1 * lr1 + w2 * lr2) * z - r)
                                g += lit * ((w0 * lg0 + w1 * lg1 + w2 * lg2) * z - g)
                                bl += lit * ((w0 * lb0 + w1 * lb1 + w2 * lb2) * z - bl)
                        color[jr, ir, 0] = np.uint8(r + rounding)
                        color[jr, ir, 1] = np.uint8(g + rounding)
                        color[jr, ir, 2] = np.uint8(bl + rounding)
            e0 += e0_dx
            e1 += e1_dx
            e2 += e2_dx
        e0_row += e0_dy
        e1_row += e1_dy
        e2_row += e2_dy


@inline_kernel
def _chosen_weights(f0, f1, f2, g0, g1, g2, fb0, fb1, fb2, gb0, gb1, gb2, inv1, inv2):
    """A pixel's coverage by a cell's two triangles (edge functions ``f*`` of triangle 1 as
    (a, c, b), ``g*`` of triangle 2 as (a, b, d), biases ``fb*``, ``gb*``, inverse areas) and
    the weights of corners a, c, b, d, chosen rather than branched to, as :func:`_fill_pair`'s
    branching loop computes them: triangle 1's where it covers the pixel, else triangle 2's
    (whose weight of c, or triangle 1's of d, is 0). Returns (in1, in2, wa, wc, wb, wd)."""
    zero = np.float32(0.0)
    in1 = (f0 | f1 | f2) >= 0
    in2 = (g0 | g1 | g2) >= 0
    wa = np.float32(f0 - fb0 if in1 else g0 - gb0) * (inv1 if in1 else inv2)
    wc = np.float32(f1 - fb1) * inv1 if in1 else zero
    wb = np.float32(f2 - fb2 if in1 else g1 - gb1) * (inv1 if in1 else inv2)
    wd = zero if in1 else np.float32(g2 - gb2) * inv2
    return in1, in2, wa, wc, wb, wd


# A batch of cells set up at once for the pair fill (:func:`_pair_setup_row`,
# :func:`_pair_setup_cells`), CHUNK cells a field in a band's scratch rows: the cell (its
# corners as next_cell names them, whether it is a pair, its first triangle), then its setup, in
# ``ints``; the triangles' inverse areas in ``floats``.
(S_A, S_B, S_C, S_D, S_PAIR, S_T, S_I_LO, S_I_HI, S_J_LO, S_J_HI, S_F0, S_F1, S_F2, S_G0, S_G1, S_G2, S_FB0, S_FB1,
 S_FB2, S_GB0, S_GB1, S_GB2, S_F0_DX, S_F1_DX, S_F2_DX, S_F0_DY, S_F1_DY, S_F2_DY, S_G0_DX, S_G1_DX, S_G2_DX, S_G0_DY,
 S_G1_DY, S_G2_DY, S_XA, S_YA, S_XB, S_YB, S_XC, S_YC, S_XD, S_YD) = range(42)
PAIR_INT_FIELDS = 42
S_INV1, S_INV2 = range(2)
PAIR_FLOAT_FIELDS = 2
_FAR_AWAY = np.int64(1) << 40  # a pixel bound no triangle reaches


@inline_kernel
def _store_pair_setup(xa, ya, xb, yb, xc, yc, xd, yd, use2, width, height, row_lo, row_hi, ints, floats, c):
    """Cell c's setup for :func:`_fill_pair`, triangle 1 (a, b, c) and, with ``use2``, triangle
    2 (a, d, b), drawn where they face the camera, in rows ``row_lo`` to ``row_hi - 1``: the
    box of the front triangles' pixels, clipped to those rows (``S_J_HI`` -1 when nothing is to
    be drawn), their edge functions at its corner with the top-left rule's biases and steps,
    their inverse areas; a triangle not drawn gets edge functions of -1, biases, steps and
    inverse area 0. The values the cell-by-cell setup gave, chosen by integer products rather
    than branches, so that a loop of these vectorises."""
    area1, area2 = cell_areas(xa, ya, xb, yb, xc, yc, xd, yd)
    area2 *= np.int64(use2)
    one = np.int64(area1 < 0)  # front faces: triangle 1 as (a, c, b), 2 as (a, b, d), positive areas
    two = np.int64(area2 < 0)
    i_lo1, i_hi1, j_lo1, j_hi1 = pixel_bounds(xa, ya, xc, yc, xb, yb, width, height)
    i_lo2, i_hi2, j_lo2, j_hi2 = pixel_bounds(xa, ya, xb, yb, xd, yd, width, height)
    off1 = _FAR_AWAY * (1 - one)
    off2 = _FAR_AWAY * (1 - two)
    i_lo = min(i_lo1 * one + off1, i_lo2 * two + off2)
    i_hi = max(i_hi1 * one - off1, i_hi2 * two - off2)
    j_lo = max(min(j_lo1 * one + off1, j_lo2 * two + off2), row_lo)
    j_hi = min(max(j_hi1 * one - off1, j_hi2 * two - off2), row_hi - 1)
    drawn = np.int64(i_lo <= i_hi) & np.int64(j_lo <= j_hi)
    i0 = i_lo * drawn  # the edge functions' corner (0 when nothing is drawn: no overflow)
    j0 = j_lo * drawn
    fb0, fb1, fb2, f0, f1, f2 = edge_setup(xa, ya, xc, yc, xb, yb, i0, j0)
    f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy = edge_steps(xa, ya, xc, yc, xb, yb)
    gb0, gb1, gb2, g0, g1, g2 = edge_setup(xa, ya, xb, yb, xd, yd, i0, j0)
    g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy = edge_steps(xa, ya, xb, yb, xd, yd)
    cu = np.uint64(c)
    ints[S_I_LO * CHUNK + cu] = i_lo
    ints[S_I_HI * CHUNK + cu] = i_hi
    ints[S_J_LO * CHUNK + cu] = j0
    ints[S_J_HI * CHUNK + cu] = (j_hi + 1) * drawn - 1
    store_edges(ints, cu, one, S_F0, S_F0_DX, S_F0_DY, f0, f1, f2, f0_dx, f1_dx, f2_dx, f0_dy, f1_dy, f2_dy)
    store_edges(ints, cu, two, S_G0, S_G0_DX, S_G0_DY, g0, g1, g2, g0_dx, g1_dx, g2_dx, g0_dy, g1_dy, g2_dy)
    ints[S_FB0 * CHUNK + cu] = fb0 * one
    ints[S_FB1 * CHUNK + cu] = fb1 * one
    ints[S_FB2 * CHUNK + cu] = fb2 * one
    ints[S_GB0 * CHUNK + cu] = gb0 * two
    ints[S_GB1 * CHUNK + cu] = gb1 * two
    ints[S_GB2 * CHUNK + cu] = gb2 * two
    # 1 / area as the cell-by-cell setup divided (float32), 0 for a triangle not drawn
    floats[S_INV1 * CHUNK + cu] = np.float32(1.0) / np.float32(-area1 * one + (1 - one)) * np.float32(one)
    floats[S_INV2 * CHUNK + cu] = np.float32(1.0) / np.float32(-area2 * two + (1 - two)) * np.float32(two)


@vector_kernel
def _pair_setup_row(screen, first, n, cols, t, width, height, row_lo, row_hi, ints, floats):
    """:func:`_fill_pair`'s setup for the ``n`` (<= CHUNK) cells of a grid mesh's row from
    vertex ``first`` (cell c's corners ``first + c``, the next, and the two below them, ``cols``
    vertices on; its triangles ``t + 2 c`` and the next, as build_mesh lists them), into the
    batch's fields (:func:`_store_pair_setup`). Without a branch, over views from the row's
    start, so that LLVM sets up several cells an instruction."""
    top = screen[first:first + n + 1].reshape(-1)
    bottom = screen[first + cols:first + cols + n + 1].reshape(-1)
    for c in range(n):
        _store_pair_setup(top[2 * c], top[2 * c + 1], bottom[2 * c + 2], bottom[2 * c + 3], top[2 * c + 2],
                          top[2 * c + 3], bottom[2 * c], bottom[2 * c + 1], True, width, height, row_lo, row_hi,
                          ints, floats, c)
        a = first + c
        ints[S_A * CHUNK + c] = a
        ints[S_B * CHUNK + c] = a + cols + 1
        ints[S_C * CHUNK + c] = a + 1
        ints[S_D * CHUNK + c] = a + cols
        ints[S_PAIR * CHUNK + c] = 1
        ints[S_T * CHUNK + c] = t + 2 * c


@vector_kernel
def _pair_setup_cells(n, width, height, row_lo, row_hi, ints, floats):
    """:func:`_fill_pair`'s setup for the ``n`` cells of a batch whose corners' screen positions
    are in its fields already (``S_XA`` ... ``S_YD``: any mesh's cells, gathered by the band's
    walk over a chunk), as :func:`_pair_setup_row` does for a grid's row: a loop over
    contiguous fields, which vectorises as that one does."""
    for c in range(n):
        _store_pair_setup(ints[S_XA * CHUNK + c], ints[S_YA * CHUNK + c], ints[S_XB * CHUNK + c],
                          ints[S_YB * CHUNK + c], ints[S_XC * CHUNK + c], ints[S_YC * CHUNK + c],
                          ints[S_XD * CHUNK + c], ints[S_YD * CHUNK + c], ints[S_PAIR * CHUNK + c] != 0, width, height,
                          row_lo, row_hi, ints, floats, c)


@inline_kernel
def _fill_pair(ints, floats, n, inv_w, vary, tri_lit, tri_amb, flat, shadows, affine, shadow_map, block, radius,
               field, soft, fixed, far, color, depth, deferred, tri_id, bary, shade):
    """:func:`_fill_triangle` for a grid cell's two triangles in one pass over their pixels:
    cell ``n`` of a batch set up at once (:func:`_pair_setup_row`, :func:`_pair_setup_cells`;
    its fields in ``ints`` and ``floats``, :func:`_store_pair_setup`), triangle 1, (a, b, c),
    and triangle 2, (a, d, b), of a pair, which share the edge a-b and are numbered ``t`` and
    ``t + 1``; a lone triangle's cell has no triangle 2 (d = c). The other arguments are
    :func:`_fill_triangle`'s but ``clipped``: no clipped piece comes here, nor a triangle
    outside the view (their chunks do not lie inside it, :func:`_draw_band_pairs`).

    Each pixel is tested against both triangles (the top-left rule gives one on the shared edge
    to exactly one of them) and interpolates over the cell's four corners in the order a, c, b,
    d with the weight of the corner its triangle lacks 0: the same sums in the same order as
    :func:`_fill_triangle`'s (plus exact zeros), so the same picture to the bit, for one loop
    over the cell's pixels and one load of each corner, where triangles of a pixel or two spent
    most of their time on the loop and the loads (as the shadow pass found:
    ``relief.systems.shadow.kernels._depth_rows``). It compiles for 3 s longer than
    :func:`_fill_triangle`, so a first launch, which waits for the band kernel, draws one by one.

    Where every pixel's colour is known to be its corners' lit colours (no shadows, or the
    cell's light class or its chunk's lit fraction is 1) or their ambient ones (0), and the
    fill is neither flat nor deferred, a leaner loop draws the cell: twelve corner colours, no
    shadow varyings (topdown-300's raster 0.87-0.88x; the band kernel's cold compile about 1 s
    longer, 19.4 → 20.5 s, medians of 4 alternating in one process).

    Where every pixel tests a directional light's hard shadow map (no class known: the light
    moves), a third loop also chooses rather than branches: it reads the texel under every
    pixel of the box (clamped to the map; the uncovered pixels' are dropped) and takes each
    corner's lit or ambient colour by the test. With :func:`_prefetch_cell` the moving light's
    raster 0.918-1.003x on topdown-300, median 0.957x of nine runs (two threads and one, one
    process, frame by frame alternating with the branching loop without prefetch), 0.981x at
    1920 x 1080; apart, this loop 0.974-0.997x and the prefetch 0.939-1.014x. The band kernel's
    cold compile 36-38 → 40-43 s (a slow host, two runs each), in the helper after a first
    launch's first frame.
    """
    nu = np.uint64(n)
    # Unsigned indices: numba tests a signed index for being negative, at every load and store.
    a = np.uint64(ints[S_A * CHUNK + nu])
    b = np.uint64(ints[S_B * CHUNK + nu])
    c = np.uint64(ints[S_C * CHUNK + nu])
    d = np.uint64(ints[S_D * CHUNK + nu])
    t = ints[S_T * CHUNK + nu]
    i_lo = ints[S_I_LO * CHUNK + nu]
    i_hi = ints[S_I_HI * CHUNK + nu]
    j_lo = ints[S_J_LO * CHUNK + nu]
    j_hi = ints[S_J_HI * CHUNK + nu]
    f0_row = ints[S_F0 * CHUNK + nu]
    f1_row = ints[S_F1 * CHUNK + nu]
    f2_row = ints[S_F2 * CHUNK + nu]
    g0_row = ints[S_G0 * CHUNK + nu]
    g1_row = ints[S_G1 * CHUNK + nu]
    g2_row = ints[S_G2 * CHUNK + nu]
    fb0 = ints[S_FB0 * CHUNK + nu]
    fb1 = ints[S_FB1 * CHUNK + nu]
    fb2 = ints[S_FB2 * CHUNK + nu]
    gb0 = ints[S_GB0 * CHUNK + nu]
    gb1 = ints[S_GB1 * CHUNK + nu]
    gb2 = ints[S_GB2 * CHUNK + nu]
    f0_dx = ints[S_F0_DX * CHUNK + nu]
    f1_dx = ints[S_F1_DX * CHUNK + nu]
    f2_dx = ints[S_F2_DX * CHUNK + nu]
    f0_dy = ints[S_F0_DY * CHUNK + nu]
    f1_dy = ints[S_F1_DY * CHUNK + nu]
    f2_dy = ints[S_F2_DY * CHUNK + nu]
    g0_dx = ints[S_G0_DX * CHUNK + nu]
    g1_dx = ints[S_G1_DX * CHUNK + nu]
    g2_dx = ints[S_G2_DX * CHUNK + nu]
    g0_dy = ints[S_G0_DY * CHUNK + nu]
    g1_dy = ints[S_G1_DY * CHUNK + nu]
    g2_dy = ints[S_G2_DY * CHUNK + nu]
    inv1 = floats[S_INV1 * CHUNK + nu]
    inv2 = floats[S_INV2 * CHUNK + nu]
    front2 = inv2 != np.float32(0.0)  # triangle 2 is drawn (1 / area, 0 when it is not)
    far32 = np.float32(far)
    iwa = inv_w[a]
    iwb = inv_w[b]
    iwc = inv_w[c]
    iwd = inv_w[d]
    one = np.float32(1.0)
    zero = np.float32(0.0)
    rounding = np.float32(0.5)
    if not (deferred or flat) and (not shadows or fixed == one or fixed == zero):
        # Every pixel's colour is known to be the lit one, or the ambient one (hidden): one loop
        # over the twelve corner colours of that kind, no shadow varyings, no per-pixel choice.
        # Fewer values live across the loop (they spilled to the stack) and fewer loads: the
        # raster 0.87-0.88x on topdown-300, most of whose cells have a class (one process,
        # alternating). Same sums as the loop below, so the same picture to the bit.
        o = V_AMB if shadows and fixed == zero else V_LIT
        cra, crb, crc, crd = vary[a, o], vary[b, o], vary[c, o], vary[d, o]
        cga, cgb, cgc, cgd = vary[a, o + 1], vary[b, o + 1], vary[c, o + 1], vary[d, o + 1]
        cba, cbb, cbc, cbd = vary[a, o + 2], vary[b, o + 2], vary[c, o + 2], vary[d, o + 2]
        for j in range(j_lo, j_hi + 1):
            jr = np.uint64(j)
            f0 = f0_row
            f1 = f1_row
            f2 = f2_row
            g0 = g0_row
            g1 = g1_row
            g2 = g2_row
            for i in range(i_lo, i_hi + 1):
                ir = np.uint64(i)
                # the depth for pixels outside both triangles too, then dropped (a divisor there
                # may be 0: this kernel divides as IEEE does, :data:`vector_kernel`)
                in1, in2, wa, wc, wb, wd = _chosen_weights(f0, f1, f2, g0, g1, g2, fb0, fb1, fb2, gb0, gb1, gb2,
                                                           inv1, inv2)
                z = one / (wa * iwa + wc * iwc + wb * iwb + wd * iwd)
                if (in1 | in2) & (z < depth[jr, ir]) & (z <= far32):
                    depth[jr, ir] = z
                    color[jr, ir, 0] = np.uint8((wa * cra + wc * crc + wb * crb + wd * crd) * z + rounding)
                    color[jr, ir, 1] = np.uint8((wa * cga + wc * cgc + wb * cgb + wd * cgd) * z + rounding)
                    color[jr, ir, 2] = np.uint8((wa * cba + wc * cbc + wb * cbb + wd * cbd) * z + rounding)
                f0 += f0_dx
                f1 += f1_dx
                f2 += f2_dx
                g0 += g0_dx
                g1 += g1_dx
                g2 += g2_dx
            f0_row += f0_dy
            f1_row += f1_dy
            f2_row += f2_dy
            g0_row += g0_dy
            g1_row += g1_dy
            g2_row += g2_dy
        return
    if not (deferred or flat) and shadows and affine and radius == 0 and not field:
        # A hard shadow map's test at every pixel (no class known): one loop that chooses rather
        # than branches, as the one above — the texel read at the pixel's place clamped to the
        # map (a pixel outside both triangles reads texel 0 and is dropped), then each corner's
        # lit or ambient colour chosen by the test: the same sums as the loop below, which
        # adds the chosen corners' colours, so the same picture to the bit.
        last = np.float32(shadow_map.shape[0] * TILE - 1)  # the map's last texel (tiles past it hold +inf)
        edge = last + one
        ua, ub, uc, ud = vary[a, V_LIGHT], vary[b, V_LIGHT], vary[c, V_LIGHT], vary[d, V_LIGHT]
        va, vb, vc, vd = vary[a, V_LIGHT + 1], vary[b, V_LIGHT + 1], vary[c, V_LIGHT + 1], vary[d, V_LIGHT + 1]
        da, db, dc, dd = vary[a, V_LIGHT + 2], vary[b, V_LIGHT + 2], vary[c, V_LIGHT + 2], vary[d, V_LIGHT + 2]
        lra, lrb, lrc, lrd = vary[a, V_LIT], vary[b, V_LIT], vary[c, V_LIT], vary[d, V_LIT]
        lga, lgb, lgc, lgd = vary[a, V_LIT + 1], vary[b, V_LIT + 1], vary[c, V_LIT + 1], vary[d, V_LIT + 1]
        lba, lbb, lbc, lbd = vary[a, V_LIT + 2], vary[b, V_LIT + 2], vary[c, V_LIT + 2], vary[d, V_LIT + 2]
        ara, arb, arc, ard = vary[a, V_AMB], vary[b, V_AMB], vary[c, V_AMB], vary[d, V_AMB]
        aga, agb, agc, agd = vary[a, V_AMB + 1], vary[b, V_AMB + 1], vary[c, V_AMB + 1], vary[d, V_AMB + 1]
        aba, abb, abc, abd = vary[a, V_AMB + 2], vary[b, V_AMB + 2], vary[c, V_AMB + 2], vary[d, V_AMB + 2]
        for j in range(j_lo, j_hi + 1):
            jr = np.uint64(j)
            f0 = f0_row
            f1 = f1_row
            f2 = f2_row
            g0 = g0_row
            g1 = g1_row
            g2 = g2_row
            for i in range(i_lo, i_hi + 1):
                ir = np.uint64(i)
                in1, in2, wa, wc, wb, wd = _chosen_weights(f0, f1, f2, g0, g1, g2, fb0, fb1, fb2, gb0, gb1, gb2,
                                                           inv1, inv2)
                z = one / (wa * iwa + wc * iwc + wb * iwb + wd * iwd)
                # shadow_factor's test (radius 0, W = 1): lit outside the map, else d <= texel
                u = (wa * ua + wc * uc + wb * ub + wd * ud) * z
                v = (wa * va + wc * vc + wb * vb + wd * vd) * z
                dl = (wa * da + wc * dc + wb * db + wd * dd) * z
                inside = (u >= zero) & (u < edge) & (v >= zero) & (v < edge)
                cu = u if u > zero else zero  # NaN and negatives to 0, then at most the last texel
                cv = v if v > zero else zero
                cu = cu if cu < last else last
                cv = cv if cv < last else last
                row, column = tile_address(np.int64(cv), np.int64(cu))
                sun = (dl <= shadow_map[row, column]) | (not inside)
                if (in1 | in2) & (z < depth[jr, ir]) & (z <= far32):
                    depth[jr, ir] = z
                    color[jr, ir, 0] = np.uint8((wa * (lra if sun else ara) + wc * (lrc if sun else arc)
                                                 + wb * (lrb if sun else arb) + wd * (lrd if sun else ard)) * z + rounding)
                    color[jr, ir, 1] = np.uint8((wa * (lga if sun else aga) + wc * (lgc if sun else agc)
                                                 + wb * (lgb if sun else agb) + wd * (lgd if sun else agd)) * z + rounding)
                    color[jr, ir, 2] = np.uint8((wa * (lba if sun else aba) + wc * (lbc if sun else abc)
                                                 + wb * (lbb if sun else abb) + wd * (lbd if sun else abd)) * z + rounding)
                f0 += f0_dx
                f1 += f1_dx
                f2 += f2_dx
                g0 += g0_dx
                g1 += g1_dx
                g2 += g2_dx
            f0_row += f0_dy
            f1_row += f1_dy
            f2_row += f2_dy
            g0_row += g0_dy
            g1_row += g1_dy
            g2_row += g2_dy
        return
    # The corners' varyings in locals: loads from `vary` inside the pixel loop could not be
    # hoisted by the compiler (the loop stores to other float32 arrays).
    ua = ub = uc = ud = va = vb = vc = vd = da = db = dc = dd = qa = qb = qc = qd = zero
    if shadows:
        ua, ub, uc, ud = vary[a, V_LIGHT], vary[b, V_LIGHT], vary[c, V_LIGHT], vary[d, V_LIGHT]
        va, vb, vc, vd = vary[a, V_LIGHT + 1], vary[b, V_LIGHT + 1], vary[c, V_LIGHT + 1], vary[d, V_LIGHT + 1]
        da, db, dc, dd = vary[a, V_LIGHT + 2], vary[b, V_LIGHT + 2], vary[c, V_LIGHT + 2], vary[d, V_LIGHT + 2]
        qa, qb, qc, qd = vary[a, V_LIGHT + 3], vary[b, V_LIGHT + 3], vary[c, V_LIGHT + 3], vary[d, V_LIGHT + 3]
    lra = lrb = lrc = lrd = lga = lgb = lgc = lgd = lba = lbb = lbc = lbd = zero
    ara = arb = arc = ard = aga = agb = agc = agd = aba = abb = abc = abd = zero
    # flat: each triangle's colours (triangle 2's only read where it is drawn)
    lit1r = lit1g = lit1b = lit2r = lit2g = lit2b = amb1r = amb1g = amb1b = amb2r = amb2g = amb2b = zero
    if flat:
        lit1r, lit1g, lit1b = tri_lit[np.uint64(t), 0], tri_lit[np.uint64(t), 1], tri_lit[np.uint64(t), 2]
        amb1r, amb1g, amb1b = tri_amb[np.uint64(t), 0], tri_amb[np.uint64(t), 1], tri_amb[np.uint64(t), 2]
        if front2:
            lit2r, lit2g, lit2b = tri_lit[np.uint64(t + 1), 0], tri_lit[np.uint64(t + 1), 1], tri_lit[np.uint64(t + 1), 2]
            amb2r, amb2g, amb2b = tri_amb[np.uint64(t + 1), 0], tri_amb[np.uint64(t + 1), 1], tri_amb[np.uint64(t + 1), 2]
    elif not deferred:
        lra, lrb, lrc, lrd = vary[a, V_LIT], vary[b, V_LIT], vary[c, V_LIT], vary[d, V_LIT]
        lga, lgb, lgc, lgd = vary[a, V_LIT + 1], vary[b, V_LIT + 1], vary[c, V_LIT + 1], vary[d, V_LIT + 1]
        lba, lbb, lbc, lbd = vary[a, V_LIT + 2], vary[b, V_LIT + 2], vary[c, V_LIT + 2], vary[d, V_LIT + 2]
        if shadows:
            ara, arb, arc, ard = vary[a, V_AMB], vary[b, V_AMB], vary[c, V_AMB], vary[d, V_AMB]
            aga, agb, agc, agd = vary[a, V_AMB + 1], vary[b, V_AMB + 1], vary[c, V_AMB + 1], vary[d, V_AMB + 1]
            aba, abb, abc, abd = vary[a, V_AMB + 2], vary[b, V_AMB + 2], vary[c, V_AMB + 2], vary[d, V_AMB + 2]
    for j in range(j_lo, j_hi + 1):
        jr = np.uint64(j)
        f0 = f0_row
        f1 = f1_row
        f2 = f2_row
        g0 = g0_row
        g1 = g1_row
        g2 = g2_row
        for i in range(i_lo, i_hi + 1):
            ir = np.uint64(i)
            in1 = (f0 | f1 | f2) >= 0
            if in1 or (g0 | g1 | g2) >= 0:
                # the weights of a, c, b, d: triangle 1's (a, c, b), or triangle 2's (a, b, d)
                if in1:
                    wa = np.float32(f0 - fb0) * inv1
                    wc = np.float32(f1 - fb1) * inv1
                    wb = np.float32(f2 - fb2) * inv1
                    wd = zero
                else:
                    wa = np.float32(g0 - gb0) * inv2
                    wb = np.float32(g1 - gb1) * inv2
                    wd = np.float32(g2 - gb2) * inv2
                    wc = zero
                iw = wa * iwa + wc * iwc + wb * iwb + wd * iwd
                z = one / iw
                if z < depth[jr, ir] and z <= far32:
                    depth[jr, ir] = z
                    lit = one
                    if shadows and fixed >= zero:
                        lit = fixed
                    elif shadows:
                        # Homogeneous texel position; with `affine` (directional light) W is 1.
                        q = z
                        if not affine:
                            q = z / ((wa * qa + wc * qc + wb * qb + wd * qd) * z)
                        if field:
                            lit = field_factor((wa * ua + wc * uc + wb * ub + wd * ud) * q,
                                               (wa * va + wc * vc + wb * vb + wd * vd) * q, block, soft)
                        else:
                            lit = shadow_factor((wa * ua + wc * uc + wb * ub + wd * ud) * q,
                                                (wa * va + wc * vc + wb * vb + wd * vd) * q,
                                                (wa * da + wc * dc + wb * db + wd * dd) * q, shadow_map, block, radius)
                    if deferred:
                        tri_id[jr, ir] = t if in1 else t + 1
                        # the weights of the triangle's vertices 0 (a) and 1 (b, or d)
                        bary[jr, ir, 0] = (wa * iwa) * z
                        bary[jr, ir, 1] = (wb * iwb if in1 else wd * iwd) * z
                        shade[jr, ir] = lit
                    else:
                        # Weights are >= 0 and colours lie in [0, 255], so interpolated colours do
                        # too: no clamp needed before rounding.
                        if flat:
                            r = lit1r if in1 else lit2r
                            g = lit1g if in1 else lit2g
                            bl = lit1b if in1 else lit2b
                            if lit < one:
                                sr = amb1r if in1 else amb2r
                                sg = amb1g if in1 else amb2g
                                sb = amb1b if in1 else amb2b
                                r = sr + lit * (r - sr)
                                g = sg + lit * (g - sg)
                                bl = sb + lit * (bl - sb)
                        elif lit == one:
                            r = (wa * lra + wc * lrc + wb * lrb + wd * lrd) * z
                            g = (wa * lga + wc * lgc + wb * lgb + wd * lgd) * z
                            bl = (wa * lba + wc * lbc + wb * lbb + wd * lbd) * z
                        else:
                            r = (wa * ara + wc * arc + wb * arb + wd * ard) * z
                            g = (wa * aga + wc * agc + wb * agb + wd * agd) * z
                            bl = (wa * aba + wc * abc + wb * abb + wd * abd) * z
                            if lit > zero:
                                r += lit * ((wa * lra + wc * lrc + wb * lrb + wd * lrd) * z - r)
                                g += lit * ((wa * lga + wc * lgc + wb * lgb + wd * lgd) * z - g)
                                bl += lit * ((wa * lba + wc * lbc + wb * lbb + wd * lbd) * z - bl)
                        color[jr, ir, 0] = np.uint8(r + rounding)
                        color[jr, ir, 1] = np.uint8(g + rounding)
                        color[jr, ir, 2] = np.uint8(bl + rounding)
            f0 += f0_dx
            f1 += f1_dx
            f2 += f2_dx
            g0 += g0_dx
            g1 += g1_dx
            g2 += g2_dx
        f0_row += f0_dy
        f1_row += f1_dy
        f2_row += f2_dy
        g0_row += g0_dy
        g1_row += g1_dy
        g2_row += g2_dy


@inline_kernel
def _plane_distance(v, plane):
    # Clip-space planes, inside where >= 0: 0 near (z + w), 1..4 the guard band.
    x = v[0]
    y = v[1]
    w = v[3]
    if plane == 0:
        return v[2] + w
    if plane == 1:
        return GUARD * w - x
    if plane == 2:
        return GUARD * w + x
    if plane == 3:
        return GUARD * w - y
    return GUARD * w + y


@kernel
def _clip_polygon(clip, lit, ambient, light_tex, i0, i1, i2, flat, shadows, width, height, deferred,
                  poly, p_screen, p_inv_w, p_vary):
    """Slow path for triangles crossing the near plane or the guard band: clip the polygon in
    clip space (Sutherland–Hodgman) with its raw varyings and project it into the scratch vertex
    rows ``p_*``; returns its vertex count (below 3: nothing left), for the band to fan into
    triangles. With ``deferred`` the lit-colour varyings carry the triangle's barycentric weights
    instead (corner k: 1 in channel k), so that every piece reports them for the whole
    triangle."""
    src = poly[0]
    dst = poly[1]
    for row, v in enumerate((i0, i1, i2)):
        for k in range(4):
            src[row, k] = clip[v, k]
        if deferred:
            for k in range(3):
                src[row, 4 + V_LIT + k] = 1.0 if k == row else 0.0
        elif not flat:
            for k in range(3):
                src[row, 4 + V_LIT + k] = lit[v, k]
                if shadows:
                    src[row, 4 + V_AMB + k] = ambient[v, k]
        if shadows:
            for k in range(4):
                src[row, 4 + V_LIGHT + k] = light_tex[v, k]
    n = 3
    for plane in range(5):
        m = 0
        for a in range(n):
            b = a + 1 if a + 1 < n else 0
            da = _plane_distance(src[a], plane)
            db = _plane_distance(src[b], plane)
            if da >= 0.0:
                for k in range(N_CLIP):
                    dst[m, k] = src[a, k]
                m += 1
            if (da >= 0.0) != (db >= 0.0):
                tt = da / (da - db)
                for k in range(N_CLIP):
                    dst[m, k] = src[a, k] + tt * (src[b, k] - src[a, k])
                m += 1
        n = m
        if n < 3:
            return 0
        src, dst = dst, src
    # Project; the near plane keeps w >= near > 0 and the guard band keeps |x|, |y| <= GUARD w.
    for a in range(n):
        w = src[a, 3]
        if not (w > 0.0):
            return 0
        iw = 1.0 / w
        p_screen[a, 0], p_screen[a, 1] = viewport(src[a, 0], src[a, 1], iw, width, height)
        p_inv_w[a] = iw
        for k in range(N_VARY):
            p_vary[a, k] = src[a, 4 + k] * iw
    return n


def raster_kernel(work, vertices, colors, faces, shadow, target, frame, scratch):
    """Draw the visible chunks' triangles into ``color`` and ``depth``, a band of rows at a time
    (several a thread, :func:`relief.engine.jit.bands`), each thread drawing the bands it is
    first to claim (:func:`relief.engine.jit.try_band`) until none is left: numba's threads
    (:func:`raster_bands`), or while a first launch waits for that to compile (:data:`DISPATCH`),
    the threads of :func:`relief.engine.threads.run_on_threads` (:func:`draw_bands`). numba's
    threads draw a grid cell's two triangles in one pass where its chunk lies inside the view
    (:func:`_draw_band_pairs`), a first launch's one by one (:func:`_draw_band`, quicker to
    compile), as numba's threads draw the chunks at the view's edges: the same picture either
    way, to the bit.

    Band p is rows ``bounds[p]`` to ``bounds[p + 1] - 1``: its thread counts the pixels the last
    frame covered in each row (``row_pixels``, for the next split), clears the rows to
    ``background`` and +inf, and draws every triangle that reaches them, clipped to them,
    skipping whole chunks whose ``chunk_rows`` miss the band. Threads never write the same
    pixel, so there are no per-thread buffers to clear and merge; each pixel is drawn by one
    thread in triangle order, so the picture does not depend on the number of bands.

    Parameters (grouped in tuples, as a shader's inputs are)
    ----------
    work = (triangles, chunk_start, visible, n_visible, cum, chunk_rows, bounds)
        triangles : (T, 3) int32; chunk_start : (K,) int32, first triangle of each chunk;
        visible : (K,) int32, visible chunk ids (first ``n_visible`` valid); cum : (K+1,) int64;
        chunk_rows : (K, 3) int64, fixed-point rows each chunk can reach, and 1 where its box lies
        inside the view, so that its vertices' outcodes are 0 (:func:`chunk_rows_kernel`);
        bounds : (P + 1,) int64, band rows (:func:`band_split_kernel`)
    vertices = (clip, screen, inv_w, outcode, vary)
        the vertex stage's outputs (:func:`vertex_kernel`) and the premultiplied varyings
        (N, N_VARY) float32 (:func:`varyings_kernel`)
    colors = (lit, ambient, light_tex)
        raw vertex colours (N, 3) float32 and homogeneous shadow-map texel positions
        (U, V, D, W) (N, 4) float32, for clipping
    faces = (tri_lit, tri_amb, flat)
        (T, 3) float32 triangle colours, used when ``flat``
    shadow = (shadows, affine, shadow_map, block, radius, field, soft, chunk_light, tri_light)
        bool; bool, W = 1 for every vertex (directional light); the map in tiles (T, T TILE²)
        float32 (:attr:`relief.systems.shadow.ShadowMap.tiles`); (S, S, 2)
        float32, the map's min and max over each (2 radius + 1)² block; PCF radius (0: hard);
        bool, the shadows are a heightfield's: ``block`` holds its cells (R, C, 2) and
        ``light_tex`` grid positions (:func:`field_factor`); bool, its edges are soft;
        (K,) float32, each chunk's lit fraction where the whole chunk has one (1 lit, 0
        hidden: its pixels skip the test), negative where its pixels test one by one; (T,)
        float32, the same for each triangle, read where its chunk has none (a shadow map's
        classes, :meth:`relief.systems.shadow.ShadowMap.classify`), or (0,) for none
    target = (far, color, depth, deferred, tri, bary, shade)
        fragments further than ``far`` are dropped; color (H, W, 3) uint8 and depth (H, W)
        float32 (view distance, +inf where empty), out; with ``deferred`` (per-pixel shading)
        no colour but each pixel's triangle, barycentric weights and lit fraction
        (:func:`_fill_triangle`), (H, W) int32, (H, W, 2) float32, (H, W) float32, out
    frame = (background, row_pixels)
        (3,) int64; (H,) int64, out: covered pixels per row of the frame these buffers held before
    scratch = (poly, p_screen, p_inv_w, p_vary, claims, team)
        per-band clipping scratch, (P, 2, MAX_POLY, N_CLIP) float64, (P, MAX_POLY, 2) int64,
        (P, MAX_POLY) float32, (P, MAX_POLY, N_VARY) float32; (CLAIMS_HEAD + P,) int64, the
        threads' claims (:func:`relief.engine.jit.reset_claims`, here); int64, numba's threads
        as :mod:`relief.engine.threads` placed them (:func:`relief.engine.jit.end_share`)
    """
    reset_claims(scratch[4], num_threads())
    if DISPATCH["threads"]:
        run_on_threads(draw_bands, (work, vertices, colors, faces, shadow, target, frame, scratch))
    else:
        raster_bands(work, vertices, colors, faces, shadow, target, frame, scratch)


DISPATCH = {"threads": False}
"""Whether :func:`raster_kernel` deals its bands to :func:`~relief.engine.threads.run_on_threads`'s
threads (:func:`draw_bands`) rather than numba's (:func:`raster_bands`). numba's parallel loop
over a kernel that takes some forty arrays compiles for 3 s on top of the kernel, and its band
kernel, drawing cells in pairs, takes 10-11 s against 7-8 s for :func:`draw_bands`' one by one,
in the helper process a first launch's first frame waits for: such a launch sets this (the
helper compiles the loop afterwards, for the next launch: ``relief.engine.app.warmup``). Measured beside a busy
process, numba's threads draw the 8193² flight's bands faster (raster 34.6 against 44.0 ms, in
one process), so every other launch keeps them."""


def may_compile(dispatcher) -> bool:
    """Whether a frame may call ``dispatcher``, a kernel no frame needs (it only saves time):
    not while a first launch's helper is compiling the kernels (:data:`DISPATCH`), unless the
    helper has put it in numba's cache already — compiling it there would stall a frame for
    seconds; the helper compiles such kernels last (``relief.engine.app.warmup``)."""
    from relief.engine.jit import cache_is_warm

    return not DISPATCH["threads"] or cache_is_warm(dispatcher) is not False


@parallel_kernel
def raster_bands(work, vertices, colors, faces, shadow, target, frame, scratch):
    """:func:`raster_kernel`'s bands by numba's threads, one share a thread (:func:`_draw_band_pairs`).
    With one band a thread, and with numba's own split of the bands, two threads beside a busy
    program were no faster than one: the pass waited at its end for a thread off its core."""
    # Each share is drawn by a serial kernel (compiled once, without reference counts): numba's
    # passes over a parallel loop's body cost as much again as compiling the body itself.
    claims = scratch[4]
    old = chunk_size(1)  # shares go to whichever thread is free
    for _ in prange(claims[1]):
        _draw_band_pairs(work, vertices, colors, faces, shadow, target, frame, scratch)
    chunk_size(old)


@uncounted_kernel
def draw_bands(work, vertices, colors, faces, shadow, target, frame, scratch):
    """One thread's share of :func:`raster_kernel` dealt by :func:`run_on_threads`: the bands it
    is first to claim (:func:`~relief.engine.jit.try_band`), each drawn whole, triangle by
    triangle (:func:`_draw_band`). A kernel compiled once, without reference counts, called by
    every thread."""
    bounds = work[6]  # the bands' first rows, then the row count
    n_bands = bounds.shape[0] - 1
    claims = scratch[4]
    slot = claim_slot(claims)
    for j in range(n_bands):
        p = try_band(claims, slot, n_bands, j)
        if p >= 0:
            _draw_band(p, 0, work[3], True, work, vertices, colors, faces, shadow, target, frame, scratch)


@inline_kernel
def _band_rows(p, bounds):
    """Band ``p``'s rows ``lo`` to ``hi - 1`` and the fixed-point centres of its first and last row."""
    lo = bounds[p]
    hi = bounds[p + 1]
    return lo, hi, np.int64(lo) * SUBPIXEL + HALF_PIXEL, np.int64(hi) * SUBPIXEL - HALF_PIXEL


@inline_kernel
def _begin_band(p, bounds, background, color, depth, row_pixels, flat):
    """Clear band ``p``'s rows (:func:`clear_rows` counts the pixels the last frame covered in
    them first) and return its rows ``lo`` to ``hi - 1`` and the fixed-point centres of its first
    and last row. With ``flat`` (a constant at each call site) the colour rows are cleared as one
    run of bytes indexed from 0, a loop that vectorises (the raster 0.94-0.97x, one process) but
    compiles about a second longer: a first launch's driver, whose kernel that launch waits for,
    clears them pixel by pixel."""
    lo, hi, fx_lo, fx_hi = _band_rows(p, bounds)
    if lo < hi:
        clear_rows(depth, lo, hi, row_pixels)
        bg0 = np.uint8(background[0])
        bg1 = np.uint8(background[1])
        bg2 = np.uint8(background[2])
        if flat:
            rows = color[lo:hi].reshape(-1)
            for k in range(rows.shape[0] // 3):
                rows[3 * k] = bg0
                rows[3 * k + 1] = bg1
                rows[3 * k + 2] = bg2
        else:
            for j in range(lo, hi):
                for i in range(depth.shape[1]):
                    color[j, i, 0] = bg0
                    color[j, i, 1] = bg1
                    color[j, i, 2] = bg2
    return lo, hi, fx_lo, fx_hi


@uncounted_kernel
def _draw_band(p, n_lo, n_hi, clear, work, vertices, colors, faces, shadow, target, frame, scratch):
    """Band ``p`` of :func:`raster_kernel` as a first launch draws it (:func:`draw_bands`): clear
    its rows (with ``clear``) and draw every triangle of visible chunks ``n_lo`` to ``n_hi - 1``
    that reaches them, clipped to them, one by one (:func:`_fill_triangle`).
    :func:`_draw_band_pairs` draws the same picture in pairs, and calls this for each chunk not
    wholly inside the view, one at a time. (Its loop over a chunk's triangles as a helper of its
    own, inlined or not, made the first launch's band kernel compile far longer inside a real
    first launch, its first frame 25-35 s instead of 13-15.)"""
    triangles, chunk_start, visible, n_visible, cum, chunk_rows, bounds = work
    clip, screen, inv_w, outcode, vary = vertices
    lit, ambient, light_tex = colors
    tri_lit, tri_amb, flat = faces
    # The triangles' light classes (the last element) are not read here: the lookup made this
    # kernel, which a first launch waits for, compile about a second longer, and a first launch
    # seldom has classes (may_compile). The picture is the same.
    shadows, affine, shadow_map, block, radius, field, soft, chunk_light, _ = shadow
    far, color, depth, deferred, tri_id, bary, shade = target
    background, row_pixels = frame
    poly, p_screen, p_inv_w, p_vary = scratch[0], scratch[1], scratch[2], scratch[3]
    height, width = depth.shape
    if clear:
        lo, hi, fx_lo, fx_hi = _begin_band(p, bounds, background, color, depth, row_pixels, False)
    else:
        lo, hi, fx_lo, fx_hi = _band_rows(p, bounds)
    if lo >= hi:
        return
    for n in range(n_lo, n_hi):
        k = visible[n]
        if chunk_rows[k, 1] < fx_lo or chunk_rows[k, 0] > fx_hi:
            continue
        fixed = chunk_light[k] if shadows else np.float32(-1.0)
        for t in range(chunk_start[k], chunk_start[k] + cum[n + 1] - cum[n]):
            tu = np.uint64(t)
            i0 = triangles[tu, 0]
            i1 = triangles[tu, 1]
            i2 = triangles[tu, 2]
            o0 = outcode[np.uint64(i0)]
            o1 = outcode[np.uint64(i1)]
            o2 = outcode[np.uint64(i2)]
            if (o0 & o1 & o2 & OUT_FRUSTUM) != 0:
                continue
            # One call site of the (inlined) fill for whole triangles and clipped pieces alike:
            # a second would compile the fill twice, and a first launch waits for this kernel.
            rows, row_inv_w, row_vary = screen, inv_w, vary
            clipped = ((o0 | o1 | o2) & NEEDS_CLIP) != 0
            pieces = 1
            if not clipped:
                y0 = screen[np.uint64(i0), 1]
                y1 = screen[np.uint64(i1), 1]
                y2 = screen[np.uint64(i2), 1]
                if max(y0, max(y1, y2)) < fx_lo or min(y0, min(y1, y2)) > fx_hi:
                    continue  # misses this band
            else:
                rows, row_inv_w, row_vary = p_screen[p], p_inv_w[p], p_vary[p]
                pieces = _clip_polygon(clip, lit, ambient, light_tex, i0, i1, i2, flat, shadows, width, height,
                                       deferred, poly[p], rows, row_inv_w, row_vary) - 2
                i0 = 0
            for piece in range(pieces):  # the clipped polygon as a fan around its vertex 0
                if clipped:
                    i1 = piece + 1
                    i2 = piece + 2
                _fill_triangle(rows, row_inv_w, row_vary, i0, i1, i2, t, tri_lit, tri_amb, flat, shadows, affine,
                               shadow_map, block, radius, field, soft, fixed, far, color, depth, deferred,
                               clipped, tri_id, bary, shade, lo, hi)


@vector_kernel
def _draw_band_pairs(work, vertices, colors, faces, shadow, target, frame, scratch):
    """One numba thread's share of :func:`raster_bands`: the bands it is first to claim
    (:func:`~relief.engine.jit.try_band`), each drawn whole, then, until every thread is done,
    its CPU lent to one that has lost its own (:func:`~relief.engine.jit.end_share`). Each band
    as every launch but a first draws it: :func:`_draw_band`'s picture, a chunk wholly inside
    the view (no vertex to clip or cull: ``chunk_rows[k, 2]``, :func:`chunk_rows_kernel`) a grid
    cell's two triangles in one pass over their pixels (:func:`_fill_pair`), any other chunk as
    a first launch draws it (:func:`_draw_band`). A triangle (i0, i1, i2) followed by
    (i0, i3, i1) is a cell, as the terrain's meshes list them; a triangle without its pair is
    drawn alone.

    A chunk's cells are set up in batches before they are drawn: a grid mesh's whole chunk a row
    of cells at a time, straight from its vertices (:func:`_pair_setup_row`; rows of cells that
    miss the band skipped whole), any other chunk's (a frame mesh's nodes) as the walk over its
    triangles gathers up to CHUNK cells that reach the band and face the camera
    (:func:`_pair_setup_cells`); both loops vectorise. Against the setup cell by cell (boxes, six
    edge functions, biases and inverse areas, branching on which triangles face the camera): the
    raster on topdown-300 0.87-0.93x with the light moving, 0.91-0.93x with it still, 0.86-0.87x
    on the default scene, 0.82-0.84x on a 2049² map's frame mesh (one process, every frame drawn
    both ways, alternating; the same pictures); the loop's cold compile the same (23 s against
    21-30 s). Gathered by index inside the setup's loop instead, a frame mesh's cells set up one
    lane at a time, and its raster took 1.1-1.4x as long.

    With no clipping, no outcodes and both triangles' use known, the pair fill compiles to less
    (the raster 0.935-0.957x on topdown-300, 0.951-0.953x on the default scene, 0.936x on the
    8193² flight, one process, alternating with a pair fill that tested each cell's outcodes
    and clipped), and the chunks at the view's edges share the first launch's kernel instead of
    a second copy of the fill (this band kernel's cold compile 20 -> 28.6 s with that kernel
    compiled afresh, medians of two; in the helper after a first launch's first frame).

    While no triangle's class is known for a directional light's map (it moves), each cell asks
    for the tiles of the map the cell PREFETCH_CELLS ahead will read (:func:`_prefetch_cell`):
    its pixels' texel loads are a sixth of the moving light's raster (0.85x with a constant in
    their place; with the choosing loop of :func:`_fill_pair`, see there); 2 MB pages for the
    map did nothing (0.995x).

    Divides as IEEE does (:data:`vector_kernel`): the pair fill's known-colour loop computes a
    depth for each pixel of a cell's box, a quotient by zero possible outside both triangles,
    and keeps only the covered pixels'."""
    triangles, chunk_start, visible, n_visible, cum, chunk_rows, bounds = work
    _, screen, inv_w, _, vary = vertices  # no clipping, no outcodes here
    tri_lit, tri_amb, flat = faces
    light_tex = colors[2]
    shadows, affine, shadow_map, block, radius, field, soft, chunk_light, tri_light = shadow
    far, color, depth, deferred, tri_id, bary, shade = target
    background, row_pixels = frame
    claims, team, grid, setup_ints, setup_floats = scratch[4], scratch[5], scratch[6], scratch[7], scratch[8]
    # every pixel tests a directional light's map (no triangle's class known yet)
    prefetch = shadows and affine and not field and tri_light.shape[0] == 0
    height, width = depth.shape
    n_bands = bounds.shape[0] - 1
    me = begin_share(team)
    slot = claim_slot(claims)
    for j in range(n_bands):
        p = try_band(claims, slot, n_bands, j)
        if p < 0:
            continue
        lo, hi, fx_lo, fx_hi = _begin_band(p, bounds, background, color, depth, row_pixels, True)
        if lo >= hi:
            continue
        ints = setup_ints[p]  # this band's batch of cells
        floats = setup_floats[p]
        for n in range(n_visible):
            k = visible[n]
            if chunk_rows[k, 1] < fx_lo or chunk_rows[k, 0] > fx_hi:
                continue
            if chunk_rows[k, 2] == 0:  # some vertex of it may need clipping or be outside the view
                _draw_band(p, n, n + 1, False, work, vertices, colors, faces, shadow, target, frame, scratch)
                continue
            fixed = chunk_light[k] if shadows else np.float32(-1.0)
            t = chunk_start[k]
            t_end = chunk_start[k] + cum[n + 1] - cum[n]
            # a grid mesh's chunk, whole: its rows of cells are set up at once (_pair_setup_row)
            r_lo, r_hi, c_lo, n_c = grid_chunk(k, grid[0], grid[1]) if grid[1] > 0 else (0, 0, 0, 0)
            whole = grid[1] > 0 and t_end - t == 2 * (r_hi - r_lo) * n_c
            r = r_lo
            y_lo, y_hi = row_span(screen, r_lo * grid[1] + c_lo, n_c) if whole else (np.int64(0), np.int64(0))
            while (r < r_hi) if whole else (t < t_end):
                # a batch of cells set up at once, then drawn one after another
                m = 0
                if whole:
                    below_lo, below_hi = row_span(screen, (r + 1) * grid[1] + c_lo, n_c)
                    if max(y_hi, below_hi) >= fx_lo and min(y_lo, below_lo) <= fx_hi:  # the row reaches the band
                        _pair_setup_row(screen, r * grid[1] + c_lo, n_c, grid[1], t + 2 * (r - r_lo) * n_c, width,
                                        height, lo, hi, ints, floats)
                        m = n_c
                    y_lo = below_lo
                    y_hi = below_hi
                    r += 1
                else:
                    while t < t_end and m < CHUNK:
                        first = t
                        i0, i1, i2, i3, pair, y0, y1, y2, y3, t = next_cell(triangles, screen, t, t_end)
                        if max(max(y0, y1), max(y2, y3)) < fx_lo or min(min(y0, y1), min(y2, y3)) > fx_hi:
                            continue  # misses this band
                        xa = screen[np.uint64(i0), 0]
                        xb = screen[np.uint64(i1), 0]
                        xc = screen[np.uint64(i2), 0]
                        xd = screen[np.uint64(i3), 0]
                        area1, area2 = cell_areas(xa, y0, xb, y1, xc, y2, xd, y3)
                        if area1 >= 0 and not (pair and area2 < 0):
                            continue  # turned away: neither triangle is drawn
                        mu = np.uint64(m)
                        ints[S_XA * CHUNK + mu] = xa
                        ints[S_YA * CHUNK + mu] = y0
                        ints[S_XB * CHUNK + mu] = xb
                        ints[S_YB * CHUNK + mu] = y1
                        ints[S_XC * CHUNK + mu] = xc
                        ints[S_YC * CHUNK + mu] = y2
                        ints[S_XD * CHUNK + mu] = xd
                        ints[S_YD * CHUNK + mu] = y3
                        ints[S_A * CHUNK + mu] = i0
                        ints[S_B * CHUNK + mu] = i1
                        ints[S_C * CHUNK + mu] = i2
                        ints[S_D * CHUNK + mu] = i3
                        ints[S_PAIR * CHUNK + mu] = pair
                        ints[S_T * CHUNK + mu] = first
                        m += 1
                    _pair_setup_cells(m, width, height, lo, hi, ints, floats)
                for c in range(m):
                    cu = np.uint64(c)
                    if ints[S_J_HI * CHUNK + cu] < ints[S_J_LO * CHUNK + cu]:
                        continue  # no front triangle, or none of its pixels in this band
                    first = ints[S_T * CHUNK + cu]
                    ahead = first + 2 + 2 * PREFETCH_CELLS
                    if prefetch and ahead < t_end:
                        _prefetch_cell(triangles, light_tex, shadow_map, ahead)
                    lit_t = fixed
                    if lit_t < np.float32(0.0) and first < tri_light.shape[0]:
                        # the cell's pixels all get the same test result (or -1: each its own)
                        lit_t = tri_light[np.uint64(first)]
                        if ints[S_PAIR * CHUNK + cu] != 0 and tri_light[np.uint64(first + 1)] != lit_t:
                            lit_t = np.float32(-1.0)
                    _fill_pair(ints, floats, c, inv_w, vary, tri_lit, tri_amb, flat, shadows, affine, shadow_map,
                               block, radius, field, soft, lit_t, far, color, depth, deferred, tri_id, bary, shade)
    end_share(team, me, claims[1])
