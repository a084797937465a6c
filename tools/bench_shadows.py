"""Shadow cost as ratios, measured fairly: three scenes in one process, frames interleaved.

    python tools/bench_shadows.py [SOURCE] [--frames 60] [--set KEY=VALUE ...]

Renders SOURCE (default: the benchmark scene topdown-300) without shadows, with shadows and a
still light (the shadow map is kept), and with shadows and a light that turns every frame (the
shadow pass runs every frame), in alternating blocks of BLOCK frames — so that machine noise
hits all three alike while each block runs with warm caches, as a real frame sequence does.
Prints each one's median frame and shadow-pass milliseconds and the two ratios.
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

BLOCK = 10


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default="topdown-300")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    base = resolve(args.source, args.overrides)
    scenes = {
        "no_shadows": BenchScene(apply_overrides(base, ["render.shadows=false"], args.source)),
        "still_light": BenchScene(apply_overrides(base, ["render.shadows=true"], args.source)),
        "moving_light": BenchScene(apply_overrides(base, ["render.shadows=true"], args.source), moving_light=True),
    }
    for _ in range(0, args.frames, BLOCK):
        for scene in scenes.values():
            for _ in range(BLOCK):
                scene.frame()
    med = {name: statistics.median(s.frame_ms) for name, s in scenes.items()}
    report = {
        "source": args.source,
        "shadow_map": base["render"]["shadow_map"],
        "shadow_filter": base["render"]["shadow_filter"],
        "frames": args.frames,
        "frame_ms": med,
        "shadow_pass_ms": statistics.median(scenes["moving_light"].per_system["shadow"]),
        "raster_ms": {name: statistics.median(s.per_system["raster"]) for name, s in scenes.items()},
        "still_over_none": med["still_light"] / med["no_shadows"],
        "moving_over_none": med["moving_light"] / med["no_shadows"],
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"{args.source}, shadow map {report['shadow_map']}², filter {report['shadow_filter']}, "
          f"{args.frames} frames each, in alternating blocks of {BLOCK}")
    for name, ms in med.items():
        print(f"  {name:<13} {ms:7.2f} ms median frame   (raster {report['raster_ms'][name]:.2f} ms)")
    print(f"  shadow pass   {report['shadow_pass_ms']:7.2f} ms median (moving light)")
    print(f"  still light / no shadows:  {report['still_over_none']:.2f}x")
    print(f"  moving light / no shadows: {report['moving_over_none']:.2f}x")


if __name__ == "__main__":
    main()
