"""Level of detail: draw what the screen needs, not what the map holds (``render.lod``).

With ``render.lod.max_error_px > 0`` the terrain is not meshed whole. When the heightmap or its
shape changes, :func:`lod_build_system` builds the terrain's ``lod`` component, a
:class:`TerrainLOD`: the error pyramid of the quadtree of nodes (see ``kernels.py``), a few
bytes per node. Every frame whose view changed, :func:`lod_select_system` picks the nodes whose
projected error is within the bound and builds the frame's ``mesh`` from them (one chunk per
node), which the shading, shadow and raster systems draw as they draw the full mesh. A frame's
mesh holds a few hundred nodes whatever the map's size; the heightmap may be memory-mapped
(only the samples of the selected nodes are read), or a world streamed from its store
(:class:`~engine.worldstore.WorldHeights`: each node reads its vertices from the mip level that
holds them, through a cache of ``render.lod.cache_mb``, and the pyramid is the one the build
stored).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from relief.engine.components import LIGHT_POINT
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write
from relief.engine.transform import bilinear, frustum_planes, grid_cell
from relief.engine.world import World
from relief.engine.worldstore import WorldHeights
from relief.systems.generation.mesh import Mesh, runs_spans
from relief.systems.shadow import uses_field

from .kernels import (
    ALL_SIDES,
    NODE,
    NODE_TRIANGLES,
    NODE_VERTICES,
    USED_VERTICES,
    frame_mesh_kernel,
    level_error_kernel,
    monotone_kernel,
    select_kernel,
    shore_error_kernel,
    skirt_kernel,
    window_mesh_kernel,
)

MAX_NODES = 1 << 16
# A streamed world's nodes up to this level read their vertices and normals from the full
# resolution (a window of at most (NODE * 4 + 3)² samples); coarser ones read the mip level
# that holds their vertices (their own, or the coarsest the world has) and, for the normals, the
# full resolution's slopes the build stored at that level's samples: the same surface and the
# same normals as a memory-mapped map, reading a block of the level in view, not of height/0.
DIRECT_LEVELS = 2


def stored_slope_levels(levels: int) -> tuple[int, ...]:
    """The mip levels (of a world with ``levels`` below height/0) whose slopes a build stores:
    those that nodes coarser than DIRECT_LEVELS read."""
    return tuple(range(min(DIRECT_LEVELS + 1, levels), levels + 1)) if levels >= 1 else ()
# Gouraud shading interpolates the full-resolution normals between a node's vertices, so the
# vertices are also kept at most this many times the error bound apart on screen: on a 2049²
# map framed whole at 1280x720 the picture is then 0.92/255 from the full mesh's (1.7 with 8x,
# 2.5 without this bound), for 145 k triangles instead of 8.4 M.
SPACING_FACTOR = 4.0


@dataclass
class TerrainLOD:
    """The terrain's ``lod`` component: the heightmap's samples and the node pyramid."""

    samples: np.ndarray  # (R, C) the heightmap's own samples (float32, or a uint16 / float memmap)
    divisor: float  # samples / divisor = normalised height
    max_height: float
    cell_size: float
    water: float  # normalised water level (-1: none)
    up_to: np.ndarray  # (B,) float32 band edges
    err: np.ndarray  # every level's node errors, flattened (float32, world units)
    lo: np.ndarray  # every node's lowest and highest sample (world)
    hi: np.ndarray
    offsets: np.ndarray  # (L + 1,) int64, where each level starts in err / lo / hi
    dims: np.ndarray  # (L + 1, 2) int64, (ny, nx) nodes per level
    skirt: np.ndarray  # (L + 1,) float64, skirt depth of a node of each level (world)
    nodes: np.ndarray = field(default_factory=lambda: np.zeros((MAX_NODES, 3), np.int64))
    stack: np.ndarray = field(default_factory=lambda: np.zeros((4 * MAX_NODES, 3), np.int64))
    drawn: np.ndarray | None = None  # the nodes the terrain's mesh holds now
    frame: FrameMesh = field(default_factory=lambda: FrameMesh())
    stream: WorldHeights | None = None  # a streamed world (then ``samples`` is it too)
    pyramid: tuple = ()  # the normalised (err, lo, hi, dims) the above were scaled from
    flat_err: np.ndarray | None = None  # the normalised errors under this water (shore_errors), None: raw
    source: object = None  # the heightmap component it was built over

    @property
    def top(self) -> int:
        return len(self.dims) - 1

    @property
    def shape(self) -> tuple[int, int]:
        return self.samples.shape

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole terrain's box (as the full mesh's chunks would give it)."""
        rows, cols = self.shape
        k = slice(self.offsets[self.top], None)
        y_lo = float(self.lo[k].min())
        if self.water >= 0:
            y_lo = max(y_lo, self.water * self.max_height)
        return (np.array([0.0, y_lo, 0.0]),
                np.array([(cols - 1) * self.cell_size, float(self.hi[k].max()), (rows - 1) * self.cell_size]))

    def median_height(self) -> float:
        """The median surface height (world), from a subsample of at most 257² samples."""
        rows, cols = self.shape
        step = max(1, max(rows, cols) // 256)
        if self.stream is not None:  # a power of two: the samples of one mip level
            step = 1 << (step.bit_length() - 1)
        y = np.asarray(self.samples[::step, ::step], np.float64) / self.divisor
        if self.water >= 0:
            y = np.maximum(y, self.water)
        return float(np.median(y) * self.max_height)

    def height_at(self, x: float, z: float) -> float:
        """The full-resolution surface height at (x, z), as the full mesh interpolates it
        (-inf off the map)."""
        cell = grid_cell(x / self.cell_size, z / self.cell_size, *self.shape)
        if cell is None:
            return -math.inf
        r0, c0, fu, fv = cell
        y = np.asarray(self.samples[r0:r0 + 2, c0:c0 + 2], np.float64) / self.divisor
        if self.water >= 0:
            y = np.maximum(y, self.water)
        return float(bilinear(y, fu, fv) * self.max_height)


def node_pyramid(samples: np.ndarray, divisor: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every level's node errors, lowest and highest samples, in normalised heights (flattened,
    coarse levels last), and (ny, nx) per level: one pass over the map per level."""
    rows, cols = samples.shape
    levels = 1
    while NODE << (levels - 1) < max(rows, cols) - 1:
        levels += 1
    errs, los, his, dims = [], [], [], []
    for level in range(levels):
        span = NODE << level
        shape = (max(1, -(-(rows - 1) // span)), max(1, -(-(cols - 1) // span)))
        err, lo, hi = (np.empty(shape, np.float32) for _ in range(3))
        level_error_kernel(samples, float(divisor), 1.0, level, err, lo, hi)
        if errs:
            monotone_kernel(errs[-1], err)
        errs.append(err)
        los.append(lo)
        his.append(hi)
        dims.append(shape)
    return (np.concatenate([e.ravel() for e in errs]), np.concatenate([x.ravel() for x in los]),
            np.concatenate([x.ravel() for x in his]), np.array(dims, np.int64))


# The pyramid of a heightmap file is cached beside it, as FILE.relief-lod.npz (or, where that
# folder cannot be written, under ~/.cache/relief/lod/), keyed by the file's size, modification
# time, shape, sample type and row order: a changed file is never read through a stale pyramid.
CACHE_VERSION = 1


def _cache_key(samples: np.ndarray, divisor: float) -> dict | None:
    filename = getattr(samples, "filename", None)
    if filename is None:
        return None  # generated or decoded in memory: nothing on disk to key it by
    try:
        st = os.stat(filename)
    except OSError:
        return None
    return {"version": CACHE_VERSION, "node": NODE, "size": st.st_size, "mtime_ns": st.st_mtime_ns,
            "shape": list(samples.shape), "dtype": str(samples.dtype), "divisor": float(divisor),
            "flipped": bool(samples.strides[0] < 0), "file": os.path.abspath(filename)}


def cache_paths(filename: str) -> list[Path]:
    source = Path(filename).resolve()
    digest = hashlib.sha1(str(source).encode("utf-8")).hexdigest()[:16]
    return [source.with_name(source.name + ".relief-lod.npz"),
            Path.home() / ".cache" / "relief" / "lod" / f"{source.name}-{digest}.npz"]


def cached_pyramid(samples: np.ndarray, divisor: float):
    """The pyramid from the cache if a valid one is there, else built and cached."""
    key = _cache_key(samples, divisor)
    if key is None:
        return node_pyramid(samples, divisor)
    text = json.dumps(key, sort_keys=True)
    for path in cache_paths(key["file"]):
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["key"]) == text:
                    return data["err"], data["lo"], data["hi"], data["dims"]
        except (OSError, ValueError, KeyError, EOFError):
            continue  # missing, unreadable or another version: build it
    pyramid = node_pyramid(samples, divisor)
    err, lo, hi, dims = pyramid
    for path in cache_paths(key["file"]):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path, lambda f: np.savez(f, key=np.array(text), err=err, lo=lo, hi=hi, dims=dims))
            break
        except (OSError, ReliefError):
            continue  # a read-only folder: try the next place; without a cache it is only slower
    return pyramid


def build_lod(samples: np.ndarray, divisor: float, max_height: float, cell_size: float, water: float | None,
              up_to: np.ndarray) -> TerrainLOD:
    """The terrain's level of detail over a heightmap's samples (the pyramid from the cache
    when the samples are a file's)."""
    return _lod(samples, divisor, cached_pyramid(samples, divisor), max_height, cell_size, water, up_to)


def build_streamed_lod(h: WorldHeights, max_height: float, cell_size: float, water: float | None,
                       up_to: np.ndarray) -> TerrainLOD:
    """The level of detail over a streamed world (its pyramid from the store)."""
    lod = _lod(h, 1.0, world_pyramid(h), max_height, cell_size, water, up_to)
    lod.stream = h
    return lod


# Up to this level the nodes across the water plane measure their flattened error exactly
# (over all their samples: a band along the shores, wider each level); above it, the raw error
# raised at the shore cells only (a bound, and a pass over a fraction of the map, not all of it).
SHORE_EXACT_LEVELS = 4


def shore_errors(samples, divisor: float, pyramid, water: float) -> np.ndarray:
    """The pyramid's node errors (normalised) for the surface the mesh draws, flattened under
    the water plane ``water``, against the flattened samples: a node wholly under the plane is
    drawn as it, exactly (0); one across it measures its error again
    (:func:`~.kernels.shore_error_kernel`); then monotone again. The raw pyramid stays what the
    cache keeps, and what the next water edit starts from."""
    err, lo, hi, dims = pyramid
    err = np.array(err, np.float32)
    offsets = np.concatenate([[0], np.cumsum(dims[:, 0] * dims[:, 1])]).astype(np.int64)
    below = None
    for level in range(len(dims)):
        k = slice(offsets[level], offsets[level + 1])
        shape = (int(dims[level][0]), int(dims[level][1]))
        here = err[k].reshape(shape)
        if level > 0:  # full resolution draws every sample as the flattened truth has it
            node_lo, node_hi = np.asarray(lo[k]).reshape(shape), np.asarray(hi[k]).reshape(shape)
            here[node_hi <= water] = 0.0
            shore_error_kernel(samples, float(divisor), float(water), level, level <= SHORE_EXACT_LEVELS,
                               node_lo, node_hi, here)
            monotone_kernel(below, here)
        below = here
    return err


def _lod(samples, divisor: float, pyramid, max_height: float, cell_size: float, water: float | None,
         up_to: np.ndarray, flat_err: np.ndarray | None = None) -> TerrainLOD:
    """The level of detail from a node pyramid (``flat_err``: its errors under this water,
    :func:`shore_errors`, when already known). A streamed world's errors stay the raw
    samples': correcting them at the shores would read the whole world."""
    err, lo, hi, dims = pyramid
    levels = len(dims)
    offsets = np.concatenate([[0], np.cumsum(dims[:, 0] * dims[:, 1])]).astype(np.int64)
    if water is not None and not isinstance(samples, WorldHeights):
        if flat_err is None:
            flat_err = shore_errors(samples, divisor, pyramid, water)
        err = flat_err
    else:
        flat_err = None
    scale = np.float32(max_height)
    err, lo, hi = err * scale, lo * scale, hi * scale
    if water is not None:
        # the mesh draws the water plane over what lies below it: a node's box must hold the
        # surface drawn, or one under water is culled while its water is in view
        level = np.float32(water * max_height)
        lo, hi = np.maximum(lo, level), np.maximum(hi, level)
    # A node's skirt closes the gap to a coarser neighbour: the gap along a shared edge is at
    # most the coarser node's error, and the errors grow with the level, so a skirt as deep as
    # the largest error two levels up covers neighbours up to two levels coarser; the top
    # levels take the largest error of all.
    level_max = [float(err[offsets[k]:offsets[k + 1]].max()) for k in range(levels)]
    skirt = np.array([max(level_max[min(level + 2, levels - 1)], 1e-3 * max_height) * 1.05 + 1e-3 * cell_size
                      for level in range(levels)])
    return TerrainLOD(samples=samples, divisor=float(divisor), max_height=float(max_height), cell_size=float(cell_size),
                      water=-1.0 if water is None else float(water), up_to=np.asarray(up_to, np.float32),
                      err=err, lo=lo, hi=hi, offsets=offsets, dims=dims, skirt=skirt, pyramid=tuple(pyramid),
                      flat_err=flat_err)


def world_pyramid(h: WorldHeights):
    """A world's node pyramid, as :func:`node_pyramid` gives it for a heightmap: levels 0..K
    (nodes up to a tile's size) as the build stored them, exact; the coarser ones from the mip
    at K, a bound: a node's error is at most its level-K nodes' largest error plus the largest
    distance from its surface to their vertices (both surfaces are flat on each level-K
    triangle, so that distance is largest at a vertex); lowest and highest samples exact."""
    stored = h.node_pyramid(NODE)
    if stored is None:
        stored = _pyramid_by_tiles(h)
    top = len(stored) - 1
    m_err, m_lo, m_hi, m_dims = node_pyramid(h.level_array(top), 1.0)
    if tuple(m_dims[0]) != stored[top].shape[1:]:
        raise ReliefError(f"{h.path}: lod/{top} holds {stored[top].shape[2]}x{stored[top].shape[1]} nodes, its "
                          f"height/{top} {m_dims[0][1]}x{m_dims[0][0]}: a damaged store; build it again")
    errs, los, his = [s[0] for s in stored], [s[1] for s in stored], [s[2] for s in stored]
    worst, low, high = stored[top][0], -stored[top][1], stored[top][2]
    at = int(m_dims[0][0] * m_dims[0][1])
    for shape in m_dims[1:]:
        shape = (int(shape[0]), int(shape[1]))
        worst, low, high = (_children_max(x, shape) for x in (worst, low, high))
        k = slice(at, at + shape[0] * shape[1])
        errs.append(worst + m_err[k].reshape(shape))
        los.append(-low)
        his.append(high)
        at += shape[0] * shape[1]
    dims = np.array([e.shape for e in errs], np.int64)
    return (np.concatenate([e.ravel() for e in errs]).astype(np.float32),
            np.concatenate([x.ravel() for x in los]).astype(np.float32),
            np.concatenate([x.ravel() for x in his]).astype(np.float32), dims)


def _children_max(fine: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    coarse = np.full(shape, -np.inf, np.float32)
    monotone_kernel(np.ascontiguousarray(fine, np.float32), coarse)
    return coarse


def tile_pyramid(tile: np.ndarray) -> list[np.ndarray]:
    """The node pyramid of one tile of a world (its nodes cover it exactly, borders included):
    per level, (3, ny, nx) float32 of the nodes' errors, lowest and highest samples, normalised,
    as the store keeps it in lod/0 .. lod/K."""
    err, lo, hi, dims = node_pyramid(np.ascontiguousarray(tile, np.float32), 1.0)
    out, at = [], 0
    for ny, nx in dims:
        k = slice(at, at + ny * nx)
        out.append(np.stack([err[k], lo[k], hi[k]]).reshape(3, ny, nx))
        at += ny * nx
    return out


def _pyramid_by_tiles(h: WorldHeights) -> list[np.ndarray]:
    """The pyramid of a world built before the store kept one: every tile read once, in turn."""
    import sys

    tiling = h.tiling
    print(f"relief: {h.path.name} was built before worlds kept their level-of-detail pyramid: reading it "
          f"whole to make one ({h.nbytes / 2**20:,.0f} MB; build the world again to open it at once)",
          file=sys.stderr, flush=True)
    out: list[np.ndarray] = []
    for ty, tx in tiling.tiles():
        r0, c0 = tiling.origin(ty, tx)
        parts = tile_pyramid(h.window(0, r0, r0 + tiling.tile_size, c0, c0 + tiling.tile_size))
        if not out:
            out = [np.empty((3, tiling.tiles_y * p.shape[1], tiling.tiles_x * p.shape[2]), np.float32) for p in parts]
        for level, part in enumerate(parts):
            ny, nx = part.shape[1:]
            out[level][:, ty * ny:(ty + 1) * ny, tx * nx:(tx + 1) * nx] = part
    return out


def select(lod: TerrainLOD, eye: np.ndarray, clip_from_world: np.ndarray, fov_y_deg: float, height_px: int,
           max_error_px: float, spacing_px: float = math.inf) -> np.ndarray:
    """The selected nodes, (n, 3) int64 rows of (level, i, j)."""
    k_factor = height_px / (2.0 * math.tan(math.radians(fov_y_deg) / 2.0))
    return _select(lod, eye, frustum_planes(clip_from_world), k_factor, max_error_px, spacing_px)


def _select(lod: TerrainLOD, eye, planes: np.ndarray, k_factor: float, tau: float, spacing: float,
            budget: int = MAX_NODES) -> np.ndarray:
    """Run the selection kernel into the LOD's node buffer; a view of the selected rows. When
    more than ``budget`` nodes would be needed (a rough map seen whole with a tight bound), the
    bound is relaxed by half again until they fit: the frame stays bounded, a little coarser."""
    rows, cols = lod.shape
    while True:
        n = select_kernel(lod.err, lod.lo, lod.hi, lod.offsets, lod.dims, lod.top, lod.cell_size, lod.skirt,
                          np.asarray(eye, np.float64), planes, float(k_factor), float(tau), float(spacing),
                          rows, cols, lod.nodes, lod.stack)
        if 0 <= n <= budget:
            return lod.nodes[:n]
        tau *= 1.5
        spacing *= 1.5


def node_keys(nodes: np.ndarray) -> np.ndarray:
    """One int64 per (level, i, j) row."""
    return (nodes[:, 0] << 42) | (nodes[:, 1] << 21) | nodes[:, 2]


def members(keys: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Which ``queries`` are among the sorted int64 ``keys`` (``np.isin``, by binary search: the
    selection asks six times a frame of about a thousand keys, and ``np.isin`` sorted both
    sides each time, a millisecond a frame in all)."""
    if len(keys) == 0:
        return np.zeros(len(queries), bool)
    return keys[np.minimum(np.searchsorted(keys, queries), len(keys) - 1)] == queries


def skirt_sides(keys: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """For the drawn nodes ``keys`` (:func:`node_keys`), the sides (bit masks, bit s for side s:
    top, right, bottom, left) along which a node needs its skirt: all but those on the map's
    border (no neighbour, no gap) and those shared with a drawn node of the same level, whose
    edge vertices are the same samples (no gap either). A side facing a finer or coarser node,
    or one not drawn, keeps its skirt: there the two surfaces' edges part."""
    rows, cols = shape
    field_bits = (1 << 21) - 1
    level, i, j = keys >> 42, (keys >> 21) & field_bits, keys & field_bits
    span = np.int64(NODE) << level
    sides = np.full(len(keys), ALL_SIDES, np.int64)
    drawn = np.sort(keys)
    for bit, (di, dj) in enumerate(((-1, 0), (0, 1), (1, 0), (0, -1))):
        ni, nj = i + di, j + dj
        border = (ni < 0) | (nj < 0) | (ni * span >= rows - 1) | (nj * span >= cols - 1)
        neighbour = (level << 42) | (np.maximum(ni, 0) << 21) | np.maximum(nj, 0)
        sides[border | members(drawn, neighbour)] &= ~(1 << bit)
    return sides


_LINEAGES = itertools.count()


class FrameMesh:
    """The frame's mesh, kept from frame to frame: a slot of vertices, triangles and a chunk per
    node. When the selection changes, only the nodes that came into view are built (into the
    slots of those that left, whose chunks are emptied); when more come than there are free
    slots, the buffers grow, keeping what they hold."""

    def __init__(self) -> None:
        self.capacity = 0
        self.keys = np.zeros(0, np.int64)  # the node in each slot, -1 for a free one
        self.sides = np.zeros(0, np.int64)  # the sides each slot's node hangs a skirt on (skirt_sides)
        self.mesh: Mesh | None = None
        # a streamed world's node windows (see window_mesh_kernel), kept to be refilled
        self.win = np.zeros(0, np.float32)
        self.slopes = np.zeros(0, np.float32)
        self.win_at = np.zeros((0, 7), np.int64)

    def _allocate(self, capacity: int) -> None:
        nv, nt = capacity * NODE_VERTICES, capacity * NODE_TRIANGLES
        self.mesh = Mesh(rows=1, cols=nv, world_pos=np.zeros((nv, 3), np.float32), normals=np.zeros((nv, 3), np.float32),
                         heights=np.zeros(nv, np.float32), band=np.zeros(nv, np.int32),
                         triangles=np.zeros((nt, 3), np.int32),
                         chunk_start=(np.arange(capacity, dtype=np.int32) * NODE_TRIANGLES),
                         chunk_end=(np.arange(capacity, dtype=np.int32) * NODE_TRIANGLES),
                         chunk_min=np.zeros((capacity, 3), np.float32), chunk_max=np.zeros((capacity, 3), np.float32),
                         vertex_group=NODE_VERTICES)
        self.capacity = capacity
        self.keys = np.full(capacity, -1, np.int64)
        self.sides = np.zeros(capacity, np.int64)
        self.mesh.lineage = next(_LINEAGES)

    def _grow(self, capacity: int) -> None:
        """More slots, the built ones copied over (their triangles' vertex numbers stay valid:
        slot k's vertices and triangles start at the same offsets in the bigger buffers)."""
        old, keys, sides = self.mesh, self.keys, self.sides
        self._allocate(capacity)
        new, n = self.mesh, len(keys)
        new.lineage, new.revision = old.lineage, old.revision
        nv, nt = n * NODE_VERTICES, n * NODE_TRIANGLES
        for name in ("world_pos", "normals", "heights", "band"):
            getattr(new, name)[:nv] = getattr(old, name)
        new.triangles[:nt] = old.triangles
        for name in ("chunk_start", "chunk_end", "chunk_min", "chunk_max"):
            getattr(new, name)[:n] = getattr(old, name)
        self.keys[:n] = keys
        self.sides[:n] = sides

    def update(self, lod: TerrainLOD, nodes: np.ndarray) -> tuple[Mesh, int]:
        """Make the mesh hold exactly ``nodes``; returns it and how many nodes were built."""
        keys = node_keys(nodes)
        # headroom for the nodes that come into view before others leave, generous since a
        # free slot costs only memory (the per-vertex passes compute the live slots, ``live``)
        # while growing rebuilds what a frame keeps per vertex
        capacity = len(nodes) + max(len(nodes) // 2, 64)
        if self.mesh is None:
            self._allocate(capacity)
        live = self.keys >= 0
        leaving = live & ~members(np.sort(keys), self.keys)
        self.keys[leaving] = -1
        m = self.mesh
        m.chunk_end[leaving] = m.chunk_start[leaving]  # an emptied slot draws nothing
        entering = ~members(np.sort(self.keys[self.keys >= 0]), keys)
        slots = np.flatnonzero(self.keys < 0)[: int(entering.sum())]
        if len(slots) < int(entering.sum()):  # more came than left: grow, keeping what is built
            self._grow(capacity)
            slots = np.flatnonzero(self.keys < 0)[: int(entering.sum())]
            m = self.mesh
        self.keys[slots] = keys[entering]
        built = np.ascontiguousarray(nodes[entering])
        if lod.stream is not None:
            self._fill_windows(lod.stream, built)
            rows, cols = lod.shape
            window_mesh_kernel(self.win, self.slopes, self.win_at, rows, cols, lod.max_height, lod.cell_size, lod.water,
                               lod.up_to, built, slots.astype(np.int64), len(built), lod.skirt, m.world_pos,
                               m.normals, m.heights, m.band, m.triangles, m.chunk_start, m.chunk_end, m.chunk_min,
                               m.chunk_max)
        else:
            frame_mesh_kernel(lod.samples, lod.divisor, lod.max_height, lod.cell_size, lod.water, lod.up_to, built,
                              slots.astype(np.int64), len(built), lod.skirt, m.world_pos, m.normals, m.heights,
                              m.band, m.triangles, m.chunk_start, m.chunk_end, m.chunk_min, m.chunk_max)
        self.sides[slots] = ALL_SIDES  # as the mesh kernels build a node
        self._trim_skirts(lod.shape)
        start = slots.astype(np.int64) * NODE_VERTICES
        m.rewritten = np.stack([start, start + NODE_VERTICES], axis=1)
        m.revision += 1
        used = np.flatnonzero(self.keys >= 0).astype(np.int64)
        m.live = runs_spans(used * NODE_VERTICES, used * NODE_VERTICES + USED_VERTICES[self.sides[used]])
        return m, len(built)

    def _trim_skirts(self, shape: tuple[int, int]) -> None:
        """Keep each node's skirts only where they can close a gap (:func:`skirt_sides`),
        rewriting the nodes whose sides changed (a neighbour came or went)."""
        live = np.flatnonzero(self.keys >= 0)
        sides = skirt_sides(self.keys[live], shape)
        changed = sides != self.sides[live]
        if changed.any():
            slots = np.ascontiguousarray(live[changed], np.int64)
            skirt_kernel(slots, np.ascontiguousarray(sides[changed]), self.mesh.triangles, self.mesh.chunk_end)
            self.sides[slots] = sides[changed]

    def _fill_windows(self, h: WorldHeights, nodes: np.ndarray) -> None:
        """Each node's window: the samples under it of the level it reads (the full resolution
        up to DIRECT_LEVELS, else its own mip level or the coarsest the world has), one more on
        every side for the normals, and the slopes stored there; read through the cache."""
        rows, cols = h.shape
        level = nodes[:, 0]
        mip = np.where(level <= DIRECT_LEVELS, 0, np.minimum(level, h.levels))
        span = np.int64(NODE) << level
        m_rows, m_cols = ((rows - 1) >> mip) + 1, ((cols - 1) >> mip) + 1
        r_lo, c_lo = nodes[:, 1] * span, nodes[:, 2] * span
        wr0 = np.maximum((r_lo >> mip) - 1, 0)
        wr1 = np.minimum((np.minimum(r_lo + span, rows - 1) >> mip) + 1, m_rows - 1) + 1
        wc0 = np.maximum((c_lo >> mip) - 1, 0)
        wc1 = np.minimum((np.minimum(c_lo + span, cols - 1) >> mip) + 1, m_cols - 1) + 1
        sizes = (wr1 - wr0) * (wc1 - wc0)
        at = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        sloped = np.isin(mip, np.array(h.slope_levels, np.int64)) & (mip > 0)
        s_at = np.concatenate([[0], np.cumsum(np.where(sloped, 2 * sizes, 0))]).astype(np.int64)
        if len(self.win) < at[-1]:
            self.win = np.zeros(int(at[-1] * 1.25) + 1, np.float32)
        if len(self.slopes) < s_at[-1]:
            self.slopes = np.zeros(int(s_at[-1] * 1.25) + 1, np.float32)
        if len(self.win_at) < len(nodes):
            self.win_at = np.zeros((len(nodes) + len(nodes) // 4 + 16, 7), np.int64)
        self.win_at[:len(nodes)] = np.stack([mip, at[:-1], wr0, wc0, wc1 - wc0, wr1 - wr0,
                                             np.where(sloped, s_at[:-1], -1)], 1)
        windows = [(int(mip[n]), int(wr0[n]), int(wr1[n]), int(wc0[n]), int(wc1[n])) for n in range(len(nodes))]
        h.prefetch([(*w, False) for w in windows] + [(*w, True) for w, s in zip(windows, sloped, strict=True) if s])
        for n, w in enumerate(windows):
            shape = (w[2] - w[1], w[4] - w[3])
            h.window(*w, out=self.win[at[n]:at[n + 1]].reshape(shape))
            if sloped[n]:
                h.window(*w, out=self.slopes[s_at[n]:s_at[n + 1]].reshape(2, *shape), slopes=True)


def frame_mesh(lod: TerrainLOD, nodes: np.ndarray) -> Mesh:
    """The nodes as one new mesh, node n in chunk n."""
    frame = FrameMesh()
    frame._allocate(len(nodes))
    return frame.update(lod, nodes)[0]


# The shadow map's casters: the light's own selection, made when the light (not the camera)
# moves, with errors within this fraction of a shadow-map texel and vertices at most this many
# texels apart.
CASTER_ERROR_TEXELS = 0.5
CASTER_SPACING_TEXELS = 2.0
# At most this many caster nodes (relaxing the bound past it): on a rough 16385² world the
# half-texel bound asked for 47 000 nodes (1.6 GB of caster mesh and light-space vertices);
# within 4096 it takes about a texel.
CASTER_BUDGET = 4096
FAR_AWAY = 1e7  # an eye this far along the light sees every node at (almost) the same distance


def caster_nodes(lod: TerrainLOD, direction: np.ndarray, shadow_map: int) -> np.ndarray:
    """The nodes a directional light's shadow map needs: errors and vertex spacing bounded in
    texels of a map fitted to the terrain, the same for every node (an orthographic view)."""
    lo, hi = lod.bounds()
    texel = float(np.linalg.norm(hi - lo)) / shadow_map
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    eye = (lo + hi) / 2.0 - d * FAR_AWAY
    return _select(lod, eye, np.zeros((0, 4), np.float64), FAR_AWAY / texel, CASTER_ERROR_TEXELS,
                   CASTER_SPACING_TEXELS, CASTER_BUDGET).copy()


def lod_of_heightmap(h, max_height: float, cell_size: float, water: float | None, up_to: np.ndarray,
                     previous: TerrainLOD | None = None) -> TerrainLOD:
    """:func:`build_lod` over a heightmap as the scene holds it: an array, or a
    :class:`~engine.heightmaps.MappedHeights` whose own samples are read in place. With
    ``previous``, the level of detail of the same heightmap under other shape settings (height,
    cell size, water, bands), its node pyramid is reused: it is of the samples alone, and
    building it again is a pass over the map per level (seconds on a big generated map, each
    time a panel slider moved)."""
    reuse = previous is not None and previous.source is h and bool(previous.pyramid)
    if isinstance(h, WorldHeights):
        if reuse:
            lod = _lod(h, 1.0, previous.pyramid, max_height, cell_size, water, up_to)
            lod.stream = h
        else:
            lod = build_streamed_lod(h, max_height, cell_size, water, up_to)
    else:
        samples, divisor = (h.raw, h.divisor) if hasattr(h, "raw") else (np.ascontiguousarray(h, np.float32), 1.0)
        if reuse:
            same_water = water is not None and previous.water == water  # a height or band edit
            lod = _lod(samples, divisor, previous.pyramid, max_height, cell_size, water, up_to,
                       previous.flat_err if same_water else None)
        else:
            lod = build_lod(samples, divisor, max_height, cell_size, water, up_to)
    lod.source = h
    return lod


def lod_enabled(world: World) -> bool:
    return world.resource("settings").lod_max_error_px > 0


def lod_build_system(world: World) -> None:
    """Build the node pyramid when the heightmap, its shape or the bands changed (LOD on)."""
    if not lod_enabled(world):
        return
    terrain = world.single("terrain_shape")
    if not world.has(terrain, "heightmap"):
        return
    if world.has(terrain, "lod") and not world.changed("heightmap", "terrain_shape", "materials"):
        return
    shape = world.row("terrain_shape", terrain)
    water = float(shape["water_level"])
    h = world.get(terrain, "heightmap")
    if isinstance(h, WorldHeights):
        h.cache.limit = int(world.resource("settings").lod_cache_mb) << 20
    # the same samples under other shape settings or bands: the node pyramid is still theirs
    previous = world.get(terrain, "lod") if world.has(terrain, "lod") and not world.changed("heightmap") else None
    world.put(terrain, "lod", lod_of_heightmap(h, float(shape["max_height"]),
                                               float(shape["cell_size"]), None if water < 0 else water,
                                               np.asarray(world.get(terrain, "materials")["up_to"], np.float32),
                                               previous))


def lod_select_system(world: World) -> None:
    """Pick the nodes the view needs and build the frame's mesh from them when the view or the
    terrain changed (keeping the mesh when the same nodes come out); pick the shadow map's
    casters when the light or the terrain changed."""
    if not lod_enabled(world):
        return
    terrain = world.single("terrain_shape")
    if not world.has(terrain, "lod"):
        return
    lod = world.get(terrain, "lod")
    if world.changed("lod", "camera", "settings") or not world.has(terrain, "mesh"):
        cam_row = world.row("camera")
        settings = world.resource("settings")
        clip_from_world = cam_row["clip_from_view"] @ cam_row["view_from_world"]
        nodes = select(lod, cam_row["position"], clip_from_world, float(cam_row["fov_y"]), settings.height,
                       settings.lod_max_error_px, SPACING_FACTOR * settings.lod_max_error_px)
        world.resource("frame_stats").counters["lod_nodes"] = int(len(nodes))
        if lod.drawn is None or world.changed("lod") or not np.array_equal(lod.drawn, nodes):
            lod.drawn = nodes.copy()
            mesh, built = lod.frame.update(lod, nodes)
            world.resource("frame_stats").counters["lod_nodes_built"] = built
            world.put(terrain, "mesh", mesh)
    _select_casters(world, terrain, lod)


def _select_casters(world: World, terrain: int, lod: TerrainLOD) -> None:
    """The shadow map's casters: a directional light's own selection when the light or the
    terrain changed; a point light (a perspective map from inside the scene) uses the frame's
    mesh, redrawing the map when it changes."""
    settings = world.resource("settings")
    if not settings.shadows:
        return
    if uses_field(settings):
        return  # heightfield shadows sweep the map's samples: no casters
    light_row = world.row("light")
    if int(light_row["kind"]) == LIGHT_POINT:
        if world.changed("mesh", "light") or not world.has(terrain, "shadow_caster"):
            world.put(terrain, "shadow_caster", world.get(terrain, "mesh"))
        return
    if world.has(terrain, "shadow_caster") and not world.changed("light", "lod", "settings") \
            and world.get(terrain, "shadow_caster") is not world.get(terrain, "mesh"):
        return
    world.put(terrain, "shadow_caster", frame_mesh(lod, caster_nodes(lod, light_row["direction"], settings.shadow_map)))


def install(world: World) -> None:
    """The LOD plugin: the terrain's ``lod`` store and its shadow casters (the frame's mesh
    goes into ``mesh``)."""
    world.register_array("lod")
    world.register_array("shadow_caster")


# The selection needs this frame's camera (the camera system ends the generation stage) and
# the shadow pass needs its mesh: first in the shadow stage.
SYSTEMS = (("generation", lod_build_system), ("shadow", lod_select_system))
