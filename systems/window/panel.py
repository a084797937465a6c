"""The parameter panel (P): sliders and buttons over the preset, drawn with pygame_gui.

Every control edits one preset value; the edited preset goes through ``apply_preset`` like a
reloaded file, so only what depends on the change is rebuilt (a light slider never regenerates
the terrain). Dragging a slider applies at most once a frame. Beside each slider its value can
be typed (Enter applies it), beyond the slider's range too, as far as the preset accepts.
"""

from __future__ import annotations

import copy
import math
import random
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pygame
import pygame_gui
from pygame_gui.elements import (
    UIButton,
    UIDropDownMenu,
    UIHorizontalSlider,
    UILabel,
    UIPanel,
    UIScrollingContainer,
    UITextEntryLine,
)

from relief.engine.components import AA_MODES, FRACTALS, GENERATORS, HILL_SHAPES, LIGHT_KINDS, SHADOW_METHODS
from relief.engine.errors import ReliefError
from relief.engine.keys import KEY_Z, KMOD_CTRL, KMOD_META
from relief.engine.preset import validate, water_level
from relief.engine.scene import apply_preset
from relief.engine.world import World
from relief.systems.light import fix_light_at_camera

PANEL_WIDTH = 340
ROW = 25
LABEL_WIDTH = 116  # a control's name
ENTRY_WIDTH = 60  # a slider's typed value, between its name and the slider

# (label, preset key, low, high, integer?)
SLIDERS: list[tuple[str, str, float, float, bool]] = [
    ("map size", "terrain.size", 17, 1025, True),
    ("seed", "terrain.seed", 0, 9999, True),
    ("grid nodes", "terrain.grid", 1, 32, True),
    ("octaves", "terrain.octaves", 1, 10, True),
    ("persistence", "terrain.persistence", 0.1, 0.9, False),
    ("lacunarity", "terrain.lacunarity", 1.5, 3.0, False),
    ("max height", "terrain.max_height", 5.0, 150.0, False),
    ("detail", "terrain.detail", 1, 8, True),
    ("water level", "terrain.water_level", 0.0, 0.7, False),
    ("light azimuth", "light:azimuth", 0.0, 360.0, False),
    ("light elevation", "light:elevation", 2.0, 88.0, False),
    ("ambient", "light.ambient", 0.0, 0.8, False),
    ("haze distance", "render.fog", 0.0, 12.0, False),
    ("occlusion", "render.ao", 0.0, 1.0, False),
    ("warp strength", "terrain.warp.strength", 0.0, 0.5, False),
    ("warp frequency", "terrain.warp.frequency", 0.5, 12.0, False),
    ("roughness (d-s)", "terrain.diamond_square.roughness", 0.0, 1.0, False),
    ("hills count", "terrain.hills.count", 1, 2000, True),
    ("erosion droplets", "erosion.droplets", 0, 400000, True),
    ("droplet lifetime", "erosion.lifetime", 1, 120, True),
    ("inertia", "erosion.inertia", 0.0, 0.5, False),
    ("capacity", "erosion.capacity", 0.0, 10.0, False),
    ("erosion rate", "erosion.erosion_rate", 0.0, 1.0, False),
    ("deposition rate", "erosion.deposition_rate", 0.0, 1.0, False),
    ("evaporation", "erosion.evaporation", 0.0, 0.1, False),
    ("gravity", "erosion.gravity", 0.0, 20.0, False),
    ("brush radius", "erosion.radius", 1, 8, True),
    ("erosion parts", "erosion.parts", 1, 8, True),
    ("thermal passes", "erosion.thermal.iterations", 0, 50, True),
    ("talus angle", "erosion.thermal.talus_deg", 5.0, 80.0, False),
    ("thermal rate", "erosion.thermal.rate", 0.0, 1.0, False),
]
CHOICES: list[tuple[str, str, tuple[str, ...]]] = [
    ("generator", "terrain.generator", GENERATORS),
    ("fractal", "terrain.fractal", FRACTALS),
    ("hill shape", "terrain.hills.shape", HILL_SHAPES),
    ("light", "light.type", LIGHT_KINDS),
    ("shading", "render.shading", ("gouraud", "phong", "flat")),
    ("shadows", "render.shadow_filter", ("pcf3", "pcf5", "none", "off")),
    ("shadow method", "render.shadow_method", SHADOW_METHODS),
    ("anti-aliasing", "render.aa", AA_MODES),
]
BUTTONS = ("new seed", "light orbit", "fix light at camera", "undo (Ctrl+Z)", "reset to the opened preset")
# The panel's sections, in order, and where each control goes (by its key, or a button's label).
SECTIONS = ("Terrain", "Erosion", "Materials", "Light", "Render", "Edits")
BUTTON_SECTIONS = {"new seed": "Terrain", "light orbit": "Light", "fix light at camera": "Light",
                   "undo (Ctrl+Z)": "Edits", "reset to the opened preset": "Edits"}
