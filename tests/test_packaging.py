"""The packaging lists every package, so a non-editable install has all of Relief."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("engine", "systems", "assets")
        for p in (ROOT / top).rglob("__init__.py")
    }
    assert found == listed


def test_built_in_presets_and_heightmaps_are_package_data():
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["assets"]
    assert "presets/*.yaml" in data and "heightmaps/*.png" in data
