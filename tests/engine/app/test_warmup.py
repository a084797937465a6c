"""The first-launch helper compiles exactly the raster kernel a frame then loads, and the
launching process's share of the raster stage exactly the small kernels the frame then uses."""

import json
import os
import subprocess
import sys

import pytest

FRAME = """
import json, os
os.environ["RELIEF_NO_COMPILE_HELPER"] = "1"
from relief.engine.app import render_frame, warmup
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve
from relief.systems.raster import kernels as rk, primitives as rp
from relief.systems.shading import gouraud_kernel
from relief.systems.atmosphere import sky_kernel
kernels = (rk.vertex_kernel, rk.cull_chunks_kernel, rp.chunk_rows_kernel, rk.varyings_kernel, rp.band_split_kernel,
           rk.raster_kernel, rk._draw_band, sky_kernel, gouraud_kernel)
warmup.compile_stage_rest()  # what the launching process compiles while the helper runs
before = {k.py_func.__name__: sum(k.stats.cache_misses.values()) for k in kernels}
render_frame(apply_overrides(resolve(None, [], (64, 48)), ["terrain.size=33", "render.shadows=true"], "test"))
stats = {k.py_func.__name__: (sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values()),
                               len(k.signatures)) for k in kernels}
print(json.dumps({"before": before, "after": stats}))
"""


@pytest.mark.slow
def test_the_helper_compiles_what_the_frame_needs(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    subprocess.run([sys.executable, "-m", "relief.engine.app.warmup"], env=env, check=True, timeout=900)
    out = subprocess.run([sys.executable, "-c", FRAME], env=env, check=True, capture_output=True, text=True,
                         timeout=900)
    report = json.loads(out.stdout.splitlines()[-1])
    before, stats = report["before"], report["after"]
    assert stats.pop("gouraud_kernel")[:2] == [0, 1]  # the cache was cold for what neither compiled ahead
    # The raster kernel loaded from what the helper wrote, and compiled nothing more.
    assert stats.pop("raster_kernel") == [1, 0, 1]
    assert stats.pop("_draw_band")[1] == 0  # the band kernel it calls came with it
    for name, (hits, misses, signatures) in stats.items():
        # compile_stage_rest compiled each small kernel (the helper did not) in the variant
        # the frame then called: the frame compiled none of them again.
        assert before[name] == 1 and (hits, misses, signatures) == (0, 1, 1), name


def test_no_helper_when_the_cache_is_warm(monkeypatch):
    from relief.engine.app import warmup
    from relief.systems.raster.kernels import raster_kernel

    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: kernel is raster_kernel)
    assert warmup.start() is None
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: None)  # numba does not say
    assert warmup.start() is None


def test_a_cold_cache_starts_the_helper_and_the_frame_waits_for_it(monkeypatch):
    from relief.engine.app import warmup

    started = []

    class FakeProcess:
        waits = 0

        def __init__(self, args, **kwargs):
            started.append(args)

        def wait(self):
            FakeProcess.waits += 1

    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: False)
    monkeypatch.setattr(warmup.subprocess, "Popen", FakeProcess)
    monkeypatch.delenv("RELIEF_NO_COMPILE_HELPER", raising=False)
    helper = warmup.start()
    assert started == [[sys.executable, "-m", "relief.engine.app.warmup"]]
    helper.system(None)
    helper.system(None)  # later frames do not wait again
    assert FakeProcess.waits == 1
    monkeypatch.setenv("RELIEF_NO_COMPILE_HELPER", "1")
    assert warmup.start() is None
