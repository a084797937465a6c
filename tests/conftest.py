"""Test-wide setup: pygame runs headless, hypothesis stays quick and deterministic."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile(
    "relief",
    max_examples=60,
    deadline=None,  # the first example of a test may include JIT compilation
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("relief")
