"""The window's frame beside busy processes: median frame time of a real pygame window.

``relief bench --load`` times the headless frame; the window adds its present, HUD, minimap and
panel, which run on the main thread. This opens the window (it needs a display: run it under
``xvfb-run -a -s "-screen 0 1280x800x24"`` on a headless machine) with the light orbiting, so
that every frame redraws, beside N busy processes, and prints the median time between frames
after the first 30. Compare settings by running it several times, alternating, e.g. with
``NUMBA_NUM_THREADS=1`` or ``RELIEF_SPREAD_THREADS=0`` (issue 16's measurements).

    python tools/window_load.py [--frames 200] [--busy 1] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import statistics
import time

from relief.engine.app import run_window
from relief.engine.commands.bench.load import busy_processes
from relief.engine.preset import apply_overrides, defaults


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--busy", type=int, default=1, help="busy processes beside the window")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    preset = apply_overrides(defaults(), ["light.orbit.enabled=true", "render.width=800", "render.height=600",
                                          *args.overrides], "tools/window_load.py")
    stamps: list[float] = []
    with busy_processes(args.busy):
        run_window(preset, max_frames=args.frames, on_frame=lambda world, n: stamps.append(time.perf_counter()))
    gaps = [b - a for a, b in zip(stamps[30:], stamps[31:], strict=False)]
    median = statistics.median(gaps)
    print(f"{args.busy} busy: median frame {1e3 * median:.1f} ms ({1 / median:.1f} fps) over {len(gaps)} frames")


if __name__ == "__main__":
    main()
