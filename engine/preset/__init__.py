"""Presets: loading with ``yaml.safe_load``, validation against the schema (``schema.py``),
``--set`` overrides and dumping.

A preset is a mapping of sections. Every key has a default, so an empty file is a valid preset.
Unknown keys, wrong types and out-of-range values raise :class:`PresetError` naming the file,
the key path, what was expected and what was given.

The result of :func:`load_preset` is a plain nested dict with every key filled in.
"""

from __future__ import annotations

import copy
import difflib
import math
from pathlib import Path
from typing import Any

import yaml

from relief.engine.errors import PresetError, ReliefError
from relief.engine.preset.schema import (  # noqa: F401 (the schema's public names, re-exported)
    BIG_MAP_MAX_ERROR_PX,
    MATERIAL_FIELDS,
    MAX_IMAGE_SIZE,
    MAX_LOD_TERRAIN_SIZE,
    MAX_TERRAIN_SIZE,
    ROOT,
    ROOT_KEYS,
    SCHEMA,
    TOP_LEVEL,
    Field,
    defaults,
    iter_fields,
    terrain_memory,
)


# -- value checks ------------------------------------------------------------------------------
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(f: Field, value: Any, source: str, key: str) -> Any:
    """Validate one value against its field; return it normalised (floats as float)."""
    expected = f.expected()
    if f.explain is not None and _is_number(value) and math.isfinite(value) and f.hi is not None and value > f.hi:
        expected += f" ({f.explain(value)})"
    fail = PresetError(source, key, expected, value)
    if value is None:
        if f.nullable:
            return None
        raise fail
    if isinstance(value, str) and value in f.words:
        return value
    kind = f.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise fail
        return value
    if kind in ("str", "path"):
        if not isinstance(value, str) or (kind == "path" and not value.strip()):
            raise fail
        return value
    if kind == "enum":
        if value not in f.choices:
            raise fail
        return value
    if kind in ("int", "float"):
        if kind == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
            if not (_is_number(value) and float(value).is_integer()):
                raise fail
            value = int(value)
        if not _is_number(value) or not math.isfinite(value):
            raise fail
        if f.lo is not None and (value < f.lo or (f.open_lo and value == f.lo)):
            raise fail
        if f.hi is not None and (value > f.hi or (f.open_hi and value == f.hi)):
            raise fail
        return int(value) if kind == "int" else float(value)
    if kind == "vec3":
        if not (isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value)):
            raise fail
        if not all(math.isfinite(v) for v in value):
            raise fail
        return [float(v) for v in value]
    if kind == "color":
        ok = isinstance(value, list) and len(value) == 3
        ok = ok and all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value)
        if not ok:
            raise fail
        return [int(v) for v in value]
    raise AssertionError(f"unknown field kind {kind}")


