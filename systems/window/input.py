"""Input: pygame events into the ``input`` resource (the only system that reads events)."""

from __future__ import annotations

import pygame

from relief.engine.world import World
from relief.systems.window.panel import layout, toggle_panel

ORBIT_BUTTON = 0  # left mouse button, index into event.buttons
PAN_BUTTONS = (1, 2)  # middle and right


def input_system(world: World) -> None:
    inp = world.resource("input")
    fly = world.has_resource("controls") and world.resource("controls").fly
    panel = world.resource("panel") if world.has_resource("panel") else None
    inp.clear()
    for event in pygame.event.get():
        if event.type == pygame.MOUSEBUTTONDOWN:  # before the panel may take the click
            over_panel = panel is not None and panel.visible and event.pos[0] >= world.resource("settings").width
            inp.drag_in_view = not over_panel
        if panel is not None and not fly:
            if panel.visible and panel.typing() and event.type in (pygame.KEYDOWN, pygame.KEYUP, pygame.TEXTINPUT):
                if event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE:
                    panel.manager.set_focus_set(None)  # Esc leaves the value being typed, not the window
                else:
                    panel.manager.process_events(event)  # typed into a value: not a shortcut
                continue
            panel.handle(event)
            if panel.visible and panel.manager.process_events(event):
                continue  # the panel took it: a slider drag must not orbit the camera
        if event.type == pygame.QUIT:
            inp.quit = True
        elif event.type == pygame.KEYDOWN:
            if event.key == pygame.K_ESCAPE:
                if fly:  # Esc leaves fly mode first, so a captured pointer is never a trap
                    inp.press(pygame.K_f)
                else:
                    inp.quit = True
            else:
                inp.press(event.key, event.mod)
                inp.keys_down.add(event.key)
        elif event.type == pygame.KEYUP:
            inp.keys_down.discard(event.key)
        elif event.type == pygame.MOUSEMOTION:
            inp.cursor = tuple(event.pos)
            if fly:
                inp.look_dx += event.rel[0]
                inp.look_dy += event.rel[1]
            elif not inp.drag_in_view:
                pass  # a drag that began on the panel belongs to the panel
            elif event.buttons[ORBIT_BUTTON]:
                inp.orbit_dx += event.rel[0]
                inp.orbit_dy += event.rel[1]
            elif any(event.buttons[b] for b in PAN_BUTTONS):
                inp.pan_dx += event.rel[0]
                inp.pan_dy += event.rel[1]
        elif event.type == pygame.MOUSEWHEEL:
            over_panel = (panel is not None and panel.visible and inp.cursor is not None
                          and inp.cursor[0] >= world.resource("settings").width)
            if not over_panel:  # the wheel over the panel scrolls the panel, not the view
                inp.zoom_steps += getattr(event, "precise_y", event.y)
        elif event.type == pygame.VIDEORESIZE:
            inp.resize = (max(1, event.w), max(1, event.h))
        elif event.type == pygame.DROPFILE:
            inp.dropped.append(event.file)
        elif event.type == pygame.WINDOWFOCUSLOST:
            inp.keys_down.clear()  # a key released in another window must not stay held
    if inp.resize is not None:
        if panel is not None:
            panel.manager.set_window_resolution(inp.resize)
            if panel.visible:
                panel.build(world.resource("preset"), inp.resize)
            layout(world, inp.resize)
        else:
            settings = world.resource("settings")
            if (settings.width, settings.height) != inp.resize:
                settings.width, settings.height = inp.resize
                world.mark_changed("settings")
    shortcut = pygame.KMOD_CTRL | pygame.KMOD_META  # Ctrl+P saves a preset instead
    if panel is not None and not fly and any(
            k == pygame.K_p and not m & shortcut for k, m in zip(inp.keys_pressed, inp.mods, strict=True)):
        toggle_panel(world)
