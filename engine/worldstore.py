"""Tiled worlds on disk: the WORLD.zarr store that ``relief world build`` writes and every
command reads as a SOURCE.

Layout (zarr v3; chunks compressed with zstd after a byte shuffle)::

    WORLD.zarr/
      zarr.json                 group attributes: format, tiling, cell size, max height, preset
      height/0                  full resolution, normalised heights in [0, 1] (float32)
      height/1 ... height/L     2x mip pyramid: level l holds every 2**l-th sample of height/0
                                (decimated, as the level of detail's vertices are)
      slope/l                   at the levels far nodes read, (2, rows, cols): the full
                                resolution's central differences (along x, along z) there
      lod/0 ... lod/K           per level, (3, ny, nx): the level-of-detail nodes' errors, lowest
                                and highest samples (normalised), for nodes up to a tile's size
      relief-manifest.json      the tiles finished so far (``--resume`` skips them)
      scratch/                  eroded tiles with their halo, while an eroding build runs

A tile owns the samples from its first row and column up to, not including, its last ones (the
border it shares with the next tile), and the world's last row and column belong to the last
tiles: no chunk is written by two tiles. zarr writes each chunk to a temporary file and renames
it; a tile counts as done only once the manifest says so, so an interrupted build never shows
a partial tile as finished.

Exploring a world streams it (:class:`WorldHeights`): the level of detail reads each node's
samples from the mip level that holds its vertices, a block of 512² samples at a time kept in a
bounded cache (``render.lod.cache_mb``), and takes its node pyramid from ``lod/0 .. lod/K``,
which each tile wrote for its own nodes when it was built; nothing else is read.
"""

from __future__ import annotations

import json
import math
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


def check_complete(path: str | Path, attrs: dict | None = None) -> tuple[dict, dict]:
    """(attributes, manifest) of a finished world, or one clear error for an unfinished one
    (``attrs``: the store's attributes when the caller has opened it already)."""
    attrs = world_attrs(path) if attrs is None else attrs
    manifest = read_manifest(path)
    if not manifest.get("complete"):
        done, total = len(manifest.get("tiles", [])), len(tiling_of(attrs).tiles())
        raise ReliefError(f"{path}: the build is not finished ({done} of {total} tiles); "
                          f"finish it with `relief world build ... -o {Path(path).name} --resume`")
    return attrs, manifest


# Decoded samples are kept in blocks of this many samples a side, at every level (1 MB of
# float32): a node's window, at most NODE * 8 + 3 samples of its level, lies in at most four.
BLOCK = 512
# Up to this many samples a world is read whole into memory when asked for whole (a small world
# drawn without the level of detail, or flipped); beyond it, only through its blocks.
MAX_WHOLE_SAMPLES = 4097 * 4097


_POOL = None  # the threads that read blocks ahead of a frame (made on first use)


class SampleCache:
    """Decoded blocks, the least recently used dropped first once they hold more than ``limit``
    bytes (``render.lod.cache_mb``); counts what it read, for the benchmarks."""

    def __init__(self, limit: int = 256 << 20) -> None:
        from collections import OrderedDict

        self.limit = limit
        self.blocks: OrderedDict = OrderedDict()
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self.read_bytes = 0

    def clear(self) -> None:
        self.blocks.clear()
        self.bytes = 0

    def get(self, key, load) -> np.ndarray:
        block = self.blocks.get(key)
        if block is not None:
            self.blocks.move_to_end(key)
            self.hits += 1
            return block
        block = load()
        self.put(key, block)
        return block

    def put(self, key, block: np.ndarray) -> None:
        """Keep a block just read, dropping the least recently used past the limit."""
        self.misses += 1
        self.read_bytes += block.nbytes
        self.blocks[key] = block
        self.bytes += block.nbytes
        while self.bytes > self.limit and len(self.blocks) > 1:
            _, old = self.blocks.popitem(last=False)
            self.bytes -= old.nbytes


