"""A slow, plain-numpy ray-casting reference for hard shadows of a directional or point light, and the
measurements that compare a render's shadows with it (shared by the tests and
``tools/shadow_truth.py``).

A render's shadow test is read back from three frames of the same scene: shadows on, shadows
off, and the light's colour black (ambient only). A pixel can show a shadow where the last two
differ; it is shadowed where the first differs from the second. The reference casts a ray
from each such pixel's world position (from the depth buffer) towards the light over the
surface the mesh draws (triangles split along (r, c)–(r+1, c+1), water flattened) and calls the
pixel hidden when the ray passes under the surface anywhere.
"""

from __future__ import annotations

import numpy as np

from relief.engine.app import build_world, core_schedule
from relief.engine.components import LIGHT_POINT
from relief.engine.preset import apply_overrides

STEP_CELLS = 0.2  # the ray's step, in cells, along the ground


def surface_heights(world) -> tuple[np.ndarray, float]:
    """The drawn surface's world heights (R, C) and the cell size."""
    terrain = world.resource("scene").terrain
    shape = world.row("terrain_shape", terrain)
    h = np.asarray(world.get(terrain, "heightmap"), np.float64)
    water = float(shape["water_level"])
    if water >= 0:
        h = np.maximum(h, water)
    return h * float(shape["max_height"]), float(shape["cell_size"])


