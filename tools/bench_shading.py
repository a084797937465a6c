"""The cost of look settings as ratios: variants of one scene in one process, frames interleaved.

    python tools/bench_shading.py [SOURCE] [--sizes 800x600,1920x1080] [--frames 40] [--set KEY=VALUE ...]
        [--variants render.shading=gouraud,render.shading=flat,render.shading=phong]

For each frame size, renders SOURCE (default: the default scene) with each variant (a KEY=VALUE
override; the first is the reference) in alternating blocks of BLOCK frames (the camera marked
changed every frame, so the shading, raster and post passes all run), and prints each one's
median frame, its shading, raster (fill) and post-pass (phong, atmosphere, antialias)
milliseconds, and its ratio to the first variant. E.g. ``--variants render.aa=none,render.aa=fxaa``.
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
VARIANTS = "render.shading=gouraud,render.shading=flat,render.shading=phong"
POST = ("phong", "atmosphere", "antialias")


def measure(base: dict, size: str, frames: int, source: str, variants: list[str]) -> dict:
    w, h = size.split("x")
    scenes = {v: BenchScene(apply_overrides(base, [f"render.width={w}", f"render.height={h}", v], source))
              for v in variants}
    for _ in range(0, frames, BLOCK):
        for scene in scenes.values():
            for _ in range(BLOCK):
                scene.frame()
    med = {m: statistics.median(s.frame_ms) for m, s in scenes.items()}

    def stage(s, *names):
        return statistics.median([sum(v) for v in zip(*(s.per_system.get(n, [0.0] * frames) for n in names),
                                                      strict=True)])

    first = variants[0]
    return {
        "size": size,
        "frame_ms": med,
        "shading_ms": {v: stage(s, "shading") for v, s in scenes.items()},
        "raster_ms": {v: stage(s, "raster") for v, s in scenes.items()},
        "post_ms": {v: stage(s, *(n for n in POST if n in s.per_system)) for v, s in scenes.items()},
        "over_first": {v: med[v] / med[first] for v in variants},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default="default")
    parser.add_argument("--sizes", default="800x600,1920x1080")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--variants", default=VARIANTS)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    base = resolve(args.source, args.overrides)
    variants = args.variants.split(",")
    reports = [measure(base, size, args.frames, args.source, variants) for size in args.sizes.split(",")]
    if args.json:
        print(json.dumps({"source": args.source, "frames": args.frames, "sizes": reports}, indent=2))
        return
    print(f"{args.source}, {args.frames} frames each, in alternating blocks of {BLOCK}")
    for r in reports:
        print(f"  {r['size']}")
        for v in variants:
            print(f"    {v:<24} {r['frame_ms'][v]:7.2f} ms median frame ({r['over_first'][v]:.2f}x)   "
                  f"shading {r['shading_ms'][v]:.2f} ms, raster {r['raster_ms'][v]:.2f} ms, "
                  f"post passes {r['post_ms'][v]:.2f} ms")


if __name__ == "__main__":
    main()
