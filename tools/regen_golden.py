"""Rewrite the golden images of tests/test_golden.py. Look at every image before committing."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from relief.engine.app import render_frame  # noqa: E402
from relief.engine.files import save_rgb_png  # noqa: E402
from tests.golden_scenes import SCENES, scene_preset  # noqa: E402


def main() -> None:
    for name in sorted(SCENES):
        out = save_rgb_png(ROOT / "tests" / "golden" / f"{name}.png", render_frame(scene_preset(name)))
        print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
