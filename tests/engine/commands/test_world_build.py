"""relief world build / info: tiled worlds on a dask LocalCluster of two worker processes
(127.0.0.1 only), stored as zarr; equal to the single-piece map, resumable to the same bytes,
and every user mistake one clear line."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from relief.engine.commands import world
from relief.engine.commands.cli import main
from relief.engine.errors import ReliefError
from relief.engine.sources import resolve
from relief.engine.worldstore import BLOCK, MANIFEST, SampleCache, parse_tiling, read_manifest, world_heights
from relief.systems.generation import erode
from relief.systems.generation.noise import perlin_heightmap

ERODED = ["erosion.droplets=1500", "erosion.lifetime=12", "erosion.radius=2"]


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", env={"NUMBA_NUM_THREADS": "1"}) as c:
        yield c


def build(tmp_path, cluster, tiles="2x2", tile_size=33, overrides=(), name="w.zarr", **kw):
    preset = resolve(None, list(overrides))
    out = tmp_path / name
    world.build(preset, "default", str(out), parse_tiling(tiles, tile_size), scheduler=cluster.scheduler_address,
                say=lambda _: None, **kw)
    return out, preset


def store_bytes(path: Path) -> dict[str, str]:
    """Every file of a store and the digest of its bytes."""
    return {str(f.relative_to(path)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(path.rglob("*")) if f.is_file()}


def single_piece(preset, size):
    t = preset["terrain"]
    return perlin_heightmap(size, t["seed"], t["grid"], t["octaves"], t["persistence"], t["lacunarity"],
                            t["fractal"], t["warp"]["strength"], t["warp"]["frequency"], t["tileable"])


@pytest.mark.parametrize("overrides", [(), ("terrain.fractal=ridged", "terrain.warp.strength=0.2"),
                                       ("terrain.tileable=true",)])
def test_a_world_equals_the_single_piece_map_to_the_bit(tmp_path, cluster, overrides):
    out, preset = build(tmp_path, cluster, "3x3", 33, overrides)
    group = zarr.open_group(str(out), mode="r")
    whole = single_piece(preset, 97)
    assert np.array_equal(group["height/0"][:], whole)
    for level in range(1, group.attrs["levels"] + 1):  # the mips are every 2**l-th sample
        assert np.array_equal(group[f"height/{level}"][:], whole[::1 << level, ::1 << level])
    assert group.attrs["levels"] == 1 and read_manifest(out)["complete"]


def test_a_long_world_is_the_first_rows_of_the_square_one(tmp_path, cluster):
    out, preset = build(tmp_path, cluster, "3x1", 33)
    h = zarr.open_group(str(out), mode="r")["height/0"][:]
    assert h.shape == (33, 97)
    raw = world.tasks.raw_noise(world.tasks.Spec("", parse_tiling("3x3", 33), preset["terrain"], None, 0, 0, 1, 1),
                                0, 0, 33, 97)
    assert np.allclose(h, (raw - raw.min()) / (raw.max() - raw.min()), atol=1e-6)


def test_a_world_is_a_source_like_any_heightmap(tmp_path, cluster, capsys):
    """2x2 tiles of 129 are the default preset's 257² map: its render is the default's, exactly."""
    out, _ = build(tmp_path, cluster, "2x2", 129)
    assert main(["render", str(out), "--size", "96x72", "-o", str(tmp_path / "w.png")]) == 0
    assert main(["render", "--size", "96x72", "-o", str(tmp_path / "d.png")]) == 0
    from PIL import Image

    a = np.asarray(Image.open(tmp_path / "w.png"))
    b = np.asarray(Image.open(tmp_path / "d.png"))
    assert np.array_equal(a, b)
    assert not list(tmp_path.glob("w.zarr.*"))  # read from the store: nothing decoded beside it
    assert main(["world", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "257 x 257 samples" in text and "complete: 4 of 4 tiles" in text
    assert "node pyramid lod/0 .. lod/3, slopes at height/3 .. height/3" in text


def test_eroded_tiles_blend_without_seams(tmp_path, cluster):
    out, preset = build(tmp_path, cluster, "3x3", 65, ERODED)
    tiled = zarr.open_group(str(out), mode="r")["height/0"][:]
    assert not (out / "scratch").exists()  # the eroded halos are gone once the world is done
    whole = single_piece(preset, 193)
    assert not np.array_equal(tiled, whole)  # eroded
    settings = dict(preset["erosion"], droplets=round(1500 / 257**2 * whole.size))
    attrs = zarr.open_group(str(out), mode="r").attrs
    single = erode(whole, settings, 1, attrs["max_height"], attrs["cell_size"])
    diff = np.abs(tiled.astype(np.float64) - single)
    halo = world.erosion_halo(preset["erosion"])
    band = np.zeros(tiled.shape, bool)
    for k in (64, 128):
        band[k - halo:k + halo + 1] = True
        band[:, k - halo:k + halo + 1] = True
    # Different droplets never agree sample for sample; the seams must be no worse than inside.
    assert diff[band].mean() <= 1.2 * diff[~band].mean()
    # No step across a border: neighbouring samples across it differ like neighbours anywhere.
    steps = np.abs(np.diff(tiled.astype(np.float64), axis=1))
    assert steps[:, 63:65].max() <= 1.5 * np.percentile(steps, 99.9)


def test_an_eroded_world_is_deterministic(tmp_path, cluster):
    a, _ = build(tmp_path, cluster, "2x2", 65, ERODED, name="a.zarr")
    b, _ = build(tmp_path, cluster, "2x2", 65, ERODED, name="b.zarr")
    assert store_bytes(a) == store_bytes(b)


def test_an_interrupted_build_resumes_to_the_same_bytes(tmp_path, cluster, monkeypatch):
    clean, _ = build(tmp_path, cluster, "3x3", 65, ERODED, name="clean.zarr")
    calls = {"n": 0}
    real = world.write_manifest

    def dies_after_a_few(path, manifest):
        real(path, manifest)
        calls["n"] += 1
        if calls["n"] == 8:  # after the range and a few eroded tiles: the process dies here
            raise KeyboardInterrupt

    monkeypatch.setattr(world, "write_manifest", dies_after_a_few)
    with pytest.raises(KeyboardInterrupt):
        build(tmp_path, cluster, "3x3", 65, ERODED, name="cut.zarr")
    monkeypatch.setattr(world, "write_manifest", real)
    cut = tmp_path / "cut.zarr"
    manifest = read_manifest(cut)
    assert not manifest.get("complete") and 0 < len(manifest["eroded"]) < 9
    (cut / "height" / "0" / "c" / "0").mkdir(parents=True, exist_ok=True)
    (cut / "height" / "0" / "c" / "0" / "0.0123abcd.partial").write_bytes(b"half a chunk")  # a write cut short
    (cut / f".{MANIFEST}.k1ll3d.tmp").write_bytes(b'{"tiles": [')  # a manifest write killed before its rename
    with pytest.raises(ReliefError, match="not finished"):
        resolve(str(cut))
    build(tmp_path, cluster, "3x3", 65, ERODED, name="cut.zarr", resume=True)
    assert store_bytes(cut) == store_bytes(clean)


@pytest.mark.slow
def test_a_killed_build_process_resumes_to_the_same_bytes(tmp_path, cluster):
    """SIGKILL on the whole build (driver and its workers) mid-way, then --resume."""
    clean, _ = build(tmp_path, cluster, "6x6", 65, ERODED, name="clean.zarr")
    cut = tmp_path / "cut.zarr"
    args = [sys.executable, "-m", "relief", "world", "build", "-o", str(cut), "--tiles", "6x6", "--tile-size", "65",
            "--workers", "1", *[f"--set={o}" for o in ERODED]]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if (cut / MANIFEST).exists() and len(read_manifest(cut).get("eroded", [])) >= 3:
            break
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    manifest = read_manifest(cut)
    assert not manifest.get("complete")
    code = main(["world", "build", "-o", str(cut), "--tiles", "6x6", "--tile-size", "65", "--resume",
                 "--scheduler", cluster.scheduler_address, *[f"--set={o}" for o in ERODED]])
    assert code == 0
    assert store_bytes(cut) == store_bytes(clean)


@pytest.mark.slow
def test_a_worker_killed_mid_build_changes_nothing(tmp_path):
    """dask runs the dead worker's tiles again elsewhere: the same bytes as a quiet build."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as local:
        clean, _ = build(tmp_path, local, "6x6", 65, ERODED, name="clean.zarr")
        with Client(local) as client:
            pids = list(client.run(os.getpid).values())
        killed = tmp_path / "killed.zarr"

        def kill_one():
            while not ((killed / MANIFEST).exists() and len(read_manifest(killed).get("eroded", [])) >= 4):
                time.sleep(0.005)
            os.kill(pids[0], signal.SIGKILL)

        killer = threading.Thread(target=kill_one, daemon=True)
        killer.start()
        build(tmp_path, local, "6x6", 65, ERODED, name="killed.zarr")
        killer.join(5)
        with Client(local) as client:
            assert pids[0] not in client.run(os.getpid).values()  # it did die (the nanny started another)
    assert store_bytes(killed) == store_bytes(clean)


