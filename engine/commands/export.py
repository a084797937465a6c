"""Exporting the terrain: heightmap files (see :mod:`engine.heightmaps`) and meshes.

Binary glTF 2.0 (``.glb``, its JSON made with pygltflib): indexed triangles with positions,
normals and vertex colours (the renderer's base colours, converted from sRGB to glTF's linear
values), one mesh, one rough non-metallic material; at most 4 GiB, as the format's 32-bit
lengths allow (an 8193² grid just fits).

The full grid is written a band of rows at a time (:class:`Grid`): an export holds the
heightmap and one band of its mesh, never the whole mesh.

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
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from relief.engine.app import scene_heightmap, scene_world
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write, check_writable
from relief.engine.heightmaps import SUFFIXES, save_heightmap
from relief.engine.preset import height_scale
from relief.systems.generation import mesh_settings
from relief.systems.generation.mesh import CHUNK, assign_bands, build_mesh, grid_triangles, surface_normals

MESH_SUFFIXES = (".obj", ".glb")
EXPORT_SUFFIXES = (*SUFFIXES, *MESH_SUFFIXES)


def quads(rows: int, cols: int, row0: int = 0, row1: int | None = None) -> np.ndarray:
    """(Q, 4) int64 vertex indices of the cells of rows ``row0`` to ``row1 - 1`` (all of them
    by default), counter-clockwise seen from above: (r, c), (r + 1, c), (r + 1, c + 1), (r, c + 1)."""
    r, c = np.meshgrid(np.arange(row0, rows - 1 if row1 is None else row1), np.arange(cols - 1), indexing="ij")
    a = (r * cols + c).ravel()
    return np.stack([a, a + cols, a + cols + 1, a + 1], axis=1)


GRID_BAND_ROWS = 16 * CHUNK
"""Vertex rows of the full grid an export builds at a time: whole rows of chunks, so that its
triangles come in the order the in-memory mesh has them (:func:`~relief.systems.generation.mesh.build_mesh`)."""


@dataclass
class GridPart:
    """Vertex rows ``v0`` to ``v1 - 1`` of a :class:`Grid`, and the triangles of its cell rows
    ``v0`` to ``min(v1, rows - 1) - 1`` (global vertex indices, int64)."""

    v0: int
    v1: int
    world_pos: np.ndarray
    normals: np.ndarray
    band: np.ndarray
    colors: np.ndarray | None  # (N, 3) sRGB values as the renderer colours them (None unless asked for)
    triangles: np.ndarray


class Grid:
    """The scene's full grid (what ``scene_world(preset, mesh=True)`` builds whole), a band of
    :data:`GRID_BAND_ROWS` rows at a time: an export of a big map holds one band of its mesh,
    never all of it (an 8193² grid is 67 M vertices, about 5 GB of mesh arrays). Each band is
    built by :func:`build_mesh` with a row of margin on either side, so its normals, bands and
    colours are the whole mesh's to the bit."""

    def __init__(self, world) -> None:
        terrain = world.resource("scene").terrain
        settings = mesh_settings(world, terrain)  # what the mesh system builds the whole grid with
        self.world = world
        self.heightmap = world.get(terrain, "heightmap")
        self.materials = world.get(terrain, "materials")
        self.up_to, self.detail, self.max_height, self.water = (settings.up_to, settings.detail, settings.max_height,
                                                                settings.water)
        self.spacing = settings.cell_size * self.detail
        h, w = self.heightmap.shape
        self.rows, self.cols = (h - 1) // self.detail + 1, (w - 1) // self.detail + 1
        if self.rows < 2 or self.cols < 2:
            raise ValueError(f"a {self.heightmap.shape} heightmap at detail {self.detail} has fewer than 2x2 vertices")

    @property
    def n_vertices(self) -> int:
        return self.rows * self.cols

    @property
    def n_triangles(self) -> int:
        return 2 * (self.rows - 1) * (self.cols - 1)

    def heights(self, v0: int, v1: int) -> np.ndarray:
        """The normalised heights of vertex rows ``v0`` to ``v1 - 1``, (v1 - v0, cols) float32."""
        d = self.detail
        return np.ascontiguousarray(self.heightmap[v0 * d:(v1 - 1) * d + 1:d, ::d], np.float32)

    def bounds(self) -> tuple[list[float], list[float]]:
        """The vertices' smallest and largest x, y, z (a pass over the heights only)."""
        lo, hi = np.inf, -np.inf
        for v0 in range(0, self.rows, GRID_BAND_ROWS):
            sub = self.heights(v0, min(v0 + GRID_BAND_ROWS, self.rows))
            lo, hi = min(lo, float(sub.min())), max(hi, float(sub.max()))
        if self.water is not None:  # the surface is drawn at the water where it is lower
            lo, hi = (max(v, float(np.float32(self.water))) for v in (lo, hi))
        # y = float32(h * max_height) as the mesh kernel computes it, which keeps the order of h
        y = [float(np.float32(np.float32(v) * self.max_height)) for v in (lo, hi)]
        x, z = float(np.float32((self.cols - 1) * self.spacing)), float(np.float32((self.rows - 1) * self.spacing))
        return [0.0, y[0], 0.0], [x, y[1], z]

    def part(self, v0: int, v1: int, colors: bool = False) -> GridPart:
        m0, m1 = max(v0 - 1, 0), min(v1 + 1, self.rows)  # a row of margin: the normals' neighbours
        local = build_mesh(self.heights(m0, m1), 1, self.spacing, self.max_height, self.up_to, self.water)
        cols = self.cols
        local.world_pos[:, 2] = np.repeat(np.arange(m0, m1, dtype=np.float64) * self.spacing, cols).astype(np.float32)
        keep = slice((v0 - m0) * cols, (v1 - m0) * cols)
        rgb = None
        if colors:  # the drape or the mixed bands, else each vertex's band colour
            rgb = _vertex_colors(self.world, local, self.materials)
            if rgb is None:
                rgb = np.asarray(self.materials["color"], np.float64)[local.band]
        c1 = min(v1, self.rows - 1)  # the band's cells end at the next band's first row
        if c1 > v0:
            n = c1 - v0 + 1
            start = (v0 - m0) * cols
            triangles = grid_triangles(n, cols, local.world_pos[start:start + n * cols]).astype(np.int64) + v0 * cols
        else:
            triangles = np.empty((0, 3), np.int64)
        return GridPart(v0, v1, local.world_pos[keep], local.normals[keep], local.band[keep],
                        None if rgb is None else rgb[keep], triangles)

    def parts(self, colors: bool = False):
        """Every band's :class:`GridPart`, top to bottom."""
        for v0 in range(0, self.rows, GRID_BAND_ROWS):
            yield self.part(v0, min(v0 + GRID_BAND_ROWS, self.rows), colors)

    # what write_obj reads
    def describe(self) -> str:
        return f"{self.rows} x {self.cols} vertices, {(self.rows - 1) * (self.cols - 1)} quads"

    def vertex_blocks(self):
        for part in self.parts():
            yield part.world_pos, part.normals

    def face_blocks(self, b: int):
        """The quads (0-based, (Q, 4) int64) of material band ``b``: the band of each cell's
        first vertex (r, c), in row order."""
        for v0 in range(0, self.rows - 1, GRID_BAND_ROWS):
            c1 = min(v0 + GRID_BAND_ROWS, self.rows - 1)
            cell_band = assign_bands(self.heights(v0, c1)[:, :-1], self.up_to).ravel()
            yield quads(self.rows, self.cols, v0, c1)[cell_band == b]