UNDO_DEPTH = 200  # edits kept for Ctrl+Z
COALESCE_S = 1.0  # edits of the same controls closer together than this are one step (a drag)


def section_of(key: str) -> str:
    """The panel section of a preset key (``light:azimuth`` and ``light.*`` are Light …)."""
    head = key.split(".")[0].split(":")[0]
    return {"terrain": "Terrain", "erosion": "Erosion", "materials": "Materials", "light": "Light"}.get(head, "Render")


@dataclass
class History:
    """The presets before each edit the panel applied, for Ctrl+Z: a drag of one slider (edits
    of the same keys less than COALESCE_S apart) is one step."""

    steps: list[tuple[dict[str, Any], frozenset, float]] = field(default_factory=list)

    def push(self, before: dict[str, Any], keys: frozenset, now: float) -> None:
        if keys and self.steps and self.steps[-1][1] == keys and now - self.steps[-1][2] < COALESCE_S:
            self.steps[-1] = (self.steps[-1][0], keys, now)  # the drag goes on: keep where it started
            return
        self.steps.append((before, keys, now))
        del self.steps[:-UNDO_DEPTH]

    def pop(self) -> dict[str, Any] | None:
        return self.steps.pop()[0] if self.steps else None


def band_sliders(bands: list[dict[str, Any]]) -> list[tuple[str, str, float, float, bool]]:
    """The sliders of the preset's material bands: each band's upper edge and the fade across
    it (the last band takes everything above, so it has neither), and each land band's steepest
    ground."""
    out = []
    for i, b in enumerate(bands):
        name = b["name"][:8]
        if i < len(bands) - 1:
            out.append((f"{name} up to", f"materials.{i}.up_to", 0.0, 1.0, False))
            out.append((f"{name} blend", f"materials.{i}.blend", 0.0, 0.2, False))
        if not b.get("water"):
            out.append((f"{name} slope", f"materials.{i}.max_slope_deg", 0.0, 90.0, False))
    return out


def get_key(preset: dict[str, Any], key: str) -> Any:
    if key.startswith("light:"):
        d = -np.asarray(preset["light"]["direction"], float)
        d /= np.linalg.norm(d)
        if key == "light:azimuth":
            return math.degrees(math.atan2(d[0], d[2])) % 360.0
        return math.degrees(math.asin(max(-1.0, min(1.0, d[1]))))
    node = preset
    for part in key.split("."):
        node = node[int(part)] if part.isdigit() else node[part]
    return node


