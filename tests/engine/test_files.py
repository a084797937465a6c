import os
import zlib

import numpy as np
import pytest
from PIL import Image

from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write, remove_leftover_temporaries, save_rgb_png
from relief.engine.heightmaps import load_heightmap, save_heightmap


def test_16_bit_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(3)
    levels = rng.integers(0, 65536, size=(37, 53))
    h = (levels / 65535.0).astype(np.float32)
    save_heightmap(tmp_path / "h.png", h, bits=16)
    with Image.open(tmp_path / "h.png") as im:
        assert im.mode.startswith("I")
        assert np.array_equal(np.asarray(im).astype(np.int64), levels)
    back = load_heightmap(tmp_path / "h.png")
    assert back.dtype == np.float32 and back.shape == (37, 53)
    assert np.array_equal(np.rint(back.astype(np.float64) * 65535).astype(np.int64), levels)


def test_8_bit_values_are_v_over_255_and_row_0_is_the_top(tmp_path):
    a = np.zeros((4, 3), np.uint8)
    a[0, :] = 255
    a[3, 2] = 51
    Image.fromarray(a, "L").save(tmp_path / "h8.png")
    h = load_heightmap(tmp_path / "h8.png")
    assert h[0].tolist() == [1.0, 1.0, 1.0]
    assert h[3, 2] == pytest.approx(0.2)
    save_heightmap(tmp_path / "again.png", h, bits=8)
    assert np.array_equal(np.asarray(Image.open(tmp_path / "again.png")), a)


def test_gray_rgb_and_palette_accepted_colour_refused(tmp_path):
    g = np.full((4, 4, 3), 100, np.uint8)
    Image.fromarray(g, "RGB").save(tmp_path / "gray.png")
    assert load_heightmap(tmp_path / "gray.png")[0, 0] == pytest.approx(100 / 255)
    g[1, 1] = (10, 200, 30)
    Image.fromarray(g, "RGB").save(tmp_path / "colour.png")
    with pytest.raises(ReliefError, match="colour"):
        load_heightmap(tmp_path / "colour.png")
    gray = (np.arange(16, dtype=np.uint8) * 16).reshape(4, 4)
    Image.fromarray(gray, "L").convert("P").save(tmp_path / "pal.png")
    assert np.allclose(load_heightmap(tmp_path / "pal.png"), gray / 255.0)
    Image.fromarray(g, "RGB").convert("P").save(tmp_path / "colour-pal.png")
    with pytest.raises(ReliefError, match="colour palette"):
        load_heightmap(tmp_path / "colour-pal.png")
    assert load_heightmap(tmp_path / "colour-pal.png", luminance=True).shape == (4, 4)


@pytest.mark.parametrize("suffix, fmt", [(".jpg", "JPEG"), (".bmp", "BMP"), (".webp", "WEBP")])
def test_jpeg_bmp_and_webp_heightmaps_are_read_but_never_written(tmp_path, suffix, fmt):
    from relief.engine.heightmaps import save_heightmap

    ramp = np.tile(np.arange(0, 256, 16, dtype=np.uint8), (16, 1))
    Image.fromarray(ramp, "L").save(tmp_path / f"h{suffix}", format=fmt, **({"quality": 100} if fmt != "BMP" else {}))
    h = load_heightmap(tmp_path / f"h{suffix}")
    assert h.shape == (16, 16) and np.abs(h - ramp / 255.0).max() < 0.05
    with pytest.raises(ReliefError, match="holds 8 bits"):
        save_heightmap(tmp_path / f"out{suffix}", h)


def _geotiff(path, a, pixel=(30.0, 30.0), nodata=None, geographic_at=None):
    from PIL import TiffImagePlugin

    info = TiffImagePlugin.ImageFileDirectory_v2()
    if pixel is not None:
        info[33550] = (*pixel, 0.0)
        top = 0.0 if geographic_at is None else geographic_at
        info[33922] = (0.0, 0.0, 0.0, 500000.0 if geographic_at is None else 10.0, top, 0.0)
    if geographic_at is not None:
        info[34735] = (1, 1, 0, 1, 1024, 0, 1, 2)  # GTModelTypeGeoKey = geographic
    if nodata is not None:
        info[42113] = str(nodata)
    Image.fromarray(a).save(path, tiffinfo=info)


def test_elevation_tiffs_are_read_in_metres_with_true_scale(tmp_path):
    """A signed 16-bit DEM of 236-1076 m is not a flat slab: heights span [0, 1], the relief and
    the 30 m spacing become max_height and cell_size, nodata is filled, not a spike to zero."""
    from relief.engine.heightmaps import heightmap_elevation
    from relief.engine.sources import resolve

    dem = np.linspace(236, 1076, 48 * 64).reshape(48, 64).astype(np.int16)
    dem[5, 7] = -32768
    _geotiff(tmp_path / "dem.tif", dem, nodata=-32768)
    h = load_heightmap(tmp_path / "dem.tif")
    assert h.min() == 0.0 and h.max() == 1.0
    # filled from its neighbours, not a spike to zero
    assert h[5, 7] == pytest.approx((h[4, 7] + h[6, 7] + h[5, 6] + h[5, 8]) / 4, abs=1e-6)
    e = heightmap_elevation(tmp_path / "dem.tif")
    assert (e.lo, e.hi, e.cell, e.nodata) == (236.0, 1076.0, 30.0, 1)
    p = resolve(str(tmp_path / "dem.tif"))
    assert p["terrain"]["max_height"] == pytest.approx(840.0) and p["terrain"]["cell_size"] == 30.0
    assert "true scale" in p["description"] and "1 nodata samples filled" in p["description"]
    p = resolve(str(tmp_path / "dem.tif"), ["terrain.vertical_exaggeration=2"])
    from relief.engine.preset import height_scale

    assert height_scale(p) == pytest.approx(1680.0)
    # floats, with negative values, no geotransform: read right, the default proportions kept
    f = np.linspace(-12.5, 300.0, 32 * 32).reshape(32, 32).astype(np.float32)
    Image.fromarray(f).save(tmp_path / "f.tif")
    assert np.allclose(load_heightmap(tmp_path / "f.tif"), (f - f.min()) / (f.max() - f.min()), atol=1e-6)
    assert "no geotransform" in resolve(str(tmp_path / "f.tif"))["description"]
    # geographic (degrees): metres at the raster's latitude
    _geotiff(tmp_path / "geo.tif", dem, pixel=(1 / 3600, 1 / 3600), geographic_at=45.0)
    cell = heightmap_elevation(tmp_path / "geo.tif").cell
    assert 25.0 < cell < 28.0  # one arc-second: 30.9 m north-south, 21.9 m east-west at 45 degrees


