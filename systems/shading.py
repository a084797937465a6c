"""Shading: the DESIGN.md lighting formula per vertex (Gouraud), per triangle (flat) or per
pixel (Phong, after the rasterizer: :func:`phong_kernel`).

For unit normal N, unit vector to the light L, unit vector to the eye V, H = normalize(L + V)::

    diffuse  = kd * max(0, N·L)
    specular = ks * max(0, N·H) ** shininess      (0 where N·L <= 0)
    lit      = clamp(base_rgb * (ambient + diffuse * c) + 255 * specular * c, 0, 255)
    ambient  = clamp(base_rgb * ambient, 0, 255)        (the colour where the point is in shadow)

``c`` is the light's colour over 255 per channel (white: the plain DESIGN.md formula). A
directional light's L is ``-normalize(direction)``; a point light's ``normalize(position - p)``.
Colours are float32 in [0, 255]; the rasterizer interpolates them and picks per pixel by its
shadow test.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import prange

from relief.engine.components import LIGHT_POINT
from relief.engine.fastmath import power
from relief.engine.jit import chunk_size, inline_kernel, parallel_kernel, row_chunk, uncounted_kernel, vector_kernel
from relief.engine.transform import clamped_grid_cell
from relief.engine.world import World
from relief.systems.atmosphere import centroids_kernel, haze, haze_args, haze_at, haze_fade, haze_span
from relief.systems.camera import pixel_footprint
from relief.systems.generation.mesh import spans


@inline_kernel
def _unit_towards(ax, ay, az, px, py, pz):
    """The unit vector from p towards a (zero if they coincide), float32."""
    x = ax - px
    y = ay - py
    z = az - pz
    n = np.sqrt(x * x + y * y + z * z)
    if n > np.float32(0.0):
        inv = np.float32(1.0) / n
        return x * inv, y * inv, z * inv
    return x, y, z


@inline_kernel
def _angles(px, py, pz, nx, ny, nz, light_kind, lx, ly, lz, ex, ey, ez):
    """N·L and N·H at point p with unit normal n (float32), N·H 0 where the point has no
    highlight (N·L <= 0, or N·H <= 0). (lx, ly, lz) is L for a directional light, the light's
    position for a point light; (ex, ey, ez) the eye."""
    zero = np.float32(0.0)
    if light_kind == LIGHT_POINT:
        lx, ly, lz = _unit_towards(lx, ly, lz, px, py, pz)
    vx, vy, vz = _unit_towards(ex, ey, ez, px, py, pz)
    ndl = nx * lx + ny * ly + nz * lz
    ndh = zero
    if ndl > zero:
        hx = lx + vx
        hy = ly + vy
        hz = lz + vz
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        if hn > zero:
            ndh = max((nx * hx + ny * hy + nz * hz) / hn, zero)
    return ndl, ndh


@inline_kernel
def _terms(px, py, pz, nx, ny, nz, kd, ks, shininess, light_kind, lx, ly, lz, ex, ey, ez):
    """The formula's light terms at point p with unit normal n (float32): ``kd * max(0, N·L)``
    and ``255 * ks * max(0, N·H) ** shininess`` (0 where N·L <= 0); arguments as
    :func:`_angles`'."""
    zero = np.float32(0.0)
    ndl, ndh = _angles(px, py, pz, nx, ny, nz, light_kind, lx, ly, lz, ex, ey, ez)
    diffuse = kd * ndl if ndl > zero else zero
    # libm's power, not engine.fastmath's: the flat and per-pixel loops that call this run one
    # point at a time anyway (they read materials by index), where libm's is the quicker (the
    # Gouraud span took 22 % longer with fastmath's inlined into its scalar loop)
    s = np.float32(255.0) * ks * np.exp2(shininess * np.log2(ndh)) if ndh > zero else zero
    return diffuse, s


@inline_kernel
def _shade(px, py, pz, nx, ny, nz, m, band_color, band_kd, band_ks, band_shininess, band_ambient,
           light_kind, lx, ly, lz, light_color, ex, ey, ez, ambient, out, out_ambient, i):
    """The formula for one point, in float32 (all scalar arguments are float32); the ambient
    term is scaled by the band's ``band_ambient`` (the ambient occlusion: 1 for none)."""
    zero = np.float32(0.0)
    ambient = ambient * band_ambient[m]
    diffuse, s = _terms(px, py, pz, nx, ny, nz, band_kd[m], band_ks[m], band_shininess[m], light_kind,
                        lx, ly, lz, ex, ey, ez)
    top = np.float32(255.0)
    for ch in range(3):
        base = band_color[m, ch]
        c = light_color[ch]
        out[i, ch] = min(max(base * (ambient + diffuse * c) + s * c, zero), top)
        out_ambient[i, ch] = min(max(base * ambient, zero), top)


@parallel_kernel
def gouraud_kernel(ranges, world_pos, normals, band, band_color, band_kd, band_ks, band_shininess, band_ambient,
                   light_kind, light, light_color, eye, ambient, air, out, out_ambient, highlight, diffuse, reuse):
    """Lit colour of the vertices in ``ranges``, faded into the haze.

    Parameters
    ----------
    ranges : (M, 2) int64, the vertex ranges [start, end) to shade (``Mesh.work_spans``)
    world_pos, normals : (N, 3) float32
    band : (N,) int32, material band per vertex
    band_color : (B, 3) float32; band_kd, band_ks, band_shininess : (B,) float32
    band_ambient : (B,) float32, the ambient term's scale (ambient occlusion; 1: none)
    light_kind : int, LIGHT_DIRECTIONAL or LIGHT_POINT
    light : (3,) float64, unit vector to the light (directional) or light position (point)
    light_color : (3,) float32, light colour over 255
    eye : (3,) float64, camera position
    ambient : float
    air = (inv_vis, horizon, to_sun, sun, glow)
        the haze (:func:`relief.systems.atmosphere.haze_args`; ``inv_vis`` 0, as
        ``NO_HAZE``: none), applied span by span in this kernel rather than by a second
        parallel pass over the vertices (3 % faster over the 8193² flight's meshes, and one
        kernel less for a first launch to compile)
    out, out_ambient : (N, 3) float32, lit and ambient-only colours
    highlight : (4, N) float32 scratch (:func:`_gouraud_span`); its rows 2 and 3 (each vertex's
        shininess and 255 ks) are kept for ``reuse``
    diffuse : (N, 3) float32, each vertex's lit colour without the highlight, kept for ``reuse``
    reuse : bool, the light, the materials and the vertices are those of the last call with
        these ``highlight`` and ``diffuse``: only the highlight (which follows the eye), and the
        haze, are computed again — the same colours to the bit
    """
    inv_vis, horizon, to_sun, sun, glow = air
    old = chunk_size(1)  # pieces go to whichever thread is free
    for s in prange(ranges.shape[0]):
        _gouraud_span(ranges[s, 0], ranges[s, 1], world_pos, normals, band, band_color, band_kd, band_ks,
                      band_shininess, band_ambient, light_kind, light, light_color, eye, ambient, inv_vis, horizon,
                      to_sun, sun, glow, out, out_ambient, highlight[0], highlight[1], highlight[2], highlight[3],
                      diffuse, reuse)
    chunk_size(old)


