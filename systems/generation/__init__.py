"""Generation: the heightmap (noise) and the terrain mesh built from it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from relief.engine.components import FRACTALS, GENERATORS
from relief.engine.preset import erodes
from relief.engine.world import World

from .erosion import Cancelled, hydraulic, thermal
from .generators import _diamond_square_kernel, _hills_kernel, diamond_square, hills
from .mesh import Mesh, build_mesh
from .noise import fractal_kernel, normalise, perlin_heightmap

__all__ = ["Mesh", "build_mesh", "erode", "perlin_heightmap", "heightmap_system", "mesh_system"]


def heightmap_system(world: World) -> None:
    """Regenerate the heightmap when the generator or erosion settings changed, and erode a
    loaded heightmap (the scene's ``loaded_heightmap``) when the erosion settings ask for it;
    erosion is baked into the heightmap, so exports carry it."""
    if not world.changed("terrain_noise", "erosion"):
        return
    terrain = world.single("terrain_shape")
    row = world.row("terrain_noise", terrain)
    if row["generated"]:
        h = generate(row)
    else:
        if not world.has_resource("loaded_heightmap"):
            return
        h = world.resource("loaded_heightmap")
        if not (world.has_resource("erosion") and erodes(world.resource("erosion"))):
            if world.get(terrain, "heightmap") is not h:
                world.put(terrain, "heightmap", h)  # erosion switched off: the file's own heights
            return
        h = np.asarray(h, np.float32)
    if world.has_resource("erosion"):
        hook = world.resource("progress_hook") if world.has_resource("progress_hook") else None
        try:
            shape = world.table("terrain_shape")
            h = erode(h, world.resource("erosion"), int(row["seed"]), float(shape.get(terrain, "max_height")),
                      float(shape.get(terrain, "cell_size")), hook)
        except Cancelled:
            if world.has_resource("controls"):
                world.resource("controls").say("erosion cancelled: showing the terrain without it",
                                               world.resource("clock").time_s, 6.0)
    world.put(terrain, "heightmap", h)


def erode(h: np.ndarray, settings: dict, terrain_seed: int, max_height: float, cell_size: float,
          hook=None) -> np.ndarray:
    """Apply the preset's ``erosion`` section to a normalised heightmap (a new float32 array);
    ``max_height`` and ``cell_size`` (world units) turn the thermal talus angle into a slope.
    ``hook(label, done, total)`` (the window's progress display) may raise :class:`Cancelled`."""
    thermal_settings = settings["thermal"]
    if not erodes(settings):
        return h
    work = h.astype(np.float64)
    if settings["droplets"] > 0:
        from relief.engine.progress import Progress

        seed = terrain_seed if settings["seed"] is None else settings["seed"]
        bar = Progress(settings["droplets"], "eroding", unit="droplets")

        def progress(done: int, total: int) -> None:
            bar.update(done)
            if hook is not None:
                hook("eroding", done, total)

        try:
            hydraulic(work, settings["droplets"], seed, lifetime=settings["lifetime"], inertia=settings["inertia"],
                      capacity=settings["capacity"], min_slope=settings["min_slope"], erosion=settings["erosion_rate"],
                      deposition=settings["deposition_rate"], evaporation=settings["evaporation"],
                      gravity=settings["gravity"], radius=settings["radius"], parts=settings["parts"],
                      progress=progress)
        finally:
            bar.close()
    if thermal_settings["iterations"] > 0:
        talus = np.tan(np.radians(thermal_settings["talus_deg"])) * cell_size / max_height  # world slope -> per cell
        thermal(work, thermal_settings["iterations"], talus, thermal_settings["rate"])
    return np.clip(work, 0.0, 1.0).astype(np.float32)


def generate(row) -> np.ndarray:
    """The normalised heightmap a ``terrain_noise`` row describes."""
    size, seed = int(row["size"]), int(row["seed"])
    generator = GENERATORS[int(row["generator"])]
    if generator == "diamond_square":
        return normalise(diamond_square(size, seed, float(row["roughness"])))
    if generator == "hills":
        shape = "gauss" if row["hills_gauss"] else "dome"
        return normalise(hills(size, seed, int(row["hills_count"]), float(row["hills_radius_min"]),
                               float(row["hills_radius_max"]), shape))
    return perlin_heightmap(
        size, seed, int(row["grid"]), int(row["octaves"]), float(row["persistence"]), float(row["lacunarity"]),
        FRACTALS[int(row["fractal"])], float(row["warp_strength"]), float(row["warp_frequency"]), bool(row["tileable"]),
    )


def generator_kernel(generator: str, size: int, warp: float):
    """The kernel :func:`generate` calls for a ``size``² map of ``generator`` (a GENERATORS
    name) with ``warp`` strength, or None (a small map's noise is numpy's), so that a command
    can say whether a first launch compiles it; beside :func:`generate`, whose choice it follows."""
    if generator == "diamond_square":
        return _diamond_square_kernel
    if generator == "hills":
        return _hills_kernel
    return fractal_kernel(size, size, warp)


class MeshSettings(NamedTuple):
    """What :func:`build_mesh` takes besides the heightmap, in its order."""

    detail: int
    cell_size: float
    max_height: float
    up_to: np.ndarray  # (B,) float32
    water: float | None  # normalised; None: no water plane


def mesh_settings(world: World, terrain: int) -> MeshSettings:
    """The terrain's mesh settings, from its shape and its bands (the mesh system's, and the
    export's that builds the same grid a band at a time)."""
    shape = world.row("terrain_shape", terrain)
    water = float(shape["water_level"])
    return MeshSettings(int(shape["detail"]), float(shape["cell_size"]), float(shape["max_height"]),
                        np.asarray(world.get(terrain, "materials")["up_to"], np.float32), None if water < 0 else water)


def mesh_system(world: World) -> None:
    """Rebuild the mesh when the heightmap, its shape settings or the material bands changed
    (with ``render.lod`` on, the LOD plugin builds each frame's mesh instead)."""
    terrain = world.single("terrain_shape")
    if world.resource("settings").lod_max_error_px > 0:
        return
    lod_mesh = world.has(terrain, "mesh") and world.get(terrain, "mesh").rows == 1  # LOD was on: no grid
    if not world.changed("heightmap", "terrain_shape", "materials") and not lod_mesh:
        return
    if not world.has(terrain, "heightmap"):
        return
    mesh = build_mesh(world.get(terrain, "heightmap"), *mesh_settings(world, terrain))
    world.put(terrain, "mesh", mesh)


def install(world: World) -> None:
    """The generation plugin: the terrain's ``mesh`` store (the heightmap store is the scene's)."""
    world.register_array("mesh")


SYSTEMS = (("generation", heightmap_system), ("generation", mesh_system))
