"""``relief bench --seams`` and ``relief bench --world``: what tiling costs a world.

``--seams`` builds an eroded world in tiles and erodes the same world in one piece (the same
normalised noise, the same droplets per sample), and compares the two: the mean and largest
difference in the bands where tiles overlap (within one halo of a tile border) against the same
figures inside the tiles, relative to the relief. Two erosions with different droplets never
agree sample for sample, so the interior's figure is the floor; a seam shows as a band figure
above it. With ``-o DIR`` it writes DIR/seams.png: the difference map with the tile borders.

``--world`` times builds of growing worlds (``--sizes`` tiles a side) on 1 and 2 worker
processes: tiles per second and the per-tile cost, which should stay flat as the world grows.
"""

from __future__ import annotations

import io
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from relief.engine.errors import ReliefError
from relief.engine.worldstore import Tiling


def _band_mask(tiling: Tiling, halo: int) -> np.ndarray:
    """True for samples within ``halo`` of a border two tiles share."""
    rows, cols = tiling.shape
    r = np.arange(rows)
    c = np.arange(cols)
    near_r = np.zeros(rows, bool)
    near_c = np.zeros(cols, bool)
    for k in range(1, tiling.tiles_y):
        near_r |= np.abs(r - k * tiling.cells) <= halo
    for k in range(1, tiling.tiles_x):
        near_c |= np.abs(c - k * tiling.cells) <= halo
    return near_r[:, None] | near_c[None, :]


def seams_bench(preset: dict, tiles: int, tile_size: int, workers: int | None, out_dir: str | None) -> dict:
    import zarr

    from relief.engine.commands.world import build, erosion_halo
    from relief.engine.worldstore import parse_tiling
    from relief.systems.generation import erode
    from relief.systems.generation.noise import perlin_heightmap

    if preset["erosion"]["droplets"] == 0:
        raise ReliefError("bench --seams: the preset erodes nothing; set e.g. --set erosion.droplets=40000")
    tiling = parse_tiling(f"{tiles}x{tiles}", tile_size)
    folder = Path(tempfile.mkdtemp(prefix="relief-seams-"))
    try:
        store = folder / "world.zarr"
        t0 = time.perf_counter()
        report = build(preset, "bench", str(store), tiling, workers=workers, say=lambda _: None)
        tiled_s = time.perf_counter() - t0
        tiled = zarr.open_group(str(store), mode="r")["height/0"][:]
        attrs = dict(zarr.open_group(str(store), mode="r").attrs)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    t = preset["terrain"]
    size = tiling.shape[0]
    whole = perlin_heightmap(size, t["seed"], t["grid"], t["octaves"], t["persistence"], t["lacunarity"], t["fractal"],
                             t["warp"]["strength"], t["warp"]["frequency"], t["tileable"])
    settings = dict(preset["erosion"])
    settings["droplets"] = int(round(preset["erosion"]["droplets"] / t["size"] ** 2 * whole.size))
    t0 = time.perf_counter()
    single = erode(whole, settings, int(t["seed"]), attrs["max_height"], attrs["cell_size"])
    single_s = time.perf_counter() - t0
    halo = erosion_halo(preset["erosion"])
    relief = float(single.max() - single.min()) or 1.0
    diff = np.abs(tiled.astype(np.float64) - single) / relief
    band = _band_mask(tiling, halo)
    changed = np.abs(single.astype(np.float64) - whole) / relief  # what erosion did at all
    # Blending two erosions averages their channels: a seam would also show as erosion that
    # fades in the bands. What erosion did to the tiled world, in the bands against inside.
    carved = np.abs(tiled.astype(np.float64) - whole) / relief
    out = {
        "world": size, "tiles": tiles, "tile_size": tile_size, "halo": halo, "droplets": settings["droplets"],
        "band_mean_pct": 100 * float(diff[band].mean()), "band_max_pct": 100 * float(diff[band].max()),
        "interior_mean_pct": 100 * float(diff[~band].mean()), "interior_max_pct": 100 * float(diff[~band].max()),
        "erosion_mean_pct": 100 * float(changed.mean()),
        "carved_band_pct": 100 * float(carved[band].mean()), "carved_interior_pct": 100 * float(carved[~band].mean()),
        "tiled_s": tiled_s, "single_s": single_s, "peak_worker_mb": report.peak_mb,
    }
    if out_dir:
        out["image"] = str(_seams_image(diff, tiling, Path(out_dir)))
    return out