@vector_kernel
def _gouraud_span(start, end, world_pos, normals, band, band_color, band_kd, band_ks, band_shininess, band_ambient,
                  light_kind, light, light_color, eye, ambient, inv_vis, horizon, to_sun, sun, glow, out, out_ambient,
                  facing, cosine, exponent, weight, diffuse, reuse):
    """Vertices ``start`` to ``end - 1`` of :func:`gouraud_kernel`, a kernel of its own
    (:data:`relief.engine.jit.vector_kernel`): :func:`_shade`'s formula in five loops over
    plain rows of floats, indexed from the span's start. The first writes each vertex's N·L and
    N·H to the scratch rows ``facing`` and ``cosine`` (N,); the second, reading the materials by
    band, leaves its lit colour without the highlight in ``diffuse`` and its shininess and
    ``255 ks`` in ``exponent`` and ``weight``; the third its ambient-only colour; the fourth
    raises N·H to the power (:func:`power`, where libm's calls made the loop run one vertex at a
    time), the fifth adds the highlight and clamps: the same sums in the same order as
    :func:`_shade`'s. With ``reuse`` the second is skipped, and the third unless the haze fades
    the ambient-only colours (in place, by the eye's distance). The
    8193² flight's shading, in one process: 5.3 -> 4.3 ms with the power apart, then 18 % less
    with the angles apart too (the default scene's 24 %); topdown-300's kernel 1.42 -> 0.50 ms
    with the ambient-only colours apart and the bands' loop indexed from the span's start (the
    two loops in one, with their six stores through two arrays, ran one vertex at a time)."""
    lx, ly, lz = np.float32(light[0]), np.float32(light[1]), np.float32(light[2])
    ex, ey, ez = np.float32(eye[0]), np.float32(eye[1]), np.float32(eye[2])
    amb = np.float32(ambient)
    hazy = inv_vis > 0.0
    sx, sz = np.float32(to_sun[0]), np.float32(to_sun[2])
    zero = np.float32(0.0)
    top = np.float32(255.0)
    # Views from the span's start, (N, 3) ones flattened: an index numba knows is not negative
    # needs no wraparound test, and rows of three at a constant stride load as vectors (not as
    # gathers), which the vectoriser needs.
    pos = world_pos[start:end].reshape(-1)
    nrm = normals[start:end].reshape(-1)
    nl = facing[start:end]
    x = cosine[start:end]
    n = exponent[start:end]
    w = weight[start:end]
    lit = out[start:end].reshape(-1)
    dif = diffuse[start:end].reshape(-1)
    for k in range(x.shape[0]):
        nl[k], x[k] = _angles(pos[3 * k], pos[3 * k + 1], pos[3 * k + 2], nrm[3 * k], nrm[3 * k + 1], nrm[3 * k + 2],
                              light_kind, lx, ly, lz, ex, ey, ez)
    # The materials by band: an unsigned index needs no wraparound test; the ambient-only colours
    # in a loop of their own, since the two loops together ran 2.3 times slower than apart.
    bnd = band[start:end]
    dark = out_ambient[start:end].reshape(-1)
    r, g, b = light_color[0], light_color[1], light_color[2]
    for k in range(x.shape[0] if not reuse else 0):
        m = np.uint32(bnd[k])
        ambient_k = amb * band_ambient[m]
        ndl = nl[k]
        kd_ndl = band_kd[m] * ndl if ndl > zero else zero
        n[k] = band_shininess[m]
        w[k] = top * band_ks[m]
        dif[3 * k] = band_color[m, 0] * (ambient_k + kd_ndl * r)
        dif[3 * k + 1] = band_color[m, 1] * (ambient_k + kd_ndl * g)
        dif[3 * k + 2] = band_color[m, 2] * (ambient_k + kd_ndl * b)
    for k in range(x.shape[0] if hazy or not reuse else 0):
        m = np.uint32(bnd[k])
        ambient_k = amb * band_ambient[m]
        dark[3 * k] = min(max(band_color[m, 0] * ambient_k, zero), top)
        dark[3 * k + 1] = min(max(band_color[m, 1] * ambient_k, zero), top)
        dark[3 * k + 2] = min(max(band_color[m, 2] * ambient_k, zero), top)
    for k in range(x.shape[0]):
        x[k] = w[k] * power(x[k], n[k])
    for k in range(x.shape[0]):
        s = x[k]
        lit[3 * k] = min(max(dif[3 * k] + s * r, zero), top)
        lit[3 * k + 1] = min(max(dif[3 * k + 1] + s * g, zero), top)
        lit[3 * k + 2] = min(max(dif[3 * k + 2] + s * b, zero), top)
    if hazy:  # the haze's own loops, the first two scratch rows reused (their values are spent)
        haze_span(start, end, world_pos, ex, ey, ez, haze_fade(inv_vis), glow, sx, sz, horizon, sun, out, out_ambient,
                  facing, cosine)


