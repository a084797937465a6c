"""relief export: meshes load in an independent reader, heightmaps in every format."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from relief.engine.app import scene_heightmap, scene_mesh, scene_world
from relief.engine.commands.cli import main
from relief.engine.commands.export import quads
from relief.engine.heightmaps import load_heightmap
from relief.engine.sources import resolve
from relief.systems.shading import base_colors

SMALL = ["--set", "terrain.size=17"]


def test_quads_face_up():
    q = quads(3, 4)
    assert q.shape == (6, 4)
    x, z = np.meshgrid(np.arange(4.0), np.arange(3.0))
    pos = np.stack([x.ravel(), np.zeros(12), z.ravel()], axis=1)
    p = pos[q]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (n[:, 1] > 0).all()


def test_obj_loads_in_trimesh_with_materials_and_normals(tmp_path, capsys):
    out = tmp_path / "terrain.obj"
    assert main(["export", *SMALL, "-o", str(out)]) == 0
    assert (tmp_path / "terrain.mtl").exists()
    text = out.read_text()
    assert text.count("\nf ") == 16 * 16 and text.count("\nvn ") == 17 * 17
    scene = trimesh.load(out, group_material=True, process=False)
    meshes = list(scene.geometry.values()) if isinstance(scene, trimesh.Scene) else [scene]
    assert sum(len(m.faces) for m in meshes) == 2 * 16 * 16  # each quad read as two triangles
    mesh, bands = scene_mesh(resolve(None, ["terrain.size=17"]))  # what the CLI exported
    lo = np.min([m.vertices.min(axis=0) for m in meshes], axis=0)
    hi = np.max([m.vertices.max(axis=0) for m in meshes], axis=0)
    np.testing.assert_allclose(lo, mesh.world_pos.min(axis=0), atol=1e-4)
    np.testing.assert_allclose(hi, mesh.world_pos.max(axis=0), atol=1e-4)
    # the colours are in an sRGB texture (Kd white), one pixel a vertex: the GLB's colours
    assert all(tuple(m.visual.material.diffuse[:3]) == (255, 255, 255) for m in meshes)
    assert "map_Kd terrain_colors.png" in (tmp_path / "terrain.mtl").read_text()
    texture = np.asarray(Image.open(tmp_path / "terrain_colors.png"))
    world = scene_world(resolve(None, ["terrain.size=17"]), mesh=True)
    want = np.rint(base_colors(mesh, bands, float(world.get(world.resource("scene").terrain, "terrain_shape",
                                                                  "water_level"))))
    np.testing.assert_array_equal(texture.reshape(-1, 3), want)
    sampled = np.concatenate([m.visual.to_color().vertex_colors[:, :3] for m in meshes])  # trimesh reads the texture
    assert len(np.unique(sampled, axis=0)) > 10  # mixed bands, not a few flat colours


def test_an_obj_and_a_glb_carry_the_same_colours(tmp_path, capsys):
    """The GLB's vertex colours are linear (glTF); the OBJ's texture holds the same colours in
    sRGB, as every tool decodes a PNG texture (an MTL's Kd is linear to Blender, sRGB to
    three.js, so it carries none)."""
    import pygltflib

    assert main(["export", *SMALL, "-o", str(tmp_path / "t.obj")]) == 0
    assert main(["export", *SMALL, "-o", str(tmp_path / "t.glb")]) == 0
    gltf = pygltflib.GLTF2().load(str(tmp_path / "t.glb"))
    accessor = gltf.accessors[gltf.meshes[0].primitives[0].attributes.COLOR_0]
    view = gltf.bufferViews[accessor.bufferView]
    blob = gltf.binary_blob()
    linear = np.frombuffer(blob[view.byteOffset:view.byteOffset + view.byteLength], np.float32).reshape(-1, 3)
    srgb = np.where(linear <= 0.0031308, linear * 12.92, 1.055 * linear ** (1 / 2.4) - 0.055) * 255
    texture = np.asarray(Image.open(tmp_path / "t_colors.png")).reshape(-1, 3).astype(float)
    assert np.abs(texture - srgb).max() <= 0.51


def test_an_adaptive_obj_takes_its_colours_from_a_palette_of_the_bands(tmp_path, capsys):
    out = tmp_path / "a.obj"
    assert main(["export", "--set", "terrain.size=65", "-o", str(out), "--max-error", "2"]) == 0
    palette = np.asarray(Image.open(tmp_path / "a_bands.png"))
    bands = resolve(None)["materials"]
    assert palette.shape == (4, 4 * len(bands), 3)
    lines = out.read_text().splitlines()
    vt = np.array([[float(x) for x in line.split()[1:]] for line in lines if line.startswith("vt ")])
    group = None
    for line in lines:
        if line.startswith("usemtl "):
            group = int(line.split()[1].split("_")[0])
        elif line.startswith("f "):
            for corner in line.split()[1:]:
                u, v = vt[int(corner.split("/")[1]) - 1]
                picked = palette[int((1 - v) * palette.shape[0]), int(u * palette.shape[1])]
                assert tuple(picked) == tuple(bands[group]["color"])


@pytest.mark.parametrize("suffix", [".png", ".tif", ".r16", ".npy"])
def test_export_heightmaps(tmp_path, capsys, suffix):
    out = tmp_path / f"h{suffix}"
    assert main(["export", *SMALL, "-o", str(out)]) == 0
    want = scene_heightmap(resolve(None, ["terrain.size=17"]))
    got = load_heightmap(out)
    np.testing.assert_allclose(got, want, atol=0.5 / 65535 + 1e-7)


def test_export_errors(tmp_path, capsys):
    assert main(["export", *SMALL, "-o", str(tmp_path / "x.fbx")]) == 2
    assert "expected an output ending in" in capsys.readouterr().err
    assert main(["heightmap", *SMALL, "-o", str(tmp_path / "x.obj")]) == 2
    assert "meshes are written by `relief export`" in capsys.readouterr().err


def test_heightmap_formats_as_source(tmp_path, capsys):
    assert main(["export", *SMALL, "-o", str(tmp_path / "h.r16")]) == 0
    assert main(["render", str(tmp_path / "h.r16"), "--size", "32x24", "-o", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").exists()


HARD = ["materials.0.clear_depth=0", *(f"materials.{i}.{k}" for i in range(5) for k in ("blend=0", "max_slope_deg=90"))]


@pytest.mark.parametrize("hard", [True, False], ids=["hard-bands", "mixed-bands"])
def test_glb_loads_in_trimesh_with_normals_and_vertex_colours(tmp_path, capsys, hard):
    from relief.engine.app import build_world, core_schedule

    overrides = ["terrain.size=17", *(HARD if hard else [])]
    out = tmp_path / "terrain.glb"
    assert main(["export", *(a for k in overrides for a in ("--set", k)), "-o", str(out)]) == 0
    assert out.read_bytes()[:4] == b"glTF"
    scene = trimesh.load(out, process=False)
    (m,) = scene.geometry.values()
    mesh, bands = scene_mesh(resolve(None, overrides))
    assert m.vertices.shape == (17 * 17, 3) and len(m.faces) == 2 * 16 * 16
    # glTF is y-up like Relief: the same coordinates come back.
    np.testing.assert_allclose(m.vertices, mesh.world_pos, atol=1e-5)
    np.testing.assert_allclose(m.vertex_normals, mesh.normals, atol=1e-4)
    colors = np.asarray(m.visual.vertex_attributes["color"], np.float64)
    if hard:
        base = np.asarray(bands["color"], np.float64)[mesh.band]
    else:  # what the renderer shades: its ambient-only colour is the base colour times the ambient
        world = build_world(resolve(None, [*overrides, "render.fog=0", "light.ambient=0.5"]))
        core_schedule().run(world)
        base = world.get(world.resource("scene").terrain, "vertex_ambient").astype(np.float64) / 0.5
        assert np.abs(base - np.asarray(bands["color"], np.float64)[mesh.band]).max() > 20  # mixed, not banded
    base = base / 255.0
    linear = np.where(base <= 0.04045, base / 12.92, ((base + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(colors, linear, atol=1e-4)


def test_splat_map_weights_sum_to_255_and_follow_the_bands(tmp_path, capsys):
    from PIL import Image

    from relief.systems.generation.mesh import assign_bands

    # hard bands (the default ones blend and follow the slope: tests/systems/test_band_weights.py)
    hard = [f"materials.{i}.{k}" for i in range(5) for k in ("blend=0", "max_slope_deg=90")]
    out = tmp_path / "splat.png"
    assert main(["export", *SMALL, *(a for k in hard for a in ("--set", k)), "--map", "splat", "-o", str(out)]) == 0
    preset = resolve(None, ["terrain.size=17", *hard])
    n_bands = len(preset["materials"])
    files = [out] + [tmp_path / f"splat.{k}.png" for k in range(1, (n_bands + 3) // 4)]
    weights = np.concatenate([np.asarray(Image.open(f).convert("RGBA")).astype(int) for f in files], axis=-1)
    assert weights.shape[:2] == (17, 17)  # pixel for pixel with the heightmap
    assert (weights.sum(axis=-1) == 255).all()
    up_to = np.array([b["up_to"] for b in preset["materials"]], np.float32)
    assert np.array_equal(weights.argmax(axis=-1), assign_bands(scene_heightmap(preset), up_to))


def test_normal_map_decodes_to_the_surface_normals(tmp_path, capsys):
    from PIL import Image

    from relief.systems.generation.mesh import surface_normals

    out = tmp_path / "normal.png"
    assert main(["export", *SMALL, "--map", "normal", "-o", str(out)]) == 0
    rgb = np.asarray(Image.open(out)).astype(np.float64)
    assert rgb.shape == (17, 17, 3)
    t = rgb / 127.5 - 1.0
    preset = resolve(None, ["terrain.size=17"])
    n = surface_normals(scene_heightmap(preset), preset["terrain"]["cell_size"], preset["terrain"]["max_height"])
    np.testing.assert_allclose(t, np.stack([n[..., 0], -n[..., 2], n[..., 1]], axis=-1), atol=1.0 / 127)
    assert (t[..., 2] > 0).all()  # every normal points out of the surface


def test_maps_need_png(tmp_path, capsys):
    assert main(["export", *SMALL, "--map", "normal", "-o", str(tmp_path / "n.tif")]) == 2
    assert "writes PNG" in capsys.readouterr().err


def _accessor(gltf, index):
    accessor = gltf.accessors[index]
    view = gltf.bufferViews[accessor.bufferView]
    blob = gltf.binary_blob()
    dtype, width = (np.uint32, 1) if accessor.type == "SCALAR" else (np.float32, 3)
    return np.frombuffer(blob[view.byteOffset:view.byteOffset + view.byteLength], dtype).reshape(-1, width), accessor


class Rows:
    """A heightmap that lets itself be read only a few rows at a time."""

    def __init__(self, h, most):
        self.h, self.most, self.shape = h, most, h.shape

    def __getitem__(self, key):
        rows = key[0] if isinstance(key, tuple) else key
        assert isinstance(rows, slice) and len(range(*rows.indices(self.shape[0]))) <= self.most, key
        return self.h[key]


@pytest.mark.parametrize("detail", [1, 2])
def test_the_full_grid_is_exported_a_band_of_rows_at_a_time_with_the_whole_mesh_values(tmp_path, monkeypatch,
                                                                                     detail):
    """A big map's GLB and OBJ are built a band of chunk rows at a time (here 16 rows, so 65
    rows make five bands, the last one a single row; the heightmap refuses to be read more
    than a band and its two margin rows at once), and hold exactly what the in-memory mesh
    holds: positions, normals, the renderer's mixed colours, the triangles in their order."""
    import pygltflib

    import relief.engine.commands.export as ex
    from relief.systems.generation.mesh import CHUNK

    monkeypatch.setattr(ex, "GRID_BAND_ROWS", CHUNK)
    preset = resolve(None, ["terrain.size=65", f"terrain.detail={detail}", "terrain.water_level=0.4"])
    mesh, bands = scene_mesh(preset)
    world = scene_world(preset, mesh=True)
    colors = ex._vertex_colors(world, mesh, bands)
    assert colors is not None  # the default bands mix by height and slope

    grid = ex.Grid(scene_world(preset))
    grid.heightmap = Rows(grid.heightmap, (CHUNK + 1) * detail + 1)
    assert (grid.rows, grid.cols) == (mesh.rows, mesh.cols)
    ex.write_grid_glb(tmp_path / "t.glb", grid)
    gltf = pygltflib.GLTF2().load(str(tmp_path / "t.glb"))
    primitive = gltf.meshes[0].primitives[0]
    positions, accessor = _accessor(gltf, primitive.attributes.POSITION)
    np.testing.assert_array_equal(positions, mesh.world_pos)
    assert accessor.min == mesh.world_pos.min(axis=0).tolist() and accessor.max == mesh.world_pos.max(axis=0).tolist()
    np.testing.assert_array_equal(_accessor(gltf, primitive.attributes.NORMAL)[0], mesh.normals)
    np.testing.assert_array_equal(_accessor(gltf, primitive.attributes.COLOR_0)[0],
                                  ex._srgb_to_linear(colors).astype(np.float32))
    np.testing.assert_array_equal(_accessor(gltf, primitive.indices)[0].ravel(), mesh.triangles.ravel())
    (read,) = trimesh.load(tmp_path / "t.glb", process=False).geometry.values()  # an independent reader
    assert read.vertices.shape == mesh.world_pos.shape and len(read.faces) == len(mesh.triangles)

    ex.write_obj(tmp_path / "t.obj", grid, grid.materials, ex.grid_texture(grid))
    lines = (tmp_path / "t.obj").read_text().splitlines()
    v = np.array([[float(x) for x in s.split()[1:]] for s in lines if s.startswith("v ")])
    vn = np.array([[float(x) for x in s.split()[1:]] for s in lines if s.startswith("vn ")])
    np.testing.assert_allclose(v, mesh.world_pos, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(vn, mesh.normals, atol=1e-6)
    # faces: grouped by the band of each cell's first vertex, in row order within a group
    groups, faces = [], {}
    for s in lines:
        if s.startswith("usemtl "):
            groups.append(int(s.split()[1].split("_")[0]))
        elif s.startswith("f "):
            faces.setdefault(groups[-1], []).append([int(c.split("/")[0]) - 1 for c in s.split()[1:]])
    q = quads(mesh.rows, mesh.cols)
    cell_band = mesh.band[q[:, 0]]
    assert groups == sorted(set(cell_band.tolist()))
    for b in groups:
        np.testing.assert_array_equal(np.array(faces[b]), q[cell_band == b])
    texture = np.asarray(Image.open(tmp_path / "t_colors.png"))
    np.testing.assert_array_equal(texture.reshape(-1, 3), np.clip(np.rint(colors), 0, 255))


def test_a_glb_past_4_gib_is_refused_before_anything_is_written(tmp_path):
    import relief.engine.commands.export as ex
    from relief.engine.errors import ReliefError

    n = 120_000_000  # 36 bytes a vertex: 4.3 GB before the triangles

    def blocks():
        raise AssertionError("nothing may be built")

    with pytest.raises(ReliefError, match="at most 4 GiB.*--max-error"):
        ex._write_glb(tmp_path / "big.glb", n, 3 * n, [0.0] * 3, [1.0] * 3, blocks)
    assert list(tmp_path.iterdir()) == []
