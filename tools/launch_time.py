"""Time from launch to the first frame, with a cold and a warm numba cache.

Runs ``relief render SOURCE`` as a fresh process (with ``--window``: ``relief explore SOURCE
--frames 1``, the window's first frame, on SDL's dummy video driver unless one is set, timed to
the line a cold launch prints once that frame is drawn): first
with an empty NUMBA_CACHE_DIR (what a first launch after install pays: JIT compilation), then
again with that cache, once the first launch's helper is done (every later launch). Prints the medians of ``--runs`` runs of each, in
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

FIRST_FRAME = "relief: first frame after"  # what a cold window launch says once it has drawn


def launch(source: str, cache: str, out: str, window: bool = False) -> float:
    """Seconds from starting the process to its exit (``relief render``) or, for the window on a
    cold cache, to the line saying its first frame is drawn (what follows it, the threads' small
    placement kernel and the close, the user does not wait for); a warm window to its exit."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    command = ["render", source, "-o", out]
    if window:
        env.setdefault("SDL_VIDEODRIVER", "dummy")
        env.setdefault("SDL_AUDIODRIVER", "dummy")
        command = ["explore", source, "--frames", "1"]
    t0 = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-m", "relief.engine.commands.cli", *command], env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first = None
    for line in child.stderr:
        if first is None and line.startswith(FIRST_FRAME):
            first = time.perf_counter() - t0
    if child.wait() != 0:
        raise SystemExit(f"relief {' '.join(command)} failed (status {child.returncode})")
    return first if first is not None else time.perf_counter() - t0


def wait_for_helpers(cache: str, timeout: float = 120.0) -> None:
    """Wait until no first-launch helper using ``cache`` runs: after the first frame it goes on
    compiling numba's loop over the raster's bands for the next launch, which a second launch
    started at once would otherwise race (Linux: read from /proc)."""
    marker = f"NUMBA_CACHE_DIR={cache}".encode()
    deadline = time.perf_counter() + timeout
    while time.perf_counter() < deadline:
        running = False
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    if b"relief.engine.app.warmup" not in f.read():
                        continue
                with open(f"/proc/{pid}/environ", "rb") as f:
                    running = marker in f.read().split(b"\0")
            except OSError:
                continue
            if running:
                break
        if not running:
            return
        time.sleep(0.1)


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
            wait_for_helpers(cache)
            warm.append(launch(args.source, cache, out, args.window))
    what = "relief explore (first frame)" if args.window else "relief render"
    print(f"{args.source}, {what}: first launch (cold cache) {statistics.median(cold):.2f} s, "
          f"second launch (warm cache) {statistics.median(warm):.2f} s "
          f"(medians of {args.runs}; cold {['%.2f' % c for c in cold]}, warm {['%.2f' % w for w in warm]})")


if __name__ == "__main__":
    main()
