"""Tiled worlds on disk: the WORLD.zarr store that ``relief world build`` writes and every
command reads as a SOURCE.

Layout (zarr v3; chunks compressed with zstd after a byte shuffle)::

    WORLD.zarr/
      zarr.json                 group attributes: format, tiling, cell size, max height, preset
      height/0                  full resolution, normalised heights in [0, 1] (float32)
      height/1 ... height/L     2x mip pyramid: level l holds every 2**l-th sample of height/0
                                (decimated, as the level of detail's vertices are)
      relief-manifest.json      the tiles finished so far (``--resume`` skips them)
      scratch/                  eroded tiles with their halo, while an eroding build runs

A tile owns the samples from its first row and column up to, not including, its last ones (the
border it shares with the next tile), and the world's last row and column belong to the last
tiles: no chunk is written by two tiles. zarr writes each chunk to a temporary file and renames
it; a tile counts as done only once the manifest says so, so an interrupted build never shows
a partial tile as finished.

Exploring a world reads it through :func:`world_heights`: height/0 decoded once into a
memory-mapped float32 file beside the store (``WORLD.zarr.relief-height-KEY.npy``, keyed by the
store's manifest and attributes, so a rebuilt world is decoded anew), which the level of detail
reads like any ``.npy`` heightmap: only the samples in view are paged in.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ReliefError
from .files import atomic_write
from .heightmaps import MAX_MAPPED_SIZE, WORLD_SUFFIX

FORMAT = "relief-world"
VERSION = 1
MANIFEST = "relief-manifest.json"
# Chunk side of height/0 (and of every level while a tile's part of it is that big): 1 MB of
# float32 a chunk.
CHUNK = 512
# A tile writes its part of mip level l while that part is at least this many samples a side;
# the pyramid stops there.
MIN_TILE_PART = 16
MIN_TILE_SIZE = 33
MAX_TILES = 1024


@dataclass(frozen=True)
class Tiling:
    """``tiles_x`` x ``tiles_y`` tiles of ``tile_size`` samples a side, sharing border samples."""

    tiles_x: int
    tiles_y: int
    tile_size: int

    @property
    def cells(self) -> int:
        return self.tile_size - 1

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the whole world."""
        return self.tiles_y * self.cells + 1, self.tiles_x * self.cells + 1

    @property
    def levels(self) -> int:
        """Mip levels below height/0 (height/1 … height/L)."""
        return max(0, int(math.log2(self.cells // MIN_TILE_PART))) if self.cells >= 2 * MIN_TILE_PART else 0

    def level_shape(self, level: int) -> tuple[int, int]:
        rows, cols = self.shape
        return ((rows - 1) >> level) + 1, ((cols - 1) >> level) + 1

    def level_chunk(self, level: int) -> int:
        return min(CHUNK, self.cells >> level)

    def tiles(self) -> list[tuple[int, int]]:
        """Every (ty, tx), row by row."""
        return [(ty, tx) for ty in range(self.tiles_y) for tx in range(self.tiles_x)]

    def origin(self, ty: int, tx: int) -> tuple[int, int]:
        """The (row, col) of a tile's first sample in the world."""
        return ty * self.cells, tx * self.cells

    def owned(self, ty: int, tx: int, level: int = 0) -> tuple[slice, slice]:
        """The samples of a level that this tile writes (its core less the shared far border,
        which the next tile writes, unless it is the world's last row or column)."""
        part = self.cells >> level
        r0, c0 = ty * part, tx * part
        r1 = r0 + part + (1 if ty == self.tiles_y - 1 else 0)
        c1 = c0 + part + (1 if tx == self.tiles_x - 1 else 0)
        return slice(r0, r1), slice(c0, c1)

    def as_dict(self) -> dict:
        return {"tiles_x": self.tiles_x, "tiles_y": self.tiles_y, "tile_size": self.tile_size}


def parse_tiling(tiles: str, tile_size: int) -> Tiling:
    """``--tiles CxR`` and ``--tile-size N`` checked: N is 2**k + 1 (so tiles halve cleanly into
    the mip pyramid), at least 33, and the grid holds at most MAX_TILES tiles."""
    cols_text, sep, rows_text = tiles.lower().partition("x")
    try:
        tx, ty = int(cols_text), int(rows_text)
    except ValueError:
        tx = ty = 0
    if not sep or tx < 1 or ty < 1:
        raise ReliefError(f"--tiles: expected COLSxROWS such as 4x4, got {tiles!r}")
    if tx * ty > MAX_TILES:
        raise ReliefError(f"--tiles: {tx}x{ty} is {tx * ty} tiles; the limit is {MAX_TILES} (use bigger tiles)")
    cells = tile_size - 1
    if tile_size < MIN_TILE_SIZE or cells & (cells - 1):
        near = 1 << max(5, round(math.log2(max(cells, 1))))
        raise ReliefError(f"--tile-size: expected 2**k + 1 samples (33, 65, ... 513, 1025, 2049, 4097), got "
                          f"{tile_size}; tiles share their border samples, so e.g. 4x4 tiles of 513 make a "
                          f"2049x2049 world (nearest: {near + 1})")
    tiling = Tiling(tx, ty, tile_size)
    rows, cols = tiling.shape
    if max(rows, cols) > MAX_MAPPED_SIZE:
        raise ReliefError(f"--tiles {tiles} --tile-size {tile_size}: a {cols}x{rows} world; the limit is "
                          f"{MAX_MAPPED_SIZE} on a side")
    return tiling


def is_world(path: str | Path) -> bool:
    return Path(path).suffix.lower() == WORLD_SUFFIX


def _zarr():
    import zarr

    return zarr


def open_world(path: str | Path):
    """The zarr group of a Relief world, checked (one clear error for a missing store, a store
    of another program, or a missing level)."""
    path = Path(path)
    if not path.exists():
        raise ReliefError(f"{path}: no such world (build one with `relief world build -o {path.name}`)")
    zarr = _zarr()
    try:
        group = zarr.open_group(str(path), mode="r")
    except Exception as exc:  # zarr raises several kinds for a folder that is not a store
        raise ReliefError(f"{path}: not a zarr store ({type(exc).__name__}: {exc})") from None
    attrs = dict(group.attrs)
    if attrs.get("format") != FORMAT:
        raise ReliefError(f"{path}: a zarr store, but not a Relief world (no 'format: {FORMAT}' attribute); "
                          "Relief reads worlds that `relief world build` wrote")
    if attrs.get("version") != VERSION:
        raise ReliefError(f"{path}: Relief world format version {attrs.get('version')}; this Relief reads {VERSION}")
    return group


def world_attrs(path: str | Path) -> dict:
    return dict(open_world(path).attrs)


def tiling_of(attrs: dict) -> Tiling:
    t = attrs["tiling"]
    return Tiling(int(t["tiles_x"]), int(t["tiles_y"]), int(t["tile_size"]))


def read_manifest(path: str | Path) -> dict:
    """The manifest of finished work (``{}`` when there is none yet)."""
    file = Path(path) / MANIFEST
    if not file.exists():
        return {}
    try:
        return json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReliefError(f"{file}: unreadable manifest ({exc}); remove the world and build it again") from None


def write_manifest(path: str | Path, manifest: dict) -> None:
    """Atomically, with sorted keys and lists, so that the same work gives the same bytes."""
    text = json.dumps(manifest, sort_keys=True, indent=1) + "\n"
    atomic_write(Path(path) / MANIFEST, lambda f: f.write(text.encode("utf-8")))


def world_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a world, from its attributes."""
    rows, cols = tiling_of(world_attrs(path)).shape
    return cols, rows


def check_complete(path: str | Path) -> tuple[dict, dict]:
    """(attributes, manifest) of a finished world, or one clear error for an unfinished one."""
    attrs = world_attrs(path)
    manifest = read_manifest(path)
    if not manifest.get("complete"):
        done, total = len(manifest.get("tiles", [])), len(tiling_of(attrs).tiles())
        raise ReliefError(f"{path}: the build is not finished ({done} of {total} tiles); "
                          f"finish it with `relief world build ... -o {Path(path).name} --resume`")
    return attrs, manifest


def _cache_key(attrs: dict, manifest: dict) -> str:
    text = json.dumps({"attrs": attrs, "manifest": manifest}, sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]


def cache_path(path: str | Path, attrs: dict, manifest: dict) -> Path:
    path = Path(path)
    return path.with_name(f"{path.name}.relief-height-{_cache_key(attrs, manifest)}.npy")


def world_heights(path: str | Path):
    """height/0 of a finished world as a :class:`~engine.heightmaps.MappedHeights` over its
    decoded cache (decoded now, band by band, if it is not there yet)."""
    from .heightmaps import MappedHeights

    path = Path(path)
    attrs, manifest = check_complete(path)
    cache = cache_path(path, attrs, manifest)
    if not cache.exists():
        rows, cols = tiling_of(attrs).shape
        print(f"relief: decoding {path.name} ({cols}x{rows}) into {cache.name} beside it, once: "
              f"{rows * cols * 4 / 2**20:,.0f} MB", file=sys.stderr, flush=True)
        decode_height(path, cache)
    return MappedHeights(np.load(cache, mmap_mode="r", allow_pickle=False), 1.0)


def decode_height(path: Path, cache: Path) -> Path:
    """Write height/0 into ``cache`` (.npy, float32), a band of chunk rows at a time, then
    rename it into place; older caches of the same store are removed."""
    from numpy.lib.format import open_memmap

    height = open_world(path)["height/0"]
    rows, cols = height.shape
    tmp = cache.with_name(cache.name + ".partial")
    try:
        out = open_memmap(tmp, mode="w+", dtype=np.float32, shape=(rows, cols))
        band = height.chunks[0]
        try:
            for r in range(0, rows, band):
                part = height[r:r + band]
                if not np.isfinite(part).all():  # a missing chunk reads as the NaN fill value
                    bad = np.argwhere(~np.isfinite(part))[0]
                    raise ReliefError(f"{path}: height/0 has no data at row {r + bad[0]}, column {bad[1]} (a missing "
                                      "or damaged chunk); build the world again")
                out[r:r + band] = part
        except ReliefError:
            raise
        except Exception as exc:
            raise ReliefError(f"{path}: cannot read height/0 rows {r}-{min(r + band, rows) - 1} "
                              f"({type(exc).__name__}: {exc}); the store is damaged: build it again") from None
        out.flush()
        del out
        tmp.replace(cache)
    except OSError as exc:
        raise ReliefError(f"{cache}: cannot write the decoded world beside the store: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    for old in path.parent.glob(f"{path.name}.relief-height-*.npy"):
        if old != cache:
            old.unlink(missing_ok=True)
    return cache
