"""Sky and haze.

Every pixel the terrain leaves empty gets a sky colour from its view ray, in world space:
``render.background`` at the zenith, a paler horizon below it (the two blended by the ray's
elevation; under the horizon, as below a map that floats, part of the way back), and, for a
directional light, a glow around the sun (a post pass over the drawn frame, :func:`sky_kernel`).

Terrain fades towards the sky's colour at the horizon in its direction (aerial perspective) by

    haze = 1 - exp(-(distance / (fog * width))²)

where ``width`` is the terrain's larger side and ``render.fog`` the visibility in terrain
widths (63 % hazed at that distance; 0: no haze). Near ground stays crisp, far ground fades into
the sky, which also hides the far edge of a big map. The haze is applied to the shading's
colours per vertex (per triangle for flat shading), lit and ambient-only alike, and
interpolated with them: per pixel it cost more than the rasterizer's fill. ``render.sky:
false`` keeps the flat background colour (and hazes towards it).

The sky pass runs when the rasterizer drew a new frame, and never marks the framebuffer
changed (so a still frame stays still).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import prange

from relief.engine.components import LIGHT_POINT
from relief.engine.fastmath import exp2
from relief.engine.jit import chunk_size, inline_kernel, parallel_kernel, row_chunk, uncounted_kernel, vector_kernel
from relief.engine.world import World
from relief.systems.camera import terrain_bounds

HORIZON_WHITE = np.array([236.0, 240.0, 244.0], np.float32)  # what the horizon pales towards
HORIZON_MIX = 0.55  # how far, from the background colour
ZENITH_ELEVATION = 0.45  # sin of the elevation above which the sky is the background colour
BELOW = 0.6  # how far the sky under the horizon returns towards the zenith's colour


@inline_kernel
def _glow(c):
    """How much of the sun's colour to add along a ray at cosine ``c`` to the sun: a halo ~17°
    and a disk ~2° wide (nothing beyond 60°, where the halo is under 1e-5)."""
    if c <= np.float32(0.5):
        return np.float32(0.0)
    c4 = c * c * c * c
    c16 = c4 * c4 * c4 * c4
    c64 = c16 * c16 * c16 * c16
    c256 = c64 * c64 * c64 * c64
    return np.float32(0.2) * c16 + np.float32(0.8) * (c256 * c256 * c256 * c256)


@parallel_kernel
def sky_kernel(color, depth, world_from_view, ndc_scale, gradient, to_sun, sun, glow):
    """Paint the sky where ``depth`` is +inf.

    Parameters
    ----------
    color : (H, W, 3) uint8, in and out; depth : (H, W) float32, view distance (+inf: empty)
    world_from_view : (3, 3) float64 rotation; ndc_scale : (2,) float64, 1 / P[0, 0], 1 / P[1, 1]
    gradient : (G + 1, 3) float32, the sky's colour by the sine of the elevation, from -1 to 1
        (:func:`sky_gradient`); to_sun : (3,) float64 unit vector; sun : (3,) float32 glow
        colour; glow : bool, draw it (a directional light)
    """
    m = world_from_view.astype(np.float32)
    old = chunk_size(row_chunk(depth.shape[0]))  # rows go to whichever thread is free
    for j in prange(depth.shape[0]):
        _sky_row(np.int64(j), color, depth, m, ndc_scale, gradient, to_sun, sun, glow)
    chunk_size(old)


@uncounted_kernel
def _sky_row(j, color, depth, m, ndc_scale, gradient, to_sun, sun, glow):
    """Row ``j`` of :func:`sky_kernel` (``m``: its rotation as float32), a kernel of its own
    (:data:`relief.engine.jit.uncounted_kernel`)."""
    height, width = depth.shape
    sx, sy, sz = np.float32(to_sun[0]), np.float32(to_sun[1]), np.float32(to_sun[2])
    s0, s1, s2 = sun[0], sun[1], sun[2]
    half = np.float32(0.5)
    top = np.float32(255.0)
    one = np.float32(1.0)
    scale = np.float32(0.5 * (gradient.shape[0] - 1))
    step = np.float32(2.0 * ndc_scale[0] / width)
    vy = np.float32((1.0 - (j + 0.5) * 2.0 / height) * ndc_scale[1])
    vy2 = vy * vy + one
    # the view ray (vx, vy, -1) in world space is a + vx * b; its elevation's sine and its
    # cosine to the sun are linear in vx, over the ray's length
    ay = m[1, 1] * vy - m[1, 2]
    cs = sx * (m[0, 1] * vy - m[0, 2]) + sy * ay + sz * (m[2, 1] * vy - m[2, 2])
    cb = sx * m[0, 0] + sy * m[1, 0] + sz * m[2, 0]
    x0 = np.float32(-ndc_scale[0]) + half * step
    for i in range(width):
        if depth[j, i] < np.inf:
            continue
        vx = x0 + np.float32(i) * step
        inv = one / np.sqrt(vx * vx + vy2)
        k = np.int64(((ay + m[1, 0] * vx) * inv + one) * scale + half)
        r = gradient[k, 0]
        g = gradient[k, 1]
        b = gradient[k, 2]
        if glow:
            w = _glow((cs + cb * vx) * inv)
            if w > np.float32(0.0):
                r = min(r + w * s0, top)
                g = min(g + w * s1, top)
                b = min(b + w * s2, top)
        color[j, i, 0] = np.uint8(r + half)
        color[j, i, 1] = np.uint8(g + half)
        color[j, i, 2] = np.uint8(b + half)


@inline_kernel
def haze_fade(inv_vis):
    """What :func:`haze_at` takes for a haze of ``inv_vis`` (1 / visibility): -inv_vis² / ln 2,
    float32, so that exp(-(distance inv_vis)²) is exp2(distance² fade)."""
    return np.float32(-(inv_vis * inv_vis) * 1.4426950408889634)


@inline_kernel
def haze_at(dx, dy, dz, fade, glow, sx, sz):
    """The haze of a point at (dx, dy, dz) from the eye (float32): how far its colour fades,
    1 - exp(-(distance * inv_vis)²) (``fade`` from :func:`haze_fade`; :func:`exp2`, which a loop
    can vectorise), and the sun's glow at the horizon in its direction (when ``glow``; the
    sun's direction without its height is (sx, sz))."""
    haze = np.float32(1.0) - exp2((dx * dx + dy * dy + dz * dz) * fade)
    g = np.float32(0.0)
    if glow:
        toward = dx * sx + dz * sz
        flat2 = dx * dx + dz * dz
        # the glow is 0 below a cosine of 0.5 (_glow): settled without the root and the division
        # where the cosine is clearly under it (0.24 < 0.25: rounding cannot cross), most points
        if toward > np.float32(0.0) and toward * toward >= np.float32(0.24) * flat2:
            flat = np.sqrt(flat2)  # the horizon in this direction
            if flat > np.float32(0.0):
                g = _glow(toward / flat)
    return haze, g