class MeshFaces:
    """An in-memory mesh (the adaptive export's) as :func:`write_obj` reads it: one block."""

    def __init__(self, mesh) -> None:
        self.mesh = mesh
        self.face_band = mesh.band[np.asarray(mesh.triangles[:, 0], np.int64)]

    def describe(self) -> str:
        return f"{self.mesh.cols} (adaptive) vertices, {len(self.mesh.triangles)} triangles"

    def vertex_blocks(self):
        yield self.mesh.world_pos, self.mesh.normals

    def face_blocks(self, b: int):
        yield np.asarray(self.mesh.triangles, np.int64)[self.face_band == b]


PALETTE_TEXELS = 4  # pixels a side of each band's square in an adaptive OBJ's palette texture


def write_obj(path: str | Path, source, bands: np.ndarray, texture: tuple | None = None) -> list[Path]:
    """Write ``source`` (a :class:`Grid`, written as quads a band of rows at a time, or
    :class:`MeshFaces`, an adaptive mesh's triangles) as OBJ with an MTL beside it and its
    colours in a PNG texture; returns the paths written.

    The colours go in a texture, not in the MTL's Kd, because tools read Kd differently
    (Blender as linear values, three.js as sRGB) while every one decodes a PNG texture as sRGB:
    so the OBJ looks like the GLB (whose vertex colours are linear by the glTF spec) everywhere.
    ``texture`` ((H, W, 3) uint8 sRGB image, its pixels per world unit along x and z) is written
    beside them as ``STEM_colors.png``, the texture of every band's material (``map_Kd``), each
    vertex's texture coordinate at the centre of the pixel it takes (a drape, or one pixel a
    vertex of the grid: see :func:`grid_texture`). Without one (an adaptive mesh), the texture is
    a palette ``STEM_bands.png`` of the bands' colours, each face's corners at its band's."""
    path = check_writable(path)
    mtl_path = path.with_suffix(".mtl")
    texture_path = path.with_name(f"{path.stem}_colors.png" if texture is not None else f"{path.stem}_bands.png")
    names = [f"{i}_{n}" for i, n in enumerate(bands["name"])]  # unique even if band names repeat
    if texture is None:
        n = len(bands)
        image = np.repeat(np.repeat(np.asarray(bands["color"], np.uint8)[None], PALETTE_TEXELS, 0), PALETTE_TEXELS, 1)
        palette = np.stack([(np.arange(n) + 0.5) / n, np.full(n, 0.5)], 1)
    else:
        image = texture[0]

    def write(f) -> None:
        text = io.TextIOWrapper(f, encoding="utf-8", newline="\n")
        text.write(f"# Relief terrain: {source.describe()}\n")
        text.write(f"mtllib {mtl_path.name}\n")
        for world_pos, _ in source.vertex_blocks():
            np.savetxt(text, world_pos, fmt="v %.6g %.6g %.6g")
        if texture is None:
            np.savetxt(text, palette, fmt="vt %.7f %.7f")
        else:
            for world_pos, _ in source.vertex_blocks():
                np.savetxt(text, texture_coordinates(world_pos, *texture), fmt="vt %.7f %.7f")
        for _, normals in source.vertex_blocks():
            np.savetxt(text, normals, fmt="vn %.6f %.6f %.6f")
        for b, name in enumerate(names):
            started = False
            for faces in source.face_blocks(b):
                if len(faces) == 0:
                    continue
                if not started:
                    text.write(f"g {name}\nusemtl {name}\n")
                    started = True
                corners = np.repeat(faces + 1, 3, axis=1)  # v/vt/vn, one-based
                if texture is None:
                    corners[:, 1::3] = b + 1  # every corner at the band's square of the palette
                np.savetxt(text, corners, fmt="f " + " ".join(["%d/%d/%d"] * faces.shape[1]))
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


