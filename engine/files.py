"""Files in and out: atomic writes, heightmap PNGs (8- and 16-bit grayscale), frame PNGs.

Heightmap values are linear: an 8-bit pixel ``v`` is ``v / 255``, a 16-bit one ``v / 65535``;
image row 0 is heightmap row 0. Loaded heightmaps keep their values (no re-normalisation).
"""

from __future__ import annotations

import io
import math
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image, UnidentifiedImageError

from .errors import ReliefError
from .preset import MAX_IMAGE_SIZE


def check_writable(path: str | Path) -> Path:
    """Fail early (before any work) if ``path`` cannot be an output file."""
    path = Path(path)
    if path.is_dir():
        raise ReliefError(f"{path}: is a directory, expected a file name")
    if not path.parent.is_dir():
        raise ReliefError(f"{path}: folder {path.parent} does not exist")
    return path


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Write a file through ``write(fileobj)`` into a temporary file beside ``path``, then
    rename it over ``path``: an interrupted write never destroys the previous file."""
    path = check_writable(path)
    folder = path.parent
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise ReliefError(f"{path}: cannot write: {exc.strerror or exc}") from None
    try:
        os.chmod(tmp, file_mode(path))
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove_quietly(tmp)
        raise ReliefError(f"{path}: cannot write: {exc.strerror or exc}") from None
    except BaseException:
        _remove_quietly(tmp)
        raise
    return path


def file_mode(path: Path) -> int:
    """The permissions a replaced file keeps, or what a plain ``open`` would give a new one
    (mkstemp's own 0600 would hide the file from other users)."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def remove_leftover_temporaries(path: str | Path) -> None:
    """Remove the temporary files that :func:`atomic_write` calls for ``path`` left when their
    process was killed before the rename (nothing reads them; only a writer of ``path`` that
    knows none is running, such as a build it resumes, should call this)."""
    path = Path(path)
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        _remove_quietly(str(tmp))


def _remove_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _save_image(path: str | Path, image: Image.Image) -> Path:
    return atomic_write(path, lambda f: image.save(f, format="PNG"))


# What a rendered frame can be written as, by the output's extension.
FRAME_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP", ".tif": "TIFF", ".tiff": "TIFF"}


def check_frame_output(path: str | Path) -> Path:
    """Fail early unless ``path`` is a writable file name whose extension names a frame format."""
    path = check_writable(path)
    if path.suffix.lower() not in FRAME_FORMATS:
        raise ReliefError(f"{path}: expected an image name ending in {', '.join(FRAME_FORMATS)}, "
                          f"got {path.suffix or 'no extension'!r}")
    return path


def save_rgb_image(path: str | Path, pixels: np.ndarray) -> Path:
    """Save an ``(H, W, 3) uint8`` frame, atomically, in the format its extension names."""
    path = check_frame_output(path)
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 array, got {pixels.shape} {pixels.dtype}")
    image = Image.fromarray(np.ascontiguousarray(pixels), "RGB")
    fmt = FRAME_FORMATS[path.suffix.lower()]
    options = {"quality": 92} if fmt in ("JPEG", "WEBP") else {}
    return atomic_write(path, lambda f: image.save(f, format=fmt, **options))


def save_rgb_png(path: str | Path, pixels: np.ndarray) -> Path:
    """Save an ``(H, W, 3) uint8`` frame as PNG, atomically."""
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) uint8 array, got {pixels.shape} {pixels.dtype}")
    return _save_image(path, Image.fromarray(np.ascontiguousarray(pixels), "RGB"))


_DECODE_ERRORS = (UnidentifiedImageError, OSError, SyntaxError, ValueError,
                  Image.DecompressionBombWarning, Image.DecompressionBombError)


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_size(path: Path, w: int, h: int) -> None:
    if w > MAX_IMAGE_SIZE or h > MAX_IMAGE_SIZE:
        raise ReliefError(f"{path}: heightmap is {w}x{h} pixels; the limit is {MAX_IMAGE_SIZE} on a side")


