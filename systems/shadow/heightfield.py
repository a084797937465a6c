"""Heightfield shadows: a horizon sweep over the terrain's samples, for a directional light
and (see :func:`point_sweep_kernel`) a point light.

A directional light's shadows on a heightfield need no shadow map. For a sample p and the
unit horizontal direction ``a`` towards the light, the ray from p to the light climbs
``tan(elevation)`` per unit of horizontal distance, so p is hidden when some upstream surface
point stands above it:

    S(p) = max over t > 0 of  y(p + t a) - t tan(elevation)       (the shadow's top over p)
    C(p) = y(p) - S(p)                                              (clearance: >= 0 lit)

Along the light's dominant grid axis each step upstream lands on the previous row (or column)
of samples, between two of them, so the sweep needs one pass over the map (O(N²) per light
change):

    M(p) = max(y(p), M(q) - drop)      S(p) = M(q) - drop       (q = p's upstream point)

where M(q) is interpolated linearly along the previous row — exactly the mesh surface there,
since rows of samples are edges of its triangles; the step also tests the crease where it
crosses a cell's diagonal. The main pass interpolates C per pixel over the same two triangles
per cell the mesh draws (the pixel's world x, z come from its perspective-correct position), so
a face turned towards the light has C > 0 at its corners and inside — no acne, and no offset to
tune: the test is in world heights, not depth texels. A face turned away is hidden outright.
The level of detail's coarse surface is tested at the true surface's clearance, so a coarse
node cannot shadow itself either.

Soft edges (``render.shadow_filter`` pcf3, pcf5) treat the light as a disk SOFT_DEGREES in
radius: two sweeps, at the disk's top and bottom edge, give each pixel both clearances, and the
share of the disk above its horizon follows from them — 0 or 1 where both agree, in between in
a penumbra that widens with the distance to what casts it, as a real sun's does.

Maps above ``FIELD_LIMIT`` samples a side sweep every 2nd, 4th … sample (their mip levels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import prange

from relief.engine.jit import chunk_size, inline_kernel, kernel, parallel_kernel, row_chunk, vector_kernel
from relief.engine.transform import clamped_grid_cell

FIELD_LIMIT = 4097  # samples per side swept at full resolution; bigger maps take every k-th
# With the level of detail a field keeps coarser levels too (an atlas, see field_atlas), down to
# LEVEL_MIN_SAMPLES on the shorter side, and each node of the frame reads the coarsest level
# whose samples stand at most LEVEL_TEXEL_PX pixels apart at the node's nearest point: the frame
# reads what the screen shows, not the whole map (an 8193² map's 4097² field is 268 MB, and
# reading it row after row was most of its frame's shadow cost). Two pixels read less again but
# shadow what the ray caster lights (tests/systems/test_heightfield_shadows.py).
LEVEL_MIN_SAMPLES = 64
LEVEL_TEXEL_PX = 1.0
# The field's summary (ShadowField.summary): the min and max of each channel over tiles of this
# many cells a side, from which a whole chunk of the mesh is found lit or hidden throughout
# (ShadowField.classify) and drawn without a lookup per pixel.
SUMMARY_TILE = 8
MIXED = np.float32(-1.0)  # a chunk whose pixels look their light up one by one
BIG = np.float32(1e30)  # the clearance where nothing lies upstream (finite, so it interpolates)
# The light's angular radius in degrees for render.shadow_filter none, pcf3 and pcf5 (the sun's
# own is 0.27°; a wider disk stands for haze and scattered light).
SOFT_DEGREES = (0.0, 1.5, 3.0)


@kernel
def sweep_kernel(y, r0, dr_k, dr_j, c0, dc_k, dc_j, n_k, n_j, shift, frac, drop, side, cross, m_prev, m_cur, out):
    """The clearance ``out`` of every sample of ``y`` (both (R, C) float32, world units).

    Steps k = 0 … n_k - 1 run away from the light along its dominant axis, positions
    j = 0 … n_j - 1 across it; sample (k, j) is ``y[r0 + k dr_k + j dr_j, c0 + k dc_k + j dc_j]``.
    The upstream point of (k, j) is (k - 1, j + shift + frac), 0 <= frac < 1, ``drop`` lower
    along the ray. When ``side`` is ±1 the ray crosses, a fraction ``cross`` of the way, the
    diagonal of its cell from (k - 1, j) to (k, j + side) (the surface has a crease there), which
    is tested too. ``m_prev`` and ``m_cur`` are (n_j,) float64 scratch.
    """
    one = 1.0 - frac
    d = 1.0 - cross  # where along the diagonal, from (k - 1, j)
    for k in range(n_k):
        for j in range(n_j):
            r = r0 + k * dr_k + j * dr_j
            c = c0 + k * dc_k + j * dc_j
            h = np.float64(y[r, c])
            j0 = j + shift
            j1 = j0 + 1 if frac > 0.0 else j0
            if k > 0 and 0 <= j0 and j1 < n_j:
                top = one * m_prev[j0] + frac * m_prev[j1] - drop
                if side != 0:  # then j + side is on the map: it lies between j and j1
                    crease = (1.0 - d) * y[r - dr_k, c - dc_k] + d * y[r + side * dr_j, c + side * dc_j]
                    top = max(top, crease - cross * drop)
                out[r, c] = np.float32(h - top)
                m_cur[j] = max(h, top)
            else:
                out[r, c] = BIG
                m_cur[j] = h
        for j in range(n_j):
            m_prev[j] = m_cur[j]


# A point light's sweep (point_sweep_kernel) steps POINT_STEP samples towards the light from each
# sample, and tests the surface at POINT_PROBES in between.
POINT_STEP = 1.5
POINT_PROBES = (0.5, 1.0)
POINT_LIMIT = 1025  # samples per side a point light's sweep takes at full resolution (it runs as the light moves)


@inline_kernel
def _cell_at(u, v, rows, cols):
    """The mesh triangle under (u, v) (column, row, on the grid): cell (r, c), upper or lower
    triangle (split along (r, c)-(r+1, c+1)) and the offsets in it."""
    r, c, fu, fv = clamped_grid_cell(u, v, rows, cols)
    return r, c, fu >= fv, fu, fv


@inline_kernel
def _on_surface(f, r, c, upper, fu, fv):
    """``f`` (R, C) on the mesh's surface at a point of :func:`_cell_at`: linear over its triangle."""
    f00 = np.float64(f[r, c])
    f11 = np.float64(f[r + 1, c + 1])
    if upper:
        f01 = np.float64(f[r, c + 1])
        return f00 + fu * (f01 - f00) + fv * (f11 - f01)
    f10 = np.float64(f[r + 1, c])
    return f00 + fv * (f10 - f00) + fu * (f11 - f10)


