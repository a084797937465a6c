"""``relief bench --scale`` and ``--flight``: what a frame costs as the map grows, and whether
flying over a big map ever stalls.

``--scale`` renders the same kind of terrain at each map size (generated, its height scaled with
its size so that every map has the default's proportions, framed whole, the camera changing
every frame so every per-view system runs, shadows on), each size in a fresh process so that its
peak resident memory is its own. With the level of detail the frame should not grow with the
map: the report gives each size's frame against the smallest's.

``--flight`` flies a scripted path low over the map (a straight pass across it, turning
slowly), one frame per step, and reports the median and worst frame: a stall (a frame that
waits for a whole map's worth of work) shows as a worst frame far above the median.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

from relief.engine.commands.bench import BenchScene
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write
from relief.engine.threads import spread_threads

DEFAULT_SIZES = (257, 1025, 4097, 8193)


def scale_overrides(size: int, max_error_px: float) -> list[str]:
    """A generated map of ``size`` with the default's proportions (height scaled with the size)."""
    return [f"terrain.size={size}", f"terrain.max_height={40.0 * (size - 1) / 256:g}",
            f"render.lod.max_error_px={max_error_px:g}"]


def _run_child(args: list[str]) -> dict:
    """``relief bench ARGS --json`` in a fresh process (its report has its own peak memory)."""
    proc = subprocess.run([sys.executable, "-m", "relief", "bench", *args, "--json"], capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise ReliefError(f"bench --scale: the run with {' '.join(args)} failed: {last}")
    return json.loads(proc.stdout)


def scale_bench(source: str | None, overrides: list[str], sizes: list[int], frames: int, size_px: str,
                max_error_px: float, rounds: int = 1) -> dict:
    """Each size in its own process (its peak memory its own), ``rounds`` times round robin: a
    size's frame is the median over the rounds, its ratio to the smallest the median of the
    rounds' ratios (each from runs minutes apart at most, on a machine whose speed drifts)."""
    runs: dict[int, list[dict]] = {n: [] for n in sizes}
    for _ in range(rounds):
        for n in sizes:
            args = ([source] if source else []) + [f"--set={o}" for o in (*overrides, *scale_overrides(n, max_error_px))]
            runs[n].append(_run_child([*args, "--frames", str(frames), "--size", size_px]))
    rows = []
    for n in sizes:
        report = runs[n][-1]
        ratios = [r["frame_ms"] / b["frame_ms"] for r, b in zip(runs[n], runs[sizes[0]], strict=True)]
        rows.append({"size": n, "frame_ms": statistics.median(r["frame_ms"] for r in runs[n]),
                     "frame_ms_min": min(r["frame_ms_min"] for r in runs[n]),
                     "frame_ms_rounds": [r["frame_ms"] for r in runs[n]],
                     "vs_smallest": statistics.median(ratios), "vs_smallest_rounds": ratios,
                     # drawn: in the chunks the view keeps (the map framed whole)
                     "triangles": report["triangles_considered"], "lod_nodes": report.get("lod_nodes", 0),
                     "peak_mb": max(r["peak_rss_mb"] for r in runs[n]), "systems": report["systems"]})
    return {"sizes": rows, "frames": frames, "frame_size": size_px, "max_error_px": max_error_px, "rounds": rounds}


def print_scale(r: dict) -> None:
    print(f"frame cost by map size ({r['frame_size']}, render.lod.max_error_px={r['max_error_px']:g}, shadows, "
          f"camera changing every frame, {r['frames']} frames each, each size in its own process"
          + (f", {r['rounds']} rounds round robin: medians" if r.get("rounds", 1) > 1 else "") + ")")
    print(f"  {'map':>7} {'frame ms':>9} {'x smallest':>10} {'triangles drawn':>15} {'nodes':>6} {'peak MB':>8}")
    for row in r["sizes"]:
        spread = ""
        if len(row.get("vs_smallest_rounds", [])) > 1:
            spread = f"   (rounds: {', '.join(f'{x:.2f}' for x in row['vs_smallest_rounds'])})"
        print(f"  {row['size']:>6}² {row['frame_ms']:9.2f} {row['vs_smallest']:10.2f} {row['triangles']:>15,} "
              f"{row['lod_nodes']:>6} {row['peak_mb']:8.0f}{spread}")


def plot_scale(r: dict, folder: str | Path) -> Path:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ReliefError("bench --scale -o: the plot needs matplotlib (pip install -e '.[bench]')") from None
    folder = Path(folder)
    if not folder.is_dir():
        raise ReliefError(f"{folder}: no such folder")
    sizes = [row["size"] for row in r["sizes"]]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(sizes, [row["frame_ms"] for row in r["sizes"]], "o-", label="frame (ms)")
    ax.set_xscale("log", base=2)
    ax.set_xticks(sizes, [f"{s}²" for s in sizes])
    ax.set_xlabel("map size (samples)")
    ax.set_ylabel("median frame, ms")
    ax.set_ylim(bottom=0)
    ax2 = ax.twinx()
    ax2.plot(sizes, [row["peak_mb"] for row in r["sizes"]], "s--", color="tab:orange", label="peak memory (MB)")
    ax2.set_ylabel("peak resident memory, MB")
    ax2.set_ylim(bottom=0)
    ax.set_title(f"Relief with level of detail, {r['frame_size']}, shadows")
    fig.legend(loc="upper left", bbox_to_anchor=(0.12, 0.88))
    fig.tight_layout()
    import io

    data = io.BytesIO()
    fig.savefig(data, format="png", dpi=90)
    plt.close(fig)
    return atomic_write(folder / "scale.png", lambda f: f.write(data.getvalue()))


def flight_path(lo: np.ndarray, hi: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera (position, target) at ``t`` in [0, 1]: low over the map from one corner region to
    the opposite one, weaving a little, looking ahead and down."""
    extent = hi - lo
    x = lo[0] + extent[0] * (0.1 + 0.8 * t)
    z = lo[2] + extent[2] * (0.1 + 0.8 * t + 0.08 * math.sin(6.0 * math.pi * t))
    y = hi[1] + 0.02 * max(extent[0], extent[2])
    heading = np.array([extent[0], 0.0, extent[2] * (1.0 + 0.08 * 6.0 * math.pi * math.cos(6.0 * math.pi * t))])
    heading /= np.linalg.norm(heading)
    position = np.array([x, y, z])
    ahead = 0.15 * max(extent[0], extent[2])
    return position, position + heading * ahead - np.array([0.0, 0.35 * ahead, 0.0])


def flight_bench(preset: dict, frames: int) -> dict:
    scene = BenchScene(preset)
    world = scene.world
    terrain = world.single("terrain_shape")
    if world.has(terrain, "lod") and world.resource("settings").lod_max_error_px > 0:
        lo, hi = world.get(terrain, "lod").bounds()
    else:
        mesh = world.get(terrain, "mesh")
        lo, hi = mesh.chunk_min.min(0).astype(float), mesh.chunk_max.max(0).astype(float)
    cam = world.single("camera")
    # Start on the path, untimed: the jump there from the framed view is a teleport, not flight.
    position, target = flight_path(lo, hi, 0.0)
    world.set(cam, "camera", "position", position)
    world.set(cam, "camera", "target", target)
    scene.frame()
    scene.frame_ms.clear()
    scene.per_system.clear()
    lod = world.get(terrain, "lod") if world.has(terrain, "lod") else None
    stream = lod.stream if lod is not None else None  # a streamed world: what the flight read
    before = (stream.cache.misses, stream.cache.read_bytes) if stream is not None else None
    nodes = []
    with spread_threads():
        for k in range(frames):
            position, target = flight_path(lo, hi, k / max(frames - 1, 1))
            world.set(cam, "camera", "position", position)
            world.set(cam, "camera", "target", target)
            scene.frame()
            nodes.append(world.resource("frame_stats").counters.get("lod_nodes", 0))
    ms = scene.frame_ms
    settings = world.resource("settings")
    return {"frames": frames, "frame_ms": statistics.median(ms), "frame_ms_p99": float(np.percentile(ms, 99)),
            "frame_ms_max": max(ms), "worst_vs_median": max(ms) / statistics.median(ms),
            "lod_nodes_median": int(statistics.median(nodes)), "width": settings.width, "height": settings.height,
            "worst_frame": int(np.argmax(ms)),
            "worst_frame_systems": {k: v[int(np.argmax(ms))] for k, v in scene.per_system.items() if len(v) == len(ms)},
            "systems": {k: statistics.median(v) for k, v in scene.per_system.items()},
            "first_frame_ms": scene.first_frame_ms,
            "streamed": None if stream is None else {
                "blocks_read": stream.cache.misses - before[0],
                "mb_read": (stream.cache.read_bytes - before[1]) / 2**20,
                "cache_mb": stream.cache.bytes / 2**20, "cache_limit_mb": stream.cache.limit / 2**20}}


def print_flight(r: dict) -> None:
    print(f"{r['source']}: scripted flight, {r['frames']} frames at {r['width']}x{r['height']}")
    print(f"  frame   {r['frame_ms']:8.2f} ms median, {r['frame_ms_p99']:.2f} ms 99th percentile, "
          f"{r['frame_ms_max']:.2f} ms worst ({r['worst_vs_median']:.2f}x the median)")
    print(f"  nodes   {r['lod_nodes_median']} in view (median)")
    if r.get("streamed"):
        st = r["streamed"]
        print(f"  stream  {st['blocks_read']} blocks read during the flight ({st['mb_read']:.0f} MB decoded); the "
              f"cache holds {st['cache_mb']:.0f} of {st['cache_limit_mb']:.0f} MB")
    slow = ", ".join(f"{k} {v:.1f}" for k, v in r["worst_frame_systems"].items() if v >= 1.0)
    print(f"  worst frame ({r['worst_frame']}): {slow}")
    width = max(len(name) for name in r["systems"])
    for name, ms in r["systems"].items():
        print(f"  {name:<{width}} {ms:8.2f} ms")