@parallel_kernel
def flat_kernel(world_pos, triangles, band, band_color, band_kd, band_ks, band_shininess, band_ambient,
                light_kind, light, light_color, eye, ambient, out, out_ambient):
    """Lit colour of every triangle: face normal, centroid, material of the first vertex.

    ``triangles`` is (T, 3) int32; ``out`` and ``out_ambient`` are (T, 3) float32; other arguments as in
    :func:`gouraud_kernel`.
    """
    lx, ly, lz = np.float32(light[0]), np.float32(light[1]), np.float32(light[2])
    ex, ey, ez = np.float32(eye[0]), np.float32(eye[1]), np.float32(eye[2])
    amb = np.float32(ambient)
    third = np.float32(1.0 / 3.0)
    for t in prange(triangles.shape[0]):
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        ax, ay, az = world_pos[a, 0], world_pos[a, 1], world_pos[a, 2]
        ux, uy, uz = world_pos[b, 0] - ax, world_pos[b, 1] - ay, world_pos[b, 2] - az
        vx, vy, vz = world_pos[c, 0] - ax, world_pos[c, 1] - ay, world_pos[c, 2] - az
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        nn = np.sqrt(nx * nx + ny * ny + nz * nz)
        if nn > np.float32(0.0):
            inv = np.float32(1.0) / nn
            nx *= inv
            ny *= inv
            nz *= inv
        px = (ax + world_pos[b, 0] + world_pos[c, 0]) * third
        py = (ay + world_pos[b, 1] + world_pos[c, 1]) * third
        pz = (az + world_pos[b, 2] + world_pos[c, 2]) * third
        _shade(px, py, pz, nx, ny, nz, band[a], band_color, band_kd, band_ks, band_shininess, band_ambient,
               light_kind, lx, ly, lz, light_color, ex, ey, ez, amb, out, out_ambient, t)


@inline_kernel
def _height_at(samples, scale, water, u, v):
    """The surface's world height at grid position (u = column, v = row), bilinear, clamped to
    the map; ``scale`` turns a sample into world units, below ``water`` (world; -inf: none) the
    water plane."""
    r, c, fu, fv = clamped_grid_cell(u, v, samples.shape[0], samples.shape[1])
    a = max(np.float32(samples[r, c]) * scale, water)
    b = max(np.float32(samples[r, c + 1]) * scale, water)
    d = max(np.float32(samples[r + 1, c]) * scale, water)
    e = max(np.float32(samples[r + 1, c + 1]) * scale, water)
    top = a + fu * (b - a)
    return top + fv * (d + fu * (e - d) - top)


@inline_kernel
def _field_normal(samples, scale, water, cell, x, z, step):
    """The full-resolution surface's unit normal at world (x, z): central differences ``step``
    samples apart (at least 1), each the mean slope over twice that span, so that a pixel far
    away, covering many samples, sees their average slope rather than one of them."""
    u = x / cell
    v = z / cell
    dx = (_height_at(samples, scale, water, u + step, v) - _height_at(samples, scale, water, u - step, v))
    dz = (_height_at(samples, scale, water, u, v + step) - _height_at(samples, scale, water, u, v - step))
    span = np.float32(2.0) * step * cell
    nx = -dx / span
    nz = -dz / span
    inv = np.float32(1.0) / np.sqrt(nx * nx + np.float32(1.0) + nz * nz)
    return nx * inv, inv, nz * inv


