"""Camera and projection matrices, column-vector convention (``clip = M @ world``).

``view_from_world`` equals ``gluLookAt`` and ``clip_from_view`` equals ``gluPerspective``, so the
image matches OpenGL's: screen x to the right, y up, no mirroring.
"""

from __future__ import annotations

import math

import numpy as np

from relief.engine.jit import inline_kernel


def _unit(x: float, y: float, z: float, what) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    if not math.isfinite(n) or n == 0.0:
        raise ValueError(f"cannot normalise vector {list(what)}")
    return x / n, y / n, z / n


def look_at(position, target, up) -> np.ndarray:
    """The ``gluLookAt`` matrix (4x4 float64).

    If ``up`` is parallel to the view direction, a perpendicular up is chosen instead of
    producing NaNs (a camera looking straight down with ``up = +y`` is a common case).
    In plain floats: numpy's cross products and norms on 3-vectors took 0.1 ms, a camera's
    every frame.
    """
    ex, ey, ez = (float(v) for v in position)
    tx, ty, tz = (float(v) for v in target)
    ux, uy, uz = (float(v) for v in up)
    f = (tx - ex, ty - ey, tz - ez)
    fx, fy, fz = _unit(*f, what=f)
    sx, sy, sz = fy * uz - fz * uy, fz * ux - fx * uz, fx * uy - fy * ux
    if math.sqrt(sx * sx + sy * sy + sz * sz) < 1e-9 * max(1.0, math.sqrt(ux * ux + uy * uy + uz * uz)):
        # Degenerate up: use the world axis least aligned with the view direction.
        mags = (abs(fx), abs(fy), abs(fz))
        ax = [0.0, 0.0, 0.0]
        ax[mags.index(min(mags))] = 1.0
        sx, sy, sz = fy * ax[2] - fz * ax[1], fz * ax[0] - fx * ax[2], fx * ax[1] - fy * ax[0]
    sx, sy, sz = _unit(sx, sy, sz, what=(sx, sy, sz))
    ux, uy, uz = sy * fz - sz * fy, sz * fx - sx * fz, sx * fy - sy * fx
    return np.array([[sx, sy, sz, -(sx * ex + sy * ey + sz * ez)],
                     [ux, uy, uz, -(ux * ex + uy * ey + uz * ez)],
                     [-fx, -fy, -fz, fx * ex + fy * ey + fz * ez],
                     [0.0, 0.0, 0.0, 1.0]])


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """The ``gluPerspective`` matrix (4x4 float64)."""
    if not (0.0 < fov_y_deg < 180.0):
        raise ValueError(f"fov_y must be in (0, 180) degrees, got {fov_y_deg}")
    if not (0.0 < near < far):
        raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
    if aspect <= 0.0:
        raise ValueError(f"aspect must be positive, got {aspect}")
    f = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def frustum_planes(clip_from_world: np.ndarray) -> np.ndarray:
    """The six planes (a, b, c, d) of the view frustum, ``a*x + b*y + c*z + d >= 0`` inside.

    Gribb–Hartmann extraction from the rows of ``clip_from_world``; order: left, right,
    bottom, top, near, far. Planes are normalised so ``d`` is a distance.
    """
    m = np.asarray(clip_from_world, dtype=np.float64)
    r0, r1, r2, r3 = m
    planes = np.array([r3 + r0, r3 - r0, r3 + r1, r3 - r1, r3 + r2, r3 - r2])
    norms = np.linalg.norm(planes[:, :3], axis=1, keepdims=True)
    return planes / np.where(norms == 0.0, 1.0, norms)


def orbit_position(target, distance: float, yaw: float, pitch: float) -> np.ndarray:
    """A point ``distance`` from ``target`` at ``yaw`` (around +y, radians from +z towards +x)
    and ``pitch`` (radians above the horizontal)."""
    cp = np.cos(pitch)
    offset = np.array([np.sin(yaw) * cp, np.sin(pitch), np.cos(yaw) * cp]) * distance
    return np.asarray(target, dtype=np.float64) + offset


def orbit_angles(position, target) -> tuple[float, float, float]:
    """Inverse of :func:`orbit_position`: ``(distance, yaw, pitch)``."""
    d = np.asarray(position, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    dist = float(np.linalg.norm(d))
    if dist == 0.0:
        return 0.0, 0.0, 0.0
    pitch = float(np.arcsin(np.clip(d[1] / dist, -1.0, 1.0)))
    yaw = float(np.arctan2(d[0], d[2]))
    return dist, yaw, pitch


def orbit_azimuth(orbit, time_s: float) -> float:
    """Azimuth at ``time_s`` of an orbit record (engine.components.ORBIT) that started at
    ``orbit['t0']`` from ``orbit['azimuth0']``. Azimuths are radians around +y from +z towards
    +x, so counter-clockwise seen from above means a decreasing azimuth."""
    turn = 2.0 * np.pi * (time_s - float(orbit["t0"])) / float(orbit["period_s"])
    return float(orbit["azimuth0"]) + (turn if orbit["clockwise"] else -turn)


def grid_cell(u: float, v: float, rows: int, cols: int) -> tuple[int, int, float, float] | None:
    """The cell of a ``rows x cols`` sample grid holding grid point (u = column, v = row) and
    the fractions across it, (r0, c0, fu, fv); None off the grid."""
    if not (0.0 <= u <= cols - 1 and 0.0 <= v <= rows - 1):
        return None
    c0, r0 = min(int(u), cols - 2), min(int(v), rows - 2)
    return r0, c0, u - c0, v - r0


@inline_kernel
def clamped_grid_cell(u, v, rows, cols):
    """:func:`grid_cell` for kernels, clamped to the grid instead of None off it: the cell's
    first row and column and the position's fractions within it (float32 in, float32 out;
    float64 in, float64 out)."""
    u = min(max(u, np.float32(0.0)), np.float32(cols - 1))
    v = min(max(v, np.float32(0.0)), np.float32(rows - 1))
    c = min(np.int64(u), cols - 2)
    r = min(np.int64(v), rows - 2)
    return r, c, u - np.float32(c), v - np.float32(r)


def bilinear(patch, fu: float, fv: float):
    """Bilinear interpolation in a 2x2 ``patch`` (rows, then columns) at fractions fu, fv."""
    top = patch[0, 0] * (1 - fu) + patch[0, 1] * fu
    bottom = patch[1, 0] * (1 - fu) + patch[1, 1] * fu
    return top * (1 - fv) + bottom * fv