@inline_kernel
def _probe(y, u, v):
    """The surface ``y`` at (u, v), -1e300 off the grid."""
    if 0.0 <= u <= y.shape[1] - 1 and 0.0 <= v <= y.shape[0] - 1:
        r, c, upper, fu, fv = _cell_at(u, v, y.shape[0], y.shape[1])
        return _on_surface(y, r, c, upper, fu, fv)
    return -1e300


@inline_kernel
def _point_sample(y, r, c, pu, pv, lights, top, out):
    """One sample of :func:`point_sweep_kernel`, for each light height."""
    rows = y.shape[0]
    cols = y.shape[1]
    h = np.float64(y[r, c])
    du = pu - c
    dv = pv - r
    d = np.sqrt(du * du + dv * dv)  # (np.hypot is several times slower)
    for k in range(lights.shape[0]):
        out[k, r, c] = BIG
        top[k, r, c] = h
    if d <= POINT_STEP:
        return
    inv_d = 1.0 / d
    t = POINT_STEP * inv_d
    u = c + du * t
    v = r + dv * t
    stepped = 0.0 <= u <= cols - 1 and 0.0 <= v <= rows - 1
    if stepped:
        sr, sc, s_up, sfu, sfv = _cell_at(u, v, rows, cols)
    else:
        sr, sc, s_up, sfu, sfv = 0, 0, True, 0.0, 0.0
    # the terrain at the probes, the same for every light height
    t0 = POINT_PROBES[0] * inv_d
    g0 = _probe(y, c + du * t0, r + dv * t0)
    t1 = POINT_PROBES[1] * inv_d
    g1 = _probe(y, c + du * t1, r + dv * t1)
    a = 1.0 / (1.0 - t)  # shared by the light heights
    a0 = 1.0 / (1.0 - t0)
    a1 = 1.0 / (1.0 - t1)
    for k in range(lights.shape[0]):
        py = lights[k]
        shadow = -1e300
        if stepped:
            shadow = (_on_surface(top[k], sr, sc, s_up, sfu, sfv) - t * py) * a
        if g0 > -1e299:
            shadow = max(shadow, (g0 - t0 * py) * a0)
        if g1 > -1e299:
            shadow = max(shadow, (g1 - t1 * py) * a1)
        if shadow > -1e299:
            out[k, r, c] = np.float32(min(max(h - shadow, -1e30), 1e30))
            top[k, r, c] = max(h, shadow)


