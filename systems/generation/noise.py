"""Gradient (Perlin) noise and fractal Brownian motion, in numba.

Lattice gradients come from an integer hash of (cell x, cell y, octave seed), not from a
256-entry permutation table, so the noise never repeats however many cells the map spans. Each
gradient is one of 16 unit vectors evenly spread over the circle; the fade curve is Perlin's
quintic ``6t^5 - 15t^4 + 10t^3``. A single octave lies in ``[-sqrt(1/2), sqrt(1/2)]``.

The same settings give bit-identical output on every run: the arithmetic is float64, rows are
computed independently (``prange`` over rows), and nothing depends on thread timing.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from relief.engine.components import BILLOW, FBM, FRACTALS
from relief.engine.jit import chunk_size, inline_kernel, parallel_kernel, row_chunk, uncounted_kernel

N_GRADIENTS = 16
_ANGLES = 2.0 * np.pi * np.arange(N_GRADIENTS) / N_GRADIENTS
GRAD_X = np.cos(_ANGLES)
GRAD_Y = np.sin(_ANGLES)
SINGLE_OCTAVE_BOUND = float(np.sqrt(0.5))

_MASK = 0xFFFFFFFF


def _avalanche(a, b, c):
    # A small avalanche hash on 32-bit lanes held in int64 (numba ints wrap at 64 bits; the
    # mask keeps every step in 32 bits so results do not depend on overflow behaviour: Python's
    # unbounded ints give the same bits).
    h = (a * 0x27D4EB2F + b * 0x165667B1 + c * 0x9E3779B1 + 0x3C6EF372) & _MASK
    h ^= h >> 15
    h = (h * 0x85EBCA77) & _MASK
    h ^= h >> 13
    h = (h * 0xC2B2AE3D) & _MASK
    h ^= h >> 16
    return h


_hash3 = inline_kernel(_avalanche)  # the kernels' lattice hash


def hash_u32(a: int, b: int, c: int) -> int:
    """The lattice hash, for Python callers (octave seeds and offsets): the kernels' own
    function run as Python, so a first launch does not compile it on its own (half a second)."""
    return _avalanche(int(a), int(b), int(c))


def _fade_formula(t):
    # Perlin's quintic; Python, so that the numpy path (small maps) runs the kernels' own formula
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


_fade = inline_kernel(_fade_formula)


@inline_kernel
def _perlin(x, y, seed, gx, gy):
    return _perlin_periodic(x, y, seed, 0, gx, gy)


def _lerp_formula(fx, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, u, v):
    # The noise in a cell from its four gradients, u and v the fades of fx and fy; Python, run
    # by the kernels (_lerp_noise) and by numpy on whole maps (_fbm_numpy) alike.
    n00 = g00x * fx + g00y * fy
    n10 = g10x * (fx - 1.0) + g10y * fy
    n01 = g01x * fx + g01y * (fy - 1.0)
    n11 = g11x * (fx - 1.0) + g11y * (fy - 1.0)
    a = n00 + u * (n10 - n00)
    b = n01 + u * (n11 - n01)
    return a + v * (b - a)


_lerp_cell = inline_kernel(_lerp_formula)


@inline_kernel
def _lerp_noise(fx, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, v):
    """The interpolation of :func:`_perlin_periodic` from the cell's four gradients (``v`` is
    ``_fade(fy)``), with the same float64 operations in the same order."""
    return _lerp_cell(fx, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, _fade(fx), v)


@inline_kernel
def _lattice_gradient(ix, iy, seed, period, gx, gy):
    if period > 0:
        ix = ix % period
        iy = iy % period
    g = _hash3(ix, iy, seed) & (N_GRADIENTS - 1)
    return gx[g], gy[g]


@inline_kernel
def _perlin_periodic(x, y, seed, period, gx, gy):
    """Perlin noise whose lattice repeats every ``period`` cells in x and y (0: never)."""
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    ix = np.int64(x0)
    iy = np.int64(y0)
    g00x, g00y = _lattice_gradient(ix, iy, seed, period, gx, gy)
    g10x, g10y = _lattice_gradient(ix + 1, iy, seed, period, gx, gy)
    g01x, g01y = _lattice_gradient(ix, iy + 1, seed, period, gx, gy)
    g11x, g11y = _lattice_gradient(ix + 1, iy + 1, seed, period, gx, gy)
    return _lerp_noise(fx, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, _fade(fy))


@parallel_kernel
def _perlin_points_kernel(x, y, seed, gx, gy, out):
    for i in prange(x.shape[0]):
        out[i] = _perlin(x[i], y[i], seed, gx, gy)




@inline_kernel
def _accumulate(out, r, noise, amp, mode, inv_bound):
    """Add one octave's row of noise to row r of ``out`` by the fractal mode."""
    cols = noise.shape[0]
    if mode == FBM:
        for c in range(cols):
            out[r, c] += amp * noise[c]
    elif mode == BILLOW:
        for c in range(cols):
            out[r, c] += amp * (2.0 * abs(noise[c]) * inv_bound - 1.0)
    else:
        for c in range(cols):
            ridge = 1.0 - abs(noise[c]) * inv_bound
            out[r, c] += amp * ridge * ridge