def _seams_image(diff: np.ndarray, tiling: Tiling, folder: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from relief.engine.files import atomic_write

    folder.mkdir(parents=True, exist_ok=True)
    # Each pixel the largest difference of a block of samples (a seam would stand out more, not
    # less), so that the image stays small.
    block = max(1, diff.shape[0] // 400)
    rows, cols = diff.shape[0] // block * block, diff.shape[1] // block * block
    pooled = diff[:rows, :cols].reshape(rows // block, block, cols // block, block).max(axis=(1, 3))
    fig, ax = plt.subplots(figsize=(6.0, 5.2), dpi=80)
    im = ax.imshow(100 * pooled, cmap="magma", vmin=0, vmax=max(1e-6, float(np.percentile(100 * pooled, 99.5))),
                   extent=(0, cols, rows, 0), interpolation="nearest")
    for k in range(1, tiling.tiles_x):
        ax.axvline(k * tiling.cells, color="cyan", lw=0.5, alpha=0.6)
    for k in range(1, tiling.tiles_y):
        ax.axhline(k * tiling.cells, color="cyan", lw=0.5, alpha=0.6)
    fig.colorbar(im, ax=ax, label=f"|tiled - single piece|, % of the relief (max of {block}x{block})")
    ax.set_title(f"eroded in {tiling.tiles_x}x{tiling.tiles_y} tiles vs in one piece (tile borders in cyan)",
                 fontsize=9)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    image = Image.open(buffer).convert("RGB").quantize(96)
    path = folder / "seams.png"
    atomic_write(path, lambda f: image.save(f, format="PNG", optimize=True))
    return path


def print_seams(r: dict) -> None:
    print(f"world {r['world']}x{r['world']} in {r['tiles']}x{r['tiles']} tiles of {r['tile_size']} "
          f"(halo {r['halo']}), {r['droplets']:,} droplets; differences to the single-piece erosion, "
          "% of the relief:")
    print(f"  {'':<22}{'mean':>8}{'max':>8}")
    print(f"  {'overlap bands':<22}{r['band_mean_pct']:8.3f}{r['band_max_pct']:8.2f}")
    print(f"  {'tile interiors':<22}{r['interior_mean_pct']:8.3f}{r['interior_max_pct']:8.2f}")
    print(f"  (erosion itself moved the ground by {r['erosion_mean_pct']:.3f} % on average in one piece; in tiles "
          f"{r['carved_band_pct']:.3f} % in the bands, {r['carved_interior_pct']:.3f} % inside)")
    print(f"tiled build {r['tiled_s']:.1f} s, single piece {r['single_s']:.1f} s, peak worker memory "
          f"{r['peak_worker_mb']:.0f} MB")
    if "image" in r:
        print(f"wrote {r['image']}")


# The layouts the world benchmark compares, as (worker processes, threads each): one process,
# the default (a process per core, a thread each), and one process whose numba loops use both
# cores (dask threads inside one process share its tiles' lock, so tiles run in turn).
LAYOUTS = ((1, 1), (2, 1), (1, 2))


def layout_name(processes: int, threads: int) -> str:
    return f"{processes} process{'es' if processes > 1 else ''} x {threads} thread{'s' if threads > 1 else ''}"


def world_bench(preset: dict, sides: list[int], tile_size: int, layouts=LAYOUTS, runs: int = 1) -> dict:
    """Build worlds of ``side`` x ``side`` tiles on each layout of (processes, threads) (median
    of ``runs``)."""
    from relief.engine.commands.world import build
    from relief.engine.worldstore import parse_tiling

    rows = []
    for n_workers, threads in layouts:
        for side in sides:
            tiling = parse_tiling(f"{side}x{side}", tile_size)
            times, peak = [], 0.0
            for _ in range(runs):
                folder = Path(tempfile.mkdtemp(prefix="relief-world-bench-"))
                try:
                    report = build(preset, "bench", str(folder / "w.zarr"), tiling, workers=n_workers,
                                   threads=threads, say=lambda _: None)
                finally:
                    shutil.rmtree(folder, ignore_errors=True)
                times.append(sum(s for _, s in report.phases.values()))
                peak = max(peak, report.peak_mb)
            seconds = statistics.median(times)
            n = side * side
            rows.append({"workers": n_workers, "threads": threads, "layout": layout_name(n_workers, threads),
                         "tiles": n, "world": tiling.shape[0], "seconds": seconds, "tiles_per_s": n / seconds,
                         "ms_per_tile": 1000 * seconds / n, "peak_worker_mb": peak})
    out = {"tile_size": tile_size, "runs": runs, "rows": rows}
    # From the per-tile cost of the biggest world on its fastest layout: a 65537² world of the
    # same tiles on this machine.
    most = max(r["tiles"] for r in rows)
    best = min((r for r in rows if r["tiles"] == most), key=lambda r: r["ms_per_tile"])
    cells = tile_size - 1
    n = (65536 // cells) ** 2
    out["estimate_65537"] = {"tiles": n, "hours_this_machine": n * best["ms_per_tile"] / 1000 / 3600,
                             "workers": best["workers"], "layout": best["layout"]}
    return out


def plot_world(report: dict, folder: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from relief.engine.files import atomic_write

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    for name in dict.fromkeys(r["layout"] for r in report["rows"]):
        rs = [r for r in report["rows"] if r["layout"] == name]
        ax.plot([r["tiles"] for r in rs], [r["tiles_per_s"] for r in rs], "o-", label=name)
    ax.set_xscale("log", base=2)
    ax.set_xlabel(f"tiles in the world (tiles of {report['tile_size']})")
    ax.set_ylabel("tiles per second")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("relief world build: throughput as the world grows")
    fig.tight_layout()
    path = out / "world.png"
    atomic_write(path, lambda f: fig.savefig(f, format="png"))
    plt.close(fig)
    return path


def print_world(r: dict) -> None:
    print(f"world builds, tiles of {r['tile_size']} (median of {r['runs']}; cluster start-up not counted)")
    print(f"{'layout':>22} {'tiles':>6} {'world':>7} {'seconds':>8} {'tiles/s':>8} {'ms/tile':>8} {'peak MB':>8}")
    for row in r["rows"]:
        print(f"{row['layout']:>22} {row['tiles']:>6} {row['world']:>7} {row['seconds']:8.2f} "
              f"{row['tiles_per_s']:8.2f} {row['ms_per_tile']:8.1f} {row['peak_worker_mb']:8.0f}")
    e = r["estimate_65537"]
    print(f"so a 65537² world ({e['tiles']:,} such tiles) would take about {e['hours_this_machine']:.1f} h here with "
          f"{e['layout']}, and about 1/N of that on N such machines")
