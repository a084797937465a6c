"""Halving the first launch: compile the raster kernel in a helper process.

numba compiles a kernel the first time it is called and caches the machine code on disk, so
only the very first launch pays, one kernel after another, since compiling is single-threaded.
The raster kernel alone (the triangle fill, with its clipping path) is the longest of them.
When its cache is cold, :func:`start` runs this module as a helper process that compiles it
while the launching process compiles the rest on the way to its first frame. The raster
stage's small kernels (:data:`STAGE_REST`) go to whichever process has time: the helper takes
them from the end once the raster kernel is done, and :meth:`Helper.system`, scheduled just
before the raster stage, from the start, each process claiming a kernel (a file in a directory
the two share) before compiling it; then the launch waits for the helper to say it is
:data:`READY`, so that what the helper compiled loads from the cache it wrote instead of
compiling a second time.

The launch that waits deals the raster's bands to its own threads (``draw_bands`` on
:func:`relief.engine.threads.run_on_threads`, triangles one by one): numba's parallel loop over
the bands, which every later launch uses, with its band kernel that draws a grid cell's two
triangles in one pass, takes about 13 s more to compile. The helper compiles that loop after
it is ready, for the next launch, while the first one draws (on one of the cores: the first
launch's frames are slower until it is done); a launch that finds only the band kernel cached
starts a helper for the loop alone, and of two such helpers one compiles it, the other leaves
it to that one (:func:`compile_loop_once`).

The helper calls the kernels with tiny arrays of the same types as the real frame's, which
compiles exactly the variants the frame needs (``tests/engine/app/test_warmup.py`` checks that
the frame then compiles none of what the two processes compiled). If the helper fails, the
frame compiles what it left itself.

    python -m relief.engine.app.warmup [CLAIMS]   # what the helper runs (compiles, says ready, compiles the loop, exits)
"""

from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from types import SimpleNamespace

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


def compile_raster_kernel(parallel_loop: bool = False) -> None:
    """Call the raster kernel once with the frame's argument types (what the helper does): the
    band kernel as a first launch's own threads call it (:func:`~relief.systems.raster.kernels.draw_bands`),
    or with ``parallel_loop`` numba's loop over it that every later launch calls
    (:func:`~relief.systems.raster.kernels.raster_bands`). The vertex stage's outputs are
    written by hand, so that no other kernel compiles here."""
    from relief.engine.jit import reset_claims
    from relief.systems.raster.kernels import draw_bands, raster_bands
    from relief.systems.raster.primitives import SUBPIXEL

    pos, tris, colors, _, buffers = _tiny_mesh()
    buffers.clip[:] = 1.0
    buffers.screen[:] = np.array([[1, 1], [6, 1], [1, 6], [6, 6]], np.int64) * SUBPIXEL
    buffers.inv_w[:] = 1.0
    buffers.outcode[:] = 0
    buffers.bounds[:] = (0, 8)
    none = buffers.no_colors
    color, depth = np.empty((8, 8, 3), np.uint8), np.full((8, 8), np.inf, np.float32)
    args = buffers.raster_args(tris, np.zeros(1, np.int32), colors, none, none, none, False, None, 0, float(np.inf),
                               np.zeros(3, np.int64), color, depth, False)
    reset_claims(buffers.claims, 1)
    (raster_bands if parallel_loop else draw_bands)(*args)


def compile_light_classes() -> None:
    """Call the shadow map's triangle classes kernel once with the frame's argument types
    (:meth:`relief.systems.shadow.ShadowMap.classify`), one of :data:`LATE`."""
    from relief.systems.shadow.kernels import light_classes_kernel

    _, tris, _, _, _ = _tiny_mesh()
    light_tex = np.array([[0.5, 0.5, 0.5, 1.0], [3.5, 0.5, 0.5, 1.0], [0.5, 3.5, 0.5, 1.0], [3.5, 3.5, 0.5, 1.0]],
                         np.float32)
    light_classes_kernel(tris, np.zeros(1, np.int32), np.full(1, len(tris), np.int32), 0, 1, light_tex,
                         np.full((4, 4), np.inf, np.float32), 0, np.empty(len(tris), np.float32))


