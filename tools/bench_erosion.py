"""Hydraulic erosion speed: 1 000 000 droplets on 513², 1025² and 2049² maps, droplets per second.

    python tools/bench_erosion.py [--droplets 1000000]

Two parts (shares of droplets eroding their own copies, merged in a fixed order: deterministic);
--parts 1 runs droplets one after another. A warm-up run keeps JIT compilation out of the timings.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from relief.systems.generation.erosion import speed  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--droplets", type=int, default=1_000_000)
    parser.add_argument("--parts", type=int, default=2)
    args = parser.parse_args()
    for size, seconds in speed(args.droplets, parts=args.parts):
        print(f"{size}²: {args.droplets:,} droplets in {seconds:.2f} s = {args.droplets / seconds:,.0f} droplets/s")


if __name__ == "__main__":
    main()
