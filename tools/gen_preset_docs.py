"""Write docs/presets.md from the preset schema (engine/preset.py). A test checks it is current."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from relief.engine.preset import MATERIAL_FIELDS, SCHEMA, TOP_LEVEL, defaults, iter_fields  # noqa: E402

HEADER = """# Preset reference

A preset is a YAML file; every key has a default, so an empty file is a valid preset. Unknown
keys, wrong types and out-of-range values are refused with a message naming the file, the key,
what was expected and what was given. Any key can be overridden on the command line with
`--set KEY=VALUE` (a YAML value), e.g. `--set terrain.seed=7 --set camera.fov_y=45` or
`--set materials.0.up_to=0.25`.

This file is generated from the schema in `engine/preset/schema.py` by `python tools/gen_preset_docs.py`.
"""


def _default(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"`{value!r}`" if value else '`""`'
    return f"`{value}`"


def _table(fields, prefix: str) -> list[str]:
    rows = ["| key | default | accepts | meaning |", "|---|---|---|---|"]
    for key, f in iter_fields(fields, prefix):
        rows.append(f"| `{key}` | {_default(f.default)} | {f.expected()} | {f.doc} |")
    return rows


def render() -> str:
    out = [HEADER, "## Top level", "", *_table(TOP_LEVEL, ""), ""]
    for section, fields in SCHEMA.items():
        out += [f"## `{section}`", "", *_table(fields, f"{section}."), ""]
    out += [
        "## `materials`",
        "",
        "A list of height bands (at most 16). Each vertex takes the first band whose `up_to` is at",
        "least its normalised height; a height above every `up_to` takes the last band.",
        "",
        *_table(MATERIAL_FIELDS, "materials.N."),
        "",
        "The default bands:",
        "",
        "```yaml",
        "materials:",
        *[f"  - {{name: {b['name']}, up_to: {b['up_to']}, color: {b['color']}, kd: {b['kd']}, "
          f"ks: {b['ks']}, shininess: {b['shininess']}}}" for b in defaults()["materials"]],
        "```",
        "",
    ]
    return "\n".join(out)


def main() -> None:
    path = ROOT / "docs" / "presets.md"
    path.write_text(render(), encoding="utf-8")
    print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