@parallel_kernel
def _fbm_kernel(rows, cols, row0, col0, scale, freqs, amps, offx, offy, seeds, periods, mode, gx, gy, out):
    """Fractal noise over a rows x cols map whose first sample is sample (row0, col0) of the
    whole map (a tile of a world; 0, 0 for a map of its own); ``scale`` is base-octave lattice
    cells per sample.

    Octave o samples the lattice at ``freqs[o]`` times the base frequency, offset by
    (offx[o], offy[o]), repeating every ``periods[o]`` cells (0: never). ``mode`` FBM sums the
    octaves, BILLOW sums 2|n| - 1, RIDGED sums (1 - |n|)² (n scaled to [-1, 1]).

    Each row runs octave by octave. A row of an octave lies in one row of lattice cells and its
    samples run left to right through them, so the row is cut into runs of samples that share a
    cell: a run hashes its cell's gradients once (the hash is the costliest part) and its samples
    go through a branch-free loop that vectorises. The arithmetic per sample is that of
    :func:`_perlin_periodic` and each sample adds its octaves in order 0, 1, ..., so the map is
    bit-identical to evaluating the formula sample by sample.
    """
    old = chunk_size(row_chunk(rows))  # rows go to whichever thread is free
    for r in prange(rows):
        noise = np.empty(cols, np.float64)
        _fbm_row(np.int64(r), noise, cols, row0, col0, scale, freqs, amps, offx, offy, seeds, periods, mode, gx, gy, out)
    chunk_size(old)


@uncounted_kernel
def _fbm_row(r, noise, cols, row0, col0, scale, freqs, amps, offx, offy, seeds, periods, mode, gx, gy, out):
    """Row ``r`` of :func:`_fbm_kernel` (``noise``: (cols,) float64 scratch), a kernel of its
    own (:data:`relief.engine.jit.uncounted_kernel`)."""
    n_oct = freqs.shape[0]
    inv_bound = 1.0 / SINGLE_OCTAVE_BOUND
    for c in range(cols):
        out[r, c] = 0.0
    for o in range(n_oct):
        period = periods[o]
        seed = seeds[o]
        f = freqs[o] * scale
        off = offx[o]
        y = (row0 + r) * f + offy[o]
        y0 = np.floor(y)
        fy = y - y0
        iy = np.int64(y0)
        v = _fade(fy)
        # Columns are counted on the whole map here (col0 .. col0 + cols - 1).
        start = col0
        stop = col0 + cols
        last_ix = np.int64(-1) << 62
        g10x = g10y = g11x = g11y = 0.0
        while start < stop:
            x0 = np.floor(start * f + off)
            ix = np.int64(x0)
            # The run: samples start..end-1, all in cell ix (x grows with c). The estimate
            # from the division may be one off by rounding; the two loops settle it exactly.
            end = min(stop, max(start + 1, np.int64(np.ceil((x0 + 1.0 - off) / f))))
            while end > start + 1 and np.floor((end - 1) * f + off) > x0:
                end -= 1
            while end < stop and np.floor(end * f + off) == x0:
                end += 1
            if ix == last_ix + 1:  # the previous cell's right gradients are this one's left
                g00x, g00y, g01x, g01y = g10x, g10y, g11x, g11y
            else:
                g00x, g00y = _lattice_gradient(ix, iy, seed, period, gx, gy)
                g01x, g01y = _lattice_gradient(ix, iy + 1, seed, period, gx, gy)
            g10x, g10y = _lattice_gradient(ix + 1, iy, seed, period, gx, gy)
            g11x, g11y = _lattice_gradient(ix + 1, iy + 1, seed, period, gx, gy)
            last_ix = ix
            for c in range(start, end):
                x = c * f + off
                noise[c - col0] = _lerp_noise(x - x0, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, v)
            start = end
        _accumulate(out, r, noise, amps[o], mode, inv_bound)