def compile_present() -> None:
    """Call the present's kernel once with the frame's argument types
    (:func:`relief.systems.window.present.copy_frame`; a first launch blits until it is cached),
    one of :data:`LATE`."""
    from relief.systems.window.present import pack_kernel

    pack_kernel(np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2), np.uint32), 16, 8, 0, 0)


LATE = (compile_light_classes, compile_present)
"""Kernels no frame waits for (a first launch does without them until they are cached:
``relief.systems.raster.kernels.may_compile``), which the helper compiles last, after numba's
loop over the bands, for this launch's later frames and every launch after it."""


def _tiny_stage():
    """The tiny frame's mesh, camera and raster buffers, and its vertex ranges."""
    from relief.systems.generation.mesh import spans

    pos, tris, colors, clip_from_world, buffers = _tiny_mesh()
    return pos, colors, np.asarray(clip_from_world, np.float64), buffers, spans(len(pos))


def _vertex_stage() -> None:
    from relief.systems.raster.kernels import vertex_kernel

    pos, _, clip_from_world, buffers, ranges = _tiny_stage()
    vertex_kernel(ranges, pos, clip_from_world, 8, 8, buffers.clip, buffers.screen, buffers.inv_w, buffers.outcode)


def _varyings_and_bands() -> None:
    _, colors, _, buffers, ranges = _tiny_stage()
    buffers.inv_w[:] = 1.0
    buffers.outcode[:] = 0
    buffers.prepare(ranges, colors, buffers.no_colors, False, None, False)


def _chunk_culling() -> None:
    from relief.engine.transform import frustum_planes
    from relief.systems.raster.kernels import cull_chunks_kernel

    pos, tris, _, clip_from_world, _ = _tiny_mesh()
    lo, hi = pos.min(axis=0)[None, :], pos.max(axis=0)[None, :]
    start, end = np.zeros(1, np.int32), np.full(1, len(tris), np.int32)
    cull_chunks_kernel(lo, hi, start, end, frustum_planes(clip_from_world), np.empty(1, np.int32), np.zeros(2, np.int64))


def _chunk_rows() -> None:
    from relief.systems.raster.primitives import chunk_rows_kernel

    pos, _, clip_from_world, _, _ = _tiny_stage()
    chunk_rows_kernel(pos.min(axis=0)[None, :], pos.max(axis=0)[None, :], clip_from_world, 8,
                      np.empty((1, 3), np.int64))


def _sky() -> None:
    from relief.systems.atmosphere import sky_gradient, sky_kernel

    zenith = np.full(3, 100.0, np.float32)
    sky_kernel(np.zeros((2, 2, 3), np.uint8), np.full((2, 2), np.inf, np.float32), np.eye(3), np.ones(2),
               sky_gradient(zenith, zenith, 4), np.array([0.0, 1.0, 0.0]), zenith, True)


def _layers() -> None:
    """The per-vertex materials' kernel (bands mixed by height and slope), as the shading of a
    terrain with blended bands first calls it."""
    from relief.engine.components import materials_array
    from relief.engine.preset import defaults
    from relief.systems.generation.mesh import spans
    from relief.systems.shading import _layer, _vertex_materials

    mesh = SimpleNamespace(heights=np.zeros(4, np.float32),  # what _layer reads of a mesh
                           normals=np.tile(np.array([0.0, 1.0, 0.0], np.float32), (4, 1)))
    bands = materials_array(defaults()["materials"])
    _layer(mesh, bands, 0.3, np.empty((4, len(bands)), np.float32), _vertex_materials(None, 4), spans(4))


