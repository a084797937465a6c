"""Terrain mesh from a heightmap: positions, normals, material bands, triangles, chunks.

Conventions (DESIGN.md): sample (r, c) sits at ``x = c * cell``, ``z = r * cell``,
``y = h[r, c] * max_height``; cell (r, c) is split along the diagonal (r, c)–(r+1, c+1) into
the triangles (r, c)(r+1, c+1)(r, c+1) and (r, c)(r+1, c)(r+1, c+1), both wound so their
normal points to +y (counter-clockwise seen from above) and both starting at (r, c).

Triangles are ordered by square chunks of ``CHUNK`` cells; each chunk has a world-space
bounding box, so the renderer can cull whole chunks against the view frustum.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import prange

from relief.engine.jit import kernel, parallel_kernel

CHUNK = 16  # cells per chunk side: 512 triangles, small enough to cull tightly
SPAN = 4096  # points per piece of work when a pass shares an array out between its threads


def spans(n: int, start: int = 0) -> np.ndarray:
    """[start, n) as (M, 2) int64 ranges of at most SPAN points, the pieces a per-point kernel
    shares out (``for s in prange(M): for i in range(ranges[s, 0], ranges[s, 1])``)."""
    lo = np.arange(start, n, SPAN, dtype=np.int64)
    return np.stack([lo, np.minimum(lo + SPAN, n)], axis=1)


def runs_spans(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Ranges [starts[k], ends[k]) (sorted, disjoint) with touching ones merged, as pieces of at
    most SPAN points, (M, 2) int64 (vectorised: a frame mesh has a range per node, hundreds,
    every time its selection changes)."""
    starts, ends = np.asarray(starts, np.int64), np.asarray(ends, np.int64)
    if len(starts) == 0:
        return np.zeros((0, 2), np.int64)
    new_run = np.ones(len(starts), bool)
    new_run[1:] = starts[1:] != ends[:-1]
    lo, hi = starts[new_run], ends[np.append(new_run[1:], True)]
    pieces = (hi - lo + SPAN - 1) // SPAN
    first = np.repeat(lo, pieces) + SPAN * (np.arange(int(pieces.sum())) - np.repeat(np.cumsum(pieces) - pieces, pieces))
    return np.stack([first, np.minimum(first + SPAN, np.repeat(hi, pieces))], axis=1)


@dataclass
class Mesh:
    """The terrain's mesh buffers (all C-contiguous).

    Attributes
    ----------
    rows, cols : int
        Vertex grid shape (after the ``detail`` step).
    world_pos : (N, 3) float32
    normals : (N, 3) float32, unit length
    heights : (N,) float32, normalised height of each vertex
    band : (N,) int32, material band index of each vertex
    triangles : (T, 3) int32, vertex indices, front faces counter-clockwise seen from above
    chunk_start, chunk_end : (K,) int32, the triangle range of each chunk
    chunk_min, chunk_max : (K, 3) float32, each chunk's bounding box
    revision : int, how many times the buffers were rewritten in place (the level of detail's
        frame mesh, node by node)
    rewritten : (M, 2) int64 or None, the vertex ranges [start, end) the last rewrite changed
        (None: the whole mesh is new); what a system keeping per-vertex data redoes
    lineage : int, shared by a frame mesh and the bigger buffers it grew into, which keep its
        vertices at the same indices and count its revisions on: per-vertex data kept for the
        smaller one stays valid for them (-1: not a frame mesh)
    live : (M, 2) int64 or None, the vertex ranges [start, end) the triangles use, in pieces of
        at most SPAN (a frame mesh's built slots; None: every vertex): what the per-vertex
        passes (vertex stage, shading, haze, shadow receivers) compute, see :func:`work_spans`
    vertex_group : int, when each chunk k owns the vertices [k g, (k + 1) g), that g (a frame
        mesh's slots, one node each); 0 when chunks share vertices
    """

    rows: int
    cols: int
    world_pos: np.ndarray
    normals: np.ndarray
    heights: np.ndarray
    band: np.ndarray
    triangles: np.ndarray
    chunk_start: np.ndarray
    chunk_end: np.ndarray
    chunk_min: np.ndarray
    chunk_max: np.ndarray
    revision: int = 0
    rewritten: np.ndarray | None = None
    lineage: int = -1  # the same for a frame mesh and the bigger copies it grows into (-1: none)
    live: np.ndarray | None = None
    vertex_group: int = 0

    @property
    def n_vertices(self) -> int:
        return self.rows * self.cols

    def work_spans(self) -> np.ndarray:
        """The vertex ranges the per-vertex passes compute (:attr:`live`; every vertex when it
        is None), in pieces of at most SPAN."""
        if self.live is None:
            self.live = spans(self.n_vertices)
        return self.live

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def n_live_triangles(self) -> int:
        """The triangles the chunks hold: all of them, but for a frame mesh's emptied and spare
        slots."""
        return int((self.chunk_end.astype(np.int64) - self.chunk_start).sum())

    @property
    def n_chunks(self) -> int:
        return int(self.chunk_start.shape[0])


