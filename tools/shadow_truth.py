"""Hard shadows against a ray-cast reference: shaded share, disagreement and acne per method.

    python tools/shadow_truth.py [SOURCE ...] [--sizes 800x600,3840x2160] [--sample 200000]
                                 [--methods heightfield,map] [--set KEY=VALUE ...]

Renders each SOURCE (default: usgs-real1 and default) at each size with hard shadows, once with
``render.shadow_method: heightfield`` and once with ``map``, and compares each picture's shadow
test with a slow numpy ray caster over the same surface (``tests/shadow_truth.py``): the share
of the pixels that can show a shadow which it shades, against the reference's; the share that
disagree; and isolated shadowed pixels amid lit ones where the reference sees the light: "edge"
when a true shadow lies within a cell of the point (a thin shadow between samples, drawn at
their resolution), "acne" when none does.
``--sample`` compares that many random pixels (acne is counted over all of them).
"""

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from relief.engine.preset import apply_overrides  # noqa: E402
from relief.engine.sources import resolve  # noqa: E402
from tests.shadow_truth import compare  # noqa: E402

LOW_SUN = "light.direction=[1.0, -0.4, -0.2]"  # 21° above the horizon: long shadows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sources", nargs="*", default=["usgs-real1", "default"])
    parser.add_argument("--sizes", default="800x600,3840x2160")
    parser.add_argument("--sample", type=int, default=200_000)
    parser.add_argument("--methods", default="heightfield,map")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    print(f"{'source':12} {'size':>10} {'method':12} {'shaded %':>9} {'truth %':>8} {'off (pp)':>9} "
          f"{'disagree %':>10} {'edge':>5} {'acne':>5} {'seconds':>8}")
    for source in args.sources:
        for size in args.sizes.split(","):
            width, height = (int(v) for v in size.split("x"))
            for method in args.methods.split(","):
                preset = apply_overrides(resolve(source), [
                    LOW_SUN, "render.shadow_filter=none", f"render.width={width}", f"render.height={height}",
                    f"render.shadow_method={method}", *args.overrides], "shadow_truth")
                start = time.perf_counter()
                r = compare(preset, sample=args.sample)
                print(f"{source:12} {size:>10} {method:12} {r['shaded_pct']:9.2f} {r['truth_pct']:8.2f} "
                      f"{r['shaded_pct'] - r['truth_pct']:+9.2f} {r['disagree_pct']:10.2f} {r['edge_specks']:5d} {r['acne']:5d} "
                      f"{time.perf_counter() - start:8.1f}", flush=True)


if __name__ == "__main__":
    main()
