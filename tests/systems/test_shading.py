"""Shading kernels against a numpy transcription of the DESIGN.md formula."""

import numpy as np
import pytest

from relief.engine.components import LIGHT_DIRECTIONAL, LIGHT_POINT
from relief.systems.atmosphere import NO_HAZE, haze_kernel
from relief.systems.generation.mesh import spans
from relief.systems.shading import flat_kernel, gouraud_kernel, light_vector


def unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def ref_shade(p, n, base, kd, ks, shin, to_light, eye, ambient, light_color=(1.0, 1.0, 1.0)):
    v = unit(eye - p)
    ndl = np.sum(n * to_light, axis=-1)
    h = unit(to_light + v)
    diffuse = kd * np.maximum(0, ndl)
    spec = np.where(ndl > 0, ks * np.maximum(0, np.sum(n * h, axis=-1)) ** shin, 0.0)
    c = np.asarray(light_color)
    return np.clip(base * (ambient + diffuse[:, None] * c) + 255 * spec[:, None] * c, 0, 255)


WHITE = np.ones(3, np.float32)


def gouraud(*args):
    """:func:`gouraud_kernel` with its scratch (4, N) rows and kept colours, computing all
    (args[1] is world_pos, (N, 3))."""
    n = len(args[1])
    gouraud_kernel(*args, np.full((4, n), np.nan, np.float32), np.full((n, 3), np.nan, np.float32), False)


ONES = np.ones(3, np.float32)  # no ambient occlusion


@pytest.fixture
def scene():
    rng = np.random.default_rng(11)
    n = 500
    pos = rng.uniform(-20, 20, (n, 3)).astype(np.float32)
    nrm = unit(rng.normal(size=(n, 3))).astype(np.float32)
    band = rng.integers(0, 3, n).astype(np.int32)
    color = np.array([[38, 84, 170], [70, 140, 60], [245, 245, 250]], np.float32)
    kd = np.array([0.7, 0.8, 0.9], np.float32)
    ks = np.array([0.6, 0.05, 0.3], np.float32)
    shin = np.array([64, 8, 32], np.float32)
    return pos, nrm, band, color, kd, ks, shin


@pytest.mark.parametrize("kind", [LIGHT_DIRECTIONAL, LIGHT_POINT])
def test_gouraud_matches_the_formula(scene, kind):
    pos, nrm, band, color, kd, ks, shin = scene
    eye = np.array([3.0, 40.0, -25.0])
    light = light_vector(kind, np.array([-0.6, -0.5, -0.4]), np.array([10.0, 50.0, 5.0]))
    out = np.empty((len(pos), 3), np.float32)
    out_ambient = np.empty_like(out)
    gouraud(spans(len(pos)), pos, nrm, band, color, kd, ks, shin, ONES, kind, light, WHITE, eye, 0.15, NO_HAZE, out, out_ambient)
    p = pos.astype(np.float64)
    to_light = np.broadcast_to(light, p.shape) if kind == LIGHT_DIRECTIONAL else unit(light - p)
    want = ref_shade(p, nrm.astype(np.float64), color[band], kd[band], ks[band], shin[band], to_light, eye, 0.15)
    np.testing.assert_allclose(out, want, atol=1e-3)
    # Surfaces turned away from the light get the ambient term only.
    away = np.sum(nrm * to_light, axis=-1) <= 0
    assert away.any()
    np.testing.assert_allclose(out[away], np.clip(color[band][away] * 0.15, 0, 255), atol=1e-3)
    np.testing.assert_allclose(out_ambient, np.clip(color[band] * 0.15, 0, 255), atol=1e-3)


