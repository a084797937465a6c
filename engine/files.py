"""Files in and out: atomic writes, heightmap PNGs (8- and 16-bit grayscale), frame PNGs.

Heightmap values are linear: an 8-bit pixel ``v`` is ``v / 255``, a 16-bit one ``v / 65535``;
image row 0 is heightmap row 0. Loaded heightmaps keep their values (no re-normalisation).
"""

from __future__ import annotations

import io
import os
import tempfile
import warnings
from collections.abc import Callable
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
        os.chmod(tmp, _file_mode(path))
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


def _file_mode(path: Path) -> int:
    """The permissions a replaced file keeps, or what a plain ``open`` would give a new one
    (mkstemp's own 0600 would hide the file from other users)."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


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


def load_heightmap_image(path: str | Path, luminance: bool = False) -> np.ndarray:
    """Load a grayscale PNG or TIFF heightmap as ``(H, W) float32`` in [0, 1].

    Accepts 8-bit (``L``), 16-bit (``I;16``, or ``I`` within 0–65535) and RGB(A) images whose
    three channels are equal; other colour images only with ``luminance`` (their luma, 8-bit).
    Refuses palette images, images smaller than 2×2, and images larger than
    :data:`~relief.engine.preset.MAX_IMAGE_SIZE` on a side before decoding them.
    """
    path = Path(path)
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
    if image.format not in ("PNG", "TIFF"):
        raise ReliefError(f"{path}: expected a PNG or TIFF heightmap, got {image.format or 'an unknown'} image")
    return _image_to_heights(image, path, luminance)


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
