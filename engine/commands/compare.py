"""relief compare-generators: the source document's comparison of heightmap generators, made real.

Every generator and fractal mode at the same size and seed: its generation time (median of a few
runs after a warm-up, so JIT compilation is left out) and a rendered thumbnail, as a table on the
terminal and a labelled grid image.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from relief.engine.app import build_world, render_frame
from relief.engine.files import atomic_write
from relief.engine.preset import apply_overrides

VARIANTS: list[tuple[str, list[str]]] = [
    ("perlin fbm", ["terrain.generator=perlin", "terrain.fractal=fbm"]),
    ("perlin ridged", ["terrain.generator=perlin", "terrain.fractal=ridged"]),
    ("perlin billow", ["terrain.generator=perlin", "terrain.fractal=billow"]),
    ("perlin warped", ["terrain.generator=perlin", "terrain.warp.strength=0.12", "terrain.warp.frequency=3"]),
    ("diamond-square", ["terrain.generator=diamond_square"]),
    ("hills (dome)", ["terrain.generator=hills", "terrain.hills.shape=dome"]),
    ("hills (gauss)", ["terrain.generator=hills", "terrain.hills.shape=gauss"]),
]
THUMB = (320, 240)
COLUMNS = 4


def generation_ms(preset: dict[str, Any], runs: int = 5) -> float:
    """Median milliseconds of the heightmap generator alone (first run excluded: JIT)."""
    from relief.systems.generation import generate

    world = build_world(preset)
    row = world.row("terrain_noise", world.resource("scene").terrain)
    generate(row)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        generate(row)
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def compare(base: dict[str, Any], output: str | Path | None) -> list[tuple[str, float]]:
    """Time and render every variant of ``base``; write the grid to ``output`` if given."""
    rows = []
    frames = []
    for name, overrides in VARIANTS:
        preset = apply_overrides(base, overrides, name)
        rows.append((name, generation_ms(preset)))
        if output is not None:
            thumb = apply_overrides(preset, [f"render.width={THUMB[0]}", f"render.height={THUMB[1]}"], name)
            frames.append(render_frame(thumb).copy())
    if output is not None:
        _write_grid(Path(output), rows, frames)
    return rows


def _write_grid(output: Path, rows: list[tuple[str, float]], frames: list[np.ndarray]) -> None:
    from PIL import Image, ImageDraw

    n_rows = (len(frames) + COLUMNS - 1) // COLUMNS
    sheet = Image.new("RGB", (THUMB[0] * COLUMNS, THUMB[1] * n_rows), (250, 250, 250))
    draw = ImageDraw.Draw(sheet)
    for k, ((name, ms), frame) in enumerate(zip(rows, frames, strict=True)):
        x, y = (k % COLUMNS) * THUMB[0], (k // COLUMNS) * THUMB[1]
        sheet.paste(Image.fromarray(frame, "RGB"), (x, y))
        label = f"{name}: {ms:.1f} ms"
        draw.rectangle([x + 6, y + 6, x + 12 + 6 * len(label), y + 22], fill=(0, 0, 0))
        draw.text((x + 9, y + 8), label, fill=(255, 255, 255))
    atomic_write(output, lambda f: sheet.save(f, format="PNG"))


__all__ = ["VARIANTS", "compare", "generation_ms"]