def test_gouraud_in_uneven_spans_matches_one_span_and_leaves_the_rest(scene):
    """The span kernel indexes views from each span's start: spans that start anywhere give the
    one-span colours to the bit, and vertices outside every span keep what they held."""
    pos, nrm, band, color, kd, ks, shin = scene
    light = light_vector(LIGHT_DIRECTIONAL, np.array([-0.6, -0.5, -0.4]), np.zeros(3))
    eye = np.array([3.0, 40.0, -25.0])
    results = []
    for ranges in (spans(len(pos)), np.array([[3, 10], [10, 211], [250, 499]], np.int64)):
        out = np.full((len(pos), 3), -1.0, np.float32)
        out_ambient = np.full_like(out, -2.0)
        gouraud(ranges, pos, nrm, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, WHITE, eye, 0.15,
                NO_HAZE, out, out_ambient)
        results.append((out, out_ambient))
    (whole, whole_amb), (parts, parts_amb) = results
    inside = np.zeros(len(pos), bool)
    inside[3:211] = inside[250:499] = True
    np.testing.assert_array_equal(parts[inside], whole[inside])
    np.testing.assert_array_equal(parts_amb[inside], whole_amb[inside])
    assert (parts[~inside] == -1.0).all() and (parts_amb[~inside] == -2.0).all()


@pytest.mark.parametrize("hazy", [False, True])
def test_gouraud_reusing_its_kept_colours_for_a_new_eye_gives_the_colours_it_would_compute(scene, hazy):
    """A frame whose light and materials are the last one's (the camera moved) reuses the kept
    lit colours without the highlight and the materials' shininess and ks: the same colours to
    the bit as computing everything for the new eye; with the haze, the ambient-only colours
    are faded afresh (not twice)."""
    pos, nrm, band, color, kd, ks, shin = scene
    n = len(pos)
    light = light_vector(LIGHT_DIRECTIONAL, np.array([-0.6, -0.5, -0.4]), None)
    air = (1.0 / 30.0, np.array([200.0, 210.0, 220.0], np.float32), np.array([0.6, 0.5, 0.4]) / np.sqrt(0.77),
           np.array([255.0, 240.0, 200.0], np.float32), True) if hazy else NO_HAZE
    rows, diffuse = np.full((4, n), np.nan, np.float32), np.full((n, 3), np.nan, np.float32)
    out, out_ambient = np.zeros((n, 3), np.float32), np.zeros((n, 3), np.float32)
    args = (spans(n), pos, nrm, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, WHITE)
    gouraud_kernel(*args, np.array([3.0, 40.0, -25.0]), 0.15, air, out, out_ambient, rows, diffuse, False)
    for eye in (np.array([-8.0, 30.0, 12.0]), np.array([25.0, 5.0, 25.0])):
        gouraud_kernel(*args, eye, 0.15, air, out, out_ambient, rows, diffuse, True)
        want, want_ambient = np.zeros_like(out), np.zeros_like(out)
        gouraud(*args, eye, 0.15, air, want, want_ambient)
        np.testing.assert_array_equal(out, want)
        np.testing.assert_array_equal(out_ambient, want_ambient)
    assert np.abs(want - gouraud_first(args, air)).max() > 1.0  # the highlight (and haze) moved


def gouraud_first(args, air):
    out, out_ambient = np.zeros((len(args[1]), 3), np.float32), np.zeros((len(args[1]), 3), np.float32)
    gouraud(*args, np.array([3.0, 40.0, -25.0]), 0.15, air, out, out_ambient)
    return out


def test_the_shading_reuses_its_kept_colours_only_while_light_materials_and_mesh_stand(monkeypatch):
    """Frame after frame, every call that reuses the kept colours gives what computing them all
    with the same arguments gives, and the kernel reuses them exactly on the frames where only
    the camera moved."""
    import relief.systems.shading as shading
    from relief.engine.app import build_world, core_schedule
    from relief.engine.preset import apply_overrides
    from relief.engine.sources import resolve

    calls = []
    kernel = shading.gouraud_kernel

    def spy(*a):
        *head, out, out_ambient, rows, diffuse, reuse = a
        want, want_ambient = out.copy(), out_ambient.copy()
        kernel(*head, want, want_ambient, np.full_like(rows, np.nan), np.full_like(diffuse, np.nan), False)
        kernel(*a)
        np.testing.assert_array_equal(out, want)
        np.testing.assert_array_equal(out_ambient, want_ambient)
        calls.append(bool(reuse))

    monkeypatch.setattr(shading, "gouraud_kernel", spy)
    world = build_world(apply_overrides(resolve(None, [], (64, 48)), ["terrain.size=33", "render.fog=0.8"], "t"))
    schedule = core_schedule()
    schedule.run(world)
    cam, lt = world.resource("scene").camera, world.resource("scene").light
    terrain = world.resource("scene").terrain
    for step in ("camera", "camera", "light", "camera", "materials", "camera"):
        if step == "camera":
            world.set(cam, "camera", "position", world.get(cam, "camera", "position") + np.array([1.5, 0.5, -1.0]))
        elif step == "light":
            world.set(lt, "light", "direction", [0.3, -1.0, 0.4])
        else:
            bands = world.get(terrain, "materials")
            bands["kd"] = bands["kd"] * np.float32(0.8)
            world.mark_changed("materials")
        schedule.run(world)
    assert calls == [False, True, True, False, True, False, True]  # the first frame computes all