@parallel_kernel
def _fbm_warp_kernel(rows, cols, row0, col0, scale, freqs, amps, offx, offy, seeds, periods, mode,
                     warp, warp_freq, warp_seeds, warp_period, gx, gy, out):
    """:func:`_fbm_kernel` with domain warping (a kernel of its own, so that maps without warp —
    the default — do not pay for compiling it): each sample is first displaced by ``warp`` base
    cells times a noise of ``warp_freq`` cells per base cell. Samples no longer run through the
    lattice in order, so a sample hashes its cell's gradients only when it leaves the previous
    sample's cell; the arithmetic is again that of :func:`_perlin_periodic`."""
    n_oct = freqs.shape[0]
    inv_bound = 1.0 / SINGLE_OCTAVE_BOUND
    old = chunk_size(row_chunk(rows))  # rows go to whichever thread is free
    for r in prange(rows):
        noise = np.empty(cols, np.float64)
        bx = np.empty(cols, np.float64)
        by = np.empty(cols, np.float64)
        for c in range(cols):
            x0 = (col0 + c) * scale
            y0 = (row0 + r) * scale
            wx = _perlin_periodic(x0 * warp_freq + 0.5, y0 * warp_freq + 0.5, warp_seeds[0], warp_period, gx, gy)
            wy = _perlin_periodic(x0 * warp_freq + 0.5, y0 * warp_freq + 0.5, warp_seeds[1], warp_period, gx, gy)
            bx[c] = x0 + warp * wx * inv_bound
            by[c] = y0 + warp * wy * inv_bound
            out[r, c] = 0.0
        for o in range(n_oct):
            period = periods[o]
            seed = seeds[o]
            last_ix = np.int64(-1) << 62  # no cell yet
            last_iy = last_ix
            g00x = g00y = g10x = g10y = g01x = g01y = g11x = g11y = 0.0
            for c in range(cols):
                x = bx[c] * freqs[o] + offx[o]
                y = by[c] * freqs[o] + offy[o]
                x0 = np.floor(x)
                y0 = np.floor(y)
                ix = np.int64(x0)
                iy = np.int64(y0)
                if ix != last_ix or iy != last_iy:
                    last_ix = ix
                    last_iy = iy
                    g00x, g00y = _lattice_gradient(ix, iy, seed, period, gx, gy)
                    g10x, g10y = _lattice_gradient(ix + 1, iy, seed, period, gx, gy)
                    g01x, g01y = _lattice_gradient(ix, iy + 1, seed, period, gx, gy)
                    g11x, g11y = _lattice_gradient(ix + 1, iy + 1, seed, period, gx, gy)
                fy = y - y0
                noise[c] = _lerp_noise(x - x0, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, _fade(fy))
            _accumulate(out, r, noise, amps[o], mode, inv_bound)
    chunk_size(old)


# Maps up to this many samples get their fractal noise (without warp) from numpy, the same
# values to the bit as the kernel's, in tens of milliseconds: a first launch's map then
# compiles no noise kernel (3.7 s, the longest the launching process compiled).
NUMPY_FBM = 1 << 18


def fractal_kernel(rows: int, cols: int, warp: float):
    """The kernel :func:`fractal_samples` calls for a rows x cols map (None: numpy's), so that a
    command can tell whether a first launch compiles one."""
    if warp > 0.0:
        return _fbm_warp_kernel
    return _fbm_kernel if rows * cols > NUMPY_FBM else None


def _gradients_numpy(ix, iy, seed, period):
    """The lattice gradients (x and y components) at corners (iy[r], ix[c]) of a grid, as
    :func:`_lattice_gradient` finds them: ``ix`` (C,) and ``iy`` (R,) int64 give (R, C) arrays,
    by the kernels' own hash run on int64 arrays, which wrap as the kernels' int64 lanes do (the
    hash's masks keep 32 bits; the seed enters by its low 32, all that reach the mask)."""
    if period > 0:
        ix = ix % period
        iy = iy % period
    with np.errstate(over="ignore"):
        h = _avalanche(ix[None, :], iy[:, None], np.int64(seed & _MASK))
    g = h & (N_GRADIENTS - 1)
    return GRAD_X[g], GRAD_Y[g]


