"""Halving the first launch: compile the raster kernel in a helper process.

numba compiles a kernel the first time it is called and caches the machine code on disk, so
only the very first launch pays — about 15–20 s on two cores, one kernel after another, since
compiling is single-threaded. The raster kernel alone (the triangle fill, with its clipping
path) is the longest of them: about as long as everything else a first frame compiles
(generation, shading, shadows and the raster stage's small kernels) together. When its cache is
cold, :func:`start` runs this module as a helper process that compiles just that kernel while
the launching process compiles the rest on the way to its first frame; :meth:`Helper.system`,
scheduled just before the raster stage, compiles the stage's small kernels
(:func:`compile_stage_rest`) and then waits for the helper, so that the raster kernel loads
from the cache it wrote instead of compiling a second time.

The helper calls the kernel with tiny arrays of the same types as the real frame's, which
compiles exactly the variant the frame needs (``tests/engine/app/test_warmup.py`` checks that
the frame then compiles none of what the two processes compiled). If the helper fails, the
frame compiles the kernel itself.

    python -m relief.engine.app.warmup        # what the helper runs (compiles the raster kernel, exits)
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from relief.engine.world import World


def _tiny_mesh():
    """Two grey triangles over an 8 x 8 target, the raster stage's buffers sized for them, and
    a camera: arrays of the types a real frame's are."""
    from relief.engine.transform import look_at, perspective
    from relief.systems.raster import RasterBuffers

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], np.float32)
    tris = np.array([[0, 3, 1], [0, 2, 3]], np.int32)
    clip_from_world = perspective(60.0, 1.0, 0.1, 100.0) @ look_at((0.5, 2.0, 3.0), (0.5, 0.0, 0.5), (0.0, 1.0, 0.0))
    colors = np.full((len(pos), 3), 100.0, np.float32)
    return pos, tris, colors, clip_from_world, RasterBuffers.one_chunk(len(pos), len(tris), 8, 1)


def compile_raster_kernel() -> None:
    """Call the raster kernel once with the frame's argument types (what the helper does).
    The vertex stage's outputs are written by hand, so that no other kernel compiles here."""
    from relief.systems.raster.kernels import raster_kernel
    from relief.systems.raster.primitives import SUBPIXEL

    pos, tris, colors, _, buffers = _tiny_mesh()
    buffers.clip[:] = 1.0
    buffers.screen[:] = np.array([[1, 1], [6, 1], [1, 6], [6, 6]], np.int64) * SUBPIXEL
    buffers.inv_w[:] = 1.0
    buffers.outcode[:] = 0
    buffers.bounds[:] = (0, 8)
    none = buffers.no_colors
    color, depth = np.empty((8, 8, 3), np.uint8), np.full((8, 8), np.inf, np.float32)
    raster_kernel(*buffers.raster_args(tris, np.zeros(1, np.int32), colors, none, none, none, False, None, 0,
                                       float(np.inf), np.zeros(3, np.int64), color, depth, False))


def compile_stage_rest() -> None:
    """Call the raster stage's other kernels (vertex stage, culling, varyings, band split, and
    the sky painted after the fill) once with the frame's argument types: what the launching
    process compiles while the helper compiles the raster kernel (or loads, when cached)."""
    from relief.engine.transform import frustum_planes
    from relief.systems.atmosphere import sky_gradient, sky_kernel
    from relief.systems.generation.mesh import spans
    from relief.systems.raster.kernels import cull_chunks_kernel, vertex_kernel
    from relief.systems.raster.primitives import chunk_rows_kernel

    pos, tris, colors, clip_from_world, buffers = _tiny_mesh()
    ranges = spans(len(pos))
    vertex_kernel(ranges, pos, np.asarray(clip_from_world, np.float64), 8, 8, buffers.clip, buffers.screen,
                  buffers.inv_w, buffers.outcode)
    buffers.prepare(ranges, colors, buffers.no_colors, False, None, False)
    lo, hi = pos.min(axis=0)[None, :], pos.max(axis=0)[None, :]
    start, end = np.zeros(1, np.int32), np.full(1, len(tris), np.int32)
    cull_chunks_kernel(lo, hi, start, end, frustum_planes(clip_from_world), np.empty(1, np.int32), np.zeros(2, np.int64))
    chunk_rows_kernel(lo, hi, clip_from_world, 8, np.empty((1, 2), np.int64))
    zenith = np.full(3, 100.0, np.float32)
    sky_kernel(np.zeros((2, 2, 3), np.uint8), np.full((2, 2), np.inf, np.float32), np.eye(3), np.ones(2),
               sky_gradient(zenith, zenith, 4), np.array([0.0, 1.0, 0.0]), zenith, True)


class Helper:
    """The helper process; :meth:`system` (a system for the schedule) compiles the raster
    stage's small kernels in this process, then waits for the helper, once."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.process = process
        self.done = False

    def wait(self) -> None:
        if not self.done:
            self.process.wait()
            self.done = True

    def system(self, world: World) -> None:
        if not self.done:
            compile_stage_rest()  # while the helper compiles the raster kernel
        self.wait()


def cache_warm() -> bool | None:
    """Whether the raster kernel is in numba's disk cache (this launch loads rather than
    compiles); None when numba does not say."""
    from relief.engine.jit import cache_is_warm
    from relief.systems.raster.kernels import raster_kernel

    return cache_is_warm(raster_kernel)


def start() -> Helper | None:
    """Start the helper if the raster kernel is not in numba's disk cache; None if it is
    (or if ``RELIEF_NO_COMPILE_HELPER`` is set, or numba does not say)."""
    if os.environ.get("RELIEF_NO_COMPILE_HELPER") or cache_warm() is not False:
        return None
    try:
        process = subprocess.Popen([sys.executable, "-m", "relief.engine.app.warmup"], stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None  # no helper: this process compiles everything, as it would anyway
    return Helper(process)


if __name__ == "__main__":
    compile_raster_kernel()
