"""render.shading: phong — the formula per pixel, checked against a slow reference that casts a
ray through every pixel centre, finds the mesh triangle it meets first, and evaluates the
DESIGN.md formula there in numpy from the interpolated normal and material."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule, render_frame, scene_heightmap
from relief.engine.sources import resolve

SMALL = ["terrain.size=17", "terrain.cell_size=8", "render.width=96", "render.height=72", "render.sky=false",
         "render.fog=0", "render.shadows=false", "materials.0.clear_depth=0"]
# A point light low over the middle of the map, and shiny bands, so that highlights fall
# between vertices (where Gouraud cannot show them) and L and V change across each triangle.
SHINY = ["light.type=point", "light.position=[64, 45, 64]", "materials.1.ks=0.6", "materials.2.ks=0.6",
         "materials.3.ks=0.6", "materials.2.shininess=24", "materials.3.shininess=24"]
ABOVE = ["camera.position=[64, 110, 170]", "camera.target=[64, 0, 60]"]
# Low over the ground: triangles under the camera cross the near plane and the guard band.
LOW = ["camera.position=[40, 24, 120]", "camera.target=[80, 10, 40]", "camera.near=2"]


def _render(overrides):
    world = build_world(resolve(None, overrides))
    core_schedule().run(world)
    return world


def _rays(world):
    """Each pixel centre's ray: the eye, unit directions (H, W, 3), and clip_from_world."""
    settings = world.resource("settings")
    cam = world.row("camera")
    clip_from_world = np.asarray(cam["clip_from_view"], np.float64) @ np.asarray(cam["view_from_world"], np.float64)
    inv = np.linalg.inv(clip_from_world)
    w, h = settings.width, settings.height
    x = (np.arange(w) + 0.5) / w * 2 - 1
    y = 1 - (np.arange(h) + 0.5) / h * 2
    ndc = np.stack(np.broadcast_arrays(x[None, :], y[:, None], np.ones((h, w)), np.ones((h, w))), axis=-1)
    far = ndc @ inv.T
    far = far[..., :3] / far[..., 3:]
    eye = np.asarray(cam["position"], np.float64)
    d = far - eye
    return eye, d / np.linalg.norm(d, axis=-1, keepdims=True), clip_from_world


