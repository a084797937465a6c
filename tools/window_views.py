"""Four views of a map in the real window, saved as PNGs: near (low along the flight path), far
(the map whole from beyond a corner), grazing (across the map at half its height) and from above.

Issue 13 asks for a look at an 8193² map in a real window: run it under a virtual display,

    xvfb-run -a -s "-screen 0 1280x800x24" python tools/window_views.py -o views/ --set terrain.size=8193 \
        --set terrain.max_height=1280

Each view is held for 40 frames (the LOD settles, the shadows are swept) before the window's
surface is saved as ``DIR/NAME.png``; the HUD in each shows its frame rate, triangles and nodes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from relief.engine.app import run_window
from relief.engine.commands.bench.scale import flight_path
from relief.engine.preset import apply_overrides, defaults

HOLD = 40  # frames a view is held before it is saved
NAMES = ("near", "far", "grazing", "above")


def views(lo: np.ndarray, hi: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(position, target) of each view over the terrain's box ``lo``..``hi``."""
    ext, centre = hi - lo, (lo + hi) / 2
    mid = 0.55 * hi[1] + 0.45 * lo[1]
    return {
        "near": flight_path(lo, hi, 0.45),
        "far": (np.array([lo[0] - 0.1 * ext[0], hi[1] + 0.25 * ext[0], lo[2] - 0.1 * ext[2]]), centre),
        "grazing": (np.array([centre[0], mid, lo[2] + 0.3 * ext[2]]), np.array([centre[0] + 0.2 * ext[0], mid, hi[2]])),
        "above": (np.array([centre[0] + 1.0, hi[1] + 0.12 * ext[0], centre[2] + 0.02 * ext[2]]),
                  np.array([centre[0], lo[1], centre[2]])),
    }


def main() -> None:
    import pygame

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--out", type=Path, required=True, help="folder for the PNGs")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    preset = apply_overrides(defaults(), ["render.width=1280", "render.height=720", *args.overrides],
                             "tools/window_views.py")
    placed: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def on_frame(world, n: int) -> None:
        camera = world.single("camera")
        if not placed:
            terrain = world.single("terrain_shape")
            if world.has(terrain, "lod"):
                lo, hi = world.get(terrain, "lod").bounds()
            else:
                pos = world.get(terrain, "mesh").world_pos
                lo, hi = pos.min(axis=0), pos.max(axis=0)
            placed.update(views(np.asarray(lo, float), np.asarray(hi, float)))
        k, r = divmod(n, HOLD)
        if k < len(NAMES):
            position, target = placed[NAMES[k]]
            world.set(camera, "camera", "position", position)
            world.set(camera, "camera", "target", target)
            if r == HOLD - 1:
                path = args.out / f"{NAMES[k]}.png"
                pygame.image.save(pygame.display.get_surface(), str(path))
                stats = world.resource("frame_stats")
                print(f"{path}: {sum(stats.systems_ms.values()):.1f} ms of systems", flush=True)

    run_window(preset, max_frames=HOLD * len(NAMES) + 1, on_frame=on_frame)


if __name__ == "__main__":
    main()
