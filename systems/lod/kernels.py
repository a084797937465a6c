"""Level-of-detail kernels: the error pyramid, the node selection, the frame mesh.

A node of level L covers ``NODE * 2**L`` cells per side of the heightmap and is drawn as a
``NODE x NODE``-cell grid whose vertices are the heightmap's own samples at a stride of ``2**L``
(clamped to the last row and column at the map's far edges), triangulated as the full mesh is
(DESIGN.md: the diagonal (r, c)-(r+1, c+1)). Level 0 is the full resolution.

A node's geometric error is the largest vertical distance, in world units, between its drawn
surface and the full-resolution samples under it, made monotone (never less than any child's).
The selection splits a node while its projected error ``K * error / distance`` exceeds the
bound in pixels (``K = height_px / (2 tan(fov_y / 2))``, the distance from the eye to the node's
box), so flat ground stays coarse whatever its distance and rough ground refines.

Neighbouring nodes of different levels do not share their edge vertices: a node hangs a skirt
(a vertical strip below its border, shaded as the border) deep enough to close the gap against
any coarser neighbour, so no background shows through. It hangs one only where a gap can open:
not along the map's border, nor along a side shared with a drawn node of its own level, whose
edge vertices are the same samples (``skirt_sides`` in the package; a fifth of a node's
triangles are its skirts').
"""

from __future__ import annotations

import numpy as np
from numba import prange

from relief.engine.jit import chunk_size, inline_kernel, kernel, parallel_kernel, uncounted_kernel
from relief.systems.raster.primitives import box_distance

NODE = 16  # cells per node side: (NODE + 1)² vertices, 2 NODE² triangles, 4 NODE skirt quads
NODE_VERTICES = (NODE + 1) * (NODE + 1) + 4 * NODE
NODE_TRIANGLES = 2 * NODE * NODE + 8 * NODE
ALL_SIDES = 15  # a skirt on each side (bits of _border's sides: 1 top, 2 right, 4 bottom, 8 left)
# The vertices a node's triangles use, from its slot's first, by its skirt sides (bit mask): the
# grid's, then the skirt vertices up to the last side's (side s's quads join skirt vertices
# NODE s to NODE (s + 1), the last side's wrapping round to 0): what the per-vertex passes
# compute (most nodes hang no skirt at all: their 4 NODE skirt vertices are left out).
USED_VERTICES = np.array([(NODE + 1) ** 2 + (0 if m == 0 else min(NODE * m.bit_length() + 1, 4 * NODE))
                          for m in range(ALL_SIDES + 1)], np.int64)


@inline_kernel
def _sample(h, divisor, r, c):
    return np.float64(h[r, c]) / divisor


@inline_kernel
def _corners(h, divisor, ra, rb, ca, cb):
    """A cell's corner heights (normalised): rows ra, rb and columns ca, cb."""
    return (_sample(h, divisor, ra, ca), _sample(h, divisor, ra, cb), _sample(h, divisor, rb, ca),
            _sample(h, divisor, rb, cb))


@inline_kernel
def _cell_surface(h00, h01, h10, h11, u, v):
    """The drawn surface's height at (u, v) in [0, 1]² of a cell with corner heights h00 (its
    first row and column), h01, h10, h11, split as the full mesh splits it."""
    if u >= v:  # triangle (a, e, b): above the diagonal
        return h00 + u * (h01 - h00) + v * (h11 - h01)
    return h00 + v * (h10 - h00) + u * (h11 - h10)  # triangle (a, d, e)


