"""Sky and haze: a post pass over the frame the rasterizer drew.

Every pixel's view ray, in world space, picks a sky colour: ``render.background`` at the
zenith, a paler horizon below it (the two blended by the ray's elevation; under the horizon,
as below a map that floats, part of the way back), and, for a
directional light, a glow around the sun. Pixels the terrain covers fade towards the sky's
colour at the horizon in their direction (aerial perspective) by

    haze = 1 - exp(-(distance / (fog * width))²)

where ``width`` is the terrain's larger side and ``render.fog`` the visibility in terrain
widths (63 % hazed at that distance; 0: no haze). Near ground stays crisp, far ground fades into
the sky, which also hides the far edge of a big map. ``render.sky: false`` keeps the flat
background colour (and hazes towards it).

The pass runs when the rasterizer drew a new frame, and never marks the framebuffer changed
(so a still frame stays still).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from relief.engine.components import LIGHT_POINT
from relief.engine.jit import inline_kernel, parallel_kernel
from relief.engine.world import World
from relief.systems.camera import terrain_bounds

HORIZON_WHITE = np.array([236.0, 240.0, 244.0], np.float32)  # what the horizon pales towards
HORIZON_MIX = 0.55  # how far, from the background colour
ZENITH_ELEVATION = 0.45  # sin of the elevation above which the sky is the background colour
BELOW = 0.6  # how far the sky under the horizon returns towards the zenith's colour


@inline_kernel
def _sky(dx, dy, dz, zenith, horizon, sx, sy, sz, sun, glow, ch):
    """Channel ``ch`` of the sky towards unit direction (dx, dy, dz)."""
    t = np.sqrt(min(abs(dy) / np.float32(ZENITH_ELEVATION), np.float32(1.0)))
    if dy < np.float32(0.0):
        t *= np.float32(BELOW)  # under the horizon (below a floating map): back towards the zenith's, less
    v = horizon[ch] + t * (zenith[ch] - horizon[ch])
    if glow:
        c = max(dx * sx + dy * sy + dz * sz, np.float32(0.0))
        c4 = c * c * c * c
        c16 = c4 * c4 * c4 * c4
        c256 = c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16 * c16
        c1024 = c256 * c256 * c256 * c256
        v += sun[ch] * (np.float32(0.2) * c16 + np.float32(0.8) * c1024)  # a halo ~17° and a disk ~2° wide
    return min(v, np.float32(255.0))


@parallel_kernel
def atmosphere_kernel(color, depth, world_from_view, ndc_scale, zenith, horizon, to_sun, sun, glow, sky, inv_vis):
    """Paint the sky where ``depth`` is +inf (with ``sky``) and haze the terrain.

    Parameters
    ----------
    color : (H, W, 3) uint8, in and out; depth : (H, W) float32, view distance (+inf: empty)
    world_from_view : (3, 3) float64 rotation; ndc_scale : (2,) float64, 1 / P[0, 0], 1 / P[1, 1]
    zenith, horizon : (3,) float32 colours; to_sun : (3,) float64 unit vector; sun : (3,)
        float32 glow colour; glow : bool, draw it (a directional light)
    sky : bool, paint the sky (False: leave the background, haze towards ``horizon``)
    inv_vis : float, 1 / (fog * width) (0: no haze)
    """
    height, width = depth.shape
    sx, sy, sz = np.float32(to_sun[0]), np.float32(to_sun[1]), np.float32(to_sun[2])
    iv = np.float32(inv_vis)
    for j in prange(height):
        vy = (1.0 - (j + 0.5) * 2.0 / height) * ndc_scale[1]
        for i in range(width):
            vx = ((i + 0.5) * 2.0 / width - 1.0) * ndc_scale[0]
            z = depth[j, i]
            empty = not (z < np.inf)
            if empty and not sky:
                continue
            if not empty and iv == np.float32(0.0):
                continue
            dx = world_from_view[0, 0] * vx + world_from_view[0, 1] * vy - world_from_view[0, 2]
            dy = world_from_view[1, 0] * vx + world_from_view[1, 1] * vy - world_from_view[1, 2]
            dz = world_from_view[2, 0] * vx + world_from_view[2, 1] * vy - world_from_view[2, 2]
            n = np.sqrt(vx * vx + vy * vy + 1.0)
            fx, fy, fz = np.float32(dx / n), np.float32(dy / n), np.float32(dz / n)
            if empty:
                for ch in range(3):
                    color[j, i, ch] = np.uint8(_sky(fx, fy, fz, zenith, horizon, sx, sy, sz, sun, glow, ch)
                                               + np.float32(0.5))
                continue
            a = np.float32(z * n) * iv
            haze = np.float32(1.0) - np.exp(-a * a)
            if haze < np.float32(1.0 / 512.0):
                continue
            fy = np.float32(0.0)  # the sky at the horizon in this direction
            for ch in range(3):
                target = _sky(fx, fy, fz, zenith, horizon, sx, sy, sz, sun, glow and sky, ch) if sky else horizon[ch]
                c = np.float32(color[j, i, ch])
                color[j, i, ch] = np.uint8(c + haze * (target - c) + np.float32(0.5))


def sky_colors(background) -> tuple[np.ndarray, np.ndarray]:
    """The zenith (the background colour) and the paler horizon, float32."""
    zenith = np.asarray(background, np.float32)
    return zenith, (zenith + np.float32(HORIZON_MIX) * (HORIZON_WHITE - zenith)).astype(np.float32)


def atmosphere_system(world: World) -> None:
    """Sky and haze over the frame the rasterizer just drew."""
    settings = world.resource("settings")
    if not world.changed("framebuffer") or not world.has_resource("framebuffer"):
        return
    if not settings.sky and settings.fog == 0.0:
        return
    cam = world.row("camera")
    light_row = world.row("light")
    lo, hi = terrain_bounds(world)
    extent = max(float(hi[0] - lo[0]), float(hi[2] - lo[2]), 1e-9)
    inv_vis = 1.0 / (settings.fog * extent) if settings.fog > 0 else 0.0
    point = int(light_row["kind"]) == LIGHT_POINT
    d = np.asarray(light_row["direction"], np.float64)
    to_sun = -d / max(float(np.linalg.norm(d)), 1e-30)
    zenith, horizon = sky_colors(settings.background) if settings.sky else (
        np.asarray(settings.background, np.float32), np.asarray(settings.background, np.float32))
    proj = cam["clip_from_view"]
    world_from_view = np.ascontiguousarray(np.asarray(cam["view_from_world"], np.float64)[:3, :3].T)
    atmosphere_kernel(world.resource("framebuffer"), world.resource("depth"), world_from_view,
                      np.array([1.0 / proj[0, 0], 1.0 / proj[1, 1]]), zenith, horizon, to_sun,
                      np.asarray(light_row["color"], np.float32), not point and to_sun[1] > -0.2, bool(settings.sky),
                      inv_vis)


def install(world: World) -> None:
    """The atmosphere plugin: nothing to store (it reads the settings and the camera)."""


SYSTEMS = (("raster", atmosphere_system),)