@parallel_kernel
def phong_kernel(gbuffer, surface, materials, lighting, air, color, field):
    """Shade every drawn pixel by the formula (Phong: per pixel).

    At each pixel the rasterizer drew (``depth`` finite), the barycentric weights of its
    triangle give, perspective-correctly, the point's world position, its normal (interpolated
    from the unit vertex normals, then renormalised) and its material (base colour, kd, ks and
    shininess interpolated from the vertices' bands). The lit colour and the ambient-only one
    are clamped to [0, 255], mixed by the pixel's lit fraction (the shadow test), faded into the
    haze, and rounded into ``color``.

    Parameters (grouped in tuples)
    ----------
    gbuffer = (depth, tri_id, bary, shade)
        the rasterizer's (H, W) float32 view distance (+inf: empty), (H, W) int32 triangle,
        (H, W, 2) float32 weights of its vertices 0 and 1, (H, W) float32 lit fraction
    surface = (triangles, world_pos, normals)
        (T, 3) int32, (N, 3) float32, (N, 3) float32 unit normals
    materials = (band, band_color, band_kd, band_ks, band_shininess, band_ambient)
        as :func:`gouraud_kernel`'s
    lighting = (light_kind, light, light_color, eye, ambient)
        as :func:`gouraud_kernel`'s
    air = (inv_vis, horizon, to_sun, sun, glow)
        the haze (:func:`relief.systems.atmosphere.haze_at`); ``inv_vis`` 0: none
    color : (H, W, 3) uint8, out (pixels not drawn are left as they are)
    field = (use, samples, scale, water, cell, footprint)
        with ``use``, the normal comes from the full-resolution heightmap ``samples`` (R, C)
        instead (:func:`_field_normal`, the level of detail's coarse nodes): ``scale`` world
        units per sample value, ``water`` the water plane (world; -inf: none), ``cell`` the
        sample spacing, ``footprint`` the world size of a pixel per unit of view distance
    """
    depth, tri_id, bary, shade = gbuffer
    triangles, world_pos, normals = surface
    band, band_color, band_kd, band_ks, band_shininess, band_ambient = materials
    light_kind, light, light_color, eye, ambient = lighting
    inv_vis, horizon, to_sun, sun, glow = air
    use_field, samples, field_scale, field_water, cell, footprint = field
    f_scale = np.float32(field_scale)
    f_water = np.float32(field_water)
    f_cell = np.float32(cell)
    f_foot = np.float32(footprint / cell)
    lx, ly, lz = np.float32(light[0]), np.float32(light[1]), np.float32(light[2])
    ex, ey, ez = np.float32(eye[0]), np.float32(eye[1]), np.float32(eye[2])
    sx, sz = np.float32(to_sun[0]), np.float32(to_sun[2])
    amb = np.float32(ambient)
    fade = haze_fade(inv_vis)
    hazy = inv_vis > 0.0
    zero = np.float32(0.0)
    one = np.float32(1.0)
    top = np.float32(255.0)
    rounding = np.float32(0.5)
    infinity = np.float32(np.inf)
    height, width = depth.shape
    old = chunk_size(row_chunk(height))  # rows go to whichever thread is free
    for j in prange(height):
        jr = np.uint64(j)  # unsigned indices: numba tests a signed one for being negative
        for i in range(width):
            ir = np.uint64(i)
            if not (depth[jr, ir] < infinity):
                continue
            t = np.uint64(tri_id[jr, ir])
            b0 = bary[jr, ir, 0]
            b1 = bary[jr, ir, 1]
            b2 = max(one - b0 - b1, zero)
            a = np.uint64(triangles[t, 0])
            b = np.uint64(triangles[t, 1])
            c = np.uint64(triangles[t, 2])
            px = b0 * world_pos[a, 0] + b1 * world_pos[b, 0] + b2 * world_pos[c, 0]
            py = b0 * world_pos[a, 1] + b1 * world_pos[b, 1] + b2 * world_pos[c, 1]
            pz = b0 * world_pos[a, 2] + b1 * world_pos[b, 2] + b2 * world_pos[c, 2]
            if use_field:
                nx, ny, nz = _field_normal(samples, f_scale, f_water, f_cell, px, pz, max(depth[jr, ir] * f_foot, one))
            else:
                nx = b0 * normals[a, 0] + b1 * normals[b, 0] + b2 * normals[c, 0]
                ny = b0 * normals[a, 1] + b1 * normals[b, 1] + b2 * normals[c, 1]
                nz = b0 * normals[a, 2] + b1 * normals[b, 2] + b2 * normals[c, 2]
                nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                if nn > zero:
                    inv = one / nn
                    nx *= inv
                    ny *= inv
                    nz *= inv
            ma = np.uint64(band[a])
            mb = np.uint64(band[b])
            mc = np.uint64(band[c])
            kd = b0 * band_kd[ma] + b1 * band_kd[mb] + b2 * band_kd[mc]
            ks = b0 * band_ks[ma] + b1 * band_ks[mb] + b2 * band_ks[mc]
            shininess = b0 * band_shininess[ma] + b1 * band_shininess[mb] + b2 * band_shininess[mc]
            occlusion = b0 * band_ambient[ma] + b1 * band_ambient[mb] + b2 * band_ambient[mc]
            diffuse, s = _terms(px, py, pz, nx, ny, nz, kd, ks, shininess, light_kind, lx, ly, lz, ex, ey, ez)
            lit = shade[jr, ir]
            haze = zero
            g = zero
            if hazy:
                haze, g = haze_at(px - ex, py - ey, pz - ez, fade, glow, sx, sz)
            for ch in range(3):
                base = b0 * band_color[ma, ch] + b1 * band_color[mb, ch] + b2 * band_color[mc, ch]
                dark = min(max(base * amb * occlusion, zero), top)
                value = dark
                if lit > zero:
                    bright = min(max(base * (amb * occlusion + diffuse * light_color[ch]) + s * light_color[ch], zero),
                                 top)
                    value = dark + lit * (bright - dark)
                if hazy:
                    value += haze * (min(horizon[ch] + g * sun[ch], top) - value)
                color[jr, ir, ch] = np.uint8(value + rounding)
    chunk_size(old)


@dataclass
class PixelShading:
    """What per-pixel shading needs besides the mesh: the per-vertex materials and the light."""

    materials: tuple  # (band, band_color, band_kd, band_ks, band_shininess, band_ambient)
    lighting: tuple  # (light_kind, light, light_color, eye, ambient)


def phong_system(world: World) -> None:
    """Shade the pixels the rasterizer just drew, per pixel (``render.shading: phong``)."""
    settings = world.resource("settings")
    pixels = world.resource("pixel_shading")
    if settings.shading != "phong" or pixels is None or not world.changed("framebuffer"):
        return
    terrain = world.single("terrain_shape")
    if not world.has(terrain, "mesh"):
        return
    mesh = world.get(terrain, "mesh")
    buffers = world.resource("raster_buffers")
    phong_kernel((world.resource("depth"), *buffers.gbuffer), (mesh.triangles, mesh.world_pos, mesh.normals),
                 pixels.materials, pixels.lighting, haze_args(world),
                 world.resource("framebuffer"), _normal_field(world, terrain))


NO_FIELD = (False, np.zeros((2, 2), np.float32), 1.0, -np.inf, 1.0, 1.0)


def _normal_field(world: World, terrain: int) -> tuple:
    """The per-pixel normals' source (:func:`phong_kernel`'s ``field``): the full-resolution
    heightmap when the level of detail draws the terrain from a map held in memory or
    memory-mapped (a streamed world's tiles are not at hand per pixel), else none (the mesh's
    vertex normals: the full mesh's are the heightmap's already)."""
    if not world.has(terrain, "lod") or world.resource("settings").lod_max_error_px <= 0:
        return NO_FIELD
    lod = world.get(terrain, "lod")
    if lod.stream is not None:
        return NO_FIELD
    samples = np.asarray(lod.samples)
    if samples.dtype not in (np.float32, np.uint16) or samples.ndim != 2 or min(samples.shape) < 2:
        return NO_FIELD
    water = lod.water * lod.max_height if lod.water >= 0 else -np.inf
    return (True, samples, lod.max_height / lod.divisor, water, lod.cell_size, pixel_footprint(world))


def light_vector(kind: int, direction: np.ndarray, position: np.ndarray) -> np.ndarray:
    """What the kernels take as ``light``: L for a directional light, the position for a point."""
    if kind == LIGHT_POINT:
        return np.asarray(position, np.float64)
    d = np.asarray(direction, np.float64)
    return -d / np.linalg.norm(d)


