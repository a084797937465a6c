"""terrain.colormap: a colour image draped over the terrain instead of the bands' colours, lit
by the same shading, on the full mesh and through the level of detail."""

import numpy as np
import pytest
from PIL import Image

from relief.engine.app import build_world, core_schedule, render_frame
from relief.engine.commands.cli import main
from relief.engine.scene import apply_preset
from relief.engine.sources import resolve
from relief.systems.shading import drape_colors

SMALL = ["terrain.size=65", "render.width=96", "render.height=72", "render.shadows=false", "render.sky=false",
         "render.fog=0"]


def test_each_vertex_takes_the_pixel_at_its_place():
    colormap = np.zeros((3, 5, 3), np.uint8)
    colormap[..., 0] = np.arange(5)[None, :] * 50  # red grows along x (columns)
    colormap[..., 2] = np.arange(3)[:, None] * 100  # blue along z (rows)
    # a 9x9 heightmap with cells of 2: x, z in [0, 16]; the 5x3 image is stretched over it
    pos = np.array([[0, 0, 0], [16, 0, 16], [8, 0, 8], [4, 0, 12]], np.float32)
    c = drape_colors(pos, 2.0, (9, 9), colormap)
    assert c.tolist() == [[0, 0, 0], [200, 0, 200], [100, 0, 100], [50, 0, 200]]


@pytest.mark.parametrize("extra", [[], ["render.lod.max_error_px=1"], ["render.shading=flat"]])
def test_a_drape_colours_the_terrain_and_switches_off_cleanly(tmp_path, extra):
    green = np.zeros((16, 16, 3), np.uint8)
    green[..., 1] = 180
    Image.fromarray(green).save(tmp_path / "green.png")
    plain = resolve(None, [*SMALL, *extra])
    draped = resolve(None, [*SMALL, *extra, f"terrain.colormap={tmp_path / 'green.png'}"])
    frame = render_frame(draped)
    sky = np.array(draped["render"]["background"])
    terrain = np.any(frame != sky, axis=2)
    assert terrain.mean() > 0.2
    px = frame[terrain].astype(int)
    assert (px[:, 1] >= px[:, 0]).all() and (px[:, 1] >= px[:, 2]).all()  # green everywhere, lit or not
    assert (px[:, 1] > 0).mean() > 0.9
    # live: the drape removed, the bands come back, as in a scene that never had it
    world = build_world(draped)
    schedule = core_schedule()
    schedule.run(world)
    apply_preset(world, plain, draped)
    schedule.run(world)
    assert np.array_equal(world.resource("framebuffer"), render_frame(plain))


def test_a_colormap_that_cannot_be_read_is_one_clear_error(tmp_path, capsys):
    (tmp_path / "bad.png").write_bytes(b"not an image")
    for name, said in (("missing.png", "cannot read colormap"), ("bad.png", "not an image file")):
        assert main(["render", "--set", f"terrain.colormap={tmp_path / name}", "-o", str(tmp_path / "x.png")]) == 2
        err = capsys.readouterr().err
        assert said in err and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


def test_a_preset_file_names_its_colormap_relative_to_itself(tmp_path):
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "c.png")
    (tmp_path / "p.yaml").write_text("terrain: {colormap: c.png}\n", encoding="utf-8")
    assert resolve(str(tmp_path / "p.yaml"))["terrain"]["colormap"] == str((tmp_path / "c.png").resolve())


def test_a_draped_terrain_exports_its_colours_to_glb(tmp_path, capsys):
    import pygltflib
    import trimesh

    red = np.zeros((8, 8, 3), np.uint8)
    red[..., 0] = 255
    Image.fromarray(red).save(tmp_path / "red.png")
    out = tmp_path / "t.glb"
    assert main(["export", "--set", "terrain.size=17", "--set", f"terrain.colormap={tmp_path / 'red.png'}",
                 "-o", str(out)]) == 0
    gltf = pygltflib.GLTF2().load(str(out))
    access = gltf.accessors[gltf.meshes[0].primitives[0].attributes.COLOR_0]
    view = gltf.bufferViews[access.bufferView]
    blob = gltf.binary_blob()
    colors = np.frombuffer(blob[view.byteOffset:view.byteOffset + view.byteLength], np.float32).reshape(-1, 3)
    assert len(colors) == 17 * 17 and np.allclose(colors, [1.0, 0.0, 0.0])  # linear red
    assert len(trimesh.load(out, force="mesh").faces) == 2 * 16 * 16


def test_a_draped_terrain_exports_to_obj_as_a_texture(tmp_path):
    """The OBJ's every vertex takes, through its texture coordinate, the pixel the renderer
    drapes on it; the .mtl names the texture, which trimesh reads back."""
    import trimesh

    rng = np.random.default_rng(3)
    colormap = rng.integers(0, 256, (5, 8, 3), dtype=np.uint8)  # another size than the map: stretched
    Image.fromarray(colormap).save(tmp_path / "c.png")
    out = tmp_path / "t.obj"
    assert main(["export", "--set", "terrain.size=17", "--set", "terrain.cell_size=2",
                 "--set", f"terrain.colormap={tmp_path / 'c.png'}", "-o", str(out)]) == 0
    texture = tmp_path / "t_colors.png"
    assert np.array_equal(np.asarray(Image.open(texture)), colormap)
    assert "map_Kd t_colors.png" in (tmp_path / "t.mtl").read_text()
    lines = out.read_text().splitlines()
    v = np.array([[float(x) for x in line.split()[1:]] for line in lines if line.startswith("v ")])
    vt = np.array([[float(x) for x in line.split()[1:]] for line in lines if line.startswith("vt ")])
    assert v.shape == (17 * 17, 3) and vt.shape == (17 * 17, 2)
    face = next(line for line in lines if line.startswith("f "))
    assert all(len(corner.split("/")) == 3 and corner.split("/")[0] == corner.split("/")[1] for corner in face.split()[1:])
    h, w = colormap.shape[:2]
    picked = colormap[np.floor((1.0 - vt[:, 1]) * h).astype(int), np.floor(vt[:, 0] * w).astype(int)]
    assert np.array_equal(picked.astype(np.float32), drape_colors(v.astype(np.float32), 2.0, (17, 17), colormap))
    loaded = trimesh.load(out, force="mesh")
    assert loaded.visual.kind == "texture" and loaded.visual.uv.shape[1] == 2
    assert loaded.visual.material.image is not None  # trimesh found and read the texture