def surface_at(y: np.ndarray, cell: float, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The triangulated surface's height at world (x, z); -inf off the map."""
    rows, cols = y.shape
    u = x / cell
    v = z / cell
    inside = (u >= 0) & (v >= 0) & (u <= cols - 1) & (v <= rows - 1)
    c = np.clip(np.floor(u).astype(np.int64), 0, cols - 2)
    r = np.clip(np.floor(v).astype(np.int64), 0, rows - 2)
    fu = np.clip(u - c, 0, 1)
    fv = np.clip(v - r, 0, 1)
    y00, y01, y10, y11 = y[r, c], y[r, c + 1], y[r + 1, c], y[r + 1, c + 1]
    upper = fu >= fv
    out = np.where(upper, y00 + fu * (y01 - y00) + fv * (y11 - y01), y00 + fv * (y10 - y00) + fu * (y11 - y10))
    return np.where(inside, out, -np.inf)


def faces_away(y: np.ndarray, cell: float, x: np.ndarray, z: np.ndarray, to_light: np.ndarray) -> np.ndarray:
    """True where the triangle under world (x, z) is turned away from the light (N·L <= 0);
    ``to_light`` (3,), or (N, 3) one per point."""
    to_light = np.asarray(to_light, np.float64).T
    rows, cols = y.shape
    u = x / cell
    v = z / cell
    c = np.clip(np.floor(u).astype(np.int64), 0, cols - 2)
    r = np.clip(np.floor(v).astype(np.int64), 0, rows - 2)
    upper = (u - c) >= (v - r)
    y00, y01, y10, y11 = y[r, c], y[r, c + 1], y[r + 1, c], y[r + 1, c + 1]
    gx = np.where(upper, y01 - y00, y11 - y10) / cell
    gz = np.where(upper, y11 - y01, y10 - y00) / cell
    return to_light[1] - gx * to_light[0] - gz * to_light[2] <= 0


def ray_cast_hidden_point(y: np.ndarray, cell: float, points: np.ndarray, light: np.ndarray,
                          faces: bool = True) -> np.ndarray:
    """As :func:`ray_cast_hidden` for a point light at world ``light``: each point's ray runs
    towards the light and ends there. Points off the map (a skirt's pixel at its edge, at height
    -inf) are lit."""
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        out = np.zeros(len(points), bool)
        out[finite] = ray_cast_hidden_point(y, cell, points[finite], light, faces)
        return out
    d = np.asarray(light, np.float64)[None, :] - points
    dist = np.linalg.norm(d, axis=1)
    lt = d / np.maximum(dist, 1e-12)[:, None]
    hidden = faces_away(y, cell, points[:, 0], points[:, 2], lt) if faces else np.zeros(len(points), bool)
    horizontal = np.hypot(lt[:, 0], lt[:, 2])
    reach = np.hypot(d[:, 0], d[:, 2])  # the light's ground distance: the ray ends there
    flat = horizontal < 1e-12
    ax = np.where(flat, 0.0, lt[:, 0] / np.maximum(horizontal, 1e-12))
    az = np.where(flat, 0.0, lt[:, 2] / np.maximum(horizontal, 1e-12))
    rise = np.where(flat, 0.0, lt[:, 1] / np.maximum(horizontal, 1e-12))
    top = float(y.max())
    eps = 1e-6 * max(top - float(y.min()), 1.0)
    near = np.arange(1, 20) * (0.05 * STEP_CELLS * cell)
    steps = iter(near)
    alive = np.flatnonzero(~hidden & ~flat)
    t = float(next(steps))
    while len(alive):
        p = points[alive]
        ray = p[:, 1] + t * rise[alive]
        ground = surface_at(y, cell, p[:, 0] + t * ax[alive], p[:, 2] + t * az[alive])
        blocked = (ground > ray + eps) & (t < reach[alive])
        hidden[alive[blocked]] = True
        done = blocked | (ground == -np.inf) | (ray > top) | (t >= reach[alive])
        alive = alive[~done]
        t = float(next(steps, t + STEP_CELLS * cell))
    return hidden


def ray_cast_hidden(y: np.ndarray, cell: float, points: np.ndarray, to_light: np.ndarray,
                    faces: bool = True) -> np.ndarray:
    """For world points (N, 3) on the surface: True where the face under the point is turned
    away from the light (unless not ``faces``: at a sample that depends on which face is taken)
    or the ray towards the light passes under the surface."""
    lt = np.asarray(to_light, np.float64) / np.linalg.norm(to_light)
    horizontal = np.hypot(lt[0], lt[2])
    hidden = faces_away(y, cell, points[:, 0], points[:, 2], lt) if faces else np.zeros(len(points), bool)
    if horizontal < 1e-12:
        return hidden
    ax, az = lt[0] / horizontal, lt[2] / horizontal
    rise = lt[1] / horizontal  # per unit of ground distance
    top = float(y.max())
    eps = 1e-6 * max(top - float(y.min()), 1.0)
    # Steps of STEP_CELLS, and finer ones within the first cell, so that a point near the edge of
    # a face turned away from the light (which shadows itself at once) is not stepped over.
    near = np.arange(1, 20) * (0.05 * STEP_CELLS * cell)
    steps = iter(near)
    alive = np.flatnonzero(~hidden)
    t = float(next(steps))
    while len(alive):
        p = points[alive]
        ray = p[:, 1] + t * rise
        ground = surface_at(y, cell, p[:, 0] + t * ax, p[:, 2] + t * az)
        blocked = ground > ray + eps
        hidden[alive[blocked]] = True
        done = blocked | (ground == -np.inf) | (ray > top)
        alive = alive[~done]
        t = float(next(steps, t + STEP_CELLS * cell))
    return hidden


def world_points(depth: np.ndarray, clip_from_view: np.ndarray, view_from_world: np.ndarray) -> np.ndarray:
    """The world position (H, W, 3) of every pixel centre from the depth buffer (view distance)."""
    height, width = depth.shape
    j, i = np.mgrid[0:height, 0:width]
    x_ndc = (i + 0.5) / width * 2.0 - 1.0
    y_ndc = 1.0 - (j + 0.5) / height * 2.0
    w = np.where(np.isfinite(depth), depth, 0.0).astype(np.float64)
    p = clip_from_view
    zv = -w
    xv = (x_ndc * w - p[0, 2] * zv) / p[0, 0]
    yv = (y_ndc * w - p[1, 2] * zv) / p[1, 1]
    view = np.stack([xv, yv, zv, np.ones_like(w)], axis=-1)
    return (view @ np.linalg.inv(view_from_world).T)[..., :3]


def on_surface(points: np.ndarray, eye: np.ndarray, y: np.ndarray, cell: float) -> np.ndarray:
    """``points`` (N, 3) moved along their view rays from ``eye`` onto the triangulated surface:
    the depth buffer's float32 distances put them up to ~1e-4 of the distance off it, which
    near a triangle's edge is the neighbour's side. Bisection where the surface is bracketed
    within 1e-3 of the distance; then every point is put at the surface's height where it is."""
    d = points - eye
    lo = eye + d * (1.0 - 1e-3)
    hi = eye + d * (1.0 + 1e-3)

    def above(p):
        return p[:, 1] - surface_at(y, cell, p[:, 0], p[:, 2])

    f_lo, f_hi = above(lo), above(hi)
    ok = (f_lo > 0) & (f_hi < 0)
    a, b = lo[ok], hi[ok]
    for _ in range(40):
        mid = 0.5 * (a + b)
        up = above(mid) > 0
        a = np.where(up[:, None], mid, a)
        b = np.where(up[:, None], b, mid)
    out = points.copy()
    out[ok] = 0.5 * (a + b)
    # The level of detail draws a coarser surface: its pixels are tested (and judged here) at
    # the full-resolution surface below or above them.
    out[:, 1] = surface_at(y, cell, out[:, 0], out[:, 2])
    return out


def _frame(preset: dict):
    world = build_world(preset)
    core_schedule().run(world)
    return world


# Where compare() looks for a true shadow around a speck the reference lights: rings of these
# radii (in cells) and directions.
NEAR_RADII = (0.125, 0.25, 0.5, 0.75, 1.0)
NEAR_DIRECTIONS = 16


def compare(preset: dict, sample: int | None = None, seed: int = 0) -> dict:
    """Render ``preset`` (a directional light, hard shadows wanted) and compare its shadows
    with the ray-cast reference: shaded percentages of the pixels that can show a shadow, the
    fraction that disagree, the isolated shadowed specks amid lit pixels, and of those the
    reference lights at the point, how many lie within a cell of a true shadow
    (``edge_specks``) and how many have none that near (``acne``).
    ``sample`` compares a random subset of that many pixels (the speck count uses all)."""
    on = _frame(preset)
    fb_on = on.resource("framebuffer").astype(np.int16)
    depth = on.resource("depth").copy()
    fb_off = _frame(apply_overrides(preset, ["render.shadows=false"], "compare")).resource("framebuffer").astype(np.int16)
    dark = _frame(apply_overrides(preset, ["render.shadows=false", "light.color=[0, 0, 0]"], "compare"))
    fb_dark = dark.resource("framebuffer").astype(np.int16)
    terrain = np.isfinite(depth)
    sensitive = terrain & (np.abs(fb_off - fb_dark).max(-1) > 2)
    shadowed = sensitive & (np.abs(fb_on - fb_off).max(-1) > 2)
    cam = on.row("camera")
    pts = world_points(depth, cam["clip_from_view"], cam["view_from_world"])
    y, cell = surface_heights(on)
    light = on.row("light")
    if int(light["kind"]) == LIGHT_POINT:
        position = np.asarray(light["position"], np.float64)

        def hidden_at(p):
            return ray_cast_hidden_point(y, cell, p, position)
    else:
        to_light = -np.asarray(light["direction"], np.float64)

        def hidden_at(p):
            return ray_cast_hidden(y, cell, p, to_light)
    idx = np.flatnonzero(sensitive)
    if sample is not None and len(idx) > sample:
        idx = np.random.default_rng(seed).choice(idx, sample, replace=False)
    eye = np.asarray(cam["position"], np.float64)
    pts = pts.reshape(-1, 3)
    truth = hidden_at(on_surface(pts[idx], eye, y, cell))
    ours = shadowed.reshape(-1)[idx]
    # Acne: a shadowed pixel whose 8 neighbours can all show a shadow and are all lit, where
    # the reference sees the light.
    pad_s = np.pad(shadowed, 1)
    pad_v = np.pad(sensitive, 1)
    lit_around = np.ones_like(shadowed)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            if dj or di:
                nb = (slice(1 + dj, 1 + dj + shadowed.shape[0]), slice(1 + di, 1 + di + shadowed.shape[1]))
                lit_around &= pad_v[nb] & ~pad_s[nb]
    specks = np.flatnonzero(shadowed & lit_around)
    at = on_surface(pts[specks], eye, y, cell)
    wrong = at[~hidden_at(at)]
    # Of those, acne proper: no shadow within a cell of the point either. A speck a fraction of
    # a cell from a true shadow is that shadow's edge drawn at the samples' resolution (a thin
    # shadow between samples), not a lit surface shadowing itself.
    near = np.zeros(len(wrong), bool)
    for radius in NEAR_RADII:
        for a in np.linspace(0.0, 2.0 * np.pi, NEAR_DIRECTIONS, endpoint=False):
            todo = np.flatnonzero(~near)  # only the specks not yet found near a shadow
            q = wrong[todo]
            q[:, 0] += radius * cell * np.cos(a)
            q[:, 2] += radius * cell * np.sin(a)
            q[:, 1] = surface_at(y, cell, q[:, 0], q[:, 2])
            near[todo] |= hidden_at(q)
    return {
        "pixels": int(len(idx)),
        "shaded_pct": 100.0 * float(ours.mean()) if len(idx) else 0.0,
        "truth_pct": 100.0 * float(truth.mean()) if len(idx) else 0.0,
        "disagree_pct": 100.0 * float((ours != truth).mean()) if len(idx) else 0.0,
        "specks": int(len(specks)),
        "edge_specks": int(near.sum()),
        "acne": int((~near).sum()),
    }
