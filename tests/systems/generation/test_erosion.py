"""Erosion: deterministic, mass accounted for, material moves downhill, slopes relax."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.preset import apply_overrides, defaults
from relief.systems.generation.erosion import brush, hydraulic, thermal
from relief.systems.generation.noise import perlin_heightmap


def terrain(size=97):
    return perlin_heightmap(size, 3, 4, 5, 0.5, 2.0).astype(np.float64)


def test_brush_is_a_normalised_disk():
    dy, dx, w = brush(3)
    assert np.isclose(w.sum(), 1.0) and (w > 0).all()
    assert (np.hypot(dx, dy) < 3).all() and w[(dx == 0) & (dy == 0)][0] == w.max()


def test_hydraulic_is_deterministic_and_conserves_mass():
    h0 = terrain()
    a, b = h0.copy(), h0.copy()
    lost_a = hydraulic(a, 5000, 11)
    lost_b = hydraulic(b, 5000, 11)
    assert a.tobytes() == b.tobytes() and lost_a == lost_b
    assert not np.array_equal(a, h0)
    # What left the ground is back on it, or was carried off the map.
    assert abs((h0.sum() - a.sum()) - lost_a) < 1e-9 * h0.sum()
    assert lost_a >= 0.0 and a.min() >= 0.0
    c = h0.copy()
    hydraulic(c, 5000, 12)
    assert not np.array_equal(a, c)  # another seed, other droplets


def test_material_moves_downhill():
    h0 = terrain()
    h = h0.copy()
    hydraulic(h, 8000, 5)
    delta = h - h0
    eroded = delta < -1e-6
    deposited = delta > 1e-6
    assert eroded.any() and deposited.any()
    # Material leaves higher ground than it settles on: ridges come down, valleys fill.
    assert h0[eroded].mean() > h0[deposited].mean()
    top = h0 >= np.quantile(h0, 0.95)
    assert h[top].mean() < h0[top].mean()


def test_thermal_conserves_mass_and_relaxes_steep_slopes():
    h0 = np.zeros((20, 20))
    h0[8:12, 8:12] = 1.0  # a tower far steeper than any talus
    h = h0.copy()
    thermal(h, 30, talus=0.05, rate=0.5)
    assert np.isclose(h.sum(), h0.sum(), rtol=1e-12)
    steep = lambda m: np.abs(np.diff(m, axis=0)).max()  # noqa: E731
    assert steep(h) < steep(h0) / 2
    odd = h0.copy()
    thermal(odd, 3, talus=0.05)  # an odd number of passes still lands in the caller's array
    assert not np.array_equal(odd, h0)


def test_erosion_from_the_preset_is_baked_into_the_heightmap():
    def heights(*extra):
        preset = apply_overrides(defaults(), ["terrain.size=65", "render.width=48", "render.height=36",
                                              "render.shadow_map=128", *extra], "t")
        world = build_world(preset)
        core_schedule().run(world)
        return world.get(world.resource("scene").terrain, "heightmap")

    plain = heights()
    eroded = heights("erosion.droplets=3000", "erosion.thermal.iterations=5")
    again = heights("erosion.droplets=3000", "erosion.thermal.iterations=5")
    assert eroded.dtype == np.float32 and not np.array_equal(plain, eroded)
    assert eroded.tobytes() == again.tobytes()


def test_batching_does_not_change_the_result_and_reports_progress():
    import relief.systems.generation.erosion as erosion

    h0 = terrain(65)
    a, b = h0.copy(), h0.copy()
    seen = []
    erosion.hydraulic(a, 3000, 4, progress=lambda done, total: seen.append((done, total)))
    old = erosion.BATCHES
    try:
        erosion.BATCHES = 1  # one batch
        erosion.hydraulic(b, 3000, 4)
    finally:
        erosion.BATCHES = old
    assert a.tobytes() == b.tobytes()
    assert seen[-1] == (3000, 3000) and len(seen) == -(-3000 // (3000 // old))
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_parts_are_deterministic_and_conserve_mass():
    h0 = terrain()
    a, b = h0.copy(), h0.copy()
    lost_a = hydraulic(a, 6000, 9, parts=2)
    lost_b = hydraulic(b, 6000, 9, parts=2)
    assert a.tobytes() == b.tobytes() and lost_a == lost_b
    assert abs((h0.sum() - a.sum()) - lost_a) < 1e-9 * h0.sum()
    serial = h0.copy()
    hydraulic(serial, 6000, 9, parts=1)
    assert not np.array_equal(serial, a)  # shares do not see each other within a batch
    change_serial = np.abs(serial - h0).mean()
    assert abs(np.abs(a - h0).mean() - change_serial) < 0.2 * change_serial  # ... but erode as much


def test_a_cancelled_erosion_keeps_the_terrain_without_it():
    from relief.systems.generation.erosion import Cancelled

    calls = []

    def cancel(label, done, total):
        calls.append(done)
        raise Cancelled

    preset = apply_overrides(defaults(), ["terrain.size=65", "render.width=48", "render.height=36",
                                          "render.shadow_map=128"], "t")
    plain = build_world(preset)
    core_schedule().run(plain)
    eroding = build_world(apply_overrides(preset, ["erosion.droplets=5000"], "t"))
    eroding.insert_resource("progress_hook", cancel)
    core_schedule().run(eroding)
    assert calls == [5000 // 16]  # stopped after the first batch
    terrain = eroding.resource("scene").terrain
    assert np.array_equal(eroding.get(terrain, "heightmap"), plain.get(plain.resource("scene").terrain, "heightmap"))
    assert "erosion cancelled" in eroding.resource("controls").message


def test_the_window_progress_draws_and_esc_cancels():
    import pygame
    import pytest

    from relief.systems.generation.erosion import Cancelled
    from relief.systems.window.loop import window_progress as _window_progress

    pygame.display.init()
    pygame.font.init()
    try:
        screen = pygame.display.set_mode((120, 90))
        screen.fill((0, 0, 0))
        _window_progress("eroding", 50, 100)  # draws a half-full bar, no cancel
        assert screen.get_at((60, 45))[:3] != (0, 0, 0)
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="", scancode=41))
        with pytest.raises(Cancelled):
            _window_progress("eroding", 60, 100)
    finally:
        pygame.quit()


def test_a_loaded_heightmap_is_eroded_too_and_restored_without_erosion(tmp_path):
    """A real DEM can be eroded: the file's heights are the start; erosion off gives them back."""
    from PIL import Image

    from relief.engine.app import build_world, core_schedule, scene_heightmap
    from relief.engine.errors import ReliefError
    from relief.engine.scene import apply_preset
    from relief.engine.sources import resolve
    from relief.systems.generation.noise import perlin_heightmap

    levels = np.rint(perlin_heightmap(65, 3, 3, 5, 0.5, 2.0) * 65535).astype(np.uint16)
    src = tmp_path / "dem.png"
    Image.frombytes("I;16", (65, 65), levels.tobytes()).save(src)
    plain = scene_heightmap(resolve(str(src)))
    assert np.allclose(plain, levels / 65535.0, atol=1e-7)
    eroded_preset = resolve(str(src), ["erosion.droplets=3000", "erosion.parts=1"])
    eroded = scene_heightmap(eroded_preset)
    assert eroded.shape == plain.shape and 0 < np.abs(eroded - plain).max() < 0.5
    assert np.array_equal(scene_heightmap(eroded_preset), eroded)  # deterministic
    # live: erosion switched off again in the same world gives the file's heights back
    world = build_world(eroded_preset)
    schedule = core_schedule()
    schedule.run(world)
    terrain = world.resource("scene").terrain
    assert np.array_equal(world.get(terrain, "heightmap"), eroded)
    apply_preset(world, resolve(str(src)), eroded_preset)
    schedule.run(world)
    assert np.array_equal(world.get(terrain, "heightmap"), plain)
    with pytest.raises(ReliefError, match="eroded in memory up to 4097x4097"):
        import relief.engine.scene as scene_module

        big = tmp_path / "big.r16"
        np.zeros((4098, 4098), "<u2").tofile(big)
        build_world(resolve(str(big), ["erosion.droplets=10"]))
    assert scene_module.MAX_TERRAIN_SIZE == 4097