def grid_shape(mesh: Mesh) -> np.ndarray:
    """(rows, cols) int64 of a grid mesh's vertices as :func:`build_mesh` lists its triangles
    (cells CHUNK x CHUNK a chunk, row by row), which both passes set up a row of cells at a time;
    (0, 0) for a frame mesh of the level of detail (its chunks are its nodes, ``rows`` 1)."""
    grid = mesh.rows > 1 and mesh.cols > 1 and not mesh.vertex_group \
        and mesh.n_triangles == 2 * (mesh.rows - 1) * (mesh.cols - 1)
    return np.array([mesh.rows, mesh.cols] if grid else [0, 0], np.int64)


@parallel_kernel
def _positions_normals_kernel(h, spacing, max_height, world_pos, normals):
    rows, cols = h.shape
    for r_ in prange(rows):
        r = np.int64(r_)  # prange indices may be unsigned; the border arithmetic needs signed
        for c in range(cols):
            i = r * cols + c
            world_pos[i, 0] = np.float32(c * spacing)
            world_pos[i, 1] = np.float32(h[r, c] * max_height)
            world_pos[i, 2] = np.float32(r * spacing)
            # Central differences of world heights, one-sided at the borders.
            c0 = c - 1 if c > 0 else c
            c1 = c + 1 if c < cols - 1 else c
            r0 = r - 1 if r > 0 else r
            r1 = r + 1 if r < rows - 1 else r
            dydx = (np.float64(h[r, c1]) - h[r, c0]) * max_height / ((c1 - c0) * spacing)
            dydz = (np.float64(h[r1, c]) - h[r0, c]) * max_height / ((r1 - r0) * spacing)
            inv = 1.0 / np.sqrt(dydx * dydx + 1.0 + dydz * dydz)
            normals[i, 0] = np.float32(-dydx * inv)
            normals[i, 1] = np.float32(inv)
            normals[i, 2] = np.float32(-dydz * inv)


@kernel
def _triangles_kernel(rows, cols, chunk, world_pos, triangles, chunk_start, chunk_end, chunk_min, chunk_max):
    cells_r = rows - 1
    cells_c = cols - 1
    n_cr = (cells_r + chunk - 1) // chunk
    n_cc = (cells_c + chunk - 1) // chunk
    t = 0
    k = 0
    for cr in range(n_cr):
        for cc in range(n_cc):
            chunk_start[k] = t
            r_lo = cr * chunk
            r_hi = min(r_lo + chunk, cells_r)
            c_lo = cc * chunk
            c_hi = min(c_lo + chunk, cells_c)
            for r in range(r_lo, r_hi):
                for c in range(c_lo, c_hi):
                    a = r * cols + c
                    b = a + 1
                    d = a + cols
                    e = d + 1
                    triangles[t, 0] = a
                    triangles[t, 1] = e
                    triangles[t, 2] = b
                    triangles[t + 1, 0] = a
                    triangles[t + 1, 1] = d
                    triangles[t + 1, 2] = e
                    t += 2
            chunk_end[k] = t
            for axis in range(3):
                lo = np.inf
                hi = -np.inf
                for r in range(r_lo, r_hi + 1):
                    for c in range(c_lo, c_hi + 1):
                        v = world_pos[r * cols + c, axis]
                        lo = min(lo, v)
                        hi = max(hi, v)
                chunk_min[k, axis] = lo
                chunk_max[k, axis] = hi
            k += 1