@parallel_kernel
def point_sweep_kernel(y, pu, pv, lights, top, out):
    """The clearance ``out[k]`` ((L, R, C) float32) of every sample of ``y`` ((R, C) float32
    world heights) below a point light at grid position (pu, pv) (column, row) and height
    ``lights[k]`` ((L,) float64: one height, or a ball's bottom and top for soft edges).

    The ray from sample q towards the light reaches, POINT_STEP samples on, a fraction t of the
    way; a point at q of height h sees the light past there when h + t (py - h) >= M there, with
    M = max(y, S) the highest of the surface and of the shadow over it:

        S(q) = max((M(q') - t py) / (1 - t), the same for y at POINT_PROBES)     C(q) = y(q) - S(q)

    ``top`` (L, R, C) float64 scratch holds M. The samples go in order of their largest axis
    distance to the light, K = max(|c - pu|, |r - pv|): the step lands at K (1 - POINT_STEP / d)
    <= K - POINT_STEP / sqrt(2), so the corners of its cell (less than a sample further in each
    axis) were all done before — and the order is whole rows (the samples of a row within K of
    the light's column, K the row's distance) and columns (the rest), not a sort. Samples within
    POINT_STEP of the light, and rays that leave the map before the step, are open (BIG)."""
    rows = y.shape[0]
    cols = y.shape[1]
    # the next row (column) on each side of the light: at or before it (lo), after it (hi)
    r_lo = min(max(np.int64(np.floor(pv)), -1), rows - 1)
    r_hi = r_lo + 1
    c_lo = min(max(np.int64(np.floor(pu)), -1), cols - 1)
    c_hi = c_lo + 1
    while True:
        # the nearest row and column not done yet, and their distances
        r, kr = -1, np.inf
        if r_lo >= 0 and (r_hi >= rows or pv - r_lo <= r_hi - pv):
            r, kr = r_lo, pv - r_lo
        elif r_hi < rows:
            r, kr = r_hi, r_hi - pv
        c, kc = -1, np.inf
        if c_lo >= 0 and (c_hi >= cols or pu - c_lo <= c_hi - pu):
            c, kc = c_lo, pu - c_lo
        elif c_hi < cols:
            c, kc = c_hi, c_hi - pu
        if r < 0 and c < 0:
            break
        if r >= 0 and kr <= kc:  # a row: its samples with |col - pu| <= kr
            c0 = max(np.int64(np.ceil(pu - kr)), 0)
            c1 = min(np.int64(np.floor(pu + kr)), cols - 1)
            for cc in prange(c0, c1 + 1):  # one row's samples depend only on nearer ones
                _point_sample(y, r, cc, pu, pv, lights, top, out)
            if r == r_lo:
                r_lo -= 1
            else:
                r_hi += 1
        else:  # a column: its samples with |row - pv| < kc
            r0 = max(np.int64(np.floor(pv - kc)), 0)
            r1 = min(np.int64(np.ceil(pv + kc)), rows - 1)
            for rr in prange(r0, r1 + 1):
                if abs(rr - pv) < kc:
                    _point_sample(y, rr, c, pu, pv, lights, top, out)
            if c == c_lo:
                c_lo -= 1
            else:
                c_hi += 1