@parallel_kernel
def haze_kernel(ranges, points, eye, inv_vis, horizon, to_sun, sun, glow, lit, ambient, scratch):
    """Fade colours (N, 3) float32 ``lit`` and ``ambient`` of points (N, 3) float32, those in
    ``ranges`` ((M, 2) int64 [start, end)), towards the sky at the horizon in their direction
    from ``eye`` (with the sun's glow when ``glow``), by 1 - exp(-(distance * inv_vis)²);
    ``scratch`` (2, N) float32."""
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        _haze_span(ranges[s, 0], ranges[s, 1], points, eye, inv_vis, horizon, to_sun, sun, glow, lit, ambient,
                   scratch[0], scratch[1])
    chunk_size(old)


@vector_kernel
def _haze_span(start, end, points, eye, inv_vis, horizon, to_sun, sun, glow, lit, ambient, weight, shine):
    """Points ``start`` to ``end - 1`` of :func:`haze_kernel`, a kernel of its own
    (:data:`relief.engine.jit.vector_kernel`)."""
    ex, ey, ez = np.float32(eye[0]), np.float32(eye[1]), np.float32(eye[2])
    sx, sz = np.float32(to_sun[0]), np.float32(to_sun[2])  # the glow at the horizon: no height
    haze_span(start, end, points, ex, ey, ez, haze_fade(inv_vis), glow, sx, sz, horizon, sun, lit, ambient, weight,
              shine)


