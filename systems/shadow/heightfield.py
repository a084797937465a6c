"""Heightfield shadows for a directional light: a horizon sweep over the terrain's samples.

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

from relief.engine.jit import kernel, parallel_kernel

FIELD_LIMIT = 4097  # samples per side swept at full resolution; bigger maps take every k-th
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


@parallel_kernel
def surface_kernel(h, divisor, water, max_height, out):
    """World heights of the drawn surface: ``h / divisor``, not below ``water`` (< 0: none),
    times ``max_height``; (R, C) float32 out."""
    for r in prange(h.shape[0]):
        for c in range(h.shape[1]):
            x = np.float32(h[r, c] / divisor)
            if water >= 0.0:
                x = max(x, np.float32(water))
            out[r, c] = x * np.float32(max_height)


@parallel_kernel
def facing_kernel(y, spacing, lx, ly, lz, cells):
    """Whether each cell's upper (r, c)(r, c+1)(r+1, c+1) and lower (r, c)(r+1, c)(r+1, c+1)
    triangle faces the light ``(lx, ly, lz)`` (1) or not (0: N·L <= 0), into ``cells[..., 1]``
    and ``cells[..., 2]`` ((R, C, 4) float32), for the main pass's hard edges."""
    rows, cols = y.shape
    inv = 1.0 / spacing
    for r in prange(rows):
        for c in range(cols):
            up = np.float32(1.0)
            lo = np.float32(1.0)
            if r + 1 < rows and c + 1 < cols:
                y00 = np.float64(y[r, c])
                y11 = np.float64(y[r + 1, c + 1])
                # N ∝ (-gx, 1, -gz)
                gx = (y[r, c + 1] - y00) * inv
                gz = (y11 - y[r, c + 1]) * inv
                up = np.float32(1.0) if ly - gx * lx - gz * lz > 0.0 else np.float32(0.0)
                gz = (y[r + 1, c] - y00) * inv
                gx = (y11 - y[r + 1, c]) * inv
                lo = np.float32(1.0) if ly - gx * lx - gz * lz > 0.0 else np.float32(0.0)
            cells[r, c, 1] = up
            cells[r, c, 2] = lo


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
    """A directional light's heightfield shadows (the light entity's ``shadow`` component
    when ``render.shadow_method`` is heightfield): what the main pass tests against.

    ``depth`` is scratch for a sweep's clearance; ``block`` what the raster tests, (R, C, 4)
    float32: the clearance (under the light's disk's bottom edge), each cell's two triangles'
    facing (hard edges only), and the clearance under the disk's top edge (soft edges only)
    (:func:`~relief.systems.raster.kernels.field_factor`); ``receiver_tex`` each drawn vertex's
    (column, row, 0, 1) on the grid.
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
    _scratch: np.ndarray | None = None

    @classmethod
    def of_heightmap(cls, h, cell_size: float, max_height: float, water: float | None) -> ShadowField:
        """The swept surface of heightmap ``h`` (an array, a memory-mapped or a streamed map:
        anything that slices ``h[::k, ::k]``), water flattened as the mesh draws it."""
        step = field_step(h.shape)
        if hasattr(h, "raw"):  # a memory-mapped file: its own samples, divided in the kernel
            samples, divisor = np.ascontiguousarray(h.raw[::step, ::step]), float(h.divisor)
        else:
            samples, divisor = np.ascontiguousarray(h[::step, ::step], np.float32), 1.0
        surface = np.empty(samples.shape, np.float32)
        surface_kernel(samples, divisor, -1.0 if water is None else float(water), float(max_height), surface)
        return cls(step, cell_size * step, surface, np.empty(samples.shape, np.float32),
                   block=np.empty((*samples.shape, 4), np.float32), source=h,
                   _scratch=np.empty((2, max(samples.shape)), np.float64))

    def light(self, to_light: np.ndarray, soft: int) -> None:
        """Sweep for a light towards ``to_light``; ``soft`` (the PCF radius 0, 1, 2) picks the
        light's angular radius from SOFT_DEGREES: the clearances under the disk's bottom and top
        edge then fill ``block[..., 0]`` and ``block[..., 3]``; hard edges fill ``block[..., 0]``
        and the faces' facing."""
        radius = SOFT_DEGREES[soft]
        if radius == 0.0:
            clearance(self.surface, self.spacing, to_light, self.depth, self._scratch)
            self.block[..., 0] = self.depth
            lx, ly, lz = (float(v) for v in to_light)
            facing_kernel(self.surface, float(self.spacing), lx, ly, lz, self.block)
        else:
            for channel, degrees in ((0, -radius), (3, radius)):
                clearance(self.surface, self.spacing, tilted(to_light, degrees), self.depth, self._scratch)
                self.block[..., channel] = self.depth
        self.disk_degrees = radius
        self.passes += 1

    def place(self, world_pos: np.ndarray, ranges: np.ndarray) -> None:
        """The position on the swept grid (column, row) of each vertex in ``ranges`` (the drawn
        ones), for the per-pixel test."""
        n = len(world_pos)
        if self.receiver_tex is None or len(self.receiver_tex) != n:
            self.receiver_tex = np.zeros((n, 4), np.float32)
            self.receiver_tex[:, 3] = 1.0
        place_kernel(ranges, world_pos, np.float32(1.0 / self.spacing), self.receiver_tex)


@parallel_kernel
def place_kernel(ranges, world_pos, inv_spacing, out):
    for s in prange(ranges.shape[0]):
        for i in range(ranges[s, 0], ranges[s, 1]):
            out[i, 0] = world_pos[i, 0] * inv_spacing
            out[i, 1] = world_pos[i, 2] * inv_spacing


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