class WorldHeights:
    """A finished world's heights, streamed: ``shape``, ``ndim`` and ``dtype`` (float32) like an
    array, every level readable by blocks (:meth:`window`), which a :class:`SampleCache` keeps;
    nothing is decoded but the blocks asked for. Indexing with slices (steps that are powers of
    two read the mip level that holds those samples) or with two integer arrays returns
    normalised float32; ``np.asarray(h)`` reads all of it (up to ``MAX_WHOLE_SAMPLES``)."""

    dtype = np.dtype(np.float32)
    ndim = 2

    def __init__(self, path: Path, group, attrs: dict) -> None:
        self.path = path
        self.group = group
        self.attrs = attrs
        self.tiling = tiling_of(attrs)
        self.shape = self.tiling.shape
        self.levels = int(attrs["levels"])
        self.arrays = [group[f"height/{level}"] for level in range(self.levels + 1)]
        # the full resolution's slopes at the samples of these levels (worlds built before
        # Relief stored them have none: their far nodes take their normals from their level)
        self.slope_levels = tuple(int(x) for x in (attrs.get("lod") or {}).get("slopes", ()))
        self.slope_arrays = {level: group[f"slope/{level}"] for level in self.slope_levels}
        self.cache = SampleCache()

    @property
    def nbytes(self) -> int:
        return self.shape[0] * self.shape[1] * 4

    def __len__(self) -> int:
        return self.shape[0]

    def level_shape(self, level: int) -> tuple[int, int]:
        return self.tiling.level_shape(level)

    def _read(self, name: str, array, level: int, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """Samples [r0, r1) x [c0, c1) of a level's array straight from the store, checked."""
        try:
            part = np.asarray(array[..., r0:r1, c0:c1], np.float32)
        except Exception as exc:  # zarr and its codecs raise several kinds for a damaged chunk
            raise ReliefError(f"{self.path}: cannot read {name}/{level} rows {r0}-{r1 - 1} "
                              f"({type(exc).__name__}: {exc}); the store is damaged: build it again") from None
        if not np.isfinite(part).all():  # a missing chunk reads as the NaN fill value
            bad = np.argwhere(~np.isfinite(part))[0][-2:]
            raise ReliefError(f"{self.path}: {name}/{level} has no data at row {(r0 + bad[0]) << level}, column "
                              f"{(c0 + bad[1]) << level} (a missing or damaged chunk); build the world again")
        return part

    @staticmethod
    def _key(level: int, bi: int, bj: int, slopes: bool) -> tuple:
        return ("slope" if slopes else "height", level, bi, bj)

    def _load(self, level: int, bi: int, bj: int, slopes: bool) -> np.ndarray:
        """Block (bi, bj) of a level's heights or slopes, straight from the store."""
        rows, cols = self.level_shape(level)
        name, array = ("slope", self.slope_arrays[level]) if slopes else ("height", self.arrays[level])
        return self._read(name, array, level, bi * BLOCK, min(bi * BLOCK + BLOCK, rows),
                          bj * BLOCK, min(bj * BLOCK + BLOCK, cols))

    def block(self, level: int, bi: int, bj: int, slopes: bool = False) -> np.ndarray:
        """Block (bi, bj) of a level's heights, or of its slopes ((2, ...): along x, along z)."""
        return self.cache.get(self._key(level, bi, bj, slopes), lambda: self._load(level, bi, bj, slopes))

    @staticmethod
    def _blocks(r0: int, r1: int, c0: int, c1: int):
        """The (bi, bj) blocks that samples [r0, r1) x [c0, c1) of a level lie in."""
        for bi in range(r0 // BLOCK, (r1 - 1) // BLOCK + 1):
            for bj in range(c0 // BLOCK, (c1 - 1) // BLOCK + 1):
                yield bi, bj

    def prefetch(self, windows) -> None:
        """Read the blocks of ``windows`` ((level, r0, r1, c0, c1, slopes) tuples, as
        :meth:`window` takes them) that the cache lacks, several at once (zarr's codecs decode
        outside the GIL): a frame that comes upon new ground waits for the slowest block, not
        for all of them in turn."""
        wanted = dict.fromkeys((level, bi, bj, slopes) for level, r0, r1, c0, c1, slopes in windows
                               for bi, bj in self._blocks(r0, r1, c0, c1))
        missing = [w for w in wanted if self._key(*w) not in self.cache.blocks]
        if len(missing) < 2:
            return
        from concurrent.futures import ThreadPoolExecutor

        global _POOL
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=4, thread_name_prefix="relief-blocks")
        for w, block in zip(missing, _POOL.map(lambda w: self._load(*w), missing), strict=True):
            self.cache.put(self._key(*w), block)

    def window(self, level: int, r0: int, r1: int, c0: int, c1: int, out: np.ndarray | None = None,
               slopes: bool = False) -> np.ndarray:
        """Samples [r0, r1) x [c0, c1) of a level (within its shape), through the cache, into
        ``out`` (a (r1 - r0, c1 - c0) float32 array, (2, ...) for the slopes) or a new array."""
        if out is None:
            out = np.empty((2, r1 - r0, c1 - c0) if slopes else (r1 - r0, c1 - c0), np.float32)
        for bi, bj in self._blocks(r0, r1, c0, c1):
            a, b = max(r0, bi * BLOCK), min(r1, bi * BLOCK + BLOCK)
            c, d = max(c0, bj * BLOCK), min(c1, bj * BLOCK + BLOCK)
            out[..., a - r0:b - r0, c - c0:d - c0] = self.block(level, bi, bj, slopes)[
                ..., a - bi * BLOCK:b - bi * BLOCK, c - bj * BLOCK:d - bj * BLOCK]
        return out

    def level_array(self, level: int) -> np.ndarray:
        """A whole mip level (through the cache)."""
        rows, cols = self.level_shape(level)
        return self.window(level, 0, rows, 0, cols)

    def __getitem__(self, key) -> np.ndarray:
        if not isinstance(key, tuple):
            key = (key, slice(None))
        if len(key) != 2:
            raise IndexError(f"a world's heights take two indices, got {len(key)}")
        kr, kc = key
        if isinstance(kr, np.ndarray) or isinstance(kc, np.ndarray):
            return self._take(np.asarray(kr, np.int64), np.asarray(kc, np.int64))
        squeeze = [isinstance(k, (int, np.integer)) for k in key]
        sr, sc = (slice(int(k), int(k) + 1 if int(k) != -1 else None) if isinstance(k, (int, np.integer)) else k
                  for k in key)
        rows, cols = self.shape
        (r0, r1, rs), (c0, c1, cs) = sr.indices(rows), sc.indices(cols)
        if rs < 1 or cs < 1:
            raise IndexError("a world's heights are read with positive steps")
        if r1 <= r0 or c1 <= c0:
            out = np.zeros((max(0, -(-(r1 - r0) // rs)), max(0, -(-(c1 - c0) // cs))), np.float32)
        else:
            step = math.gcd(rs, cs, *(v for v in (r0, c0) if v))
            level = min(self.levels, (step & -step).bit_length() - 1)  # the mip holding these samples
            s = 1 << level
            part = self.window(level, r0 // s, (r1 - 1) // s + 1, c0 // s, (c1 - 1) // s + 1) \
                if (r1 - r0) * (c1 - c0) // (s * s) <= MAX_WHOLE_SAMPLES else None
            if part is None:
                raise ReliefError(f"{self.path}: asked for {r1 - r0}x{c1 - c0} samples at once; a world is read "
                                  f"whole only up to {MAX_WHOLE_SAMPLES:,} samples (it streams through the level "
                                  "of detail)")
            out = part[::rs // s, ::cs // s]
        if squeeze[0]:
            out = out[0]
        if squeeze[1]:
            out = out[..., 0]
        return out

    def _take(self, r: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Samples at integer rows and columns (broadcast together), block by block."""
        r, c = np.broadcast_arrays(r, c)
        flat_r, flat_c = r.ravel(), c.ravel()
        out = np.empty(flat_r.shape, np.float32)
        blocks = (flat_r // BLOCK) * (1 << 21) + flat_c // BLOCK
        order = np.argsort(blocks, kind="stable")
        keys, starts = np.unique(blocks[order], return_index=True)
        ends = np.append(starts[1:], len(order))
        for key, a, b in zip(keys, starts, ends, strict=True):
            pick = order[a:b]
            block = self.block(0, int(key) >> 21, int(key) & ((1 << 21) - 1))
            out[pick] = block[flat_r[pick] % BLOCK, flat_c[pick] % BLOCK]
        return out.reshape(r.shape)

    def __array__(self, dtype=None, copy=None):
        out = self[:, :]
        return out if dtype is None else out.astype(dtype)

    def astype(self, dtype) -> np.ndarray:
        return np.asarray(self, dtype)

    def copy(self) -> np.ndarray:
        return self[:, :]

    def flipped(self) -> np.ndarray:
        """The rows reversed, in memory (a streamed world is drawn as it was built)."""
        rows, cols = self.shape
        if rows * cols > MAX_WHOLE_SAMPLES:
            raise ReliefError(f"{self.path}: terrain.flip_y: a {cols}x{rows} world streams as it was built and is "
                              "not flipped; export its tiles flipped with `relief export WORLD.zarr -o DIR --tile N "
                              "--flip-y`")
        return np.ascontiguousarray(self[:, :][::-1])

    def node_pyramid(self, node: int) -> list[np.ndarray] | None:
        """The level-of-detail pyramid the build stored (``lod/0 .. lod/K``: per level, (3, ny,
        nx) float32 of node errors, lowest and highest samples, normalised), or None when the
        world has none for nodes of ``node`` cells (built before Relief stored it)."""
        lod = self.attrs.get("lod")
        if not lod or int(lod.get("node", 0)) != node:
            return None
        levels = []
        for level in range(int(lod["levels"]) + 1):
            try:
                part = np.asarray(self.group[f"lod/{level}"][:], np.float32)
            except Exception as exc:
                raise ReliefError(f"{self.path}: cannot read lod/{level} ({type(exc).__name__}: {exc}); the store "
                                  "is damaged: build it again") from None
            if not np.isfinite(part).all():
                raise ReliefError(f"{self.path}: lod/{level} has missing chunks (a damaged store); build it again")
            levels.append(part)
        return levels


def world_heights(path: str | Path) -> WorldHeights:
    """A finished world's heights, streamed from the store (see :class:`WorldHeights`)."""
    path = Path(path)
    group = open_world(path)
    attrs, _ = check_complete(path, dict(group.attrs))
    return WorldHeights(path, group, attrs)
