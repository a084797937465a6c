"""Shading: the DESIGN.md lighting formula per vertex (Gouraud) or per triangle (flat).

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

import numpy as np
from numba import prange

from relief.engine.components import LIGHT_POINT
from relief.engine.jit import inline_kernel, parallel_kernel
from relief.engine.world import World
from relief.systems.atmosphere import centroids_kernel, haze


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
def _shade(px, py, pz, nx, ny, nz, m, band_color, band_kd, band_ks, band_shininess,
           light_kind, lx, ly, lz, light_color, ex, ey, ez, ambient, out, out_ambient, i):
    """The formula for one point, in float32 (all scalar arguments are float32)."""
    zero = np.float32(0.0)
    if light_kind == LIGHT_POINT:
        lx, ly, lz = _unit_towards(lx, ly, lz, px, py, pz)
    vx, vy, vz = _unit_towards(ex, ey, ez, px, py, pz)
    ndl = nx * lx + ny * ly + nz * lz
    diffuse = zero
    s = zero
    if ndl > zero:
        diffuse = band_kd[m] * ndl
        hx = lx + vx
        hy = ly + vy
        hz = lz + vz
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        if hn > zero:
            ndh = (nx * hx + ny * hy + nz * hz) / hn
            if ndh > zero:
                s = np.float32(255.0) * band_ks[m] * np.exp2(band_shininess[m] * np.log2(ndh))
    top = np.float32(255.0)
    for ch in range(3):
        base = band_color[m, ch]
        c = light_color[ch]
        out[i, ch] = min(max(base * (ambient + diffuse * c) + s * c, zero), top)
        out_ambient[i, ch] = min(max(base * ambient, zero), top)


@parallel_kernel
def gouraud_kernel(world_pos, normals, band, band_color, band_kd, band_ks, band_shininess,
                   light_kind, light, light_color, eye, ambient, out, out_ambient):
    """Lit colour of every vertex.

    Parameters
    ----------
    world_pos, normals : (N, 3) float32
    band : (N,) int32, material band per vertex
    band_color : (B, 3) float32; band_kd, band_ks, band_shininess : (B,) float32
    light_kind : int, LIGHT_DIRECTIONAL or LIGHT_POINT
    light : (3,) float64, unit vector to the light (directional) or light position (point)
    light_color : (3,) float32, light colour over 255
    eye : (3,) float64, camera position
    ambient : float
    out, out_ambient : (N, 3) float32, lit and ambient-only colours
    """
    lx, ly, lz = np.float32(light[0]), np.float32(light[1]), np.float32(light[2])
    ex, ey, ez = np.float32(eye[0]), np.float32(eye[1]), np.float32(eye[2])
    amb = np.float32(ambient)
    for i in prange(world_pos.shape[0]):
        _shade(world_pos[i, 0], world_pos[i, 1], world_pos[i, 2], normals[i, 0], normals[i, 1], normals[i, 2],
               band[i], band_color, band_kd, band_ks, band_shininess, light_kind, lx, ly, lz, light_color,
               ex, ey, ez, amb, out, out_ambient, i)


@parallel_kernel
def flat_kernel(world_pos, triangles, band, band_color, band_kd, band_ks, band_shininess,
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
        _shade(px, py, pz, nx, ny, nz, band[a], band_color, band_kd, band_ks, band_shininess,
               light_kind, lx, ly, lz, light_color, ex, ey, ez, amb, out, out_ambient, t)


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
    elif tints_water(bands, water):
        materials = _watered(world, mesh, bands, water)
    else:
        materials = (mesh.band, *(np.ascontiguousarray(bands[f]) for f in ("color", "kd", "ks", "shininess")))
    args = (*materials, kind, light, light_color, eye, ambient)
    if settings.shading == "flat":
        names = ("triangle_colors", "triangle_ambient")
        out = _buffers(world, terrain, names, mesh.n_triangles)
        flat_kernel(mesh.world_pos, mesh.triangles, *args, *out)
        if settings.fog > 0:
            points = _buffers(world, terrain, ("triangle_centroids",), mesh.n_triangles)[0]
            centroids_kernel(mesh.world_pos, mesh.triangles, points)
            haze(world, points, *out)
    else:
        names = ("vertex_colors", "vertex_ambient")
        out = _buffers(world, terrain, names, mesh.n_vertices)
        gouraud_kernel(mesh.world_pos, mesh.normals, *args, *out)
        haze(world, mesh.world_pos, *out)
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
                      *(np.ascontiguousarray(bands[f], np.float32) for f in ("kd", "ks", "shininess")), *buffers[1:])
        cache = (mesh, colormap, buffers)
        world.insert_resource("drape", cache)
    return cache[2]


def _vertex_materials(buffers: tuple | None, n: int) -> tuple:
    """The shading's material arguments as one "band" per vertex for ``n`` vertices (band
    indices 0 … n-1, colours (n, 3), kd, ks, shininess): ``buffers`` when they hold n, else new."""
    if buffers is not None and len(buffers[0]) == n:
        return buffers
    return (np.arange(n, dtype=np.int32), np.empty((n, 3), np.float32), *(np.empty(n, np.float32) for _ in range(3)))


def tints_water(bands: np.ndarray, level: float) -> bool:
    """Whether shallow water shows its bed (:func:`_watered`): a water plane (``level`` >= 0,
    normalised), a water band with a clear depth, and a band that is not water for the bed."""
    return level >= 0 and bool((bands["water"] & (bands["clear_depth"] > 0)).any()) and bool((~bands["water"]).any())


@parallel_kernel
def _water_kernel(heights, band, band_color, is_water, clear_depth, bed, level, colors):
    """Per vertex: its band's colour, or under the water plane, for a water band, the bed's
    (``bed`` (3,) float32) fading into the band's as the depth ``level - height`` reaches its
    ``clear_depth`` (normalised heights)."""
    for i in prange(heights.shape[0]):
        m = band[i]
        f = np.float32(1.0)
        if is_water[m] and clear_depth[m] > np.float32(0.0) and heights[i] < level:
            f = min((np.float32(level) - heights[i]) / clear_depth[m], np.float32(1.0))
        for ch in range(3):
            colors[i, ch] = bed[ch] + f * (band_color[m, ch] - bed[ch])


def _watered(world: World, mesh, bands, level: float):
    """The shading's material arguments with shallow water showing its bed: one "band" a vertex
    (its colour tinted by depth, kd / ks / shininess its band's, for the surface's glint), built
    again only when the mesh, the bands or the water level change."""
    cache = world.resource("watered") if world.has_resource("watered") else None
    n = mesh.n_vertices
    if cache is None or cache[0] is not mesh or cache[1] != level or world.changed("mesh", "materials"):
        buffers = _vertex_materials(cache[2] if cache is not None else None, n)
        land = np.flatnonzero(~bands["water"])
        bed = np.ascontiguousarray(bands["color"][land[0]], np.float32)
        _water_kernel(mesh.heights, mesh.band, np.ascontiguousarray(bands["color"], np.float32),
                      np.ascontiguousarray(bands["water"]), np.ascontiguousarray(bands["clear_depth"], np.float32),
                      bed, np.float32(level), buffers[1])
        for f, out in zip(("kd", "ks", "shininess"), buffers[2:], strict=True):
            np.take(np.ascontiguousarray(bands[f], np.float32), mesh.band, out=out)
        cache = (mesh, level, buffers)
        world.insert_resource("watered", cache)
    return cache[2]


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


SYSTEMS = (("shading", shading_system),)