def shading_system(world: World) -> None:
    """Recompute vertex (or triangle) colours, lit and ambient-only, when the mesh, materials,
    light or camera changed."""
    terrain = world.single("terrain_shape")
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    lt = world.single("light")
    light_row = world.row("light", lt)
    if not world.has(terrain, "mesh"):
        return
    if not world.changed("mesh", "materials", "light", "camera", "settings"):
        return
    settings = world.resource("settings")
    mesh = world.get(terrain, "mesh")
    bands = world.get(terrain, "materials")
    eye = np.asarray(cam_row["position"], np.float64)
    kind = int(light_row["kind"])
    light = light_vector(kind, light_row["direction"], light_row["position"])
    light_color = (np.asarray(light_row["color"], np.float32) / np.float32(255.0))
    ambient = float(light_row["ambient"])
    colormap = world.resource("colormap") if world.has_resource("colormap") else None
    water = float(world.get(terrain, "terrain_shape", "water_level"))
    if colormap is not None:
        materials = _draped(world, terrain, mesh, bands, colormap)
    elif per_vertex_materials(bands, water) or settings.ao > 0:
        sky = _sky(world, terrain, settings.ao) if settings.ao > 0 else None
        materials = _layered(world, mesh, bands, water, sky)
    else:
        materials = (mesh.band, *(np.ascontiguousarray(bands[f]) for f in ("color", "kd", "ks", "shininess")),
                     _unit_scales(world, len(bands)))
    args = (*materials, kind, light, light_color, eye, ambient)
    if settings.shading == "phong":  # evaluated per pixel once the rasterizer has drawn them
        world.insert_resource("pixel_shading", PixelShading(tuple(materials), (kind, light, light_color, eye, ambient)))
        return
    if settings.shading == "flat":
        names = ("triangle_colors", "triangle_ambient")
        out = _buffers(world, terrain, names, mesh.n_triangles)
        flat_kernel(mesh.world_pos, mesh.triangles, *args, *out)
        if settings.fog > 0:
            points = _buffers(world, terrain, ("triangle_centroids",), mesh.n_triangles)[0]
            centroids_kernel(mesh.world_pos, mesh.triangles, points)
            haze(world, spans(mesh.n_triangles), points, *out)
    else:
        names = ("vertex_colors", "vertex_ambient")
        out = _buffers(world, terrain, names, mesh.n_vertices)
        live = mesh.work_spans()
        kept = _kept_light(world, mesh.n_vertices)
        key = _light_key(mesh, live, materials, kind, light, light_color, ambient)
        reuse = _same_key(kept.key, key) and not world.changed("mesh", "materials", "light", "settings")
        gouraud_kernel(live, mesh.world_pos, mesh.normals, *args, haze_args(world), *out, kept.rows, kept.diffuse,
                       reuse)
        kept.key = key
    for name in names:
        world.mark_changed(name)


@parallel_kernel
def _drape_kernel(world_pos, su, sv, colormap, band, band_kd, band_ks, band_shininess, colors, kd, ks, shininess):
    """Per vertex: the colormap's pixel at (x * su, z * sv), nearest, and its band's kd, ks and
    shininess."""
    h = colormap.shape[0]
    w = colormap.shape[1]
    for i in prange(world_pos.shape[0]):
        u = min(max(np.int64(np.rint(world_pos[i, 0] * su)), 0), w - 1)
        v = min(max(np.int64(np.rint(world_pos[i, 2] * sv)), 0), h - 1)
        for ch in range(3):
            colors[i, ch] = np.float32(colormap[v, u, ch])
        m = band[i]
        kd[i] = band_kd[m]
        ks[i] = band_ks[m]
        shininess[i] = band_shininess[m]


def drape_scale(cell_size: float, shape: tuple[int, int], colormap: np.ndarray) -> tuple[float, float]:
    """Colormap pixels per world unit along x and z (an image of another size is stretched)."""
    rows, cols = shape
    h, w = colormap.shape[:2]
    return (w - 1) / max(cols - 1, 1) / cell_size, (h - 1) / max(rows - 1, 1) / cell_size


def drape_colors(world_pos: np.ndarray, cell_size: float, shape: tuple[int, int], colormap: np.ndarray) -> np.ndarray:
    """Each vertex's colour from the colormap: the pixel at its place on the map (nearest;
    a colormap of another size than the heightmap is stretched over it), ``(N, 3)`` float32."""
    su, sv = drape_scale(cell_size, shape, colormap)
    n = len(world_pos)
    colors = np.empty((n, 3), np.float32)
    one = np.ones(1, np.float32)
    scratch = np.empty(n, np.float32)
    _drape_kernel(np.ascontiguousarray(world_pos, np.float32), su, sv, np.ascontiguousarray(colormap),
                  np.zeros(n, np.int32), one, one, one, colors, scratch, scratch, scratch)
    return colors


def _draped(world: World, terrain: int, mesh, bands, colormap):
    """The shading's material arguments with the colormap as every vertex's base colour: one
    "band" a vertex (its colour from the map, kd / ks / shininess from its true band), built
    again only when the mesh, the bands or the colormap change."""
    cache = world.resource("drape") if world.has_resource("drape") else None
    n = mesh.n_vertices
    if cache is None or cache[0] is not mesh or cache[1] is not colormap or world.changed("mesh", "materials"):
        buffers = _vertex_materials(cache[2] if cache is not None else None, n)
        su, sv = drape_scale(float(world.get(terrain, "terrain_shape", "cell_size")),
                              world.get(terrain, "heightmap").shape, colormap)
        _drape_kernel(mesh.world_pos, su, sv, colormap, mesh.band,
                      *(np.ascontiguousarray(bands[f], np.float32) for f in ("kd", "ks", "shininess")), *buffers[1:5])
        cache = (mesh, colormap, buffers)
        world.insert_resource("drape", cache)
    return cache[2]


def _vertex_materials(buffers: tuple | None, n: int) -> tuple:
    """The shading's material arguments as one "band" per vertex for ``n`` vertices (band
    indices 0 … n-1, colours (n, 3), kd, ks, shininess, ambient scale): ``buffers`` when they
    hold n, else new (the ambient scale 1)."""
    if buffers is not None and len(buffers[0]) == n:
        return buffers
    return (np.arange(n, dtype=np.int32), np.empty((n, 3), np.float32), *(np.empty(n, np.float32) for _ in range(3)),
            np.ones(n, np.float32))


def tints_water(bands: np.ndarray, level: float) -> bool:
    """Whether shallow water shows its bed (:func:`_layered`): a water plane (``level`` >= 0,
    normalised), a water band with a clear depth, and a band that is not water for the bed."""
    return level >= 0 and bool((bands["water"] & (bands["clear_depth"] > 0)).any()) and bool((~bands["water"]).any())


