"""Input: pygame events become the ``input`` resource, with the key codes the systems expect."""

import pygame

from relief.engine import keys
from relief.engine.app import build_world
from relief.engine.sources import resolve
from relief.systems.window.input import input_system


def test_the_shared_key_codes_are_pygames():
    for name in dir(keys):
        if name.startswith("KEY_"):
            assert getattr(keys, name) == getattr(pygame, "K_" + name[4:].lower() if len(name) == 5 else "K_" + name[4:]), name
    assert keys.KMOD_CTRL == pygame.KMOD_CTRL and keys.KMOD_META == pygame.KMOD_META


def test_events_become_input_state():
    world = build_world(resolve(None, ["terrain.size=17"], (64, 48)))
    pygame.display.init()
    try:
        pygame.display.set_mode((64, 48))
        post = pygame.event.post
        post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_w, mod=0, unicode="w", scancode=26))
        post(pygame.event.Event(pygame.MOUSEMOTION, pos=(10, 10), rel=(5, -3), buttons=(1, 0, 0)))
        post(pygame.event.Event(pygame.MOUSEWHEEL, x=0, y=1, precise_x=0.0, precise_y=1.0, flipped=False))
        input_system(world)
        inp = world.resource("input")
        assert inp.keys_pressed == [keys.KEY_W] and keys.KEY_W in inp.keys_down
        assert (inp.orbit_dx, inp.orbit_dy, inp.zoom_steps, inp.cursor) == (5, -3, 1.0, (10, 10))
        post(pygame.event.Event(pygame.KEYUP, key=pygame.K_w, mod=0, unicode="w", scancode=26))
        post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_ESCAPE, mod=0, unicode="\x1b", scancode=41))
        input_system(world)
        assert inp.keys_pressed == [] and not inp.keys_down and inp.quit  # Esc outside fly mode quits
    finally:
        pygame.display.quit()