def test_an_elevation_npy_is_read_in_metres(tmp_path):
    from relief.engine.heightmaps import heightmap_elevation

    a = np.linspace(236.0, 1076.0, 20 * 20).reshape(20, 20)
    np.save(tmp_path / "m.npy", a)
    h = np.asarray(load_heightmap(tmp_path / "m.npy"))
    assert np.allclose(h, (a - 236.0) / 840.0, atol=1e-6)
    e = heightmap_elevation(tmp_path / "m.npy")
    assert (e.lo, e.hi) == (236.0, 1076.0)


@pytest.mark.parametrize("content", [b"", b"hello, not an image", b"\x89PNG\r\n\x1a\n\x00\x00"])
def test_unreadable_files_are_refused(tmp_path, content):
    p = tmp_path / "bad.png"
    p.write_bytes(content)
    with pytest.raises(ReliefError, match="bad.png"):
        load_heightmap(p)


def test_tiny_and_huge_images_are_refused(tmp_path):
    Image.fromarray(np.zeros((1, 1), np.uint8)).save(tmp_path / "one.png")
    with pytest.raises(ReliefError, match="at least 2x2"):
        load_heightmap(tmp_path / "one.png")
    # A real PNG whose header claims 100000 x 100000 pixels: refused before decoding.
    big = tmp_path / "big.png"
    Image.fromarray(np.zeros((2, 2), np.uint8)).save(big)
    data = bytearray(big.read_bytes())
    data[16:24] = (100000).to_bytes(4, "big") * 2
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")  # keep the IHDR chunk valid
    big.write_bytes(bytes(data))
    with pytest.raises(ReliefError, match="100000x100000"):
        load_heightmap(big)


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    target = tmp_path / "frame.png"
    target.write_bytes(b"previous")

    def explode(f):
        f.write(b"partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write(target, explode)
    assert target.read_bytes() == b"previous"
    assert os.listdir(tmp_path) == ["frame.png"]  # no temporary file left behind


def test_a_killed_writers_temporaries_are_removed_and_nothing_else(tmp_path):
    target = tmp_path / "manifest.json"
    atomic_write(target, lambda f: f.write(b"kept"))
    (tmp_path / ".manifest.json.x1y2z3.tmp").write_bytes(b"half")  # a writer killed before its rename
    others = [".other.json.a.tmp", "manifest.json.tmp", ".manifest.json.a.tmp.keep"]
    for name in others:
        (tmp_path / name).write_bytes(b"not ours")
    remove_leftover_temporaries(target)
    assert sorted(os.listdir(tmp_path)) == sorted([*others, "manifest.json"]) and target.read_bytes() == b"kept"


def test_output_path_errors(tmp_path):
    frame = np.zeros((2, 2, 3), np.uint8)
    with pytest.raises(ReliefError, match="is a directory"):
        save_rgb_png(tmp_path, frame)
    with pytest.raises(ReliefError, match="does not exist"):
        save_rgb_png(tmp_path / "no" / "x.png", frame)
    with pytest.raises(ReliefError, match="--bits"):
        save_heightmap(tmp_path / "h.png", np.zeros((2, 2)), bits=12)


def test_progress_bars_name_their_unit_and_time_left(monkeypatch):
    import io

    from relief.engine.progress import Progress, format_seconds

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(Progress, "MIN_INTERVAL_S", 0.0)
    out = Terminal()
    bar = Progress(200, "eroding", stream=out, unit="droplets")
    bar.update(50)
    assert "50/200" in out.getvalue() and "droplets/s" in out.getvalue() and "left" in out.getvalue()
    bar.update(200)
    bar.close()
    assert out.getvalue().rstrip().endswith("left") and "200/200" in out.getvalue() and out.getvalue().endswith("\n")
    assert (format_seconds(42), format_seconds(185), format_seconds(7620)) == ("42 s", "3 min 05 s", "2 h 07 min")


def test_progress_off_a_terminal_is_a_line_now_and_then(monkeypatch):
    import io

    from relief.engine.progress import Progress

    out = io.StringIO()
    bar = Progress(10, "world: erode", stream=out, unit="tiles")
    bar.update(1)
    assert out.getvalue() == ""  # quick work says nothing
    monkeypatch.setattr(Progress, "LOG_EVERY_S", 0.0)
    bar.update(4)
    bar.close()
    assert out.getvalue().startswith("world: erode: 4/10 tiles, ") and out.getvalue().count("\n") == 1