def _fbm_numpy(rows, cols, row0, col0, scale, freqs, amps, offx, offy, seeds, periods, mode):
    """:func:`_fbm_kernel` by numpy: each sample's octaves by the same float64 operations in
    the same order (numba contracts none into a fused multiply-add), so the same bits."""
    out = np.zeros((rows, cols), np.float64)
    inv_bound = 1.0 / SINGLE_OCTAVE_BOUND
    c = np.arange(col0, col0 + cols, dtype=np.int64)
    r = np.arange(row0, row0 + rows, dtype=np.int64)
    for o in range(freqs.shape[0]):
        f = freqs[o] * scale
        x = c * f + offx[o]
        x0 = np.floor(x)
        fx = (x - x0)[None, :]
        y = r * f + offy[o]
        y0 = np.floor(y)
        fy = (y - y0)[:, None]
        ix = x0.astype(np.int64)
        iy = y0.astype(np.int64)
        seed, period = int(seeds[o]), int(periods[o])
        g00x, g00y = _gradients_numpy(ix, iy, seed, period)
        g10x, g10y = _gradients_numpy(ix + 1, iy, seed, period)
        g01x, g01y = _gradients_numpy(ix, iy + 1, seed, period)
        g11x, g11y = _gradients_numpy(ix + 1, iy + 1, seed, period)
        noise = _lerp_formula(fx, fy, g00x, g00y, g10x, g10y, g01x, g01y, g11x, g11y, _fade_formula(fx),
                              _fade_formula(fy))
        amp = amps[o]
        if mode == FBM:
            out += amp * noise
        elif mode == BILLOW:
            out += amp * (2.0 * np.abs(noise) * inv_bound - 1.0)
        else:
            ridge = 1.0 - np.abs(noise) * inv_bound
            out += amp * ridge * ridge
    return out


