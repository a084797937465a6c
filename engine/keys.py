"""Key codes and modifier masks: SDL's values, which pygame's ``K_*`` and ``KMOD_*`` constants
are, so that the systems that react to keys (camera, light, controls) run headless without
importing pygame. The window's input system, the only reader of pygame events, passes pygame's
codes through unchanged (``tests/systems/window/test_input.py`` checks that they agree).
"""

KEY_TAB = 9
KEY_ESCAPE = 27
KEY_SPACE = 32
KEY_A, KEY_D, KEY_E, KEY_F, KEY_G, KEY_H, KEY_L, KEY_M, KEY_P, KEY_Q, KEY_R, KEY_S, KEY_T, KEY_W, KEY_Z = (
    ord(c) for c in "adefghlmpqrstwz")
KEY_F1 = 1073741882
KEY_F12 = 1073741893
KEY_LSHIFT = 1073742049
KEY_RSHIFT = 1073742053

KMOD_CTRL = 0x0040 | 0x0080  # left or right
KMOD_META = 0x0400 | 0x0800  # Cmd on macOS