@pytest.mark.parametrize("glow", [False, True])
def test_gouraud_fades_into_the_haze_as_the_haze_pass_does(scene, glow):
    # the haze is applied in the lighting's own pass: exactly what lighting, then the haze's
    # pass over the same vertices, gives (and only in the ranges asked for)
    pos, nrm, band, color, kd, ks, shin = scene
    eye = np.array([3.0, 40.0, -25.0])
    light = light_vector(LIGHT_DIRECTIONAL, np.array([-0.6, -0.5, -0.4]), None)
    air = (1.0 / 30.0, np.array([200.0, 210.0, 220.0], np.float32), np.array([0.6, 0.5, 0.4]) / np.sqrt(0.77),
           np.array([255.0, 240.0, 200.0], np.float32), glow)
    ranges = np.array([[0, len(pos) // 2]], np.int64)
    want, want_ambient = np.zeros((len(pos), 3), np.float32), np.zeros((len(pos), 3), np.float32)
    gouraud(ranges, pos, nrm, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, WHITE, eye, 0.15, NO_HAZE,
                   want, want_ambient)
    before = want.copy()
    haze_kernel(ranges, pos, eye, *air, want, want_ambient, np.empty((2, len(pos)), np.float32))
    assert np.abs(want - before)[: len(pos) // 2].max() > 1.0  # the haze moved them
    got, got_ambient = np.zeros_like(want), np.zeros_like(want)
    gouraud(ranges, pos, nrm, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, WHITE, eye, 0.15, air,
                   got, got_ambient)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_ambient, want_ambient)
    assert not got[len(pos) // 2:].any()  # outside the ranges: untouched


def test_the_ambient_scale_of_a_band_scales_its_ambient_term_only(scene):
    # the ambient occlusion reaches the formula as a per-band (per-vertex) scale of the ambient
    pos, nrm, band, color, kd, ks, shin = scene
    eye = np.array([3.0, 40.0, -25.0])
    light = light_vector(LIGHT_DIRECTIONAL, np.array([-0.6, -0.5, -0.4]), None)
    scale = np.array([1.0, 0.5, 0.25], np.float32)
    out, out_ambient = np.empty((len(pos), 3), np.float32), np.empty((len(pos), 3), np.float32)
    gouraud(spans(len(pos)), pos, nrm, band, color, kd, ks, shin, scale, LIGHT_DIRECTIONAL, light, WHITE, eye, 0.15, NO_HAZE, out,
                   out_ambient)
    np.testing.assert_allclose(out_ambient, color[band] * 0.15 * scale[band][:, None], atol=1e-3)
    full = np.empty_like(out)
    gouraud(spans(len(pos)), pos, nrm, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, WHITE, eye, 0.15, NO_HAZE, full,
                   np.empty_like(out))
    lit = full < 255  # where nothing clamps, only the ambient part moved
    np.testing.assert_allclose((full - out)[lit], (color[band] * 0.15 * (1 - scale[band])[:, None])[lit], atol=1e-3)


def test_light_colour_scales_diffuse_and_specular_only(scene):
    pos, nrm, band, color, kd, ks, shin = scene
    eye = np.array([3.0, 40.0, -25.0])
    light = light_vector(LIGHT_DIRECTIONAL, np.array([-0.6, -0.5, -0.4]), None)
    warm = np.array([1.0, 0.6, 0.3], np.float32)
    out = np.empty((len(pos), 3), np.float32)
    out_ambient = np.empty_like(out)
    gouraud(spans(len(pos)), pos, nrm, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, warm, eye, 0.15, NO_HAZE, out,
                   out_ambient)
    want = ref_shade(pos.astype(np.float64), nrm.astype(np.float64), color[band], kd[band], ks[band], shin[band],
                     np.broadcast_to(light, pos.shape), eye, 0.15, warm)
    np.testing.assert_allclose(out, want, atol=1e-3)


def test_flat_uses_face_normal_centroid_and_first_vertex_material(scene):
    pos, _, band, color, kd, ks, shin = scene
    tris = np.arange(len(pos) - len(pos) % 3, dtype=np.int32).reshape(-1, 3)
    eye = np.array([0.0, 30.0, 30.0])
    light = light_vector(LIGHT_DIRECTIONAL, np.array([0.2, -1.0, 0.1]), None)
    out = np.empty((len(tris), 3), np.float32)
    flat_kernel(pos, tris, band, color, kd, ks, shin, ONES, LIGHT_DIRECTIONAL, light, WHITE, eye, 0.2, out,
                np.empty_like(out))
    p = pos.astype(np.float64)[tris]
    n = unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))
    m = band[tris[:, 0]]
    want = ref_shade(p.mean(axis=1), n, color[m], kd[m], ks[m], shin[m], np.broadcast_to(light, n.shape), eye, 0.2)
    np.testing.assert_allclose(out, want, atol=1e-3)


def test_light_vector_points_towards_a_directional_light():
    np.testing.assert_allclose(light_vector(LIGHT_DIRECTIONAL, np.array([0, -2.0, 0]), None), [0, 1, 0])
    np.testing.assert_allclose(light_vector(LIGHT_POINT, None, np.array([1, 2, 3.0])), [1, 2, 3])


def test_shallow_water_shows_its_bed(tmp_path):
    from relief.engine.app import build_world, core_schedule
    from relief.engine.heightmaps import save_heightmap
    from relief.engine.preset import apply_overrides
    from relief.engine.sources import resolve

    ramp = np.tile(np.linspace(0.0, 1.0, 101, dtype=np.float32), (9, 1))  # from the lake's floor up to the peaks
    save_heightmap(tmp_path / "ramp.png", ramp, bits=16)
    world = build_world(apply_overrides(resolve("default"), [
        f"terrain.heightmap={tmp_path / 'ramp.png'}", "render.width=32", "render.height=24", "render.fog=0",
        "light.ambient=0.5", *(f"materials.{i}.{k}" for i in range(5) for k in ("blend=0", "max_slope_deg=90"))],
        "test"))
    core_schedule().run(world)
    terrain = world.resource("scene").terrain
    mesh, bands = world.get(terrain, "mesh"), world.get(terrain, "materials")
    base = world.get(terrain, "vertex_ambient") / np.float32(0.5)  # the ambient-only colour is base * ambient
    water, sand = bands["color"][0], bands["color"][1]  # the default bands: water (marked), then sand
    level, clear = 0.30, float(bands["clear_depth"][0])
    depth = level - mesh.heights
    deep, shallow, land = depth >= clear, (depth > 0) & (depth < clear), mesh.band > 0
    assert deep.any() and shallow.any() and land.any()
    np.testing.assert_allclose(base[deep], np.broadcast_to(water, base[deep].shape), atol=0.02)
    f = (depth[shallow] / clear)[:, None]
    np.testing.assert_allclose(base[shallow], sand + f * (water - sand), atol=0.02)
    np.testing.assert_allclose(base[land], bands["color"][mesh.band[land]], atol=0.02)


def test_the_water_tint_follows_the_level_of_detail_mesh_frame_after_frame():
    from relief.engine.app import build_world, core_schedule
    from relief.engine.preset import apply_overrides
    from relief.engine.sources import resolve

    world = build_world(apply_overrides(resolve("default"), ["terrain.size=513", "render.lod.max_error_px=1",
                                                             "render.width=64", "render.height=48"], "test"))
    schedule = core_schedule()
    schedule.run(world)
    cam = world.resource("scene").camera
    terrain = world.resource("scene").terrain
    for _ in range(3):  # the camera moves: new nodes, a new mesh, its tint built again
        world.set(cam, "camera", "position", world.get(cam, "camera", "position") + np.array([0.0, -40.0, -60.0]))
        schedule.run(world)
        assert len(world.get(terrain, "vertex_colors")) == world.get(terrain, "mesh").n_vertices
