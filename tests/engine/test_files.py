import os
import zlib

import numpy as np
import pytest
from PIL import Image

from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write, save_rgb_png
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


def test_gray_rgb_accepted_colour_and_palette_refused(tmp_path):
    g = np.full((4, 4, 3), 100, np.uint8)
    Image.fromarray(g, "RGB").save(tmp_path / "gray.png")
    assert load_heightmap(tmp_path / "gray.png")[0, 0] == pytest.approx(100 / 255)
    g[1, 1] = (10, 200, 30)
    Image.fromarray(g, "RGB").save(tmp_path / "colour.png")
    with pytest.raises(ReliefError, match="colour"):
        load_heightmap(tmp_path / "colour.png")
    Image.fromarray(np.zeros((4, 4), np.uint8), "L").convert("P").save(tmp_path / "pal.png")
    with pytest.raises(ReliefError, match="unsupported image mode P"):
        load_heightmap(tmp_path / "pal.png")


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


def test_output_path_errors(tmp_path):
    frame = np.zeros((2, 2, 3), np.uint8)
    with pytest.raises(ReliefError, match="is a directory"):
        save_rgb_png(tmp_path, frame)
    with pytest.raises(ReliefError, match="does not exist"):
        save_rgb_png(tmp_path / "no" / "x.png", frame)
    with pytest.raises(ReliefError, match="--bits"):
        save_heightmap(tmp_path / "h.png", np.zeros((2, 2)), bits=12)
