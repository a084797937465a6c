"""Long-run check: frames with the light and the camera orbiting and the terrain regenerated
every REGEN frames; resident memory and frame time at the start and at the end.

    python tools/soak.py [--frames 20000] [--regen 500] [--size 800x600] [--set KEY=VALUE ...]

"Start" is the median over frames WARM..2*WARM (after JIT, caches and buffers settle), "end" the
median over the last WARM frames. Prints growth in percent; exits 1 if memory grew more than 5 %.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from relief.engine.app import build_world, core_schedule  # noqa: E402
from relief.engine.sources import parse_size, resolve  # noqa: E402

WARM = 200


def rss_bytes() -> int:
    """Resident set size of this process (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE")


def soak(preset: dict, frames: int, regen: int, fps: float = 30.0) -> dict:
    preset["light"]["orbit"]["enabled"] = True
    preset["animation"]["camera_orbit"]["enabled"] = True
    world = build_world(preset)
    schedule = core_schedule()
    clock = world.resource("clock")
    terrain = world.resource("scene").terrain
    times, memory = [], []
    for k in range(frames):
        clock.dt_s = 1.0 / fps
        clock.time_s = k / fps
        if k and k % regen == 0:
            world.tick += 1
            world.set(terrain, "terrain_noise", "seed", 1 + k // regen)
        t0 = time.perf_counter()
        schedule.run(world)
        times.append((time.perf_counter() - t0) * 1e3)
        memory.append(rss_bytes())
    warm = min(WARM, frames // 4)
    start = slice(warm, 2 * warm)
    end = slice(frames - warm, frames)
    report = {
        "frames": frames,
        "regen_every": regen,
        "rss_start_mb": statistics.median(memory[start]) / 2**20,
        "rss_end_mb": statistics.median(memory[end]) / 2**20,
        "rss_max_mb": max(memory) / 2**20,
        "frame_ms_start": statistics.median(times[start]),
        "frame_ms_end": statistics.median(times[end]),
    }
    report["rss_growth_pct"] = 100.0 * (report["rss_end_mb"] / report["rss_start_mb"] - 1.0)
    report["frame_time_drift_pct"] = 100.0 * (report["frame_ms_end"] / report["frame_ms_start"] - 1.0)
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default="default")
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--regen", type=int, default=500)
    parser.add_argument("--size", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    preset = resolve(args.source, args.overrides, parse_size(args.size) if args.size else None)
    r = soak(preset, args.frames, args.regen)
    print(f"{args.source}: {r['frames']} frames, terrain regenerated every {r['regen_every']}")
    print(f"  resident memory {r['rss_start_mb']:.1f} MB -> {r['rss_end_mb']:.1f} MB "
          f"({r['rss_growth_pct']:+.1f} %), peak {r['rss_max_mb']:.1f} MB")
    print(f"  frame time {r['frame_ms_start']:.2f} ms -> {r['frame_ms_end']:.2f} ms ({r['frame_time_drift_pct']:+.1f} %)")
    sys.exit(1 if r["rss_growth_pct"] > 5.0 else 0)


if __name__ == "__main__":
    main()