def set_key(preset: dict[str, Any], key: str, value: Any) -> None:
    """Write one panel value into a preset (the light's azimuth and elevation become its
    direction; the shadows menu's "off" turns shadows off)."""
    if key.startswith("light:"):
        azimuth = get_key(preset, "light:azimuth")
        elevation = get_key(preset, "light:elevation")
        if key == "light:azimuth":
            azimuth = value
        else:
            elevation = value
        a, e = math.radians(azimuth), math.radians(elevation)
        preset["light"]["direction"] = [-math.cos(e) * math.sin(a), -math.sin(e), -math.cos(e) * math.cos(a)]
        return
    if key == "render.shadow_filter":
        preset["render"]["shadows"] = value != "off"
        if value == "off":
            return
    *path, last = key.split(".")
    node = preset
    for part in path:
        node = node[int(part)] if part.isdigit() else node[part]
    node[last] = value


@dataclass
class Panel:
    """The ``panel`` resource: the UI manager, its widgets and the edit waiting to be applied."""

    manager: pygame_gui.UIManager
    visible: bool = False
    sliders: dict[Any, tuple[str, bool, UITextEntryLine, str]] = field(default_factory=dict)
    entries: dict[Any, UIHorizontalSlider] = field(default_factory=dict)  # a slider's typed-value box: its slider
    notes: list[str] = field(default_factory=list)  # what the panel says on the HUD (a bad typed value)
    menus: dict[Any, str] = field(default_factory=dict)
    buttons: dict[Any, str] = field(default_factory=dict)
    container: UIPanel | None = None
    pending: dict[str, Any] = field(default_factory=dict)
    actions: list[str] = field(default_factory=list)
    shown: Any = None  # the preset the widgets show; another one (a reload, a drop) rebuilds them
    history: History = field(default_factory=History)
    opened: Any = None  # the preset the window opened with, for "reset"

    def build(self, preset: dict[str, Any], window_size: tuple[int, int]) -> None:
        """(Re)create the widgets at the window's right edge, showing ``preset``'s values."""
        self.shown = preset
        if self.container is not None:
            self.container.kill()
        self.sliders.clear()
        self.entries.clear()
        self.menus.clear()
        self.buttons.clear()
        w, h = window_size
        self.container = UIPanel(pygame.Rect(w - PANEL_WIDTH, 0, PANEL_WIDTH, h), manager=self.manager)
        # The controls scroll (wheel or bar) when the window is too short for all of them.
        box = UIScrollingContainer(pygame.Rect(0, 0, PANEL_WIDTH - 6, h - 6), manager=self.manager,
                                   container=self.container, allow_scroll_x=False)
        y = 6
        inner = PANEL_WIDTH - 34
        sliders = [*SLIDERS, *band_sliders(preset["materials"])]
        for section in SECTIONS:
            UILabel(pygame.Rect(4, y + 4, inner, ROW - 4), f"— {section} —", manager=self.manager, container=box)
            y += ROW + 4
            for label, key, lo, hi, integer in sliders:
                if section_of(key) == section:
                    y = self._slider(box, y, inner, preset, label, key, lo, hi, integer)
            for label, key, options in CHOICES:
                if section_of(key) == section:
                    y = self._menu(box, y, inner, preset, label, key, options)
            for label in BUTTONS:
                if BUTTON_SECTIONS[label] == section:
                    button = UIButton(pygame.Rect(6, y, inner - 4, ROW - 2), label, manager=self.manager,
                                      container=box)
                    self.buttons[button] = label
                    y += ROW + 2
        box.set_scrollable_area_dimensions((PANEL_WIDTH - 30, y + 6))
        if not self.visible:
            self.container.hide()

    def _slider(self, box, y: int, inner: int, preset, label: str, key: str, lo, hi, integer: bool) -> int:
        value = get_key(preset, key)
        if value == "auto":  # the water level the bands give
            value = water_level(preset)
        if value is None:
            value = lo
        UILabel(pygame.Rect(4, y, LABEL_WIDTH, ROW - 4), label, manager=self.manager, container=box)
        entry = UITextEntryLine(pygame.Rect(LABEL_WIDTH + 6, y, ENTRY_WIDTH, ROW - 4), manager=self.manager,
                                container=box, initial_text=_shown(value, integer))
        entry.set_allowed_characters(list("0123456789.-+e"))
        left = LABEL_WIDTH + ENTRY_WIDTH + 10
        slider = UIHorizontalSlider(pygame.Rect(left, y, inner - left + 2, ROW - 4),
                                    float(min(max(value, lo), hi)), (lo, hi), manager=self.manager, container=box)
        self.sliders[slider] = (key, integer, entry, label)
        self.entries[entry] = slider
        return y + ROW

    def _menu(self, box, y: int, inner: int, preset, label: str, key: str, options) -> int:
        UILabel(pygame.Rect(4, y, LABEL_WIDTH, ROW - 2), label, manager=self.manager, container=box)
        current = get_key(preset, key)
        if key == "render.shadow_filter" and not preset["render"]["shadows"]:
            current = "off"
        menu = UIDropDownMenu(list(options), current if current in options else options[0],
                              pygame.Rect(LABEL_WIDTH + 6, y, inner - LABEL_WIDTH - 4, ROW - 2),
                              manager=self.manager, container=box)
        self.menus[menu] = key
        return y + ROW + 2

    def typing(self) -> bool:
        """Whether a value is being typed (an entry has the keyboard focus)."""
        return any(entry.is_focused for entry in self.entries)

    def handle(self, event: pygame.event.Event) -> None:
        """Record what a pygame_gui event asks for (applied by :func:`panel_system`)."""
        if event.type == pygame_gui.UI_HORIZONTAL_SLIDER_MOVED and event.ui_element in self.sliders:
            key, integer, entry, label = self.sliders[event.ui_element]
            value = int(round(event.value)) if integer else float(event.value)
            entry.set_text(_shown(value, integer))
            self.pending[key] = value
        elif event.type == pygame_gui.UI_TEXT_ENTRY_FINISHED and event.ui_element in self.entries:
            slider = self.entries[event.ui_element]
            key, integer, _entry, label = self.sliders[slider]
            value = _typed(event.text, integer)
            if value is None:
                kind = "a whole number" if integer else "a number"
                self.notes.append(f"{label}: expected {kind}, got {event.text.strip()!r}")
                event.ui_element.set_text(_shown(slider.get_current_value(), integer))
                return
            lo, hi = slider.value_range
            slider.set_current_value(float(min(max(value, lo), hi)))  # typed beyond the range: at its end
            self.pending[key] = value
        elif event.type == pygame_gui.UI_DROP_DOWN_MENU_CHANGED and event.ui_element in self.menus:
            self.pending[self.menus[event.ui_element]] = event.text
        elif event.type == pygame_gui.UI_BUTTON_PRESSED and event.ui_element in self.buttons:
            self.actions.append(self.buttons[event.ui_element])