EARLY = (("layers", _layers),)
"""Kernels the launching process needs before its shading, which the helper compiles before
the raster kernel: the launch reaches them about 5 s in, by when the helper has them
(:meth:`Helper.early`), and without them it compiled the shading's kernels one after another
for as long as the helper took over the raster kernel (the Gouraud kernel alone 4.3 s)."""


def _done(claims: str | None, name: str) -> None:
    """Say that step ``name`` is compiled (its kernels are in the cache)."""
    if claims is not None:
        try:
            open(os.path.join(claims, name + ".done"), "w").close()
        except OSError:
            pass


STAGE_REST = (("vertex", _vertex_stage), ("varyings", _varyings_and_bands), ("culling", _chunk_culling),
              ("chunk_rows", _chunk_rows), ("sky", _sky))
"""The raster stage's other kernels (vertex stage, varyings and band split, culling, the
chunks' rows, and the sky painted after the fill), each compiled by one call with the frame's
argument types. The helper takes them from the end after the raster kernel, the launching
process from the start once it reaches the raster stage, each claiming one before compiling it
(:func:`compile_stage_rest`), so that whichever has time left does the rest."""


def _claim(claims: str | None, name: str) -> bool:
    """Whether this process is the first to claim step ``name`` in the directory ``claims``
    (always, without one)."""
    if claims is None:
        return True
    try:
        os.close(os.open(os.path.join(claims, name), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    except OSError:
        return True  # the directory is gone: compile it here rather than not at all
    return True


def compile_stage_rest(claims: str | None = None, reverse: bool = False) -> list[str]:
    """Compile the :data:`STAGE_REST` kernels not yet claimed in ``claims`` (all of them
    without), from the end with ``reverse``; returns the names of the steps this process took."""
    taken = []
    for name, step in reversed(STAGE_REST) if reverse else STAGE_REST:
        if _claim(claims, name):
            step()
            taken.append(name)
    return taken


READY = "ready"  # the file the helper writes once the launch has what its first frame needs
LOOP_ONLY = "--loop-only"  # the helper's argument when only numba's loop over the bands is missing


class Helper:
    """The helper process; :meth:`system` (a system for the schedule) compiles the raster
    stage's small kernels the helper has not claimed, in this process, then waits for the
    helper, once: until it says it is :data:`READY` (the band kernel and its share of the
    stage compiled) or has ended. It goes on to compile numba's parallel loop over the bands
    for the next launch, which nobody waits for."""

    def __init__(self, process: subprocess.Popen, claims: str) -> None:
        self.process = process
        self.claims = claims
        self.done = False

    def wait(self) -> None:
        if not self.done:
            ready = os.path.join(self.claims, READY)
            while not os.path.exists(ready) and self.process.poll() is None:
                time.sleep(0.005)
            shutil.rmtree(self.claims, ignore_errors=True)
            _reap(self.process)
            self.done = True

    def system(self, world: World) -> None:
        if not self.done:
            compile_stage_rest(self.claims)  # while the helper compiles the raster kernel, or the rest from the end
        self.wait()

    def early(self, world: World) -> None:
        """Before the shading: for each :data:`EARLY` step the helper has taken, wait until it
        is compiled (or the helper has ended); one it has not, this process takes (and compiles
        when the shading calls it)."""
        if self.done:
            return
        for name, _ in EARLY:
            if _claim(self.claims, name):
                continue
            done = os.path.join(self.claims, name + ".done")
            while not os.path.exists(done) and self.process.poll() is None:
                time.sleep(0.005)


def _reap(process) -> None:
    """Wait for a helper nobody waits for any more in a thread of its own, so that it leaves no
    zombie and no process object is dropped while it runs."""
    threading.Thread(target=process.wait, daemon=True, name="relief-helper-reaper").start()


def cache_warm() -> bool | None:
    """Whether the raster kernel (numba's loop over the bands) is in numba's disk cache (this
    launch loads rather than compiles); None when numba does not say."""
    from relief.engine.jit import cache_is_warm
    from relief.systems.raster.kernels import raster_bands

    return cache_is_warm(raster_bands)


def start() -> Helper | None:
    """Start the helper if the raster kernel is not in numba's disk cache; None if it is
    (or if ``RELIEF_NO_COMPILE_HELPER`` is set, or numba does not say). With the helper, this
    process deals the raster's bands to its own threads (the raster kernels' ``DISPATCH``), so
    that its first frame does not wait for numba's parallel loop to compile."""
    if os.environ.get("RELIEF_NO_COMPILE_HELPER") or cache_warm() is not False:
        return None
    from relief.engine.jit import cache_is_warm
    from relief.systems.raster.kernels import DISPATCH, draw_bands

    if cache_is_warm(draw_bands):  # a first launch's band kernel is cached, numba's loop not (yet)
        DISPATCH["threads"] = True  # draw as that launch did, and have the loop compiled meanwhile
        try:
            _reap(subprocess.Popen([sys.executable, "-m", "relief.engine.app.warmup", LOOP_ONLY],
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        except OSError:
            pass
        return None
    try:
        claims = tempfile.mkdtemp(prefix="relief-warmup-")
    except OSError:
        return None  # no helper: this process compiles everything, as it would anyway
    atexit.register(shutil.rmtree, claims, True)  # also when the launch ends before its first frame
    try:
        process = subprocess.Popen([sys.executable, "-m", "relief.engine.app.warmup", claims],
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        shutil.rmtree(claims, ignore_errors=True)
        return None
    DISPATCH["threads"] = True
    return Helper(process, claims)


def _loop_lock_path() -> str | None:
    """The lock file beside numba's cache of the loop over the bands (None when numba does not
    say where that is)."""
    from relief.systems.raster.kernels import raster_bands

    try:
        return os.path.join(os.path.dirname(raster_bands._cache._cache_file._index_path), "relief-loop.lock")
    except AttributeError:
        return None


def compile_loop_once(lock_path: str | None = None) -> bool:
    """Compile numba's loop over the bands for the next launch (:func:`compile_raster_kernel`)
    unless another process is compiling it: a second launch soon after a first finds the loop
    not yet cached and starts a :data:`LOOP_ONLY` helper while the first launch's helper may
    still be at it — two processes compiling one kernel for 13 s on a two-core machine the
    launches draw on. The one that compiles holds an exclusive lock on a file beside the cache
    (``lock_path``, :func:`_loop_lock_path` by default) until it is done (or ends: the system
    drops the lock of a process that dies). Returns whether this process compiled it."""
    path = _loop_lock_path() if lock_path is None else lock_path
    fd = None
    if path is not None:
        try:
            import fcntl

            fd = os.open(path, os.O_CREAT | os.O_WRONLY, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False  # another process holds it: that one compiles the loop
        except (ImportError, OSError):  # no flock here, or no writable cache dir: compile anyway
            if fd is not None:
                os.close(fd)
            fd = None
    try:
        compile_raster_kernel(parallel_loop=True)
    finally:
        if fd is not None:
            os.close(fd)
    return True


if __name__ == "__main__" and sys.argv[1:] == [LOOP_ONLY]:
    compile_loop_once()  # a first launch's helper ended before it got to it, or is at it still
    for late_step in LATE:
        late_step()
elif __name__ == "__main__":
    claims_dir = sys.argv[1] if len(sys.argv) > 1 else None
    for early_name, early_step in EARLY:
        if _claim(claims_dir, early_name):
            early_step()
            _done(claims_dir, early_name)
    compile_raster_kernel()
    compile_stage_rest(claims_dir, reverse=True)
    if claims_dir is not None:
        try:
            open(os.path.join(claims_dir, READY), "w").close()
        except OSError:
            pass  # the launch has gone, or waits for this process to end
    compile_loop_once()  # for the next launch; nobody waits for it
    for late_step in LATE:
        late_step()
