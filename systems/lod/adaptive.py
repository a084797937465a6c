"""An adaptive mesh for export (``relief export -o terrain.glb --max-error E``): the level of
detail's quadtree cut once, by world-space error instead of screen pixels, into one mesh with
shared vertices and no skirts.

The nodes are the coarsest whose geometric error (the largest vertical distance between a
node's surface and the full-resolution samples under it) is at most E. Neighbouring nodes of
different levels meet in T-junctions: a vertex of the finer node that lies along the coarser
node's edge, between two of its vertices, is moved onto that edge (its height interpolated
between theirs, coarsest edges first), so the two surfaces meet exactly and no crack opens.
Every other vertex is a heightmap sample, with the full-resolution normal and band there.
"""

from __future__ import annotations

import math

import numpy as np

from relief.systems.generation.mesh import Mesh

from .kernels import NODE, select_kernel

FAR_AWAY = 1e9


def error_nodes(lod, max_error: float, budget: int) -> tuple[np.ndarray, float]:
    """The coarsest nodes within ``max_error`` world units, and the bound they meet (relaxed by
    half again while more than ``budget`` nodes would be needed)."""
    rows, cols = lod.shape
    lo, hi = lod.bounds()
    eye = (lo + hi) / 2.0 + np.array([0.0, FAR_AWAY, 0.0])
    bound = max(float(max_error), 1e-9)
    while True:
        # seen from this far, every node is at (almost) the same distance: the projected error
        # K * err / D is err / bound
        n = select_kernel(lod.err, lod.lo, lod.hi, lod.offsets, lod.dims, lod.top, lod.cell_size, lod.skirt,
                          eye, np.zeros((0, 4), np.float64), FAR_AWAY / bound, 1.0, math.inf,
                          rows, cols, lod.nodes, lod.stack)
        if 0 <= n <= budget:
            return lod.nodes[:n].copy(), bound
        bound *= 1.5


