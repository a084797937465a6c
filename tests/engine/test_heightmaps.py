"""Heightmap formats in and out: exact round trips, engine layouts, clear refusals."""

import numpy as np
import pytest
from PIL import Image

from relief.engine.errors import ReliefError
from relief.engine.heightmaps import MappedHeights, heightmap_size, load_heightmap, save_heightmap


@pytest.fixture
def levels():
    rng = np.random.default_rng(8)
    return rng.integers(0, 65536, size=(33, 33))


@pytest.mark.parametrize("suffix", [".png", ".tif", ".tiff", ".r16", ".raw"])
def test_16_bit_formats_round_trip_exactly(tmp_path, levels, suffix):
    h = (levels / 65535.0).astype(np.float32)
    path = save_heightmap(tmp_path / f"h{suffix}", h)
    back = load_heightmap(path)
    assert back.dtype == np.float32 and back.shape == h.shape
    assert np.array_equal(np.rint(back.astype(np.float64) * 65535).astype(np.int64), levels)
    assert heightmap_size(path) == (33, 33)


def test_npy_round_trip_is_exact_float32(tmp_path):
    h = np.random.default_rng(1).random((20, 30)).astype(np.float32)
    path = save_heightmap(tmp_path / "h.npy", h)
    assert np.array_equal(load_heightmap(path), h)
    assert heightmap_size(path) == (30, 20)


def test_raw_is_headerless_little_endian_and_flip_y_reverses_rows(tmp_path, levels):
    h = (levels / 65535.0).astype(np.float32)
    path = save_heightmap(tmp_path / "h.r16", h, flip_y=True)
    data = np.frombuffer(path.read_bytes(), "<u2").reshape(33, 33)
    assert path.stat().st_size == 33 * 33 * 2
    assert np.array_equal(data, levels[::-1])
    assert np.array_equal(load_heightmap(path, flip_y=True), h)


def test_tiff_is_16_bit_for_an_independent_reader(tmp_path, levels):
    path = save_heightmap(tmp_path / "h.tif", (levels / 65535.0).astype(np.float32))
    with Image.open(path) as im:
        assert im.format == "TIFF" and im.mode.startswith("I;16")
        assert np.array_equal(np.asarray(im).astype(np.int64), levels)


def test_colour_images_need_luminance(tmp_path):
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[..., 0] = 200
    Image.fromarray(rgb, "RGB").save(tmp_path / "c.png")
    with pytest.raises(ReliefError, match="colour"):
        load_heightmap(tmp_path / "c.png")
    lum = load_heightmap(tmp_path / "c.png", luminance=True)
    assert lum[0, 0] == pytest.approx(round(200 * 0.299) / 255, abs=1 / 255)


