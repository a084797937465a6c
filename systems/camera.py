"""Camera: orbit control from input, automatic framing, view and projection matrices."""

from __future__ import annotations

import math

import numpy as np

from relief.engine.keys import KEY_A, KEY_D, KEY_E, KEY_LSHIFT, KEY_Q, KEY_RSHIFT, KEY_S, KEY_W
from relief.engine.transform import bilinear, grid_cell, look_at, orbit_angles, orbit_azimuth, orbit_position, perspective
from relief.engine.world import World

ORBIT_RADIANS_PER_PIXEL = 0.008
ZOOM_FACTOR_PER_STEP = 0.88
MIN_PITCH = math.radians(2.0)  # stay above the horizon of the target: never under the map
MAX_PITCH = math.radians(89.0)  # never reach the pole, where the view would flip
DEFAULT_PITCH = math.radians(35.0)
DEFAULT_YAW = 0.0  # from the +z side: +x to the right, row 0 far away, like the heightmap image


def terrain_bounds(world: World) -> tuple[np.ndarray, np.ndarray] | None:
    terrain = world.single("terrain_shape")
    if world.resource("settings").lod_max_error_px > 0:
        return world.get(terrain, "lod").bounds() if world.has(terrain, "lod") else None
    if not world.has(terrain, "mesh"):
        return None
    mesh = world.get(terrain, "mesh")
    return mesh.chunk_min.min(axis=0).astype(np.float64), mesh.chunk_max.max(axis=0).astype(np.float64)


FRAME_MARGIN = 0.92  # the framed box reaches 92 % of the way to the frame's edges


def pixel_footprint(world: World) -> float:
    """A pixel's size on screen per unit of view distance, for the camera and the frame height."""
    cam = world.row("camera")
    return 2.0 * math.tan(math.radians(float(cam["fov_y"])) / 2.0) / world.resource("settings").height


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


FLY_SPEED_PER_EXTENT = 0.12  # fly speed: this fraction of the terrain's extent per second
FLY_FAST = 4.0  # with Shift
LOOK_RADIANS_PER_PIXEL = 0.003
MIN_CLEARANCE = 0.5  # world units the camera keeps above the ground

KEYS_SHIFT = (KEY_LSHIFT, KEY_RSHIFT)


def ground_height(mesh, x: float, z: float) -> float:
    """The terrain surface's height at (x, z), bilinear over the mesh grid (-inf off the map);
    ``mesh`` may also be the terrain's level of detail, which answers from the heightmap."""
    if hasattr(mesh, "height_at"):
        return mesh.height_at(x, z)
    spacing = float(mesh.world_pos[1, 0] - mesh.world_pos[0, 0]) if mesh.cols > 1 else 1.0
    cell = grid_cell(x / spacing, z / spacing, mesh.rows, mesh.cols)
    if cell is None:
        return -math.inf
    r0, c0, fu, fv = cell
    y = mesh.world_pos[:, 1].reshape(mesh.rows, mesh.cols)
    return float(bilinear(y[r0:r0 + 2, c0:c0 + 2], fu, fv))


def surface(world: World):
    """What answers the ground's height: the terrain's mesh grid, or with the level of detail
    (whose frame mesh is not a grid) its heightmap; None before there is a terrain."""
    terrain = world.single("terrain_shape")
    if world.resource("settings").lod_max_error_px > 0:
        return world.get(terrain, "lod") if world.has(terrain, "lod") else None
    return world.get(terrain, "mesh") if world.has(terrain, "mesh") else None


COMPASS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")


def readout(world: World) -> str:
    """Where the camera is, for the HUD: x and z on the map, its altitude and height above the
    ground, and the compass heading it looks along (north is heightmap row 0, the -z side;
    east is +x)."""
    row = world.row("camera", world.single("camera"))
    p = np.asarray(row["position"], np.float64)
    d = np.asarray(row["target"], np.float64) - p
    heading = math.degrees(math.atan2(d[0], -d[2])) % 360.0 if abs(d[0]) + abs(d[2]) > 1e-12 else 0.0
    mesh = surface(world)
    ground = ground_height(mesh, p[0], p[2]) if mesh is not None else -math.inf
    above = f" ({p[1] - ground:,.1f} above ground)" if math.isfinite(ground) else " (off the map)"
    return (f"x {p[0]:,.1f}  z {p[2]:,.1f}  altitude {p[1]:,.1f}{above}  heading {heading:03.0f}° "
            f"{COMPASS[int((heading + 22.5) // 45) % 8]}")


