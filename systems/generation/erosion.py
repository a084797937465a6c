"""Erosion: hydraulic (water droplets, after Beyer 2015 and Lague's implementation) and thermal
(material slides where the slope exceeds the talus angle).

Heights are the normalised heightmap values. Both are deterministic: droplets start at places
drawn from a PCG64 stream of the seed and run one after another in that order; the thermal pass
reads one map and writes another.

Mass is accounted for: what droplets erode is deposited again — on the way, or spread with the
erosion brush where a droplet ends inside the map (so deaths leave neither pits nor spikes) —
or carried off the map, which :func:`hydraulic` returns.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from relief.engine.jit import chunk_size, inline_kernel, kernel, parallel_kernel, row_chunk


class Cancelled(Exception):
    """Raised by a progress callback to stop an erosion between two batches."""


def brush(radius: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offsets (dy, dx) and weights of the erosion brush: a disk, weights falling linearly to
    zero at ``radius``, summing to 1."""
    r = max(1, int(radius))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    d = np.sqrt(dx * dx + dy * dy)
    keep = d < r
    w = (r - d[keep]).astype(np.float64)
    return dy[keep].astype(np.int64), dx[keep].astype(np.int64), w / w.sum()


@inline_kernel
def _height_and_gradient(h, x, y):
    ix = int(x)
    iy = int(y)
    u = x - ix
    v = y - iy
    h00 = h[iy, ix]
    h10 = h[iy, ix + 1]
    h01 = h[iy + 1, ix]
    h11 = h[iy + 1, ix + 1]
    gx = (h10 - h00) * (1 - v) + (h11 - h01) * v
    gy = (h01 - h00) * (1 - u) + (h11 - h10) * u
    height = h00 * (1 - u) * (1 - v) + h10 * u * (1 - v) + h01 * (1 - u) * v + h11 * u * v
    return height, gx, gy


@inline_kernel
def _spread(h, x, y, amount, bdy, bdx, bw):
    """Add ``amount`` (negative: remove) around cell (y, x) with the brush, renormalised at the
    map's borders so the whole amount lands; returns what was actually moved."""
    rows, cols = h.shape
    total = 0.0
    for k in range(bw.shape[0]):
        yy = y + bdy[k]
        xx = x + bdx[k]
        if 0 <= yy < rows and 0 <= xx < cols:
            total += bw[k]
    moved = 0.0
    for k in range(bw.shape[0]):
        yy = y + bdy[k]
        xx = x + bdx[k]
        if 0 <= yy < rows and 0 <= xx < cols:
            delta = amount * bw[k] / total
            if delta < 0.0:
                delta = max(delta, -h[yy, xx])  # never below zero
            h[yy, xx] += delta
            moved += delta
    return moved


@kernel
def _hydraulic_kernel(h, starts, lifetime, inertia, capacity_factor, min_slope, erode_rate, deposit_rate,
                      evaporation, gravity, bdy, bdx, bw):
    rows, cols = h.shape
    lost = 0.0
    for d in range(starts.shape[0]):
        x = starts[d, 0]
        y = starts[d, 1]
        dir_x = 0.0
        dir_y = 0.0
        speed = 1.0
        water = 1.0
        sediment = 0.0
        alive = True
        for _ in range(lifetime):
            ix = int(x)
            iy = int(y)
            u = x - ix
            v = y - iy
            height, gx, gy = _height_and_gradient(h, x, y)
            dir_x = dir_x * inertia - gx * (1.0 - inertia)
            dir_y = dir_y * inertia - gy * (1.0 - inertia)
            norm = math.sqrt(dir_x * dir_x + dir_y * dir_y)
            if norm == 0.0:
                break  # a perfectly flat spot: the droplet stops here
            dir_x /= norm
            dir_y /= norm
            x += dir_x
            y += dir_y
            if not (0.0 <= x < cols - 1 and 0.0 <= y < rows - 1):
                lost += sediment  # carried off the map
                sediment = 0.0
                alive = False
                break
            new_height, _, _ = _height_and_gradient(h, x, y)
            dh = new_height - height
            capacity = max(-dh, min_slope) * speed * water * capacity_factor
            if sediment > capacity or dh > 0.0:
                # Deposit: fill the pit uphill of us, or drop what exceeds the capacity.
                amount = min(dh, sediment) if dh > 0.0 else (sediment - capacity) * deposit_rate
                sediment -= amount
                h[iy, ix] += amount * (1 - u) * (1 - v)
                h[iy, ix + 1] += amount * u * (1 - v)
                h[iy + 1, ix] += amount * (1 - u) * v
                h[iy + 1, ix + 1] += amount * u * v
            else:
                # Erode with the brush, never more than the drop in height (no holes).
                amount = min((capacity - sediment) * erode_rate, -dh)
                sediment -= _spread(h, ix, iy, -amount, bdy, bdx, bw)
            speed = math.sqrt(max(0.0, speed * speed - dh * gravity))
            water *= 1.0 - evaporation
        if alive and sediment > 0.0:
            # Spread what the droplet still carries where it ended: no spike at its death.
            _spread(h, int(x), int(y), sediment, bdy, bdx, bw)
    return lost