def grid_texture(grid: Grid) -> tuple:
    """The grid's per-vertex colours (the renderer's mix, else the bands') as
    :func:`write_obj`'s texture: one sRGB pixel a vertex, image row r = grid row r (built a band
    at a time: 3 bytes a vertex is all it holds)."""
    image = np.empty((grid.rows, grid.cols, 3), np.uint8)
    for part in grid.parts(colors=True):
        image[part.v0:part.v1] = np.clip(np.rint(np.asarray(part.colors, np.float64)), 0, 255).astype(np.uint8).reshape(
            part.v1 - part.v0, grid.cols, 3)
    spacing = float(np.float32(grid.spacing))  # the vertices' spacing, as their float32 x has it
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


GLB_MAX_BYTES = 2**32 - 1  # a GLB's lengths are 32-bit


def _write_glb(path: Path, n: int, n_indices: int, lo: list[float], hi: list[float], blocks) -> Path:
    """Write a binary glTF 2.0 file of ``n`` vertices and ``n_indices`` indices, whose data
    ``blocks()`` yields in order as (positions, normals, linear colours, indices) pieces; each
    piece is written at its place in the file as it comes, so no more than one is held."""
    import pygltflib as g

    sizes = [12 * n, 12 * n, 12 * n, 4 * n_indices]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).tolist()
    views = [g.BufferView(buffer=0, byteOffset=offsets[k], byteLength=sizes[k],
                          target=g.ELEMENT_ARRAY_BUFFER if k == 3 else g.ARRAY_BUFFER) for k in range(4)]
    accessors = [
        g.Accessor(bufferView=0, componentType=g.FLOAT, count=n, type=g.VEC3, min=lo, max=hi),
        g.Accessor(bufferView=1, componentType=g.FLOAT, count=n, type=g.VEC3),
        g.Accessor(bufferView=2, componentType=g.FLOAT, count=n, type=g.VEC3),
        g.Accessor(bufferView=3, componentType=g.UNSIGNED_INT, count=n_indices, type=g.SCALAR),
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
    doc = gltf.gltf_to_json(separators=(",", ":"), indent=None).encode("utf-8")
    doc += b" " * (-len(doc) % 4)  # chunks are 4-byte aligned
    total = 12 + 8 + len(doc) + 8 + offsets[-1]  # every piece is a multiple of 4 bytes
    if total > GLB_MAX_BYTES:
        raise ReliefError(f"{path}: a GLB file holds at most 4 GiB, and this mesh ({n:,} vertices, {n_indices // 3:,} "
                          f"triangles) needs {total / 2**30:.1f} GiB: export an adaptive mesh (--max-error, in world "
                          "units) or set a coarser terrain.detail")

    def write(f) -> None:
        f.write(struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(doc), b"JSON") + doc
                + struct.pack("<I4s", offsets[-1], b"BIN\0"))
        base = f.tell()
        done_v = done_i = 0
        for positions, normals, colors, indices in blocks():
            for k, data, at in ((0, positions, done_v * 12), (1, normals, done_v * 12), (2, colors, done_v * 12),
                                (3, indices, done_i * 4)):
                f.seek(base + offsets[k] + at)
                f.write(np.ascontiguousarray(data, np.uint32 if k == 3 else np.float32).tobytes())
            done_v += len(positions)
            done_i += indices.size
        if (done_v, done_i) != (n, n_indices):
            raise AssertionError(f"GLB blocks gave {done_v} vertices and {done_i} indices, expected {n} and {n_indices}")
        f.seek(base + offsets[-1])

    return atomic_write(path, write)


