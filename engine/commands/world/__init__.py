"""``relief world build`` and ``relief world info``: tiled worlds on dask, stored as zarr.

The driver (this process) makes the store, hands one task per tile and phase to dask (a
cluster of processes on this machine, or ``--scheduler ADDRESS``), and writes the manifest as
tasks finish: it is the only writer of the manifest; the workers write chunks. See
``tasks.py`` for what a task does and ``engine/worldstore.py`` for the store's layout.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from relief.engine.errors import ReliefError
from relief.engine.files import remove_leftover_temporaries
from relief.engine.preset import erodes, height_scale
from relief.engine.progress import Progress, format_seconds
from relief.engine.worldstore import (
    CHUNK,
    FORMAT,
    MANIFEST,
    VERSION,
    Tiling,
    open_world,
    read_manifest,
    tiling_of,
    write_manifest,
)
from relief.systems.lod import stored_slope_levels
from relief.systems.lod.kernels import NODE

from .tasks import SCRATCH, Spec, erode_tile, finish_tile, tile_range

# How many times dask reruns a tile whose worker died before giving up on the build.
RETRIES = 3


def erosion_halo(erosion: dict) -> int:
    """Samples of context an eroded tile needs on each side: a droplet moves at most one cell a
    step for its lifetime, and its brush reaches ``radius`` further; thermal erosion spreads one
    cell a pass."""
    return int(erosion["lifetime"]) + int(erosion["radius"]) + 2 + int(erosion["thermal"]["iterations"])


def world_attributes(preset: dict, tiling: Tiling) -> dict:
    """The store's attributes: what built it and at what scale (the same inputs give the same
    attributes, so a resumed build ends with the same bytes)."""
    t = preset["terrain"]
    rows, cols = tiling.shape
    # The world is the preset's terrain at the world's size: its proportions are kept, so its
    # height grows with its side as a heightmap file's does.
    scale = (max(rows, cols) - 1) / (t["size"] - 1)
    return {
        "format": FORMAT,
        "version": VERSION,
        "tiling": tiling.as_dict(),
        "shape": [rows, cols],
        "levels": tiling.levels,
        "cell_size": float(t["cell_size"]),
        "max_height": height_scale(preset) * scale,
        "scale": scale,
        "heights": "normalised to [0, 1] over the whole world; world height = h * max_height",
        "mips": "height/l holds every 2**l-th sample of height/0 (decimated)",
        "lod": {"node": NODE, "levels": lod_levels(tiling), "slopes": list(stored_slope_levels(tiling.levels)),
                "layout": "lod/l: (error, lowest, highest) of the level-of-detail nodes of level l, normalised; "
                          "slope/l: the full resolution's central differences (along x, along z) at height/l's "
                          "samples, one-sided at the world's border"},
        "erosion": "droplets per sample as the preset's map, tiles blended over their halos" if erodes(preset["erosion"])
        else "none",
        "preset": preset,
    }


def lod_levels(tiling: Tiling) -> int:
    """The level-of-detail levels whose nodes fit in a tile (each tile stores its own nodes'
    pyramid, lod/0 .. lod/K; the coarser levels come from the mip at K when the world opens)."""
    return min(tiling.levels, int(math.log2(tiling.cells // NODE)))


def check_buildable(preset: dict, tiling: Tiling, source: str) -> None:
    t = preset["terrain"]
    if t["heightmap"] is not None:
        raise ReliefError(f"{source}: a world is generated from a preset; this one loads a heightmap "
                          f"({t['heightmap']}), which `relief explore` opens as it is")
    if t["generator"] != "perlin":
        raise ReliefError(f"{source}: terrain.generator: worlds are built with perlin (noise is a function of a "
                          f"sample's place, so tiles agree); {t['generator']} draws the whole map at once")
    if erodes(preset["erosion"]):
        halo = erosion_halo(preset["erosion"])
        if 2 * halo > tiling.cells:
            raise ReliefError(f"--tile-size {tiling.tile_size}: eroded tiles overlap their neighbours by "
                              f"{halo} samples on each side (erosion.lifetime + radius + thermal passes), more "
                              f"than half a tile: use --tile-size {_fitting_tile(halo)} or more")


def _fitting_tile(halo: int) -> int:
    return (1 << max(5, math.ceil(math.log2(2 * halo)))) + 1


def _height_codec():
    """zstd after a byte shuffle (the floats' exponent bytes side by side): an eroded 2049² world
    takes 14.1 MB, against 18.4 MB with plain zstd (1.55x and 1.16x smaller than raw floats)."""
    from zarr.codecs import BloscCodec

    return BloscCodec(cname="zstd", clevel=3, shuffle="shuffle")


def _create_store(path: Path, attrs: dict, tiling: Tiling, scratch: bool) -> None:
    import zarr
    from zarr.codecs import ZstdCodec

    group = zarr.open_group(str(path), mode="w-", attributes=attrs)
    height = group.create_group("height")
    for level in range(tiling.levels + 1):
        chunk = tiling.level_chunk(level)
        # Missing chunks read as NaN (never a height), so a damaged store is found, not drawn flat.
        height.create_array(str(level), shape=tiling.level_shape(level), chunks=(chunk, chunk),
                           dtype="float32", fill_value=np.nan, compressors=_height_codec())
    for level in attrs["lod"]["slopes"]:
        chunk = tiling.level_chunk(level)
        group.create_array(f"slope/{level}", shape=(2, *tiling.level_shape(level)), chunks=(2, chunk, chunk),
                           dtype="float32", fill_value=np.nan, compressors=_height_codec())
    lod = group.create_group("lod")
    for level in range(attrs["lod"]["levels"] + 1):
        per_tile = tiling.cells // (NODE << level)
        lod.create_array(str(level), shape=(3, tiling.tiles_y * per_tile, tiling.tiles_x * per_tile),
                         chunks=(3, per_tile, per_tile), dtype="float32", fill_value=np.nan,
                         compressors=ZstdCodec(level=3))
    if scratch:
        _create_scratch(path, tiling, attrs)


def _create_scratch(path: Path, tiling: Tiling, attrs: dict) -> None:
    import zarr
    from zarr.codecs import ZstdCodec

    side = tiling.tile_size + 2 * erosion_halo(attrs["preset"]["erosion"])
    zarr.create_array(f"{path}/{SCRATCH}", shape=(tiling.tiles_y, tiling.tiles_x, side, side),
                      chunks=(1, 1, side, side), dtype="float32", fill_value=np.nan,
                      compressors=ZstdCodec(level=1), overwrite=True)


def _prepare(path: Path, attrs: dict, tiling: Tiling, resume: bool) -> dict:
    """Make the store (or check the one being resumed) and return its manifest."""
    if path.exists():
        if not resume:
            raise ReliefError(f"{path}: already exists; add --resume to finish (or check) that build, or remove it "
                              "to build anew")
        group = open_world(path)
        old = dict(group.attrs)
        if old != attrs:
            diff = sorted(k for k in set(old) | set(attrs) if old.get(k) != attrs.get(k))
            raise ReliefError(f"{path}: --resume: the world there was built with other settings ({', '.join(diff)} "
                              "differ); use the same SOURCE, --set, --tiles and --tile-size, or another -o")
        _remove_leftovers(path)
        manifest = read_manifest(path)
        if "eroded" in manifest and not (path / SCRATCH).exists():
            _create_scratch(path, tiling, attrs)
            manifest.pop("eroded")
        return manifest
    if resume:
        raise ReliefError(f"{path}: --resume: no world there to resume")
    if not path.parent.exists():
        raise ReliefError(f"{path}: the folder {path.parent} does not exist")
    try:
        _create_store(path, attrs, tiling, erodes(attrs["preset"]["erosion"]))
    except OSError as exc:
        raise ReliefError(f"{path}: cannot create the world: {exc.strerror or exc}") from None
    manifest: dict = {"tiles": []}
    write_manifest(path, manifest)
    return manifest


def _remove_leftovers(path: Path) -> None:
    """Files a killed build left half-written — chunks (zarr writes FILE.UUID.partial, then
    renames it) and the manifest's temporary copy: never read, but not part of a finished store
    either."""
    for partial in path.rglob("*.partial"):
        partial.unlink(missing_ok=True)
    remove_leftover_temporaries(path / MANIFEST)


def connect(scheduler: str | None, workers: int | None, threads: int = 1):
    """A dask client: on ``scheduler`` (an address such as tcp://10.0.0.5:8786), or on a
    cluster of worker processes on this machine, one per core, one numba thread each (so that
    the tiles share the cores instead of crowding them). ``threads`` > 1 gives each process
    that many dask threads and numba threads (the benchmark's other layout: a process runs
    its tiles one at a time, see tasks.one_at_a_time, each on all its numba threads)."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ReliefError(f"--scheduler {scheduler}: no dask scheduler answers there ({exc})") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=threads, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                           env={"NUMBA_NUM_THREADS": str(threads)})
    return Client(cluster), cluster


class Report:
    """What the build measured, for the closing lines (and ``--json`` in tests)."""

    def __init__(self) -> None:
        self.phases: dict[str, tuple[int, float]] = {}
        self.peak_mb = 0.0

    def line(self) -> str:
        parts = [f"{name} {n} tiles in {format_seconds(s)} ({n / max(s, 1e-9):.2f} tiles/s)"
                 for name, (n, s) in self.phases.items() if n]
        return "; ".join(parts) + (f"; peak worker memory {self.peak_mb:.0f} MB" if self.peak_mb else "")


def _run_phase(client, name: str, fn, spec: Spec, todo: list[tuple[int, int]], args: tuple, on_done,
               report: Report) -> list:
    """Run ``fn(spec, ty, tx, *args)`` for every tile of ``todo`` on the cluster, calling
    ``on_done(tile, result)`` in this process as each finishes."""
    from distributed import as_completed

    if not todo:
        return []
    bar = Progress(len(todo), f"world: {name}", unit="tiles")
    start = time.perf_counter()
    futures = {client.submit(fn, spec, ty, tx, *args, retries=RETRIES, pure=False): (ty, tx) for ty, tx in todo}
    results = []
    try:
        for i, future in enumerate(as_completed(futures), 1):
            result = future.result()
            tile = futures[future]
            results.append((tile, result))
            on_done(tile, result)
            bar.update(i)
    finally:
        bar.close()
        for future in futures:
            future.cancel()
    report.phases[name] = (len(todo), time.perf_counter() - start)
    return results


def _tile_id(tile: tuple[int, int]) -> str:
    return f"{tile[0]},{tile[1]}"


def build(preset: dict, source: str, output: str, tiling: Tiling, *, scheduler: str | None = None,
          resume: bool = False, workers: int | None = None, threads: int = 1, say=print) -> Report:
    """Build (or finish) the world ``output``; returns what was measured."""
    path = Path(output)
    check_buildable(preset, tiling, source)
    attrs = world_attributes(preset, tiling)
    client, cluster = connect(scheduler, workers, threads)  # first: a scheduler that does not answer writes nothing
    try:
        return _build(client, preset, path, tiling, attrs, resume, say, scheduler)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _build(client, preset: dict, path: Path, tiling: Tiling, attrs: dict, resume: bool, say, scheduler) -> Report:
    manifest = _prepare(path, attrs, tiling, resume)
    report = Report()
    if manifest.get("complete"):
        say(f"{path}: already complete ({len(manifest['tiles'])} tiles); nothing to do")
        return report
    eroding = erodes(preset["erosion"])
    t = preset["terrain"]
    spec = Spec(store=str(path.resolve()), tiling=tiling, terrain=t, erosion=preset["erosion"] if eroding else None,
                droplets_per_sample=preset["erosion"]["droplets"] / float(t["size"] ** 2),
                halo=erosion_halo(preset["erosion"]) if eroding else 0,
                max_height=attrs["max_height"], cell_size=attrs["cell_size"],
                slope_levels=tuple(attrs["lod"]["slopes"]))
    rows, cols = tiling.shape
    say(f"building {path}: a {cols}x{rows} world, {tiling.tiles_x}x{tiling.tiles_y} tiles of {tiling.tile_size}"
        + (f", eroded ({spec.droplets_per_sample * rows * cols:,.0f} droplets, halo {spec.halo})" if eroding else ""))
    try:
        say(f"dask: {len(client.scheduler_info().get('workers', {}))} workers"
            + (f" at {scheduler}" if scheduler else " on this machine"))

        def peak(result: float) -> None:
            report.peak_mb = max(report.peak_mb, result)

        if "range" not in manifest:
            ranges = _run_phase(client, "range", tile_range, spec, tiling.tiles(), (),
                                lambda tile, r: peak(r[2]), report)
            manifest["range"] = [min(r[0] for _, r in ranges), max(r[1] for _, r in ranges)]
            write_manifest(path, manifest)
        lo, hi = manifest["range"]

        def tiles_phase(name: str, fn, listed: str) -> None:
            """Run ``fn`` for every tile the manifest's ``listed`` entry does not hold yet,
            adding each to it (written at once) as it finishes."""
            done = set(manifest.setdefault(listed, []))

            def finished(tile, result):
                peak(result)
                done.add(_tile_id(tile))
                manifest[listed] = sorted(done)
                write_manifest(path, manifest)

            todo = [tl for tl in tiling.tiles() if _tile_id(tl) not in done]
            _run_phase(client, name, fn, spec, todo, (lo, hi), finished, report)

        if eroding:
            tiles_phase("erode", erode_tile, "eroded")
        tiles_phase("write", finish_tile, "tiles")
    except ReliefError:
        raise
    except Exception as exc:
        if type(exc).__name__ in ("KilledWorker", "CancelledError", "CommClosedError", "TimeoutError"):
            raise ReliefError(f"{path}: the build stopped: {type(exc).__name__}: {exc}; what is done is kept: "
                              "rerun with --resume") from None
        raise
    _remove_leftovers(path)  # from workers killed mid-write (their tasks ran again elsewhere)
    if eroding:
        shutil.rmtree(path / "scratch", ignore_errors=True)
        manifest.pop("eroded", None)
    manifest["complete"] = True
    write_manifest(path, manifest)
    return report


def info(path: str) -> list[str]:
    """``relief world info``: what a world is and how far its build got."""
    group = open_world(path)
    attrs = dict(group.attrs)
    tiling = tiling_of(attrs)
    manifest = read_manifest(path)
    rows, cols = tiling.shape
    done = len(manifest.get("tiles", []))
    t = attrs["preset"]["terrain"]
    on_disk = sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())
    lines = [
        f"{path}: Relief world (format {attrs['version']})",
        f"  size        {cols} x {rows} samples ({cols * rows / 1e6:,.1f} M), {tiling.tiles_x} x {tiling.tiles_y} "
        f"tiles of {tiling.tile_size}",
        f"  extent      {(cols - 1) * attrs['cell_size']:g} x {(rows - 1) * attrs['cell_size']:g} world units, "
        f"height up to {attrs['max_height']:g}",
        f"  levels      height/0 .. height/{attrs['levels']} (chunks of {min(CHUNK, tiling.cells)})",
        _lod_line(attrs.get("lod")),
        f"  generator   perlin, seed {t['seed']}, grid {t['grid']}, {t['octaves']} octaves, {t['fractal']}",
        f"  erosion     {attrs['erosion']}",
        f"  build       {'complete' if manifest.get('complete') else 'unfinished'}: {done} of {len(tiling.tiles())} "
        f"tiles written" + ("" if manifest.get("complete") else " (finish with --resume)"),
        f"  on disk     {on_disk / 2**20:,.1f} MB",
    ]
    return lines


def _lod_line(lod: dict | None) -> str:
    if not lod:
        return ("  streaming   no stored level-of-detail pyramid (built by an earlier Relief): each open reads the "
                "tiles once; build it again to open at once")
    slopes = lod.get("slopes", [])
    return (f"  streaming   node pyramid lod/0 .. lod/{lod['levels']}"
            + (f", slopes at height/{slopes[0]} .. height/{slopes[-1]}" if slopes else ""))


def main_build(args, preset: dict) -> int:
    from relief.engine.worldstore import parse_tiling

    tiling = parse_tiling(args.tiles, args.tile_size)
    if args.workers is not None and args.workers < 1:
        raise ReliefError(f"--workers: expected a positive integer, got {args.workers}")
    started = time.perf_counter()
    report = build(preset, args.source or "default", args.output, tiling, scheduler=args.scheduler,
                   resume=args.resume, workers=args.workers)
    if report.phases:
        print(f"wrote {args.output} in {format_seconds(time.perf_counter() - started)}: {report.line()}")
    sys.stdout.flush()
    return 0
