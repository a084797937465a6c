"""The first-launch helper compiles exactly the raster kernel a frame then loads, and the helper
and the launching process between them, each its claimed share, exactly the raster stage's small
kernels the frame then uses."""

import json
import os
import subprocess
import sys

import pytest

FRAME = """
import json, os, sys
os.environ["RELIEF_NO_COMPILE_HELPER"] = "1"
from relief.engine.app import render_frame, warmup
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve
from relief.systems.raster import kernels as rk, primitives as rp
from relief.systems.shading import gouraud_kernel
from relief.systems.atmosphere import sky_kernel
kernels = (rk.vertex_kernel, rk.cull_chunks_kernel, rp.chunk_rows_kernel, rk.varyings_kernel, rp.band_split_kernel,
           rk.draw_bands, rk.raster_bands, sky_kernel, gouraud_kernel)
taken = warmup.compile_stage_rest(sys.argv[1])  # the launching process's share, while the helper runs
before = {k.py_func.__name__: sum(k.stats.cache_misses.values()) for k in kernels}
render_frame(apply_overrides(resolve(None, [], (64, 48)), ["terrain.size=33", "render.shadows=true"], "test"))
stats = {k.py_func.__name__: (sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values()),
                               len(k.signatures)) for k in kernels}
# once the light holds still, a shadow map's frames class its triangles with the kernel the helper compiled last
from relief.engine.app import build_world, core_schedule
from relief.systems.shadow.kernels import light_classes_kernel as lc
world = build_world(apply_overrides(resolve(None, [], (64, 48)), ["terrain.size=33", "render.shadows=true",
                                                                  "render.shadow_method=map"], "test"))
schedule = core_schedule()
schedule.run(world)
world.mark_changed("camera")
schedule.run(world)
classes = (sum(lc.stats.cache_hits.values()), sum(lc.stats.cache_misses.values()), len(lc.signatures))
print(json.dumps({"taken": taken, "before": before, "after": stats, "classes": classes}))
"""

# The raster stage's small kernels by the step of warmup.STAGE_REST that compiles them.
STEP_KERNELS = {"vertex": ["vertex_kernel"], "varyings": ["varyings_kernel", "band_split_kernel"],
                "culling": ["cull_chunks_kernel"], "chunk_rows": ["chunk_rows_kernel"], "sky": ["sky_kernel"]}


def _claims(path, names):
    path.mkdir()
    for name in names:
        (path / name).touch()
    return str(path)


@pytest.mark.slow
def test_the_helper_and_the_launch_compile_what_the_frame_needs(tmp_path):
    from relief.engine.app.warmup import STAGE_REST

    assert sorted(name for name, _ in STAGE_REST) == sorted(STEP_KERNELS)
    launch_steps, helper_steps = ["vertex", "varyings"], ["culling", "chunk_rows", "sky"]
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    # The helper, finding the launch's claims, compiles the raster kernel and the other steps;
    # the launch, finding the helper's, compiles its own: each the variant the frame calls.
    subprocess.run([sys.executable, "-m", "relief.engine.app.warmup", _claims(tmp_path / "h", launch_steps)],
                   env=env, check=True, timeout=900)
    out = subprocess.run([sys.executable, "-c", FRAME, _claims(tmp_path / "l", helper_steps)], env=env, check=True,
                         capture_output=True, text=True, timeout=900)
    report = json.loads(out.stdout.splitlines()[-1])
    before, stats = report["before"], report["after"]
    assert report["taken"] == launch_steps
    assert stats.pop("gouraud_kernel")[:2] == [0, 1]  # the cache was cold for what neither compiled ahead
    # The raster kernel (numba's loop over the bands, which the helper compiled once ready)
    # loaded from what the helper wrote, and compiled nothing more; the first launch's own
    # dispatch, draw_bands, is not this launch's.
    assert stats.pop("raster_bands") == [1, 0, 1]
    assert stats.pop("draw_bands") == [0, 0, 0]
    for step in launch_steps:
        for name in STEP_KERNELS[step]:  # compiled once by the launch, not again by the frame
            assert before[name] == 1 and stats.pop(name) == [0, 1, 1], name
    for step in helper_steps:
        for name in STEP_KERNELS[step]:  # loaded from the helper's cache: this process compiled none
            assert before[name] == 0 and stats.pop(name) == [1, 0, 1], name
    assert not stats
    assert report["classes"] == [1, 0, 1]  # loaded from the helper's cache, nothing compiled


def test_the_two_processes_split_the_steps_by_their_claims(tmp_path, monkeypatch):
    from relief.engine.app import warmup

    ran = []
    steps = tuple((name, lambda name=name: ran.append(name)) for name in "abcde")
    monkeypatch.setattr(warmup, "STAGE_REST", steps)
    claims = _claims(tmp_path / "claims", ["e", "d"])  # the helper got this far first
    assert warmup.compile_stage_rest(claims) == ["a", "b", "c"]  # the launch takes what is left
    assert warmup.compile_stage_rest(claims, reverse=True) == []  # and nothing runs twice
    assert ran == ["a", "b", "c"]
    assert warmup.compile_stage_rest(None) == list("abcde")  # no claims: everything
    assert warmup.compile_stage_rest(str(tmp_path / "gone")) == list("abcde")  # a lost directory: everything here


