"""The preset schema, in one place: every key with its kind, default, bounds and meaning, and
the size limits. ``docs/presets.md`` is generated from it (``tools/gen_preset_docs.py``);
the loader (``relief.engine.preset``) validates documents against it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

from relief.engine.components import AA_MODES, FRACTALS, GENERATORS, HILL_SHAPES, LIGHT_KINDS, SHADINGS, SHADOW_FILTERS, SHADOW_METHODS

# What one mesh vertex costs across the systems' buffers, in bytes: position, normal (24), height
# and band (8), two triangles' indices (24), lit and ambient colours (24), vertex stage (clip,
# screen, 1/w, outcode: 37), varyings (40), shadow-map coordinates (37), noise in float64 (8).
BYTES_PER_SAMPLE = 202
# Largest terrain we accept: 4097² samples is 16.8 M vertices, about 3.4 GB of buffers.
MAX_TERRAIN_SIZE = 4097
# With the level of detail only the heightmap (4 bytes a sample) and the nodes in view are held.
MAX_LOD_TERRAIN_SIZE = 16385
# The level of detail's error bound a terrain bigger than MAX_TERRAIN_SIZE² gets when its preset
# asks for the full mesh (generated maps, heightmap files, worlds).
BIG_MAP_MAX_ERROR_PX = 1.0


def terrain_memory(samples: int) -> str:
    """What a terrain of ``samples`` vertices needs, for error messages."""
    return f"about {samples * BYTES_PER_SAMPLE / 2**30:.1f} GB"
MAX_IMAGE_SIZE = 8192


@dataclass(frozen=True)
class Field:
    """One preset key: its kind, default, bounds and meaning.

    kind is one of ``int``, ``float``, ``bool``, ``str``, ``enum``, ``vec3``, ``color``,
    ``path``. ``lo``/``hi`` bound numbers (``open_lo``/``open_hi`` exclude the bound).
    """

    kind: str
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False
    explain: Any = None  # optional: value -> why it is refused, appended to the expectation
    words: tuple[str, ...] = ()  # strings accepted besides the kind's values (e.g. "auto")

    def expected(self) -> str:
        if self.kind == "enum":
            text = "one of " + ", ".join(self.choices)
        elif self.kind == "vec3":
            text = "a list of 3 finite numbers [x, y, z]"
        elif self.kind == "color":
            text = "a list of 3 integers [r, g, b] from 0 to 255"
        elif self.kind == "path":
            text = "a file path"
        elif self.kind in ("int", "float"):
            text = "an integer" if self.kind == "int" else "a number"
            lo = None if self.lo is None else ("(" if self.open_lo else "[") + _num(self.lo)
            hi = None if self.hi is None else _num(self.hi) + (")" if self.open_hi else "]")
            if lo and hi:
                text += f" in {lo}, {hi}"
            elif lo:
                text += " > " + _num(self.lo) if self.open_lo else " >= " + _num(self.lo)
            elif hi:
                text += " < " + _num(self.hi) if self.open_hi else " <= " + _num(self.hi)
        else:
            text = {"bool": "true or false", "str": "a string"}[self.kind]
        return text + "".join(f", {w}" for w in self.words) + (" or null" if self.nullable else "")


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


def _band(name: str, up_to: float, color: list[int], kd: float, ks: float, shininess: float, *, water: bool = False,
          blend: float = 0.0, max_slope_deg: float = 90.0) -> dict[str, Any]:
    """A built-in material band with every key written out (``clear_depth`` 0.04, the key's default)."""
    return {"name": name, "up_to": up_to, "color": color, "kd": kd, "ks": ks, "shininess": shininess, "water": water,
            "clear_depth": 0.04, "blend": blend, "max_slope_deg": max_slope_deg}


# A heightmap or DEM opened as SOURCE gets land bands: its low ground is valleys, not a lake.
# Both tables fade their land bands into each other (blend) and give the steepest sixth or so of
# each band's ground to rock (max_slope_deg: about its 85th slope percentile on the built-in maps).
LAND_MATERIALS: list[dict[str, Any]] = [
    _band("valley", 0.25, [96, 128, 72], 0.8, 0.03, 8.0, blend=0.08, max_slope_deg=55.0),
    _band("forest", 0.55, [62, 100, 52], 0.8, 0.04, 8.0, blend=0.08, max_slope_deg=62.0),
    _band("rock", 0.85, [130, 118, 104], 0.85, 0.08, 16.0, blend=0.05),
    _band("snow", 1.00, [240, 240, 246], 0.9, 0.25, 32.0, max_slope_deg=56.0),
]

DEFAULT_MATERIALS: list[dict[str, Any]] = [
    _band("water", 0.30, [38, 84, 170], 0.7, 0.6, 64.0, water=True),
    _band("sand", 0.33, [194, 178, 128], 0.8, 0.05, 8.0, blend=0.02),
    _band("grass", 0.60, [70, 140, 60], 0.8, 0.05, 8.0, blend=0.06, max_slope_deg=48.0),
    _band("rock", 0.82, [128, 120, 112], 0.8, 0.1, 16.0, blend=0.05),
    _band("snow", 1.00, [245, 245, 250], 0.9, 0.3, 32.0, max_slope_deg=56.0),
]

MATERIAL_FIELDS: dict[str, Field] = {
    "name": Field("str", "band", "label shown in the panel and exports"),
    "up_to": Field("float", 1.0, "upper edge of the band in normalised height", 0.0, 1.0),
    "color": Field("color", [128, 128, 128], "base colour, sRGB bytes"),
    "kd": Field("float", 0.8, "diffuse reflectivity", 0.0, 4.0),
    "ks": Field("float", 0.1, "specular reflectivity", 0.0, 4.0),
    "shininess": Field("float", 16.0, "specular exponent", 0.0, 10000.0, open_lo=True),
    "water": Field("bool", False, "the band is water: with terrain.water_level auto, the surface below its top is "
                   "a flat water plane (default: true for a band named water)"),
    "clear_depth": Field("float", 0.04, "for a water band: how deep, in normalised height, the bed shows through "
                         "the water, fading into the band's colour with depth (0: opaque); the bed is the first "
                         "band that is not water", 0.0, 1.0),
    "blend": Field("float", 0.0, "width, in normalised height, of the fade from this band into the next across its "
                   "up_to edge, centred on it (0: a hard edge)", 0.0, 1.0),
    "max_slope_deg": Field("float", 90.0, "the steepest ground the band covers, in degrees; steeper ground (fading "
                           "over 6 degrees) takes the next band after it with a higher limit, else the nearest "
                           "before it (rock on cliffs, not grass or snow); not for water bands", 0.0, 90.0),
}

SCHEMA: dict[str, dict[str, Field]] = {
    "terrain": {
        "size": Field("int", 257, f"samples per side of a generated map (above {MAX_TERRAIN_SIZE} it is drawn "
                      f"with the level of detail: render.lod.max_error_px {BIG_MAP_MAX_ERROR_PX:g} unless set)",
                      2, MAX_LOD_TERRAIN_SIZE,
                      explain=lambda n: f"a {int(n)}² heightmap alone needs {int(n) ** 2 * 4 / 2**30:.1f} GB"),
        "seed": Field("int", 1, "noise seed; the same seed gives the same terrain", 0, 2**31 - 1),
        "generator": Field("enum", "perlin", "heightmap generator: Perlin noise (the settings below), "
                           "diamond-square or the hill algorithm", choices=GENERATORS),
        "grid": Field("int", 4, "Perlin grid cells across the map at the base octave", 1, 1024),
        "octaves": Field("int", 6, "number of noise octaves summed (fBm)", 1, 16),
        "persistence": Field("float", 0.5, "amplitude factor from one octave to the next", 0.0, 1.0),
        "lacunarity": Field("float", 2.0, "frequency factor from one octave to the next", 1.0, 8.0),
        "fractal": Field("enum", "fbm", "how octaves combine: fbm (smooth sum), ridged (sharp crests), "
                         "billow (rounded, puffy)", choices=FRACTALS),
        "warp": {
            "strength": Field("float", 0.0, "domain warping: how far samples are pushed, as a fraction of the map",
                              0.0, 1.0),
            "frequency": Field("float", 2.0, "domain warping: noise cells across the map", 0.1, 64.0),
        },
        "tileable": Field("bool", False, "make the map repeat seamlessly (cell counts are rounded to whole numbers)"),
        "diamond_square": {
            "roughness": Field("float", 0.8, "diamond-square: how slowly detail fades (0 rough, 1 smooth)", 0.0, 1.0),
        },
        "hills": {
            "count": Field("int", 400, "hill algorithm: how many hills", 1, 100000),
            "radius_min": Field("float", 0.05, "hill algorithm: smallest radius, fraction of the map", 0.0, 1.0,
                                open_lo=True),
            "radius_max": Field("float", 0.2, "hill algorithm: largest radius, fraction of the map", 0.0, 1.0,
                                open_lo=True),
            "shape": Field("enum", "dome", "hill algorithm: dome (r² - d²) or gauss", choices=HILL_SHAPES),
        },
        "max_height": Field("float", 40.0, "world height of h = 1 (a DEM opened as SOURCE: its relief, in metres)",
                            0.0, 1e5, open_lo=True),
        "vertical_exaggeration": Field("float", 1.0, "multiplies the terrain's height (max_height): 2 draws real "
                                       "elevations twice as high", 0.0, 1000.0, open_lo=True),
        "cell_size": Field("float", 1.0, "world distance between neighbouring samples", 0.0, 1e4, open_lo=True),
        "detail": Field("int", 1, "mesh step: use every n-th sample", 1, 64),
        "water_level": Field("float", "auto", "normalised height below which the surface is drawn as flat water "
                             "(the heightmap keeps its values); auto: the top of the bands marked water (none if "
                             "no band is); null: no water", 0.0, 1.0, nullable=True, words=("auto",)),
        "heightmap": Field("path", None, "heightmap file (.png, .tif, .r16/.raw, .npy; relative to the preset file); "
                           "replaces generation", nullable=True),
        "colormap": Field("path", None, "colour image draped over the terrain (an orthophoto, a game's colour map) "
                          "instead of the bands' colours, lit the same way; relative to the preset file; sampled at "
                          "each vertex, so any size covers the whole map", nullable=True),
        "flip_y": Field("bool", False, "reverse the heightmap file's rows (for engines whose row 0 is at the bottom); "
                        "the colormap's too"),
        "luminance": Field("bool", False, "accept a colour heightmap image, using its brightness"),
    },
    "camera": {
        "position": Field("vec3", None, "eye position; null frames the whole terrain", nullable=True),
        "target": Field("vec3", None, "point looked at; null is the terrain's centre", nullable=True),
        "up": Field("vec3", [0.0, 1.0, 0.0], "up direction"),
        "fov_y": Field("float", 60.0, "vertical field of view, degrees", 1.0, 179.0),
        "near": Field("float", 0.5, "near clipping distance", 0.0, 1e6, open_lo=True),
        "far": Field("float", 5000.0, "far clipping distance (must exceed near)", 0.0, 1e9, open_lo=True),
    },
    "light": {
        "type": Field("enum", "directional", "light kind", choices=LIGHT_KINDS),
        "direction": Field("vec3", [0.8, -0.5, -0.35], "direction the light travels (directional)"),
        "position": Field("vec3", None, "light position (point lights; null puts it above the terrain)", nullable=True),
        "ambient": Field("float", 0.25, "ambient term of the shading formula", 0.0, 1.0),
        "color": Field("color", [255, 255, 255], "light colour; scales the diffuse and specular terms (white: the plain formula)"),
        "orbit": {
            "enabled": Field("bool", False, "move the light around the terrain (Space toggles it in the window)"),
            "period_s": Field("float", 12.0, "seconds per revolution", 0.0, 1e6, open_lo=True),
            "elevation_deg": Field("float", 35.0, "height of the orbit: degrees above the horizon", -89.0, 89.0),
            "centre": Field("vec3", None, "point the light circles; null is the terrain's centre", nullable=True),
            "clockwise": Field("bool", False, "direction of travel, seen from above"),
        },
    },
    "render": {
        "width": Field("int", 800, "frame width in pixels", 1, MAX_IMAGE_SIZE),
        "height": Field("int", 600, "frame height in pixels", 1, MAX_IMAGE_SIZE),
        "shading": Field("enum", "gouraud", "shading model: flat per triangle, gouraud per vertex, phong per pixel",
                         choices=SHADINGS),
        "background": Field("color", [135, 180, 225], "sky colour behind the terrain (with render.sky, at the zenith)"),
        "sky": Field("bool", True, "a sky: the background colour overhead, paler towards the horizon, a glow around "
                     "a directional light (false: the flat background colour)"),
        "aa": Field("enum", "none", "anti-aliasing of the finished frame: fxaa smooths the jagged edges of the "
                    "silhouette, shorelines, bands and shadows (one pass over the pixels); none", choices=AA_MODES),
        "ao": Field("float", 0.0, "ambient occlusion: how much the ambient light fades where the terrain around "
                    "hides the sky (valleys, under cliffs), swept from the heightmap when the terrain changes; 0: none",
                    0.0, 1.0),
        "fog": Field("float", 4.0, "haze with distance: the distance, in terrain widths, at which it hides 63 % of "
                     "the terrain's colour behind the sky's (0: none)", 0.0, 1000.0),
        "shadows": Field("bool", True, "cast shadows"),
        "shadow_method": Field("enum", "heightfield", "how shadows are found: heightfield (a sweep over the "
                               "terrain's samples along a directional light, or outwards from a point light, tested "
                               "at each pixel's place on the mesh, no depth offset) or map (a shadow map of "
                               "render.shadow_map texels)",
                               choices=SHADOW_METHODS),
        "shadow_map": Field("int", 1024, "shadow map size in texels per side (shadow_method map)", 64, 8192),
        "shadow_filter": Field("enum", "pcf3", "shadow edges: none (hard), pcf3 or pcf5 (soft: a shadow map's "
                               "3x3 or 5x5 texels; with heightfield shadows, a light 1.5° or 3° in radius)",
                               choices=SHADOW_FILTERS),
        "lod": {
            "max_error_px": Field("float", 0.0, "level of detail: how far, in pixels on screen, the drawn surface may "
                                  "stand from the full-resolution one, its vertices at most 4x that apart (0: draw "
                                  f"the full mesh, for terrain up to {MAX_TERRAIN_SIZE}² vertices, bigger terrain "
                                  f"taking {BIG_MAP_MAX_ERROR_PX:g}; 1 draws big maps at a cost set by the screen, not the map; "
                                  "terrain.detail is then unused)", 0.0, 64.0),
            "cache_mb": Field("int", 256, "level of detail: memory for a streamed world's decoded samples (a .zarr "
                              "SOURCE reads the blocks in view, each level's own, and keeps the latest this many "
                              "MB of them)", 16, 65536),
        },
    },
    "erosion": {
        "droplets": Field("int", 0, "hydraulic erosion: water droplets to run (0: none; ~0.6 per map cell is "
                          "a good start)", 0, 50_000_000),
        "seed": Field("int", None, "where droplets start; null uses terrain.seed", 0, 2**31 - 1, nullable=True),
        "lifetime": Field("int", 30, "steps a droplet lives", 1, 1000),
        "inertia": Field("float", 0.05, "how much a droplet keeps its direction (0: always downhill)", 0.0, 1.0),
        "capacity": Field("float", 2.0, "sediment a droplet carries per unit of slope, speed and water", 0.0, 100.0),
        "min_slope": Field("float", 0.01, "slope used for the capacity on flat ground", 0.0, 1.0),
        "erosion_rate": Field("float", 0.2, "fraction of free capacity taken from the ground per step", 0.0, 1.0),
        "deposition_rate": Field("float", 0.2, "fraction of excess sediment dropped per step", 0.0, 1.0),
        "evaporation": Field("float", 0.01, "fraction of water lost per step", 0.0, 1.0),
        "gravity": Field("float", 4.0, "how fast droplets speed up downhill", 0.0, 100.0),
        "radius": Field("int", 3, "erosion brush radius in cells", 1, 16),
        "parts": Field("int", 2, "droplet shares eroded at once (threads); the same bytes for a given value "
                       "on any machine; 1 runs droplets strictly one after another", 1, 16),
        "thermal": {
            "iterations": Field("int", 0, "thermal erosion passes (0: none)", 0, 10000),
            "talus_deg": Field("float", 35.0, "steepest stable slope, degrees; steeper ground slides", 0.0, 89.0),
            "rate": Field("float", 0.5, "fraction of the excess moved per pass", 0.0, 1.0),
        },
    },
    "animation": {
        "camera_orbit": {
            "enabled": Field("bool", False, "circle the camera around its target (demos and the window)"),
            "period_s": Field("float", 30.0, "seconds per revolution", 0.0, 1e6, open_lo=True),
            "clockwise": Field("bool", False, "direction of travel, seen from above"),
        },
    },
}

TOP_LEVEL: dict[str, Field] = {
    "description": Field("str", "", "one line shown by `relief presets`"),
}
ROOT: dict[str, Any] = {**TOP_LEVEL, **SCHEMA}
ROOT_KEYS = (*ROOT, "materials")


def iter_fields(schema: dict[str, Any] = ROOT, prefix: str = ""):
    """Every (dotted key, Field) of a schema, depth first, in declaration order."""
    for name, f in schema.items():
        key = f"{prefix}{name}"
        if isinstance(f, dict):
            yield from iter_fields(f, key + ".")
        else:
            yield key, f


def _defaults(schema: dict[str, Any]) -> dict[str, Any]:
    return {k: _defaults(f) if isinstance(f, dict) else copy.deepcopy(f.default) for k, f in schema.items()}


def defaults() -> dict[str, Any]:
    """The effective preset of an empty file."""
    out = _defaults(ROOT)
    out["materials"] = copy.deepcopy(DEFAULT_MATERIALS)
    return out
