"""Heightmap files in and out, by extension.

| extension | in | out |
|---|---|---|
| ``.png`` | 8- or 16-bit grayscale | 16-bit (exact) or 8-bit (bands: warns) |
| ``.tif`` / ``.tiff`` | 8- or 16-bit grayscale | 16-bit |
| ``.r16`` / ``.raw`` | 16-bit little-endian, square, no header (Unity, Unreal) | same |
| ``.npy`` | 2-D float array with values in [0, 1] | float32 (exact) |

Values are linear heights in [0, 1]; row 0 is heightmap row 0 (``flip_y`` reverses the rows,
for engines that put the origin at the bottom). Every write is atomic.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
from PIL import Image

from .errors import ReliefError
from .files import atomic_write, image_size, load_heightmap_image
from .preset import MAX_IMAGE_SIZE

IMAGE_SUFFIXES = (".png", ".tif", ".tiff")
RAW_SUFFIXES = (".r16", ".raw")
SUFFIXES = (*IMAGE_SUFFIXES, *RAW_SUFFIXES, ".npy")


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
        raise ReliefError(f"{path}: {n_bytes} bytes match no square 16-bit heightmap "
                          "(a .r16/.raw file holds side x side little-endian 16-bit samples)")
    if side > MAX_IMAGE_SIZE:
        raise ReliefError(f"{path}: heightmap is {side}x{side} samples; the limit is {MAX_IMAGE_SIZE} on a side")
    return side


def heightmap_size(path: str | Path) -> tuple[int, int]:
    """(width, height) of a heightmap file, from its header or size, without loading it."""
    path = Path(path)
    suffix = _suffix(path, "file")
    if suffix in IMAGE_SUFFIXES:
        return image_size(path)
    try:
        if suffix in RAW_SUFFIXES:
            side = _raw_side(path, path.stat().st_size)
            return side, side
        shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ReliefError(f"{path}: not a readable .npy array: {exc}") from None
    if len(shape) != 2:
        raise ReliefError(f"{path}: expected a 2-D array, got shape {shape}")
    return shape[1], shape[0]


def load_heightmap(path: str | Path, *, flip_y: bool = False, luminance: bool = False) -> np.ndarray:
    """Load any supported heightmap as ``(H, W) float32`` in [0, 1]."""
    path = Path(path)
    suffix = _suffix(path, "file")
    if suffix in IMAGE_SUFFIXES:
        h = load_heightmap_image(path, luminance=luminance)
    else:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ReliefError(f"{path}: cannot read heightmap: {exc.strerror or exc}") from None
        if suffix in RAW_SUFFIXES:
            side = _raw_side(path, len(data))
            h = (np.frombuffer(data, "<u2").reshape(side, side) / 65535.0).astype(np.float32)
        else:
            h = _npy_heights(path, data)
    return np.ascontiguousarray(h[::-1]) if flip_y else h


def _npy_heights(path: Path, data: bytes) -> np.ndarray:
    try:
        a = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ReliefError(f"{path}: not a readable .npy array: {exc}") from None
    if a.ndim != 2 or min(a.shape) < 2:
        raise ReliefError(f"{path}: expected a 2-D array of at least 2x2, got shape {a.shape}")
    if max(a.shape) > MAX_IMAGE_SIZE:
        raise ReliefError(f"{path}: heightmap is {a.shape[1]}x{a.shape[0]}; the limit is {MAX_IMAGE_SIZE} on a side")
    if a.dtype.kind not in "fiu":
        raise ReliefError(f"{path}: expected a numeric array, got dtype {a.dtype}")
    a = a.astype(np.float32)
    if not np.isfinite(a).all():
        raise ReliefError(f"{path}: the array holds NaN or infinite values")
    if a.min() < 0.0 or a.max() > 1.0:
        raise ReliefError(f"{path}: heights must lie in [0, 1], got {a.min():g} to {a.max():g}")
    return a


def save_heightmap(path: str | Path, heights: np.ndarray, *, bits: int = 16, flip_y: bool = False) -> Path:
    """Write a heightmap in [0, 1] in the format its name says (``bits`` applies to PNG)."""
    path = Path(path)
    suffix = _suffix(path, "output")
    if bits not in (8, 16):
        raise ReliefError(f"--bits: expected 8 or 16, got {bits}")
    if bits == 8 and suffix != ".png":
        raise ReliefError(f"--bits 8: only PNG output has an 8-bit form; {suffix} is 16-bit" +
                          (" or float" if suffix == ".npy" else ""))
    h = np.clip(np.asarray(heights, np.float64), 0.0, 1.0)
    if flip_y:
        h = h[::-1]
    if suffix == ".npy":
        array = np.ascontiguousarray(h, np.float32)
        return atomic_write(path, lambda f: np.save(f, array, allow_pickle=False))
    levels = np.rint(h * 65535.0).astype("<u2")
    if suffix in RAW_SUFFIXES:
        if levels.shape[0] != levels.shape[1]:
            raise ReliefError(f"{path}: RAW heightmaps are square; this one is {levels.shape[1]}x{levels.shape[0]}")
        return atomic_write(path, lambda f: f.write(levels.tobytes()))
    if bits == 8:
        image = Image.fromarray(np.rint(h * 255.0).astype(np.uint8), "L")
    else:
        image = Image.frombytes("I;16", (levels.shape[1], levels.shape[0]), levels.tobytes())
    fmt = "PNG" if suffix == ".png" else "TIFF"
    return atomic_write(path, lambda f: image.save(f, format=fmt))