def reference(world):
    """The picture a per-pixel shader must give: (H, W, 3) float colours, and the mask of
    pixels a ray meets the mesh in (beyond the near plane)."""
    terrain = world.single("terrain_shape")
    mesh = world.get(terrain, "mesh")
    band, band_color, kd, ks, shininess, _ambient_scale = world.resource("pixel_shading").materials
    light = world.row("light")
    eye, d, clip_from_world = _rays(world)
    near = float(world.row("camera")["near"])
    p = mesh.world_pos.astype(np.float64)
    tri = mesh.triangles
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    e1, e2 = b - a, c - a
    rays = d.reshape(-1, 3)
    # Möller–Trumbore, every ray against every triangle (a few hundred): (R, T)
    pv = np.cross(rays[:, None, :], e2[None, :, :])
    det = np.einsum("tk,rtk->rt", e1, pv)
    ok = np.abs(det) > 1e-12
    inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = eye[None, None, :] - a[None, :, :]
    u = np.einsum("rtk,rtk->rt", tv, pv) * inv_det
    qv = np.cross(tv, e1[None, :, :])
    v = np.einsum("rk,rtk->rt", rays, qv) * inv_det
    t = np.einsum("tk,rtk->rt", e2, qv) * inv_det
    hit_points = eye[None, None, :] + t[..., None] * rays[:, None, :]
    depth_w = hit_points @ clip_from_world[3, :3] + clip_from_world[3, 3]  # view distance w
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (depth_w >= near)
    t = np.where(hit, t, np.inf)
    k = np.argmin(t, axis=1)
    rows = np.arange(len(rays))
    covered = np.isfinite(t[rows, k])
    bu, bv = u[rows, k], v[rows, k]
    weights = np.stack([1 - bu - bv, bu, bv], axis=-1)[:, :, None]  # of the triangle's vertices 0, 1, 2
    corners = tri[k]
    point = (weights * p[corners]).sum(axis=1)
    n = (weights * mesh.normals[corners]).sum(axis=1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    m = band[corners]
    base = (weights * band_color[m]).sum(axis=1)
    kd_, ks_, sh_ = ((weights[..., 0] * arr[m]).sum(axis=1) for arr in (kd, ks, shininess))
    to_light = np.asarray(light["position"], np.float64) - point
    to_light /= np.linalg.norm(to_light, axis=-1, keepdims=True)
    to_eye = eye - point
    to_eye /= np.linalg.norm(to_eye, axis=-1, keepdims=True)
    half = to_light + to_eye
    half /= np.linalg.norm(half, axis=-1, keepdims=True)
    ndl = (n * to_light).sum(axis=-1)
    ndh = np.maximum((n * half).sum(axis=-1), 0.0)
    diffuse = kd_ * np.maximum(ndl, 0.0)
    specular = np.where(ndl > 0, ks_ * ndh ** sh_, 0.0)
    c = np.asarray(light["color"], np.float64) / 255.0
    ambient = float(light["ambient"])
    rgb = np.clip(base * (ambient + diffuse[:, None] * c) + 255.0 * specular[:, None] * c, 0, 255)
    shape = d.shape[:2]
    return rgb.reshape(*shape, 3), covered.reshape(shape)


def _agreement(frame, world):
    want, covered = reference(world)
    drawn = np.isfinite(world.resource("depth"))
    both = drawn & covered
    err = np.abs(frame.astype(np.float64) - want).max(axis=-1)[both]
    return (drawn != covered).mean(), (err > 1.5).mean(), both.mean()


@pytest.mark.parametrize("camera", [ABOVE, LOW], ids=["above", "low"])
def test_phong_matches_a_ray_cast_reference_and_gouraud_does_not(camera):
    world = _render([*SMALL, *SHINY, *camera, "render.shading=phong"])
    frame = world.resource("framebuffer").copy()
    silhouette, off, covered = _agreement(frame, world)
    assert covered > 0.3
    assert silhouette < 0.01  # pixels on the edge of the terrain may round either way
    assert off < 0.001, f"{off:.2%} of the pixels are more than 1.5 levels from the reference"
    # the same scene shaded per vertex is far from the per-pixel picture: the test can tell
    gouraud = render_frame(resolve(None, [*SMALL, *SHINY, *camera]))
    _, gouraud_off, _ = _agreement(gouraud, world)
    assert gouraud_off > 0.05


def test_the_low_camera_draws_triangles_through_the_clipper():
    world = _render([*SMALL, *SHINY, *LOW, "render.shading=phong"])
    buffers = world.resource("raster_buffers")
    assert (buffers.outcode & 16).any()  # OUT_NEAR: some vertices lie behind the near plane


def test_phong_equals_gouraud_where_the_light_is_the_same_at_every_vertex(tmp_path):
    # flat ground, a directional light, no specular: one colour everywhere, shaded either way
    np.save(tmp_path / "plane.npy", np.full((17, 17), 0.5, np.float32))
    flat = [*SMALL, f"terrain.heightmap={tmp_path / 'plane.npy'}", *ABOVE, *(f"materials.{i}.ks=0" for i in range(5))]
    phong = render_frame(resolve(None, [*flat, "render.shading=phong"]))
    gouraud = render_frame(resolve(None, flat))
    assert (phong != np.array([0, 0, 0])).any()
    assert np.abs(phong.astype(int) - gouraud.astype(int)).max() <= 1


@pytest.mark.parametrize("extra", [[], ["render.shadows=true", "render.shadow_filter=pcf3"],
                                   ["render.shadows=true", "render.shadow_method=map"],
                                   ["render.fog=3", "render.sky=true"]],
                         ids=["plain", "heightfield-shadows", "shadow-map", "haze"])
def test_on_the_default_scene_phong_is_gouraud_to_within_small_triangles(extra):
    # 257² at 128x96: triangles under a pixel, where per-pixel and per-vertex shading agree
    base = ["render.width=128", "render.height=96", *extra]
    phong = render_frame(resolve(None, [*base, "render.shading=phong"])).astype(int)
    gouraud = render_frame(resolve(None, base)).astype(int)
    diff = np.abs(phong - gouraud)
    assert diff.mean() < 1.0
    assert (diff.max(axis=-1) > 24).mean() < 0.01


def test_phong_draws_the_level_of_detail_mesh():
    base = ["terrain.size=513", "render.width=160", "render.height=120", "render.shading=phong"]
    world = _render([*base, "render.lod.max_error_px=1"])
    mesh = world.get(world.single("terrain_shape"), "mesh")
    assert len(mesh.triangles) < 2 * 512 * 512 // 4  # the frame's nodes, not the full grid
    full = render_frame(resolve(None, base)).astype(int)
    phong_off = np.abs(world.resource("framebuffer").astype(int) - full).mean()
    # as close to its full mesh as Gouraud's level of detail is to Gouraud's (a 160x120 frame
    # of a 513² map: coarse nodes), or closer
    gouraud = [b for b in base if b != "render.shading=phong"]
    gouraud_off = np.abs(render_frame(resolve(None, [*gouraud, "render.lod.max_error_px=1"])).astype(int)
                         - render_frame(resolve(None, gouraud)).astype(int)).mean()
    assert phong_off <= gouraud_off


def _lod_frames(base, monkeypatch):
    """The full mesh's Phong picture, and the level of detail's with per-pixel normals from the
    heightmap and with the coarse vertices' normals."""
    import relief.systems.shading as shading

    full = render_frame(resolve(None, [*base, "render.lod.max_error_px=0"])).astype(int)
    field = render_frame(resolve(None, [*base, "render.lod.max_error_px=1"])).astype(int)
    with monkeypatch.context() as m:
        m.setattr(shading, "_normal_field", lambda world, terrain: shading.NO_FIELD)
        vertex = render_frame(resolve(None, [*base, "render.lod.max_error_px=1"])).astype(int)
    return full, field, vertex


def test_under_the_level_of_detail_phong_takes_its_normals_from_the_full_heightmap(monkeypatch):
    # measured: 0.75 levels from the full mesh's picture against 1.04 with the vertex normals
    base = ["terrain.size=513", "terrain.max_height=80", "render.width=640", "render.height=480",
            "render.shading=phong"]
    full, field, vertex = _lod_frames(base, monkeypatch)
    near_full, near_vertex = np.abs(field - full).mean(), np.abs(vertex - full).mean()
    assert near_full < 0.85 * near_vertex, (near_full, near_vertex)


def test_per_pixel_normals_read_a_memory_mapped_16_bit_map(tmp_path, monkeypatch):
    h = scene_heightmap(resolve(None, ["terrain.size=257"]))
    (np.clip(h, 0, 1) * 65535).round().astype("<u2").tofile(tmp_path / "map.r16")
    base = [f"terrain.heightmap={tmp_path / 'map.r16'}", "terrain.max_height=40", "render.width=160",
            "render.height=120", "render.shading=phong"]
    full, field, vertex = _lod_frames(base, monkeypatch)
    assert np.abs(field - full).mean() < np.abs(vertex - full).mean()