@pytest.mark.parametrize(("name", "content", "fragment"), [
    ("odd.r16", b"\x00" * 10, "match no square"),
    ("tiny.raw", b"\x00" * 2, "match no square"),
    ("pickle.npy", None, "not a readable .npy"),
    ("nan.npy", np.array([[0.0, np.nan], [0.5, 0.1]]), "NaN"),
    ("flat.npy", np.zeros(5), "2-D array"),
    ("text.npy", np.array([["a", "b"], ["c", "d"]]), "numeric"),
])
def test_bad_heightmaps_are_refused(tmp_path, name, content, fragment):
    path = tmp_path / name
    if content is None:
        np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        np.save(path, content)
    with pytest.raises(ReliefError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        load_heightmap(path)


def test_output_errors(tmp_path):
    with pytest.raises(ReliefError, match="expected a heightmap output"):
        save_heightmap(tmp_path / "h.txt", np.zeros((2, 2)))
    with pytest.raises(ReliefError, match="holds 8 bits"):
        save_heightmap(tmp_path / "h.jpg", np.zeros((2, 2)))
    with pytest.raises(ReliefError, match="only PNG output has an 8-bit form"):
        save_heightmap(tmp_path / "h.r16", np.zeros((2, 2)), bits=8)
    with pytest.raises(ReliefError, match="RAW heightmaps are square"):
        save_heightmap(tmp_path / "h.r16", np.zeros((2, 3)))


# -- memory-mapped sources -------------------------------------------------------------------

def test_r16_and_npy_are_memory_mapped_and_equal_to_reading_them_whole(tmp_path):
    rng = np.random.default_rng(3)
    levels = rng.integers(0, 65536, (37, 37)).astype("<u2")
    levels.tofile(tmp_path / "h.r16")
    floats = rng.random((20, 31), dtype=np.float64)
    np.save(tmp_path / "h.npy", floats)
    np.save(tmp_path / "h32.npy", floats.astype(np.float32))
    for name, whole in (("h.r16", (levels / 65535.0).astype(np.float32)), ("h.npy", floats.astype(np.float32)),
                        ("h32.npy", floats.astype(np.float32))):
        h = load_heightmap(tmp_path / name)
        assert isinstance(h, MappedHeights) and isinstance(h.raw, np.memmap)  # not read into memory
        assert h.shape == whole.shape and h.dtype == np.float32
        assert np.array_equal(np.asarray(h), whole)  # the same heights, to the bit
        assert np.array_equal(h[::3, 1::2], whole[::3, 1::2])
        assert np.array_equal(np.asarray(load_heightmap(tmp_path / name, flip_y=True)), whole[::-1])
        part = h[:2, :2]
        part[:] = 0.5  # a slice is the caller's copy: the map itself stays as the file says
        assert np.array_equal(h[:2, :2], whole[:2, :2])


def test_mapped_heightmaps_may_exceed_the_image_limit_and_open_with_the_level_of_detail(tmp_path):
    from relief.engine.preset import MAX_IMAGE_SIZE, MAX_TERRAIN_SIZE
    from relief.engine.sources import resolve

    side = MAX_IMAGE_SIZE + 9  # 8201: refused before (read whole); now mapped
    raw = np.memmap(tmp_path / "big.r16", "<u2", "w+", shape=(side, side))
    raw[:, :] = np.arange(side, dtype="<u2")[None, :]
    raw.flush()
    del raw
    h = load_heightmap(tmp_path / "big.r16")
    assert h.shape == (side, side)
    assert np.array_equal(h[side - 1, ::4100], (np.array([0, 4100, 8200]) / 65535.0).astype(np.float32))
    preset = resolve(str(tmp_path / "big.r16"))  # beyond the full mesh's limit: the level of detail draws it
    assert side > MAX_TERRAIN_SIZE and preset["render"]["lod"]["max_error_px"] == 1.0
    assert preset["terrain"]["detail"] == 1 and "level of detail" in preset["description"]
    assert resolve(str(tmp_path / "h.r16") if (tmp_path / "h.r16").exists() else None)["render"]["lod"]["max_error_px"] == 0


@pytest.mark.parametrize("cut", [1, 2, 1000])
def test_truncated_mapped_files_are_one_clear_error(tmp_path, cut):
    np.save(tmp_path / "h.npy", np.zeros((64, 64), np.float32))
    data = (tmp_path / "h.npy").read_bytes()
    (tmp_path / "t.npy").write_bytes(data[:-cut])
    with pytest.raises(ReliefError, match="truncated"):
        load_heightmap(tmp_path / "t.npy")
    np.zeros((64, 64), "<u2").tofile(tmp_path / "h.r16")
    (tmp_path / "t.r16").write_bytes((tmp_path / "h.r16").read_bytes()[:-2 * cut])
    with pytest.raises(ReliefError, match="truncated"):
        load_heightmap(tmp_path / "t.r16")


def test_a_big_npy_out_of_range_or_with_nan_is_refused(tmp_path, monkeypatch):
    """Elevations outside [0, 1] are read and normalised up to MAX_ELEVATION_SAMPLES; beyond, a
    .npy stays mapped and must hold normalised heights."""
    import relief.engine.heightmaps as hm

    monkeypatch.setattr(hm, "MAX_ELEVATION_SAMPLES", 40 * 40 - 1)
    a = np.zeros((40, 40), np.float32)
    a[39, 39] = 1.5  # in the last block scanned
    np.save(tmp_path / "hi.npy", a)
    with pytest.raises(ReliefError, match=r"elevations 0 to 1.5, 40x40.*must hold heights in \[0, 1\]"):
        load_heightmap(tmp_path / "hi.npy")
    monkeypatch.setattr(hm, "MAX_ELEVATION_SAMPLES", 40 * 40)
    assert np.asarray(load_heightmap(tmp_path / "hi.npy")).max() == 1.0
    a[39, 39] = np.nan
    np.save(tmp_path / "nan.npy", a)
    with pytest.raises(ReliefError, match="NaN"):
        load_heightmap(tmp_path / "nan.npy")


@pytest.mark.parametrize("suffix", [".r16", ".npy"])
@pytest.mark.parametrize("flip", [False, True])
def test_streamed_writes_equal_writing_at_once(tmp_path, monkeypatch, suffix, flip):
    """.r16 and .npy are written a band of rows at a time (7 rows here): the same bytes as
    converting the whole map at once."""
    import relief.engine.heightmaps as hm

    rng = np.random.default_rng(9)
    h = rng.random((37, 37)).astype(np.float32)
    h[0, 0], h[1, 1] = -0.5, 1.5  # clipped
    monkeypatch.setattr(hm, "STREAM_SAMPLES", 7 * 37)
    save_heightmap(tmp_path / f"s{suffix}", h, flip_y=flip)
    whole = np.clip(h.astype(np.float64), 0, 1)[::-1 if flip else 1]
    if suffix == ".npy":
        np.save(tmp_path / "ref.npy", whole.astype(np.float32))
        assert (tmp_path / f"s{suffix}").read_bytes() == (tmp_path / "ref.npy").read_bytes()
    else:
        assert (tmp_path / f"s{suffix}").read_bytes() == np.rint(whole * 65535).astype("<u2").tobytes()
    mapped = load_heightmap(tmp_path / f"s{suffix}")  # and a mapped map streams out again
    save_heightmap(tmp_path / f"again{suffix}", mapped)
    assert (tmp_path / f"again{suffix}").read_bytes() == (tmp_path / f"s{suffix}").read_bytes()


@pytest.mark.parametrize("bits", [16, 8])
@pytest.mark.parametrize("flip", [False, True])
def test_a_png_is_written_a_band_of_rows_at_a_time_with_the_samples_pillow_writes(tmp_path, monkeypatch, bits, flip):
    """PNG heightmaps are encoded band by band (7 rows here, never the whole map), and decode
    (Pillow, an independent reader) to exactly the samples Pillow's own encoder gets."""
    from PIL import Image

    import relief.engine.heightmaps as hm

    rng = np.random.default_rng(5)
    h = rng.random((37, 29)).astype(np.float32)
    h[0, 0], h[1, 1] = -0.5, 1.5  # clipped

    class Rows:
        """A map that lets itself be read only 7 rows at a time."""

        shape = h.shape

        def __getitem__(self, key):
            assert isinstance(key, slice) and key.stop - key.start <= 7, key
            return h[key]

    monkeypatch.setattr(hm, "STREAM_SAMPLES", 7 * 29)
    save_heightmap(tmp_path / "s.png", Rows(), bits=bits, flip_y=flip)
    whole = np.clip(h.astype(np.float64), 0, 1)[::-1 if flip else 1]
    want = np.rint(whole * (65535 if bits == 16 else 255)).astype(np.uint16 if bits == 16 else np.uint8)
    with Image.open(tmp_path / "s.png") as im:
        assert im.mode == ("I;16" if bits == 16 else "L") and im.size == (29, 37)
        np.testing.assert_array_equal(np.asarray(im), want)
    mode = "I;16" if bits == 16 else "L"
    Image.frombytes(mode, (29, 37), want.astype("<u2" if bits == 16 else "u1").tobytes()).save(tmp_path / "ref.png")
    with Image.open(tmp_path / "ref.png") as ref:
        np.testing.assert_array_equal(np.asarray(ref), want)
    np.testing.assert_allclose(np.asarray(load_heightmap(tmp_path / "s.png")), want / (65535 if bits == 16 else 255),
                               atol=1e-7)


@pytest.mark.parametrize("rows_per_strip", [7, 100])
@pytest.mark.parametrize("flip", [False, True])
def test_a_tiff_is_written_a_band_of_rows_at_a_time_and_reads_back_exactly(tmp_path, monkeypatch, rows_per_strip,
                                                                           flip):
    """TIFF heightmaps are written a strip (a band of rows) at a time, never the whole map, and
    read back (Pillow) to the 16-bit samples; one strip or several."""
    from PIL import Image

    import relief.engine.heightmaps as hm

    h = np.random.default_rng(6).random((37, 29)).astype(np.float32)

    class Rows:
        shape = h.shape

        def __getitem__(self, key):
            assert isinstance(key, slice) and key.stop - key.start <= rows_per_strip, key
            return h[key]

    monkeypatch.setattr(hm, "STREAM_SAMPLES", rows_per_strip * 29)
    save_heightmap(tmp_path / "s.tif", Rows(), flip_y=flip)
    want = np.rint(np.clip(h.astype(np.float64), 0, 1)[::-1 if flip else 1] * 65535).astype(np.uint16)
    with Image.open(tmp_path / "s.tif") as im:
        assert im.mode == "I;16" and im.size == (29, 37)
        np.testing.assert_array_equal(np.asarray(im), want)
    assert (tmp_path / "s.tif").stat().st_size < 37 * 29 * 2 + 400  # uncompressed, a small header


def test_a_tiff_past_4_gb_is_refused_before_anything_is_written(tmp_path):
    class Huge:
        shape = (50000, 50000)

        def __getitem__(self, key):
            raise AssertionError("nothing is read")

    with pytest.raises(ReliefError, match="would pass 4 GB, the format's limit; write .r16, .raw or .npy"):
        save_heightmap(tmp_path / "h.tif", Huge())
    assert list(tmp_path.iterdir()) == []


def test_opening_an_npy_source_scans_its_values_once(tmp_path, monkeypatch):
    """The preset (is it elevations?) and the scene (are they finite, in range?) share one scan."""
    import relief.engine.heightmaps as hm
    from relief.engine.sources import resolve

    np.save(tmp_path / "m.npy", np.linspace(236.0, 1076.0, 400).reshape(20, 20))
    scans = []
    real = hm._value_range
    monkeypatch.setattr(hm, "_value_range", lambda a: scans.append(a.shape) or real(a))
    preset = resolve(str(tmp_path / "m.npy"))
    load_heightmap(preset["terrain"]["heightmap"])
    assert scans == [(20, 20)]
