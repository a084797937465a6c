"""Input: pygame events into the ``input`` resource (the only system that reads events)."""

from __future__ import annotations

import pygame

from engine.world import World

ORBIT_BUTTON = 0  # left mouse button, index into event.buttons


def input_system(world: World) -> None:
    inp = world.resource("input")
    inp.clear()
    for event in pygame.event.get():
        if event.type == pygame.QUIT:
            inp.quit = True
        elif event.type == pygame.KEYDOWN:
            if event.key == pygame.K_ESCAPE:
                inp.quit = True
            else:
                inp.keys_pressed.append(event.key)
        elif event.type == pygame.MOUSEMOTION:
            if event.buttons[ORBIT_BUTTON]:
                inp.orbit_dx += event.rel[0]
                inp.orbit_dy += event.rel[1]
        elif event.type == pygame.MOUSEWHEEL:
            inp.zoom_steps += getattr(event, "precise_y", event.y)
        elif event.type == pygame.VIDEORESIZE:
            inp.resize = (max(1, event.w), max(1, event.h))
    if inp.resize is not None:
        settings = world.resource("settings")
        if (settings.width, settings.height) != inp.resize:
            settings.width, settings.height = inp.resize
            world.mark_changed("settings")
