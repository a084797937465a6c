"""Exporting the terrain: heightmap files (see :mod:`engine.heightmaps`) and meshes.

Wavefront OBJ: one vertex and one normal per heightmap sample (after the ``detail`` step), one
quad per cell — wound counter-clockwise seen from above, so the faces point up — grouped by
the material band of the cell's first vertex (r, c), with an ``.mtl`` beside it holding each
band's colour (Kd), specular reflectivity (Ks) and exponent (Ns). Coordinates are Relief's:
y up, x = column, z = row, in world units.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ReliefError
from .files import atomic_write, check_writable
from .heightmaps import SUFFIXES, save_heightmap

MESH_SUFFIXES = (".obj",)
EXPORT_SUFFIXES = (*SUFFIXES, *MESH_SUFFIXES)


def quads(rows: int, cols: int) -> np.ndarray:
    """(Q, 4) int64 vertex indices of every cell, counter-clockwise seen from above:
    (r, c), (r + 1, c), (r + 1, c + 1), (r, c + 1)."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (r * cols + c).ravel()
    return np.stack([a, a + cols, a + cols + 1, a + 1], axis=1)


def write_obj(path: str | Path, mesh, bands: np.ndarray) -> tuple[Path, Path]:
    """Write ``mesh`` as OBJ quads with an MTL beside it; returns both paths."""
    path = check_writable(path)
    mtl_path = path.with_suffix(".mtl")
    faces = quads(mesh.rows, mesh.cols)
    face_band = mesh.band[faces[:, 0]]
    names = [f"{i}_{n}" for i, n in enumerate(bands["name"])]  # unique even if band names repeat

    def write(f) -> None:
        text = io.TextIOWrapper(f, encoding="utf-8", newline="\n")
        text.write(f"# Relief terrain: {mesh.rows} x {mesh.cols} vertices, {len(faces)} quads\n")
        text.write(f"mtllib {mtl_path.name}\n")
        np.savetxt(text, mesh.world_pos, fmt="v %.6g %.6g %.6g")
        np.savetxt(text, mesh.normals, fmt="vn %.6f %.6f %.6f")
        one_based = faces + 1
        for b, name in enumerate(names):
            sel = one_based[face_band == b]
            if len(sel) == 0:
                continue
            text.write(f"g {name}\nusemtl {name}\n")
            np.savetxt(text, np.repeat(sel, 2, axis=1), fmt="f %d//%d %d//%d %d//%d %d//%d")
        text.flush()
        text.detach()

    def write_mtl(f) -> None:
        lines = ["# Relief material bands"]
        for b, name in enumerate(names):
            r, g, bl = (np.asarray(bands["color"][b], np.float64) / 255.0).tolist()
            ks = float(bands["ks"][b])
            lines += [f"newmtl {name}", f"Kd {r:.4f} {g:.4f} {bl:.4f}", f"Ks {ks:.4f} {ks:.4f} {ks:.4f}",
                      f"Ns {float(bands['shininess'][b]):.4g}", "d 1.0", "illum 2", ""]
        f.write("\n".join(lines).encode("utf-8"))

    atomic_write(mtl_path, write_mtl)
    atomic_write(path, write)
    return path, mtl_path


def export(preset: dict[str, Any], output: str | Path, *, bits: int = 16, flip_y: bool = False) -> list[Path]:
    """Export the preset's terrain to ``output`` in the format its extension names."""
    from .app import scene_heightmap, scene_mesh

    output = Path(output)
    suffix = output.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise ReliefError(f"{output}: expected an output ending in {', '.join(EXPORT_SUFFIXES)}")
    check_writable(output)
    if suffix in MESH_SUFFIXES:
        if flip_y or bits != 16:
            raise ReliefError("--flip-y and --bits apply to heightmap outputs, not to meshes")
        mesh, bands = scene_mesh(preset)
        return list(write_obj(output, mesh, bands))
    return [save_heightmap(output, scene_heightmap(preset), bits=bits, flip_y=flip_y)]
