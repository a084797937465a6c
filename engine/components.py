"""Component dtypes and resource types shared by the systems.

Small components are rows of structured numpy arrays (one table per component):

* ``terrain_noise``: what the heightmap generator reads; changing it regenerates the heightmap;
* ``terrain_shape``: how the heightmap becomes a mesh; changing it rebuilds the mesh only;
* ``camera``: pose, lens and the matrices derived from them;
* ``light``: kind, direction or position, ambient term.

Large components are arrays owned by an entity (``heightmap``, ``materials``, ``mesh``,
``vertex_colors``, ``triangle_colors``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Enum tables: the preset's names for each choice, in the order of the integer codes the
# components store (``GENERATORS.index(name)``). The schema, the panel and the systems all read
# these, so a new choice is added in one place.
GENERATORS = ("perlin", "diamond_square", "hills")
FRACTALS = ("fbm", "ridged", "billow")
FBM, RIDGED, BILLOW = range(3)
HILL_SHAPES = ("dome", "gauss")
LIGHT_KINDS = ("directional", "point")
LIGHT_DIRECTIONAL, LIGHT_POINT = range(2)
SHADINGS = ("flat", "gouraud", "phong")
SHADOW_FILTERS = ("none", "pcf3", "pcf5")  # PCF radius 0, 1, 2 texels
AA_MODES = ("none", "fxaa")  # render.aa
SHADOW_METHODS = ("heightfield", "map")  # a directional light's; a point light always has a map

TERRAIN_NOISE = np.dtype([
    ("generated", np.bool_),  # False: the heightmap was loaded from a file
    ("size", np.int32),
    ("seed", np.int64),
    ("grid", np.int32),
    ("octaves", np.int32),
    ("persistence", np.float64),
    ("lacunarity", np.float64),
    ("fractal", np.int8),  # index into FRACTALS
    ("warp_strength", np.float64),
    ("warp_frequency", np.float64),
    ("tileable", np.bool_),
    ("generator", np.int8),  # index into GENERATORS
    ("roughness", np.float64),  # diamond-square
    ("hills_count", np.int64),
    ("hills_radius_min", np.float64),
    ("hills_radius_max", np.float64),
    ("hills_gauss", np.bool_),
])

TERRAIN_SHAPE = np.dtype([
    ("max_height", np.float64),
    ("cell_size", np.float64),
    ("detail", np.int32),
    ("water_level", np.float64),  # -1: none
])

# An orbit around a centre (a light's or the camera's): time-based, so the same clock gives the
# same pose. It starts from wherever its owner is when it is switched on (no jump).
ORBIT = np.dtype([
    ("enabled", np.bool_),
    ("period_s", np.float64),
    ("clockwise", np.bool_),  # seen from above
    ("elevation_deg", np.float64),  # lights only: the orbit's height above the horizon
    ("centre", np.float64, 3),
    ("auto_centre", np.bool_),  # centre on the terrain once its mesh exists
    ("running", np.bool_),  # started: t0 and azimuth0 are valid
    ("t0", np.float64),
    ("azimuth0", np.float64),
])

CAMERA = np.dtype([
    ("position", np.float64, 3),
    ("target", np.float64, 3),
    ("up", np.float64, 3),
    ("fov_y", np.float64),
    ("near", np.float64),
    ("far", np.float64),
    ("auto_position", np.bool_),  # frame the terrain once its mesh exists
    ("auto_target", np.bool_),
    ("view_from_world", np.float64, (4, 4)),
    ("clip_from_view", np.float64, (4, 4)),
    ("orbit", ORBIT),  # animation.camera_orbit
])

LIGHT = np.dtype([
    ("kind", np.int8),  # LIGHT_DIRECTIONAL or LIGHT_POINT
    ("direction", np.float64, 3),
    ("position", np.float64, 3),
    ("auto_position", np.bool_),
    ("ambient", np.float64),
    ("color", np.float64, 3),
    ("orbit", ORBIT),
])

MATERIAL_BAND = np.dtype([
    ("name", "U32"),
    ("up_to", np.float32),
    ("color", np.float32, 3),
    ("kd", np.float32),
    ("ks", np.float32),
    ("shininess", np.float32),
    ("water", np.bool_),
    ("clear_depth", np.float32),  # a water band's: how deep (normalised height) the bed shows through
    ("blend", np.float32),  # width of the fade at its up_to edge into the next band (normalised height)
    ("max_slope_deg", np.float32),  # steeper ground takes another band (systems.shading.slope_successors)
])


@dataclass
class Scene:
    """The entity ids of the scene's fixed cast."""

    terrain: int
    camera: int
    light: int


