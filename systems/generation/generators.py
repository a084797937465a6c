"""The other two heightmap generators of the source document's comparison: diamond-square and the
hill algorithm. Both are seeded and deterministic (random values come from the lattice hash or a
PCG64 stream of the seed, never from thread timing) and return raw float64 maps for
:func:`~systems.generation.noise.normalise`.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from relief.engine.jit import chunk_size, inline_kernel, kernel, parallel_kernel, row_chunk

from .noise import _hash3, hash_u32


@inline_kernel
def _signed_random(x, y, salt):
    """A repeatable value in [-1, 1) for lattice point (x, y)."""
    return _hash3(x, y, salt) / 2147483648.0 - 1.0


@kernel
def _diamond_square_kernel(h, seed, roughness):
    n = h.shape[0]  # 2^k + 1
    h[0, 0] = _signed_random(0, 0, seed)
    h[0, n - 1] = _signed_random(n - 1, 0, seed)
    h[n - 1, 0] = _signed_random(0, n - 1, seed)
    h[n - 1, n - 1] = _signed_random(n - 1, n - 1, seed)
    step = n - 1
    scale = 1.0
    level = 1
    while step > 1:
        half = step // 2
        salt = seed + level * 0x9E3779B1
        # Diamond: the centre of every square is its corners' mean plus a random offset.
        for y in range(half, n, step):
            for x in range(half, n, step):
                mean = 0.25 * (h[y - half, x - half] + h[y - half, x + half] + h[y + half, x - half] + h[y + half, x + half])
                h[y, x] = mean + scale * _signed_random(x, y, salt)
        # Square: every edge midpoint is its (3 or 4) neighbours' mean plus a random offset.
        for y in range(0, n, half):
            for x in range((y + half) % step, n, step):
                total = 0.0
                count = 0
                if y >= half:
                    total += h[y - half, x]
                    count += 1
                if y + half < n:
                    total += h[y + half, x]
                    count += 1
                if x >= half:
                    total += h[y, x - half]
                    count += 1
                if x + half < n:
                    total += h[y, x + half]
                    count += 1
                h[y, x] = total / count + scale * _signed_random(x, y, salt + 1)
        step = half
        scale *= 2.0 ** (-roughness)
        level += 1


def diamond_square(size: int, seed: int, roughness: float) -> np.ndarray:
    """A ``size`` × ``size`` diamond-square map (float64, raw): generated on the smallest
    2^k + 1 grid that holds it and cropped, so any size works. ``roughness`` in [0, 1]: the
    random offsets shrink by 2^-roughness per halving (0 keeps them, 1 halves them)."""
    n = 2
    while n + 1 < size:
        n *= 2
    h = np.zeros((n + 1, n + 1), np.float64)
    _diamond_square_kernel(h, np.int64(hash_u32(seed, 0xD5, 0)), float(roughness))
    return np.ascontiguousarray(h[:size, :size])


@parallel_kernel
def _hills_kernel(cx, cy, radius, height, gauss, out):
    rows, cols = out.shape
    old = chunk_size(row_chunk(rows))  # rows go to whichever thread is free
    for r in prange(rows):
        for c in range(cols):
            out[r, c] = 0.0
        for k in range(cx.shape[0]):
            dy = r - cy[k]
            rad = radius[k]
            if abs(dy) >= rad:
                continue
            lo = max(0, int(np.ceil(cx[k] - rad)))
            hi = min(cols - 1, int(np.floor(cx[k] + rad)))
            for c in range(lo, hi + 1):
                dx = c - cx[k]
                d2 = dx * dx + dy * dy
                if d2 < rad * rad:
                    if gauss:
                        out[r, c] += height[k] * np.exp(-4.0 * d2 / (rad * rad))
                    else:
                        out[r, c] += height[k] * (rad * rad - d2) / (rad * rad)
    chunk_size(old)


def hills(size: int, seed: int, count: int, radius_min: float, radius_max: float, shape: str) -> np.ndarray:
    """The hill algorithm: ``count`` hills of radius between ``radius_min`` and ``radius_max``
    (fractions of the map side) at random places, each a dome (r² - d²) or a Gaussian bump,
    summed (float64, raw)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    cx = rng.uniform(0.0, size - 1, count)
    cy = rng.uniform(0.0, size - 1, count)
    radius = rng.uniform(radius_min, radius_max, count) * (size - 1)
    height = rng.uniform(0.5, 1.0, count)
    out = np.empty((size, size), np.float64)
    _hills_kernel(cx, cy, np.maximum(radius, 1e-6), height, shape == "gauss", out)
    return out