@inline_kernel
def haze_span(start, end, points, ex, ey, ez, fade, glow, sx, sz, horizon, sun, lit, ambient, weight, shine):
    """Fade the colours ``lit`` and ``ambient`` (N, 3) of points ``start`` to ``end - 1`` seen
    from the eye (ex, ey, ez) into the haze (:func:`haze_at`'s arguments, float32), in two
    loops that vectorise (in a :data:`~relief.engine.jit.vector_kernel`): each point's haze and
    glow into the scratch rows ``weight`` and ``shine`` (N,), then the fade. Views from
    ``start``, (N, 3) ones flattened (docs/DESIGN.md, "Loops that vectorise")."""
    top = np.float32(255.0)
    pos = points[start:end].reshape(-1)
    lit_rows = lit[start:end].reshape(-1)
    dark_rows = ambient[start:end].reshape(-1)
    w = weight[start:end]
    s = shine[start:end]
    for k in range(w.shape[0]):
        w[k], s[k] = haze_at(pos[3 * k] - ex, pos[3 * k + 1] - ey, pos[3 * k + 2] - ez, fade, glow, sx, sz)
    h0, h1, h2 = horizon[0], horizon[1], horizon[2]
    u0, u1, u2 = sun[0], sun[1], sun[2]
    for k in range(w.shape[0]):
        haze = w[k]
        g = s[k]
        t0 = min(h0 + g * u0, top)
        t1 = min(h1 + g * u1, top)
        t2 = min(h2 + g * u2, top)
        lit_rows[3 * k] += haze * (t0 - lit_rows[3 * k])
        lit_rows[3 * k + 1] += haze * (t1 - lit_rows[3 * k + 1])
        lit_rows[3 * k + 2] += haze * (t2 - lit_rows[3 * k + 2])
        dark_rows[3 * k] += haze * (t0 - dark_rows[3 * k])
        dark_rows[3 * k + 1] += haze * (t1 - dark_rows[3 * k + 1])
        dark_rows[3 * k + 2] += haze * (t2 - dark_rows[3 * k + 2])


@parallel_kernel
def centroids_kernel(world_pos, triangles, out):
    """Each triangle's centroid (T, 3) float32."""
    third = np.float32(1.0 / 3.0)
    for t in prange(triangles.shape[0]):
        for k in range(3):
            out[t, k] = (world_pos[triangles[t, 0], k] + world_pos[triangles[t, 1], k]
                         + world_pos[triangles[t, 2], k]) * third


def sky_gradient(zenith: np.ndarray, horizon: np.ndarray, steps: int = 512) -> np.ndarray:
    """The sky's colour by the sine of the view ray's elevation, -1 to 1 in ``steps`` (steps + 1,
    3) float32: the horizon's at 0, easing out to the zenith's at ZENITH_ELEVATION and above,
    and under the horizon part of the way back (BELOW), twice as gradually."""
    e = np.linspace(-1.0, 1.0, steps + 1)
    above = 1.0 - (1.0 - np.minimum(np.maximum(e, 0.0) / ZENITH_ELEVATION, 1.0)) ** 2  # eases out of the horizon
    below = BELOW * (1.0 - (1.0 - np.minimum(np.maximum(-e, 0.0) / (2.0 * ZENITH_ELEVATION), 1.0)) ** 2)
    t = above + below
    return (horizon[None, :] + t[:, None] * (zenith - horizon)[None, :]).astype(np.float32)


def sky_colors(background) -> tuple[np.ndarray, np.ndarray]:
    """The zenith (the background colour) and the paler horizon, float32."""
    zenith = np.asarray(background, np.float32)
    return zenith, (zenith + np.float32(HORIZON_MIX) * (HORIZON_WHITE - zenith)).astype(np.float32)