@dataclass
class RenderSettings:
    width: int
    height: int
    shading: str
    background: tuple[int, int, int]
    shadows: bool = False
    shadow_map: int = 1024
    shadow_filter: str = "none"
    shadow_method: str = "heightfield"
    sky: bool = False  # render.sky: a gradient by view elevation (False: the flat background)
    fog: float = 0.0  # render.fog: haze visibility in terrain widths (0: none)
    aa: str = "none"  # render.aa: anti-aliasing of the finished frame
    ao: float = 0.0  # render.ao: ambient occlusion strength (0: none)
    lod_max_error_px: float = 0.0  # render.lod.max_error_px: 0 draws the full mesh
    lod_cache_mb: int = 256  # render.lod.cache_mb: a streamed world's decoded samples

    @property
    def pcf_radius(self) -> int:
        return SHADOW_FILTERS.index(self.shadow_filter)


@dataclass
class InputState:
    """What the user did since the last frame, written by the input system (or a test)."""

    orbit_dx: float = 0.0  # pixels dragged with the orbit button (left)
    orbit_dy: float = 0.0
    pan_dx: float = 0.0  # pixels dragged with the pan buttons (right or middle)
    pan_dy: float = 0.0
    look_dx: float = 0.0  # mouse motion in fly mode (the pointer is captured)
    look_dy: float = 0.0
    zoom_steps: float = 0.0  # wheel notches, positive towards the scene
    cursor: tuple[int, int] | None = None  # pointer position in pixels, if over the window
    quit: bool = False
    resize: tuple[int, int] | None = None
    keys_pressed: list[int] = field(default_factory=list)  # pressed this frame
    mods: list[int] = field(default_factory=list)  # modifier state of each press in keys_pressed
    keys_down: set[int] = field(default_factory=set)  # held now (movement keys)
    dropped: list[str] = field(default_factory=list)  # files dropped on the window
    drag_in_view: bool = True  # the current mouse drag began over the 3D view (not the panel)

    def clear(self) -> None:
        """Forget this frame's events; held keys and the cursor persist."""
        self.orbit_dx = self.orbit_dy = self.pan_dx = self.pan_dy = 0.0
        self.look_dx = self.look_dy = self.zoom_steps = 0.0
        self.resize = None
        self.keys_pressed.clear()
        self.mods.clear()
        self.dropped.clear()

    def press(self, key: int, mod: int = 0) -> None:
        """Record a key press (the input system's, or a test's)."""
        self.keys_pressed.append(key)
        self.mods.append(mod)

    def pressed(self, key: int, mod: int = 0) -> bool:
        """Was ``key`` pressed this frame with (at least) modifier ``mod`` (a KMOD_* mask)?"""
        return any(k == key and (mod == 0 or m & mod) for k, m in zip(self.keys_pressed, self.mods, strict=True))


@dataclass
class Controls:
    """The ``controls`` resource: the explorer's modes and what the HUD should say."""

    fly: bool = False  # fly mode (WASD, mouse look) instead of orbiting
    walk: bool = False  # in fly mode, keep a set height above the ground
    walk_height: float = 2.0  # world units above the ground when walking
    show_help: bool = False
    show_systems: bool = False
    show_minimap: bool = True
    message: str = ""  # shown in the HUD until message_until (clock time)
    message_until: float = 0.0

    def say(self, text: str, now: float, seconds: float = 4.0) -> None:
        self.message = text
        self.message_until = now + seconds


@dataclass
class Clock:
    """Wall-clock time of the app, advanced once per frame."""

    time_s: float = 0.0
    dt_s: float = 0.0


def materials_array(bands: list[dict]) -> np.ndarray:
    out = np.zeros(len(bands), MATERIAL_BAND)
    for i, b in enumerate(bands):
        out[i] = (b["name"], b["up_to"], b["color"], b["kd"], b["ks"], b["shininess"], b.get("water", False),
                  b.get("clear_depth", 0.0), b.get("blend", 0.0), b.get("max_slope_deg", 90.0))
    return out
