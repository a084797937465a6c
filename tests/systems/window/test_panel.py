"""The parameter panel: it opens beside the view, its sliders edit the scene, it owns its clicks."""

import numpy as np
import pygame
import pygame_gui
import pytest

from relief.engine.app import run_window
from relief.engine.preset import apply_overrides, defaults
from relief.systems.window.panel import PANEL_WIDTH, get_key, set_key


def small():
    return apply_overrides(defaults(), ["terrain.size=65", "render.width=640", "render.height=600",
                                        "render.shadow_map=128"], "test")


def slider(world, key):
    return next(s for s, (k, *_rest) in world.resource("panel").sliders.items() if k == key)


def test_light_angles_round_trip_through_the_direction():
    preset = defaults()
    set_key(preset, "light:azimuth", 120.0)
    set_key(preset, "light:elevation", 30.0)
    assert get_key(preset, "light:azimuth") == pytest.approx(120.0)
    assert get_key(preset, "light:elevation") == pytest.approx(30.0)
    set_key(preset, "render.shadow_filter", "off")
    assert preset["render"]["shadows"] is False


def test_panel_opens_edits_and_keeps_its_clicks():
    log = {}

    def post(kind, **attrs):
        pygame.event.post(pygame.event.Event(kind, **attrs))

    def on_frame(world, n):
        scene = world.resource("scene")
        log[n] = dict(width=world.resource("settings").width, visible=world.resource("panel").visible,
                      heights=world.get(scene.terrain, "heightmap"),
                      direction=world.get(scene.light, "light", "direction").copy(),
                      camera=world.get(scene.camera, "camera", "position").copy())
        if n == 1:
            post(pygame.KEYDOWN, key=pygame.K_p, mod=0, unicode="p", scancode=19)
        elif n == 2:
            post(pygame_gui.UI_HORIZONTAL_SLIDER_MOVED, ui_element=slider(world, "terrain.seed"), value=4321.0)
        elif n == 3:
            post(pygame_gui.UI_HORIZONTAL_SLIDER_MOVED, ui_element=slider(world, "light:azimuth"), value=200.0)
        elif n == 4:  # a drag or the wheel over the panel must not move the camera
            x = world.resource("settings").width + PANEL_WIDTH // 2
            post(pygame.MOUSEBUTTONDOWN, pos=(x, 300), button=1)
            post(pygame.MOUSEMOTION, pos=(x + 40, 300), rel=(40, 0), buttons=(1, 0, 0))
            post(pygame.MOUSEBUTTONUP, pos=(x + 40, 300), button=1)
            post(pygame.MOUSEWHEEL, x=0, y=3, precise_x=0.0, precise_y=3.0, flipped=False)

    run_window(small(), max_frames=6, on_frame=on_frame)
    assert log[1]["width"] == 640 and log[2]["width"] == 640 - PANEL_WIDTH and log[2]["visible"]
    assert not np.array_equal(log[3]["heights"], log[2]["heights"])  # the seed slider regenerated
    assert log[4]["heights"] is log[3]["heights"]  # the light slider did not
    assert not np.allclose(log[4]["direction"], log[3]["direction"])
    np.testing.assert_allclose(log[6]["camera"], log[4]["camera"])  # no orbit from the panel drag


def test_band_edges_are_panel_keys():
    preset = defaults()
    set_key(preset, "materials.1.up_to", 0.45)
    assert get_key(preset, "materials.1.up_to") == 0.45 and preset["materials"][1]["up_to"] == 0.45


def test_panel_follows_a_scene_changed_elsewhere(tmp_path):
    from relief.engine.heightmaps import save_heightmap

    dropped = tmp_path / "map.png"
    save_heightmap(dropped, np.tile(np.linspace(0, 1, 50, dtype=np.float32), (50, 1)))
    seen = {}

    def on_frame(world, n):
        panel = world.resource("panel")
        if panel.visible:
            seen[n] = panel.shown is world.resource("preset")
        if n == 1:
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_p, mod=0, unicode="p", scancode=19))
        elif n == 3:
            pygame.event.post(pygame.event.Event(pygame.DROPFILE, file=str(dropped)))

    run_window(small(), max_frames=6, on_frame=on_frame)
    assert seen[2] and seen[5]  # after the drop the panel was rebuilt from the new preset


def test_generator_and_erosion_controls_edit_the_preset():
    preset = defaults()
    set_key(preset, "terrain.warp.strength", 0.2)
    set_key(preset, "erosion.thermal.iterations", 4)
    set_key(preset, "terrain.generator", "hills")
    assert preset["terrain"]["warp"]["strength"] == 0.2 and preset["erosion"]["thermal"]["iterations"] == 4
    assert get_key(preset, "terrain.generator") == "hills"


def test_every_slider_and_menu_edits_a_key_the_presets_accept():
    from relief.engine.preset import validate
    from relief.systems.window.panel import CHOICES, SLIDERS, band_sliders

    for _label, key, low, high, integer in [*SLIDERS, *band_sliders(defaults()["materials"])]:
        for value in (low, high):
            preset = defaults()
            set_key(preset, key, int(value) if integer else float(value))
            validate(preset, "panel")  # raises on an unknown key or a value out of range
            assert get_key(preset, key) == pytest.approx(value, abs=1e-6)
    for _label, key, options in CHOICES:
        for option in options:
            preset = defaults()
            set_key(preset, key, option)
            validate(preset, "panel")