def _surface(lod, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Normalised surface heights at samples (r, c) (water flattened, as the renderer draws)."""
    y = np.asarray(lod.samples[r, c], np.float64) / lod.divisor
    return np.maximum(y, lod.water) if lod.water >= 0 else y


def adaptive_mesh(lod, max_error: float, budget: int) -> tuple[Mesh, float]:
    """The mesh of :func:`error_nodes` (rows = 1: not a grid) and the error bound it meets."""
    nodes, bound = error_nodes(lod, max_error, budget)
    rows, cols = lod.shape
    # Every node's (NODE + 1)² grid of sample coordinates, clamped at the far edges.
    a = np.arange(NODE + 1, dtype=np.int64)
    step = (np.int64(1) << nodes[:, 0])[:, None]
    span = NODE * step
    node_r = np.minimum(nodes[:, 1:2] * span + a[None, :] * step, rows - 1)  # (n, NODE + 1)
    node_c = np.minimum(nodes[:, 2:3] * span + a[None, :] * step, cols - 1)
    grid_r = np.broadcast_to(node_r[:, :, None], (len(nodes), NODE + 1, NODE + 1))
    grid_c = np.broadcast_to(node_c[:, None, :], (len(nodes), NODE + 1, NODE + 1))
    keys = (grid_r * cols + grid_c).reshape(len(nodes), -1)
    unique, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(keys.shape)
    vr, vc = unique // cols, unique % cols
    y = _surface(lod, vr, vc)
    y = _close_t_junctions(lod, nodes, vr, vc, y, unique)
    # Two triangles a cell, the full mesh's diagonal: (a, e, b) and (a, d, e).
    g = inverse.reshape(len(nodes), NODE + 1, NODE + 1)
    va, vb, vd, ve = g[:, :-1, :-1], g[:, :-1, 1:], g[:, 1:, :-1], g[:, 1:, 1:]
    tris = np.concatenate([np.stack([va, ve, vb], -1).reshape(-1, 3), np.stack([va, vd, ve], -1).reshape(-1, 3)])
    degenerate = (tris[:, 0] == tris[:, 1]) | (tris[:, 1] == tris[:, 2]) | (tris[:, 0] == tris[:, 2])
    tris = tris[~degenerate]  # cells squeezed to nothing where a node is clamped at the far edge
    world_pos = np.stack([vc * lod.cell_size, y * lod.max_height, vr * lod.cell_size], 1).astype(np.float32)
    normals = _normals(lod, vr, vc)
    # bands follow the true height under water too (deep and shallow water differ), as the full mesh's
    band = np.searchsorted(lod.up_to, (np.asarray(lod.samples[vr, vc], np.float64) / lod.divisor).astype(np.float32),
                           side="left")
    band = np.minimum(band, len(lod.up_to) - 1).astype(np.int32)
    n_t = len(tris)
    mesh = Mesh(rows=1, cols=len(unique), world_pos=world_pos, normals=normals, heights=y.astype(np.float32),
                band=band, triangles=tris.astype(np.int32), chunk_start=np.zeros(1, np.int32),
                chunk_end=np.full(1, n_t, np.int32), chunk_min=world_pos.min(0, keepdims=True),
                chunk_max=world_pos.max(0, keepdims=True))
    return mesh, bound


def _close_t_junctions(lod, nodes, vr, vc, y, unique) -> np.ndarray:
    """Move every vertex that lies along a coarser node's edge, between two of its vertices,
    onto that edge: coarsest edges first, so that an edge's own ends are final when its middle
    vertices are placed."""
    rows, cols = lod.shape
    # The level of the node that covers each level-0 block.
    blocks = np.zeros((-(-(rows - 1) // NODE), -(-(cols - 1) // NODE)), np.int64)
    for level, i, j in nodes:
        n = 1 << int(level)
        blocks[i * n:(i + 1) * n, j * n:(j + 1) * n] = level
    y = y.copy()
    # For each vertex, the coarsest node beside it along whose edge it lies mid-way.
    snap_level = np.full(len(vr), -1, np.int64)
    for dr in (-1, 0):
        for dc in (-1, 0):
            br = np.clip((vr + dr) // NODE, 0, blocks.shape[0] - 1)
            bc = np.clip((vc + dc) // NODE, 0, blocks.shape[1] - 1)
            level = blocks[br, bc]
            s = np.int64(1) << level
            on_grid = ((vr % s == 0) | (vr == rows - 1)) & ((vc % s == 0) | (vc == cols - 1))
            snap_level = np.where(~on_grid & (level > snap_level), level, snap_level)
    for level in sorted(set(snap_level[snap_level >= 0].tolist()), reverse=True):
        pick = np.flatnonzero(snap_level == level)
        s = np.int64(1) << level
        r, c = vr[pick], vc[pick]
        along_c = (r % s == 0) | (r == rows - 1)  # on a row line of the coarse grid: between columns
        r0 = np.where(along_c, r, r - r % s)
        c0 = np.where(along_c, c - c % s, c)
        r1 = np.where(along_c, r, np.minimum(r0 + s, rows - 1))
        c1 = np.where(along_c, np.minimum(c0 + s, cols - 1), c)
        t = np.where(along_c, (c - c0) / np.maximum(c1 - c0, 1), (r - r0) / np.maximum(r1 - r0, 1))
        # the edge's ends are the coarse node's own vertices, so they are among the mesh's
        y0 = y[np.searchsorted(unique, r0 * cols + c0)]
        y1 = y[np.searchsorted(unique, r1 * cols + c1)]
        y[pick] = y0 + t * (y1 - y0)
    return y


def _normals(lod, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Full-resolution normals at samples (r, c): central differences of world heights
    (one-sided at the borders), as the full mesh's."""
    rows, cols = lod.shape
    rp, rm = np.minimum(r + 1, rows - 1), np.maximum(r - 1, 0)
    cp, cm = np.minimum(c + 1, cols - 1), np.maximum(c - 1, 0)
    dx = (_surface(lod, r, cp) - _surface(lod, r, cm)) * lod.max_height
    dz = (_surface(lod, rp, c) - _surface(lod, rm, c)) * lod.max_height
    n = np.stack([-dx / ((cp - cm) * lod.cell_size), np.ones(len(r)), -dz / ((rp - rm) * lod.cell_size)], 1)
    return (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
