"""What a dask worker does for one tile of a world (``relief world build``).

Every function takes a :class:`Spec` (small, sent with each task) and a tile's (ty, tx), reads
and writes the store itself and returns only a few numbers, so tasks move no arrays between
machines. Noise is a function of the sample's place in the world, so a tile computes its own
samples (and its halo) from the preset alone.

Phases:

1. :func:`tile_range` — the raw noise's lowest and highest value over the tile; the driver
   takes the world's from all tiles, so that heights normalise as the single-piece map's.
2. :func:`erode_tile` (with erosion) — the tile and a halo of ``halo`` samples on each side,
   normalised and eroded with the tile's own droplets (their share of the world's, seeded by
   the tile), written whole to ``scratch/eroded``.
3. :func:`finish_tile` — the tile's samples (blended across the overlaps with its neighbours'
   eroded halos, weights falling linearly to zero at each halo's edge, so they add up to one),
   written to ``height/0`` and its part of every mip level.
"""

from __future__ import annotations

import functools
import resource
import threading
from dataclasses import dataclass

import numpy as np

from relief.engine.worldstore import Tiling
from relief.systems.generation.noise import _scale_kernel, fractal_samples, hash_u32

SCRATCH = "scratch/eroded"

# numba's default threading layer must not be entered by two threads of one process at once: a
# dask worker started with several threads (`dask worker ADDRESS` uses one per core unless told
# `--nthreads 1`) runs its tiles one after another instead of aborting.
_ONE_AT_A_TIME = threading.Lock()


def one_at_a_time(task):
    @functools.wraps(task)
    def run(*args, **kwargs):
        with _ONE_AT_A_TIME:
            return task(*args, **kwargs)

    return run


@dataclass(frozen=True)
class Spec:
    """What every task needs to know about the build."""

    store: str
    tiling: Tiling
    terrain: dict  # the preset's terrain section (generator settings)
    erosion: dict | None  # the preset's erosion section, None for no erosion
    droplets_per_sample: float
    halo: int  # samples of context on each side of an eroded tile
    max_height: float  # the world's (thermal erosion's talus in world units)
    cell_size: float
    slope_levels: tuple = ()  # the mip levels whose full-resolution slopes are stored


def peak_rss_mb() -> float:
    """This process's peak resident memory so far (Linux reports kilobytes)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def raw_noise(spec: Spec, r0: int, c0: int, rows: int, cols: int) -> np.ndarray:
    """The un-normalised noise of world samples [r0, r0 + rows) x [c0, c0 + cols): the same
    values, to the bit, as the single-piece map of the world's size has there."""
    t = spec.terrain
    # Grid cells count across the world's longer side: a square world is the single-piece map
    # of its size, a longer one that map's first rows.
    size = max(spec.tiling.shape)
    step = 1.0 / (size if t["tileable"] else size - 1)
    warp = t.get("warp", {})
    return fractal_samples(rows, cols, step, int(t["seed"]), float(t["grid"]), int(t["octaves"]),
                           float(t["persistence"]), float(t["lacunarity"]), t["fractal"],
                           float(warp.get("strength", 0.0)), float(warp.get("frequency", 2.0)),
                           bool(t["tileable"]), row0=r0, col0=c0)