@dataclass
class Air:
    """What the haze and the sky need this frame (:func:`air`)."""

    zenith: np.ndarray
    horizon: np.ndarray
    to_sun: np.ndarray
    sun: np.ndarray
    glow: bool
    inv_vis: float  # 1 / (render.fog * the terrain's width); 0: no haze


def air(world: World) -> Air:
    settings = world.resource("settings")
    light_row = world.row("light")
    lo, hi = terrain_bounds(world)
    extent = max(float(hi[0] - lo[0]), float(hi[2] - lo[2]), 1e-9)
    d = np.asarray(light_row["direction"], np.float64)
    to_sun = -d / max(float(np.linalg.norm(d)), 1e-30)
    if settings.sky:
        zenith, horizon = sky_colors(settings.background)
    else:
        zenith = horizon = np.asarray(settings.background, np.float32)
    glow = bool(settings.sky) and int(light_row["kind"]) != LIGHT_POINT and to_sun[1] > -0.2
    return Air(zenith, horizon, to_sun, np.asarray(light_row["color"], np.float32), glow,
               1.0 / (settings.fog * extent) if settings.fog > 0 else 0.0)


def haze_args(world: World) -> tuple:
    """The haze as the shading kernels take it (their ``air``): (inv_vis, horizon, to_sun, sun,
    glow), ``inv_vis`` 0 when ``render.fog`` is 0."""
    a = air(world)
    return a.inv_vis, a.horizon, a.to_sun, a.sun, a.glow


NO_HAZE = (0.0, np.zeros(3, np.float32), np.array([0.0, 1.0, 0.0]), np.zeros(3, np.float32), False)
"""The ``air`` of a shading kernel that fades nothing."""


def haze(world: World, ranges: np.ndarray, points: np.ndarray, lit: np.ndarray, ambient: np.ndarray) -> None:
    """Fade the shading's colours of ``points`` (vertices, or triangle centroids for flat
    shading), those in ``ranges`` (M, 2), into the haze, in place; nothing when ``render.fog``
    is 0."""
    a = air(world)
    if a.inv_vis == 0.0:
        return
    eye = np.asarray(world.row("camera")["position"], np.float64)
    haze_kernel(ranges, points, eye, a.inv_vis, a.horizon, a.to_sun, a.sun, a.glow, lit, ambient,
                scratch_rows(world, "haze_scratch", 2, len(points)))


def scratch_rows(world: World, name: str, rows: int, n: int) -> np.ndarray:
    """A kernel's (rows, n) float32 scratch, the world's resource ``name``, kept between frames
    (grown, never shrunk)."""
    scratch = world.resource(name) if world.has_resource(name) else None
    if scratch is None or scratch.shape[0] != rows or scratch.shape[1] < n:
        scratch = np.empty((rows, n), np.float32)
        world.insert_resource(name, scratch)
    return scratch


def atmosphere_system(world: World) -> None:
    """The sky over the frame the rasterizer just drew."""
    settings = world.resource("settings")
    if not settings.sky or not world.changed("framebuffer") or not world.has_resource("framebuffer"):
        return
    a = air(world)
    cam = world.row("camera")
    proj = cam["clip_from_view"]
    world_from_view = np.ascontiguousarray(np.asarray(cam["view_from_world"], np.float64)[:3, :3].T)
    key = (tuple(a.zenith), tuple(a.horizon))
    cached = world.resource("sky_gradient") if world.has_resource("sky_gradient") else None
    if cached is None or cached[0] != key:  # built again only when the colours change
        cached = (key, sky_gradient(a.zenith, a.horizon))
        world.insert_resource("sky_gradient", cached)
    sky_kernel(world.resource("framebuffer"), world.resource("depth"), world_from_view,
               np.array([1.0 / proj[0, 0], 1.0 / proj[1, 1]]), cached[1], a.to_sun, a.sun, a.glow)


def install(world: World) -> None:
    """The atmosphere plugin: nothing to store (it reads the settings and the camera)."""


SYSTEMS = (("raster", atmosphere_system),)
