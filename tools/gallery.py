"""Render the README's gallery of built-in presets into docs/images/gallery.png."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from PIL import Image, ImageDraw  # noqa: E402

from relief.engine.app import render_frame  # noqa: E402
from relief.engine.files import atomic_write  # noqa: E402
from relief.engine.preset import apply_overrides  # noqa: E402
from relief.engine.sources import resolve  # noqa: E402

PRESETS = ["default", "rolling-hills", "alpine", "archipelago", "desert", "usgs-real1"]
TILE = (360, 270)
COLUMNS = 3


def main() -> None:
    rows = (len(PRESETS) + COLUMNS - 1) // COLUMNS
    sheet = Image.new("RGB", (TILE[0] * COLUMNS, TILE[1] * rows), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for k, name in enumerate(PRESETS):
        preset = apply_overrides(resolve(name), [f"render.width={TILE[0]}", f"render.height={TILE[1]}"], name)
        x, y = (k % COLUMNS) * TILE[0], (k // COLUMNS) * TILE[1]
        sheet.paste(Image.fromarray(render_frame(preset), "RGB"), (x, y))
        draw.rectangle([x + 6, y + 6, x + 12 + 7 * len(name), y + 24], fill=(0, 0, 0))
        draw.text((x + 9, y + 9), name, fill=(255, 255, 255))
    out = ROOT / "docs" / "images" / "gallery.png"
    small = sheet.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    atomic_write(out, lambda f: small.save(f, format="PNG", optimize=True))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
