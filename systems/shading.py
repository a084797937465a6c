"""Shading: the DESIGN.md lighting formula per vertex (Gouraud) or per triangle (flat).

For unit normal N, unit vector to the light L, unit vector to the eye V, H = normalize(L + V)::

    diffuse  = kd * max(0, N·L)
    specular = ks * max(0, N·H) ** shininess      (0 where N·L <= 0)
    rgb      = clamp(base_rgb * (ambient + diffuse) + 255 * specular, 0, 255)

A directional light's L is ``-normalize(direction)``; a point light's ``normalize(position - p)``.
Colours are float32 in [0, 255]; the rasterizer interpolates and rounds them.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from engine.jit import inline_kernel, parallel_kernel
from engine.world import World

LIGHT_DIRECTIONAL = 0
LIGHT_POINT = 1


@inline_kernel
def _shade(px, py, pz, nx, ny, nz, m, band_color, band_kd, band_ks, band_shininess,
           light_kind, lx, ly, lz, ex, ey, ez, ambient, out, i):
    """The formula for one point, in float32 (all scalar arguments are float32)."""
    zero = np.float32(0.0)
    one = np.float32(1.0)
    if light_kind == LIGHT_POINT:
        lx = lx - px
        ly = ly - py
        lz = lz - pz
        ln = np.sqrt(lx * lx + ly * ly + lz * lz)
        if ln > zero:
            inv = one / ln
            lx *= inv
            ly *= inv
            lz *= inv
    vx = ex - px
    vy = ey - py
    vz = ez - pz
    vn = np.sqrt(vx * vx + vy * vy + vz * vz)
    if vn > zero:
        inv = one / vn
        vx *= inv
        vy *= inv
        vz *= inv
    ndl = nx * lx + ny * ly + nz * lz
    k = ambient
    s = zero
    if ndl > zero:
        k += band_kd[m] * ndl
        hx = lx + vx
        hy = ly + vy
        hz = lz + vz
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        if hn > zero:
            ndh = (nx * hx + ny * hy + nz * hz) / hn
            if ndh > zero:
                s = np.float32(255.0) * band_ks[m] * np.exp2(band_shininess[m] * np.log2(ndh))
    top = np.float32(255.0)
    out[i, 0] = min(max(band_color[m, 0] * k + s, zero), top)
    out[i, 1] = min(max(band_color[m, 1] * k + s, zero), top)
    out[i, 2] = min(max(band_color[m, 2] * k + s, zero), top)


@parallel_kernel
def gouraud_kernel(world_pos, normals, band, band_color, band_kd, band_ks, band_shininess,
                   light_kind, light, eye, ambient, out):
    """Lit colour of every vertex.

    Parameters
    ----------
    world_pos, normals : (N, 3) float32
    band : (N,) int32, material band per vertex
    band_color : (B, 3) float32; band_kd, band_ks, band_shininess : (B,) float32
    light_kind : int, LIGHT_DIRECTIONAL or LIGHT_POINT
    light : (3,) float64, unit vector to the light (directional) or light position (point)
    eye : (3,) float64, camera position
    ambient : float
    out : (N, 3) float32
    """
    lx, ly, lz = np.float32(light[0]), np.float32(light[1]), np.float32(light[2])
    ex, ey, ez = np.float32(eye[0]), np.float32(eye[1]), np.float32(eye[2])
    amb = np.float32(ambient)
    for i in prange(world_pos.shape[0]):
        _shade(world_pos[i, 0], world_pos[i, 1], world_pos[i, 2], normals[i, 0], normals[i, 1], normals[i, 2],
               band[i], band_color, band_kd, band_ks, band_shininess, light_kind, lx, ly, lz, ex, ey, ez, amb, out, i)


@parallel_kernel
def flat_kernel(world_pos, triangles, band, band_color, band_kd, band_ks, band_shininess,
                light_kind, light, eye, ambient, out):
    """Lit colour of every triangle: face normal, centroid, material of the first vertex.

    ``triangles`` is (T, 3) int32; ``out`` is (T, 3) float32; other arguments as in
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
               light_kind, lx, ly, lz, ex, ey, ez, amb, out, t)


def light_vector(kind: int, direction: np.ndarray, position: np.ndarray) -> np.ndarray:
    """What the kernels take as ``light``: L for a directional light, the position for a point."""
    if kind == LIGHT_POINT:
        return np.asarray(position, np.float64)
    d = np.asarray(direction, np.float64)
    return -d / np.linalg.norm(d)


def shading_system(world: World) -> None:
    """Recompute vertex (or triangle) colours when the mesh, materials, light or camera changed."""
    terrain = world.resource("scene").terrain
    if not world.has(terrain, "mesh"):
        return
    settings = world.resource("settings")
    if not world.changed("mesh", "materials", "light", "camera", "settings"):
        return
    mesh = world.get(terrain, "mesh")
    bands = world.get(terrain, "materials")
    cam = world.resource("scene").camera
    eye = np.asarray(world.get(cam, "camera", "position"), np.float64)
    lt = world.resource("scene").light
    kind = int(world.get(lt, "light", "kind"))
    light = light_vector(kind, world.get(lt, "light", "direction"), world.get(lt, "light", "position"))
    ambient = float(world.get(lt, "light", "ambient"))
    args = (mesh.band, *(np.ascontiguousarray(bands[f]) for f in ("color", "kd", "ks", "shininess")),
            kind, light, eye, ambient)
    if settings.shading == "flat":
        out = _buffer(world, terrain, "triangle_colors", (mesh.n_triangles, 3))
        flat_kernel(mesh.world_pos, mesh.triangles, *args, out)
        world.mark_changed("triangle_colors")
    else:
        out = _buffer(world, terrain, "vertex_colors", (mesh.n_vertices, 3))
        gouraud_kernel(mesh.world_pos, mesh.normals, *args, out)
        world.mark_changed("vertex_colors")


def _buffer(world: World, entity: int, name: str, shape: tuple[int, int]) -> np.ndarray:
    if world.has(entity, name):
        buf = world.get(entity, name)
        if buf.shape == shape:
            return buf
        world.replace(entity, name, np.zeros(shape, np.float32))
    else:
        world.insert(entity, name, np.zeros(shape, np.float32))
    return world.get(entity, name)
