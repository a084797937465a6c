"""Heightmap files in and out, by extension.

| extension | in | out |
|---|---|---|
| ``.png`` | 8- or 16-bit grayscale | 16-bit (exact) or 8-bit (bands: warns) |
| ``.tif`` / ``.tiff`` | 8- or 16-bit grayscale | 16-bit |
| ``.r16`` / ``.raw`` | 16-bit little-endian, square, no header (Unity, Unreal) | same |
| ``.npy`` | 2-D float array with values in [0, 1] | float32 (exact) |
| ``.zarr`` | a world of ``relief world build`` (engine/worldstore.py) | — |

Values are linear heights in [0, 1]; row 0 is heightmap row 0 (``flip_y`` reverses the rows,
for engines that put the origin at the bottom). Every write is atomic.

``.r16``/``.raw`` and ``.npy`` files are memory-mapped, not read: the heightmap is a
:class:`MappedHeights` over the file's own samples (uint16 or float, as stored), which yields
normalised float32 only for the part that is sliced out of it, so a 16385² file (512 MB as
.r16) opens without being read into memory. Their size is limited by the disk, not by
``MAX_IMAGE_SIZE``; images (PNG, TIFF) are decoded whole and keep that limit.
"""

from __future__ import annotations

import math
import struct
import zlib
from pathlib import Path

import numpy as np

from .errors import ReliefError
from .files import Elevation, atomic_write, image_size, load_heightmap_image, normalised_range, read_heightmap_image

# Largest side of a memory-mapped heightmap: far beyond any disk here (2**20² samples of 16 bits
# are 2 TiB), only there so that a corrupt header is a clear error rather than an overflow.
MAX_MAPPED_SIZE = 1 << 20
# Samples scanned at once when checking a mapped file's values (bounded memory: 64 MB of float32).
SCAN_SAMPLES = 1 << 24


class MappedHeights:
    """A heightmap over a memory-mapped file: ``shape``, ``ndim`` and ``dtype`` (float32) like
    an array; indexing returns normalised float32 for just the part asked for
    (``h[::4, ::4]`` reads a sixteenth of the file); ``np.asarray(h)`` converts all of it.

    Parameters
    ----------
    raw : (H, W) numpy.memmap of the file's samples (uint16 or float), possibly a reversed view
    divisor : float, what a sample is divided by to give the normalised height (65535 for
        16-bit samples, 1 for floats): division, as the in-memory loaders did, so the heights
        are the same to the bit
    """

    dtype = np.dtype(np.float32)
    ndim = 2

    def __init__(self, raw: np.ndarray, divisor: float) -> None:
        self.raw = raw
        self.divisor = divisor
        self.shape = raw.shape

    @property
    def nbytes(self) -> int:
        return self.shape[0] * self.shape[1] * 4

    def __getitem__(self, key) -> np.ndarray:
        part = np.asarray(self.raw[key])
        if self.divisor == 1.0 and part.dtype == np.float32:
            return np.array(part, np.float32)  # a copy: the map stays read-only
        return (part / self.divisor).astype(np.float32)

    def __array__(self, dtype=None, copy=None):
        out = self[:, :]
        return out if dtype is None else out.astype(dtype)

    def __len__(self) -> int:
        return self.shape[0]

    def astype(self, dtype) -> np.ndarray:
        return np.asarray(self, dtype)

    def copy(self) -> np.ndarray:
        """All of it, in memory."""
        return self[:, :]

    def flipped(self) -> MappedHeights:
        return MappedHeights(self.raw[::-1], self.divisor)

# A .npy of real elevations (outside [0, 1]) up to this size is read and normalised in memory
# (4097², 64 MB as float32); a bigger one must be normalised first (it stays mapped).
MAX_ELEVATION_SAMPLES = 4097 * 4097


IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".webp")
READ_ONLY_SUFFIXES = (".jpg", ".jpeg", ".bmp", ".webp")  # 8-bit (JPEG and WebP lossy): read, never written
RAW_SUFFIXES = (".r16", ".raw")
WORLD_SUFFIX = ".zarr"  # a tiled world (engine/worldstore.py): read like a .npy, never written here
SUFFIXES = (*IMAGE_SUFFIXES, *RAW_SUFFIXES, ".npy", WORLD_SUFFIX)


def is_heightmap(path: str | Path) -> bool:
    return Path(path).suffix.lower() in SUFFIXES


