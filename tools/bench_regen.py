"""How long a terrain edit takes to show: regenerate the terrain with a new seed, N times.

    python tools/bench_regen.py [SOURCE] [--runs 20] [--set KEY=VALUE ...]

Prints the medians of the generation systems (heightmap noise, mesh) and of the whole frame that
shows the new terrain (shadow pass, shading and raster included): what dragging the panel's seed
or octaves slider costs per step.
"""

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from relief.engine.app import build_world, core_schedule  # noqa: E402
from relief.engine.sources import resolve  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", nargs="?", default="default")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    world = build_world(resolve(args.source, args.overrides))
    schedule = core_schedule()
    schedule.run(world)  # warm-up: JIT or cache load
    stats = world.resource("frame_stats")
    terrain = world.resource("scene").terrain
    rows = []
    for k in range(args.runs):
        world.tick += 1
        world.set(terrain, "terrain_noise", "seed", 1000 + k)
        schedule.run(world)
        rows.append(dict(stats.systems_ms, frame=stats.frame_ms))
    med = {name: statistics.median(r[name] for r in rows) for name in rows[0]}
    size = int(world.get(terrain, "terrain_noise", "size"))
    print(f"{args.source}: {size}x{size}, {args.runs} regenerations")
    print(f"  heightmap {med['heightmap']:7.2f} ms   mesh {med['mesh']:7.2f} ms   "
          f"(generation {med['heightmap'] + med['mesh']:.2f} ms)")
    print(f"  frame showing it {med['frame']:7.2f} ms   (shadow {med['shadow']:.2f}, shading {med['shading']:.2f}, "
          f"raster {med['raster']:.2f})")


if __name__ == "__main__":
    main()
