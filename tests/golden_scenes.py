"""The scenes behind the golden images (shared by the test and tools/regen_golden.py)."""

from relief.engine.preset import apply_overrides
from relief.engine.sources import builtin_presets, resolve

SIZE = ["render.width=128", "render.height=96"]

SCENES = {
    "default_gouraud": ("default", []),
    "default_flat": ("default", ["render.shading=flat"]),
    "shadows_hard_low_sun": ("default", ["render.shadow_filter=none", "light.direction=[1.0, -0.4, -0.2]"]),
    "shadows_soft_low_sun": ("default", ["render.shadow_filter=pcf5", "light.direction=[1.0, -0.4, -0.2]"]),
    "shadow_map_hard_low_sun": ("default", ["render.shadow_method=map", "render.shadow_filter=none",
                                            "light.direction=[1.0, -0.4, -0.2]"]),
    "shadows_soft_point_light": ("default", ["render.shadow_filter=pcf5", "light.type=point",
                                             "light.position=[20, 70, 128]"]),
    "default_fxaa": ("default", ["render.aa=fxaa"]),
    "point_light_phong": ("default", [
        "render.shading=phong", "light.type=point", "light.position=[60, 70, 200]",
        "camera.position=[128, 30, 200]", "camera.target=[128, 12, 60]", "camera.near=0.5",
    ]),
    "point_light_low_camera": ("default", [
        "light.type=point", "light.position=[60, 70, 200]",
        "camera.position=[128, 30, 200]", "camera.target=[128, 12, 60]", "camera.near=0.5",
    ]),
}


# A thumbnail of every built-in preset, so a change to any of them shows up in review.
SCENES.update({f"preset_{name}": (name, []) for name in builtin_presets() if name != "default"})


def scene_preset(name: str) -> dict:
    source, overrides = SCENES[name]
    return apply_overrides(resolve(source), SIZE + overrides, name)
