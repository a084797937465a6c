"""Relief's engine: the ECS core (World, Schedule), presets, files, the app loop and the CLI."""

import os

# pygame prints a banner on import; Relief's output is its own.
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
