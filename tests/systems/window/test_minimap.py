"""The minimap: the terrain from above, north up, hill-shaded from the north-west, and the camera on it."""

import numpy as np
import pygame
import pytest

from relief.engine.app import run_window
from relief.engine.components import materials_array
from relief.engine.preset import apply_overrides, defaults
from relief.systems.window.minimap import MINIMAP_PX, camera_marker, minimap_pixels, thumbnail

BANDS = materials_array([
    {"name": "water", "up_to": 0.3, "color": [20, 60, 200], "kd": 0.5, "ks": 0.5, "shininess": 32},
    {"name": "grass", "up_to": 0.7, "color": [60, 160, 60], "kd": 0.8, "ks": 0.05, "shininess": 8},
    {"name": "snow", "up_to": 1.0, "color": [240, 240, 240], "kd": 0.9, "ks": 0.2, "shininess": 16},
])


def test_the_picture_is_the_bands_by_height_with_water_and_hill_shading():
    # a ridge along the map's north-south middle: its west face looks north-west, its east face away
    x = np.linspace(-1.0, 1.0, 401, dtype=np.float32)
    h = np.tile(0.5 - 0.4 * np.abs(x), (301, 1)).astype(np.float32)
    h[:40, 120:160] = 0.05  # a lake on the ridge's grassy west slope, in the north
    pixels = minimap_pixels(h, BANDS, 0.3, 60.0, 1.0)
    assert pixels.dtype == np.uint8 and max(pixels.shape[:2]) <= MINIMAP_PX
    assert pixels.shape[1] > pixels.shape[0]  # the map's proportions
    _small, k = thumbnail(h)
    assert k == 4  # a power of two: a streamed world reads it from a mip level
    lake = pixels[: 40 // k, 120 // k: 160 // k]
    assert (lake[..., 2] > lake[..., 1]).all()  # water is the water band's blue
    shore = pixels[: 40 // k, 160 // k + 1]
    assert (shore[..., 1] > shore[..., 2]).all()  # beside it, grass
    mid = pixels.shape[1] // 2
    west, east = pixels[pixels.shape[0] // 2, mid - 20], pixels[pixels.shape[0] // 2, mid + 20]
    assert west[1] > east[1] > 0  # the same grass, lit from the north-west
    assert (pixels[0, mid] == pixels[-1, mid]).all()  # north-south: no shading difference along the ridge


def test_the_camera_stands_where_it_is_and_looks_where_it_looks():
    at, ends = camera_marker([50.0, 30.0, 150.0], [50.0, 0.0, 0.0], 60.0, 1.5, (200.0, 200.0), (100, 100))
    assert at == pytest.approx((25.0, 75.0))
    assert all(y < at[1] for _x, y in ends)  # looking north: up the map
    assert ends[0][0] < at[0] < ends[1][0]  # its left edge on the left
    _at, ends = camera_marker([50.0, 30.0, 150.0], [150.0, 0.0, 150.0], 60.0, 1.5, (200.0, 200.0), (100, 100))
    assert all(x > 25.0 for x, _y in ends)  # looking east: to the right
    assert camera_marker([50.0, 30.0, 150.0], [50.0, 0.0, 150.0], 60.0, 1.0, (200.0, 200.0), (100, 100))[1] == []


def test_m_shows_and_hides_the_minimap_in_the_window():
    corners = {}

    def on_frame(world, n):
        screen = pygame.display.get_surface()
        w, h = screen.get_size()
        corners[n] = pygame.surfarray.array3d(screen)[w - 8 - MINIMAP_PX // 2, h - 8 - 40].copy()
        if n == 2:
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_m, mod=0, unicode="m", scancode=16))

    preset = apply_overrides(defaults(), ["terrain.size=65", "render.width=480", "render.height=360",
                                          "render.shadow_map=128"], "test")
    run_window(preset, max_frames=4, on_frame=on_frame)
    # the map's terrain colours there at first (the default scene leaves sky in that corner), sky after M
    assert not np.array_equal(corners[2], corners[4])
    assert corners[4][2] > corners[4][0]  # the sky's blue
