"""Camera: orbit control from input, automatic framing, view and projection matrices."""

from __future__ import annotations

import math

import numpy as np

from engine.transform import look_at, orbit_angles, orbit_position, perspective
from engine.world import World

ORBIT_RADIANS_PER_PIXEL = 0.008
ZOOM_FACTOR_PER_STEP = 0.88
MIN_PITCH = math.radians(2.0)  # stay above the horizon of the target: never under the map
MAX_PITCH = math.radians(89.0)  # never reach the pole, where the view would flip
DEFAULT_PITCH = math.radians(35.0)
DEFAULT_YAW = 0.0  # from the +z side: +x to the right, row 0 far away, like the heightmap image


def terrain_bounds(world: World) -> tuple[np.ndarray, np.ndarray] | None:
    terrain = world.resource("scene").terrain
    if not world.has(terrain, "mesh"):
        return None
    mesh = world.get(terrain, "mesh")
    return mesh.chunk_min.min(axis=0).astype(np.float64), mesh.chunk_max.max(axis=0).astype(np.float64)


def framing(lo: np.ndarray, hi: np.ndarray, fov_y_deg: float, median_y: float) -> tuple[np.ndarray, np.ndarray]:
    """A three-quarter view that shows the whole box ``lo``–``hi``: (position, target)."""
    target = np.array([(lo[0] + hi[0]) / 2, median_y, (lo[2] + hi[2]) / 2])
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    distance = 0.95 * radius / math.tan(math.radians(fov_y_deg) / 2)
    return orbit_position(target, distance, DEFAULT_YAW, DEFAULT_PITCH), target


def camera_control_system(world: World) -> None:
    """Orbit (drag) and zoom (wheel) the camera around its target."""
    inp = world.resource("input")
    if inp.orbit_dx == 0 and inp.orbit_dy == 0 and inp.zoom_steps == 0:
        return
    cam = world.resource("scene").camera
    target = world.get(cam, "camera", "target").copy()
    distance, yaw, pitch = orbit_angles(world.get(cam, "camera", "position"), target)
    yaw -= inp.orbit_dx * ORBIT_RADIANS_PER_PIXEL
    pitch = min(MAX_PITCH, max(MIN_PITCH, pitch + inp.orbit_dy * ORBIT_RADIANS_PER_PIXEL))
    near = float(world.get(cam, "camera", "near"))
    far = float(world.get(cam, "camera", "far"))
    distance = distance * ZOOM_FACTOR_PER_STEP**inp.zoom_steps
    distance = min(max(distance, 4.0 * near), 0.5 * far)
    world.set(cam, "camera", "position", orbit_position(target, distance, yaw, pitch))


def camera_system(world: World) -> None:
    """Frame the terrain if the preset left the camera automatic; update the matrices."""
    cam = world.resource("scene").camera
    table = world.table("camera")
    row = table.data[table.row(cam)]
    if (row["auto_position"] or row["auto_target"]) and world.changed("mesh"):
        bounds = terrain_bounds(world)
        if bounds is not None:
            mesh = world.get(world.resource("scene").terrain, "mesh")
            median_y = float(np.median(mesh.world_pos[:, 1]))
            position, target = framing(*bounds, float(row["fov_y"]), median_y)
            if not row["auto_target"]:  # keep the given target, view it from the same offset
                position = row["target"] + (position - target)
                target = row["target"].copy()
            if row["auto_position"]:
                world.set(cam, "camera", "position", position)
            world.set(cam, "camera", "target", target)
            world.set(cam, "camera", "auto_position", False)
            world.set(cam, "camera", "auto_target", False)
    if not world.changed("camera", "settings"):
        return
    settings = world.resource("settings")
    view_from_world = look_at(row["position"], row["target"], row["up"])
    clip_from_view = perspective(float(row["fov_y"]), settings.width / settings.height, float(row["near"]), float(row["far"]))
    world.set(cam, "camera", "view_from_world", view_from_world)
    world.set(cam, "camera", "clip_from_view", clip_from_view)


def light_system(world: World) -> None:
    """Place a point light whose preset left its position automatic, above the terrain."""
    lt = world.resource("scene").light
    if not world.get(lt, "light", "auto_position") or not world.changed("mesh"):
        return
    bounds = terrain_bounds(world)
    if bounds is None:
        return
    lo, hi = bounds
    extent = float(max(hi[0] - lo[0], hi[2] - lo[2]))
    position = np.array([(lo[0] + hi[0]) / 2, hi[1] + 0.5 * extent, (lo[2] + hi[2]) / 2])
    world.set(lt, "light", "position", position)
    world.set(lt, "light", "auto_position", False)
