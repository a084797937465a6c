"""Building a world from a preset and running it, headless or in a window."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from systems.camera import camera_control_system, camera_orbit_system, camera_system
from systems.controls import controls_system
from systems.generation import heightmap_system, mesh_system
from systems.generation.generators import GENERATORS
from systems.generation.noise import FRACTALS
from systems.light import light_controls_system, light_orbit_system, light_system
from systems.raster import RasterBuffers, raster_system, vertex_system
from systems.shading import LIGHT_DIRECTIONAL, LIGHT_POINT, shading_system
from systems.shadow import shadow_system

from .components import (
    CAMERA,
    LIGHT,
    TERRAIN_NOISE,
    TERRAIN_SHAPE,
    Clock,
    Controls,
    InputState,
    RenderSettings,
    Scene,
    materials_array,
)
from .errors import ReliefError
from .heightmaps import load_heightmap
from .schedule import FrameStats, Schedule
from .world import World


def build_world(preset: dict[str, Any]) -> World:
    """A world holding the preset's terrain, camera and light, with every resource allocated.

    A ``terrain.heightmap`` file is loaded here (errors are :class:`ReliefError`); generated
    terrain is produced by the schedule's first run.
    """
    world = World()
    for name, dtype in (("terrain_noise", TERRAIN_NOISE), ("terrain_shape", TERRAIN_SHAPE),
                        ("camera", CAMERA), ("light", LIGHT)):
        world.register_table(name, dtype)
    for name in ("heightmap", "materials", "mesh", "vertex_colors", "vertex_ambient", "triangle_colors",
                 "triangle_ambient", "shadow"):
        world.register_array(name)
    terrain, camera, light = world.spawn(), world.spawn(), world.spawn()
    world.insert(terrain, "terrain_noise")
    world.insert(terrain, "terrain_shape")
    world.insert(camera, "camera")
    world.insert(light, "light")
    r = preset["render"]
    world.insert_resource("scene", Scene(terrain=terrain, camera=camera, light=light))
    world.insert_resource("settings", RenderSettings(r["width"], r["height"], r["shading"], tuple(r["background"])))
    world.insert_resource("input", InputState())
    world.insert_resource("clock", Clock())
    world.insert_resource("frame_stats", FrameStats())
    world.insert_resource("raster_buffers", RasterBuffers())
    world.insert_resource("controls", Controls())
    apply_preset(world, preset)
    return world


_NOISE_KEYS = ("size", "seed", "grid", "octaves", "persistence", "lacunarity")
_SOURCE_KEYS = ("heightmap", "flip_y", "luminance")
_SHAPE_KEYS = ("max_height", "cell_size", "detail", "water_level")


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
        _check_detail(h, t["detail"])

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
    if h is not None:
        world.put(terrain, "heightmap", h)
    if differs("erosion") or (previous is not None and preset["erosion"]["thermal"]["iterations"] and
                              any(differs("terrain", k) for k in ("max_height", "cell_size"))):
        world.insert_resource("erosion", preset["erosion"])  # the heightmap system re-erodes
    if any(differs("terrain", k) for k in _SHAPE_KEYS):
        for key in ("max_height", "cell_size", "detail"):
            world.set(terrain, "terrain_shape", key, t[key])
        world.set(terrain, "terrain_shape", "water_level", -1.0 if t["water_level"] is None else t["water_level"])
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
        world.mark_changed("settings")
    world.insert_resource("preset", preset)


def _check_detail(h: np.ndarray, detail: int) -> None:
    from .preset import MAX_TERRAIN_SIZE, terrain_memory

    if min(h.shape) <= detail:
        raise ReliefError(f"terrain.detail: a step of {detail} leaves fewer than 2x2 vertices of a {h.shape[1]}x{h.shape[0]} heightmap")
    vertices = (-(-h.shape[0] // detail)) * (-(-h.shape[1] // detail))
    if vertices > MAX_TERRAIN_SIZE**2:
        need = int(np.ceil(np.sqrt(vertices / MAX_TERRAIN_SIZE**2) * detail))
        raise ReliefError(f"terrain.detail: a {h.shape[1]}x{h.shape[0]} heightmap at detail {detail} makes "
                          f"{vertices:,} vertices ({terrain_memory(vertices)}); the limit is {MAX_TERRAIN_SIZE}² — "
                          f"use terrain.detail: {need} or more")


def core_schedule() -> Schedule:
    """Every stage but input and present: what a headless frame runs."""
    s = Schedule()
    s.add("update", controls_system)
    s.add("update", light_controls_system)
    s.add("update", camera_control_system)
    s.add("update", camera_orbit_system)
    s.add("update", light_orbit_system)
    s.add("generation", heightmap_system)
    s.add("generation", mesh_system)
    # Framing and automatic placement need the mesh, and what follows needs them: both right
    # after the mesh.
    s.add("generation", camera_system)
    s.add("generation", light_system)
    s.add("shadow", shadow_system)
    s.add("shading", shading_system)
    s.add("raster", vertex_system)
    s.add("raster", raster_system)
    return s


def scene_heightmap(preset: dict[str, Any]) -> np.ndarray:
    """The preset's heightmap (generated or loaded), ``(H, W) float32`` in [0, 1]."""
    world = build_world(preset)
    terrain = world.resource("scene").terrain
    if not world.has(terrain, "heightmap"):
        schedule = Schedule().add("generation", heightmap_system)
        schedule.run(world)
    return world.get(terrain, "heightmap")


