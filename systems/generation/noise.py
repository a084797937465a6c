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

from engine.jit import inline_kernel, parallel_kernel

N_GRADIENTS = 16
_ANGLES = 2.0 * np.pi * np.arange(N_GRADIENTS) / N_GRADIENTS
GRAD_X = np.cos(_ANGLES)
GRAD_Y = np.sin(_ANGLES)
SINGLE_OCTAVE_BOUND = float(np.sqrt(0.5))

_MASK = 0xFFFFFFFF


def hash_u32(a: int, b: int, c: int) -> int:
    """The lattice hash, for Python callers (octave seeds and offsets)."""
    return int(_hash3(np.int64(a), np.int64(b), np.int64(c)))


@inline_kernel
def _hash3(a, b, c):
    # A small avalanche hash on 32-bit lanes held in int64 (numba ints wrap at 64 bits; the
    # mask keeps every step in 32 bits so results do not depend on overflow behaviour).
    h = (a * 0x27D4EB2F + b * 0x165667B1 + c * 0x9E3779B1 + 0x3C6EF372) & _MASK
    h ^= h >> 15
    h = (h * 0x85EBCA77) & _MASK
    h ^= h >> 13
    h = (h * 0xC2B2AE3D) & _MASK
    h ^= h >> 16
    return h


@inline_kernel
def _fade(t):
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


@inline_kernel
def _perlin(x, y, seed, gx, gy):
    return _perlin_periodic(x, y, seed, 0, gx, gy)


@inline_kernel
def _perlin_periodic(x, y, seed, period, gx, gy):
    """Perlin noise whose lattice repeats every ``period`` cells in x and y (0: never)."""
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    ix = np.int64(x0)
    iy = np.int64(y0)
    ix1 = ix + 1
    iy1 = iy + 1
    if period > 0:
        ix = ix % period
        iy = iy % period
        ix1 = ix1 % period
        iy1 = iy1 % period
    g = _hash3(ix, iy, seed) & (N_GRADIENTS - 1)
    n00 = gx[g] * fx + gy[g] * fy
    g = _hash3(ix1, iy, seed) & (N_GRADIENTS - 1)
    n10 = gx[g] * (fx - 1.0) + gy[g] * fy
    g = _hash3(ix, iy1, seed) & (N_GRADIENTS - 1)
    n01 = gx[g] * fx + gy[g] * (fy - 1.0)
    g = _hash3(ix1, iy1, seed) & (N_GRADIENTS - 1)
    n11 = gx[g] * (fx - 1.0) + gy[g] * (fy - 1.0)
    u = _fade(fx)
    v = _fade(fy)
    a = n00 + u * (n10 - n00)
    b = n01 + u * (n11 - n01)
    return a + v * (b - a)


@parallel_kernel
def _perlin_points_kernel(x, y, seed, gx, gy, out):
    for i in prange(x.shape[0]):
        out[i] = _perlin(x[i], y[i], seed, gx, gy)


FRACTALS = ("fbm", "ridged", "billow")
FBM, RIDGED, BILLOW = 0, 1, 2


@parallel_kernel
def _fbm_kernel(rows, cols, scale, freqs, amps, offx, offy, seeds, periods, mode,
                warp, warp_freq, warp_seeds, warp_period, gx, gy, out):
    """Fractal noise over a rows x cols map; ``scale`` is base-octave lattice cells per sample.

    Octave o samples the lattice at ``freqs[o]`` times the base frequency, offset by
    (offx[o], offy[o]), repeating every ``periods[o]`` cells (0: never). ``mode`` FBM sums the
    octaves, BILLOW sums 2|n| - 1, RIDGED sums (1 - |n|)² (n scaled to [-1, 1]). ``warp`` > 0
    first displaces each sample by ``warp`` base cells times a noise of ``warp_freq`` cells per
    base cell (domain warping).
    """
    n_oct = freqs.shape[0]
    inv_bound = 1.0 / SINGLE_OCTAVE_BOUND
    for r in prange(rows):
        for c in range(cols):
            bx = c * scale
            by = r * scale
            if warp > 0.0:
                wx = _perlin_periodic(bx * warp_freq + 0.5, by * warp_freq + 0.5, warp_seeds[0], warp_period, gx, gy)
                wy = _perlin_periodic(bx * warp_freq + 0.5, by * warp_freq + 0.5, warp_seeds[1], warp_period, gx, gy)
                bx += warp * wx * inv_bound
                by += warp * wy * inv_bound
            acc = 0.0
            for o in range(n_oct):
                if warp > 0.0:
                    x = bx * freqs[o] + offx[o]
                    y = by * freqs[o] + offy[o]
                else:  # the same arithmetic as before warping existed: bit-identical maps
                    f = freqs[o] * scale
                    x = c * f + offx[o]
                    y = r * f + offy[o]
                n = _perlin_periodic(x, y, seeds[o], periods[o], gx, gy)
                if mode == FBM:
                    acc += amps[o] * n
                elif mode == BILLOW:
                    acc += amps[o] * (2.0 * abs(n) * inv_bound - 1.0)
                else:
                    ridge = 1.0 - abs(n) * inv_bound
                    acc += amps[o] * ridge * ridge
            out[r, c] = acc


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
                    tileable: bool = False) -> np.ndarray:
    """The noise of :func:`fbm` at samples ``step`` map-widths apart (tests use it to look
    one sample past a tileable map's edge)."""
    freqs, amps, offx, offy, seeds = octave_tables(seed, octaves, persistence, lacunarity)
    periods = np.zeros(octaves, np.int64)
    if tileable:
        grid = max(1.0, float(round(grid)))
        periods = np.maximum(1, np.rint(grid * freqs)).astype(np.int64)
        freqs = periods / grid  # whole numbers of cells across the map at every octave
        warp_frequency = max(1.0, float(round(warp_frequency)))
    warp_seeds = np.array([hash_u32(seed, 77, 0xA1), hash_u32(seed, 78, 0xA2)], np.int64)
    warp_period = np.int64(round(warp_frequency)) if tileable else np.int64(0)
    out = np.empty((rows, cols), np.float64)
    _fbm_kernel(rows, cols, float(grid) * step, freqs, amps, offx, offy, seeds, periods, FRACTALS.index(fractal),
                float(warp) * float(grid), float(warp_frequency) / float(grid), warp_seeds, warp_period,
                GRAD_X, GRAD_Y, out)
    return out


def normalise(raw: np.ndarray) -> np.ndarray:
    """Scale to [0, 1] (min → 0, max → 1) as float32; a flat map becomes all zeros."""
    lo = float(raw.min())
    hi = float(raw.max())
    if hi <= lo:
        return np.zeros(raw.shape, np.float32)
    return ((raw - lo) / (hi - lo)).astype(np.float32)


def perlin_heightmap(size: int, seed: int, grid: float, octaves: int, persistence: float, lacunarity: float,
                     fractal: str = "fbm", warp: float = 0.0, warp_frequency: float = 2.0,
                     tileable: bool = False) -> np.ndarray:
    """A normalised Perlin heightmap, ``(size, size)`` float32 in [0, 1] (see :func:`fbm`)."""
    return normalise(fbm(size, seed, grid, octaves, persistence, lacunarity, fractal, warp, warp_frequency, tileable))