def test_a_missing_or_damaged_chunk_is_one_clear_error(tmp_path, cluster, capsys):
    out, _ = build(tmp_path, cluster, "2x2", 33)
    chunk = next(p for p in sorted((out / "height" / "0").rglob("*")) if p.is_file() and p.name != "zarr.json")
    data = chunk.read_bytes()
    chunk.unlink()
    assert main(["render", str(out), "--size", "32x24", "-o", str(tmp_path / "x.png")]) == 2
    assert "no data at row" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
    chunk.write_bytes(data[: len(data) // 2])
    assert main(["render", str(out), "--size", "32x24", "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "damaged" in err and "Traceback" not in err
    chunk.write_bytes(data)
    lod = next(p for p in sorted((out / "lod" / "0").rglob("*")) if p.is_file() and p.name != "zarr.json")
    lod.write_bytes(lod.read_bytes()[:10])
    # in a process of its own: zarr's reads left pending by the damaged one must not add lines at exit
    proc = subprocess.run([sys.executable, "-m", "relief.engine.commands.cli", "render", str(out), "--size", "32x24",
                           "--set", "render.lod.max_error_px=1", "-o", str(tmp_path / "x.png")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "lod/0" in proc.stderr and "damaged" in proc.stderr and not (tmp_path / "x.png").exists()


UP_TO = np.array([0.1, 0.3, 0.6, 1.0], np.float32)


def every_node(lod):
    return np.array([[level, i, j] for level in range(len(lod.dims)) for i in range(lod.dims[level][0])
                     for j in range(lod.dims[level][1])], np.int64)


def test_a_streamed_world_draws_what_its_samples_draw(tmp_path, cluster):
    """Every node of an eroded world, streamed from the store (far nodes from the mips and the
    stored slopes), is the node of its decoded samples: same vertices, normals and bands to the
    bit (only the skirts' depth differs, from the coarse levels' error bound)."""
    from relief.systems.lod import build_lod, build_streamed_lod, frame_mesh, node_pyramid, world_pyramid
    from relief.systems.lod.kernels import NODE, NODE_VERTICES

    out, _ = build(tmp_path, cluster, "4x4", 129, ERODED)
    h = world_heights(out)
    full = np.asarray(h)
    assert h.levels == 3 and h.slope_levels == (3,)
    err, lo, hi, dims = node_pyramid(full, 1.0)
    s_err, s_lo, s_hi, s_dims = world_pyramid(h)
    assert np.array_equal(dims, s_dims) and len(dims) == 6
    assert np.array_equal(lo, s_lo) and np.array_equal(hi, s_hi)
    stored = int(np.sum(dims[:4, 0] * dims[:4, 1]))  # levels 0..3 fit in a tile: stored exactly
    assert np.array_equal(err[:stored], s_err[:stored])
    assert np.all(s_err[stored:] >= err[stored:]) and np.any(s_err[stored:] > err[stored:])  # a bound above

    a = build_lod(full, 1.0, 80.0, 1.0, 0.3, UP_TO)
    b = build_streamed_lod(h, 80.0, 1.0, 0.3, UP_TO)
    nodes = every_node(a)
    ma, mb = frame_mesh(a, nodes), frame_mesh(b, nodes)
    grid = np.arange(len(ma.world_pos)) % NODE_VERTICES < (NODE + 1) ** 2
    assert np.array_equal(ma.world_pos[grid], mb.world_pos[grid])
    assert np.array_equal(ma.world_pos[:, [0, 2]], mb.world_pos[:, [0, 2]])
    for name in ("normals", "heights", "band", "triangles"):
        assert np.array_equal(getattr(ma, name), getattr(mb, name)), name
    assert b.height_at(100.25, 300.5) == a.height_at(100.25, 300.5)
    assert b.median_height() == pytest.approx(a.median_height(), rel=0.02)


def test_a_world_seen_whole_reads_its_coarse_levels_only(tmp_path, cluster):
    """Framed whole on a small screen, a world reads mip blocks, not height/0; close to the
    ground it reads the full resolution only around the eye."""
    from relief.engine.transform import look_at, perspective
    from relief.systems.lod import build_streamed_lod, frame_mesh, select

    out, _ = build(tmp_path, cluster, "8x8", 129)  # 1025², blocks of 512: 9 of height/0
    h = world_heights(out)
    lod = build_streamed_lod(h, 160.0, 1.0, None, UP_TO)

    def view(eye, target, size=(96, 72)):
        eye = np.array(eye, np.float64)
        clip = perspective(60.0, size[0] / size[1], 1.0, 1e5) @ look_at(eye, np.array(target, np.float64),
                                                                       np.array([0.0, 1.0, 0.0]))
        h.cache.clear()
        frame_mesh(lod, select(lod, eye, clip, 60.0, size[1], 1.0, 4.0))
        return {key[:2] for key in h.cache.blocks}, {key for key in h.cache.blocks if key[:2] == ("height", 0)}

    levels, _ = view([512.0, 1400.0, 2000.0], [512.0, 0.0, 512.0])
    assert ("height", 0) not in levels and levels <= {("height", 3), ("slope", 3)}
    _, fine = view([60.0, 120.0, 60.0], [0.0, 60.0, 0.0], (320, 240))
    assert fine and len(fine) < 9 and ("height", 0, 0, 0) in fine
    # the window's minimap reads the mip level that holds its samples, not height/0
    from relief.systems.window.minimap import thumbnail

    h.cache.clear()
    small, k = thumbnail(h)
    assert k == 8 and small.shape == (129, 129)
    assert {key[:2] for key in h.cache.blocks} == {("height", 3)}
    np.testing.assert_array_equal(small, np.asarray(h[:, :])[::8, ::8])


def test_a_flight_over_a_world_reports_what_it_streamed(tmp_path, cluster, capsys):
    out, _ = build(tmp_path, cluster, "4x4", 129)
    assert main(["bench", str(out), "--flight", "--frames", "8", "--size", "96x64", "--json",
                 "--set", "render.lod.max_error_px=1", "--set", "render.lod.cache_mb=16",
                 "--set", "render.shadow_map=128"]) == 0
    st = json.loads(capsys.readouterr().out)["streamed"]
    # the untimed first frame on the path read what this small world's flight needs: later
    # frames read a block only where it was not cached
    assert st["blocks_read"] >= 0 and (st["mb_read"] > 0) == (st["blocks_read"] > 0)
    assert st["cache_limit_mb"] == 16 and 0 < st["cache_mb"] <= 16 + 2  # within the limit, plus the newest
    assert main(["bench", str(out), "--flight", "--frames", "4", "--size", "96x64", "--set", "render.lod.max_error_px=1",
                 "--set", "render.shadow_map=128"]) == 0
    assert "blocks read during the flight" in capsys.readouterr().out
    assert main(["bench", "--flight", "--frames", "4", "--size", "96x64", "--json", "--set", "terrain.size=65",
                 "--set", "render.lod.max_error_px=1"]) == 0
    assert json.loads(capsys.readouterr().out)["streamed"] is None  # a generated map streams nothing


def test_the_sample_cache_keeps_within_its_limit_latest_first():
    cache = SampleCache(limit=3 * 4096)
    block = lambda: np.zeros(1024, np.float32)  # noqa: E731
    for key in range(10):
        cache.get(key, block)
    assert cache.bytes <= cache.limit and list(cache.blocks) == [7, 8, 9]
    cache.get(7, block)  # a hit moves it to the end: 8 goes first
    cache.get(10, block)
    assert list(cache.blocks) == [9, 7, 10] and cache.hits == 1 and cache.misses == 11
    cache.clear()
    assert cache.bytes == 0 and not cache.blocks
    assert BLOCK == 512


def test_a_world_built_before_stored_pyramids_still_opens(tmp_path, cluster, capsys):
    """A store without lod/ and slope/ (built by an earlier Relief) makes its pyramid from its
    tiles once, with a line saying so, and draws with its levels' own slopes."""
    import shutil

    from relief.systems.lod import world_pyramid

    out, _ = build(tmp_path, cluster, "4x4", 65)
    stored = world_pyramid(world_heights(out))
    meta = json.loads((out / "zarr.json").read_text())
    del meta["attributes"]["lod"]
    (out / "zarr.json").write_text(json.dumps(meta))
    shutil.rmtree(out / "lod")
    shutil.rmtree(out / "slope")
    old = world_heights(out)
    assert old.node_pyramid(16) is None and old.slope_levels == ()
    for a, b in zip(world_pyramid(old), stored, strict=True):
        assert np.array_equal(a, b)
    assert "built before worlds kept their level-of-detail pyramid" in capsys.readouterr().err
    assert main(["render", str(out), "--size", "64x48", "--set", "render.lod.max_error_px=1",
                 "-o", str(tmp_path / "old.png")]) == 0
    assert main(["world", "info", str(out)]) == 0
    assert "no stored level-of-detail pyramid" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--tiles", "4x4", "--tile-size", "500"], "2\\*\\*k \\+ 1"),
    (["--tiles", "4by4", "--tile-size", "513"], "COLSxROWS"),
    (["--tiles", "0x3", "--tile-size", "513"], "COLSxROWS"),
    (["--tiles", "64x64", "--tile-size", "33"], "limit is 1024"),
    (["--tiles", "2x2", "--tile-size", "33", "--set", "erosion.droplets=10"], "overlap their neighbours"),
    (["--tiles", "2x2", "--tile-size", "33", "--set", "terrain.generator=hills"], "worlds are built with perlin"),
    (["--tiles", "2x2", "--tile-size", "33", "--scheduler", "tcp://127.0.0.1:9"], "no dask scheduler answers"),
])
def test_build_mistakes_are_one_clear_line(tmp_path, capsys, args, message):
    out = tmp_path / "w.zarr"
    assert main(["world", "build", "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err
    import re

    assert re.search(message, err), err
    assert not out.exists()


def test_existing_stores_are_never_written_over(tmp_path, cluster, capsys):
    out, _ = build(tmp_path, cluster, "2x2", 33)
    before = store_bytes(out)
    base = ["world", "build", "-o", str(out), "--tile-size", "33", "--scheduler", cluster.scheduler_address]
    assert main([*base, "--tiles", "2x2"]) == 2
    assert "already exists; add --resume" in capsys.readouterr().err
    assert main([*base, "--tiles", "3x2", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "built with other settings" in err and "tiling" in err
    assert main([*base, "--tiles", "2x2", "--resume"]) == 0  # finished: nothing to do
    assert store_bytes(out) == before
    other = tmp_path / "other.zarr"
    zarr.open_group(str(other), mode="w").create_array("x", shape=(4,), dtype="f4")
    for args in (["render", str(other), "-o", str(tmp_path / "x.png")], ["world", "info", str(other)],
                 [*base[:2], "-o", str(other), *base[4:], "--tiles", "2x2", "--resume"]):
        assert main(args) == 2
        assert "not a Relief world" in capsys.readouterr().err
    assert main(["world", "info", str(tmp_path / "none.zarr")]) == 2
    assert "no such world" in capsys.readouterr().err
    assert main(["world", "build", "-o", str(tmp_path / "w.npy"), "--tiles", "2x2", "--tile-size", "33"]) == 2
    assert "ending in .zarr" in capsys.readouterr().err
    json.dumps(read_manifest(out))  # still a readable manifest


def test_a_world_exports_as_a_grid_of_tiles_sharing_borders(tmp_path, cluster, capsys):
    out, _ = build(tmp_path, cluster, "2x2", 65)
    h = zarr.open_group(str(out), mode="r")["height/0"][:]
    folder = tmp_path / "tiles"
    assert main(["export", str(out), "-o", str(folder), "--tile", "33", "--format", "npy"]) == 0
    assert "wrote 16 tiles of 33" in capsys.readouterr().out
    for ty in range(4):
        for tx in range(4):
            tile = np.load(folder / f"tile_x{tx}_y{ty}.npy")
            assert np.array_equal(tile, h[32 * ty:32 * ty + 33, 32 * tx:32 * tx + 33])
    assert main(["export", str(out), "-o", str(tmp_path / "up"), "--tile", "65", "--flip-y"]) == 0
    bottom = np.fromfile(tmp_path / "up" / "tile_x0_y0.r16", "<u2").reshape(65, 65)
    assert np.array_equal(bottom, np.rint(h[64:129][::-1, :65].astype(np.float64) * 65535).astype("<u2"))
    assert main(["export", str(out), "-o", str(tmp_path / "bad"), "--tile", "50"]) == 2
    assert "tile sizes that fit: 33, 65, 129" in capsys.readouterr().err and not (tmp_path / "bad").exists()