def test_ctrl_z_undoes_panel_edits_a_drag_at_a_time_and_reset_returns_to_the_opened_preset(monkeypatch):
    import relief.systems.window.panel as panel_module

    monkeypatch.setattr(panel_module, "COALESCE_S", 1e9)  # a slow frame must not split the test's drag
    seeds, messages = {}, {}

    def post(kind, **attrs):
        pygame.event.post(pygame.event.Event(kind, **attrs))

    def ctrl_z():
        post(pygame.KEYDOWN, key=pygame.K_z, mod=pygame.KMOD_LCTRL, unicode="\x1a", scancode=29)

    def button(world, label):
        return next(b for b, text in world.resource("panel").buttons.items() if text == label)

    def on_frame(world, n):
        preset = world.resource("preset")
        seeds[n] = (preset["terrain"]["seed"], preset["light"]["ambient"])
        messages[n] = world.resource("controls").message
        if n == 1:
            post(pygame.KEYDOWN, key=pygame.K_p, mod=0, unicode="p", scancode=19)
        elif n in (2, 3, 4):  # one drag of the seed slider over three frames: one undo step
            post(pygame_gui.UI_HORIZONTAL_SLIDER_MOVED, ui_element=slider(world, "terrain.seed"), value=100.0 * n)
        elif n == 5:
            post(pygame_gui.UI_HORIZONTAL_SLIDER_MOVED, ui_element=slider(world, "light.ambient"), value=0.6)
        elif n in (6, 7):
            ctrl_z()
        elif n == 8:
            ctrl_z()  # nothing left
        elif n == 9:
            post(pygame_gui.UI_HORIZONTAL_SLIDER_MOVED, ui_element=slider(world, "terrain.seed"), value=777.0)
        elif n == 10:
            post(pygame_gui.UI_BUTTON_PRESSED, ui_element=button(world, "reset to the opened preset"))
        elif n == 11:
            ctrl_z()  # undoes the reset

    opened = small()
    run_window(opened, max_frames=13, on_frame=on_frame)
    start = (opened["terrain"]["seed"], opened["light"]["ambient"])
    assert seeds[5] == (400, start[1]) and seeds[6] == (400, 0.6)
    assert seeds[7] == (400, start[1])  # the ambient edit undone
    assert seeds[8] == start  # the whole seed drag undone in one step
    assert seeds[9] == start and "nothing to undo" in messages[9]
    assert seeds[10] == (777, start[1]) and seeds[11] == start and seeds[12] == (777, start[1])


def test_every_control_sits_under_a_section_heading():
    from relief.systems.window.panel import BUTTON_SECTIONS, BUTTONS, CHOICES, SECTIONS, SLIDERS, section_of

    assert {section_of(key) for _l, key, *_r in [*SLIDERS, *CHOICES]} <= set(SECTIONS)
    assert set(BUTTONS) == set(BUTTON_SECTIONS) and set(BUTTON_SECTIONS.values()) <= set(SECTIONS)
    assert section_of("light:azimuth") == "Light" and section_of("materials.2.blend") == "Materials"
    assert section_of("render.aa") == "Render" and section_of("erosion.droplets") == "Erosion"


def test_a_typed_value_applies_beyond_the_slider_and_a_bad_one_is_refused_with_a_message():
    log = {}

    def post(kind, **attrs):
        pygame.event.post(pygame.event.Event(kind, **attrs))

    def entry(world, key):
        panel = world.resource("panel")
        return next(e for e, s in panel.entries.items() if panel.sliders[s][0] == key)

    def on_frame(world, n):
        preset = world.resource("preset")
        log[n] = dict(height=preset["terrain"]["max_height"], seed=preset["terrain"]["seed"],
                      message=world.resource("controls").message, fly=world.resource("controls").fly)
        if n == 1:
            post(pygame.KEYDOWN, key=pygame.K_p, mod=0, unicode="p", scancode=19)
        elif n == 2:  # beyond the slider's 150: the preset takes it, the slider stops at its end
            post(pygame_gui.UI_TEXT_ENTRY_FINISHED, ui_element=entry(world, "terrain.max_height"), text=" 240.5 ")
        elif n == 3:
            log["slider"] = slider(world, "terrain.max_height").get_current_value()
            post(pygame_gui.UI_TEXT_ENTRY_FINISHED, ui_element=entry(world, "terrain.seed"), text="12.5")
        elif n == 4:
            post(pygame_gui.UI_TEXT_ENTRY_FINISHED, ui_element=entry(world, "terrain.seed"), text="-3")
        elif n == 5:
            log["seed_text"] = entry(world, "terrain.seed").get_text()
            post(pygame_gui.UI_HORIZONTAL_SLIDER_MOVED, ui_element=slider(world, "terrain.seed"), value=42.0)
        elif n == 6:
            log["dragged_text"] = entry(world, "terrain.seed").get_text()
            # keys typed into a focused entry are the entry's, not shortcuts (F: fly mode)
            world.resource("panel").manager.set_focus_set(entry(world, "light.ambient"))
            post(pygame.KEYDOWN, key=pygame.K_f, mod=0, unicode="f", scancode=9)
        elif n == 7:
            log["typing"] = world.resource("panel").typing()
            post(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="\x1b", scancode=41)  # leaves the entry
        elif n == 8:
            log["typing_after_esc"] = world.resource("panel").typing()

    opened = small()
    run_window(opened, max_frames=9, on_frame=on_frame)
    assert log[3]["height"] == 240.5 and log["slider"] == 150.0
    assert log[4]["seed"] == opened["terrain"]["seed"] and "seed: expected a whole number, got '12.5'" in log[4]["message"]
    # a number the preset refuses: not applied, said, and nothing lost
    assert log[5]["seed"] == opened["terrain"]["seed"] and "not applied" in log[5]["message"]
    assert log[7]["seed"] == 42 and log["dragged_text"] == "42"
    assert not log[8]["fly"] and log["typing"] and not log["typing_after_esc"]
    assert 9 in log  # Esc left the entry, not the window
