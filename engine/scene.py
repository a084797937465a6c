"""The scene: the terrain, camera and light entities, and the mapping preset -> components.

This is core: it knows the components and the preset, never a system. :func:`spawn_scene`
registers the stores the preset is written into, spawns the three entities and inserts the core
resources; :func:`apply_preset` writes a preset (or only what differs from the previous one)
into them. The systems (``relief.systems``) install their own stores and resources on top.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from relief.engine.components import (
    CAMERA,
    FRACTALS,
    GENERATORS,
    LIGHT,
    LIGHT_DIRECTIONAL,
    LIGHT_POINT,
    TERRAIN_NOISE,
    TERRAIN_SHAPE,
    Clock,
    InputState,
    RenderSettings,
    Scene,
    materials_array,
)
from relief.engine.errors import ReliefError
from relief.engine.files import load_colormap
from relief.engine.heightmaps import load_heightmap
from relief.engine.preset import MAX_TERRAIN_SIZE, erodes, height_scale, terrain_memory, water_level
from relief.engine.schedule import FrameStats
from relief.engine.world import World


def spawn_scene(world: World, preset: dict[str, Any]) -> Scene:
    """Register the scene's core stores, spawn terrain, camera and light, and insert the core
    resources (scene, settings, input, clock, frame statistics). Writes no preset value."""
    for name, dtype in (("terrain_noise", TERRAIN_NOISE), ("terrain_shape", TERRAIN_SHAPE),
                        ("camera", CAMERA), ("light", LIGHT)):
        world.register_table(name, dtype)
    for name in ("heightmap", "materials"):
        world.register_array(name)
    terrain, camera, light = world.spawn(), world.spawn(), world.spawn()
    world.insert(terrain, "terrain_noise")
    world.insert(terrain, "terrain_shape")
    world.insert(camera, "camera")
    world.insert(light, "light")
    r = preset["render"]
    scene = Scene(terrain=terrain, camera=camera, light=light)
    world.insert_resource("scene", scene)
    world.insert_resource("settings", RenderSettings(r["width"], r["height"], r["shading"], tuple(r["background"])))
    world.insert_resource("input", InputState())
    world.insert_resource("clock", Clock())
    world.insert_resource("frame_stats", FrameStats())
    return scene


_NOISE_KEYS = ("size", "seed", "grid", "octaves", "persistence", "lacunarity")
_SOURCE_KEYS = ("heightmap", "flip_y", "luminance")
_SHAPE_KEYS = ("max_height", "vertical_exaggeration", "cell_size", "detail", "water_level")


def apply_camera(world: World, c: dict[str, Any], reframe: bool = True) -> None:
    """Put the camera where the preset's ``camera`` section says (an automatic camera is framed
    on the terrain in this frame when ``reframe``, else once the terrain exists)."""
    camera = world.resource("scene").camera
    world.set(camera, "camera", "position", c["position"] if c["position"] is not None else [0.0, 0.0, 0.0])
    world.set(camera, "camera", "target", c["target"] if c["target"] is not None else [0.0, 0.0, 0.0])
    for key in ("up", "fov_y", "near", "far"):
        world.set(camera, "camera", key, c[key])
    world.set(camera, "camera", "auto_position", c["position"] is None)
    world.set(camera, "camera", "auto_target", c["target"] is None)
    world.set(camera, "camera", "orbit.running", False)
    if reframe and (c["position"] is None or c["target"] is None):
        world.mark_changed("mesh")  # re-frame now, not at the next terrain change


def apply_preset(world: World, preset: dict[str, Any], previous: dict[str, Any] | None = None) -> None:
    """Write ``preset`` into the world's components; with ``previous`` (the preset the world
    holds now), only what differs, so that a new light does not regenerate the terrain and a
    new terrain does not move the camera. The frame size is the window's once it exists.

    Everything that can fail (reading a heightmap file) happens before anything is written: on
    an error the world is unchanged.
    """
    scene = world.resource("scene")
    terrain, camera, light = scene.terrain, scene.camera, scene.light
    t = preset["terrain"]

    def differs(*path: str) -> bool:
        if previous is None:
            return True
        a, b = preset, previous
        for key in path:
            a, b = a[key], b[key]
        return a != b

    reload_source = any(differs("terrain", k) for k in _SOURCE_KEYS)
    h = None
    if t["heightmap"] is not None and (reload_source or differs("terrain", "detail")):
        h = load_heightmap(t["heightmap"], flip_y=t["flip_y"], luminance=t["luminance"])
        if preset["render"]["lod"]["max_error_px"] == 0:  # with LOD the mesh is never built whole
            check_detail(h, t["detail"])
    if t["heightmap"] is not None and erodes(preset["erosion"]):
        rows, cols = h.shape if h is not None else world.resource("loaded_heightmap").shape
        if rows * cols > MAX_TERRAIN_SIZE**2:
            raise ReliefError(f"{t['heightmap']}: erosion: a loaded heightmap is eroded in memory up to "
                              f"{MAX_TERRAIN_SIZE}x{MAX_TERRAIN_SIZE} samples; this one is {cols}x{rows} (build a "
                              "tiled world with `relief world build` to erode bigger terrain)")

    if reload_source or any(differs("terrain", k) for k in (*_NOISE_KEYS, "fractal", "warp", "tileable", "generator",
                                                            "diamond_square", "hills")):
        world.set(terrain, "terrain_noise", "generated", t["heightmap"] is None)
        for key in _NOISE_KEYS:
            world.set(terrain, "terrain_noise", key, t[key])
        world.set(terrain, "terrain_noise", "fractal", FRACTALS.index(t["fractal"]))
        world.set(terrain, "terrain_noise", "warp_strength", t["warp"]["strength"])
        world.set(terrain, "terrain_noise", "warp_frequency", t["warp"]["frequency"])
        world.set(terrain, "terrain_noise", "tileable", t["tileable"])
        world.set(terrain, "terrain_noise", "generator", GENERATORS.index(t["generator"]))
        world.set(terrain, "terrain_noise", "roughness", t["diamond_square"]["roughness"])
        hills = t["hills"]
        world.set(terrain, "terrain_noise", "hills_count", hills["count"])
        world.set(terrain, "terrain_noise", "hills_radius_min", hills["radius_min"])
        world.set(terrain, "terrain_noise", "hills_radius_max", hills["radius_max"])
        world.set(terrain, "terrain_noise", "hills_gauss", hills["shape"] == "gauss")
    colormap = None
    if t["colormap"] is not None and (differs("terrain", "colormap") or differs("terrain", "flip_y")):
        colormap = load_colormap(t["colormap"], flip_y=t["flip_y"])
    if h is not None:
        world.put(terrain, "heightmap", h)
        world.insert_resource("loaded_heightmap", h)  # what erosion of a loaded map starts from
        if erodes(preset["erosion"]):
            world.insert_resource("erosion", preset["erosion"])  # a new map: erode it
    if colormap is not None:
        world.insert_resource("colormap", colormap)
        world.mark_changed("materials")  # the shading takes its colours from it
    elif t["colormap"] is None and world.has_resource("colormap") and world.resource("colormap") is not None:
        world.insert_resource("colormap", None)  # the bands' colours again
        world.mark_changed("materials")
    if differs("erosion") or (previous is not None and preset["erosion"]["thermal"]["iterations"] and
                              any(differs("terrain", k) for k in ("max_height", "cell_size"))):
        world.insert_resource("erosion", preset["erosion"])  # the heightmap system re-erodes
    if any(differs("terrain", k) for k in _SHAPE_KEYS) or (t["water_level"] == "auto" and differs("materials")):
        for key in ("cell_size", "detail"):
            world.set(terrain, "terrain_shape", key, t[key])
        world.set(terrain, "terrain_shape", "max_height", height_scale(preset))
        level = water_level(preset)
        world.set(terrain, "terrain_shape", "water_level", -1.0 if level is None else level)
    if differs("materials"):
        world.put(terrain, "materials", materials_array(preset["materials"]))

    if differs("camera"):
        apply_camera(world, preset["camera"], reframe=previous is not None)
    if differs("animation"):
        for key in ("enabled", "period_s", "clockwise"):
            world.set(camera, "camera", f"orbit.{key}", preset["animation"]["camera_orbit"][key])

    lt = preset["light"]
    if differs("light"):
        world.set(light, "light", "kind", LIGHT_POINT if lt["type"] == "point" else LIGHT_DIRECTIONAL)
        world.set(light, "light", "direction", lt["direction"])
        world.set(light, "light", "position", lt["position"] if lt["position"] is not None else [0.0, 0.0, 0.0])
        world.set(light, "light", "auto_position", lt["type"] == "point" and lt["position"] is None)
        world.set(light, "light", "ambient", lt["ambient"])
        world.set(light, "light", "color", lt["color"])
        orbit = lt["orbit"]
        for key in ("enabled", "period_s", "clockwise", "elevation_deg"):
            world.set(light, "light", f"orbit.{key}", orbit[key])
        world.set(light, "light", "orbit.auto_centre", orbit["centre"] is None)
        if orbit["centre"] is not None:
            world.set(light, "light", "orbit.centre", orbit["centre"])
        world.set(light, "light", "orbit.running", False)
        if previous is not None and (lt["position"] is None or orbit["centre"] is None):
            world.mark_changed("mesh")  # place the automatic light now

    r = preset["render"]
    if differs("render"):
        settings = world.resource("settings")
        if previous is None:
            settings.width, settings.height = r["width"], r["height"]
        settings.shading, settings.background = r["shading"], tuple(r["background"])
        settings.shadows, settings.shadow_map, settings.shadow_filter = r["shadows"], r["shadow_map"], r["shadow_filter"]
        settings.shadow_method = r["shadow_method"]
        settings.sky, settings.fog, settings.aa, settings.ao = r["sky"], r["fog"], r["aa"], r["ao"]
        settings.lod_max_error_px = r["lod"]["max_error_px"]
        settings.lod_cache_mb = r["lod"]["cache_mb"]
        world.mark_changed("settings")
    world.insert_resource("preset", preset)


def check_detail(h: np.ndarray, detail: int) -> None:
    if min(h.shape) <= detail:
        raise ReliefError(f"terrain.detail: a step of {detail} leaves fewer than 2x2 vertices of a {h.shape[1]}x{h.shape[0]} heightmap")
    vertices = (-(-h.shape[0] // detail)) * (-(-h.shape[1] // detail))
    if vertices > MAX_TERRAIN_SIZE**2:
        need = int(np.ceil(np.sqrt(vertices / MAX_TERRAIN_SIZE**2) * detail))
        raise ReliefError(f"terrain.detail: a {h.shape[1]}x{h.shape[0]} heightmap at detail {detail} makes "
                          f"{vertices:,} vertices ({terrain_memory(vertices)}); the limit is {MAX_TERRAIN_SIZE}² — "
                          f"use terrain.detail: {need} or more, or draw it whole with the level of detail "
                          "(render.lod.max_error_px: 1)")
