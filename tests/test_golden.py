"""Small golden renders: a change in the picture shows up here, with a diff image.

Regenerate after an intended change with ``python tools/regen_golden.py`` and look at the
images before committing them.
"""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from relief.engine.app import render_frame
from relief.engine.files import save_rgb_png

from .golden_scenes import SCENES, scene_preset

GOLDEN = Path(__file__).parent / "golden"
FAILURES = GOLDEN / "failures"
# Tolerances: different CPUs may round a few edge pixels differently, nothing more.
MAX_MEAN_ABS = 0.5
MAX_BAD_FRACTION = 0.005
BAD_LEVEL = 12


@pytest.mark.parametrize("name", sorted(SCENES))
def test_render_matches_golden(name):
    actual = render_frame(scene_preset(name))
    golden_path = GOLDEN / f"{name}.png"
    assert golden_path.exists(), f"missing {golden_path}: run tools/regen_golden.py"
    golden = np.asarray(Image.open(golden_path).convert("RGB"))
    assert golden.shape == actual.shape
    diff = np.abs(actual.astype(np.int16) - golden.astype(np.int16))
    mean_abs = float(diff.mean())
    bad = float((diff.max(axis=-1) > BAD_LEVEL).mean())
    if mean_abs > MAX_MEAN_ABS or bad > MAX_BAD_FRACTION:
        FAILURES.mkdir(exist_ok=True)
        save_rgb_png(FAILURES / f"{name}.actual.png", actual)
        save_rgb_png(FAILURES / f"{name}.diff.png", np.clip(diff * 8, 0, 255).astype(np.uint8))
        pytest.fail(f"{name}: mean |diff| {mean_abs:.3f}, {bad:.2%} of pixels off by more than {BAD_LEVEL}; "
                    f"see {FAILURES}/{name}.actual.png and .diff.png")
