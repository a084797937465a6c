"""Render the README's pictures: the gallery of built-in presets (docs/images/gallery.png), the
default scene (docs/images/default.png) and a before / after of the look (docs/images/look.png).

    python tools/gallery.py
"""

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
    _save(sheet, "gallery.png")
    _save(Image.fromarray(render_frame(resolve("default")), "RGB"), "default.png")
    _save(before_after(), "look.png")


# The look at the start of the light-and-look work: one flat background colour, no haze, a
# shadow map, hard bands, opaque water, no anti-aliasing; and the same view now, with fxaa.
BEFORE = ["render.sky=false", "render.fog=0", "render.shadow_method=map", "materials.0.clear_depth=0",
          *(f"materials.{i}.{k}" for i in range(5) for k in ("blend=0", "max_slope_deg=90"))]
AFTER = ["render.aa=fxaa"]
VIEW = ["camera.position=[215, 55, 250]", "camera.target=[125, 12, 125]", "render.width=480", "render.height=360"]


def before_after() -> Image.Image:
    sheet = Image.new("RGB", (960, 360), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for k, (label, extra) in enumerate((("before", BEFORE), ("now", AFTER))):
        frame = render_frame(apply_overrides(resolve("default"), [*VIEW, *extra], label))
        sheet.paste(Image.fromarray(frame, "RGB"), (480 * k, 0))
        draw.rectangle([480 * k + 6, 6, 480 * k + 12 + 7 * len(label), 24], fill=(0, 0, 0))
        draw.text((480 * k + 9, 9), label, fill=(255, 255, 255))
    return sheet


def _save(image: Image.Image, name: str) -> None:
    out = ROOT / "docs" / "images" / name
    small = image.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    atomic_write(out, lambda f: small.save(f, format="PNG", optimize=True))
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
