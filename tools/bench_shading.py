"""Shading cost as ratios: flat, Gouraud and Phong in one process, frames interleaved.

    python tools/bench_shading.py [SOURCE] [--sizes 800x600,1920x1080] [--frames 40] [--set KEY=VALUE ...]

For each frame size, renders SOURCE (default: the default scene) with ``render.shading`` flat,
gouraud and phong in alternating blocks of BLOCK frames (the camera marked changed every frame,
so the shading, raster and per-pixel passes all run), and prints each one's median frame, its
shading and raster (fill) milliseconds, and Phong's and flat's ratios to Gouraud.
"""

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from relief.engine.commands.bench import BenchScene  # noqa: E402
from relief.engine.preset import apply_overrides  # noqa: E402
from relief.engine.sources import resolve  # noqa: E402

BLOCK = 5
MODES = ("flat", "gouraud", "phong")


def measure(base: dict, size: str, frames: int, source: str) -> dict:
    w, h = size.split("x")
    scenes = {m: BenchScene(apply_overrides(base, [f"render.width={w}", f"render.height={h}",
                                                   f"render.shading={m}"], source)) for m in MODES}
    for _ in range(0, frames, BLOCK):
        for scene in scenes.values():
            for _ in range(BLOCK):
                scene.frame()
    med = {m: statistics.median(s.frame_ms) for m, s in scenes.items()}

    def stage(s, *names):
        return statistics.median([sum(v) for v in zip(*(s.per_system.get(n, [0.0] * frames) for n in names),
                                                      strict=True)])

    return {
        "size": size,
        "frame_ms": med,
        "shading_ms": {m: stage(s, "shading") for m, s in scenes.items()},
        "raster_ms": {m: stage(s, "raster") for m, s in scenes.items()},
        "per_pixel_ms": stage(scenes["phong"], "phong"),
        "phong_over_gouraud": med["phong"] / med["gouraud"],
        "flat_over_gouraud": med["flat"] / med["gouraud"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default="default")
    parser.add_argument("--sizes", default="800x600,1920x1080")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    base = resolve(args.source, args.overrides)
    reports = [measure(base, size, args.frames, args.source) for size in args.sizes.split(",")]
    if args.json:
        print(json.dumps({"source": args.source, "frames": args.frames, "sizes": reports}, indent=2))
        return
    print(f"{args.source}, {args.frames} frames each, in alternating blocks of {BLOCK}")
    for r in reports:
        print(f"  {r['size']}")
        for m in MODES:
            print(f"    {m:<8} {r['frame_ms'][m]:7.2f} ms median frame   (shading {r['shading_ms'][m]:.2f} ms, "
                  f"raster {r['raster_ms'][m]:.2f} ms)")
        print(f"    per-pixel pass {r['per_pixel_ms']:.2f} ms; phong / gouraud {r['phong_over_gouraud']:.2f}x, "
              f"flat / gouraud {r['flat_over_gouraud']:.2f}x")


if __name__ == "__main__":
    main()