def drawn_surface(h: np.ndarray, divisor: float, water: float, max_height: float) -> np.ndarray:
    """World heights of the drawn surface: ``h / divisor`` (in float64, then float32), not below
    ``water`` (< 0: none), times ``max_height``; (R, C) float32. By numpy, in blocks of rows
    (a swept grid is at most FIELD_LIMIT a side: under 0.1 s, and a first launch compiles no
    kernel for it)."""
    out = np.empty(h.shape, np.float32)
    rows = max(1, (1 << 20) // max(h.shape[1], 1))
    for r in range(0, h.shape[0], rows):
        x = (np.asarray(h[r:r + rows], np.float64) / divisor).astype(np.float32)
        if water >= 0.0:
            np.maximum(x, np.float32(water), out=x)
        np.multiply(x, np.float32(max_height), out=out[r:r + rows])
    return out


@parallel_kernel
def facing_kernel(y, spacing, lx, ly, lz, point, cells):
    """Whether each cell's upper (r, c)(r, c+1)(r+1, c+1) and lower (r, c)(r+1, c)(r+1, c+1)
    triangle faces the light or not (N·L <= 0), into ``cells[..., 1]`` (1 for the upper, plus 2
    for the lower; (R, C, 2) float32, or a bigger atlas whose top left it fills), for the
    main pass's hard edges: a light towards ``(lx, ly, lz)``, or with ``point`` a light at world
    position ``(lx, ly, lz)`` (L from each triangle's centroid)."""
    rows, cols = y.shape
    inv = 1.0 / spacing
    third = 1.0 / 3.0
    old = chunk_size(row_chunk(rows))  # rows go to whichever thread is free
    for r in prange(rows):
        for c in range(cols):
            up = np.float32(1.0)
            lo = np.float32(1.0)
            if r + 1 < rows and c + 1 < cols:
                y00 = np.float64(y[r, c])
                y01 = np.float64(y[r, c + 1])
                y10 = np.float64(y[r + 1, c])
                y11 = np.float64(y[r + 1, c + 1])
                ax, ay, az = lx, ly, lz
                bx, by, bz = lx, ly, lz
                if point:
                    ax = lx - (c + 2.0 * third) * spacing
                    ay = ly - (y00 + y01 + y11) * third
                    az = lz - (r + third) * spacing
                    bx = lx - (c + third) * spacing
                    by = ly - (y00 + y10 + y11) * third
                    bz = lz - (r + 2.0 * third) * spacing
                # N ∝ (-gx, 1, -gz)
                gx = (y01 - y00) * inv
                gz = (y11 - y01) * inv
                up = np.float32(1.0) if ay - gx * ax - gz * az > 0.0 else np.float32(0.0)
                gz = (y10 - y00) * inv
                gx = (y11 - y10) * inv
                lo = np.float32(1.0) if by - gx * bx - gz * bz > 0.0 else np.float32(0.0)
            cells[r, c, 1] = up + np.float32(2.0) * lo
    chunk_size(old)


@parallel_kernel
def levels_kernel(cells, rects, hard):
    """Fill the coarse levels of a field's atlas ``cells`` from its level 0 (see
    :func:`field_atlas`): level L's sample (i, j) is level 0's (i 2^L, j 2^L), its clearances
    copied (exact there: the sweep saw every sample between). With ``hard`` edges a coarse
    cell's triangles face away from the light (0) only where all four cells under it, one level
    finer, face away on both triangles: a point of a coarse cell lies on finer faces turned
    towards the light as often as not, and hiding it would be acne. Then every level's border
    of one sample, repeating its edge, so a point on a level's last row or column reads no
    other level's samples."""
    both = np.float32(3.0)  # both triangles face the light (see facing_kernel)
    zero = np.float32(0.0)
    for level in range(1, rects.shape[0]):
        r0, c0, n_r, n_c = rects[level, 0], rects[level, 1], rects[level, 2], rects[level, 3]
        f_r0, f_c0, f_r, f_c = rects[level - 1, 0], rects[level - 1, 1], rects[level - 1, 2], rects[level - 1, 3]
        step = 1 << level
        old = chunk_size(row_chunk(n_r))
        for i in prange(n_r):
            for j in range(n_c):
                cells[r0 + i, c0 + j, 0] = cells[i * step, j * step, 0]
                if not hard:
                    cells[r0 + i, c0 + j, 1] = cells[i * step, j * step, 1]
                    continue
                faces = both
                if i + 1 < n_r and j + 1 < n_c:
                    faces = zero
                    for a in range(2):
                        for b in range(2):
                            fi = 2 * i + a
                            fj = 2 * j + b
                            if fi + 1 < f_r and fj + 1 < f_c and cells[f_r0 + fi, f_c0 + fj, 1] > zero:
                                faces = both
                cells[r0 + i, c0 + j, 1] = faces
        chunk_size(old)
    for level in range(rects.shape[0]):
        r0, c0, n_r, n_c = rects[level, 0], rects[level, 1], rects[level, 2], rects[level, 3]
        last_r = r0 + n_r - 1
        last_c = c0 + n_c - 1
        for j in range(c0 - 1 if c0 > 0 else c0, last_c + 2):
            src = min(max(j, c0), last_c)
            for ch in range(2):
                if r0 > 0:
                    cells[r0 - 1, j, ch] = cells[r0, src, ch]
                cells[last_r + 1, j, ch] = cells[last_r, src, ch]
        for i in range(r0, last_r + 1):
            for ch in range(2):
                if c0 > 0:
                    cells[i, c0 - 1, ch] = cells[i, c0, ch]
                cells[i, last_c + 1, ch] = cells[i, last_c, ch]


def field_levels(shape: tuple[int, int]) -> int:
    """How many levels a field's atlas holds: level 0 and halvings while the shorter side keeps
    at least LEVEL_MIN_SAMPLES samples."""
    n = 1
    while (min(shape) - 1) >> n >= LEVEL_MIN_SAMPLES:
        n += 1
    return n


def field_atlas(shape: tuple[int, int], levels: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Where each level of a field lies in its atlas, (levels, 4) int64 rows of (first row,
    first column, rows, columns), and the atlas's (rows, columns). Level 0 is at the top left
    exactly as a single field (one level) is; the coarser ones, level L's sample (i, j) at level
    0's (i 2^L, j 2^L), stand in a column to its right, each with a border of one sample."""
    rows, cols = shape
    rects = np.zeros((levels, 4), np.int64)
    rects[0] = (0, 0, rows, cols)
    if levels == 1:
        return rects, (rows, cols)
    r = 1
    for level in range(1, levels):
        n_r, n_c = ((rows - 1) >> level) + 1, ((cols - 1) >> level) + 1
        rects[level] = (r, cols + 2, n_r, n_c)
        r += n_r + 2
    return rects, (max(rows + 1, r - 1), cols + 2 + int(rects[1, 3]) + 1)


def field_step(shape: tuple[int, int], limit: int = FIELD_LIMIT) -> int:
    """The sample step of a swept grid: 1 up to ``limit`` samples a side, else the power of two
    that brings the larger side within it."""
    k = 1
    while (max(shape) - 1) // k + 1 > limit:
        k *= 2
    return k


def sweep_plan(shape: tuple[int, int], spacing: float, to_light: np.ndarray) -> tuple | None:
    """The sweep's arguments for a grid of ``shape`` samples ``spacing`` apart and a light towards
    ``to_light`` (r0, dr_k, dr_j, c0, dc_k, dc_j, n_k, n_j, shift, frac, drop, side, cross);
    None for a light straight above."""
    rows, cols = shape
    lx, ly, lz = (float(v) for v in to_light)
    horizontal = math.hypot(lx, lz)
    if horizontal < 1e-9 * max(abs(ly), 1e-30):
        return None
    if abs(lz) >= abs(lx):  # steps along rows; the light is upstream at smaller rows when lz < 0
        n_k, n_j = rows, cols
        r0, dr_k, dr_j = (0, 1, 0) if lz < 0 else (rows - 1, -1, 0)
        c0, dc_k, dc_j = 0, 0, 1
        across = lx / abs(lz)  # columns moved per row towards the light
        diagonal = dr_k  # the mesh's diagonals (+1 row, +1 column) run along (k, j) = (diagonal, 1)
    else:
        n_k, n_j = cols, rows
        c0, dc_k, dc_j = (0, 1, 0) if lx < 0 else (cols - 1, -1, 0)
        r0, dr_k, dr_j = 0, 0, 1
        across = lz / abs(lx)
        diagonal = dc_k
    shift = math.floor(across)
    frac = across - shift
    drop = spacing * math.sqrt(1.0 + across * across) * (ly / horizontal)
    # A step upstream, (k, j) -> (k - 1, j + across), crosses a diagonal of its cell when it
    # leans the way the diagonals do not: at 1 / (1 + |across|) of the way.
    side = 0
    if across != 0.0 and (across > 0) == (diagonal > 0):
        side = 1 if across > 0 else -1
    cross = 1.0 / (1.0 + abs(across))
    return r0, dr_k, dr_j, c0, dc_k, dc_j, n_k, n_j, shift, frac, drop, side, cross


def clearance(y: np.ndarray, spacing: float, to_light: np.ndarray, out: np.ndarray | None = None,
              scratch: np.ndarray | None = None) -> np.ndarray:
    """Every sample's clearance below the light (world units, >= 0 lit; ``BIG`` where nothing
    stands between it and the light).

    Parameters
    ----------
    y : (R, C) float32, surface heights (world units) of samples ``spacing`` apart
    to_light : (3,) unit vector towards the light
    out : (R, C) float32, reused when given; scratch : (2, n) float64 with n at least the
        longer side, reused when given
    """
    y = np.ascontiguousarray(y, np.float32)
    if out is None:
        out = np.empty(y.shape, np.float32)
    plan = sweep_plan(y.shape, spacing, to_light)
    if plan is None:
        out.fill(BIG)  # the light straight above: no point of a heightfield hides another
        return out
    if scratch is None:
        scratch = np.empty((2, max(y.shape)), np.float64)
    sweep_kernel(y, *plan, scratch[0], scratch[1], out)
    return out


def tilted(to_light: np.ndarray, degrees: float) -> np.ndarray:
    """``to_light`` raised by ``degrees`` of elevation (lowered when negative), same azimuth."""
    lx, ly, lz = (float(v) for v in to_light)
    horizontal = math.hypot(lx, lz)
    e = math.atan2(ly, horizontal) + math.radians(degrees)
    if horizontal == 0.0:
        return np.array([math.cos(e), math.sin(e), 0.0])
    return np.array([math.cos(e) * lx / horizontal, math.sin(e), math.cos(e) * lz / horizontal])


@dataclass
class ShadowField:
    """A light's heightfield shadows (the light entity's ``shadow`` component when
    ``render.shadow_method`` is heightfield, directional or point): what the main pass tests
    against.

    ``depth`` is scratch for a sweep's clearance; ``block`` what the raster tests, (R, C, 2)
    float32: the clearance (under the light's disk's bottom edge), and the clearance under the
    disk's top edge (soft edges) or which of each cell's two triangles face the light (hard)
    (:func:`~relief.systems.raster.kernels.field_factor`); ``receiver_tex`` each drawn vertex's
    (column, row, 0, 1) on the grid. With ``levels`` > 1 (the level of detail) ``block`` is an
    atlas of the field and its coarser levels (:func:`field_atlas`, ``rects``), and
    :meth:`place` puts each group of vertices (a node) on the level it is given.
    """

    step: int  # the swept grid takes every step-th sample
    spacing: float  # world units between swept samples
    surface: np.ndarray  # (R, C) float32 world heights swept
    depth: np.ndarray  # (R, C) float32 scratch
    disk_degrees: float = 0.0  # the light's angular radius (0: hard edges)
    receiver_tex: np.ndarray | None = None
    passes: int = 0
    affine: bool = True
    block: np.ndarray | None = None
    field: bool = True
    source: object = None  # the heightmap the surface was taken from
    point: bool = False  # swept for a point light (a grid of at most POINT_LIMIT a side)
    _scratch: np.ndarray | None = None
    _top: np.ndarray | None = None  # a point light's sweep scratch (see point_sweep_kernel)
    _clear: np.ndarray | None = None  # and its clearances, (L, R, C)
    pyramid: bool = False  # asked for the coarser levels (the level of detail)
    levels: int = 1  # the atlas's levels (1: ``block`` is the field alone)
    placed_levels: np.ndarray | None = None  # the group levels of the last place()
    rects: np.ndarray | None = None  # (levels, 4) int64, see field_atlas
    summary: np.ndarray | None = None  # (TR, TC, 4) float32, see summary_kernel
    chunk_light: np.ndarray | None = None  # (K,) float32 per chunk of the mesh last placed, see classify
    _classified: tuple = ()  # that mesh and revision

    @classmethod
    def of_heightmap(cls, h, cell_size: float, max_height: float, water: float | None,
                     point: bool = False, pyramid: bool = False) -> ShadowField:
        """The swept surface of heightmap ``h`` (an array, a memory-mapped or a streamed map:
        anything that slices ``h[::k, ::k]``), water flattened as the mesh draws it; for a point
        light (``point``) at most POINT_LIMIT samples a side, since its sweep runs whenever the
        light moves. With ``pyramid`` (the level of detail) the field keeps its coarser levels
        too."""
        step = field_step(h.shape, POINT_LIMIT if point else FIELD_LIMIT)
        if hasattr(h, "raw"):  # a memory-mapped file: its own samples, divided in the kernel
            samples, divisor = np.ascontiguousarray(h.raw[::step, ::step]), float(h.divisor)
        else:
            samples, divisor = np.ascontiguousarray(h[::step, ::step], np.float32), 1.0
        surface = drawn_surface(samples, divisor, -1.0 if water is None else float(water), float(max_height))
        levels = field_levels(samples.shape) if pyramid else 1
        rects, atlas = field_atlas(samples.shape, levels)
        return cls(step, cell_size * step, surface, np.empty(samples.shape, np.float32),
                   block=np.zeros((*atlas, 2), np.float32), source=h, point=point,
                   _scratch=np.empty((2, max(samples.shape)), np.float64), pyramid=pyramid, levels=levels,
                   rects=rects)

    @property
    def cells(self) -> np.ndarray:
        """The field itself (level 0), (R, C, 2): a view of ``block``."""
        rows, cols = self.surface.shape
        return self.block[:rows, :cols]

    def light(self, to_light: np.ndarray, soft: int) -> None:
        """Sweep for a light towards ``to_light``; ``soft`` (the PCF radius 0, 1, 2) picks the
        light's angular radius from SOFT_DEGREES: the clearances under the disk's bottom and top
        edge then fill ``block[..., 0]`` and ``block[..., 1]``; hard edges fill ``block[..., 0]``
        and the faces' facing."""
        radius = SOFT_DEGREES[soft]
        lx, ly, lz = (float(v) for v in to_light)
        if radius == 0.0:
            clearance(self.surface, self.spacing, to_light, self.depth, self._scratch)
            self.cells[..., 0] = self.depth
            facing_kernel(self.surface, float(self.spacing), lx, ly, lz, False, self.block)
        else:
            for channel, degrees in ((0, -radius), (1, radius)):
                clearance(self.surface, self.spacing, tilted(to_light, degrees), self.depth, self._scratch)
                self.cells[..., channel] = self.depth
        self.disk_degrees = radius
        self._finish_sweep()
        self.passes += 1

    def _finish_sweep(self) -> None:
        """After a sweep: the atlas's coarser levels, the :attr:`summary` of it all, and the
        chunks' light to be found again."""
        if self.levels > 1:
            levels_kernel(self.block, self.rects, self.disk_degrees == 0.0)
        rows, cols = self.block.shape[:2]
        shape = (-(-rows // SUMMARY_TILE), -(-cols // SUMMARY_TILE), 4)
        if self.summary is None or self.summary.shape != shape:
            self.summary = np.empty(shape, np.float32)
        summary_kernel(self.block, SUMMARY_TILE, self.summary)
        self._classified = ()  # the chunks' light is the last sweep's no more

    def light_point(self, position: np.ndarray, soft: int) -> None:
        """Sweep for a point light at world ``position``: each sample stepping towards it, in
        order of its axis distance to it (:func:`point_sweep_kernel`). Soft edges (``soft`` as in
        :meth:`light`) take the light as a ball whose radius subtends SOFT_DEGREES from the
        map's middle: the clearances below it lowered and raised by that radius fill
        ``block[..., 0]`` and ``block[..., 1]``."""
        rows, cols = self.surface.shape
        pu, pv, py = float(position[0]) / self.spacing, float(position[2]) / self.spacing, float(position[1])
        radius = SOFT_DEGREES[soft]
        if radius == 0.0:
            lights = np.array([py])
        else:
            middle = np.array([(cols - 1) / 2 * self.spacing, float(self.surface.mean()), (rows - 1) / 2 * self.spacing])
            ball = float(np.linalg.norm(np.asarray(position, np.float64) - middle)) * math.tan(math.radians(radius))
            lights = np.array([py - ball, py + ball])
        if self._top is None or self._top.shape[0] != len(lights):
            self._top = np.empty((len(lights), rows, cols), np.float64)
            self._clear = np.empty((len(lights), rows, cols), np.float32)
        point_sweep_kernel(self.surface, pu, pv, lights, self._top, self._clear)
        self.cells[..., 0] = self._clear[0]
        if radius == 0.0:
            facing_kernel(self.surface, float(self.spacing), float(position[0]), py, float(position[2]), True,
                          self.block)
        else:
            self.cells[..., 1] = self._clear[1]
        self.disk_degrees = radius
        self._finish_sweep()
        self.passes += 1

    def place(self, world_pos: np.ndarray, ranges: np.ndarray, group: int = 0,
              group_level: np.ndarray | None = None) -> None:
        """The position on the swept grid (column, row) of each vertex in ``ranges`` (the drawn
        ones), for the per-pixel test; with ``group_level``, vertex i's on the atlas's level
        ``group_level[i // group]`` (a node's vertices all on one level)."""
        n = len(world_pos)
        if self.receiver_tex is None or len(self.receiver_tex) != n:
            self.receiver_tex = np.zeros((n, 4), np.float32)
            self.receiver_tex[:, 3] = 1.0
        self.placed_levels = None if group_level is None else group_level.copy()
        if group_level is None or self.levels == 1:
            place_kernel(ranges, world_pos, np.float32(1.0 / self.spacing), self.receiver_tex)
        else:
            place_levels_kernel(ranges, world_pos, np.float32(1.0 / self.spacing), group,
                                np.ascontiguousarray(group_level, np.int64), self.rects, self.receiver_tex)

    def node_levels(self, lo: np.ndarray, hi: np.ndarray, eye: np.ndarray, pixel: float) -> np.ndarray:
        """The level each box (``lo``, ``hi``: (K, 3) corners) reads: the coarsest whose samples
        stand at most LEVEL_TEXEL_PX pixels apart at the box's nearest point, ``pixel`` being a
        pixel's size per unit of distance (level 0 for a box the eye is in)."""
        eye = np.asarray(eye, np.float64)
        gap = np.maximum(np.maximum(lo - eye, 0.0), eye - hi)
        reach = np.sqrt((gap * gap).sum(axis=1)) * (pixel * LEVEL_TEXEL_PX) / self.spacing  # in level-0 samples
        level = np.floor(np.log2(np.maximum(reach, 1.0)))
        return np.clip(level, 0, self.levels - 1).astype(np.int64)

    def classify(self, mesh, group_level: np.ndarray | None = None) -> None:
        """Each chunk of ``mesh`` lit throughout (1), hidden throughout (0) or neither (MIXED),
        as its vertices were last placed (:meth:`place`, with the same ``group_level``): the
        raster draws the first two without a lookup per pixel (the lookups into a big map's
        field, scattered over hundreds of megabytes, were a fifth of an 8193² flight's frame).
        Found from the :attr:`summary` tiles under the chunk's box, one cell wider on every side
        than any pixel of it can read: a chunk is lit only where every lookup would return 1,
        and hidden only where every one would return 0 (:func:`field_factor`)."""
        n = len(mesh.chunk_start)
        if self.chunk_light is None or len(self.chunk_light) != n:
            self.chunk_light = np.empty(n, np.float32)
        levels = np.zeros(n, np.int64) if group_level is None or self.levels == 1 else group_level
        chunk_light_kernel(mesh.chunk_min, mesh.chunk_max, mesh.chunk_start, mesh.chunk_end,
                           np.ascontiguousarray(levels, np.int64), np.float32(1.0 / self.spacing), self.rects,
                           self.summary, SUMMARY_TILE, self.disk_degrees == 0.0, self.block.shape[0],
                           self.block.shape[1], self.chunk_light)
        self._classified = (mesh, mesh.revision)

    def chunk_light_for(self, mesh) -> np.ndarray | None:
        """:attr:`chunk_light` if it was found for ``mesh`` as it is now and since the last
        sweep, else None (every pixel looks its light up)."""
        if self._classified and self._classified[0] is mesh and self._classified[1] == mesh.revision:
            return self.chunk_light
        return None


@parallel_kernel
def place_kernel(ranges, world_pos, inv_spacing, out):
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        for i in range(ranges[s, 0], ranges[s, 1]):
            out[i, 0] = world_pos[i, 0] * inv_spacing
            out[i, 1] = world_pos[i, 2] * inv_spacing
    chunk_size(old)


@parallel_kernel
def place_levels_kernel(ranges, world_pos, inv_spacing, group, group_level, rects, out):
    """:func:`place_kernel` on an atlas: vertex i on level ``group_level[i // group]`` (clamped
    to the level's last sample, which for a side not 2^k + 1 samples long stops short of the
    map's edge)."""
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        _place_levels_span(ranges[s, 0], ranges[s, 1], world_pos, inv_spacing, group, group_level, rects, out)
    chunk_size(old)


@vector_kernel
def _place_levels_span(start, end, world_pos, inv_spacing, group, group_level, rects, out):
    """Vertices ``start`` to ``end - 1`` of :func:`place_levels_kernel`, a node's run at a time:
    one level, one scale and one offset per run, a loop over plain rows (views from the run's
    start, flattened) that vectorises."""
    i = start
    while i < end:
        node = i // group
        stop = min(end, (node + 1) * group)
        level = group_level[node]
        pos = world_pos[i:stop].reshape(-1)
        tex = out[i:stop].reshape(-1)
        if level == 0:
            for k in range(stop - i):
                tex[4 * k] = pos[3 * k] * inv_spacing
                tex[4 * k + 1] = pos[3 * k + 2] * inv_spacing
        else:
            scale = inv_spacing / np.float32(1 << level)
            last_u = np.float32(rects[level, 3] - 1)
            last_v = np.float32(rects[level, 2] - 1)
            u0 = np.float32(rects[level, 1])
            v0 = np.float32(rects[level, 0])
            for k in range(stop - i):
                tex[4 * k] = min(pos[3 * k] * scale, last_u) + u0
                tex[4 * k + 1] = min(pos[3 * k + 2] * scale, last_v) + v0
        i = stop


@kernel
def summary_kernel(block, tile, out):
    """Over each tile of ``tile`` x ``tile`` cells of ``block`` (R, C, 2) float32, and the
    samples one row and one column past it that its cells read too: the min and max of channel
    0, then of channel 1, into ``out`` (ceil(R / tile), ceil(C / tile), 4) float32. Serial, as
    the sweep before it is (a twentieth of its time)."""
    rows = block.shape[0]
    cols = block.shape[1]
    for a in range(out.shape[0]):
        r_lo = a * tile
        r_hi = min(r_lo + tile, rows - 1)
        for b in range(out.shape[1]):
            c_lo = b * tile
            c_hi = min(c_lo + tile, cols - 1)
            lo0 = block[r_lo, c_lo, 0]
            hi0 = lo0
            lo1 = block[r_lo, c_lo, 1]
            hi1 = lo1
            for r in range(r_lo, r_hi + 1):
                for c in range(c_lo, c_hi + 1):
                    x = block[r, c, 0]
                    y = block[r, c, 1]
                    lo0 = min(lo0, x)
                    hi0 = max(hi0, x)
                    lo1 = min(lo1, y)
                    hi1 = max(hi1, y)
            out[a, b, 0] = lo0
            out[a, b, 1] = hi0
            out[a, b, 2] = lo1
            out[a, b, 3] = hi1


@kernel
def chunk_light_kernel(chunk_min, chunk_max, chunk_start, chunk_end, group_level, inv_spacing, rects, summary, tile,
                       hard, rows, cols, out):
    """Each chunk's light (see ShadowField.classify) into ``out`` (K,) float32: 1 lit, 0 hidden,
    MIXED. The chunk's (x, z) box goes onto its level as :func:`place_levels_kernel` puts its
    vertices (level 0 clamped too: within the margin), widened by a cell each way and clamped
    as :func:`field_factor` clamps; with ``hard`` edges a lit chunk needs every cell's two
    triangles facing the light (channel 1: 3)."""
    for k in range(chunk_min.shape[0]):
        out[k] = MIXED
        level = group_level[k]
        scale = inv_spacing / np.float32(1 << level)
        last_r = np.float32(rects[level, 2] - 1)
        last_c = np.float32(rects[level, 3] - 1)
        u0 = min(chunk_min[k, 0] * scale, last_c)
        u1 = min(chunk_max[k, 0] * scale, last_c)
        v0 = min(chunk_min[k, 2] * scale, last_r)
        v1 = min(chunk_max[k, 2] * scale, last_r)
        if chunk_end[k] <= chunk_start[k] or not (u0 > -1e9 and v0 > -1e9 and u1 >= u0 and v1 >= v0):
            continue  # nothing drawn, or not a box (a slot never built): leave it to the pixels
        # a cell's margin (truncation is the floor here: below 0 the clamp takes over)
        c0 = min(max(np.int64(u0) - 1 + rects[level, 1], 0), cols - 2) // tile
        c1 = min(np.int64(u1) + 1 + rects[level, 1], cols - 2) // tile
        r0 = min(max(np.int64(v0) - 1 + rects[level, 0], 0), rows - 2) // tile
        r1 = min(np.int64(v1) + 1 + rects[level, 0], rows - 2) // tile
        lo0 = lo1 = np.float32(np.inf)
        hi0 = hi1 = np.float32(-np.inf)
        for a in range(r0, r1 + 1):
            for b in range(c0, c1 + 1):
                lo0 = min(lo0, summary[a, b, 0])
                hi0 = max(hi0, summary[a, b, 1])
                lo1 = min(lo1, summary[a, b, 2])
                hi1 = max(hi1, summary[a, b, 3])
        if lo0 >= 0 and (lo1 >= 3 or not hard):
            out[k] = 1  # every lookup lit (hard: on faces turned to the light)
        elif hi0 < 0 and (hi1 <= 0 or hard):
            out[k] = 0  # every lookup hidden (soft: under the disk's top edge too)


# The sky a point sees, for ambient occlusion: elevation bands of the hemisphere (degrees) with
# their cosine-weighted shares (sin² hi - sin² lo), each probed at its middle along AO_AZIMUTHS
# directions; the band above the last is taken as open (a heightfield seldom hides it).
AO_BANDS = ((0.0, 17.5), (17.5, 35.0), (35.0, 55.0))
AO_AZIMUTHS = 8
AO_LIMIT = 1025  # samples a side swept; bigger maps take every k-th


def sky_visibility(y: np.ndarray, spacing: float) -> np.ndarray:
    """The cosine-weighted share of the sky each sample of surface ``y`` (R, C) world heights,
    ``spacing`` apart, sees past the terrain around it (1: open ground, less in valleys and
    under cliffs), (R, C) float32: the heightfield sweep's clearance towards AO_AZIMUTHS
    directions at the middle of each of AO_BANDS: a direction is seen where the clearance is
    >= 0 (as a lit point is), and fades out over one sample spacing below that."""
    y = np.ascontiguousarray(y, np.float32)
    seen = np.zeros(y.shape, np.float64)
    clear = np.empty(y.shape, np.float32)
    scratch = np.empty((2, max(y.shape)), np.float64)
    open_share = 1.0
    for lo, hi in AO_BANDS:
        share = math.sin(math.radians(hi)) ** 2 - math.sin(math.radians(lo)) ** 2
        open_share -= share
        e = math.radians(0.5 * (lo + hi))
        for k in range(AO_AZIMUTHS):
            a = 2.0 * math.pi * (k + 0.5) / AO_AZIMUTHS
            to_sky = np.array([math.cos(e) * math.cos(a), math.sin(e), math.cos(e) * math.sin(a)])
            clearance(y, spacing, to_sky, clear, scratch)
            seen += (share / AO_AZIMUTHS) * np.clip(clear / np.float32(spacing) + 1.0, 0.0, 1.0)
    return (seen + open_share).astype(np.float32)