def _shown(value: Any, integer: bool) -> str:
    """A slider's value as its entry shows it."""
    return str(int(round(value))) if integer else f"{float(value):.4g}"


def _typed(text: str, integer: bool) -> int | float | None:
    """The number typed in a slider's entry, None when it is not one (or not whole, for an
    integer key)."""
    try:
        value = float(text.strip())
    except ValueError:
        return None
    if not math.isfinite(value) or (integer and value != int(value)):
        return None
    return int(value) if integer else value


def layout(world: World, window_size: tuple[int, int]) -> None:
    """Size the render to the window, less the panel when it is open."""
    settings = world.resource("settings")
    panel = world.resource("panel") if world.has_resource("panel") else None
    w, h = max(1, window_size[0]), max(1, window_size[1])
    if panel is not None and panel.visible:
        w = max(1, w - PANEL_WIDTH)
    if (settings.width, settings.height) != (w, h):
        settings.width, settings.height = w, h
        world.mark_changed("settings")


def toggle_panel(world: World) -> None:
    panel: Panel = world.resource("panel")
    panel.visible = not panel.visible
    if panel.visible:
        panel.build(world.resource("preset"), pygame.display.get_surface().get_size())
    elif panel.container is not None:
        panel.container.hide()
    layout(world, pygame.display.get_surface().get_size())