def _unknown(source: str, key: str, name: str, known: list[str]) -> PresetError:
    close = difflib.get_close_matches(name, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return PresetError(source, key, "one of " + ", ".join(known) + hint, name)


def _check_mapping(value: Any, source: str, key: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise PresetError(source, key, "a mapping of keys to values", value)
    for k in value:
        if not isinstance(k, str):
            raise PresetError(source, key, "string keys", k)
    return value


def _validate_materials(value: Any, source: str) -> list[dict[str, Any]]:
    if not isinstance(value, list) or not value:
        raise PresetError(source, "materials", "a non-empty list of bands", value)
    if len(value) > 16:
        raise PresetError(source, "materials", "at most 16 bands", f"{len(value)} bands")
    bands = []
    for i, band in enumerate(value):
        key = f"materials.{i}"
        band = _check_mapping(band, source, key)
        out = {}
        for name in band:
            if name not in MATERIAL_FIELDS:
                raise _unknown(source, f"{key}.{name}", name, list(MATERIAL_FIELDS))
        for name, f in MATERIAL_FIELDS.items():
            if name in band:
                out[name] = check_value(f, band[name], source, f"{key}.{name}")
            elif name == "name":
                out[name] = f"band{i}"
            elif name == "water":
                out[name] = str(band.get("name", "")).strip().lower() == "water"
            else:
                out[name] = copy.deepcopy(f.default)
        bands.append(out)
    return bands


def _validate_into(schema: dict[str, Any], doc: Any, out: dict[str, Any], source: str, prefix: str) -> None:
    doc = _check_mapping(doc, source, prefix)
    for name, value in doc.items():
        key = f"{prefix}.{name}" if prefix else name
        if not prefix and name == "materials":
            out["materials"] = _validate_materials(value, source)
        elif name not in schema:
            raise _unknown(source, key, name, list(ROOT_KEYS if not prefix else schema))
        elif isinstance(schema[name], dict):
            _validate_into(schema[name], value, out[name], source, key)
        else:
            out[name] = check_value(schema[name], value, source, key)


def validate(doc: Any, source: str, base_dir: Path | None = None) -> dict[str, Any]:
    """Check a parsed preset document and return the effective preset (defaults filled in).

    ``base_dir`` resolves a relative ``terrain.heightmap`` path (the preset file's folder).
    """
    out = defaults()
    _validate_into(ROOT, {} if doc is None else doc, out, source, "")
    _cross_checks(out, source)
    for key in PATH_KEYS:
        value = out["terrain"][key]
        if value is not None and value.startswith(BUILTIN):
            out["terrain"][key] = str(builtin_path(value))
        elif value is not None and base_dir is not None and not Path(value).is_absolute():
            out["terrain"][key] = str((base_dir / value).resolve())
    return out


def _cross_checks(p: dict[str, Any], source: str) -> None:
    """Checks across keys; and a generated map too big for the full mesh gets the level of detail."""
    cam = p["camera"]
    if cam["far"] <= cam["near"]:
        raise PresetError(source, "camera.far", f"a number > camera.near ({cam['near']})", cam["far"])
    if not any(cam["up"]):
        raise PresetError(source, "camera.up", "a non-zero vector", cam["up"])
    if cam["position"] is not None and cam["target"] is not None and cam["position"] == cam["target"]:
        raise PresetError(source, "camera.target", "a point different from camera.position", cam["target"])
    if not any(p["light"]["direction"]):
        raise PresetError(source, "light.direction", "a non-zero vector", p["light"]["direction"])
    t = p["terrain"]
    if t["hills"]["radius_min"] > t["hills"]["radius_max"]:
        raise PresetError(source, "terrain.hills.radius_min", f"a radius <= terrain.hills.radius_max ({t['hills']['radius_max']})",
                          t["hills"]["radius_min"])
    if t["tileable"] and t["generator"] != "perlin":
        raise PresetError(source, "terrain.tileable", "false with the diamond_square and hills generators (only perlin tiles)",
                          t["tileable"])
    if t["heightmap"] is None and t["size"] > MAX_TERRAIN_SIZE and p["render"]["lod"]["max_error_px"] == 0:
        # Too big for the full mesh: drawn by the level of detail at full resolution, as a heightmap
        # file that big is (engine.sources), and the effective preset says so (`relief preset show`).
        p["render"]["lod"]["max_error_px"] = BIG_MAP_MAX_ERROR_PX
    if t["heightmap"] is None and t["detail"] >= t["size"]:
        raise PresetError(source, "terrain.detail", f"a step smaller than terrain.size ({t['size']})", t["detail"])


# -- files and overrides -----------------------------------------------------------------------
class _Loader(yaml.SafeLoader):
    """safe_load with a guard against alias bombs (billion laughs)."""

    _MAX_NODES = 200_000

    def compose_document(self):  # type: ignore[override]
        node = super().compose_document()
        count = 0
        stack = [node]
        while stack:
            n = stack.pop()
            count += 1
            if count > self._MAX_NODES:
                raise yaml.YAMLError(f"document expands to more than {self._MAX_NODES} nodes")
            if isinstance(n, yaml.MappingNode):
                for k, v in n.value:
                    stack.extend((k, v))
            elif isinstance(n, yaml.SequenceNode):
                stack.extend(n.value)
        return node


def parse_yaml(text: str, source: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader derives from SafeLoader
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        if isinstance(exc, yaml.constructor.ConstructorError):
            raise ReliefError(f"{source}: unsupported YAML tag{where}: presets hold plain values only "
                              f"({exc.problem})") from None
        raise ReliefError(f"{source}: YAML syntax error{where}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        raise ReliefError(f"{source}: invalid YAML: {exc}") from None


def load_preset_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ReliefError(f"{path}: cannot read preset: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ReliefError(f"{path}: preset is not UTF-8 text (bad byte at offset {exc.start})") from None
    return validate(parse_yaml(text, str(path)), str(path), path.parent)


def parse_override(item: str) -> tuple[list[str], Any]:
    """``key.path=value`` → (path parts, YAML value)."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ReliefError(f"--set {item!r}: expected KEY=VALUE, for example terrain.seed=7")
    value = parse_yaml(text, f"--set {key}") if text.strip() else None
    return key.split("."), value


def apply_overrides(preset: dict[str, Any], items: list[str], source: str) -> dict[str, Any]:
    """Apply ``--set`` items to an effective preset and re-validate it.

    ``source`` names the preset in errors raised by cross-field checks.
    """
    out = copy.deepcopy(preset)
    for item in items:
        parts, value = parse_override(item)
        key = ".".join(parts)
        if parts[0] == "materials":
            _override_material(out, parts, value, key)
            continue
        schema: Any = ROOT
        target = out
        for depth, part in enumerate(parts):
            if not isinstance(schema, dict) or part not in schema:
                known = list(ROOT_KEYS if depth == 0 else schema) if isinstance(schema, dict) else []
                raise _unknown("--set", key, part, known)
            if depth == len(parts) - 1:
                if isinstance(schema[part], dict):  # a whole section: merge its keys
                    _validate_into(schema[part], value, target[part], "--set", key)
                else:
                    target[part] = check_value(schema[part], value, "--set", key)
            else:
                schema, target = schema[part], target[part]
        if key in ("terrain.heightmap", "terrain.colormap") and value is not None:
            out["terrain"][parts[1]] = str(builtin_path(value) if value.startswith(BUILTIN) else Path(value).resolve())
    _cross_checks(out, source)
    return out


def _override_material(out: dict[str, Any], parts: list[str], value: Any, key: str) -> None:
    if len(parts) == 1:
        out["materials"] = _validate_materials(value, "--set")
        return
    try:
        band = out["materials"][int(parts[1])]
    except (ValueError, IndexError):
        raise PresetError("--set", key, f"a band index from 0 to {len(out['materials']) - 1}", parts[1]) from None
    if len(parts) != 3 or parts[2] not in MATERIAL_FIELDS:
        raise _unknown("--set", key, parts[2] if len(parts) > 2 else "", list(MATERIAL_FIELDS))
    band[parts[2]] = check_value(MATERIAL_FIELDS[parts[2]], value, "--set", key)


# A heightmap among Relief's own assets is written ``relief:heightmaps/NAME.png``: the same file
# wherever Relief is installed (an absolute path into one install folder is not).
BUILTIN = "relief:"
PATH_KEYS = ("heightmap", "colormap")  # terrain keys naming files (relative to the preset file)


def _assets_dir() -> Path:
    from relief import assets

    return Path(assets.__file__).resolve().parent


def builtin_path(ref: str) -> Path:
    """The file a ``relief:...`` reference names among the built-in assets."""
    return _assets_dir() / ref[len(BUILTIN):]


def portable_path(path: str) -> str:
    """``relief:...`` for a built-in asset, else the path as it is."""
    try:
        return BUILTIN + Path(path).resolve().relative_to(_assets_dir()).as_posix()
    except ValueError:
        return path


def dump_preset(preset: dict[str, Any]) -> str:
    """The effective preset as YAML (keys in schema order) that :func:`validate` loads back to
    the same preset. Paths are absolute (built-in assets as ``relief:...``), so it loads the same
    from any folder and any install."""
    paths = {key: portable_path(preset["terrain"][key]) for key in PATH_KEYS if preset["terrain"][key] is not None}
    if paths:
        preset = {**preset, "terrain": {**preset["terrain"], **paths}}
    return yaml.dump(preset, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)


class _Dumper(yaml.SafeDumper):
    """Block mappings, and lists of plain values on one line ([x, y, z], [r, g, b])."""

    def represent_list(self, data):
        flow = all(not isinstance(v, (list, dict)) for v in data)
        return self.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _Dumper.represent_list)


def water_level(preset: dict[str, Any]) -> float | None:
    """The normalised height below which the preset draws flat water, or None for none:
    ``terrain.water_level`` as given, or for ``auto`` the top of the bands marked water."""
    level = preset["terrain"]["water_level"]
    if level != "auto":
        return level
    tops = [b["up_to"] for b in preset["materials"] if b["water"]]
    return max(tops) if tops else None


def height_scale(preset: dict[str, Any]) -> float:
    """The world height of h = 1: ``terrain.max_height`` times ``terrain.vertical_exaggeration``."""
    t = preset["terrain"]
    return float(t["max_height"]) * float(t["vertical_exaggeration"])


def erodes(settings: dict[str, Any]) -> bool:
    """Whether an ``erosion`` section changes the terrain at all (droplets or thermal passes)."""
    return settings["droplets"] > 0 or settings["thermal"]["iterations"] > 0

