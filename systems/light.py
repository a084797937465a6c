"""The light: automatic placement, the orbit animation, "fix light at camera", the window keys.

Orbits are time-based (the ``clock`` resource), so a given clock gives the same light: a demo
rendered twice gives the same frames, and a slow frame in the window does not change the speed.
"""

from __future__ import annotations

import math

import numpy as np

from relief.engine.components import LIGHT_DIRECTIONAL, LIGHT_POINT
from relief.engine.keys import KEY_L, KEY_SPACE
from relief.engine.transform import orbit_angles, orbit_azimuth, orbit_position
from relief.engine.world import World

from .camera import terrain_bounds

KEY_TOGGLE_ORBIT = KEY_SPACE
KEY_FIX_LIGHT = KEY_L


def light_system(world: World) -> None:
    """Place an automatic point light above the terrain, and centre an automatic orbit on it,
    once the terrain's mesh exists."""
    if not world.changed("mesh", "lod"):
        return
    lt = world.single("light")
    light_row = world.row("light", lt)
    bounds = terrain_bounds(world)
    if bounds is None:
        return
    lo, hi = bounds
    if light_row["auto_position"]:
        extent = float(max(hi[0] - lo[0], hi[2] - lo[2]))
        position = np.array([(lo[0] + hi[0]) / 2, hi[1] + 0.5 * extent, (lo[2] + hi[2]) / 2])
        world.set(lt, "light", "position", position)
        world.set(lt, "light", "auto_position", False)
    if light_row["orbit"]["auto_centre"]:
        world.set(lt, "light", "orbit.centre", (lo + hi) / 2.0)
        world.set(lt, "light", "orbit.auto_centre", False)


def light_orbit_system(world: World) -> None:
    """Move an orbiting light along its orbit at the clock's time."""
    lt = world.single("light")
    light_row = world.row("light", lt)
    orbit = light_row["orbit"]
    if not orbit["enabled"]:
        if orbit["running"]:
            world.set(lt, "light", "orbit.running", False)
        return
    if orbit["auto_centre"] or light_row["auto_position"]:
        return  # placed once the terrain exists (light_system); start from there
    time_s = world.resource("clock").time_s
    kind = int(light_row["kind"])
    centre = np.asarray(orbit["centre"], np.float64)
    if kind == LIGHT_POINT:
        offset = np.asarray(light_row["position"], np.float64) - centre
    else:
        offset = -np.asarray(light_row["direction"], np.float64)
    if not orbit["running"]:
        world.set(lt, "light", "orbit.t0", time_s)
        world.set(lt, "light", "orbit.azimuth0", orbit_angles(offset, np.zeros(3))[1])
        world.set(lt, "light", "orbit.running", True)
        orbit = light_row["orbit"]
    unit = orbit_position(np.zeros(3), 1.0, orbit_azimuth(orbit, time_s), math.radians(float(orbit["elevation_deg"])))
    if kind == LIGHT_POINT:
        radius = float(np.linalg.norm(offset)) or 1.0
        world.set(lt, "light", "position", centre + radius * unit)
    else:
        world.set(lt, "light", "direction", -unit)


def fix_light_at_camera(world: World) -> None:
    """Put the light where the camera is: a point light at its position, a directional light
    shining along its view direction."""
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    lt = world.single("light")
    light_row = world.row("light", lt)
    position = np.asarray(cam_row["position"], np.float64)
    target = np.asarray(cam_row["target"], np.float64)
    if int(light_row["kind"]) == LIGHT_POINT:
        world.set(lt, "light", "position", position)
    else:
        world.set(lt, "light", "direction", target - position)
    world.set(lt, "light", "orbit.running", False)  # an orbit restarts from here


def light_controls_system(world: World) -> None:
    """Space toggles the light orbit; L fixes the light at the camera."""
    keys = world.resource("input").keys_pressed
    if not keys:
        return
    lt = world.single("light")
    light_row = world.row("light", lt)
    controls = world.resource("controls") if world.has_resource("controls") else None
    now = world.resource("clock").time_s
    for key in keys:
        if key == KEY_TOGGLE_ORBIT:
            on = not light_row["orbit"]["enabled"]
            world.set(lt, "light", "orbit.enabled", on)
            if controls is not None:
                controls.say(f"light orbit {'on' if on else 'off'}", now)
        elif key == KEY_FIX_LIGHT:
            world.set(lt, "light", "orbit.enabled", False)
            fix_light_at_camera(world)
            if controls is not None:
                controls.say("light fixed at the camera", now)


def install(world: World) -> None:
    """The light plugin: its store is the scene's; nothing to add."""


SYSTEMS = (("update", light_controls_system), ("update", light_orbit_system),
           # automatic placement needs the mesh: right after the generation plugin's systems
           ("generation", light_system))

__all__ = [
    "LIGHT_DIRECTIONAL",
    "LIGHT_POINT",
    "SYSTEMS",
    "fix_light_at_camera",
    "install",
    "light_controls_system",
    "light_orbit_system",
    "light_system",
]
