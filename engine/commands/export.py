"""Exporting the terrain: heightmap files (see :mod:`engine.heightmaps`) and meshes.

Binary glTF 2.0 (``.glb``, written with pygltflib): indexed triangles with positions, normals and
vertex colours (each band's colour, converted from sRGB to glTF's linear values), one mesh, one
rough non-metallic material.

Wavefront OBJ: one vertex and one normal per heightmap sample (after the ``detail`` step), one
quad per cell — wound counter-clockwise seen from above, so the faces point up — grouped by
the material band of the cell's first vertex (r, c), with an ``.mtl`` beside it holding each
band's specular reflectivity (Ks) and exponent (Ns), and a PNG texture holding the colours the
GLB's vertices have (sRGB, which every tool reads alike; see :func:`write_obj`). Coordinates are
Relief's: y up, x = column, z = row, in world units.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from relief.engine.app import scene_heightmap, scene_world
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write, check_writable
from relief.engine.heightmaps import SUFFIXES, save_heightmap
from relief.engine.preset import height_scale
from relief.systems.generation.mesh import surface_normals

MESH_SUFFIXES = (".obj", ".glb")
EXPORT_SUFFIXES = (*SUFFIXES, *MESH_SUFFIXES)


def quads(rows: int, cols: int) -> np.ndarray:
    """(Q, 4) int64 vertex indices of every cell, counter-clockwise seen from above:
    (r, c), (r + 1, c), (r + 1, c + 1), (r, c + 1)."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    a = (r * cols + c).ravel()
    return np.stack([a, a + cols, a + cols + 1, a + 1], axis=1)


PALETTE_TEXELS = 4  # pixels a side of each band's square in an adaptive OBJ's palette texture


def write_obj(path: str | Path, mesh, bands: np.ndarray, texture: tuple | None = None) -> list[Path]:
    """Write ``mesh`` as OBJ quads with an MTL beside it and its colours in a PNG texture;
    returns the paths written.

    The colours go in a texture, not in the MTL's Kd, because tools read Kd differently
    (Blender as linear values, three.js as sRGB) while every one decodes a PNG texture as sRGB:
    so the OBJ looks like the GLB (whose vertex colours are linear by the glTF spec) everywhere.
    ``texture`` ((H, W, 3) uint8 sRGB image, its pixels per world unit along x and z) is written
    beside them as ``STEM_colors.png``, the texture of every band's material (``map_Kd``), each
    vertex's texture coordinate at the centre of the pixel it takes (a drape, or one pixel a
    vertex of the grid: see :func:`obj_texture`). Without one (an adaptive mesh), the texture is
    a palette ``STEM_bands.png`` of the bands' colours, each face's corners at its band's."""
    path = check_writable(path)
    mtl_path = path.with_suffix(".mtl")
    texture_path = path.with_name(f"{path.stem}_colors.png" if texture is not None else f"{path.stem}_bands.png")
    # a grid as quads; an adaptive mesh (rows 1: not a grid) as its triangles
    faces = quads(mesh.rows, mesh.cols) if mesh.rows > 1 else np.asarray(mesh.triangles, np.int64)
    face_band = mesh.band[faces[:, 0]]
    kind = "quads" if mesh.rows > 1 else "triangles"
    face_fmt = " ".join(["%d/%d/%d"] * faces.shape[1])
    names = [f"{i}_{n}" for i, n in enumerate(bands["name"])]  # unique even if band names repeat
    if texture is None:
        n = len(bands)
        image = np.repeat(np.repeat(np.asarray(bands["color"], np.uint8)[None], PALETTE_TEXELS, 0), PALETTE_TEXELS, 1)
        uv = np.stack([(np.arange(n) + 0.5) / n, np.full(n, 0.5)], 1)
    else:
        image, uv = texture[0], texture_coordinates(mesh.world_pos, *texture)

    def write(f) -> None:
        text = io.TextIOWrapper(f, encoding="utf-8", newline="\n")
        shape = f"{mesh.rows} x {mesh.cols}" if mesh.rows > 1 else f"{mesh.cols} (adaptive)"
        text.write(f"# Relief terrain: {shape} vertices, {len(faces)} {kind}\n")
        text.write(f"mtllib {mtl_path.name}\n")
        np.savetxt(text, mesh.world_pos, fmt="v %.6g %.6g %.6g")
        np.savetxt(text, uv, fmt="vt %.7f %.7f")
        np.savetxt(text, mesh.normals, fmt="vn %.6f %.6f %.6f")
        one_based = faces + 1
        for b, name in enumerate(names):
            sel = one_based[face_band == b]
            if len(sel) == 0:
                continue
            text.write(f"g {name}\nusemtl {name}\n")
            corners = np.repeat(sel, 3, axis=1)  # v/vt/vn
            if texture is None:
                corners[:, 1::3] = b + 1  # every corner at the band's square of the palette
            np.savetxt(text, corners, fmt="f " + face_fmt)
        text.flush()
        text.detach()

    def write_mtl(f) -> None:
        lines = [f"# Relief material bands; base colour: {texture_path.name} (sRGB), so Kd is white"]
        for b, name in enumerate(names):
            ks = float(bands["ks"][b])
            lines += [f"newmtl {name}", "Kd 1.0000 1.0000 1.0000", f"Ks {ks:.4f} {ks:.4f} {ks:.4f}",
                      f"Ns {float(bands['shininess'][b]):.4g}", "d 1.0", "illum 2", f"map_Kd {texture_path.name}", ""]
        f.write("\n".join(lines).encode("utf-8"))

    written = [_save_png(texture_path, image, "RGB")]
    atomic_write(mtl_path, write_mtl)
    atomic_write(path, write)
    return [path, mtl_path, *written]


