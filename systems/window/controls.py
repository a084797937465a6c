"""The explorer's keys and files: modes, view reset, overlays, saving, dropping files.

| key | what |
|---|---|
| F or Tab | fly mode on / off (WASD move, mouse look, Q / E down / up, Shift faster) |
| G | walk: in fly mode, keep a set height above the ground |
| R | reset the view to the preset's camera |
| P | show / hide the parameter panel (systems/panel.py) |
| H or F1 | show / hide the controls overlay |
| T | show / hide per-system milliseconds in the HUD |
| Ctrl+S | save the heightmap as a 16-bit PNG |
| F12 | save a screenshot (PNG) |
| Ctrl+P | save the current scene as a preset YAML that reloads to the same view |
| drop a file | open a heightmap (.png, .tif, .r16, .raw, .npy) or a preset (.yaml) |

Saved files go to the current folder under names that never replace an earlier file.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from relief.engine.components import Controls
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write, save_rgb_png
from relief.engine.heightmaps import is_heightmap, save_heightmap
from relief.engine.keys import KEY_F, KEY_F1, KEY_F12, KEY_G, KEY_H, KEY_M, KEY_P, KEY_R, KEY_S, KEY_T, KEY_TAB, KMOD_CTRL, KMOD_META
from relief.engine.preset import dump_preset, load_preset_file
from relief.engine.scene import apply_camera, apply_preset
from relief.engine.sources import heightmap_preset
from relief.engine.world import World

HELP = [
    ("left drag", "orbit around the target"),
    ("right / middle drag", "pan"),
    ("wheel", "zoom to the pointer"),
    ("F or Tab", "fly mode: WASD, mouse look, Q/E down/up, Shift faster"),
    ("G", "walk (fly mode): stay above the ground"),
    ("R", "reset the view"),
    ("Space", "light orbit on / off"),
    ("L", "fix the light at the camera"),
    ("P", "parameter panel"),
    ("Ctrl+Z", "undo the last panel edit"),
    ("T", "per-system milliseconds"),
    ("M", "minimap on / off"),
    ("Ctrl+S / F12 / Ctrl+P", "save heightmap / screenshot / preset"),
    ("drop a file", "open a heightmap or a preset"),
    ("H or F1", "this help"),
    ("Esc", "leave fly mode, or quit"),
]


def free_name(stem: str, suffix: str, folder: Path | None = None) -> Path:
    """``stem-001.suffix``, or the first number not taken in ``folder``."""
    folder = Path.cwd() if folder is None else folder
    for k in range(1, 100000):
        path = folder / f"{stem}-{k:03d}{suffix}"
        if not path.exists():
            return path
    raise ReliefError(f"{folder}: no free name for {stem}-NNN{suffix}")


def current_preset(world: World) -> dict:
    """The scene as it is now, as a preset: the camera and light where they are."""
    preset = copy.deepcopy(world.resource("preset"))
    cam_row, light_row = world.row("camera"), world.row("light")
    cam = preset["camera"]
    cam["position"] = np.asarray(cam_row["position"], float).round(6).tolist()
    cam["target"] = np.asarray(cam_row["target"], float).round(6).tolist()
    light = preset["light"]
    light["direction"] = np.asarray(light_row["direction"], float).round(6).tolist()
    if light["type"] == "point":
        light["position"] = np.asarray(light_row["position"], float).round(6).tolist()
    light["orbit"]["enabled"] = bool(light_row["orbit"]["enabled"])
    settings = world.resource("settings")
    preset["render"]["width"], preset["render"]["height"] = settings.width, settings.height
    return preset


SAVED = "saved from relief explore"


def _save(world: World, what: str, folder: Path | None) -> Path:
    if what == "heightmap":
        path = free_name("relief-heightmap", ".png", folder)
        return save_heightmap(path, world.get(world.single("terrain_shape"), "heightmap"), bits=16)
    if what == "screenshot":
        return save_rgb_png(free_name("relief-screenshot", ".png", folder), world.resource("framebuffer"))
    preset = current_preset(world)
    # What the scene was described as may no longer hold (another generator, other bands): say
    # where the saved preset came from instead.
    was = preset["description"].strip().removeprefix(SAVED).removeprefix(", starting from: ")
    preset["description"] = f"{SAVED}, starting from: {was}" if was else SAVED
    text = dump_preset(preset).encode("utf-8")
    return atomic_write(free_name("relief-preset", ".yaml", folder), lambda f: f.write(text))


def _open(world: World, file: str) -> str:
    """Open a dropped heightmap or preset; returns what to tell the user."""
    path = Path(file)
    current = world.resource("preset")
    if is_heightmap(path):
        new = copy.deepcopy(current)
        scaled = heightmap_preset(path)
        new["terrain"].update(heightmap=scaled["terrain"]["heightmap"], max_height=scaled["terrain"]["max_height"],
                              flip_y=False, luminance=False)
        new["camera"].update(position=None, target=None)  # frame the new terrain
    elif path.suffix.lower() in (".yaml", ".yml"):
        new = load_preset_file(path)
    else:
        raise ReliefError(f"{path}: not a heightmap (.png, .tif, .r16, .raw, .npy) or a preset (.yaml)")
    apply_preset(world, new, previous=current)  # loads everything first: on error nothing changes
    return f"opened {path.name}"


def controls_system(world: World) -> None:
    """Handle the explorer's keys and dropped files (see the module's table)."""
    inp = world.resource("input")
    if not inp.keys_pressed and not inp.dropped:
        return
    controls = world.resource("controls")
    now = world.resource("clock").time_s
    folder = world.resource("save_folder") if world.has_resource("save_folder") else None
    if inp.pressed(KEY_F) or inp.pressed(KEY_TAB):
        controls.fly = not controls.fly
        controls.say("fly: WASD, mouse look, Q/E, Shift; Esc or F to leave" if controls.fly else "orbit", now)
    if inp.pressed(KEY_G):
        controls.walk = not controls.walk
        controls.say(f"walk {'on' if controls.walk else 'off'}", now)
        world.mark_changed("camera")
    if inp.pressed(KEY_H) or inp.pressed(KEY_F1):
        controls.show_help = not controls.show_help
    if inp.pressed(KEY_T):
        controls.show_systems = not controls.show_systems
    if inp.pressed(KEY_M):
        controls.show_minimap = not controls.show_minimap
    if inp.pressed(KEY_R):
        apply_camera(world, world.resource("preset")["camera"])
        controls.say("view reset", now)
    for what, key, mod in (("heightmap", KEY_S, KMOD_CTRL | KMOD_META), ("screenshot", KEY_F12, 0),
                           ("preset", KEY_P, KMOD_CTRL | KMOD_META)):
        if inp.pressed(key, mod):
            try:
                controls.say(f"saved {what}: {_save(world, what, folder)}", now, 6.0)
            except ReliefError as exc:
                controls.say(f"not saved: {exc}", now, 8.0)
    for file in inp.dropped:
        try:
            controls.say(_open(world, file), now)
        except ReliefError as exc:
            controls.say(f"not opened: {exc}", now, 8.0)


def install(world: World) -> None:
    """The controls plugin: the explorer's modes and HUD message (the ``controls`` resource)."""
    world.insert_resource("controls", Controls())


SYSTEMS = (("update", controls_system),)