# A land band's slope limit fades over +-SLOPE_RAMP_DEG: a hard switch would draw the mesh's
# triangles along every cliff.
SLOPE_RAMP_DEG = 3.0


def layers_bands(bands: np.ndarray) -> bool:
    """Whether the bands blend at their edges or give way on steep ground (:func:`band_weights_kernel`):
    a ``blend`` above 0, or a land band's ``max_slope_deg`` under 90."""
    return bool((bands["blend"] > 0).any()) or bool(((bands["max_slope_deg"] < 90.0) & ~bands["water"]).any())


def per_vertex_materials(bands: np.ndarray, level: float) -> bool:
    """Whether a vertex's material is more than its band's (:func:`_layered`)."""
    return tints_water(bands, level) or layers_bands(bands)


def slope_successors(bands: np.ndarray) -> np.ndarray:
    """For each band, the band its share of ground too steep for it goes to: the nearest land
    band after it with a higher ``max_slope_deg``, else the nearest before it, else -1 (none;
    water bands have none and take none). (B,) int32."""
    limit = np.asarray(bands["max_slope_deg"], np.float64)
    land = ~np.asarray(bands["water"])
    out = np.full(len(bands), -1, np.int32)
    for i in range(len(bands)):
        if not land[i]:
            continue
        after = [j for j in range(i + 1, len(bands)) if land[j] and limit[j] > limit[i]]
        before = [j for j in range(i - 1, -1, -1) if land[j] and limit[j] > limit[i]]
        out[i] = (after or before or [-1])[0]
    return out


@inline_kernel
def _keeps(limit, slope):
    """The share of a band with slope limit ``limit`` (degrees) that ground ``slope`` steep keeps."""
    ramp = np.float32(SLOPE_RAMP_DEG)
    return min(max((limit + ramp - slope) / (np.float32(2.0) * ramp), np.float32(0.0)), np.float32(1.0))


@parallel_kernel
def band_weights_kernel(ranges, heights, up_ny, up_to, blend, max_slope, successor, weights):
    """Each point's share of every band (N, B) float32, summing to 1, from its normalised
    height (N,) float32 and the up component of its unit normal (N,) float32, for the points
    in ``ranges`` (M, 2) int64 [start, end) (:func:`spans`).

    By height: the first band whose ``up_to`` the height does not exceed (the hard rule), where
    each band's top edge fades over ``blend`` (centred on the edge) into the bands after it.
    By slope: a land band keeps its share where the ground is at most ``max_slope`` degrees
    steep and passes it (fading over +-SLOPE_RAMP_DEG) to its ``successor``, which keeps what
    its own limit allows and passes on the rest (:func:`slope_successors`); the end of a chain
    keeps everything.
    """
    for span in prange(ranges.shape[0]):
        _weights_span(ranges[span, 0], ranges[span, 1], heights, up_ny, up_to, blend, max_slope, successor, weights)


@uncounted_kernel
def _weights_span(start, end, heights, up_ny, up_to, blend, max_slope, successor, weights):
    """Points ``start`` to ``end - 1`` of :func:`band_weights_kernel`, a kernel of its own
    (:data:`relief.engine.jit.uncounted_kernel`)."""
    n_bands = up_to.shape[0]
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    to_degrees = np.float32(180.0 / np.pi)
    for p in range(start, end):
        _point_weights(p, heights, up_ny, up_to, blend, max_slope, successor, weights, n_bands, zero, one,
                       half, to_degrees)


@inline_kernel
def _point_weights(p, heights, up_ny, up_to, blend, max_slope, successor, weights, n_bands, zero, one, half,
                   to_degrees):
    """Point p's row of :func:`band_weights_kernel`."""
    h = heights[p]
    above = one  # the share of the point above every edge so far
    for m in range(n_bands - 1):
        if blend[m] > zero:
            t = min(max((h - up_to[m]) / blend[m] + half, zero), one)
        else:
            t = one if h > up_to[m] else zero
        t = min(t, above)
        weights[p, m] = above - t
        above = t
    weights[p, n_bands - 1] = above
    slope = np.arccos(min(max(up_ny[p], -one), one)) * to_degrees
    for m in range(n_bands):
        share = weights[p, m]
        if share <= zero or successor[m] < 0:
            continue
        keep = _keeps(max_slope[m], slope)
        if keep >= one:
            continue
        weights[p, m] = share * keep
        share *= one - keep
        q = successor[m]
        for _ in range(n_bands):  # along the chain of successors (each one's limit is higher)
            keep = one if successor[q] < 0 else _keeps(max_slope[q], slope)
            weights[p, q] += share * keep
            share *= one - keep
            if share <= zero:
                break
            q = successor[q]


@parallel_kernel
def _layer_kernel(ranges, heights, up_ny, up_to, blend, max_slope, successor, weights, mix, colors, kd, ks,
                  shininess):
    """Per vertex in ``ranges`` (M, 2) int64: its ``weights`` (:func:`band_weights_kernel`'s
    arguments), then the bands' colours, kd, ks and shininess mixed by them; ``mix`` = (band_color,
    band_kd, band_ks, band_shininess, is_water, clear_depth, bed, level): a water band's colour,
    under the water plane (``level``, normalised; < 0: none), is the bed's (``bed`` (3,)
    float32) fading into the band's as the depth reaches its ``clear_depth``. One kernel for
    both, span by span (a first launch compiled a second parallel loop for the mix)."""
    band_color, band_kd, band_ks, band_shininess, is_water, clear_depth, bed, level = mix
    for span in prange(ranges.shape[0]):
        _weights_span(ranges[span, 0], ranges[span, 1], heights, up_ny, up_to, blend, max_slope, successor, weights)
        _mix_span(ranges[span, 0], ranges[span, 1], weights, heights, band_color, band_kd, band_ks, band_shininess,
                  is_water, clear_depth, bed, level, colors, kd, ks, shininess)