@parallel_kernel
def level_error_kernel(h, divisor, max_height, level, err, lo, hi):
    """For every node of ``level``: the largest |full-resolution sample - drawn surface| under
    it (world units) into ``err``, and the min and max sample heights (world) into lo, hi."""
    rows, cols = h.shape
    stride = np.int64(1) << level
    span = NODE * stride
    ny, nx = err.shape
    for n in prange(ny * nx):
        i = np.int64(n // nx)
        j = np.int64(n % nx)
        r_lo = i * span
        c_lo = j * span
        r_end = min(r_lo + span, rows - 1)
        c_end = min(c_lo + span, cols - 1)
        worst = 0.0
        y_lo = np.inf
        y_hi = -np.inf
        for ra in range(r_lo, r_end, stride):
            rb = min(ra + stride, rows - 1)
            for ca in range(c_lo, c_end, stride):
                cb = min(ca + stride, cols - 1)
                h00, h01, h10, h11 = _corners(h, divisor, ra, rb, ca, cb)
                for r in range(ra, rb + 1):
                    v = (r - ra) / (rb - ra)
                    for c in range(ca, cb + 1):
                        s = _cell_surface(h00, h01, h10, h11, (c - ca) / (cb - ca), v)
                        x = _sample(h, divisor, r, c)
                        d = abs(x - s)
                        if d > worst:
                            worst = d
                        if x < y_lo:
                            y_lo = x
                        if x > y_hi:
                            y_hi = x
        err[i, j] = np.float32(worst * max_height)
        lo[i, j] = np.float32(y_lo * max_height)
        hi[i, j] = np.float32(y_hi * max_height)


@parallel_kernel
def shore_error_kernel(h, divisor, water, level, exact, lo, hi, err):
    """The errors ``err`` of the nodes of ``level`` (normalised heights, in place; ``lo`` and
    ``hi`` their lowest and highest samples) for the surface the mesh draws with the water plane
    ``water`` (normalised): every height, vertex and sample taken as max(height, water), for
    the nodes reaching across the plane (the others' errors are left as they are).

    With ``exact`` a node's own error is measured over all its samples (the caller makes it
    monotone). Without, cheaper on big nodes, the raw error is raised where needed: only a
    cell whose corners lie on both sides of the plane can stand further from the flattened
    samples than the raw surface stands from the raw ones (all corners above it, the cell is
    drawn as it was and a sample below the plane moves towards it; all below, the cell is the
    plane, and a sample above it stands no higher over it than over the raw cell, which lies
    under the plane), so only such shore cells' samples are measured.
    """
    ny, nx = err.shape
    old = chunk_size(1)  # nodes to whichever thread is free: most have nothing to do
    for n in prange(ny * nx):
        _shore_node(h, divisor, water, level, exact, lo, hi, err, np.int64(n // nx), np.int64(n % nx))
    chunk_size(old)


@uncounted_kernel
def _shore_node(h, divisor, water, level, exact, lo, hi, err, i, j):
    """Node (i, j) of :func:`shore_error_kernel`, a kernel of its own
    (:data:`relief.engine.jit.uncounted_kernel`)."""
    if not (lo[i, j] < water < hi[i, j]):
        return
    rows, cols = h.shape
    stride = np.int64(1) << level
    span = NODE * stride
    r_lo = i * span
    c_lo = j * span
    r_end = min(r_lo + span, rows - 1)
    c_end = min(c_lo + span, cols - 1)
    worst = 0.0 if exact else np.float64(err[i, j])
    for ra in range(r_lo, r_end, stride):
        rb = min(ra + stride, rows - 1)
        for ca in range(c_lo, c_end, stride):
            cb = min(ca + stride, cols - 1)
            h00, h01, h10, h11 = _corners(h, divisor, ra, rb, ca, cb)
            if not exact and (min(min(h00, h01), min(h10, h11)) >= water
                              or max(max(h00, h01), max(h10, h11)) <= water):
                continue
            h00 = max(h00, water)
            h01 = max(h01, water)
            h10 = max(h10, water)
            h11 = max(h11, water)
            for r in range(ra, rb + 1):
                v = (r - ra) / (rb - ra)
                for c in range(ca, cb + 1):
                    s = _cell_surface(h00, h01, h10, h11, (c - ca) / (cb - ca), v)
                    d = abs(max(_sample(h, divisor, r, c), water) - s)
                    if d > worst:
                        worst = d
    err[i, j] = np.float32(worst)


@kernel
def monotone_kernel(fine, coarse):
    """``coarse[i, j] = max(coarse[i, j], its four children in fine)``."""
    ny, nx = coarse.shape
    fy, fx = fine.shape
    for i in range(ny):
        for j in range(nx):
            m = coarse[i, j]
            for a in range(2):
                for b in range(2):
                    y = 2 * i + a
                    x = 2 * j + b
                    if y < fy and x < fx and fine[y, x] > m:
                        m = fine[y, x]
            coarse[i, j] = m


@inline_kernel
def _outside(planes, x0, x1, y0, y1, z0, z1):
    for p in range(planes.shape[0]):
        a = planes[p, 0]
        b = planes[p, 1]
        c = planes[p, 2]
        x = x1 if a >= 0 else x0
        y = y1 if b >= 0 else y0
        z = z1 if c >= 0 else z0
        if a * x + b * y + c * z + planes[p, 3] < 0:
            return True
    return False


@kernel
def select_kernel(err, lo, hi, offsets, dims, top, cells, skirt, eye, planes, k_factor, tau, spacing_px, rows, cols, out, stack):
    """Select the nodes to draw, coarse to fine, into ``out`` (level, i, j) rows; returns how
    many (-1 if ``out`` is too small). ``err``, ``lo``, ``hi``: every level's nodes, flattened
    (level L from ``offsets[L]``, ``dims[L]`` = (ny, nx)); ``top`` the coarsest level; ``cells``
    the world size of a cell; ``skirt`` per level, how far a node's box reaches below its lowest
    sample; ``planes`` the view frustum (inside: a x + b y + c z + d >= 0). A node is drawn when
    its projected error is at most ``tau`` pixels and its vertices at most ``spacing_px`` pixels
    apart (Gouraud shading interpolates between vertices: the spacing bounds how far the
    full-resolution normals are spread)."""
    n_out = 0
    n_stack = 0
    ny, nx = dims[top, 0], dims[top, 1]
    for i in range(ny):
        for j in range(nx):
            stack[n_stack, 0] = top
            stack[n_stack, 1] = i
            stack[n_stack, 2] = j
            n_stack += 1
    while n_stack > 0:
        n_stack -= 1
        level = stack[n_stack, 0]
        i = stack[n_stack, 1]
        j = stack[n_stack, 2]
        if i >= dims[level, 0] or j >= dims[level, 1]:
            continue  # a child beyond the map's far edge
        k = offsets[level] + i * dims[level, 1] + j
        span = NODE << level
        x0 = j * span * cells
        x1 = min(j * span + span, cols - 1) * cells
        z0 = i * span * cells
        z1 = min(i * span + span, rows - 1) * cells
        y0 = lo[k] - skirt[level]
        y1 = hi[k]
        if _outside(planes, x0, x1, y0, y1, z0, z1):
            continue
        d = box_distance(eye, x0, x1, y0, y1, z0, z1)
        if level == 0 or (d > 0.0 and k_factor * err[k] <= tau * d and k_factor * cells * (1 << level) <= spacing_px * d):
            if n_out >= out.shape[0]:
                return -1
            out[n_out, 0] = level
            out[n_out, 1] = i
            out[n_out, 2] = j
            n_out += 1
            continue
        # children, pushed so that the nearest-to-origin is drawn first (any order is correct)
        for a in range(1, -1, -1):
            for b in range(1, -1, -1):
                stack[n_stack, 0] = level - 1
                stack[n_stack, 1] = 2 * i + a
                stack[n_stack, 2] = 2 * j + b
                n_stack += 1
    return n_out


@inline_kernel
def _border(e):
    """Border vertex ``e`` of a node, walking counter-clockwise seen from above: its grid row and
    column, and its side (0 top row left to right, 1 right column down, 2 bottom row right to
    left, 3 left column up)."""
    if e < NODE:
        return 0, e, 0
    if e < 2 * NODE:
        return e - NODE, NODE, 1
    if e < 3 * NODE:
        return NODE, 3 * NODE - e, 2
    return 4 * NODE - e, 0, 3


@inline_kernel
def _put_vertex(world_pos, normals, heights, band, v, x, water, dydx, dydz, r, c, cells, max_height, up_to):
    """Vertex ``v`` at sample (r, c) of normalised height ``x``, with the slopes (world units per
    world unit) of the surface there; under the water plane it lies on it, flat."""
    surface = max(x, water)
    world_pos[v, 0] = np.float32(c * cells)
    world_pos[v, 1] = np.float32(surface * max_height)
    world_pos[v, 2] = np.float32(r * cells)
    if surface > x:
        dydx = 0.0
        dydz = 0.0
    inv = 1.0 / np.sqrt(dydx * dydx + 1.0 + dydz * dydz)
    normals[v, 0] = np.float32(-dydx * inv)
    normals[v, 1] = np.float32(inv)
    normals[v, 2] = np.float32(-dydz * inv)
    heights[v] = np.float32(x)
    bnd = up_to.shape[0] - 1
    for q in range(up_to.shape[0] - 1, -1, -1):
        if np.float32(x) <= up_to[q]:
            bnd = q
    band[v] = bnd


@inline_kernel
def _skirt_triangles(slot, sides, triangles):
    """The skirt quads of the node in ``slot`` along the sides whose bits are set in ``sides``
    (bit s for side s of :func:`_border`), written after its grid's triangles; returns the
    triangle after the last."""
    g = NODE + 1
    v0 = slot * NODE_VERTICES
    s0 = v0 + g * g
    t = slot * NODE_TRIANGLES + 2 * NODE * NODE
    for e in range(4 * NODE):
        if (sides >> (e // NODE)) & 1 == 0:
            continue
        f = e + 1 if e + 1 < 4 * NODE else 0
        a, b, _ = _border(e)
        fa, fb, _ = _border(f)
        top0 = v0 + a * g + b
        top1 = v0 + fa * g + fb
        low0 = s0 + e
        low1 = s0 + f
        # the border runs clockwise seen from outside the node's top, so (top0, low0, top1)
        # faces outwards
        triangles[t, 0] = top0
        triangles[t, 1] = top1
        triangles[t, 2] = low0
        triangles[t + 1, 0] = top1
        triangles[t + 1, 1] = low1
        triangles[t + 1, 2] = low0
        t += 2
    return t


@kernel
def skirt_kernel(slots, sides, triangles, chunk_end):
    """Redraw the skirts of the nodes in ``slots`` (int64) along the sides ``sides`` (int64
    bit masks, :func:`_skirt_triangles`) only: a node's chunk then ends after them."""
    for n in range(slots.shape[0]):
        chunk_end[slots[n]] = _skirt_triangles(slots[n], sides[n], triangles)


@inline_kernel
def _finish_node(slot, r_lo, c_lo, stride, rows, cols, depth, world_pos, normals, heights, band, triangles,
                 chunk_start, chunk_end, chunk_min, chunk_max):
    """A node whose grid vertices are in place: its skirts, its triangles and its chunk."""
    g = NODE + 1
    v0 = slot * NODE_VERTICES
    # skirts: a copy of each border vertex (see _border), ``depth`` lower
    # (none along the map's own border, where no neighbour leaves a gap: a skirt there would
    # show as a wall from outside the map)
    s0 = v0 + g * g
    top_edge = r_lo == 0
    left_edge = c_lo == 0
    bottom_edge = r_lo + NODE * stride >= rows - 1
    right_edge = c_lo + NODE * stride >= cols - 1
    for e in range(4 * NODE):
        a, b, side = _border(e)
        outer = (top_edge, right_edge, bottom_edge, left_edge)[side]
        src = v0 + a * g + b
        for axis in range(3):
            world_pos[s0 + e, axis] = world_pos[src, axis]
            normals[s0 + e, axis] = normals[src, axis]
        if not outer:
            world_pos[s0 + e, 1] = np.float32(world_pos[src, 1] - depth)
        heights[s0 + e] = heights[src]
        band[s0 + e] = band[src]
    t = slot * NODE_TRIANGLES
    chunk_start[slot] = t
    for a in range(NODE):
        for b in range(NODE):
            p = v0 + a * g + b
            triangles[t, 0] = p
            triangles[t, 1] = p + g + 1
            triangles[t, 2] = p + 1
            triangles[t + 1, 0] = p
            triangles[t + 1, 1] = p + g
            triangles[t + 1, 2] = p + g + 1
            t += 2
    chunk_end[slot] = _skirt_triangles(slot, ALL_SIDES, triangles)
    for axis in range(3):
        m_lo = np.inf
        m_hi = -np.inf
        for v in range(v0, v0 + NODE_VERTICES):
            m_lo = min(m_lo, world_pos[v, axis])
            m_hi = max(m_hi, world_pos[v, axis])
        chunk_min[slot, axis] = m_lo
        chunk_max[slot, axis] = m_hi


@parallel_kernel
def frame_mesh_kernel(h, divisor, max_height, cells, water, up_to, nodes, slots, n_nodes, skirt,
                      world_pos, normals, heights, band, triangles, chunk_start, chunk_end, chunk_min, chunk_max):
    """Build nodes' vertices (full-resolution samples, normals by central differences of the
    full-resolution heightmap, bands by the sample's height), their triangles and skirts, and
    their chunk (triangle range and box), node n into slot ``slots[n]`` of the mesh buffers."""
    rows, cols = h.shape
    g = NODE + 1
    for n in prange(n_nodes):
        level = nodes[n, 0]
        stride = np.int64(1) << level
        r_lo = nodes[n, 1] * NODE * stride
        c_lo = nodes[n, 2] * NODE * stride
        slot = slots[n]
        v0 = slot * NODE_VERTICES
        for a in range(g):
            r = min(r_lo + a * stride, rows - 1)
            for b in range(g):
                c = min(c_lo + b * stride, cols - 1)
                c0 = c - 1 if c > 0 else c
                c1 = c + 1 if c < cols - 1 else c
                r0 = r - 1 if r > 0 else r
                r1 = r + 1 if r < rows - 1 else r
                dydx = (_sample(h, divisor, r, c1) - _sample(h, divisor, r, c0)) * max_height / ((c1 - c0) * cells)
                dydz = (_sample(h, divisor, r1, c) - _sample(h, divisor, r0, c)) * max_height / ((r1 - r0) * cells)
                _put_vertex(world_pos, normals, heights, band, v0 + a * g + b, _sample(h, divisor, r, c), water,
                            dydx, dydz, r, c, cells, max_height, up_to)
        _finish_node(slot, r_lo, c_lo, stride, rows, cols, skirt[level], world_pos, normals, heights, band,
                     triangles, chunk_start, chunk_end, chunk_min, chunk_max)


@parallel_kernel
def window_mesh_kernel(win, slopes, win_at, rows, cols, max_height, cells, water, up_to, nodes, slots, n_nodes, skirt,
                       world_pos, normals, heights, band, triangles, chunk_start, chunk_end, chunk_min, chunk_max):
    """:func:`frame_mesh_kernel` for a streamed world, whose samples come from a mip level per
    node: node n reads level ``l = win_at[n, 0]`` (every 2**l-th sample of the full resolution)
    from its window, ``win_at[n, 5]`` x ``win_at[n, 4]`` samples of that level starting at its
    (``win_at[n, 2]``, ``win_at[n, 3]``), flattened from ``win[win_at[n, 1]]``. The vertices are
    the full resolution's samples. The normals are the full resolution's central differences:
    read from the window when l = 0, else from ``slopes`` (the build's, the same window's shape
    along x then along z, from ``win_at[n, 6]``), or, where a world has none (-1), differences
    at the window's level. With l = 0 for every node this is :func:`frame_mesh_kernel`.
    ``rows`` x ``cols``: the full resolution's shape."""
    g = NODE + 1
    for n in prange(n_nodes):
        level = nodes[n, 0]
        mip = win_at[n, 0]
        at = win_at[n, 1]
        wr = win_at[n, 2]
        wc = win_at[n, 3]
        ww = win_at[n, 4]
        plane = win_at[n, 5] * ww
        sat = win_at[n, 6]
        m_rows = ((rows - 1) >> mip) + 1
        m_cols = ((cols - 1) >> mip) + 1
        stride = np.int64(1) << level
        r_lo = nodes[n, 1] * NODE * stride
        c_lo = nodes[n, 2] * NODE * stride
        slot = slots[n]
        v0 = slot * NODE_VERTICES
        step = np.float64(np.int64(1) << mip) * cells
        for a in range(g):
            r = min(r_lo + a * stride, rows - 1)
            mr = r >> mip
            mr0 = mr - 1 if mr > 0 else mr
            mr1 = mr + 1 if mr < m_rows - 1 else mr
            for b in range(g):
                c = min(c_lo + b * stride, cols - 1)
                mc = c >> mip
                k = (mr - wr) * ww + mc - wc
                x = np.float64(win[at + k])
                if sat >= 0:  # the full resolution's differences, stored by the build
                    c0 = c - 1 if c > 0 else c
                    c1 = c + 1 if c < cols - 1 else c
                    r0 = r - 1 if r > 0 else r
                    r1 = r + 1 if r < rows - 1 else r
                    dydx = np.float64(slopes[sat + k]) * max_height / ((c1 - c0) * cells)
                    dydz = np.float64(slopes[sat + plane + k]) * max_height / ((r1 - r0) * cells)
                else:
                    mc0 = mc - 1 if mc > 0 else mc
                    mc1 = mc + 1 if mc < m_cols - 1 else mc
                    row = at + (mr - wr) * ww - wc
                    dydx = (np.float64(win[row + mc1]) - np.float64(win[row + mc0])) * max_height / ((mc1 - mc0) * step)
                    dydz = (np.float64(win[at + (mr1 - wr) * ww + mc - wc]) - np.float64(win[at + (mr0 - wr) * ww + mc - wc])) \
                        * max_height / ((mr1 - mr0) * step)
                _put_vertex(world_pos, normals, heights, band, v0 + a * g + b, x, water, dydx, dydz, r, c, cells,
                            max_height, up_to)
        _finish_node(slot, r_lo, c_lo, stride, rows, cols, skirt[level], world_pos, normals, heights, band,
                     triangles, chunk_start, chunk_end, chunk_min, chunk_max)