def normalised(raw: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``raw`` scaled by the world's range, as :func:`~systems.generation.noise.normalise` does."""
    if hi <= lo:
        return np.zeros(raw.shape, np.float32)
    out = np.empty(raw.shape, np.float32)
    _scale_kernel(np.ascontiguousarray(raw), float(lo), float(hi - lo), out)
    return out


@one_at_a_time
def tile_range(spec: Spec, ty: int, tx: int) -> tuple[float, float, float]:
    """(lowest, highest raw noise over the tile, the worker's peak memory in MB)."""
    r0, c0 = spec.tiling.origin(ty, tx)
    n = spec.tiling.tile_size
    raw = raw_noise(spec, r0, c0, n, n)
    return float(raw.min()), float(raw.max()), peak_rss_mb()


def halo_window(spec: Spec, ty: int, tx: int) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1): the tile with its halo, clipped to the world."""
    rows, cols = spec.tiling.shape
    r0, c0 = spec.tiling.origin(ty, tx)
    n, h = spec.tiling.tile_size, spec.halo
    return max(0, r0 - h), min(rows, r0 + n + h), max(0, c0 - h), min(cols, c0 + n + h)


def tile_seed(spec: Spec, ty: int, tx: int) -> int:
    base = spec.erosion["seed"] if spec.erosion["seed"] is not None else spec.terrain["seed"]
    return hash_u32(int(base), ty * spec.tiling.tiles_x + tx, 0x711E) & 0x7FFFFFFF


@one_at_a_time
def erode_tile(spec: Spec, ty: int, tx: int, lo: float, hi: float) -> float:
    """Erode the tile with its halo and write it to the scratch array; returns peak memory."""
    import zarr

    from relief.systems.generation import erode

    r0, r1, c0, c1 = halo_window(spec, ty, tx)
    h = normalised(raw_noise(spec, r0, c0, r1 - r0, c1 - c0), lo, hi)
    settings = dict(spec.erosion)
    settings["droplets"] = int(round(spec.droplets_per_sample * h.size))
    settings["seed"] = tile_seed(spec, ty, tx)
    eroded = erode(h, settings, settings["seed"], spec.max_height, spec.cell_size)
    frame = np.full((spec.tiling.tile_size + 2 * spec.halo,) * 2, np.nan, np.float32)
    fr, fc = spec.tiling.origin(ty, tx)
    fr -= spec.halo
    fc -= spec.halo
    frame[r0 - fr:r1 - fr, c0 - fc:c1 - fc] = eroded
    zarr.open_array(f"{spec.store}/{SCRATCH}", mode="r+")[ty, tx] = frame
    return peak_rss_mb()


def _ramp(spec: Spec, index: np.ndarray, n: int, count: int, first: int) -> np.ndarray:
    """The weight, along one axis, of tile ``n`` (of ``count``) whose first sample is
    ``first``: 1 inside, falling linearly to 0 at the edge of its halo where a neighbour
    overlaps it (no fall towards the world's own border)."""
    h2 = 2.0 * spec.halo
    w = np.ones(index.shape, np.float64)
    if n > 0:
        w = np.minimum(w, np.clip((index - (first - spec.halo)) / h2, 0.0, 1.0))
    if n < count - 1:
        last = first + spec.tiling.tile_size - 1
        w = np.minimum(w, np.clip((last + spec.halo - index) / h2, 0.0, 1.0))
    return w


def blended_tile(spec: Spec, ty: int, tx: int, margin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """The tile's samples from the eroded tiles that overlap it, weighted (float32), with
    ``margin`` (rows, columns) more of its neighbours' before its first row and column (each
    sample is the same weighted sum whichever tile computes it)."""
    import zarr

    scratch = zarr.open_array(f"{spec.store}/{SCRATCH}", mode="r")
    tiling, n, halo = spec.tiling, spec.tiling.tile_size, spec.halo
    r0, c0 = tiling.origin(ty, tx)
    r0, c0 = r0 - margin[0], c0 - margin[1]
    nr, nc = n + margin[0], n + margin[1]
    rows = np.arange(r0, r0 + nr, dtype=np.float64)
    cols = np.arange(c0, c0 + nc, dtype=np.float64)
    total = np.zeros((nr, nc), np.float64)
    weight = np.zeros((nr, nc), np.float64)
    for ny in range(max(0, ty - 1), min(tiling.tiles_y, ty + 2)):
        for nx in range(max(0, tx - 1), min(tiling.tiles_x, tx + 2)):
            nr0, nc0 = tiling.origin(ny, nx)
            # The part of this tile that the neighbour's frame (its tile and halo) covers.
            a, b = max(r0, nr0 - halo), min(r0 + nr, nr0 + n + halo)
            c, d = max(c0, nc0 - halo), min(c0 + nc, nc0 + n + halo)
            if a >= b or c >= d:
                continue
            part = np.asarray(scratch[ny, nx, a - (nr0 - halo):b - (nr0 - halo), c - (nc0 - halo):d - (nc0 - halo)],
                              np.float64)
            if not np.isfinite(part).all():
                raise RuntimeError(f"scratch tile {ny},{nx} is incomplete or damaged")
            w = np.outer(_ramp(spec, rows[a - r0:b - r0], ny, tiling.tiles_y, nr0),
                         _ramp(spec, cols[c - c0:d - c0], nx, tiling.tiles_x, nc0))
            total[a - r0:b - r0, c - c0:d - c0] += w * part
            weight[a - r0:b - r0, c - c0:d - c0] += w
    return np.clip(total / weight, 0.0, 1.0).astype(np.float32)


def slopes(ext: np.ndarray, margin: tuple[int, int], rows_index: np.ndarray, cols_index: np.ndarray,
           origin: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """(2, R, C) float32: the full resolution's central differences along x and along z (one
    sided at the world's border, as the renderer takes them) at world samples rows_index x
    cols_index, from ``ext``, the samples from ``origin - margin`` on."""
    rows, cols = shape
    r = rows_index[:, None] - (origin[0] - margin[0])
    c = cols_index[None, :] - (origin[1] - margin[1])
    c_hi = np.minimum(cols_index + 1, cols - 1)[None, :] - (origin[1] - margin[1])
    c_lo = np.maximum(cols_index - 1, 0)[None, :] - (origin[1] - margin[1])
    r_hi = np.minimum(rows_index + 1, rows - 1)[:, None] - (origin[0] - margin[0])
    r_lo = np.maximum(rows_index - 1, 0)[:, None] - (origin[0] - margin[0])
    def at(rows_at, cols_at):  # float64 of only the samples taken, not of the whole tile per level
        return ext[rows_at, cols_at].astype(np.float64)

    return np.stack([at(r, c_hi) - at(r, c_lo), at(r_hi, c) - at(r_lo, c)]).astype(np.float32)


@one_at_a_time
def finish_tile(spec: Spec, ty: int, tx: int, lo: float, hi: float) -> float:
    """Write the tile's samples to height/0 and its part of every mip level, the slopes of the
    spec's ``slope_levels`` and the level-of-detail pyramid of its nodes; returns peak memory."""
    import zarr

    from relief.systems.lod import tile_pyramid

    r0, c0 = spec.tiling.origin(ty, tx)
    n = spec.tiling.tile_size
    # one sample of the neighbours before the first row and column, for the slopes there
    margin = (1 if r0 > 0 else 0, 1 if c0 > 0 else 0)
    if spec.erosion is not None:
        ext = blended_tile(spec, ty, tx, margin)
    else:
        ext = normalised(raw_noise(spec, r0 - margin[0], c0 - margin[1], n + margin[0], n + margin[1]), lo, hi)
    tile = ext[margin[0]:, margin[1]:]
    group = zarr.open_group(spec.store, mode="r+")
    for level in range(spec.tiling.levels + 1):
        rs, cs = spec.tiling.owned(ty, tx, level)
        part = tile[::1 << level, ::1 << level]
        group[f"height/{level}"][rs, cs] = part[:rs.stop - rs.start, :cs.stop - cs.start]
        if level in spec.slope_levels:
            s = 1 << level
            group[f"slope/{level}"][:, rs, cs] = slopes(ext, margin, np.arange(rs.start, rs.stop) * s,
                                                        np.arange(cs.start, cs.stop) * s, (r0, c0), spec.tiling.shape)
    # The level-of-detail pyramid of the tile's own nodes (they cover it exactly, borders
    # included), one chunk per level: the explorer never reads the world whole to make it.
    for level, part in enumerate(tile_pyramid(tile)):
        ny, nx = part.shape[1:]
        group[f"lod/{level}"][:, ty * ny:(ty + 1) * ny, tx * nx:(tx + 1) * nx] = part
    return peak_rss_mb()
