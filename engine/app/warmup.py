"""Halving the first launch: compile the raster stage in a helper process.

numba compiles a kernel the first time it is called and caches the machine code on disk, so
only the very first launch pays — about 20–30 s on two cores, one kernel after another, since
compiling is single-threaded. When the raster kernels' cache is cold, :func:`start` runs this
module as a helper process that compiles the raster stage's kernels (about half of the work)
while the launching process compiles the rest (generation, shadows, shading) on the way to its
first frame; :meth:`Helper.system`, scheduled just before the raster stage, waits for the helper
so that the raster kernels load from the cache it wrote instead of compiling a second time.

The helper calls the kernels with tiny arrays of the same types as the real frame's, which
compiles exactly the variants the frame needs (``tests/engine/test_warmup.py`` checks that the
frame then compiles none of them). If the helper fails, the frame compiles them itself.

    python -m relief.engine.app.warmup        # what the helper runs (compiles the raster stage, exits)
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from relief.engine.world import World


def compile_raster_stage() -> None:
    """Call every kernel of the vertex and raster systems (and the sky's, which follows them)
    once, with the frame's argument types."""
    from relief.engine.transform import frustum_planes, look_at, perspective
    from relief.systems.raster import draw_triangles
    from relief.systems.raster.kernels import cull_chunks_kernel
    from relief.systems.raster.primitives import chunk_rows_kernel

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]], np.float32)
    tris = np.array([[0, 3, 1], [0, 2, 3]], np.int32)
    clip_from_world = perspective(60.0, 1.0, 0.1, 100.0) @ look_at((0.5, 2.0, 3.0), (0.5, 0.0, 0.5), (0.0, 1.0, 0.0))
    draw_triangles(pos, tris, np.full((4, 3), 100.0, np.float32), clip_from_world, 8, 8)  # vertex, varyings, raster
    lo, hi = pos.min(axis=0)[None, :], pos.max(axis=0)[None, :]
    start, end = np.zeros(1, np.int32), np.full(1, 2, np.int32)
    cull_chunks_kernel(lo, hi, start, end, frustum_planes(clip_from_world), np.empty(1, np.int32), np.zeros(2, np.int64))
    chunk_rows_kernel(lo, hi, clip_from_world, 8, np.empty((1, 2), np.int64))
    # the sky, painted after the raster in the same stage
    from relief.systems.atmosphere import sky_gradient, sky_kernel

    zenith = np.full(3, 100.0, np.float32)
    sky_kernel(np.zeros((2, 2, 3), np.uint8), np.full((2, 2), np.inf, np.float32), np.eye(3), np.ones(2),
               sky_gradient(zenith, zenith, 4), np.array([0.0, 1.0, 0.0]), zenith, True)


class Helper:
    """The helper process; :meth:`system` (a system for the schedule) waits for it once."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.process = process
        self.done = False

    def wait(self) -> None:
        if not self.done:
            self.process.wait()
            self.done = True

    def system(self, world: World) -> None:
        self.wait()


def cache_warm() -> bool | None:
    """Whether the raster kernel is in numba's disk cache (this launch loads rather than
    compiles); None when numba does not say."""
    from relief.engine.jit import cache_is_warm
    from relief.systems.raster.kernels import raster_kernel

    return cache_is_warm(raster_kernel)


def start() -> Helper | None:
    """Start the helper if the raster kernels are not in numba's disk cache; None if they are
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
    compile_raster_stage()