@uncounted_kernel
def _mix_span(start, end, weights, heights, band_color, band_kd, band_ks, band_shininess, is_water, clear_depth, bed,
              level, colors, kd, ks, shininess):
    """Vertices ``start`` to ``end - 1`` of :func:`_layer_kernel`'s mix, a kernel of its own
    (:data:`relief.engine.jit.uncounted_kernel`)."""
    for i in range(start, end):
        _mix_vertex(i, weights, heights, band_color, band_kd, band_ks, band_shininess, is_water, clear_depth, bed,
                    level, colors, kd, ks, shininess)


@inline_kernel
def _mix_vertex(i, weights, heights, band_color, band_kd, band_ks, band_shininess, is_water, clear_depth, bed, level,
                colors, kd, ks, shininess):
    """Vertex i of :func:`_layer_kernel`'s mix."""
    zero = np.float32(0.0)
    r = g = b = d = s = e = zero
    for m in range(weights.shape[1]):
        w = weights[i, m]
        if w <= zero:
            continue
        f = np.float32(1.0)
        if is_water[m] and clear_depth[m] > zero and heights[i] < level:
            f = min((np.float32(level) - heights[i]) / clear_depth[m], np.float32(1.0))
        r += w * (bed[0] + f * (band_color[m, 0] - bed[0]))
        g += w * (bed[1] + f * (band_color[m, 1] - bed[1]))
        b += w * (bed[2] + f * (band_color[m, 2] - bed[2]))
        d += w * band_kd[m]
        s += w * band_ks[m]
        e += w * band_shininess[m]
    colors[i, 0] = r
    colors[i, 1] = g
    colors[i, 2] = b
    kd[i] = d
    ks[i] = s
    shininess[i] = e


def band_arrays(bands: np.ndarray) -> tuple[np.ndarray, ...]:
    """What :func:`band_weights_kernel` takes of the bands: up_to, blend, max_slope_deg (float32)
    and the slope successors."""
    return (*(np.ascontiguousarray(bands[f], np.float32) for f in ("up_to", "blend", "max_slope_deg")),
            slope_successors(bands))


def base_colors(mesh, bands: np.ndarray, level: float) -> np.ndarray | None:
    """Each vertex's base colour as the shading mixes it (bands by height and slope, the
    shallow-water tint), (N, 3) float32 sRGB values, or None when every vertex simply has its
    band's colour (allocates: for exports)."""
    if not per_vertex_materials(bands, level):
        return None
    n = mesh.n_vertices
    materials = _vertex_materials(None, n)
    weights = np.empty((n, len(bands)), np.float32)
    _layer(mesh, bands, level, weights, materials, spans(n))
    return materials[1]


@parallel_kernel
def _occlusion_kernel(ranges, world_pos, sky, inv_spacing, strength, out):
    """Per vertex in ``ranges``: the ambient term's scale, ``1 - strength * (1 - v)`` with v the
    sky ``sky`` (R, C) float32 (samples ``1 / inv_spacing`` apart) sees at the vertex's (x, z),
    bilinear."""
    one = np.float32(1.0)
    k = np.float32(strength)
    for span in prange(ranges.shape[0]):
        for i in range(ranges[span, 0], ranges[span, 1]):
            r, c, fu, fv = clamped_grid_cell(world_pos[i, 0] * np.float32(inv_spacing), world_pos[i, 2] * np.float32(inv_spacing),
                                      sky.shape[0], sky.shape[1])
            top = sky[r, c] + fu * (sky[r, c + 1] - sky[r, c])
            bottom = sky[r + 1, c] + fu * (sky[r + 1, c + 1] - sky[r + 1, c])
            out[i] = one - k * (one - (top + fv * (bottom - top)))


def _layer(mesh, bands, level: float, weights: np.ndarray, materials: tuple, ranges: np.ndarray,
           sky: tuple | None = None) -> None:
    """Fill ``weights`` and the per-vertex ``materials`` (:func:`_vertex_materials`) of the
    vertices of ``mesh`` in ``ranges`` (M, 2); with ``sky`` (:func:`_sky`: grid, spacing,
    strength) their ambient occlusion too (else an ambient scale of 1)."""
    land = np.flatnonzero(~bands["water"])
    bed = np.ascontiguousarray(bands["color"][land[0] if len(land) else 0], np.float32)
    mix = (*(np.ascontiguousarray(bands[f], np.float32) for f in ("color", "kd", "ks", "shininess")),
           np.ascontiguousarray(bands["water"]), np.ascontiguousarray(bands["clear_depth"], np.float32), bed,
           np.float32(level if tints_water(bands, level) else -1.0))
    # the normals' up column read in place (a strided view): a contiguous copy was the whole
    # mesh's column each time, though only the rewritten nodes' rows are read
    _layer_kernel(ranges, mesh.heights, mesh.normals[:, 1], *band_arrays(bands), weights, mix, *materials[1:5])
    if sky is None:
        for start, end in ranges:
            materials[5][start:end] = 1.0
    else:
        grid, spacing, strength = sky
        _occlusion_kernel(ranges, mesh.world_pos, grid, 1.0 / spacing, strength, materials[5])


def _layered(world: World, mesh, bands, level: float, sky: tuple | None = None):
    """The shading's material arguments when a vertex's material is more than its band's: one
    "band" a vertex, its bands mixed by height and slope (:func:`band_weights_kernel`) and, under
    shallow water, tinted by the bed; kd / ks / shininess mixed the same way (for the water's
    glint). Built again when the bands or the water level change, or for a new mesh; when the
    level of detail rewrote some of its nodes in place (or grew its buffers, keeping the
    others where they were), only their vertices."""
    cache: _Layers | None = world.resource("layered") if world.has_resource("layered") else None
    n, b = mesh.n_vertices, len(bands)
    # The sky grid is compared by identity (a new terrain's grid is a new array), its spacing
    # and the strength by value.
    same_sky = (sky is None) if cache is None or cache.sky is None else (
        sky is not None and sky[0] is cache.sky[0] and sky[1:] == cache.sky[1:])
    kept = (cache is not None and cache.level == level and not world.changed("materials")
            and cache.weights.shape[1] == b and same_sky)
    same = kept and cache.mesh is mesh and len(cache.weights) == n
    # a frame mesh that grew keeps its vertices where they were: the data kept for them holds
    grown = kept and not same and mesh.lineage >= 0 and mesh.lineage == cache.lineage and len(cache.weights) <= n
    if same and mesh.revision == cache.revision:
        return cache.buffers  # nothing rewritten since
    if (same or grown) and mesh.revision == cache.revision + 1 and mesh.rewritten is not None:
        ranges = mesh.rewritten  # the nodes built this frame
    else:
        ranges, grown = spans(n), False
    if grown:
        buffers, weights = _vertex_materials(None, n), np.empty((n, b), np.float32)
        m = len(cache.weights)
        for new, old in zip((*buffers[1:], weights), (*cache.buffers[1:], cache.weights), strict=True):
            new[:m] = old
    else:
        buffers = _vertex_materials(cache.buffers if cache is not None else None, n)
        weights = cache.weights if cache is not None and cache.weights.shape == (n, b) else np.empty((n, b), np.float32)
    if len(ranges):
        _layer(mesh, bands, level, weights, buffers, np.ascontiguousarray(ranges, np.int64), sky)
    world.insert_resource("layered", _Layers(mesh, level, buffers, weights, mesh.revision, mesh.lineage, sky))
    return buffers


