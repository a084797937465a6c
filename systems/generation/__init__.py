"""Generation: the heightmap (noise) and the terrain mesh built from it."""

from __future__ import annotations

import numpy as np

from engine.world import World

from .generators import GENERATORS, diamond_square, hills
from .mesh import Mesh, build_mesh
from .noise import FRACTALS, normalise, perlin_heightmap

__all__ = ["Mesh", "build_mesh", "perlin_heightmap", "heightmap_system", "mesh_system"]


def heightmap_system(world: World) -> None:
    """Regenerate the heightmap when the noise settings changed (not for loaded heightmaps)."""
    if not world.changed("terrain_noise"):
        return
    terrain = world.resource("scene").terrain
    row = world.table("terrain_noise").data[world.table("terrain_noise").row(terrain)]
    if not row["generated"]:
        return
    h = generate(row)
    if world.has(terrain, "heightmap"):
        world.replace(terrain, "heightmap", h)
    else:
        world.insert(terrain, "heightmap", h)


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


def mesh_system(world: World) -> None:
    """Rebuild the mesh when the heightmap, its shape settings or the material bands changed."""
    if not world.changed("heightmap", "terrain_shape", "materials"):
        return
    terrain = world.resource("scene").terrain
    if not world.has(terrain, "heightmap"):
        return
    shape = world.table("terrain_shape").data[world.table("terrain_shape").row(terrain)]
    bands = world.get(terrain, "materials")
    water = float(shape["water_level"])
    mesh = build_mesh(
        world.get(terrain, "heightmap"), int(shape["detail"]), float(shape["cell_size"]),
        float(shape["max_height"]), np.asarray(bands["up_to"], np.float32), None if water < 0 else water,
    )
    if world.has(terrain, "mesh"):
        world.replace(terrain, "mesh", mesh)
    else:
        world.insert(terrain, "mesh", mesh)
