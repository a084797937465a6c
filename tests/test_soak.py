"""A short soak: 1000 frames with the light and camera orbiting and the terrain regenerated every
100 frames must not grow resident memory (the full 20 000-frame run is tools/soak.py)."""

import importlib.util
from pathlib import Path

import pytest

from relief.engine.sources import resolve

ROOT = Path(__file__).resolve().parent.parent


pytestmark = pytest.mark.slow  # end to end, seconds


def test_short_soak_does_not_grow():
    spec = importlib.util.spec_from_file_location("soak", ROOT / "tools" / "soak.py")
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    preset = resolve(None, ["terrain.size=65", "render.shadow_map=256"], (96, 72))
    report = soak.soak(preset, frames=1000, regen=100)
    assert report["rss_growth_pct"] < 5.0, report
