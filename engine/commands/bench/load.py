"""``relief bench SOURCE --load N``: the frame beside other programs.

Users' machines run other things. This starts N busy processes (each a Python loop that never
sleeps, as a compile or a video call would keep a core busy), and times the scene's frames with
the default thread count and with one thread, alternating frame by frame in the same process,
first with no load and then with the N busy processes running: the ratio default / one thread
shows whether the threads still help when a core is shared. Fair scheduling gives three
runnable threads two-thirds of a core each on two cores, so a balanced two-thread frame with
one busy process would take 0.75x the one-thread frame.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from contextlib import contextmanager

import numba

from relief.engine.commands.bench import BenchScene
from relief.engine.threads import placement

BUSY = "while True:\n    pass\n"


@contextmanager
def busy_processes(n: int):
    """``n`` processes that keep a core each busy until the block ends."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for _ in range(n)]
    for p in procs:
        placement.free(p.pid)  # not confined to a pinned thread's CPU, whatever the caller's placement
    try:
        time.sleep(0.3 if n else 0.0)  # let them reach their loops
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def load_bench(preset: dict, frames: int, load: int, moving_light: bool = False) -> dict:
    """Frames with the default threads, placed as the window places them (one CPU each,
    :mod:`relief.engine.threads`), alternating with frames on one thread left where the system
    puts it, as ``NUMBA_NUM_THREADS=1`` would run."""
    scene = BenchScene(preset, moving_light)
    default = numba.get_num_threads()
    rows = []
    spread = False
    for n in sorted({0, load}):
        times: dict[int, list[float]] = {default: [], 1: []}
        with busy_processes(n):
            for _ in range(frames):
                for threads in times:
                    numba.set_num_threads(threads)
                    if threads == default:
                        spread = placement.spread()
                    else:
                        placement.restore()
                    times[threads].append(scene.frame())
            placement.restore()
        numba.set_num_threads(default)
        d, one = statistics.median(times[default]), statistics.median(times[1])
        rows.append({"busy": n, "default_ms": d, "one_thread_ms": one, "ratio": d / one})
    return {"threads": default, "threading_layer": numba.threading_layer(), "frames": frames, "spread": spread,
            "moving_light": moving_light, "rows": rows}


def print_load(r: dict) -> None:
    light = ", moving light" if r["moving_light"] else ""
    placed = ", one CPU each" if r["spread"] else ""
    print(f"{r['source']}: frames alternating {r['threads']} threads{placed} and 1 thread, {r['frames']} each{light} "
          f"(medians; numba's {r['threading_layer']} threading layer)")
    print(f"{'busy processes':>14} {str(r['threads']) + ' threads':>10} {'1 thread':>10} {'ratio':>7}")
    for row in r["rows"]:
        print(f"{row['busy']:>14} {row['default_ms']:8.2f} ms {row['one_thread_ms']:7.2f} ms {row['ratio']:7.2f}")
