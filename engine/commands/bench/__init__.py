"""``relief bench``: per-system frame timings of a scene, headless.

:class:`BenchScene` is also what the benchmark peers (``peers.py``: the same scene through
OpenGL on llvmpipe), the experiment (``experiment.py``) and ``tools/bench_shadows.py`` time,
so that every ratio compares like with like.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from relief.engine.app import build_world, core_schedule
from relief.engine.jit import num_threads
from relief.engine.threads import spread_threads
from relief.systems.window.present import OffscreenPresent


class BenchScene:
    """A headless world to time frame by frame (also used by tools/bench_shadows.py, which
    interleaves several scenes in one process so that their ratio is fair)."""

    def __init__(self, preset: dict, moving_light: bool = False) -> None:
        t0 = time.perf_counter()
        self.world = build_world(preset)
        self.schedule = core_schedule()
        self.schedule.run(self.world)
        self.first_frame_ms = (time.perf_counter() - t0) * 1e3
        self.present = OffscreenPresent(self.world.resource("framebuffer"))
        self.moving_light = moving_light
        self.frame_ms: list[float] = []
        self.per_system: dict[str, list[float]] = {}

    def frame(self) -> float:
        """One frame whose camera (and, with moving_light, light) changed: every per-view system
        runs, as while exploring. Returns its milliseconds."""
        world = self.world
        world.mark_changed("camera")
        if self.moving_light:
            lt = world.resource("scene").light
            c, s = np.cos(0.01), np.sin(0.01)  # turn the light 0.57 degrees around +y
            d = world.get(lt, "light", "direction")
            world.set(lt, "light", "direction", [c * d[0] + s * d[2], d[1], -s * d[0] + c * d[2]])
        start = time.perf_counter()
        self.schedule.run(world)
        present_ms = self.present()
        ms = (time.perf_counter() - start) * 1e3
        self.frame_ms.append(ms)
        for name, t in (*world.resource("frame_stats").systems_ms.items(), ("present", present_ms)):
            self.per_system.setdefault(name, []).append(t)
        return ms


def bench(preset: dict, frames: int, moving_light: bool = False) -> dict:
    """Time ``frames`` headless frames of ``preset`` (see :class:`BenchScene`); generation runs
    once, in the warm-up frame, whose time (with JIT compilation or cache loading) is reported
    apart as ``first_frame_ms``."""
    scene = BenchScene(preset, moving_light)
    with spread_threads():
        for _ in range(frames):
            scene.frame()
    world, frame_ms, per_system, first_frame_ms = scene.world, scene.frame_ms, scene.per_system, scene.first_frame_ms
    stats = world.resource("frame_stats")
    mesh = world.get(world.single("terrain_shape"), "mesh")
    settings = world.resource("settings")
    return {
        "frame_ms": statistics.median(frame_ms),
        "frame_ms_min": min(frame_ms),
        "systems": {k: statistics.median(v) for k, v in per_system.items()},
        "triangles": mesh.n_live_triangles,  # a frame mesh's spare slots are not triangles
        "triangles_considered": stats.counters.get("triangles_considered", 0),
        "covered_pixels": int(np.isfinite(world.resource("depth")).sum()),
        "width": settings.width,
        "height": settings.height,
        "frames": frames,
        "first_frame_ms": first_frame_ms,
        "threads": num_threads(),
        "shadows": bool(settings.shadows),
        "moving_light": moving_light,
        "lod_nodes": stats.counters.get("lod_nodes", 0),
        "peak_rss_mb": peak_rss_mb(),
    }


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, in MB (Linux reports kB)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def print_bench(r: dict) -> None:
    light = "moving light" if r["moving_light"] else "still light"
    shadows = f"shadows, {light}" if r["shadows"] else "no shadows"
    if r["lod_nodes"]:  # a LOD scene's mesh is its nodes in view: say those and how many nodes
        mesh = f"{r['triangles_considered']:,} triangles in view ({r['lod_nodes']:,} LOD nodes)"
    else:
        mesh = f"{r['triangles']:,} triangles ({r['triangles_considered']:,} in view)"
    print(f"{r['source']}: {r['width']}x{r['height']}, {mesh}, {shadows}, {r['threads']} threads, {r['frames']} frames")
    width = max(len("frame"), *(len(name) for name in r["systems"]))
    print(f"  {'frame':<{width}} {r['frame_ms']:8.2f} ms median  (min {r['frame_ms_min']:.2f})")
    for name, ms in r["systems"].items():
        print(f"  {name:<{width}} {ms:8.2f} ms")
    print(f"  first frame (build + JIT or cache load): {r['first_frame_ms']:.0f} ms")