def _open_image(path: Path, data: bytes) -> Image.Image:
    """Open (not decode) an image, refusing sizes beyond MAX_IMAGE_SIZE from the header."""
    if data.startswith(_PNG_SIGNATURE) and data[12:16] == b"IHDR":
        # Read the size ourselves: Pillow's own bomb check would fire first with a vaguer message.
        _check_size(path, int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            image = Image.open(io.BytesIO(data))
        except UnidentifiedImageError:
            raise ReliefError(f"{path}: not an image file (or a truncated one)") from None
        except _DECODE_ERRORS as exc:
            raise ReliefError(f"{path}: not a readable image: {exc}") from None
    _check_size(path, *image.size)
    return image


def image_size(path: str | Path) -> tuple[int, int]:
    """(width, height) from an image's header, without decoding it."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
    return _open_image(path, head).size


@dataclass(frozen=True)
class Elevation:
    """What the samples of an elevation raster (a DEM: signed or float samples, or any
    GeoTIFF) stood for before they were normalised: ``lo`` and ``hi`` are the real heights of
    0 and 1 (the file's units: metres for GeoTIFFs unless their keys say feet); ``cell`` the
    distance between samples in metres from the GeoTIFF's pixel scale (None without one);
    ``nodata`` how many samples had no value (filled from the ground around them)."""

    lo: float
    hi: float
    cell: float | None
    nodata: int

    @property
    def relief(self) -> float:
        return self.hi - self.lo


def load_heightmap_image(path: str | Path, luminance: bool = False) -> np.ndarray:
    """The heights of :func:`read_heightmap_image` alone."""
    return read_heightmap_image(path, luminance)[0]


def normalised_range(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``a`` with ``lo`` at 0 and ``hi`` at 1, as float32 (all zeros for a flat range)."""
    return np.zeros(a.shape, np.float32) if hi <= lo else ((a - lo) / (hi - lo)).astype(np.float32)


_LAST_READ: dict = {}


def read_heightmap_image(path: str | Path, luminance: bool = False) -> tuple[np.ndarray, Elevation | None]:
    """Load an image heightmap as ``(H, W) float32`` in [0, 1], and what its samples meant when
    it is an elevation raster (see :class:`Elevation`; None for a grayscale image).

    Grayscale images (PNG, TIFF, JPEG, BMP, WebP; 8- or 16-bit, palette or RGB(A) with equal
    channels; other colour images only with ``luminance``) are heights over their bit depth.
    TIFFs with signed or float samples, or with GeoTIFF tags, are elevations: normalised over
    their own range, their nodata filled. The last file read is remembered (by size and time),
    so that a SOURCE's preset and its scene decode it once."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, luminance)
    if _LAST_READ.get("key") == key:
        return _LAST_READ["value"]
    value = _read_heightmap_image(path, luminance)
    _LAST_READ.clear()
    _LAST_READ.update(key=key, value=value)
    return value


def _read_heightmap_image(path: Path, luminance: bool) -> tuple[np.ndarray, Elevation | None]:
    """Grayscale: 8-bit (``L``, palette), 16-bit (``I;16``, or ``I`` within 0–65535) and RGB(A)
    with equal channels. Refuses images smaller than 2×2, and images larger than
    :data:`~relief.engine.preset.MAX_IMAGE_SIZE` on a side before decoding them."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
    image = _open_image(path, data)
    w, h = image.size
    if w < 2 or h < 2:
        raise ReliefError(f"{path}: heightmap is {w}x{h} pixels; it needs at least 2x2")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            image.load()
    except _DECODE_ERRORS as exc:
        raise ReliefError(f"{path}: not a readable image: {exc}") from None
    if image.format not in HEIGHTMAP_FORMATS:
        raise ReliefError(f"{path}: expected a {', '.join(HEIGHTMAP_FORMATS)} heightmap, got "
                          f"{image.format or 'an unknown'} image")
    if image.format == "TIFF" and _is_elevation(image):
        return _elevation(image, path)
    return _image_to_heights(image, path, luminance), None


HEIGHTMAP_FORMATS = ("PNG", "TIFF", "JPEG", "BMP", "WEBP")
# TIFF tags: sample format (1 unsigned, 2 signed, 3 float), GeoTIFF's pixel scale, tie point
# and key directory, and GDAL's nodata value.
_SAMPLE_FORMAT, _PIXEL_SCALE, _TIEPOINT, _GEOKEYS, _GDAL_NODATA = 339, 33550, 33922, 34735, 42113


def _is_elevation(image: Image.Image) -> bool:
    tags = image.tag_v2
    fmt = tags.get(_SAMPLE_FORMAT, 1)
    fmt = fmt[0] if isinstance(fmt, tuple) else fmt
    return fmt in (2, 3) or image.mode in ("F", "I;16S") or _PIXEL_SCALE in tags or _GDAL_NODATA in tags


def _elevation(image: Image.Image, path: Path) -> tuple[np.ndarray, Elevation]:
    """Normalise an elevation raster over its own range, nodata filled with its lowest value."""
    if image.mode not in ("F", "I", "I;16", "I;16S", "I;16B", "I;16L", "L"):
        raise ReliefError(f"{path}: an elevation TIFF with {image.mode} samples; Relief reads one band of "
                          "8-, 16- or 32-bit integers or 32-bit floats")
    a = np.asarray(image).astype(np.float64)
    tags = image.tag_v2
    invalid = ~np.isfinite(a)
    if _GDAL_NODATA in tags:
        try:
            nodata = float(str(tags[_GDAL_NODATA]).strip("\x00 "))
        except ValueError:
            nodata = None
        if nodata is not None:
            invalid |= a == nodata
    if invalid.all():
        raise ReliefError(f"{path}: every sample is nodata")
    valid = a[~invalid]
    lo, hi = float(valid.min()), float(valid.max())
    _fill_nodata(a, invalid, lo)
    return normalised_range(a, lo, hi), Elevation(lo, hi, _cell_metres(tags, a.shape[0]), int(invalid.sum()))


# Nodata holes are filled from their edges inwards, this many samples deep; what is left (a
# sea of nodata around an island) takes the lowest elevation.
FILL_DEPTH = 64


def _fill_nodata(a: np.ndarray, invalid: np.ndarray, lowest: float) -> None:
    """Fill the ``invalid`` samples of ``a`` in place: each pass gives the holes' edge samples
    the mean of their valid 4-neighbours (so a small hole takes the ground around it, not a
    spike to zero), then the rest the lowest elevation."""
    if not invalid.any():
        return
    a[invalid] = 0.0
    hole = invalid.copy()
    for _ in range(FILL_DEPTH):
        values = np.pad(np.where(hole, 0.0, a), 1)
        ok = np.pad(~hole, 1).astype(np.float64)
        total = values[:-2, 1:-1] + values[2:, 1:-1] + values[1:-1, :-2] + values[1:-1, 2:]
        count = ok[:-2, 1:-1] + ok[2:, 1:-1] + ok[1:-1, :-2] + ok[1:-1, 2:]
        edge = hole & (count > 0)
        if not edge.any():
            break
        a[edge] = total[edge] / count[edge]
        hole &= ~edge
    a[hole] = lowest


def _cell_metres(tags, rows: int) -> float | None:
    """Metres between samples from GeoTIFF's pixel scale (degrees converted at the raster's
    middle latitude for geographic rasters; feet by the linear-units key), or None."""
    scale = tags.get(_PIXEL_SCALE)
    if not scale or len(scale) < 2 or not (scale[0] > 0 and scale[1] > 0):
        return None
    sx, sy = float(scale[0]), float(scale[1])
    keys = tags.get(_GEOKEYS) or ()
    entries = {keys[i]: keys[i + 3] for i in range(4, len(keys) - 3, 4)} if len(keys) >= 4 else {}
    if entries.get(1024) == 2:  # GTModelTypeGeoKey: geographic, in degrees
        tie = tags.get(_TIEPOINT) or (0, 0, 0, 0, 0, 0)
        lat = float(tie[4]) - sy * rows / 2.0 if len(tie) >= 5 else 0.0
        return (sx * 111_320.0 * math.cos(math.radians(lat)) + sy * 110_574.0) / 2.0
    feet = {9002: 0.3048, 9003: 1200.0 / 3937.0}.get(entries.get(3076), 1.0)  # ProjLinearUnitsGeoKey
    return (sx + sy) / 2.0 * feet


def _image_to_heights(image: Image.Image, path: Path, luminance: bool) -> np.ndarray:
    mode = image.mode
    if mode == "L":
        return (np.asarray(image, np.float32) / np.float32(255.0)).astype(np.float32)
    if mode in ("I;16", "I;16B", "I;16L"):
        a = np.asarray(image).astype(np.float64)
        return (a / 65535.0).astype(np.float32)
    if mode == "I":
        a = np.asarray(image)
        if a.min() < 0 or a.max() > 65535:
            raise ReliefError(f"{path}: 32-bit integer image with values outside 0..65535")
        return (a.astype(np.float64) / 65535.0).astype(np.float32)
    if mode in ("P", "PA"):
        palette = image.convert("RGBA" if mode == "PA" else "RGB")
        a = np.asarray(palette)
        if np.array_equal(a[..., 0], a[..., 1]) and np.array_equal(a[..., 0], a[..., 2]):
            return (a[..., 0].astype(np.float32) / np.float32(255.0)).astype(np.float32)
        if luminance:
            return (np.asarray(palette.convert("L"), np.float32) / np.float32(255.0)).astype(np.float32)
        raise ReliefError(f"{path}: heightmap is a colour palette image; expected grayscale "
                          "(terrain.luminance: true uses its brightness)")
    if mode in ("RGB", "RGBA", "LA"):
        a = np.asarray(image)
        gray = mode == "LA" or (np.array_equal(a[..., 0], a[..., 1]) and np.array_equal(a[..., 0], a[..., 2]))
        if gray:
            return (a[..., 0].astype(np.float32) / np.float32(255.0)).astype(np.float32)
        if luminance:
            return (np.asarray(image.convert("L"), np.float32) / np.float32(255.0)).astype(np.float32)
        raise ReliefError(f"{path}: heightmap is a colour ({mode}) image; expected grayscale "
                          "(terrain.luminance: true uses its brightness)")
    raise ReliefError(f"{path}: unsupported image mode {mode}; expected 8- or 16-bit grayscale")


def load_colormap(path: str | Path, flip_y: bool = False) -> np.ndarray:
    """A colour image to drape over the terrain, ``(H, W, 3) uint8`` sRGB (alpha dropped,
    grayscale and palette images expanded), up to MAX_IMAGE_SIZE on a side."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read colormap: {exc.strerror or exc}") from None
    image = _open_image(path, data)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            rgb = np.asarray(image.convert("RGB"), np.uint8)
    except _DECODE_ERRORS as exc:
        raise ReliefError(f"{path}: not a readable colormap image: {exc}") from None
    if min(rgb.shape[:2]) < 2:
        raise ReliefError(f"{path}: colormap is {rgb.shape[1]}x{rgb.shape[0]} pixels; it needs at least 2x2")
    return np.ascontiguousarray(rgb[::-1]) if flip_y else rgb

