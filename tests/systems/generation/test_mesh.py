import numpy as np
import pytest

from relief.systems.generation.mesh import CHUNK, assign_bands, build_mesh


def ref_normals(h, spacing, max_height):
    y = h.astype(np.float64) * max_height
    # np.gradient: central differences inside, one-sided at the borders, as DESIGN.md says.
    dydz, dydx = np.gradient(y, spacing, spacing, edge_order=1)
    n = np.stack([-dydx, np.ones_like(y), -dydz], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@pytest.mark.parametrize("detail", [1, 2, 3])
def test_positions_and_normals_follow_the_conventions(detail):
    rng = np.random.default_rng(7)
    h = rng.random((21, 18)).astype(np.float32)
    mesh = build_mesh(h, detail, 2.5, 30.0, np.array([0.5, 1.0]))
    sub = h[::detail, ::detail]
    assert (mesh.rows, mesh.cols) == sub.shape
    r, c = 4 // detail, 5 // detail
    i = r * mesh.cols + c
    np.testing.assert_allclose(mesh.world_pos[i], [c * 2.5 * detail, sub[r, c] * 30.0, r * 2.5 * detail], rtol=1e-6)
    want = ref_normals(sub, 2.5 * detail, 30.0).reshape(-1, 3)
    np.testing.assert_allclose(mesh.normals, want, atol=1e-6)


def test_triangulation_split_and_winding():
    h = np.zeros((3, 4), np.float32)
    mesh = build_mesh(h, 1, 1.0, 1.0, np.array([1.0]))
    assert mesh.n_triangles == 2 * 2 * 3
    tris = {tuple(t) for t in mesh.triangles.tolist()}
    cols = 4
    for r in range(2):
        for c in range(3):
            a, b, d, e = r * cols + c, r * cols + c + 1, (r + 1) * cols + c, (r + 1) * cols + c + 1
            assert (a, e, b) in tris and (a, d, e) in tris  # split along (r,c)-(r+1,c+1), starting at (r,c)
    p = mesh.world_pos[mesh.triangles]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (n[:, 1] > 0).all()  # every face points up: counter-clockwise seen from above


def test_chunks_partition_the_triangles_and_bound_them():
    rng = np.random.default_rng(2)
    h = rng.random((2 * CHUNK + 5, CHUNK + 3)).astype(np.float32)
    mesh = build_mesh(h, 1, 1.0, 10.0, np.array([1.0]))
    assert mesh.chunk_start[0] == 0 and mesh.chunk_end[-1] == mesh.n_triangles
    assert (mesh.chunk_start[1:] == mesh.chunk_end[:-1]).all()
    assert mesh.n_chunks == 3 * 2 and mesh.n_live_triangles == mesh.n_triangles
    for k in range(mesh.n_chunks):
        pts = mesh.world_pos[mesh.triangles[mesh.chunk_start[k]:mesh.chunk_end[k]].ravel()]
        assert (pts >= mesh.chunk_min[k] - 1e-6).all() and (pts <= mesh.chunk_max[k] + 1e-6).all()
        np.testing.assert_allclose(pts.min(axis=0), mesh.chunk_min[k])
        np.testing.assert_allclose(pts.max(axis=0), mesh.chunk_max[k])


def test_bands_first_match_wins_and_above_all_takes_the_last():
    up_to = np.array([0.3, 0.6, 0.5], np.float32)  # out of order on purpose: list order rules
    h = np.array([0.0, 0.3, 0.31, 0.55, 0.6, 0.7], np.float32)
    assert assign_bands(h, up_to).tolist() == [0, 0, 1, 1, 1, 2]


def test_water_level_flattens_the_surface_but_not_the_bands():
    h = np.linspace(0.0, 1.0, 25, dtype=np.float32).reshape(5, 5)
    up_to = np.array([0.2, 0.4, 1.0], np.float32)
    dry = build_mesh(h, 1, 1.0, 10.0, up_to)
    wet = build_mesh(h, 1, 1.0, 10.0, up_to, water_level=0.4)
    below = h.ravel() < 0.4
    assert np.allclose(wet.world_pos[below, 1], 4.0)
    assert np.array_equal(wet.world_pos[~below], dry.world_pos[~below])
    assert np.array_equal(wet.band, dry.band)  # deep and shallow water keep their bands
    basin = np.full((5, 5), 0.1, np.float32)
    basin[:, 4] = 0.9
    normals = build_mesh(basin, 1, 1.0, 10.0, up_to, water_level=0.4).normals.reshape(5, 5, 3)
    assert np.allclose(normals[1:4, 1:3], [0, 1, 0])  # every neighbour under water: a flat surface
    assert normals[2, 3, 0] < 0  # the shore rises towards +x