def test_no_helper_when_the_cache_is_warm(monkeypatch):
    from relief.engine.app import warmup
    from relief.systems.raster.kernels import raster_bands

    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: kernel is raster_bands)
    assert warmup.start() is None
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: None)  # numba does not say
    assert warmup.start() is None


def test_a_cold_cache_starts_the_helper_and_the_frame_waits_for_it(monkeypatch):
    from relief.engine.app import warmup

    started = []

    class FakeProcess:
        polls = 0

        def __init__(self, args, **kwargs):
            started.append(args)

        def poll(self):  # still running: compiling the parallel loop for the next launch
            FakeProcess.polls += 1
            return None

        def wait(self):  # what the reaper thread waits on
            return 0

    from relief.systems.raster.kernels import DISPATCH

    monkeypatch.setitem(DISPATCH, "threads", False)
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: False)
    monkeypatch.setattr(warmup.subprocess, "Popen", FakeProcess)
    monkeypatch.delenv("RELIEF_NO_COMPILE_HELPER", raising=False)
    helper = warmup.start()
    claims = started[0][-1]
    assert started == [[sys.executable, "-m", "relief.engine.app.warmup", claims]] and os.path.isdir(claims)
    assert DISPATCH["threads"]  # this launch deals the bands to its own threads
    for name, _ in warmup.STAGE_REST:  # the helper has taken the raster stage's small kernels
        open(os.path.join(claims, name), "w").close()
    open(os.path.join(claims, warmup.READY), "w").close()  # and says the launch has what it needs
    helper.system(None)
    polls = FakeProcess.polls
    helper.system(None)  # later frames do not wait again
    assert FakeProcess.polls == polls
    assert not os.path.exists(claims)  # the claims go once the helper is ready, though it still runs
    monkeypatch.setenv("RELIEF_NO_COMPILE_HELPER", "1")
    assert warmup.start() is None


def test_before_its_shading_the_launch_waits_for_the_early_kernels_the_helper_took(tmp_path):
    """The helper compiles the EARLY steps before the raster kernel; the launch, about to shade,
    waits for each the helper has claimed until the helper says it is done (or has ended), and
    takes the ones the helper has not got to (so the helper skips them)."""
    import threading
    import time

    from relief.engine.app import warmup

    class Running:
        ended = False

        def poll(self):
            return 0 if self.ended else None

    assert [name for name, _ in warmup.EARLY] == ["layers"]
    claims = _claims(tmp_path / "a", ["layers"])  # the helper is compiling it
    helper = warmup.Helper(Running(), claims)
    done_at = []

    def finish():
        time.sleep(0.2)
        done_at.append(time.perf_counter())
        open(os.path.join(claims, "layers.done"), "w").close()

    threading.Thread(target=finish).start()
    helper.early(None)
    assert done_at and time.perf_counter() >= done_at[0]  # waited for it
    claims = _claims(tmp_path / "b", ["layers"])  # the helper took it and then ended without it
    process = Running()
    process.ended = True
    warmup.Helper(process, claims).early(None)  # does not hang
    claims = _claims(tmp_path / "c", [])  # the helper has not got to it
    warmup.Helper(Running(), claims).early(None)
    assert os.path.exists(os.path.join(claims, "layers"))  # claimed by the launch: the helper skips it
    assert not warmup._claim(claims, "layers")


def test_a_launch_finding_only_the_band_kernel_draws_with_it_and_has_the_loop_compiled(monkeypatch):
    """If a first launch's helper ended before it compiled numba's loop over the bands, the next
    launch draws as the first did (its own threads, the band kernel cached) and starts a helper
    for the loop alone, waiting for nothing."""
    from relief.engine.app import warmup
    from relief.systems.raster.kernels import DISPATCH, draw_bands

    started = []

    class FakeProcess:
        def __init__(self, args, **kwargs):
            started.append(args)

        def wait(self):
            return 0

    monkeypatch.setitem(DISPATCH, "threads", False)
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: kernel is draw_bands)
    monkeypatch.setattr(warmup.subprocess, "Popen", FakeProcess)
    monkeypatch.delenv("RELIEF_NO_COMPILE_HELPER", raising=False)
    assert warmup.start() is None
    assert started == [[sys.executable, "-m", "relief.engine.app.warmup", warmup.LOOP_ONLY]]
    assert DISPATCH["threads"]


def test_only_one_process_at_a_time_compiles_the_loop_over_the_bands(tmp_path, monkeypatch):
    """A helper that finds the loop's lock held (another helper compiling it) leaves it to that
    one; once the lock is free, the next compiles; a lock that cannot be made compiles anyway."""
    import fcntl

    from relief.engine.app import warmup

    compiled = []
    monkeypatch.setattr(warmup, "compile_raster_kernel", lambda parallel_loop=False: compiled.append(parallel_loop))
    lock = str(tmp_path / "relief-loop.lock")
    holder = os.open(lock, os.O_CREAT | os.O_WRONLY)
    fcntl.flock(holder, fcntl.LOCK_EX)  # another process compiling the loop
    assert not warmup.compile_loop_once(lock)
    assert compiled == []
    os.close(holder)  # that one is done (or has died)
    assert warmup.compile_loop_once(lock)
    assert compiled == [True]
    assert warmup.compile_loop_once(lock)  # the lock was released after the compile
    assert warmup.compile_loop_once(str(tmp_path / "no such dir" / "relief-loop.lock"))
    assert compiled == [True, True, True]
    assert warmup._loop_lock_path().endswith("relief-loop.lock")