def perlin(x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """Single-octave Perlin noise at points ``(x, y)`` in lattice units.

    Parameters
    ----------
    x, y : array_like of float
        Coordinates, one lattice cell per unit. Broadcast together.
    seed : int
        Selects the gradient field.

    Returns
    -------
    numpy.ndarray of float64, the shape of the broadcast inputs, values in
    ``[-sqrt(1/2), sqrt(1/2)]`` and exactly 0 at lattice points.
    """
    xb, yb = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
    flat_x = np.ascontiguousarray(xb).ravel()
    flat_y = np.ascontiguousarray(yb).ravel()
    out = np.empty(flat_x.shape[0], np.float64)
    _perlin_points_kernel(flat_x, flat_y, np.int64(seed), GRAD_X, GRAD_Y, out)
    return out.reshape(xb.shape)


def octave_tables(seed: int, octaves: int, persistence: float, lacunarity: float):
    """Per-octave frequency, amplitude, lattice offset and seed (all derived from ``seed``)."""
    o = np.arange(octaves)
    freqs = np.asarray(lacunarity, np.float64) ** o
    amps = np.asarray(persistence, np.float64) ** o
    seeds = np.array([hash_u32(seed, k, 0x5EED) for k in o], np.int64)
    # Offset each octave by a fraction of a cell so that lattice points (where every octave is
    # zero) do not line up across octaves.
    offx = np.array([hash_u32(seed, k, 1) / 2**32 * 1024.0 for k in o], np.float64)
    offy = np.array([hash_u32(seed, k, 2) / 2**32 * 1024.0 for k in o], np.float64)
    return freqs, amps, offx, offy, seeds


def fbm(size: int, seed: int, grid: float, octaves: int, persistence: float, lacunarity: float,
        fractal: str = "fbm", warp: float = 0.0, warp_frequency: float = 2.0, tileable: bool = False) -> np.ndarray:
    """Raw fractal noise over a ``size`` × ``size`` map (float64, not normalised).

    Octave ``k`` has ``grid * lacunarity**k`` lattice cells across the map and amplitude
    ``persistence**k``; with ``fbm`` the sum is bounded by ``sqrt(1/2) * sum(persistence**k)``.
    ``fractal`` is ``fbm``, ``ridged`` or ``billow``. ``warp`` displaces samples by up to that
    fraction of the map, along a noise of ``warp_frequency`` cells across it. ``tileable`` makes
    the map repeat seamlessly: sample ``size`` would equal sample 0 (cell counts are rounded to
    whole numbers so that the lattice wraps).
    """
    if size < 2:
        raise ValueError(f"size must be at least 2, got {size}")
    return fractal_samples(size, size, 1.0 / (size if tileable else size - 1), seed, grid, octaves, persistence,
                           lacunarity, fractal, warp, warp_frequency, tileable)


def fractal_samples(rows: int, cols: int, step: float, seed: int, grid: float, octaves: int, persistence: float,
                    lacunarity: float, fractal: str = "fbm", warp: float = 0.0, warp_frequency: float = 2.0,
                    tileable: bool = False, row0: int = 0, col0: int = 0, kernels: bool | None = None) -> np.ndarray:
    """The noise of :func:`fbm` at samples ``step`` map-widths apart (tests use it to look
    one sample past a tileable map's edge), from sample (``row0``, ``col0``) on: a tile of a
    bigger map, the same values to the bit as the whole map's there (worlds are built so).
    Without warp, up to NUMPY_FBM samples by numpy and above by a kernel (the same values;
    ``kernels`` forces either)."""
    freqs, amps, offx, offy, seeds = octave_tables(seed, octaves, persistence, lacunarity)
    periods = np.zeros(octaves, np.int64)
    if tileable:
        grid = max(1.0, float(round(grid)))
        periods = np.maximum(1, np.rint(grid * freqs)).astype(np.int64)
        freqs = periods / grid  # whole numbers of cells across the map at every octave
        warp_frequency = max(1.0, float(round(warp_frequency)))
    warp_seeds = np.array([hash_u32(seed, 77, 0xA1), hash_u32(seed, 78, 0xA2)], np.int64)
    warp_period = np.int64(round(warp_frequency)) if tileable else np.int64(0)
    mode = FRACTALS.index(fractal)
    if warp > 0.0:
        out = np.empty((rows, cols), np.float64)
        _fbm_warp_kernel(rows, cols, np.int64(row0), np.int64(col0), float(grid) * step, freqs, amps, offx, offy, seeds, periods, mode,
                         float(warp) * float(grid), float(warp_frequency) / float(grid), warp_seeds, warp_period,
                         GRAD_X, GRAD_Y, out)
    elif (fractal_kernel(rows, cols, warp) is not None) if kernels is None else kernels:
        out = np.empty((rows, cols), np.float64)
        _fbm_kernel(rows, cols, np.int64(row0), np.int64(col0), float(grid) * step, freqs, amps, offx, offy, seeds,
                    periods, mode, GRAD_X, GRAD_Y, out)
    else:
        out = _fbm_numpy(rows, cols, row0, col0, float(grid) * step, freqs, amps, offx, offy, seeds, periods, mode)
    return out


@parallel_kernel
def _row_range_kernel(raw, lo, hi):
    old = chunk_size(row_chunk(raw.shape[0]))  # rows go to whichever thread is free
    for r in prange(raw.shape[0]):
        a = raw[r, 0]
        b = a
        for c in range(1, raw.shape[1]):
            v = raw[r, c]
            a = min(a, v)
            b = max(b, v)
        lo[r] = a
        hi[r] = b
    chunk_size(old)


@parallel_kernel
def _scale_kernel(raw, lo, span, out):
    old = chunk_size(row_chunk(raw.shape[0]))  # rows go to whichever thread is free
    for r in prange(raw.shape[0]):
        for c in range(raw.shape[1]):
            out[r, c] = np.float32((raw[r, c] - lo) / span)
    chunk_size(old)


# Maps up to this many samples are normalised by numpy (tens of milliseconds at most), bigger
# ones by two parallel passes: a first launch's map then compiles no kernel for it (1.1 s).
NUMPY_NORMALISE = 1 << 22


def normalise(raw: np.ndarray, kernels: bool | None = None) -> np.ndarray:
    """Scale a 2-D map to [0, 1] (min → 0, max → 1) as float32; a flat map becomes all zeros:
    ``((raw - lo) / (hi - lo)).astype(np.float32)``, by numpy up to NUMPY_NORMALISE samples and
    by two parallel passes above (the same values; ``kernels`` forces either)."""
    raw = np.ascontiguousarray(raw, np.float64)
    if raw.ndim != 2 or raw.size == 0:
        raise ValueError(f"expected a non-empty 2-D map, got shape {raw.shape}")
    if kernels is None:
        kernels = raw.size > NUMPY_NORMALISE
    if not kernels:
        lo, hi = float(raw.min()), float(raw.max())
        return ((raw - lo) / (hi - lo)).astype(np.float32) if hi > lo else np.zeros(raw.shape, np.float32)
    lo_rows = np.empty(raw.shape[0], np.float64)
    hi_rows = np.empty(raw.shape[0], np.float64)
    _row_range_kernel(raw, lo_rows, hi_rows)
    lo, hi = float(lo_rows.min()), float(hi_rows.max())
    if hi <= lo:
        return np.zeros(raw.shape, np.float32)
    out = np.empty(raw.shape, np.float32)
    _scale_kernel(raw, lo, hi - lo, out)
    return out


def perlin_heightmap(size: int, seed: int, grid: float, octaves: int, persistence: float, lacunarity: float,
                     fractal: str = "fbm", warp: float = 0.0, warp_frequency: float = 2.0,
                     tileable: bool = False) -> np.ndarray:
    """A normalised Perlin heightmap, ``(size, size)`` float32 in [0, 1] (see :func:`fbm`)."""
    return normalise(fbm(size, seed, grid, octaves, persistence, lacunarity, fractal, warp, warp_frequency, tileable))