def write_glb(path: str | Path, mesh, bands: np.ndarray, vertex_rgb: np.ndarray | None = None) -> Path:
    """Write an in-memory ``mesh`` (an adaptive one) as a binary glTF 2.0 file; ``vertex_rgb``
    ((N, 3) sRGB values: a draped colormap's, or the bands as the renderer mixes them) replaces
    the bands' colours."""
    path = check_writable(path)
    positions = np.ascontiguousarray(mesh.world_pos, np.float32)
    rgb = np.asarray(bands["color"], np.float64)[mesh.band] if vertex_rgb is None else vertex_rgb
    indices = np.ascontiguousarray(mesh.triangles, np.uint32).ravel()
    lo, hi = positions.min(axis=0).tolist(), positions.max(axis=0).tolist()
    return _write_glb(path, len(positions), len(indices), lo, hi,
                      lambda: iter([(positions, mesh.normals, _srgb_to_linear(rgb), indices)]))


def write_grid_glb(path: str | Path, grid: Grid) -> Path:
    """Write the full grid as a binary glTF 2.0 file a band of rows at a time, with the
    renderer's vertex colours (the drape, or the bands mixed by height and slope)."""
    path = check_writable(path)
    lo, hi = grid.bounds()

    def blocks():
        for part in grid.parts(colors=True):
            yield part.world_pos, part.normals, _srgb_to_linear(part.colors), part.triangles.ravel()

    return _write_glb(path, grid.n_vertices, 3 * grid.n_triangles, lo, hi, blocks)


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
            if suffix == ".glb":
                return [write_glb(output, mesh, bands, _vertex_colors(world, mesh, bands))]
            return write_obj(output, MeshFaces(mesh), bands, _obj_drape(world))
        world = scene_world(preset)  # the heightmap only: the grid is built a band at a time
        grid = Grid(world)
        if suffix == ".glb":
            return [write_grid_glb(output, grid)]
        return write_obj(output, grid, grid.materials, _obj_drape(world) or grid_texture(grid))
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

