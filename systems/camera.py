"""Camera: orbit control from input, automatic framing, view and projection matrices."""

from __future__ import annotations

import math

import numpy as np

from engine.transform import look_at, orbit_angles, orbit_azimuth, orbit_position, perspective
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


FRAME_MARGIN = 0.92  # the framed box reaches 92 % of the way to the frame's edges


def framing(lo: np.ndarray, hi: np.ndarray, fov_y_deg: float, aspect: float, median_y: float) -> tuple[np.ndarray, np.ndarray]:
    """A three-quarter view as close as it can be while the whole box ``lo``–``hi`` stays in
    frame: (position, target)."""
    target = np.array([(lo[0] + hi[0]) / 2, median_y, (lo[2] + hi[2]) / 2])
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    proj = perspective(fov_y_deg, aspect, 1e-3, 1e9)

    def fits(distance: float) -> bool:
        eye = orbit_position(target, distance, DEFAULT_YAW, DEFAULT_PITCH)
        clip = corners @ (proj @ look_at(eye, target, (0.0, 1.0, 0.0))).T
        return bool((clip[:, 3] > 0).all() and (np.abs(clip[:, :2]) <= FRAME_MARGIN * clip[:, 3:]).all())

    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    near, far = 0.0, 4.0 * radius / math.tan(math.radians(min(fov_y_deg, 120.0)) / 2) + radius
    for _ in range(50):  # bisection on the distance: fitting is monotonic along the view ray
        mid = 0.5 * (near + far)
        near, far = (near, mid) if fits(mid) else (mid, far)
    return orbit_position(target, far, DEFAULT_YAW, DEFAULT_PITCH), target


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
            settings = world.resource("settings")
            position, target = framing(*bounds, float(row["fov_y"]), settings.width / settings.height, median_y)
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


def camera_orbit_system(world: World) -> None:
    """Circle the camera around its target at constant distance and pitch
    (``animation.camera_orbit``), driven by the clock."""
    cam = world.resource("scene").camera
    orbit = world.get(cam, "camera", "orbit")
    if not orbit["enabled"] or world.get(cam, "camera", "auto_position") or world.get(cam, "camera", "auto_target"):
        return  # an automatic camera is framed once the terrain exists; orbit from there
    time_s = world.resource("clock").time_s
    target = np.asarray(world.get(cam, "camera", "target"), np.float64)
    distance, yaw, pitch = orbit_angles(world.get(cam, "camera", "position"), target)
    if not orbit["running"]:
        world.set(cam, "camera", "orbit.t0", time_s)
        world.set(cam, "camera", "orbit.azimuth0", yaw)
        world.set(cam, "camera", "orbit.running", True)
        orbit = world.get(cam, "camera", "orbit")
    world.set(cam, "camera", "position", orbit_position(target, distance, orbit_azimuth(orbit, time_s), pitch))