def _basis(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera's right, up and forward unit vectors in world space."""
    view = look_at(position, target, up)
    return view[0, :3], view[1, :3], -view[2, :3]


def _point_under_cursor(world: World, cursor: tuple[int, int]) -> np.ndarray | None:
    """The terrain point drawn at pixel ``cursor``, from the depth buffer (None over the sky)."""
    if not world.has_resource("depth"):
        return None
    depth = world.resource("depth")
    x, y = cursor
    if not (0 <= y < depth.shape[0] and 0 <= x < depth.shape[1]) or not np.isfinite(depth[y, x]):
        return None
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    w = float(depth[y, x])  # view distance along the axis
    clip_from_world = cam_row["clip_from_view"] @ cam_row["view_from_world"]
    ndc = np.array([(x + 0.5) / depth.shape[1] * 2 - 1, 1 - (y + 0.5) / depth.shape[0] * 2, 0.0, 1.0])
    far_point = np.linalg.inv(clip_from_world) @ ndc
    far_point = far_point[:3] / far_point[3]
    position = cam_row["position"]
    ray = far_point - position
    forward = _basis(position, cam_row["target"], cam_row["up"])[2]
    return position + ray * (w / float(ray @ forward))


def camera_control_system(world: World) -> None:
    """Orbit (left drag), pan (right or middle drag), zoom to the cursor (wheel), or fly (WASD,
    Q/E, mouse look) — time-based — and keep the camera above the ground."""
    inp = world.resource("input")
    controls = world.resource("controls") if world.has_resource("controls") else None
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    position = np.asarray(cam_row["position"], np.float64).copy()
    target = np.asarray(cam_row["target"], np.float64).copy()
    up = np.asarray(cam_row["up"], np.float64)
    near = float(cam_row["near"])
    far = float(cam_row["far"])
    mesh = surface(world)
    moved = False

    if controls is not None and controls.fly:
        moved = _fly(world, inp, controls, mesh, position, target, up)
    else:
        if inp.orbit_dx or inp.orbit_dy:
            distance, yaw, pitch = orbit_angles(position, target)
            yaw -= inp.orbit_dx * ORBIT_RADIANS_PER_PIXEL
            pitch = min(MAX_PITCH, max(MIN_PITCH, pitch + inp.orbit_dy * ORBIT_RADIANS_PER_PIXEL))
            position = orbit_position(target, distance, yaw, pitch)
            moved = True
        if inp.pan_dx or inp.pan_dy:
            right, cam_up, _ = _basis(position, target, up)
            settings = world.resource("settings")
            scale = 2.0 * float(np.linalg.norm(target - position)) * math.tan(
                math.radians(float(cam_row["fov_y"])) / 2) / settings.height
            shift = (-inp.pan_dx * right + inp.pan_dy * cam_up) * scale  # the grabbed point follows the pointer
            position, target = position + shift, target + shift
            moved = True
        if inp.zoom_steps:
            factor = ZOOM_FACTOR_PER_STEP**inp.zoom_steps
            anchor = _point_under_cursor(world, inp.cursor) if inp.cursor is not None else None
            distance = float(np.linalg.norm(target - position))
            new_distance = min(max(distance * factor, 4.0 * near), 0.5 * far)
            factor = new_distance / distance
            if anchor is None:
                anchor = target
            # Scale the camera rig about the anchor: the point under the cursor stays put.
            position = anchor + (position - anchor) * factor
            target = anchor + (target - anchor) * factor
            moved = True
    if not moved:
        return
    if mesh is not None:  # never below the ground
        floor = ground_height(mesh, position[0], position[2]) + max(MIN_CLEARANCE, 2.0 * near)
        if position[1] < floor:
            target[1] += floor - position[1] if controls is not None and controls.fly else 0.0
            position[1] = floor
    world.set(cam, "camera", "position", position)
    world.set(cam, "camera", "target", target)


def _fly(world: World, inp, controls, mesh, position: np.ndarray, target: np.ndarray, up: np.ndarray) -> bool:
    """Mouse look and WASD / Q-E movement, scaled by the frame's clamped dt; edits in place."""
    moved = False
    distance = max(float(np.linalg.norm(target - position)), 1e-6)
    if inp.look_dx or inp.look_dy:
        _, yaw, pitch = orbit_angles(target, position)  # the direction we look in
        yaw -= inp.look_dx * LOOK_RADIANS_PER_PIXEL
        pitch = min(MAX_PITCH, max(-MAX_PITCH, pitch - inp.look_dy * LOOK_RADIANS_PER_PIXEL))
        target[:] = orbit_position(position, distance, yaw, pitch)
        moved = True
    keys = inp.keys_down
    step = np.zeros(3)
    right, _, forward = _basis(position, target, up)
    flat_forward = np.array([forward[0], 0.0, forward[2]])
    if np.linalg.norm(flat_forward) > 1e-9:
        flat_forward /= np.linalg.norm(flat_forward)
    ahead = flat_forward if controls.walk else forward
    for key, direction in ((KEY_W, ahead), (KEY_S, -ahead), (KEY_D, right), (KEY_A, -right)):
        if key in keys:
            step += direction
    if not controls.walk:
        step[1] += (KEY_E in keys) - (KEY_Q in keys)
    if np.any(step):
        bounds = terrain_bounds(world)
        extent = 100.0 if bounds is None else float(bounds[1][0] - bounds[0][0])
        speed = FLY_SPEED_PER_EXTENT * max(extent, 1.0) * (FLY_FAST if any(k in keys for k in KEYS_SHIFT) else 1.0)
        delta = step / np.linalg.norm(step) * speed * world.resource("clock").dt_s
        position += delta
        target += delta
        moved = True
    if controls.walk and mesh is not None:
        bounds = terrain_bounds(world)
        if bounds is not None:  # walking stays on the map: at its edge the camera stops
            lo, hi = bounds
            x = min(max(position[0], lo[0]), hi[0])
            z = min(max(position[2], lo[2]), hi[2])
            if x != position[0] or z != position[2]:
                target[0] += x - position[0]
                target[2] += z - position[2]
                position[0], position[2] = x, z
                moved = True
        ground = ground_height(mesh, position[0], position[2])
        if np.isfinite(ground):
            lift = ground + controls.walk_height - position[1]
            if abs(lift) > 1e-9:
                position[1] += lift
                target[1] += lift
                moved = True
    return moved


def camera_system(world: World) -> None:
    """Frame the terrain if the preset left the camera automatic; update the matrices."""
    cam = world.single("camera")
    row = world.row("camera", cam)
    if (row["auto_position"] or row["auto_target"]) and world.changed("mesh", "lod"):
        bounds = terrain_bounds(world)
        if bounds is not None:
            terrain = world.single("terrain_shape")
            if world.has(terrain, "lod") and world.resource("settings").lod_max_error_px > 0:
                median_y = world.get(terrain, "lod").median_height()
            else:
                median_y = float(np.median(world.get(terrain, "mesh").world_pos[:, 1]))
            settings = world.resource("settings")
            position, target = framing(*bounds, float(row["fov_y"]), settings.width / settings.height, median_y)
            if not row["auto_target"]:  # keep the given target, view it from the same offset
                position = row["target"] + (position - target)
                target = row["target"].copy()
            if row["auto_position"]:
                world.set(cam, "camera", "position", position)
                # a big map framed from afar must not be cut by the far plane
                reach = float(np.linalg.norm(position - target) + np.linalg.norm(bounds[1] - bounds[0]))
                if reach > row["far"]:
                    world.set(cam, "camera", "far", reach)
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
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    orbit = cam_row["orbit"]
    if not orbit["enabled"] or cam_row["auto_position"] or cam_row["auto_target"]:
        return  # an automatic camera is framed once the terrain exists; orbit from there
    time_s = world.resource("clock").time_s
    target = np.asarray(cam_row["target"], np.float64)
    distance, yaw, pitch = orbit_angles(cam_row["position"], target)
    if not orbit["running"]:
        world.set(cam, "camera", "orbit.t0", time_s)
        world.set(cam, "camera", "orbit.azimuth0", yaw)
        world.set(cam, "camera", "orbit.running", True)
        orbit = cam_row["orbit"]
    world.set(cam, "camera", "position", orbit_position(target, distance, orbit_azimuth(orbit, time_s), pitch))


def install(world: World) -> None:
    """The camera plugin: its store and the input resources are the scene's; nothing to add."""


SYSTEMS = (("update", camera_control_system), ("update", camera_orbit_system),
           # framing needs the mesh: right after the generation plugin's systems
           ("generation", camera_system))
