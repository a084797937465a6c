import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from relief.systems.generation.noise import (
    NUMPY_FBM,
    SINGLE_OCTAVE_BOUND,
    _fbm_kernel,
    _fbm_warp_kernel,
    fbm,
    fractal_kernel,
    fractal_samples,
    hash_u32,
    octave_tables,
    perlin,
    perlin_heightmap,
)

M = 0xFFFFFFFF


def ref_hash(a, b, c):
    h = (a * 0x27D4EB2F + b * 0x165667B1 + c * 0x9E3779B1 + 0x3C6EF372) & M
    h ^= h >> 15
    h = (h * 0x85EBCA77) & M
    h ^= h >> 13
    h = (h * 0xC2B2AE3D) & M
    h ^= h >> 16
    return h


def ref_perlin(x, y, seed):
    """Textbook 2-D Perlin noise, one point at a time, in plain Python."""
    angles = [2 * np.pi * k / 16 for k in range(16)]

    def grad(ix, iy, dx, dy):
        g = ref_hash(ix, iy, seed) & 15
        return np.cos(angles[g]) * dx + np.sin(angles[g]) * dy

    def fade(t):
        return t * t * t * (t * (t * 6 - 15) + 10)

    ix, iy = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - ix, y - iy
    n00, n10 = grad(ix, iy, fx, fy), grad(ix + 1, iy, fx - 1, fy)
    n01, n11 = grad(ix, iy + 1, fx, fy - 1), grad(ix + 1, iy + 1, fx - 1, fy - 1)
    u, v = fade(fx), fade(fy)
    a, b = n00 + u * (n10 - n00), n01 + u * (n11 - n01)
    return a + v * (b - a)


def test_hash_matches_reference_including_negative_cells():
    from numba import njit

    from relief.systems.generation.noise import _hash3

    in_kernel = njit(lambda a, b, c: _hash3(a, b, c))  # the kernels' int64 lanes, wrapping at 64 bits
    for a, b, c in [(0, 0, 0), (1, 2, 3), (-5, 7, 2**31), (2**40, -(2**33), 12345), (2**32 - 1, 2**32 - 1, 2**32 - 1)]:
        assert hash_u32(a, b, c) == ref_hash(a, b, c) == int(in_kernel(np.int64(a), np.int64(b), np.int64(c)))


def test_kernel_matches_reference_perlin():
    rng = np.random.default_rng(0)
    x = rng.uniform(-50, 50, 300)
    y = rng.uniform(-50, 50, 300)
    got = perlin(x, y, seed=99)
    want = np.array([ref_perlin(a, b, 99) for a, b in zip(x, y, strict=True)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_noise_is_zero_on_lattice_and_within_its_bound():
    ix, iy = np.meshgrid(np.arange(-20, 20), np.arange(-20, 20))
    assert np.all(perlin(ix.astype(float), iy.astype(float), 4) == 0.0)
    rng = np.random.default_rng(1)
    v = perlin(rng.uniform(-1e3, 1e3, 200_000), rng.uniform(-1e3, 1e3, 200_000), 4)
    assert np.abs(v).max() <= SINGLE_OCTAVE_BOUND + 1e-12
    assert np.abs(v).max() > 0.5  # and it uses most of that range
    assert abs(v.mean()) < 0.01


def test_fbm_is_the_weighted_sum_of_octaves():
    size, seed, grid, octaves, pers, lac = 17, 5, 3, 3, 0.5, 2.0
    got = fbm(size, seed, grid, octaves, pers, lac)
    freqs, amps, offx, offy, seeds = octave_tables(seed, octaves, pers, lac)
    c, r = np.meshgrid(np.arange(size), np.arange(size))
    want = np.zeros((size, size))
    for f, a, ox, oy, s in zip(freqs, amps, offx, offy, seeds, strict=True):
        k = f * grid / (size - 1)
        want += a * perlin(c * k + ox, r * k + oy, int(s))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@given(st.integers(2, 70), st.integers(0, 2**31 - 1), st.floats(0.05, 200.0), st.integers(1, 5),
       st.sampled_from(["fbm", "ridged", "billow"]), st.booleans())
def test_fbm_is_bit_identical_to_the_formula_sample_by_sample(size, seed, grid, octaves, fractal, kernels):
    # The kernel cuts rows into runs of samples sharing a lattice cell and hashes once per run;
    # numpy (small maps) hashes a grid of cells at once: neither may change anything, down to
    # the last bit, from a few samples per cell to several cells per sample (grid up to 200
    # cells over 70 samples, times lacunarity**4).
    got = fractal_samples(size, size, 1.0 / (size - 1), seed, grid, octaves, 0.5, 2.0, fractal, kernels=kernels)
    freqs, amps, offx, offy, seeds = octave_tables(seed, octaves, 0.5, 2.0)
    scale = float(grid) * (1.0 / (size - 1))
    c, r = np.meshgrid(np.arange(size), np.arange(size))
    want = np.zeros((size, size))
    for f, a, ox, oy, s in zip(freqs, amps, offx, offy, seeds, strict=True):
        n = perlin(c * (f * scale) + ox, r * (f * scale) + oy, int(s))
        if fractal == "fbm":
            want += a * n
        elif fractal == "billow":
            want += a * (2.0 * np.abs(n) * (1.0 / SINGLE_OCTAVE_BOUND) - 1.0)
        else:
            ridge = 1.0 - np.abs(n) * (1.0 / SINGLE_OCTAVE_BOUND)
            want += a * ridge * ridge
    assert got.tobytes() == want.tobytes()


@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 2**62), st.floats(0.5, 40.0), st.integers(1, 9),
       st.sampled_from(["fbm", "ridged", "billow"]), st.booleans(), st.integers(0, 10**6), st.integers(0, 10**6))