def _suffix(path: Path, what: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise ReliefError(f"{path}: expected a heightmap {what} ending in {', '.join(SUFFIXES)}")
    return suffix


def _raw_side(path: Path, n_bytes: int) -> int:
    side = math.isqrt(n_bytes // 2)
    if n_bytes % 2 or side * side * 2 != n_bytes or side < 2:
        raise ReliefError(f"{path}: {n_bytes:,} bytes match no square 16-bit heightmap "
                          "(a .r16/.raw file holds side x side little-endian 16-bit samples; "
                          "a truncated or partly copied file does not)")
    if side > MAX_MAPPED_SIZE:
        raise ReliefError(f"{path}: heightmap is {side}x{side} samples; the limit is {MAX_MAPPED_SIZE} on a side")
    return side


def heightmap_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a heightmap file, from its header or size, without loading it."""
    path = Path(path)
    suffix = _suffix(path, "file")
    if suffix in IMAGE_SUFFIXES:
        return image_size(path)
    if suffix == WORLD_SUFFIX:
        from .worldstore import world_size

        return world_size(path)
    try:
        if suffix in RAW_SUFFIXES:
            side = _raw_side(path, path.stat().st_size)
            return side, side
        shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ReliefError(f"{path}: not a readable .npy array (or a truncated one): {exc}") from None
    if len(shape) != 2:
        raise ReliefError(f"{path}: expected a 2-D array, got shape {shape}")
    return shape[1], shape[0]


def load_heightmap(path: str | Path, *, flip_y: bool = False, luminance: bool = False) -> np.ndarray | MappedHeights:
    """Load any supported heightmap with values in [0, 1]: ``(H, W) float32`` for images, a
    :class:`MappedHeights` over the file for ``.r16``/``.raw``/``.npy`` (nothing is read into
    memory but what is sliced out of it)."""
    path = Path(path)
    suffix = _suffix(path, "file")
    if suffix in IMAGE_SUFFIXES:
        h = load_heightmap_image(path, luminance=luminance)
        return np.ascontiguousarray(h[::-1]) if flip_y else h
    if suffix == WORLD_SUFFIX:
        from .worldstore import world_heights

        h = world_heights(path)
        return h.flipped() if flip_y else h
    try:
        if suffix in RAW_SUFFIXES:
            side = _raw_side(path, path.stat().st_size)
            h = MappedHeights(np.memmap(path, "<u2", "r", shape=(side, side)), 65535.0)
        else:
            h = _npy_heights(path)
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
    return h.flipped() if flip_y else h


def _npy_heights(path: Path) -> MappedHeights | np.ndarray:
    try:
        a = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, EOFError) as exc:
        raise ReliefError(f"{path}: not a readable .npy array (or a truncated one): {exc}") from None
    if not isinstance(a, np.ndarray) or a.ndim != 2 or min(a.shape) < 2:
        raise ReliefError(f"{path}: expected a 2-D array of at least 2x2, got shape {getattr(a, 'shape', None)}")
    if max(a.shape) > MAX_MAPPED_SIZE:
        raise ReliefError(f"{path}: heightmap is {a.shape[1]}x{a.shape[0]}; the limit is {MAX_MAPPED_SIZE} on a side")
    if a.dtype.kind not in "fiu":
        raise ReliefError(f"{path}: expected a numeric array, got dtype {a.dtype}")
    lo, hi = _npy_range(path, a)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ReliefError(f"{path}: the array holds NaN or infinite values")
    if lo < 0.0 or hi > 1.0:
        if a.size > MAX_ELEVATION_SAMPLES:
            raise ReliefError(f"{path}: elevations {lo:g} to {hi:g}, {a.shape[1]}x{a.shape[0]}: beyond "
                              f"{MAX_ELEVATION_SAMPLES:,} samples a .npy is mapped, not read, and must hold heights "
                              "in [0, 1]; save (h - h.min()) / (h.max() - h.min()) instead")
        return normalised_range(np.asarray(a, np.float64), lo, hi)
    return MappedHeights(a, 1.0)


_LAST_RANGE: dict = {}


def _npy_range(path: Path, a: np.ndarray) -> tuple[float, float]:
    """:func:`_value_range` of a .npy file, remembered for the last file (by size and time):
    opening one as SOURCE asks for it twice, for the preset and for the scene, and a mapped
    16385² file is a gigabyte to scan."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if _LAST_RANGE.get("key") != key:
        _LAST_RANGE.clear()
        _LAST_RANGE.update(key=key, value=_value_range(a))
    return _LAST_RANGE["value"]


def _value_range(a: np.ndarray) -> tuple[float, float]:
    """(min, max) of a mapped array, scanned in blocks of rows (NaN if any value is NaN)."""
    step = max(1, SCAN_SAMPLES // a.shape[1])
    lo, hi = math.inf, -math.inf
    for r in range(0, a.shape[0], step):
        block = np.asarray(a[r:r + step], np.float32)
        if not np.isfinite(block).all():
            return math.nan, math.nan
        lo, hi = min(lo, float(block.min())), max(hi, float(block.max()))
    return lo, hi


def save_heightmap(path: str | Path, heights: np.ndarray, *, bits: int = 16, flip_y: bool = False) -> Path:
    """Write a heightmap in [0, 1] in the format its name says (``bits`` applies to PNG)."""
    path = Path(path)
    suffix = _suffix(path, "output")
    if suffix == WORLD_SUFFIX:
        raise ReliefError(f"{path}: worlds are written by `relief world build`; write the heightmap as "
                          ".png, .tif, .r16, .raw or .npy")
    if suffix in READ_ONLY_SUFFIXES:
        raise ReliefError(f"{path}: {suffix} holds 8 bits (and JPEG and WebP lose detail); write the heightmap as "
                          ".png, .tif, .r16, .raw or .npy")
    if bits not in (8, 16):
        raise ReliefError(f"--bits: expected 8 or 16, got {bits}")
    if bits == 8 and suffix != ".png":
        raise ReliefError(f"--bits 8: only PNG output has an 8-bit form; {suffix} is 16-bit" +
                          (" or float" if suffix == ".npy" else ""))
    if suffix in RAW_SUFFIXES or suffix == ".npy":
        return _save_streamed(path, suffix, heights, flip_y)
    if suffix == ".png":
        return _save_png_streamed(path, heights, bits, flip_y)
    return _save_tiff_streamed(path, heights, flip_y)


def heightmap_elevation(path: str | Path, luminance: bool = False) -> Elevation | None:
    """What a heightmap file's samples meant, when they are real elevations (a DEM TIFF, a
    .npy outside [0, 1]); None for grayscale images and normalised files."""
    path = Path(path)
    suffix = _suffix(path, "file")
    if suffix in IMAGE_SUFFIXES:
        return read_heightmap_image(path, luminance)[1]
    if suffix == ".npy":
        try:
            a = np.load(path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None  # loading it says what is wrong
        if a.ndim != 2 or a.dtype.kind not in "fiu":
            return None
        lo, hi = _npy_range(path, a)
        return Elevation(lo, hi, None, 0) if (lo < 0.0 or hi > 1.0) and math.isfinite(lo + hi) else None
    return None



# Rows written at once by the streamed writers (bounded memory: a band of float64 at most 64 MB).
STREAM_SAMPLES = 1 << 23


def _bands(heights, flip_y: bool):
    """The heightmap's rows in bands of about STREAM_SAMPLES samples, in file order (the last
    rows first with ``flip_y``), clipped to [0, 1], float64."""
    rows, cols = heights.shape
    band = max(1, STREAM_SAMPLES // cols)
    for start in range(0, rows, band):
        if flip_y:  # the file's first rows are the map's last
            lo, hi = max(0, rows - start - band), rows - start
            block = np.asarray(heights[lo:hi], np.float64)[::-1]
        else:
            block = np.asarray(heights[start:start + band], np.float64)
        yield np.clip(block, 0.0, 1.0)


def _save_streamed(path: Path, suffix: str, heights, flip_y: bool) -> Path:
    """.r16/.raw and .npy written a band of rows at a time, so that exporting a big mapped map
    (a world, a 16385² file) never holds it whole in memory; the same bytes as converting it at
    once."""
    rows, cols = heights.shape
    if suffix in RAW_SUFFIXES and rows != cols:
        raise ReliefError(f"{path}: RAW heightmaps are square; this one is {cols}x{rows}")

    def write(f) -> None:
        if suffix == ".npy":
            header = {"descr": np.lib.format.dtype_to_descr(np.dtype("<f4")), "fortran_order": False,
                      "shape": (rows, cols)}
            np.lib.format.write_array_header_1_0(f, header)
        for block in _bands(heights, flip_y):
            out = block.astype("<f4") if suffix == ".npy" else np.rint(block * 65535.0).astype("<u2")
            f.write(np.ascontiguousarray(out).tobytes())

    return atomic_write(path, write)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _png_up(raw: np.ndarray, above: np.ndarray) -> np.ndarray:
    """Rows of PNG image bytes ``raw`` (n, L) uint8, the raw row before them ``above``, with
    PNG's "Up" filter (each byte less the one above it, mod 256) and its filter byte, 2, first:
    (n, 1 + L) uint8. On heightmaps it compresses about as well as Pillow's adaptive filtering
    (a smooth 8193² map: 23.5 MB against 25.6 MB; usgs-real1 178 kB against 191 kB; the default
    map 114 kB against 111 kB; libpng's per-row adaptive choice came out bigger than one filter
    for every row) and costs one subtraction."""
    out = np.empty((len(raw), 1 + raw.shape[1]), np.uint8)
    out[:, 0] = 2
    np.subtract(raw[0], above, out=out[0, 1:])  # uint8: wraps mod 256
    np.subtract(raw[1:], raw[:-1], out=out[1:, 1:])
    return out


def _save_tiff_streamed(path: Path, heights, flip_y: bool) -> Path:
    """A 16-bit grayscale baseline TIFF (uncompressed, little-endian, one strip per band of
    rows), written a band at a time: the header, one IFD and the strips' offsets come first,
    all known from the shape, then the samples."""
    rows, cols = heights.shape
    band = max(1, STREAM_SAMPLES // cols)
    strips = -(-rows // band)
    counts = [min(band, rows - k * band) * cols * 2 for k in range(strips)]
    tags = 11
    ifd = 8
    arrays = ifd + 2 + 12 * tags + 4  # the strip offsets, then the byte counts (more than one strip)
    data = arrays + (8 * strips if strips > 1 else 0)
    if data + rows * cols * 2 >= 2**32:
        raise ReliefError(f"{path}: a {cols}x{rows} TIFF would pass 4 GB, the format's limit; write .r16, .raw or .npy")
    offsets = [data + sum(counts[:k]) for k in range(strips)]

    def entry(tag: int, kind: int, count: int, value: int) -> bytes:  # kind 3: SHORT, 4: LONG
        packed = struct.pack("<H", value) + b"\0\0" if kind == 3 and count == 1 else struct.pack("<I", value)
        return struct.pack("<HHI", tag, kind, count) + packed

    def write(f) -> None:
        f.write(b"II*\0" + struct.pack("<I", ifd))
        many = strips > 1
        f.write(struct.pack("<H", tags) + b"".join([
            entry(256, 4, 1, cols), entry(257, 4, 1, rows), entry(258, 3, 1, 16), entry(259, 3, 1, 1),
            entry(262, 3, 1, 1), entry(273, 4, strips, arrays if many else offsets[0]), entry(277, 3, 1, 1),
            entry(278, 4, 1, band), entry(279, 4, strips, arrays + 4 * strips if many else counts[0]),
            entry(284, 3, 1, 1), entry(339, 3, 1, 1)]) + struct.pack("<I", 0))
        if many:
            f.write(struct.pack(f"<{strips}I", *offsets) + struct.pack(f"<{strips}I", *counts))
        for block in _bands(heights, flip_y):
            f.write(np.ascontiguousarray(np.rint(block * 65535.0).astype("<u2")).tobytes())

    return atomic_write(path, write)


def _save_png_streamed(path: Path, heights, bits: int, flip_y: bool) -> Path:
    """A grayscale PNG (16-bit, or 8-bit with ``bits``) written a band of rows at a time: each
    band's rows (big-endian samples, PNG's Up filter: :func:`_png_up`) go through one zlib
    stream into IDAT chunks,
    so a big mapped map is never held whole in memory. Any PNG reader reads it (Pillow does, in
    the tests, to the same samples as its own writer's)."""
    rows, cols = heights.shape
    dtype, scale = (">u2", 65535.0) if bits == 16 else ("u1", 255.0)

    def write(f) -> None:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(_png_chunk(b"IHDR", struct.pack(">IIBBBBB", cols, rows, bits, 0, 0, 0, 0)))
        z = zlib.compressobj(6)
        above = np.zeros(cols * (bits // 8), np.uint8)  # the row before the band, raw
        for block in _bands(heights, flip_y):
            raw = np.ascontiguousarray(np.rint(block * scale).astype(dtype)).view(np.uint8).reshape(len(block), -1)
            data = z.compress(_png_up(raw, above).tobytes())
            above = raw[-1]
            if data:
                f.write(_png_chunk(b"IDAT", data))
        f.write(_png_chunk(b"IDAT", z.flush()))
        f.write(_png_chunk(b"IEND", b""))

    return atomic_write(path, write)

