"""Diamond-square and the hill algorithm: seeded, deterministic, any size, the documented shapes."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.errors import PresetError
from relief.engine.preset import apply_overrides, defaults
from relief.systems.generation.generators import diamond_square, hills


@pytest.mark.parametrize("size", [2, 17, 100, 257])
def test_diamond_square_any_size_and_deterministic(size):
    a = diamond_square(size, 5, 0.7)
    assert a.shape == (size, size) and np.isfinite(a).all()
    assert a.tobytes() == diamond_square(size, 5, 0.7).tobytes()
    assert not np.array_equal(a, diamond_square(size, 6, 0.7)) or size == 2


def test_diamond_square_roughness_controls_detail():
    rough = np.abs(np.diff(diamond_square(129, 3, 0.2))).mean()
    smooth = np.abs(np.diff(diamond_square(129, 3, 1.0))).mean()
    assert rough > 2 * smooth


def test_diamond_square_midpoints_follow_the_rule():
    # On the 3x3 grid the centre is the corners' mean plus at most the first offset scale (1).
    h = diamond_square(3, 9, 0.5)
    corners = (h[0, 0] + h[0, 2] + h[2, 0] + h[2, 2]) / 4
    assert abs(h[1, 1] - corners) <= 1.0


def test_hills_match_a_slow_reference():
    size, count = 40, 7
    got = hills(size, 11, count, 0.1, 0.3, "dome")
    rng = np.random.Generator(np.random.PCG64(11))
    cx, cy = rng.uniform(0, size - 1, count), rng.uniform(0, size - 1, count)
    radius = rng.uniform(0.1, 0.3, count) * (size - 1)
    height = rng.uniform(0.5, 1.0, count)
    r, c = np.mgrid[0:size, 0:size]
    want = np.zeros((size, size))
    for x, y, rad, hgt in zip(cx, cy, radius, height, strict=True):
        d2 = (c - x) ** 2 + (r - y) ** 2
        want += np.where(d2 < rad * rad, hgt * (rad * rad - d2) / (rad * rad), 0.0)
    np.testing.assert_allclose(got, want, atol=1e-12)
    gauss = hills(size, 11, count, 0.1, 0.3, "gauss")
    assert not np.allclose(gauss, got) and gauss.min() >= 0.0


@pytest.mark.parametrize("generator", ["diamond_square", "hills"])
def test_generators_in_the_pipeline(generator):
    preset = apply_overrides(defaults(), [f"terrain.generator={generator}", "terrain.size=65", "render.width=64",
                                          "render.height=48", "render.shadow_map=128"], "t")
    world = build_world(preset)
    core_schedule().run(world)
    h = world.get(world.resource("scene").terrain, "heightmap")
    assert h.shape == (65, 65) and h.min() == 0.0 and h.max() == 1.0


def test_generator_settings_are_checked():
    with pytest.raises(PresetError, match="terrain.hills.radius_min"):
        apply_overrides(defaults(), ["terrain.hills.radius_min=0.5", "terrain.hills.radius_max=0.1"], "t")
    with pytest.raises(PresetError, match="terrain.tileable"):
        apply_overrides(defaults(), ["terrain.generator=hills", "terrain.tileable=true"], "t")