class _Layers(NamedTuple):
    """What :func:`_layered` keeps between frames: the materials of ``mesh`` at ``revision``."""

    mesh: object
    level: float
    buffers: tuple  # :func:`_vertex_materials`
    weights: np.ndarray  # (N, B) the bands' shares
    revision: int
    lineage: int
    sky: tuple | None  # :func:`_sky`'s (grid, spacing, strength), or None


def _sky(world: World, terrain: int, strength: float) -> tuple:
    """The ambient occlusion's inputs (grid, its sample spacing, strength): the share of the
    sky each sample of the drawn surface sees (:func:`relief.systems.shadow.heightfield.sky_visibility`,
    on every k-th sample of a big map), swept again only when the terrain changes."""
    from relief.systems.shadow.heightfield import AO_LIMIT, field_step, sky_visibility

    shape = world.row("terrain_shape", terrain)
    if world.has(terrain, "lod"):
        lod = world.get(terrain, "lod")
        samples, divisor = lod.samples, lod.divisor
    else:
        samples, divisor = world.get(terrain, "heightmap"), 1.0
    water, top, cell = float(shape["water_level"]), float(shape["max_height"]), float(shape["cell_size"])
    # The samples are kept and compared by identity (a new terrain is a new array: an id could
    # be reused once the old one is freed), the shape's values by value.
    cached = world.resource("sky_visibility") if world.has_resource("sky_visibility") else None
    if cached is None or cached[0] is not samples or cached[1] != (water, top, cell):
        k = field_step(samples.shape, AO_LIMIT)
        y = np.asarray(samples[::k, ::k], np.float32) / np.float32(divisor)
        if water >= 0:
            y = np.maximum(y, np.float32(water))
        cached = (samples, (water, top, cell), sky_visibility(y * np.float32(top), cell * k), cell * k)
        world.insert_resource("sky_visibility", cached)
    return cached[2], cached[3], float(strength)


def _unit_scales(world: World, n: int) -> np.ndarray:
    """An ambient scale of 1 for each of ``n`` bands (no occlusion), kept between frames."""
    ones = world.resource("unit_scales") if world.has_resource("unit_scales") else None
    if ones is None or len(ones) != n:
        ones = np.ones(n, np.float32)
        world.insert_resource("unit_scales", ones)
    return ones


@dataclass
class KeptLight:
    """What the Gouraud kernel keeps between frames so that a frame whose light, materials and
    vertices are the last frame's (the camera alone moved) computes only the highlight and the
    haze (``gouraud_kernel``'s ``reuse``): its rows (4, N) — N·L and N·H scratch, then each
    vertex's shininess and 255 ks — and each vertex's lit colour without the highlight (N, 3);
    ``key`` what they were computed for (:func:`_light_key`)."""

    rows: np.ndarray
    diffuse: np.ndarray
    key: tuple[tuple, tuple] | None = None


def _kept_light(world: World, n: int) -> KeptLight:
    kept = world.resource("kept_light") if world.has_resource("kept_light") else None
    if kept is None or kept.diffuse.shape[0] != n:
        kept = KeptLight(np.empty((4, n), np.float32), np.empty((n, 3), np.float32))
        world.insert_resource("kept_light", kept)
    return kept


def _light_key(mesh, live, materials, kind, light, light_color, ambient) -> tuple[tuple, tuple]:
    """What the kept colours depend on, as (held, values): the objects compared by identity —
    the mesh, its spans and the per-vertex material arrays, held so that they cannot be freed
    and their ids reused — and the rest by value: the mesh's revision, the small (per-band)
    material arrays, the light."""
    small = 4096
    held = (mesh, live, *(m for m in materials if m.size > small))
    values = (mesh.revision, *(m.tobytes() if m.size <= small else None for m in materials), int(kind),
              np.asarray(light, np.float64).tobytes(), np.asarray(light_color, np.float32).tobytes(), float(ambient))
    return held, values


def _same_key(kept: tuple[tuple, tuple] | None, key: tuple[tuple, tuple]) -> bool:
    if kept is None or len(kept[0]) != len(key[0]) or kept[1] != key[1]:
        return False
    return all(x is y for x, y in zip(kept[0], key[0], strict=True))


def _buffers(world: World, entity: int, names: tuple[str, ...], n: int) -> list[np.ndarray]:
    """The entity's (n, 3) float32 colour arrays by name, (re)allocated when the count changes."""
    out = []
    for name in names:
        if world.has(entity, name) and world.get(entity, name).shape == (n, 3):
            out.append(world.get(entity, name))
            continue
        buf = np.zeros((n, 3), np.float32)
        world.put(entity, name, buf)
        out.append(buf)
    return out


def install(world: World) -> None:
    """The shading plugin: the terrain's lit and ambient-only colours, per vertex and per triangle."""
    for name in ("vertex_colors", "vertex_ambient", "triangle_colors", "triangle_ambient", "triangle_centroids"):
        world.register_array(name)
    world.insert_resource("pixel_shading", None)


# The per-pixel shading runs in the raster stage, after the rasterizer (the app lists this
# plugin after the raster's) and before the sky.
SYSTEMS = (("shading", shading_system), ("raster", phong_system))
