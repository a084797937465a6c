"""The app: the world and the schedules composed from the system plugins, the headless frame
and the window run.

The app sits above the systems: it lists the plugins (system packages) in the order their
systems run within each stage, and never names a kernel's buffer. Each plugin has
``install(world)`` (its stores and resources) and ``SYSTEMS`` (``(stage, system)`` pairs).
Worlds and schedules are built apart because they are used apart: the tests run several
schedules over one world, and ``scene_heightmap`` runs a generation-only one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from relief.engine.scene import apply_preset, spawn_scene
from relief.engine.schedule import Schedule
from relief.engine.world import World
from relief.systems import antialias, atmosphere, camera, generation, light, lod, raster, shading, shadow
from relief.systems.generation import heightmap_system, mesh_system
from relief.systems.window import controls

# Within a stage, systems run in the order their plugins are listed here: generation and the
# level of detail's pyramid before the camera and the light (framing and automatic placement
# need the terrain's bounds); the LOD's node selection opens the shadow stage, after the camera;
# per-pixel shading follows the rasterizer and precedes the sky in the raster stage, and the
# anti-aliasing comes last, over the finished frame.
PLUGINS = (controls, generation, lod, light, camera, shadow, raster, shading, atmosphere, antialias)


def build_world(preset: dict[str, Any]) -> World:
    """A world holding the preset's terrain, camera and light, with every plugin's stores and
    resources.

    A ``terrain.heightmap`` file is loaded here (errors are :class:`ReliefError`); generated
    terrain is produced by the schedule's first run.
    """
    world = World()
    spawn_scene(world, preset)
    for plugin in PLUGINS:
        plugin.install(world)
    apply_preset(world, preset)
    return world


def core_schedule() -> Schedule:
    """Every stage but input and present: what a headless frame runs."""
    s = Schedule()
    for plugin in PLUGINS:
        for stage, system in plugin.SYSTEMS:
            s.add(stage, system)
    return s


def scene_world(preset: dict[str, Any], mesh: bool = False) -> World:
    """A world of the preset with its generation run and nothing drawn: the heightmap
    (generated, or loaded and eroded), the colormap, and with ``mesh`` the full grid, whatever
    ``render.lod`` says (what the exports write)."""
    if mesh:
        preset = {**preset, "render": {**preset["render"], "lod": {**preset["render"]["lod"], "max_error_px": 0.0}}}
    world = build_world(preset)
    schedule = Schedule().add("generation", heightmap_system)  # generates, or erodes a loaded map
    if mesh:
        schedule.add("generation", mesh_system)
    schedule.run(world)
    return world


def scene_heightmap(preset: dict[str, Any]) -> np.ndarray:
    """The preset's heightmap (generated or loaded), ``(H, W) float32`` in [0, 1]."""
    world = scene_world(preset)
    return world.get(world.resource("scene").terrain, "heightmap")


def scene_mesh(preset: dict[str, Any]):
    """The preset's terrain mesh and material bands (generation only, no rendering): the full
    grid, whatever ``render.lod`` says."""
    world = scene_world(preset, mesh=True)
    terrain = world.resource("scene").terrain
    return world.get(terrain, "mesh"), world.get(terrain, "materials")


def render_frame(preset: dict[str, Any]) -> np.ndarray:
    """One frame of ``preset``, headless: an ``(H, W, 3) uint8`` image."""
    from relief.engine.app import warmup

    helper = warmup.start()  # a first launch: compile the raster stage in parallel
    world = build_world(preset)
    schedule = core_schedule()
    if helper is not None:
        schedule.add("shadow", helper.early)  # the last system before the shading
        schedule.add("shading", helper.system)
    schedule.run(world)
    return world.resource("framebuffer")


def window_schedule() -> Schedule:
    """The core schedule with the window's input and present stages."""
    from relief.systems.window import loop

    s = core_schedule()
    for stage, system in loop.SYSTEMS:
        s.add(stage, system)
    return s


def run_window(preset: dict[str, Any], max_frames: int | None = None, title: str = "Relief",
               on_frame: Callable[[World, int], None] | None = None, watch=None) -> World:
    """Explore ``preset`` in a resizable pygame window until Esc, the close button, or
    ``max_frames`` frames. ``on_frame(world, n)`` runs after frame ``n`` (tests post events
    from it). ``watch`` (a :class:`relief.systems.window.reload.PresetWatch`) reloads the preset
    file when it changes. Returns the world as it was at the end."""
    from relief.engine.app import warmup
    from relief.systems.window import loop

    started = time.perf_counter()
    world = build_world(preset)
    settings = world.resource("settings")
    try:
        screen = loop.open_display(settings.width, settings.height, title)
        helper = warmup.start()  # a first launch: compile the raster stage in parallel
        loop.splash(screen, "Loading..." if helper is None and warmup.cache_warm() else
                    "Compiling the renderer... (the first launch only: about 15 s)")
        loop.install(world, settings.width, settings.height)
        schedule = window_schedule()
        if helper is not None:
            schedule.add("shadow", helper.early)  # the last system before the shading
            schedule.add("shading", helper.system)
        if watch is not None:
            from relief.systems.window.reload import preset_reload_system

            world.insert_resource("preset_watch", watch)
            schedule.add("input", preset_reload_system)

        def frame_hook(w: World, n: int) -> None:
            if n == 1 and helper is not None:  # a first launch: say the wait is over, and that it was once
                print(f"relief: first frame after {time.perf_counter() - started:.1f} s (compiled once: later "
                      "launches load the renderer from the cache)", file=sys.stderr, flush=True)
            if on_frame is not None:
                on_frame(w, n)

        loop.run(world, schedule, max_frames, frame_hook)
    finally:
        loop.close()
    return world
