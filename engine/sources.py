"""What a SOURCE on the command line means: a built-in preset name, a preset file, a heightmap
file or a world (WORLD.zarr)."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from .errors import ReliefError
from .heightmaps import heightmap_elevation, heightmap_size, is_heightmap
from .preset import BIG_MAP_MAX_ERROR_PX, MAX_TERRAIN_SIZE, apply_overrides, defaults, load_preset_file, parse_yaml, validate
from .preset.schema import LAND_MATERIALS
from .worldstore import is_world

DEFAULT_PRESET = "default"


def presets_dir() -> Path:
    from relief import assets

    return Path(assets.__file__).resolve().parent / "presets"


def builtin_presets() -> dict[str, Path]:
    """Built-in preset names (file stems) and their files, sorted by name."""
    return {p.stem: p for p in sorted(presets_dir().glob("*.yaml"))}


def describe(path: Path) -> str:
    doc = parse_yaml(path.read_text(encoding="utf-8"), str(path))
    return str(doc.get("description", "")) if isinstance(doc, dict) else ""


def heightmap_preset(path: Path) -> dict[str, Any]:
    """The default preset over a heightmap file, with height and lens scaled to its size so that
    its proportions match the default terrain's."""
    base = defaults()
    w, h = heightmap_size(path)
    if w < 2 or h < 2:
        raise ReliefError(f"{path}: heightmap is {w}x{h} pixels; it needs at least 2x2")
    scale = (max(w, h) - 1) / (base["terrain"]["size"] - 1)
    # A heightmap is land as it is: no water plane, and land bands (its valleys are not a lake).
    doc = {"terrain": {"heightmap": str(path.resolve()),
                       "max_height": base["terrain"]["max_height"] * scale, "water_level": None},
           "materials": copy.deepcopy(LAND_MATERIALS),
           "camera": {"far": base["camera"]["far"] * max(1.0, scale)}}
    elevation = heightmap_elevation(path)
    if elevation is not None:
        # Real elevations: their relief is the height of h = 1, and with a geotransform the
        # samples' spacing is the cell size: true scale (terrain.vertical_exaggeration scales
        # the height).
        t = doc["terrain"]
        where = f"elevations {elevation.lo:g} to {elevation.hi:g}"
        if elevation.cell is not None:
            t["max_height"] = max(elevation.relief, 1e-3)
            t["cell_size"] = elevation.cell
            extent = elevation.cell * (max(w, h) - 1)
            doc["camera"]["far"] = max(doc["camera"]["far"], 4.0 * extent)
            doc["camera"]["near"] = max(0.5, extent / 20000.0)
            where += f", {elevation.cell:g} m between samples (true scale)"
        else:  # no geotransform: the spacing is unknown, so the default's proportions stay
            where += " (no geotransform: drawn with the default proportions)"
        if elevation.nodata:
            where += f"; {elevation.nodata:,} nodata samples filled from the ground around them"
        doc["description"] = f"{path.name} ({w}x{h}): {where}"
    if w * h > MAX_TERRAIN_SIZE**2:
        # Too big for the full mesh: drawn by the level of detail at full resolution, and the
        # preset says so (`relief preset show`).
        doc["render"] = {"lod": {"max_error_px": BIG_MAP_MAX_ERROR_PX}}
        doc["description"] = (f"{path.name} ({w}x{h}), drawn with the level of detail (render.lod.max_error_px "
                              f"{BIG_MAP_MAX_ERROR_PX:g}): "
                              f"larger than the full mesh's limit of {MAX_TERRAIN_SIZE}x{MAX_TERRAIN_SIZE} vertices")
    return validate(doc, str(path))


def world_preset(path: Path) -> dict[str, Any]:
    """The preset a world was built from, over the world's heights: its materials, light and
    render settings, its terrain's proportions kept at the world's size (``max_height`` scaled
    as for a heightmap file), the camera framing the whole world, and the level of detail on
    where the full mesh could not hold it."""
    from .worldstore import check_complete, tiling_of

    attrs, _ = check_complete(path)
    rows, cols = tiling_of(attrs).shape
    doc = dict(attrs["preset"])
    doc.pop("description", None)
    terrain = dict(doc.get("terrain", {}))
    for key in ("size", "seed", "generator", "grid", "octaves", "persistence", "lacunarity"):
        terrain.pop(key, None)
    terrain["heightmap"] = str(path.resolve())
    terrain["max_height"] = float(attrs["max_height"])
    terrain["cell_size"] = float(attrs["cell_size"])
    doc["terrain"] = terrain
    doc.pop("erosion", None)  # baked into the world
    scale = float(attrs["scale"])
    camera = dict(doc.get("camera", {}))
    if scale != 1.0:
        camera.pop("position", None)
        camera.pop("target", None)
        camera["far"] = float(camera.get("far", defaults()["camera"]["far"])) * scale
    doc["camera"] = camera
    if rows * cols > MAX_TERRAIN_SIZE**2:
        render = dict(doc.get("render", {}))
        lod = dict(render.get("lod", {}))
        lod["max_error_px"] = lod.get("max_error_px") or BIG_MAP_MAX_ERROR_PX
        render["lod"] = lod
        doc["render"] = render
    doc["description"] = f"{path.name}: a {cols}x{rows} world of {attrs['tiling']['tiles_x']}x{attrs['tiling']['tiles_y']} tiles"
    return validate(doc, str(path))


def resolve(source: str | None, overrides: list[str] | None = None, size: tuple[int, int] | None = None) -> dict[str, Any]:
    """The effective preset for a SOURCE (None: the built-in default), ``--set`` items and a
    ``--size``."""
    if source is None:
        source = DEFAULT_PRESET
    builtins = builtin_presets()
    path = Path(source)
    if source in builtins and not path.exists():
        preset, name = load_preset_file(builtins[source]), str(builtins[source])
    elif is_world(path):
        preset, name = world_preset(path), str(path)
    elif is_heightmap(path):
        if not path.exists():
            raise ReliefError(f"{source}: no such heightmap file")
        preset, name = heightmap_preset(path), str(path)
    elif path.suffix.lower() in (".yaml", ".yml"):
        preset, name = load_preset_file(path), str(path)
    else:
        known = ", ".join(builtins)
        raise ReliefError(f"{source}: expected a preset .yaml, a heightmap (.png, .tif, .r16, .raw, .npy), a world .zarr "
                          f"or a built-in preset ({known})")
    if overrides:
        preset = apply_overrides(preset, overrides, name)
    if size is not None:
        preset["render"]["width"], preset["render"]["height"] = size
    return preset


def parse_size(text: str) -> tuple[int, int]:
    """``800x600`` → (800, 600), each from 1 to 8192."""
    from .preset import MAX_IMAGE_SIZE

    w, sep, h = text.lower().partition("x")
    try:
        width, height = int(w), int(h)
    except ValueError:
        width = height = -1
    if not sep or not (1 <= width <= MAX_IMAGE_SIZE and 1 <= height <= MAX_IMAGE_SIZE):
        raise ReliefError(f"--size: expected WIDTHxHEIGHT with each from 1 to {MAX_IMAGE_SIZE}, got {text!r}")
    return width, height


def watched_file(source: str | None) -> Path | None:
    """The preset file behind a SOURCE (None for a heightmap), for live reload."""
    if source is None:
        source = DEFAULT_PRESET
    path = Path(source)
    if path.suffix.lower() in (".yaml", ".yml") and path.exists():
        return path.resolve()
    builtins = builtin_presets()
    if source in builtins and not path.exists():
        return builtins[source]
    return None