def obj_texture(mesh, colors: np.ndarray) -> tuple:
    """A grid mesh's per-vertex sRGB ``colors`` (N, 3) as :func:`write_obj`'s texture: one
    pixel a vertex, image row r = grid row r."""
    image = np.clip(np.rint(np.asarray(colors, np.float64)), 0, 255).astype(np.uint8).reshape(mesh.rows, mesh.cols, 3)
    spacing = float(mesh.world_pos[1, 0] - mesh.world_pos[0, 0])
    return image, 1.0 / spacing, 1.0 / spacing


def texture_coordinates(world_pos: np.ndarray, colormap: np.ndarray, su: float, sv: float) -> np.ndarray:
    """(N, 2) OBJ texture coordinates (v up, the image's first row at the top) of the pixel
    centre that the drape takes for each vertex (see systems.shading._drape_kernel)."""
    h, w = colormap.shape[:2]
    px = np.clip(np.rint(world_pos[:, 0].astype(np.float64) * su), 0, w - 1)
    pz = np.clip(np.rint(world_pos[:, 2].astype(np.float64) * sv), 0, h - 1)
    return np.stack([(px + 0.5) / w, 1.0 - (pz + 0.5) / h], 1)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def write_glb(path: str | Path, mesh, bands: np.ndarray, vertex_rgb: np.ndarray | None = None) -> Path:
    """Write ``mesh`` as a binary glTF 2.0 file; ``vertex_rgb`` ((N, 3) sRGB values: a draped
    colormap's, or the bands as the renderer mixes them) replaces the bands' colours."""
    import pygltflib as g

    path = check_writable(path)
    positions = np.ascontiguousarray(mesh.world_pos, np.float32)
    normals = np.ascontiguousarray(mesh.normals, np.float32)
    if vertex_rgb is None:
        colors = _srgb_to_linear(np.asarray(bands["color"], np.float64))[mesh.band].astype(np.float32)
    else:
        colors = _srgb_to_linear(vertex_rgb).astype(np.float32)
    indices = np.ascontiguousarray(mesh.triangles, np.uint32).ravel()
    blobs = [positions.tobytes(), normals.tobytes(), colors.tobytes(), indices.tobytes()]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs])]).tolist()
    views = [g.BufferView(buffer=0, byteOffset=offsets[k], byteLength=len(blobs[k]),
                          target=g.ELEMENT_ARRAY_BUFFER if k == 3 else g.ARRAY_BUFFER) for k in range(4)]
    n = len(positions)
    accessors = [
        g.Accessor(bufferView=0, componentType=g.FLOAT, count=n, type=g.VEC3,
                   min=positions.min(axis=0).tolist(), max=positions.max(axis=0).tolist()),
        g.Accessor(bufferView=1, componentType=g.FLOAT, count=n, type=g.VEC3),
        g.Accessor(bufferView=2, componentType=g.FLOAT, count=n, type=g.VEC3),
        g.Accessor(bufferView=3, componentType=g.UNSIGNED_INT, count=len(indices), type=g.SCALAR),
    ]
    gltf = g.GLTF2(
        asset=g.Asset(generator="Relief", version="2.0"),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name="terrain")],
        meshes=[g.Mesh(name="terrain", primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=0, NORMAL=1, COLOR_0=2), indices=3, material=0)])],
        materials=[g.Material(name="terrain", pbrMetallicRoughness=g.PbrMetallicRoughness(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0, roughnessFactor=0.9))],
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=offsets[-1])],
    )
    gltf.set_binary_blob(b"".join(blobs))
    data = gltf.save_to_bytes()
    return atomic_write(path, lambda f: f.write(b"".join(data) if isinstance(data, list) else data))


