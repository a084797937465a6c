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
def _shade(px, py, pz, nx, ny, nz, br, bg, bb, kd, ks, shininess, light_kind, light, eye, ambient, out, i):
    if light_kind == LIGHT_POINT:
        lx = light[0] - px
        ly = light[1] - py
        lz = light[2] - pz
        ln = np.sqrt(lx * lx + ly * ly + lz * lz)
        if ln > 0.0:
            lx /= ln
            ly /= ln
            lz /= ln
    else:
        lx = light[0]
        ly = light[1]
        lz = light[2]
    vx = eye[0] - px
    vy = eye[1] - py
    vz = eye[2] - pz
    vn = np.sqrt(vx * vx + vy * vy + vz * vz)
    if vn > 0.0:
        vx /= vn
        vy /= vn
        vz /= vn
    ndl = nx * lx + ny * ly + nz * lz
    diffuse = 0.0
    specular = 0.0
    if ndl > 0.0:
        diffuse = kd * ndl
        hx = lx + vx
        hy = ly + vy
        hz = lz + vz
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        if hn > 0.0:
            ndh = (nx * hx + ny * hy + nz * hz) / hn
            if ndh > 0.0:
                specular = ks * ndh**shininess
    k = ambient + diffuse
    s = 255.0 * specular
    out[i, 0] = np.float32(min(max(br * k + s, 0.0), 255.0))
    out[i, 1] = np.float32(min(max(bg * k + s, 0.0), 255.0))
    out[i, 2] = np.float32(min(max(bb * k + s, 0.0), 255.0))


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
    for i in prange(world_pos.shape[0]):
        m = band[i]
        _shade(np.float64(world_pos[i, 0]), np.float64(world_pos[i, 1]), np.float64(world_pos[i, 2]),
               np.float64(normals[i, 0]), np.float64(normals[i, 1]), np.float64(normals[i, 2]),
               np.float64(band_color[m, 0]), np.float64(band_color[m, 1]), np.float64(band_color[m, 2]),
               np.float64(band_kd[m]), np.float64(band_ks[m]), np.float64(band_shininess[m]),
               light_kind, light, eye, ambient, out, i)


@parallel_kernel
def flat_kernel(world_pos, triangles, band, band_color, band_kd, band_ks, band_shininess,
                light_kind, light, eye, ambient, out):
    """Lit colour of every triangle: face normal, centroid, material of the first vertex.

    ``triangles`` is (T, 3) int32; ``out`` is (T, 3) float32; other arguments as in
    :func:`gouraud_kernel`.
    """
    for t in prange(triangles.shape[0]):
        a = triangles[t, 0]
        b = triangles[t, 1]
        c = triangles[t, 2]
        ax = np.float64(world_pos[a, 0])
        ay = np.float64(world_pos[a, 1])
        az = np.float64(world_pos[a, 2])
        ux = world_pos[b, 0] - ax
        uy = world_pos[b, 1] - ay
        uz = world_pos[b, 2] - az
        vx = world_pos[c, 0] - ax
        vy = world_pos[c, 1] - ay
        vz = world_pos[c, 2] - az
        nx = uy * vz - uz * vy
        ny = uz * vx - ux * vz
        nz = ux * vy - uy * vx
        nn = np.sqrt(nx * nx + ny * ny + nz * nz)
        if nn > 0.0:
            nx /= nn
            ny /= nn
            nz /= nn
        px = (ax + world_pos[b, 0] + world_pos[c, 0]) / 3.0
        py = (ay + world_pos[b, 1] + world_pos[c, 1]) / 3.0
        pz = (az + world_pos[b, 2] + world_pos[c, 2]) / 3.0
        m = band[a]
        _shade(px, py, pz, nx, ny, nz,
               np.float64(band_color[m, 0]), np.float64(band_color[m, 1]), np.float64(band_color[m, 2]),
               np.float64(band_kd[m]), np.float64(band_ks[m]), np.float64(band_shininess[m]),
               light_kind, light, eye, ambient, out, t)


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
    args = (mesh.band, bands["color"], bands["kd"], bands["ks"], bands["shininess"], kind, light, eye, ambient)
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
