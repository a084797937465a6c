"""relief bench --experiment: the source document's experiment (its figures 5 and 6), redone.

Frame time against polygon count — the ``detail`` step over a 300 x 300 map, and larger maps —
with the terrain seen from straight above covering about 25 %, 50 % and 100 % of the frame height
squared, at 800 x 600 and 1920 x 1080; and each stage's share of the frame (from mean times,
which add up as medians do not: what the stages leave of the frame is "other", the schedule's
own Python). Writes ``experiment.json`` and, when matplotlib is installed (``pip install -e
'.[bench]'``), the plots ``frame_vs_polygons.png`` and ``stage_shares.png``. Says each point on
stderr as it is measured (the whole sweep takes a minute or more).
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import sys
from pathlib import Path
from typing import Any

from relief.engine.commands.bench import BenchScene
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write
from relief.engine.preset import apply_overrides
from relief.engine.threads import spread_threads

MAPS = [(300, d) for d in (8, 6, 4, 3, 2, 1)] + [(513, 1), (1025, 1)]
COVERAGE = (0.25, 0.5, 1.0)
RESOLUTIONS = ((800, 600), (1920, 1080))
STAGES = {"shading": ("shading", "phong"), "vertex stage": ("vertex",), "raster": ("raster",),
          "shadow": ("shadow",), "sky, haze and AA": ("atmosphere", "antialias"), "present": ("present",)}


def _scene(base: dict[str, Any], size: int, detail: int, coverage: float, resolution: tuple[int, int]) -> dict:
    extent = size - 1.0
    fov = 60.0
    distance = (extent / 2) / math.tan(math.radians(fov / 2)) / math.sqrt(coverage)
    centre = extent / 2
    top = base["terrain"]["max_height"] * 0.5
    return apply_overrides(base, [
        f"terrain.size={size}", f"terrain.detail={detail}", f"render.width={resolution[0]}",
        f"render.height={resolution[1]}", f"camera.position=[{centre}, {top + distance}, {centre}]",
        f"camera.target=[{centre}, 0, {centre}]", "camera.up=[0, 0, -1]", f"camera.fov_y={fov}",
        f"camera.far={10 * (distance + extent)}",
    ], "experiment")


def run(base: dict[str, Any], frames: int = 10, maps=MAPS, coverage=COVERAGE, resolutions=RESOLUTIONS,
        stream=None) -> dict:
    """Every point of the sweep, each said on ``stream`` (stderr) as it is measured."""
    stream = sys.stderr if stream is None else stream
    rows = []
    total = len(resolutions) * len(coverage) * len(maps)
    for resolution in resolutions:
        for cover in coverage:
            for size, detail in maps:
                scene = BenchScene(_scene(base, size, detail, cover, resolution))
                with spread_threads():
                    for _ in range(frames):
                        scene.frame()
                mesh = scene.world.get(scene.world.resource("scene").terrain, "mesh")
                rows.append({
                    "width": resolution[0], "height": resolution[1], "coverage": cover, "size": size,
                    "detail": detail, "triangles": mesh.n_triangles,
                    "frame_ms": statistics.median(scene.frame_ms),
                    "systems_ms": {k: statistics.median(v) for k, v in scene.per_system.items()},
                    "frame_ms_mean": statistics.fmean(scene.frame_ms),
                    "systems_ms_mean": {k: statistics.fmean(v) for k, v in scene.per_system.items()},
                })
                print(f"experiment {len(rows)}/{total}: {resolution[0]}x{resolution[1]}, {cover:.0%} of the frame, "
                      f"{size}² detail {detail} ({mesh.n_triangles:,} triangles): {rows[-1]['frame_ms']:.1f} ms",
                      file=stream, flush=True)
    return {"machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
            "frames_per_point": frames, "shadow_map": base["render"]["shadow_map"],
            "shadows": base["render"]["shadows"], "results": rows}


def plot(report: dict, folder: Path) -> list[Path]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    written = []
    rows = report["results"]
    resolutions = sorted({(r["width"], r["height"]) for r in rows})
    coverages = sorted({r["coverage"] for r in rows})
    fig, axes = plt.subplots(1, len(resolutions), figsize=(11, 4.2), sharey=True, squeeze=False)
    axes = axes[0]
    for ax, (w, h) in zip(axes, resolutions, strict=True):
        for cover in coverages:
            pts = sorted((r["triangles"], r["frame_ms"]) for r in rows
                         if r["width"] == w and r["coverage"] == cover)
            if pts:
                ax.plot(*zip(*pts, strict=True), marker="o", label=f"{cover:.0%} of the frame")
        ax.set_xscale("log")
        ax.set_title(f"{w} x {h}")
        ax.set_xlabel("triangles")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("frame time, ms (median)")
    axes[0].legend()
    fig.suptitle(f"Relief frame time vs polygon count ({report['machine']})")
    fig.tight_layout()
    written.append(_save(fig, folder / "frame_vs_polygons.png", atomic_write))
    plt.close(fig)

    full = [r for r in rows if r["coverage"] == coverages[-1] and (r["width"], r["height"]) == resolutions[0]]
    full.sort(key=lambda r: r["triangles"])
    fig, ax = plt.subplots(figsize=(9, 4.2))
    bottom = [0.0] * len(full)
    labels = [f"{r['triangles'] // 1000}k" for r in full]
    for stage, share in stage_shares(full).items():
        ax.bar(labels, share, bottom=bottom, label=stage)
        bottom = [b + s for b, s in zip(bottom, share, strict=True)]
    ax.set_ylabel("share of the frame, % (mean times)")
    ax.set_xlabel(f"triangles (map covering {coverages[-1]:.0%}, {resolutions[0][0]} x {resolutions[0][1]})")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Where a frame's time goes")
    fig.tight_layout()
    written.append(_save(fig, folder / "stage_shares.png", atomic_write))
    plt.close(fig)
    return written


def stage_shares(rows: list[dict]) -> dict[str, list[float]]:
    """Each stage's share of each row's frame in %, from mean times, and "other" for the rest of
    the frame: the shares of a row add up to 100."""
    shares = {stage: [100.0 * sum(r["systems_ms_mean"].get(n, 0.0) for n in names) / r["frame_ms_mean"] for r in rows]
              for stage, names in STAGES.items()}
    shares["other"] = [max(0.0, 100.0 - sum(s[k] for s in shares.values())) for k in range(len(rows))]
    return shares


def _save(fig, path: Path, atomic_write) -> Path:
    import io

    data = io.BytesIO()
    fig.savefig(data, format="png", dpi=90)
    return atomic_write(path, lambda f: f.write(data.getvalue()))


def experiment(base: dict[str, Any], folder: str | Path, frames: int = 10, **kw) -> list[Path]:
    folder = Path(folder)
    if not folder.parent.is_dir():
        raise ReliefError(f"{folder}: folder {folder.parent} does not exist")
    folder.mkdir(exist_ok=True)
    report = run(base, frames, **kw)
    text = json.dumps(report, indent=2).encode("utf-8")
    written = [atomic_write(folder / "experiment.json", lambda f: f.write(text))]
    return written + plot(report, folder)