def test_small_maps_noise_by_numpy_is_the_kernel_s_to_the_bit(rows, cols, seed, grid, octaves, fractal, tileable,
                                                                 row0, col0):
    """Maps up to NUMPY_FBM samples take their noise from numpy (a first launch compiles no
    noise kernel): the same bits as the kernel's, tiles of a world, wrapping maps and seeds
    whose hash terms overflow 64 bits included."""
    args = (rows, cols, 1.0 / 64, seed, grid, octaves, 0.55, 2.1, fractal)
    tile = dict(tileable=tileable, row0=row0, col0=col0)
    by_kernel = fractal_samples(*args, **tile, kernels=True)
    assert fractal_samples(*args, **tile, kernels=False).tobytes() == by_kernel.tobytes()


def test_maps_above_the_numpy_limit_or_warped_take_the_kernels():
    side = int(NUMPY_FBM ** 0.5)
    assert fractal_kernel(side, side, 0.0) is None
    assert fractal_kernel(side, side + 1, 0.0) is _fbm_kernel
    assert fractal_kernel(17, 17, 0.3) is _fbm_warp_kernel


@given(st.integers(0, 2**31 - 1), st.integers(1, 8), st.integers(1, 6))
def test_heightmap_is_deterministic_and_normalised(seed, grid, octaves):
    a = perlin_heightmap(33, seed, grid, octaves, 0.5, 2.0)
    b = perlin_heightmap(33, seed, grid, octaves, 0.5, 2.0)
    assert a.dtype == np.float32 and a.shape == (33, 33)
    assert a.tobytes() == b.tobytes()  # bit-identical
    assert a.min() == 0.0 and a.max() == 1.0


@pytest.mark.parametrize("shape", [(33, 33), (300, 7), (1, 5)])
def test_normalise_gives_the_same_values_by_numpy_and_by_its_kernels(shape):
    from relief.systems.generation.noise import normalise

    raw = np.random.default_rng(shape[0]).normal(3.0, 40.0, shape)
    want = ((raw - raw.min()) / (raw.max() - raw.min())).astype(np.float32)
    for kernels in (False, True):
        got = normalise(raw, kernels=kernels)
        assert got.dtype == np.float32 and got.tobytes() == want.tobytes()
        assert not normalise(np.full(shape, 2.5), kernels=kernels).any()  # flat: all zeros


def test_seeds_and_settings_change_the_terrain():
    base = perlin_heightmap(65, 1, 4, 6, 0.5, 2.0)
    assert not np.array_equal(base, perlin_heightmap(65, 2, 4, 6, 0.5, 2.0))
    assert not np.array_equal(base, perlin_heightmap(65, 1, 5, 6, 0.5, 2.0))
    # More grid cells make rougher terrain: larger mean slope.
    smooth = np.abs(np.diff(perlin_heightmap(129, 3, 2, 1, 0.5, 2.0))).mean()
    rough = np.abs(np.diff(perlin_heightmap(129, 3, 16, 1, 0.5, 2.0))).mean()
    assert rough > 3 * smooth


def test_bad_size_raises():
    with pytest.raises(ValueError):
        fbm(1, 0, 4, 1, 0.5, 2.0)


@pytest.mark.parametrize("fractal", ["fbm", "ridged", "billow"])
@pytest.mark.parametrize("warp", [0.0, 0.1])
def test_tileable_maps_wrap_exactly(fractal, warp):
    from relief.systems.generation.noise import fractal_samples

    size = 48
    # One sample past the right and bottom edges must equal the first column and row.
    ext = fractal_samples(size + 1, size + 1, 1.0 / size, 7, 3, 5, 0.5, 2.0, fractal, warp, 3.0, tileable=True)
    np.testing.assert_allclose(ext[:, size], ext[:, 0], atol=1e-12)
    np.testing.assert_allclose(ext[size, :], ext[0, :], atol=1e-12)
    h = perlin_heightmap(size, 7, 3, 5, 0.5, 2.0, fractal, warp, 3.0, tileable=True)
    tiled = np.tile(h, (2, 2))  # a 2 x 2 tiling: the seams are no steeper than the map itself
    seam = np.abs(tiled[:, size] - tiled[:, size - 1]).max()
    assert seam <= np.abs(np.diff(h, axis=1)).max() + 1e-6
    assert not np.allclose(h[:, 0], h[:, -1])  # tiling is not mirroring: the edges differ


def test_untiled_maps_do_not_wrap():
    from relief.systems.generation.noise import fractal_samples

    ext = fractal_samples(49, 49, 1.0 / 48, 7, 3, 5, 0.5, 2.0)
    assert np.abs(ext[:, 48] - ext[:, 0]).max() > 0.05


def test_fractal_modes_and_warp():
    base = fbm(65, 3, 4, 5, 0.5, 2.0)
    ridged = fbm(65, 3, 4, 5, 0.5, 2.0, "ridged")
    billow = fbm(65, 3, 4, 5, 0.5, 2.0, "billow")
    amp = sum(0.5**k for k in range(5))
    assert ridged.min() >= 0.0 and ridged.max() <= amp + 1e-12
    assert billow.min() >= -amp - 1e-12 and billow.max() <= amp + 1e-12
    assert not np.allclose(base, ridged) and not np.allclose(base, billow)
    assert np.array_equal(fbm(65, 3, 4, 5, 0.5, 2.0, warp=0.0), base)  # no warp: the plain map, bit for bit
    warped = fbm(65, 3, 4, 5, 0.5, 2.0, warp=0.2)
    assert not np.allclose(warped, base)
    assert np.array_equal(warped, fbm(65, 3, 4, 5, 0.5, 2.0, warp=0.2))  # deterministic
