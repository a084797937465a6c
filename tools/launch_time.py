"""Time from launch to the first frame, with a cold and a warm numba cache.

Runs ``relief render SOURCE`` as a fresh process (with ``--window``: ``relief explore SOURCE
--frames 1``, the window's first frame, on SDL's dummy video driver unless one is set): first
with an empty NUMBA_CACHE_DIR (what a first launch after install pays: JIT compilation), then
again with that cache (every later launch). Prints the medians of ``--runs`` runs of each, in
seconds, wall clock for the whole process (interpreter start, imports, generation, first frame,
and the PNG write or the window's close).

    python tools/launch_time.py [SOURCE] [--runs 3] [--window]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time


def launch(source: str, cache: str, out: str, window: bool = False) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    command = ["render", source, "-o", out]
    if window:
        env.setdefault("SDL_VIDEODRIVER", "dummy")
        env.setdefault("SDL_AUDIODRIVER", "dummy")
        command = ["explore", source, "--frames", "1"]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "relief.engine.commands.cli", *command], env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default="default")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--window", action="store_true", help="the window's first frame (relief explore) instead")
    args = parser.parse_args()
    cold, warm = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "frame.png")
        for k in range(args.runs):
            cache = os.path.join(tmp, f"cache{k}")
            cold.append(launch(args.source, cache, out, args.window))
            warm.append(launch(args.source, cache, out, args.window))
    what = "relief explore (first frame)" if args.window else "relief render"
    print(f"{args.source}, {what}: first launch (cold cache) {statistics.median(cold):.2f} s, "
          f"second launch (warm cache) {statistics.median(warm):.2f} s "
          f"(medians of {args.runs}; cold {['%.2f' % c for c in cold]}, warm {['%.2f' % w for w in warm]})")


if __name__ == "__main__":
    main()