MAPS = ("height", "splat", "normal")


def splat_images(heights: np.ndarray, bands: np.ndarray, cell_size: float, max_height: float,
                 water: float | None = None) -> list[np.ndarray]:
    """Material weights per heightmap pixel, four bands per ``(H, W, 4) uint8`` RGBA image: the
    renderer's weights of the bands at that sample (by height, blended across band edges, and by
    slope: :func:`relief.systems.shading.band_weights_kernel`, with the normals of the surface the
    mesh draws, water flattened to its plane), in 255ths that sum to 255 at every pixel (largest
    remainders rounded up). Hard bands give 255 in one channel."""
    from relief.systems.generation.mesh import spans
    from relief.systems.shading import band_arrays, band_weights_kernel

    h = np.ascontiguousarray(heights, np.float32)
    surface = h if water is None else np.maximum(h, np.float32(water))
    up = np.ascontiguousarray(surface_normals(surface, cell_size, max_height)[..., 1].ravel())
    weights = np.empty((h.size, len(bands)), np.float32)
    band_weights_kernel(spans(h.size), h.ravel(), up, *band_arrays(bands), weights)
    scaled = weights.astype(np.float64) * 255.0
    units = np.floor(scaled + 1e-6)
    short = 255 - units.sum(axis=1)  # 255ths still to hand out, to the largest remainders
    rank = np.argsort(np.argsort(-(scaled - units), axis=1, kind="stable"), axis=1)
    units += rank < short[:, None]
    units = units.astype(np.uint8).reshape(*h.shape, len(bands))
    out = []
    for k in range((len(bands) + 3) // 4):
        image = np.zeros((*h.shape, 4), np.uint8)
        part = units[..., 4 * k:4 * k + 4]
        image[..., :part.shape[-1]] = part
        out.append(image)
    return out


def normal_image(heights: np.ndarray, cell_size: float, max_height: float) -> np.ndarray:
    """A tangent-space normal map ``(H, W, 3) uint8`` (OpenGL convention: red +x = +column,
    green +y = towards image row 0, blue out of the surface), ``round((n + 1) / 2 * 255)``."""
    n = surface_normals(heights, cell_size, max_height)
    tangent = np.stack([n[..., 0], -n[..., 2], n[..., 1]], axis=-1)
    return np.rint((tangent + 1.0) * 127.5).astype(np.uint8)


def _save_png(path: Path, pixels: np.ndarray, mode: str) -> Path:
    image = Image.fromarray(np.ascontiguousarray(pixels), mode)
    return atomic_write(path, lambda f: image.save(f, format="PNG"))


def write_map(preset: dict[str, Any], output: Path, kind: str) -> list[Path]:
    """A splat or normal map, aligned pixel for pixel with the heightmap, as PNG. Splat maps of
    more than four bands continue in ``OUT.1.png``, ``OUT.2.png`` …"""
    if output.suffix.lower() != ".png":
        raise ReliefError(f"{output}: --map {kind} writes PNG; name the output .png")
    heights = scene_heightmap(preset)
    t = preset["terrain"]
    if kind == "normal":
        return [_save_png(output, normal_image(heights, t["cell_size"], height_scale(preset)), "RGB")]
    from relief.engine.components import materials_array
    from relief.engine.preset import water_level

    written = []
    images = splat_images(heights, materials_array(preset["materials"]), t["cell_size"], height_scale(preset),
                          water_level(preset))
    for k, image in enumerate(images):
        path = output if k == 0 else output.with_name(f"{output.stem}.{k}{output.suffix}")
        written.append(_save_png(path, image, "RGBA"))
    return written


def _scene_drape(world) -> tuple | None:
    """(colormap, cell size, heightmap shape) of the world that built the mesh, None without a
    drape."""
    colormap = world.resource("colormap") if world.has_resource("colormap") else None
    if colormap is None:
        return None
    terrain = world.resource("scene").terrain
    return colormap, float(world.get(terrain, "terrain_shape", "cell_size")), world.get(terrain, "heightmap").shape


def _drape(world, mesh) -> np.ndarray | None:
    """The scene's colormap at each vertex of ``mesh`` (for GLB vertex colours), None without one."""
    from relief.systems.shading import drape_colors

    drape = _scene_drape(world)
    return None if drape is None else drape_colors(mesh.world_pos, drape[1], drape[2], drape[0])


def _vertex_colors(world, mesh, bands) -> np.ndarray | None:
    """What the renderer colours each vertex of ``mesh`` with, when that is more than its band's
    colour: the drape, else the bands mixed by height and slope with the shallow-water tint
    (sRGB values, (N, 3)); None for plain bands."""
    from relief.systems.shading import base_colors

    drape = _drape(world, mesh)
    if drape is not None:
        return drape
    level = float(world.get(world.resource("scene").terrain, "terrain_shape", "water_level"))
    return base_colors(mesh, bands, level)


def _obj_drape(world) -> tuple | None:
    """(colormap, its pixels per world unit along x and z) for a draped OBJ, None without one."""
    from relief.systems.shading import drape_scale

    drape = _scene_drape(world)
    return None if drape is None else (drape[0], *drape_scale(drape[1], drape[2], drape[0]))


def adaptive_scene_mesh(world, preset: dict[str, Any], max_error: float):
    """The terrain of ``world`` (the preset's :func:`scene_world`) as an adaptive mesh within
    ``max_error`` world units (see :mod:`systems.lod.adaptive`): (mesh, bands, the bound met,
    the full grid's triangles)."""
    from relief.engine.components import materials_array
    from relief.engine.preset import water_level
    from relief.systems.lod import MAX_NODES, lod_of_heightmap
    from relief.systems.lod.adaptive import adaptive_mesh

    h = world.get(world.resource("scene").terrain, "heightmap")
    bands = materials_array(preset["materials"])
    lod = lod_of_heightmap(h, height_scale(preset), preset["terrain"]["cell_size"], water_level(preset),
                           np.asarray(bands["up_to"], np.float32))
    mesh, bound = adaptive_mesh(lod, max_error, MAX_NODES)
    rows, cols = h.shape
    return mesh, bands, bound, 2 * (rows - 1) * (cols - 1)


def export(preset: dict[str, Any], output: str | Path, *, bits: int = 16, flip_y: bool = False,
           kind: str = "height", max_error: float | None = None, say=None) -> list[Path]:
    """Export the preset's terrain to ``output`` in the format its extension names (``kind``
    picks a splat or normal map instead of the heightmap, as PNG; ``max_error`` an adaptive
    mesh instead of the full grid, for .glb and .obj)."""
    output = Path(output)
    suffix = output.suffix.lower()
    if max_error is not None:
        if suffix not in MESH_SUFFIXES or kind != "height":
            raise ReliefError(f"--max-error: an adaptive mesh is written as .glb or .obj, not {output.name}")
        if not (math.isfinite(max_error) and max_error >= 0):
            raise ReliefError(f"--max-error: expected a distance in world units >= 0, got {max_error:g}")
    if kind != "height":
        check_writable(output)
        if flip_y or bits != 16:
            raise ReliefError("--flip-y and --bits apply to heightmap outputs, not to --map " + kind)
        return write_map(preset, output, kind)
    if suffix not in EXPORT_SUFFIXES:
        raise ReliefError(f"{output}: expected an output ending in {', '.join(EXPORT_SUFFIXES)}")
    check_writable(output)
    if suffix in MESH_SUFFIXES:
        if flip_y or bits != 16:
            raise ReliefError("--flip-y and --bits apply to heightmap outputs, not to meshes")
        if max_error is not None:
            world = scene_world(preset)
            mesh, bands, bound, full = adaptive_scene_mesh(world, preset, max_error)
            if say is not None:
                relaxed = bound > max(max_error, 1e-9) * 1.0000001
                note = f"{bound:.3g} (relaxed from {max_error:g}: the node limit)" if relaxed else f"{max_error:g}"
                say(f"{len(mesh.triangles):,} triangles within {note} world units of the heightmap; "
                    f"the full grid has {full:,} ({len(mesh.triangles) / full:.1%})")
        else:
            world = scene_world(preset, mesh=True)
            terrain = world.resource("scene").terrain
            mesh, bands = world.get(terrain, "mesh"), world.get(terrain, "materials")
        if suffix == ".glb":
            return [write_glb(output, mesh, bands, _vertex_colors(world, mesh, bands))]
        texture = _obj_drape(world)
        if texture is None and mesh.rows > 1:
            colors = _vertex_colors(world, mesh, bands)
            texture = obj_texture(mesh, np.asarray(bands["color"])[mesh.band] if colors is None else colors)
        return write_obj(output, mesh, bands, texture)
    return [save_heightmap(output, scene_heightmap(preset), bits=bits, flip_y=flip_y)]


TILE_FORMATS = ("r16", "raw", "png", "tif", "npy")


def export_tiles(preset: dict[str, Any], folder: str | Path, tile: int, fmt: str = "r16", *,
                 flip_y: bool = False) -> list[Path]:
    """Cut the preset's heightmap into a grid of ``tile`` x ``tile`` heightmaps that share their
    border samples (as Unity's and Unreal's terrain tiles do), named ``tile_x{X}_y{Y}.{fmt}``
    with x0_y0 at heightmap row 0 (with ``flip_y``, at the last row: each tile's rows reversed
    and the tiles numbered from that end, for engines whose origin is at the bottom). A
    memory-mapped source (a world, a .r16 or .npy) is read a tile at a time."""
    if fmt not in TILE_FORMATS:
        raise ReliefError(f"--format: expected one of {', '.join(TILE_FORMATS)}, got {fmt!r}")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ReliefError(f"{folder}: --tile writes a folder of tiles; this is a file")
    if folder.suffix.lower() in EXPORT_SUFFIXES:
        raise ReliefError(f"{folder}: --tile writes a folder of tiles; name a folder, e.g. tiles/")
    heights = scene_heightmap(preset)
    rows, cols = heights.shape
    cells = tile - 1
    if tile < 2 or (rows - 1) % cells or (cols - 1) % cells:
        fits = [n + 1 for n in range(1, min(rows, cols)) if (rows - 1) % n == 0 and (cols - 1) % n == 0]
        hint = ", ".join(str(n) for n in fits if n >= 33) or "none of 33 or more"
        raise ReliefError(f"--tile {tile}: a {cols}x{rows} map does not cut into tiles of {tile} sharing their "
                          f"borders (its side less one must be a multiple of {max(cells, 1)}); tile sizes that "
                          f"fit: {hint}")
    tiles_y, tiles_x = (rows - 1) // cells, (cols - 1) // cells
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReliefError(f"{folder}: cannot create the folder: {exc.strerror or exc}") from None
    written = []
    for ty in range(tiles_y):
        for tx in range(tiles_x):
            part = heights[ty * cells:ty * cells + tile, tx * cells:tx * cells + tile]
            name_y = tiles_y - 1 - ty if flip_y else ty
            written.append(save_heightmap(folder / f"tile_x{tx}_y{name_y}.{fmt}", part, flip_y=flip_y))
    return written