def _restore(world: World, panel: Panel, preset: dict[str, Any], message: str) -> bool:
    """Apply ``preset`` as a whole (an undo, a reset) and show it in the panel."""
    controls = world.resource("controls")
    now = world.resource("clock").time_s
    try:
        apply_preset(world, preset, previous=world.resource("preset"))
    except ReliefError as exc:
        controls.say(f"not applied: {exc}", now, 8.0)
        return False
    if panel.visible:
        panel.build(preset, pygame.display.get_surface().get_size())
    panel.shown = preset
    controls.say(message, now)
    return True


def panel_system(world: World) -> None:
    """Apply the panel's edits and button presses, and Ctrl+Z (undo the last edit)."""
    panel: Panel = world.resource("panel")
    if panel.opened is None:
        panel.opened = world.resource("preset")
    inp = world.resource("input")
    for note in panel.notes:
        world.resource("controls").say(note, world.resource("clock").time_s, 8.0)
    panel.notes.clear()
    if inp.pressed(KEY_Z, KMOD_CTRL | KMOD_META) or "undo (Ctrl+Z)" in panel.actions:
        panel.actions = [a for a in panel.actions if a != "undo (Ctrl+Z)"]
        panel.pending.clear()
        before = panel.history.pop()
        if before is None:
            world.resource("controls").say("nothing to undo", world.resource("clock").time_s)
        else:
            _restore(world, panel, before, f"undone ({len(panel.history.steps)} more)")
    if "reset to the opened preset" in panel.actions:
        panel.actions = [a for a in panel.actions if a != "reset to the opened preset"]
        current = world.resource("preset")
        if _restore(world, panel, copy.deepcopy(panel.opened), "reset to the opened preset (Ctrl+Z undoes it)"):
            panel.history.push(current, frozenset(), -math.inf)
    if not panel.pending and not panel.actions:
        current = world.resource("preset")
        if panel.visible and current is not panel.shown:  # changed elsewhere: show its values
            panel.build(current, pygame.display.get_surface().get_size())
        return
    lt = world.single("light")
    light_row = world.row("light", lt)
    controls = world.resource("controls")
    now = world.resource("clock").time_s
    previous = world.resource("preset")
    preset = copy.deepcopy(previous)
    for key, value in panel.pending.items():
        set_key(preset, key, value)
    edited = frozenset(panel.pending) if not panel.actions else frozenset()
    panel.pending.clear()
    for action in panel.actions:
        if action == "new seed":
            preset["terrain"]["seed"] = random.randrange(0, 10000)
            for slider, (key, _integer, entry, _label) in panel.sliders.items():
                if key == "terrain.seed":
                    slider.set_current_value(preset["terrain"]["seed"])
                    entry.set_text(str(preset["terrain"]["seed"]))
    try:
        validate(preset, "panel")  # a typed value is checked as a preset file's would be
        apply_preset(world, preset, previous=previous)
        panel.shown = preset  # the widgets already show it: no rebuild in the middle of a drag
        if preset != previous:
            panel.history.push(previous, edited, now if edited else -math.inf)
    except ReliefError as exc:
        controls.say(f"not applied: {exc}", now, 8.0)
    if "light orbit" in panel.actions:  # like Space: the light starts or stops where it is
        world.set(lt, "light", "orbit.enabled", not bool(light_row["orbit"]["enabled"]))
    if "fix light at camera" in panel.actions:
        world.set(lt, "light", "orbit.enabled", False)
        fix_light_at_camera(world)
    panel.actions.clear()


__all__ = ["PANEL_WIDTH", "Panel", "get_key", "layout", "panel_system", "set_key", "toggle_panel"]