def scene_mesh(preset: dict[str, Any]):
    """The preset's terrain mesh and material bands (generation only, no rendering)."""
    world = build_world(preset)
    Schedule().add("generation", heightmap_system).add("generation", mesh_system).run(world)
    terrain = world.resource("scene").terrain
    return world.get(terrain, "mesh"), world.get(terrain, "materials")


def render_frame(preset: dict[str, Any]) -> np.ndarray:
    """One frame of ``preset``, headless: an ``(H, W, 3) uint8`` image."""
    from . import warmup

    helper = warmup.start()  # a first launch: compile the raster stage in parallel
    world = build_world(preset)
    schedule = core_schedule()
    if helper is not None:
        schedule.add("shading", helper.system)
    schedule.run(world)
    return world.resource("framebuffer")


MAX_FPS = 144


def window_schedule() -> Schedule:
    """The core schedule with the window's input and present stages."""
    from systems.input import input_system
    from systems.panel import panel_system
    from systems.present import present_system

    s = core_schedule()
    s.add("input", input_system)
    s.add("update", panel_system)
    s.add("present", present_system)
    return s


def run_window(preset: dict[str, Any], max_frames: int | None = None, title: str = "Relief",
               on_frame: Callable[[World, int], None] | None = None, watch=None) -> World:
    """Explore ``preset`` in a resizable pygame window until Esc, the close button, or
    ``max_frames`` frames. ``on_frame(world, n)`` runs after frame ``n`` (tests post events
    from it). ``watch`` (a :class:`systems.reload.PresetWatch`) reloads the preset file when it
    changes. Returns the world as it was at the end."""
    import os
    import time

    import pygame

    from systems.present import Window

    world = build_world(preset)
    settings = world.resource("settings")
    try:
        pygame.display.init()
        pygame.font.init()
    except pygame.error as exc:
        raise ReliefError(f"cannot open a window: {exc}") from None
    try:
        if pygame.display.get_driver() in ("offscreen", "dummy") and "SDL_VIDEODRIVER" not in os.environ:
            # SDL fell back to an invisible display: better to say so than to run unseen.
            raise ReliefError("no display to open a window on (is DISPLAY or WAYLAND_DISPLAY set?); "
                              "`relief render` draws frames without one")
        pygame.display.set_caption(title)
        try:
            screen = pygame.display.set_mode((settings.width, settings.height), pygame.RESIZABLE)
        except pygame.error as exc:
            raise ReliefError(f"cannot open a window: {exc}") from None
        from . import warmup

        helper = warmup.start()  # a first launch: compile the raster stage in parallel
        _splash(screen, "Loading..." if helper is None and warmup.cache_warm() else
                "Compiling the renderer... (the first launch only: about 15 s)")
        world.insert_resource("window", Window())
        import pygame_gui

        from systems.panel import Panel

        world.insert_resource("panel", Panel(pygame_gui.UIManager((settings.width, settings.height))))
        world.insert_resource("progress_hook", _window_progress)
        schedule = window_schedule()
        if helper is not None:
            schedule.add("shading", helper.system)
        if watch is not None:
            from systems.reload import preset_reload_system

            world.insert_resource("preset_watch", watch)
            schedule.add("input", preset_reload_system)
        clock = world.resource("clock")
        frames = 0
        pacer = pygame.time.Clock()
        last = time.perf_counter()
        while True:
            now = time.perf_counter()
            # Clamp dt so a stalled frame (a drag of the window, a regeneration) does not jump.
            clock.dt_s = min(now - last, 0.1)
            clock.time_s += clock.dt_s
            last = now
            schedule.run(world)
            frames += 1
            if on_frame is not None:
                on_frame(world, frames)
            if world.resource("input").quit or (max_frames is not None and frames >= max_frames):
                break
            pacer.tick(MAX_FPS)  # sleep off what is left of the frame: no busy loop when idle
    finally:
        pygame.quit()
    return world


def _window_progress(label: str, done: int, total: int) -> None:
    """Show a long job's progress in the window between its batches; Esc or closing the window
    cancels it (raises systems.generation.erosion.Cancelled)."""
    import pygame

    from systems.generation.erosion import Cancelled

    screen = pygame.display.get_surface()
    if screen is None:
        return
    for event in pygame.event.get((pygame.QUIT, pygame.KEYDOWN)):
        if event.type == pygame.QUIT or event.key == pygame.K_ESCAPE:
            raise Cancelled
    w, h = screen.get_size()
    width = max(10, min(420, w - 40))
    x, y = (w - width) // 2, h // 2
    pygame.draw.rect(screen, (24, 28, 34), (x - 12, y - 34, width + 24, 64))
    pygame.draw.rect(screen, (70, 74, 80), (x, y, width, 14))
    pygame.draw.rect(screen, (90, 170, 255), (x, y, int(width * done / max(total, 1)), 14))
    font = pygame.font.Font(None, 22)
    screen.blit(font.render(f"{label}: {100 * done // max(total, 1)} %   (Esc cancels)", True, (235, 235, 235)),
                (x, y - 26))
    pygame.display.flip()


def _splash(screen, text: str) -> None:
    import pygame

    screen.fill((30, 34, 40))
    font = pygame.font.Font(None, 26)
    label = font.render(text, True, (230, 230, 230))
    screen.blit(label, label.get_rect(center=screen.get_rect().center))
    pygame.display.flip()
    pygame.event.pump()
