"""The minimap (M): the whole terrain seen from above in a corner of the window, and where the
camera is and looks.

The picture is the heightmap at most MINIMAP_PX a side, coloured by the material bands (water
where the terrain's water level covers it) and hill-shaded from the north-west, as a paper map
is. It is made again only when the heightmap, the bands or the terrain's shape change; each
frame draws the camera on it: a dot, and two lines along the edges of its view.
"""

from __future__ import annotations

import math

import numpy as np
import pygame

from relief.engine.world import World
from relief.systems.generation.mesh import assign_bands

MINIMAP_PX = 168  # the longer side, in pixels
SHADE_FROM = (-1.0, 1.0, -1.0)  # the hill shading's light: from the north-west (row 0 is north), 45° up
VIEW_PX = 28  # the length of the view's edge lines


def thumbnail(h, size: int = MINIMAP_PX) -> tuple[np.ndarray, int]:
    """Every k-th sample of heightmap ``h`` (an array, a memory-mapped or a streamed map) with k
    the smallest power of two that brings its longer side within ``size`` (a streamed world
    reads those samples from the mip level that holds them): (float32 array, k)."""
    rows, cols = h.shape
    k = 1
    while (max(rows, cols) - 1) // k + 1 > size:
        k *= 2
    return np.asarray(h[::k, ::k], np.float32), k


def minimap_pixels(h, bands: np.ndarray, water_level: float, max_height: float, cell_size: float,
                   size: int = MINIMAP_PX) -> np.ndarray:
    """The minimap of heightmap ``h``: (R, C, 3) uint8, R and C at most ``size``, row 0 north
    (the heightmap's row 0)."""
    y, k = thumbnail(h, size)
    level = water_level if water_level >= 0 else -1.0
    color = np.asarray(bands["color"], np.float32)[assign_bands(np.maximum(y, level), bands["up_to"])]
    water = np.flatnonzero(bands["water"])
    if level >= 0 and len(water):
        color[y <= level] = bands["color"][water[0]]
    world = np.maximum(y, level) * np.float32(max_height)
    step = float(cell_size * k)
    if min(world.shape) > 1:
        dz, dx = np.gradient(world, step)
    else:
        dz = dx = np.zeros_like(world)
    lx, ly, lz = np.asarray(SHADE_FROM, np.float64) / np.linalg.norm(SHADE_FROM)
    lambert = (-dx * lx + ly - dz * lz) / np.sqrt(dx * dx + 1.0 + dz * dz)
    shade = 0.55 + 0.45 * np.clip(lambert, 0.0, 1.0)
    return np.clip(color * shade[..., None], 0, 255).astype(np.uint8)


def camera_marker(position, target, fov_y_deg: float, aspect: float, extent: tuple[float, float],
                  size_px: tuple[int, int]) -> tuple[tuple[float, float], list[tuple[float, float]]]:
    """Where the camera stands on a minimap of ``size_px`` (width, height) showing the terrain's
    ``extent`` (world x, z), and the far ends of its view's left and right edges: pixels."""
    sx, sz = size_px[0] / max(extent[0], 1e-9), size_px[1] / max(extent[1], 1e-9)
    at = (float(position[0]) * sx, float(position[2]) * sz)
    fx, fz = float(target[0]) - float(position[0]), float(target[2]) - float(position[2])
    if math.hypot(fx, fz) < 1e-9:  # looking straight down: no heading
        return at, []
    heading = math.atan2(fz, fx)
    half = math.atan(math.tan(math.radians(fov_y_deg) / 2.0) * aspect)
    return at, [(at[0] + VIEW_PX * math.cos(heading + s * half), at[1] + VIEW_PX * math.sin(heading + s * half))
                for s in (-1.0, 1.0)]


class Minimap:
    """What the present system keeps of the minimap between frames."""

    def __init__(self) -> None:
        self.source: tuple = ()
        self.surface: pygame.Surface | None = None

    def draw(self, world: World, screen: pygame.Surface) -> None:
        """The minimap at the bottom right of the view (left of the panel when it is open)."""
        scene = world.resource("scene")
        if not world.has(scene.terrain, "heightmap"):
            return
        h = world.get(scene.terrain, "heightmap")
        bands = world.get(scene.terrain, "materials")
        shape = world.row("terrain_shape", scene.terrain)
        key = (float(shape["water_level"]), float(shape["max_height"]), float(shape["cell_size"]))
        if self.surface is None or self.source[0] is not h or self.source[1] is not bands or self.source[2] != key:
            pixels = minimap_pixels(h, bands, *key)
            surface = pygame.surfarray.make_surface(np.ascontiguousarray(pixels.transpose(1, 0, 2)))
            fit = MINIMAP_PX / max(pixels.shape[:2])  # a small map's thumbnail is drawn at the same size
            self.surface = pygame.transform.smoothscale(surface, (max(1, round(pixels.shape[1] * fit)),
                                                                  max(1, round(pixels.shape[0] * fit))))
            self.source = (h, bands, key)
        settings = world.resource("settings")
        w, hgt = self.surface.get_size()
        x0, y0 = settings.width - w - 8, screen.get_height() - hgt - 8
        screen.blit(self.surface, (x0, y0))
        pygame.draw.rect(screen, (255, 255, 255), (x0 - 1, y0 - 1, w + 2, hgt + 2), 1)
        cam = world.row("camera", scene.camera)
        rows, cols = h.shape
        extent = ((cols - 1) * key[2], (rows - 1) * key[2])
        at, ends = camera_marker(cam["position"], cam["target"], float(cam["fov_y"]),
                                 settings.width / max(settings.height, 1), extent, (w, hgt))
        clip = screen.get_clip()
        screen.set_clip(pygame.Rect(x0, y0, w, hgt))  # a camera off the map draws at the edge, not beyond
        spot = (x0 + min(max(at[0], 0.0), w - 1.0), y0 + min(max(at[1], 0.0), hgt - 1.0))
        for end in ends:
            pygame.draw.line(screen, (255, 235, 120), spot, (spot[0] + end[0] - at[0], spot[1] + end[1] - at[1]), 2)
        pygame.draw.circle(screen, (255, 60, 40), spot, 4)
        screen.set_clip(clip)
