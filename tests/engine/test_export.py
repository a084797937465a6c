"""relief export: meshes load in an independent reader, heightmaps in every format."""

import numpy as np
import pytest
import trimesh

from engine.app import scene_heightmap, scene_mesh
from engine.cli import main
from engine.export import quads
from engine.heightmaps import load_heightmap
from engine.sources import resolve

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
    colours = {tuple(np.round(m.visual.material.diffuse[:3])) for m in meshes}
    assert colours <= {tuple(float(c) for c in b["color"]) for b in bands}
    assert len(colours) >= 2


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