@parallel_kernel
def _parts_kernel(base, copies, starts, lifetime, inertia, capacity_factor, min_slope, erode_rate, deposit_rate,
                  evaporation, gravity, bdy, bdx, bw, lost):
    """Part p erodes its own copy of ``base`` with its share of ``starts`` (no shared writes)."""
    n_parts = copies.shape[0]
    n = starts.shape[0]
    for p in prange(n_parts):
        copies[p][:, :] = base
        lost[p] = _hydraulic_kernel(copies[p], starts[n * p // n_parts:n * (p + 1) // n_parts], lifetime, inertia,
                                    capacity_factor, min_slope, erode_rate, deposit_rate, evaporation, gravity,
                                    bdy, bdx, bw)


@parallel_kernel
def _merge_kernel(base, copies):
    """base += the parts' changes, added in part order (deterministic); returns the ground that
    clamping at zero had to add back (two parts eroding the same spot to the bottom)."""
    rows, cols = base.shape
    added = np.zeros(rows)
    old = chunk_size(row_chunk(rows))  # rows go to whichever thread is free
    for r in prange(rows):
        for c in range(cols):
            value = base[r, c]
            for p in range(copies.shape[0]):
                value += copies[p, r, c] - base[r, c]
            if value < 0.0:
                added[r] -= value
                value = 0.0
            base[r, c] = value
    chunk_size(old)
    return added.sum()


def hydraulic(h: np.ndarray, droplets: int, seed: int, *, lifetime: int = 30, inertia: float = 0.05,
              capacity: float = 4.0, min_slope: float = 0.01, erosion: float = 0.3, deposition: float = 0.3,
              evaporation: float = 0.01, gravity: float = 4.0, radius: int = 3, parts: int = 1,
              progress=None) -> float:
    """Erode ``h`` ((H, W) float64, in place) with ``droplets`` water droplets; returns the
    sediment carried off the map (less what clamping at zero added back, with ``parts`` > 1).

    ``parts`` = 1 runs the droplets one after another. ``parts`` = P splits every batch into P
    shares that erode their own copies of the map at once (on P threads where there are), then
    adds the copies' changes in a fixed order: faster, and the same bytes on every run and any
    number of cores for a given P — though not the same bytes as P = 1, since droplets of one
    share do not see the other shares' work within a batch.
    ``progress(done, total)`` is called between batches; Ctrl+C stops between two batches.
    """
    rows, cols = h.shape
    rng = np.random.Generator(np.random.PCG64(seed))
    starts = np.stack([rng.uniform(0, cols - 1, droplets), rng.uniform(0, rows - 1, droplets)], axis=1)
    bdy, bdx, bw = brush(radius)
    batch = max(1, droplets // BATCHES)
    args = (int(lifetime), float(inertia), float(capacity), float(min_slope), float(erosion), float(deposition),
            float(evaporation), float(gravity), bdy, bdx, bw)
    copies = np.empty((parts, rows, cols), np.float64) if parts > 1 else None
    part_lost = np.zeros(max(parts, 1))
    lost = 0.0
    for lo in range(0, droplets, batch):
        share = starts[lo:lo + batch]
        if parts > 1:
            _parts_kernel(h, copies, share, *args, part_lost)
            lost += part_lost.sum() - _merge_kernel(h, copies)
        else:
            lost += _hydraulic_kernel(h, share, *args)
        if progress is not None:
            progress(min(lo + batch, droplets), droplets)
    return float(lost)


BATCHES = 16


@parallel_kernel
def _thermal_kernel(src, talus, rate, dst):
    rows, cols = src.shape
    old = chunk_size(row_chunk(rows))  # rows go to whichever thread is free
    for r in prange(rows):
        for c in range(cols):
            here = src[r, c]
            change = 0.0
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    if dr == 0 and dc == 0:
                        continue
                    rr = r + dr
                    cc = c + dc
                    if 0 <= rr < rows and 0 <= cc < cols:
                        # Each pair exchanges rate/8 of its excess over the talus slope: what one
                        # cell loses its neighbour gains, so mass is conserved exactly.
                        diff = here - src[rr, cc]
                        if diff > talus:
                            change -= rate * (diff - talus) / 16.0
                        elif -diff > talus:
                            change += rate * (-diff - talus) / 16.0
            dst[r, c] = here + change
    chunk_size(old)


def thermal(h: np.ndarray, iterations: int, talus: float, rate: float = 0.5) -> None:
    """Let material slide down slopes steeper than ``talus`` (height per cell), in place."""
    other = np.empty_like(h)
    for _ in range(iterations):
        _thermal_kernel(h, float(talus), float(rate), other)
        h, other = other, h
    if iterations % 2 == 1:
        other[:] = h  # the result is in the scratch array: copy it back into the caller's



def speed(droplets: int = 1_000_000, sizes: tuple[int, ...] = (513, 1025, 2049), parts: int = 2) -> list[tuple[int, float]]:
    """Seconds that ``droplets`` droplets take on Perlin maps of each size (after a warm-up run
    that keeps JIT compilation out): the erosion benchmark."""
    import time

    from .noise import perlin_heightmap

    hydraulic(perlin_heightmap(65, 1, 4, 6, 0.5, 2.0).astype(np.float64), 1000, 1, parts=parts)
    out = []
    for size in sizes:
        h = perlin_heightmap(size, 1, 4, 6, 0.5, 2.0).astype(np.float64)
        t0 = time.perf_counter()
        hydraulic(h, droplets, 7, parts=parts)
        out.append((size, time.perf_counter() - t0))
    return out