def surface_normals(h: np.ndarray, spacing: float, max_height: float) -> np.ndarray:
    """Unit normals ``(H, W, 3) float32`` of heightmap ``h`` (DESIGN.md: central differences of
    world heights, one-sided at the borders), without building a mesh."""
    h = np.ascontiguousarray(h, np.float32)
    n = h.shape[0] * h.shape[1]
    world_pos = np.empty((n, 3), np.float32)
    normals = np.empty((n, 3), np.float32)
    _positions_normals_kernel(h, float(spacing), float(max_height), world_pos, normals)
    return normals.reshape(h.shape[0], h.shape[1], 3)


def assign_bands(heights: np.ndarray, up_to: np.ndarray) -> np.ndarray:
    """Material band of each height: the first band with ``h <= up_to``, else the last."""
    up_to = np.asarray(up_to, np.float32)
    band = np.full(heights.shape, len(up_to) - 1, np.int32)
    for i in range(len(up_to) - 1, -1, -1):  # earlier bands overwrite later ones
        band[heights <= up_to[i]] = i
    return band


def _grid_chunks(rows: int, cols: int, world_pos: np.ndarray) -> tuple[np.ndarray, ...]:
    """The triangles of a rows x cols vertex grid, chunk by chunk, and each chunk's triangle
    range and bounding box (of ``world_pos``, (rows * cols, 3) float32)."""
    n_chunks = ((rows - 2) // CHUNK + 1) * ((cols - 2) // CHUNK + 1)
    triangles = np.empty((2 * (rows - 1) * (cols - 1), 3), np.int32)
    chunk_start = np.empty(n_chunks, np.int32)
    chunk_end = np.empty(n_chunks, np.int32)
    chunk_min = np.empty((n_chunks, 3), np.float32)
    chunk_max = np.empty((n_chunks, 3), np.float32)
    _triangles_kernel(rows, cols, CHUNK, world_pos, triangles, chunk_start, chunk_end, chunk_min, chunk_max)
    return triangles, chunk_start, chunk_end, chunk_min, chunk_max


def grid_triangles(rows: int, cols: int, world_pos: np.ndarray) -> np.ndarray:
    """(2 (rows - 1)(cols - 1), 3) int32: the triangles of a rows x cols vertex grid in the
    order :func:`build_mesh` gives them (chunk by chunk); ``world_pos`` only bounds the chunks."""
    return _grid_chunks(rows, cols, world_pos)[0]


def build_mesh(h: np.ndarray, detail: int, cell_size: float, max_height: float, up_to: np.ndarray,
               water_level: float | None = None) -> Mesh:
    """Mesh ``h[::detail, ::detail]`` (DESIGN.md triangulation and normals).

    Parameters
    ----------
    h : (R, C) float32 normalised heightmap
    detail : int, mesh step (1 = every sample)
    cell_size : float, world distance between neighbouring samples of ``h``
    max_height : float, world height of ``h = 1``
    up_to : (B,) float, upper edge of each material band
    water_level : float or None, normalised height below which the surface is a flat water
        plane (the bands still follow the true height, so deep and shallow water differ)
    """
    sub = np.ascontiguousarray(h[::detail, ::detail], dtype=np.float32)
    rows, cols = sub.shape
    if rows < 2 or cols < 2:
        raise ValueError(f"a {h.shape} heightmap at detail {detail} has fewer than 2x2 vertices")
    n = rows * cols
    world_pos = np.empty((n, 3), np.float32)
    normals = np.empty((n, 3), np.float32)
    surface = sub if water_level is None else np.maximum(sub, np.float32(water_level))
    _positions_normals_kernel(surface, float(cell_size) * detail, float(max_height), world_pos, normals)
    triangles, chunk_start, chunk_end, chunk_min, chunk_max = _grid_chunks(rows, cols, world_pos)
    heights = sub.ravel()
    return Mesh(
        rows=rows,
        cols=cols,
        world_pos=world_pos,
        normals=normals,
        heights=heights,
        band=assign_bands(heights, up_to),
        triangles=triangles,
        chunk_start=chunk_start,
        chunk_end=chunk_end,
        chunk_min=chunk_min,
        chunk_max=chunk_max,
    )
