"""Level of detail: the error pyramid and the selection against slow references, the frame mesh,
no cracks from any camera, and fidelity to the full mesh."""

import math

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.sources import resolve
from relief.engine.transform import frustum_planes, look_at, perspective
from relief.systems.generation.mesh import surface_normals
from relief.systems.lod import build_lod, frame_mesh, select
from relief.systems.lod.kernels import NODE, NODE_TRIANGLES, NODE_VERTICES


def rough(n, seed=0):
    rng = np.random.default_rng(seed)
    h = np.cumsum(np.cumsum(rng.normal(size=(n, n)), 0), 1)
    h = (h - h.min()) / (h.max() - h.min())
    return h.astype(np.float32)


def smooth(n, seed=0):
    """Rolling hills: most of the map's nodes draw coarse within a pixel."""
    rng = np.random.default_rng(seed)
    r, c = np.mgrid[0:n, 0:n].astype(np.float64)
    y = 0.5 + 0.2 * np.sin(c / 23 + rng.uniform(0, 6)) * np.cos(r / 17) + 0.04 * np.sin(c / 5.3 + r / 7.1)
    return y.astype(np.float32)


def drawn_error(h, level, i, j, max_height):
    """Slow reference: the largest |sample - node surface| under node (level, i, j)."""
    rows, cols = h.shape
    s = 1 << level
    r0, c0 = i * NODE * s, j * NODE * s
    worst = 0.0
    for r in range(r0, min(r0 + NODE * s, rows - 1) + 1):
        for c in range(c0, min(c0 + NODE * s, cols - 1) + 1):
            ra = min(r0 + (min((r - r0) // s, NODE - 1)) * s, rows - 1)
            ca = min(c0 + (min((c - c0) // s, NODE - 1)) * s, cols - 1)
            rb, cb = min(ra + s, rows - 1), min(ca + s, cols - 1)
            v = (r - ra) / (rb - ra) if rb > ra else 0.0
            u = (c - ca) / (cb - ca) if cb > ca else 0.0
            h00, h01, h10, h11 = (float(h[ra, ca]), float(h[ra, cb]), float(h[rb, ca]), float(h[rb, cb]))
            surface = h00 + u * (h01 - h00) + v * (h11 - h01) if u >= v else h00 + v * (h10 - h00) + u * (h11 - h10)
            worst = max(worst, abs(float(h[r, c]) - surface))
    return worst * max_height


def test_node_errors_match_a_slow_reference_and_grow_with_the_level():
    h = rough(75)  # 74 cells: a ragged last node on both axes
    lod = build_lod(h, 1.0, 10.0, 1.0, None, np.array([1.0], np.float32))
    assert lod.top == 3 and lod.dims.tolist() == [[5, 5], [3, 3], [2, 2], [1, 1]]
    for level in range(lod.top + 1):
        ny, nx = lod.dims[level]
        err = lod.err[lod.offsets[level]:lod.offsets[level + 1]].reshape(ny, nx)
        for i in range(ny):
            for j in range(nx):
                exact = drawn_error(h, level, i, j, 10.0)
                assert err[i, j] >= exact - 1e-4  # monotone: at least its own error ...
                if level == 0:
                    assert err[i, j] == pytest.approx(0.0, abs=1e-5)  # full resolution draws every sample
                else:
                    children = [lod.err[lod.offsets[level - 1] + y * lod.dims[level - 1][1] + x]
                                for y in (2 * i, 2 * i + 1) for x in (2 * j, 2 * j + 1)
                                if y < lod.dims[level - 1][0] and x < lod.dims[level - 1][1]]
                    assert err[i, j] == pytest.approx(max(exact, *children), abs=1e-4)  # ... and no more


@pytest.mark.parametrize("exact_levels", [None, 0])
@pytest.mark.parametrize("water", [0.4, 0.5, 0.6])
def test_node_errors_bound_the_surface_drawn_under_water(water, exact_levels, monkeypatch):
    """The mesh draws max(height, water) at every vertex: a node's error must bound its drawn,
    flattened surface against the flattened samples, which near a shore can stand further
    apart than the raw ones (a vertex lifted to the plane drags the cell up over a sample on
    the shore)."""
    import relief.systems.lod as lod_module

    if exact_levels is not None:  # every level through the cheaper bound (shore cells only)
        monkeypatch.setattr(lod_module, "SHORE_EXACT_LEVELS", exact_levels)
    exact_up_to = lod_module.SHORE_EXACT_LEVELS
    h = smooth(129, 3)
    raw = build_lod(h, 1.0, 10.0, 1.0, None, np.array([1.0], np.float32))
    lod = build_lod(h, 1.0, 10.0, 1.0, water, np.array([1.0], np.float32))
    flat = np.maximum(h, np.float32(water))
    raised = 0
    for level in range(1, lod.top + 1):
        ny, nx = lod.dims[level]
        k = slice(lod.offsets[level], lod.offsets[level + 1])
        err, raw_err = lod.err[k].reshape(ny, nx), raw.err[k].reshape(ny, nx)
        under = (raw.hi[k] <= water * 10.0).reshape(ny, nx)
        assert (err[under] == 0).all()  # drawn as the plane, as the truth is there
        for i in range(ny):
            for j in range(nx):
                exact = drawn_error(flat, level, i, j, 10.0)
                assert err[i, j] >= exact - 1e-4, (level, i, j)
                if level <= exact_up_to:  # ... and exactly, as the raw ones are (monotone)
                    children = [] if level == 0 else [
                        lod.err[lod.offsets[level - 1] + y * lod.dims[level - 1][1] + x]
                        for y in (2 * i, 2 * i + 1) for x in (2 * j, 2 * j + 1)
                        if y < lod.dims[level - 1][0] and x < lod.dims[level - 1][1]]
                    assert err[i, j] == pytest.approx(max(exact, *children), abs=1e-4), (level, i, j)
                raised += err[i, j] > raw_err[i, j]
    assert raised > 0  # the raw errors alone fall short here: the test sees the shores


def reference_select(lod, eye, planes, k_factor, tau, spacing=math.inf):
    """Slow reference: the same rule, recursively in Python."""
    rows, cols = lod.shape
    out = []

    def visit(level, i, j):
        if i >= lod.dims[level][0] or j >= lod.dims[level][1]:
            return
        k = lod.offsets[level] + i * lod.dims[level][1] + j
        span = NODE << level
        box_lo = np.array([j * span, lod.lo[k] - lod.skirt[level], i * span], float)
        box_hi = np.array([min(j * span + span, cols - 1), lod.hi[k], min(i * span + span, rows - 1)], float)
        box_lo[[0, 2]] *= lod.cell_size
        box_hi[[0, 2]] *= lod.cell_size
        corner = np.where(planes[:, :3] >= 0, box_hi, box_lo)
        if ((corner * planes[:, :3]).sum(1) + planes[:, 3] < 0).any():
            return
        d = float(np.linalg.norm(np.maximum(np.maximum(box_lo - eye, 0.0), eye - box_hi)))
        if level == 0 or (d > 0 and k_factor * lod.err[k] <= tau * d
                          and k_factor * lod.cell_size * 2 ** level <= spacing * d):
            out.append((level, i, j))
            return
        for a in (0, 1):
            for b in (0, 1):
                visit(level - 1, 2 * i + a, 2 * j + b)

    for i in range(lod.dims[lod.top][0]):
        for j in range(lod.dims[lod.top][1]):
            visit(lod.top, i, j)
    return sorted(out)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("spacing", [math.inf, 4.0])
def test_selection_matches_a_brute_force_reference(seed, spacing):
    rng = np.random.default_rng(seed)
    h = rough(257, seed)
    lod = build_lod(h, 1.0, 60.0, 1.0, None, np.array([0.5, 1.0], np.float32))
    eye = np.array([rng.uniform(-50, 300), rng.uniform(5, 150), rng.uniform(-50, 300)])
    target = np.array([rng.uniform(0, 256), 20.0, rng.uniform(0, 256)])
    clip_from_world = perspective(60.0, 4 / 3, 0.5, 5000.0) @ look_at(eye, target, (0, 1, 0))
    tau = rng.choice([0.5, 1.0, 4.0])
    nodes = select(lod, eye, clip_from_world, 60.0, 600, tau, spacing * tau)
    k_factor = 600 / (2 * math.tan(math.radians(30)))
    want = reference_select(lod, eye, frustum_planes(clip_from_world), k_factor, tau, spacing * tau)
    assert sorted(map(tuple, nodes.tolist())) == want


def _drawn_heights(lod, level, i, j):
    """The node's drawn surface (normalised heights) and the true samples under it, at every
    full-resolution sample it covers: its grid of stride 2^level, the full mesh's diagonal."""
    rows, cols = lod.shape
    s = 1 << level
    r0, c0 = i * NODE * s, j * NODE * s
    r = np.arange(r0, min(r0 + NODE * s, rows - 1) + 1)
    c = np.arange(c0, min(c0 + NODE * s, cols - 1) + 1)
    rr, cc = np.meshgrid(r, c, indexing="ij")

    def vertex(a, b):  # the node's vertex (clamped to the map's last row and column)
        return lod.samples[np.minimum(a, rows - 1), np.minimum(b, cols - 1)].astype(np.float64)

    gr, gc = (rr - r0) // s, (cc - c0) // s
    gr, gc = np.minimum(gr, NODE - 1), np.minimum(gc, NODE - 1)
    ar, ac = r0 + gr * s, c0 + gc * s
    br, bc = np.minimum(ar + s, rows - 1), np.minimum(ac + s, cols - 1)
    fv = np.where(br > ar, (rr - ar) / np.maximum(br - ar, 1), 0.0)
    fu = np.where(bc > ac, (cc - ac) / np.maximum(bc - ac, 1), 0.0)
    y00, y01, y10, y11 = vertex(ar, ac), vertex(ar, bc), vertex(br, ac), vertex(br, bc)
    upper = (1 - fu) * y00 + (fu - fv) * y01 + fv * y11
    lower = (1 - fv) * y00 + (fv - fu) * y10 + fu * y11
    drawn = np.where(fu >= fv, upper, lower)
    return rr, cc, drawn, lod.samples[rr, cc].astype(np.float64)


@pytest.mark.parametrize("seed", range(4))
def test_the_drawn_surface_stands_within_the_bound_on_screen(seed):
    """Every full-resolution sample of every selected node, projected with its drawn height and
    its true one: the two points at most about ``tau`` pixels apart on screen. The bound is
    K e / d at the view's axis; off the axis a point's depth is shorter than its distance, by up
    to the cosine of half the view's diagonal (1.39x here), and the test allows that."""
    rng = np.random.default_rng(seed)
    max_height = 50.0
    lod = build_lod(smooth(513, seed), 1.0, max_height, 1.0, None, np.array([0.5, 1.0], np.float32))
    width, height, fov = 800, 600, 60.0
    eye = np.array([rng.uniform(0, 256), rng.uniform(40, 160), rng.uniform(-80, 0)])
    target = np.array([rng.uniform(64, 192), 10.0, rng.uniform(96, 224)])
    clip_from_world = perspective(fov, width / height, 0.5, 5000.0) @ look_at(eye, target, (0, 1, 0))
    tau = 1.0
    nodes = select(lod, eye, clip_from_world, fov, height, tau)  # the error alone (no spacing bound)
    coarse = nodes[nodes[:, 0] > 0]
    assert len(coarse) > 40
    worst = 0.0
    for level, i, j in coarse:
        rr, cc, drawn, true = _drawn_heights(lod, int(level), int(i), int(j))
        pts = []
        for y in (drawn, true):
            p = np.stack([cc.ravel() * lod.cell_size, y.ravel() * max_height, rr.ravel() * lod.cell_size,
                          np.ones(rr.size)], 1) @ clip_from_world.T
            pts.append(p)
        w = np.minimum(pts[0][:, 3], pts[1][:, 3])
        seen = w > 0.5
        if not seen.any():
            continue
        screen = [np.stack([p[seen, 0] / p[seen, 3] * width / 2, p[seen, 1] / p[seen, 3] * height / 2], 1) for p in pts]
        worst = max(worst, float(np.linalg.norm(screen[0] - screen[1], axis=1).max()))
    half_diagonal = math.atan(math.tan(math.radians(fov / 2)) * math.hypot(1.0, width / height))
    assert 0.2 * tau < worst <= tau / math.cos(half_diagonal), worst


def test_flat_ground_stays_coarse_and_rough_ground_refines():
    flat = np.full((513, 513), 0.25, np.float32)
    lod = build_lod(flat, 1.0, 50.0, 1.0, None, np.array([1.0], np.float32))
    eye = np.array([256.0, 20.0, -5.0])
    clip_from_world = perspective(60.0, 4 / 3, 0.5, 5000.0) @ look_at(eye, (256, 0, 256), (0, 1, 0))
    nodes = select(lod, eye, clip_from_world, 60.0, 600, 1.0)
    assert set(nodes[:, 0].tolist()) == {lod.top}  # one node for a flat map, even right under the eye
    lod = build_lod(rough(513), 1.0, 50.0, 1.0, None, np.array([1.0], np.float32))
    nodes = select(lod, eye, clip_from_world, 60.0, 600, 1.0)
    assert nodes[:, 0].min() == 0 and len(nodes) > 20  # rough ground near the eye at full resolution


def test_the_frame_mesh_takes_samples_normals_and_bands_from_the_full_heightmap():
    h = rough(129)
    up_to = np.array([0.3, 0.7, 1.0], np.float32)
    lod = build_lod(h, 1.0, 30.0, 2.0, None, up_to)
    nodes = np.array([[2, 0, 1], [0, 3, 2]], np.int64)
    mesh = frame_mesh(lod, nodes)
    assert mesh.world_pos.shape == (2 * NODE_VERTICES, 3) and mesh.triangles.shape == (2 * NODE_TRIANGLES, 3)
    full_normals = surface_normals(h, 2.0, 30.0)
    g = NODE + 1
    for n, (level, i, j) in enumerate(nodes):
        s = 1 << level
        rr = np.minimum(i * NODE * s + np.arange(g) * s, 128)
        cc = np.minimum(j * NODE * s + np.arange(g) * s, 128)
        grid = slice(n * NODE_VERTICES, n * NODE_VERTICES + g * g)
        np.testing.assert_allclose(mesh.world_pos[grid, 1].reshape(g, g), h[np.ix_(rr, cc)] * 30.0, rtol=1e-6)
        np.testing.assert_allclose(mesh.world_pos[grid, 0].reshape(g, g), np.broadcast_to(cc * 2.0, (g, g)))
        np.testing.assert_allclose(mesh.normals[grid].reshape(g, g, 3), full_normals[np.ix_(rr, cc)], atol=1e-6)
        expected_band = np.searchsorted(up_to, h[np.ix_(rr, cc)], side="left").clip(0, 2)
        assert np.array_equal(mesh.band[grid].reshape(g, g), expected_band)
    # every chunk is one node, whose box holds its vertices
    # (the first node sits in the map's top right corner: no skirts along those two borders)
    body, side = 2 * NODE * NODE, 2 * NODE
    assert mesh.n_chunks == 2 and (mesh.chunk_end - mesh.chunk_start).tolist() == [body + 2 * side, body + 4 * side]
    for n in range(2):
        v = mesh.world_pos[n * NODE_VERTICES:(n + 1) * NODE_VERTICES]
        assert (v >= mesh.chunk_min[n]).all() and (v <= mesh.chunk_max[n]).all()


def _render(overrides, position, target, size=(240, 180)):
    preset = resolve(None, ["terrain.size=257", "terrain.octaves=8", "render.shadows=false",
                            "render.background=[255, 0, 255]", f"camera.position={list(position)}",
                            f"camera.target={list(target)}", *overrides], size)
    world = build_world(preset)
    core_schedule().run(world)
    return world.resource("framebuffer").copy(), world.resource("depth").copy(), world


def _holes(full_depth, depth):
    """Background pixels of the LOD's picture where the full mesh has terrain all around (the
    3x3 pixels about them): cracks or missing nodes, not a silhouette moved within the bound."""
    covered = np.isfinite(full_depth)
    inside = covered.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inside &= np.roll(np.roll(covered, dy, 0), dx, 1)
    return int((inside & ~np.isfinite(depth)).sum())


def test_no_crack_pixel_from_random_cameras():
    """Background pixels where the full mesh has terrain all around are cracks."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        target = [rng.uniform(30, 220), 10.0, rng.uniform(30, 220)]
        position = [target[0] + rng.uniform(-150, 150), rng.uniform(15, 120), target[2] + rng.uniform(-150, 150)]
        _, full_depth, _ = _render([], position, target)
        color, depth, world = _render(["render.lod.max_error_px=1"], position, target)
        assert _holes(full_depth, depth) == 0, (position, target)
        assert world.resource("frame_stats").counters["lod_nodes"] > 0


def test_no_hole_where_the_water_plane_covers_nodes_under_it():
    """The mesh draws the water plane over what lies below it: a node wholly under water is drawn
    at the water's height, and its box must say so, or the view's lower edge culls it while its
    water is in view (5640 background pixels in the lake below this camera, before)."""
    water = 0.7 * 40.0  # terrain.water_level times the default max_height
    for position, target in [([128, water + 2, 128], [250, water + 1, 128]), ([128, water + 3, 10], [128, water + 1, 200])]:
        _, full_depth, _ = _render(["terrain.water_level=0.7"], position, target)
        _, depth, _ = _render(["terrain.water_level=0.7", "render.lod.max_error_px=1"], position, target)
        assert np.isfinite(full_depth).mean() > 0.4
        assert _holes(full_depth, depth) == 0, (position, target)


def test_shape_and_band_edits_reuse_the_node_pyramid_and_draw_what_a_fresh_build_draws(monkeypatch):
    """The water level, the height and the bands change how the samples are drawn, not the
    samples: the node pyramid (a pass over the map per level) is kept; a new map builds its own."""
    import relief.systems.lod as lod_module
    from relief.engine.scene import apply_preset

    position, target = [128.0, 90.0, -60.0], [128.0, 0.0, 128.0]
    base = ["terrain.size=257", "render.lod.max_error_px=1", "render.shadows=true", f"camera.position={position}",
            f"camera.target={target}"]
    world = build_world(resolve(None, base, (160, 120)))
    schedule = core_schedule()
    schedule.run(world)
    builds = []
    real = lod_module.node_pyramid
    monkeypatch.setattr(lod_module, "node_pyramid", lambda s, d: builds.append(1) or real(s, d))
    shores = []  # the errors under the water: again after a water edit only
    real_shores = lod_module.shore_errors
    monkeypatch.setattr(lod_module, "shore_errors", lambda *a: shores.append(1) or real_shores(*a))
    previous = resolve(None, base, (160, 120))
    for edit, water_changed in ((["terrain.water_level=0.45"], True),
                                (["terrain.water_level=0.45", "terrain.max_height=55"], False),
                                (["terrain.water_level=0.45", "terrain.max_height=55", "materials.1.up_to=0.6"], False)):
        preset = resolve(None, base + edit, (160, 120))
        apply_preset(world, preset, previous)
        previous = preset
        shores.clear()
        schedule.run(world)
        assert builds == []  # the pyramid kept
        assert shores == ([1] if water_changed else [])
        fresh = build_world(preset)
        core_schedule().run(fresh)  # (built anew: counted, then dropped)
        builds.clear()
        lod, want = world.get(world.single("terrain_shape"), "lod"), fresh.get(fresh.single("terrain_shape"), "lod")
        for name in ("err", "lo", "hi", "skirt"):
            np.testing.assert_array_equal(getattr(lod, name), getattr(want, name))
        assert lod.flat_err is not None  # the errors under this water, for the next edit
        np.testing.assert_array_equal(world.resource("framebuffer"), fresh.resource("framebuffer"))
    preset = resolve(None, base + ["terrain.seed=99"], (160, 120))
    apply_preset(world, preset, previous)
    schedule.run(world)
    assert builds == [1]  # another map: its own pyramid


def test_lod_stays_close_to_the_full_mesh_and_draws_fewer_triangles():
    position, target = [128.0, 140.0, -90.0], [128.0, 0.0, 128.0]
    full, _, world_full = _render(["render.shadows=true"], position, target, (400, 300))
    lod, _, world = _render(["render.shadows=true", "render.lod.max_error_px=1"], position, target, (400, 300))
    assert np.abs(full.astype(np.int64) - lod).mean() < 1.5
    full_tris = world_full.resource("frame_stats").counters["triangles_considered"]
    assert world.resource("frame_stats").counters["triangles_considered"] < full_tris


def test_big_generated_maps_get_the_level_of_detail_and_are_framed_whole(tmp_path):
    """A generated map bigger than the full mesh's limit is drawn with the level of detail at
    1 px unless the preset sets a bound, from --set and from a preset file alike; up to the
    limit the full mesh stays."""
    from relief.engine.preset import load_preset_file

    assert resolve(None, ["terrain.size=4097"])["render"]["lod"]["max_error_px"] == 0
    assert resolve(None, ["terrain.size=4099"])["render"]["lod"]["max_error_px"] == 1.0
    assert resolve(None, ["terrain.size=4099", "render.lod.max_error_px=3"])["render"]["lod"]["max_error_px"] == 3.0
    (tmp_path / "big.yaml").write_text("terrain: {size: 8193}\n")
    assert load_preset_file(tmp_path / "big.yaml")["render"]["lod"]["max_error_px"] == 1.0
    preset = resolve(None, ["terrain.size=4099", "terrain.max_height=640", "render.shadows=false"], (160, 90))
    world = build_world(preset)
    core_schedule().run(world)
    cam = world.row("camera")
    assert cam["far"] > 4098  # the far plane moved out to the framed map
    depth = world.resource("depth")
    assert np.isfinite(depth).mean() > 0.3  # the whole map shows, not its near edge
    mesh = world.get(world.single("terrain_shape"), "mesh")
    assert mesh.n_triangles < 400_000  # the nodes in view, not the 33 M triangles of the grid


def test_export_meshes_the_full_grid_even_with_lod(tmp_path):
    from relief.engine.commands.export import export

    preset = resolve(None, ["terrain.size=33", "render.lod.max_error_px=2"])
    (obj, _mtl, _texture) = export(preset, tmp_path / "t.obj")
    text = obj.read_text()
    assert text.count("\nv ") == 33 * 33


def test_the_shadow_map_follows_the_light_not_the_camera():
    preset = resolve(None, ["terrain.size=257", "terrain.octaves=8", "render.lod.max_error_px=1",
                            "render.shadow_map=256"], (160, 120))
    world = build_world(preset)
    schedule = core_schedule()
    schedule.run(world)
    shadow = world.get(world.single("light"), "shadow")
    passes = shadow.passes
    cam = world.single("camera")
    for _ in range(3):  # fly: new nodes every frame, the same casters
        position = world.row("camera", cam)["position"].copy()
        world.set(cam, "camera", "position", position + np.array([25.0, -10.0, 30.0]))
        schedule.run(world)
        mesh = world.get(world.single("terrain_shape"), "mesh")
        assert shadow.passes == passes and len(shadow.receiver_tex) == mesh.n_vertices
    lit_before = world.resource("framebuffer").copy()
    world.set(world.single("light"), "light", "direction", [0.6, -0.4, 0.3])
    schedule.run(world)
    assert shadow.passes == passes + 1  # the light moved: the map is drawn again
    assert not np.array_equal(world.resource("framebuffer"), lit_before)


def test_the_frame_mesh_builds_only_the_nodes_that_come_into_view():
    from relief.systems.lod import FrameMesh, node_keys

    lod = build_lod(rough(257), 1.0, 40.0, 1.0, None, np.array([1.0], np.float32))
    first = np.array([[1, 0, 0], [1, 0, 1], [0, 4, 4], [2, 1, 1]], np.int64)
    second = np.array([[1, 0, 1], [0, 4, 4], [0, 4, 5], [0, 5, 4], [3, 1, 0]], np.int64)
    frame = FrameMesh()
    mesh, built = frame.update(lod, first)
    assert built == 4
    mesh, built = frame.update(lod, second)
    assert built == 3  # (1, 0, 1) and (0, 4, 4) stay where they are
    fresh = frame_mesh(lod, second)
    keys = node_keys(second)
    drawn = {}
    for slot, key in enumerate(frame.keys):
        tris = mesh.triangles[mesh.chunk_start[slot]:mesh.chunk_end[slot]]
        if key < 0:
            assert len(tris) == 0  # a slot that was left draws nothing
            continue
        # the same triangles, skirts included, as a fresh mesh's node: (1, 0, 1) kept its slot
        # but lost its neighbour (1, 0, 0), so it hangs a skirt on that side again
        n = int(np.flatnonzero(keys == key)[0])
        mine = tris - slot * NODE_VERTICES
        theirs = fresh.triangles[fresh.chunk_start[n]:fresh.chunk_end[n]] - n * NODE_VERTICES
        np.testing.assert_array_equal(mine, theirs)
        drawn[int(key)] = mesh.world_pos[slot * NODE_VERTICES:(slot + 1) * NODE_VERTICES]
    assert sorted(drawn) == sorted(keys.tolist())
    # the per-vertex passes compute the built slots' vertices up to the last their triangles
    # use: the skirt vertices of the sides without a skirt are left out at the slot's end
    computed = np.zeros(mesh.n_vertices, bool)
    for start, end in mesh.work_spans():
        assert not computed[start:end].any()
        computed[start:end] = True
    want = np.zeros(mesh.n_vertices, bool)
    for slot in np.flatnonzero(frame.keys >= 0):
        used = mesh.triangles[mesh.chunk_start[slot]:mesh.chunk_end[slot]]
        want[slot * NODE_VERTICES:used.max() + 1] = True
    np.testing.assert_array_equal(computed, want)
    assert computed.sum() < (frame.keys >= 0).sum() * NODE_VERTICES  # some skirts were left out
    for n, key in enumerate(keys):
        np.testing.assert_array_equal(drawn[int(key)], fresh.world_pos[n * NODE_VERTICES:(n + 1) * NODE_VERTICES])


def test_a_frame_leaves_the_free_slots_alone_and_draws_what_a_fresh_mesh_draws():
    """The vertex stage, the shading and the shadow receivers compute the built slots only (a
    free slot's outputs keep what they held), and the picture is the one a mesh built afresh
    for the same camera gives."""
    overrides = ["terrain.size=513", "render.lod.max_error_px=1", "render.width=320", "render.height=240"]
    world = build_world(_preset(overrides))
    schedule = core_schedule()
    schedule.run(world)
    terrain, cam = world.resource("scene").terrain, world.resource("scene").camera
    lod = world.get(terrain, "lod")
    start = np.array(world.get(cam, "camera", "position"))
    for k in range(1, 5):  # fly in: nodes leave, so slots come free
        world.set(cam, "camera", "position", start + (np.array([256.0, 40.0, 300.0]) - start) * k / 4)
        schedule.run(world)
    free = np.repeat(lod.frame.keys < 0, NODE_VERTICES)
    assert free.any()
    sentinel = np.float32(-7.0)
    colors = world.get(terrain, "vertex_colors")
    colors[free] = sentinel
    clip = world.resource("raster_buffers").clip
    clip[free] = sentinel
    world.set(cam, "camera", "position", np.array(world.get(cam, "camera", "position")) + np.array([0.0, 0.5, 0.0]))
    schedule.run(world)
    assert lod.frame.keys[free[::NODE_VERTICES]].max() < 0  # the same nodes: nothing rebuilt
    assert (world.get(terrain, "vertex_colors")[free] == sentinel).all()
    assert (world.resource("raster_buffers").clip[free] == sentinel).all()
    assert (world.get(terrain, "vertex_colors")[~free] != sentinel).all()
    picture = world.resource("framebuffer").copy()
    fresh = build_world(_preset(overrides))
    fresh_schedule = core_schedule()
    fresh_schedule.run(fresh)  # framed whole: a frame mesh with other nodes in other slots
    fresh_cam = fresh.resource("scene").camera
    for name in ("position", "target"):
        fresh.set(fresh_cam, "camera", name, np.array(world.get(cam, "camera", name)))
    fresh_schedule.run(fresh)
    assert np.abs(fresh.resource("framebuffer").astype(int) - picture).mean() < 0.05


def _preset(overrides):
    from relief.engine.preset import apply_overrides

    return apply_overrides(resolve("default"), overrides, "test")


def test_the_pyramid_of_a_file_is_cached_beside_it_and_rebuilt_when_the_file_changes(tmp_path, monkeypatch):
    import os

    import relief.systems.lod as lod_module
    from relief.engine.heightmaps import load_heightmap

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    path = tmp_path / "map.r16"
    levels = (rough(129) * 65535).astype("<u2")
    levels.tofile(path)
    builds = []
    real = lod_module.node_pyramid
    monkeypatch.setattr(lod_module, "node_pyramid", lambda s, d: builds.append(1) or real(s, d))
    up_to = np.array([1.0], np.float32)

    def pyramid(flip=False):
        h = load_heightmap(path, flip_y=flip)
        return build_lod(h.raw, h.divisor, 20.0, 1.0, None, up_to)

    first = pyramid()
    cache = tmp_path / "map.r16.relief-lod.npz"
    assert cache.exists() and len(builds) == 1
    again = pyramid()
    assert len(builds) == 1 and np.array_equal(again.err, first.err) and np.array_equal(again.hi, first.hi)
    assert not np.array_equal(pyramid(flip=True).err, first.err) and len(builds) == 2  # other row order
    levels[:10, :10] = 0
    levels.tofile(path)
    os.utime(path, ns=(os.stat(path).st_atime_ns, os.stat(path).st_mtime_ns + 10**9))
    changed = pyramid()
    assert len(builds) == 3 and not np.array_equal(changed.lo, first.lo)  # the edit is seen
    fresh = build_lod(np.asarray(load_heightmap(path)), 1.0, 20.0, 1.0, None, up_to)  # in memory: no cache
    np.testing.assert_allclose(changed.err, fresh.err, atol=1e-5)


def test_an_unwritable_folder_caches_the_pyramid_in_the_home_cache(tmp_path, monkeypatch):
    import relief.systems.lod as lod_module
    from relief.engine.errors import ReliefError
    from relief.engine.heightmaps import load_heightmap

    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    (rough(65) * 65535).astype("<u2").tofile(tmp_path / "m.r16")
    real = lod_module.atomic_write

    def refuse_beside(path, write):  # as a read-only folder would (root ignores chmod)
        if path.parent == tmp_path:
            raise ReliefError(f"{path}: cannot write: Permission denied")
        return real(path, write)

    monkeypatch.setattr(lod_module, "atomic_write", refuse_beside)
    h = load_heightmap(tmp_path / "m.r16")
    build_lod(h.raw, h.divisor, 10.0, 1.0, None, np.array([1.0], np.float32))
    assert not (tmp_path / "m.r16.relief-lod.npz").exists()
    (cached,) = (tmp_path / "home" / ".cache" / "relief" / "lod").glob("m.r16-*.npz")
    monkeypatch.setattr(lod_module, "node_pyramid", lambda s, d: pytest.fail("rebuilt despite the cache"))
    build_lod(h.raw, h.divisor, 10.0, 1.0, None, np.array([1.0], np.float32))  # read from the home cache


def test_the_frame_mesh_grows_keeping_what_it_built():
    from relief.systems.lod import FrameMesh

    lod = build_lod(rough(257), 1.0, 40.0, 1.0, None, np.array([1.0], np.float32))
    few = np.array([[0, i, 0] for i in range(4)], np.int64)
    many = np.array([[0, i, j] for i in range(16) for j in range(8)], np.int64)  # 128 nodes: more than the slots
    frame = FrameMesh()
    frame.update(lod, few)
    capacity = frame.capacity
    mesh, built = frame.update(lod, many)
    assert frame.capacity > capacity and built == len(many) - len(few)
    fresh = frame_mesh(lod, many)
    order = {int(k): slot for slot, k in enumerate(frame.keys) if k >= 0}
    from relief.systems.lod import node_keys

    for n, key in enumerate(node_keys(many)):
        slot = order[int(key)]
        np.testing.assert_array_equal(mesh.world_pos[slot * NODE_VERTICES:(slot + 1) * NODE_VERTICES],
                                      fresh.world_pos[n * NODE_VERTICES:(n + 1) * NODE_VERTICES])
        tris = mesh.triangles[mesh.chunk_start[slot]:mesh.chunk_end[slot]]
        assert tris.min() >= slot * NODE_VERTICES and tris.max() < (slot + 1) * NODE_VERTICES


def test_exploring_with_lod_in_the_window_orbits_flies_and_changes_terrain():
    import pygame

    from relief.engine.app import run_window
    from relief.engine.preset import apply_overrides
    from relief.engine.scene import apply_preset

    preset = resolve(None, ["terrain.size=129", "render.lod.max_error_px=1", "render.shadow_map=128"], (120, 90))
    seen = {}

    def post(kind, **attrs):
        pygame.event.post(pygame.event.Event(kind, **attrs))

    def on_frame(world, n):
        seen[n] = world.resource("frame_stats").counters.get("lod_nodes", 0)
        if n == 1:
            post(pygame.MOUSEMOTION, pos=(50, 50), rel=(60, 20), buttons=(1, 0, 0))
        elif n == 2:
            post(pygame.MOUSEWHEEL, x=0, y=3, precise_x=0.0, precise_y=3.0, flipped=False)
        elif n == 3:
            post(pygame.KEYDOWN, key=pygame.K_f, mod=0, unicode="f", scancode=9)
            post(pygame.KEYDOWN, key=pygame.K_w, mod=0, unicode="w", scancode=26)
        elif n == 8:
            current = world.resource("preset")
            apply_preset(world, apply_overrides(current, ["terrain.seed=9"], "test"), previous=current)
        elif n == 12:
            post(pygame.QUIT)

    world = run_window(preset, max_frames=40, on_frame=on_frame)
    assert max(seen) == 13 and all(seen[n] > 0 for n in seen)
    lod = world.get(world.single("terrain_shape"), "lod")
    cam = world.row("camera")
    assert cam["position"][1] >= lod.height_at(cam["position"][0], cam["position"][2])  # never under the ground
    assert np.isfinite(world.resource("depth")).any()


def test_shadow_casters_stay_within_their_budget_on_rough_ground(monkeypatch):
    """A rough map seen whole by the light asks for more nodes than the budget at half a texel:
    the bound relaxes until they fit, and the casters still cover the whole map once."""
    import relief.systems.lod as lod_module

    h = rough(257, seed=3)
    lod = build_lod(h, 1.0, 60.0, 1.0, None, np.array([1.0], np.float32))
    direction = np.array([0.6, -0.5, -0.4])
    free = lod_module.caster_nodes(lod, direction, 1024)
    monkeypatch.setattr(lod_module, "CASTER_BUDGET", len(free) // 4)
    bounded = lod_module.caster_nodes(lod, direction, 1024)
    assert 0 < len(bounded) <= len(free) // 4
    covered = np.zeros((256, 256), np.int32)
    for level, i, j in bounded:
        span = NODE << level
        covered[i * span:(i + 1) * span, j * span:(j + 1) * span] += 1
    assert (covered == 1).all()


def _surface_at_samples(mesh, rows, cols, cell):
    """The exported surface's height at every sample (NaN where no triangle covers it), and the
    triangles' xz areas (signed: positive seen from above, as the full mesh winds them)."""
    out = np.full((rows, cols), np.nan)
    p = mesh.world_pos.astype(np.float64)
    areas = []
    for a, b, c in mesh.triangles:
        (xa, ya, za), (xb, yb, zb), (xc, yc, zc) = p[a], p[b], p[c]
        det = (xb - xa) * (zc - za) - (xc - xa) * (zb - za)
        areas.append(-det / 2.0)
        r0, r1 = int(min(za, zb, zc) / cell), int(max(za, zb, zc) / cell)
        c0, c1 = int(min(xa, xb, xc) / cell), int(max(xa, xb, xc) / cell)
        rr, cc = np.mgrid[r0:r1 + 1, c0:c1 + 1]
        x, z = cc * cell, rr * cell
        u = ((x - xa) * (zc - za) - (xc - xa) * (z - za)) / det
        v = ((xb - xa) * (z - za) - (x - xa) * (zb - za)) / det
        inside = (u >= -1e-9) & (v >= -1e-9) & (u + v <= 1 + 1e-9)
        out[rr[inside], cc[inside]] = (ya + u * (yb - ya) + v * (yc - ya))[inside]
    return out, np.array(areas)


@pytest.mark.parametrize("max_error", [0.0, 0.4, 1.5])
def test_the_adaptive_export_mesh_is_within_its_bound_and_has_no_crack(max_error):
    from relief.systems.lod.adaptive import adaptive_mesh

    n, height, cell = 97, 20.0, 1.0
    h = rough(n, seed=5)
    h[:40, :40] = 0.25  # flat ground: coarse nodes beside fine ones, so T-junctions
    lod = build_lod(h, 1.0, height, cell, None, np.array([0.5, 1.0], np.float32))
    mesh, bound = adaptive_mesh(lod, max_error, 1 << 16)
    assert bound == pytest.approx(max(max_error, 1e-9))
    surface, areas = _surface_at_samples(mesh, n, n, cell)
    # covers the map once: every sample under a triangle, areas adding up to the map's, all facing up
    assert not np.isnan(surface).any()
    assert (areas > 0).all() and areas.sum() == pytest.approx((n - 1) ** 2)
    err = np.abs(surface - h * height).max()
    if max_error == 0:  # exact: only the flat corner is coarse
        assert err < 1e-4 and len(mesh.triangles) < 2 * (n - 1) ** 2
    else:
        assert len(mesh.triangles) < 2 * (n - 1) ** 2
        assert err <= 2 * max_error + 1e-4  # a node's bound, plus T-junction vertices moved onto edges
    # no crack: a vertex inside another triangle's edge lies on that edge
    index = {(round(z / cell), round(x / cell)): k for k, (x, _, z) in enumerate(mesh.world_pos)}
    for tri in mesh.triangles:
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            (xa, ya, za), (xb, yb, zb) = mesh.world_pos[a], mesh.world_pos[b]
            ra, ca, rb, cb = round(za / cell), round(xa / cell), round(zb / cell), round(xb / cell)
            if ra != rb and ca != cb:
                continue  # a diagonal: inside a node, never shared with another node
            steps = max(abs(rb - ra), abs(cb - ca))
            for s in range(1, steps):
                k = index.get((ra + (rb - ra) * s // steps, ca + (cb - ca) * s // steps))
                if k is not None:
                    assert mesh.world_pos[k, 1] == pytest.approx(ya + (yb - ya) * s / steps, abs=1e-4)


def test_export_max_error_writes_an_adaptive_glb(tmp_path, capsys):
    import trimesh

    from relief.engine.commands.cli import main

    out = tmp_path / "t.glb"
    assert main(["export", "--set", "terrain.size=129", "-o", str(out), "--max-error", "3"]) == 0
    said = capsys.readouterr().out
    assert "within 3 world units" in said and "the full grid has 32,768" in said
    mesh = trimesh.load(out, force="mesh")
    assert 0 < len(mesh.faces) < 32768 and mesh.is_winding_consistent
    assert main(["export", "-o", str(tmp_path / "h.png"), "--max-error", "1"]) == 2
    assert "written as .glb or .obj" in capsys.readouterr().err
    assert main(["export", "-o", str(tmp_path / "n.glb"), "--max-error", "-1"]) == 2
    assert "expected a distance" in capsys.readouterr().err


def test_a_frame_mesh_is_drawn_nearest_node_first_with_the_same_picture(monkeypatch):
    """The visible nodes are drawn in order of their boxes' distance from the eye, every one
    with its own triangles, and the picture is the one the mesh's own order draws."""
    import relief.systems.raster as raster

    overrides = ["terrain.size=513", "render.lod.max_error_px=1", "render.width=320", "render.height=240",
                 "camera.position=[30, 60, 40]", "camera.target=[300, 0, 350]"]

    def frame(world):
        world.mark_changed("camera")
        core_schedule().run(world)
        return world.resource("framebuffer").copy()

    world = build_world(_preset(overrides))
    near_first = frame(world)
    mesh = world.get(world.single("terrain_shape"), "mesh")
    buffers = world.resource("raster_buffers")
    n = buffers.n_visible
    visible = buffers.visible[:n].copy()
    eye = np.asarray(world.row("camera", world.single("camera"))["position"], np.float64)
    near = np.clip(eye, mesh.chunk_min[visible], mesh.chunk_max[visible])
    distance = np.linalg.norm(near - eye, axis=1)
    from relief.systems.raster.kernels import NEAR_BUCKETS

    # nearest first, to within a distance class (NEAR_BUCKETS of them up to the farthest)
    assert n > 50 and (np.diff(distance) >= -1.001 * distance.max() / NEAR_BUCKETS).all()
    counts = mesh.chunk_end[visible].astype(np.int64) - mesh.chunk_start[visible]
    np.testing.assert_array_equal(buffers.cum[1:n + 1], np.cumsum(counts))
    monkeypatch.setattr(raster, "near_first_kernel", lambda *args: None)  # the mesh's own order
    as_built = frame(world)
    assert sorted(buffers.visible[:n].tolist()) == sorted(visible.tolist())
    assert not np.array_equal(buffers.visible[:n], visible)
    np.testing.assert_array_equal(near_first, as_built)
