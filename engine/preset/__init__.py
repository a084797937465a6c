"""Presets: the schema (one place), loading with ``yaml.safe_load``, ``--set`` overrides.

A preset is a mapping of sections. Every key has a default, so an empty file is a valid preset.
Unknown keys, wrong types and out-of-range values raise :class:`PresetError` naming the file,
the key path, what was expected and what was given.

The result of :func:`load_preset` is a plain nested dict with every key filled in.
"""

from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from relief.engine.components import FRACTALS, GENERATORS, HILL_SHAPES, LIGHT_KINDS, SHADINGS, SHADOW_FILTERS
from relief.engine.errors import PresetError, ReliefError

# What one mesh vertex costs across the systems' buffers, in bytes: position, normal (24), height
# and band (8), two triangles' indices (24), lit and ambient colours (24), vertex stage (clip,
# screen, 1/w, outcode: 37), varyings (40), shadow-map coordinates (37), noise in float64 (8).
BYTES_PER_SAMPLE = 202
# Largest terrain we accept: 4097² samples is 16.8 M vertices, about 3.4 GB of buffers.
MAX_TERRAIN_SIZE = 4097


def terrain_memory(samples: int) -> str:
    """What a terrain of ``samples`` vertices needs, for error messages."""
    return f"about {samples * BYTES_PER_SAMPLE / 2**30:.1f} GB"
MAX_IMAGE_SIZE = 8192


@dataclass(frozen=True)
class Field:
    """One preset key: its kind, default, bounds and meaning.

    kind is one of ``int``, ``float``, ``bool``, ``str``, ``enum``, ``vec3``, ``color``,
    ``path``. ``lo``/``hi`` bound numbers (``open_lo``/``open_hi`` exclude the bound).
    """

    kind: str
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False
    explain: Any = None  # optional: value -> why it is refused, appended to the expectation

    def expected(self) -> str:
        if self.kind == "enum":
            text = "one of " + ", ".join(self.choices)
        elif self.kind == "vec3":
            text = "a list of 3 finite numbers [x, y, z]"
        elif self.kind == "color":
            text = "a list of 3 integers [r, g, b] from 0 to 255"
        elif self.kind == "path":
            text = "a file path"
        elif self.kind in ("int", "float"):
            text = "an integer" if self.kind == "int" else "a number"
            lo = None if self.lo is None else ("(" if self.open_lo else "[") + _num(self.lo)
            hi = None if self.hi is None else _num(self.hi) + (")" if self.open_hi else "]")
            if lo and hi:
                text += f" in {lo}, {hi}"
            elif lo:
                text += " > " + _num(self.lo) if self.open_lo else " >= " + _num(self.lo)
            elif hi:
                text += " < " + _num(self.hi) if self.open_hi else " <= " + _num(self.hi)
        else:
            text = {"bool": "true or false", "str": "a string"}[self.kind]
        return text + (" or null" if self.nullable else "")


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


DEFAULT_MATERIALS: list[dict[str, Any]] = [
    {"name": "water", "up_to": 0.30, "color": [38, 84, 170], "kd": 0.7, "ks": 0.6, "shininess": 64.0},
    {"name": "sand", "up_to": 0.33, "color": [194, 178, 128], "kd": 0.8, "ks": 0.05, "shininess": 8.0},
    {"name": "grass", "up_to": 0.60, "color": [70, 140, 60], "kd": 0.8, "ks": 0.05, "shininess": 8.0},
    {"name": "rock", "up_to": 0.82, "color": [128, 120, 112], "kd": 0.8, "ks": 0.1, "shininess": 16.0},
    {"name": "snow", "up_to": 1.00, "color": [245, 245, 250], "kd": 0.9, "ks": 0.3, "shininess": 32.0},
]

MATERIAL_FIELDS: dict[str, Field] = {
    "name": Field("str", "band", "label shown in the panel and exports"),
    "up_to": Field("float", 1.0, "upper edge of the band in normalised height", 0.0, 1.0),
    "color": Field("color", [128, 128, 128], "base colour, sRGB bytes"),
    "kd": Field("float", 0.8, "diffuse reflectivity", 0.0, 4.0),
    "ks": Field("float", 0.1, "specular reflectivity", 0.0, 4.0),
    "shininess": Field("float", 16.0, "specular exponent", 0.0, 10000.0, open_lo=True),
}

SCHEMA: dict[str, dict[str, Field]] = {
    "terrain": {
        "size": Field("int", 257, "samples per side of a generated map", 2, MAX_TERRAIN_SIZE,
                      explain=lambda n: f"a {int(n)}² terrain would need {terrain_memory(int(n) ** 2)}; "
                                        f"{MAX_TERRAIN_SIZE}² needs {terrain_memory(MAX_TERRAIN_SIZE ** 2)}"),
        "seed": Field("int", 1, "noise seed; the same seed gives the same terrain", 0, 2**31 - 1),
        "generator": Field("enum", "perlin", "heightmap generator: Perlin noise (the settings below), "
                           "diamond-square or the hill algorithm", choices=GENERATORS),
        "grid": Field("int", 4, "Perlin grid cells across the map at the base octave", 1, 1024),
        "octaves": Field("int", 6, "number of noise octaves summed (fBm)", 1, 16),
        "persistence": Field("float", 0.5, "amplitude factor from one octave to the next", 0.0, 1.0),
        "lacunarity": Field("float", 2.0, "frequency factor from one octave to the next", 1.0, 8.0),
        "fractal": Field("enum", "fbm", "how octaves combine: fbm (smooth sum), ridged (sharp crests), "
                         "billow (rounded, puffy)", choices=FRACTALS),
        "warp": {
            "strength": Field("float", 0.0, "domain warping: how far samples are pushed, as a fraction of the map",
                              0.0, 1.0),
            "frequency": Field("float", 2.0, "domain warping: noise cells across the map", 0.1, 64.0),
        },
        "tileable": Field("bool", False, "make the map repeat seamlessly (cell counts are rounded to whole numbers)"),
        "diamond_square": {
            "roughness": Field("float", 0.8, "diamond-square: how slowly detail fades (0 rough, 1 smooth)", 0.0, 1.0),
        },
        "hills": {
            "count": Field("int", 400, "hill algorithm: how many hills", 1, 100000),
            "radius_min": Field("float", 0.05, "hill algorithm: smallest radius, fraction of the map", 0.0, 1.0,
                                open_lo=True),
            "radius_max": Field("float", 0.2, "hill algorithm: largest radius, fraction of the map", 0.0, 1.0,
                                open_lo=True),
            "shape": Field("enum", "dome", "hill algorithm: dome (r² - d²) or gauss", choices=HILL_SHAPES),
        },
        "max_height": Field("float", 40.0, "world height of h = 1", 0.0, 1e5, open_lo=True),
        "cell_size": Field("float", 1.0, "world distance between neighbouring samples", 0.0, 1e4, open_lo=True),
        "detail": Field("int", 1, "mesh step: use every n-th sample", 1, 64),
        "water_level": Field("float", 0.30, "normalised height below which the surface is drawn as flat water "
                             "(the heightmap keeps its values; the default matches the default water band); "
                             "null for none", 0.0, 1.0, nullable=True),
        "heightmap": Field("path", None, "heightmap file (.png, .tif, .r16/.raw, .npy; relative to the preset file); "
                           "replaces generation", nullable=True),
        "flip_y": Field("bool", False, "reverse the heightmap file's rows (for engines whose row 0 is at the bottom)"),
        "luminance": Field("bool", False, "accept a colour heightmap image, using its brightness"),
    },
    "camera": {
        "position": Field("vec3", None, "eye position; null frames the whole terrain", nullable=True),
        "target": Field("vec3", None, "point looked at; null is the terrain's centre", nullable=True),
        "up": Field("vec3", [0.0, 1.0, 0.0], "up direction"),
        "fov_y": Field("float", 60.0, "vertical field of view, degrees", 1.0, 179.0),
        "near": Field("float", 0.5, "near clipping distance", 0.0, 1e6, open_lo=True),
        "far": Field("float", 5000.0, "far clipping distance (must exceed near)", 0.0, 1e9, open_lo=True),
    },
    "light": {
        "type": Field("enum", "directional", "light kind", choices=LIGHT_KINDS),
        "direction": Field("vec3", [0.8, -0.5, -0.35], "direction the light travels (directional)"),
        "position": Field("vec3", None, "light position (point lights; null puts it above the terrain)", nullable=True),
        "ambient": Field("float", 0.25, "ambient term of the shading formula", 0.0, 1.0),
        "color": Field("color", [255, 255, 255], "light colour; scales the diffuse and specular terms (white: the plain formula)"),
        "orbit": {
            "enabled": Field("bool", False, "move the light around the terrain (Space toggles it in the window)"),
            "period_s": Field("float", 12.0, "seconds per revolution", 0.0, 1e6, open_lo=True),
            "elevation_deg": Field("float", 35.0, "height of the orbit: degrees above the horizon", -89.0, 89.0),
            "centre": Field("vec3", None, "point the light circles; null is the terrain's centre", nullable=True),
            "clockwise": Field("bool", False, "direction of travel, seen from above"),
        },
    },
    "render": {
        "width": Field("int", 800, "frame width in pixels", 1, MAX_IMAGE_SIZE),
        "height": Field("int", 600, "frame height in pixels", 1, MAX_IMAGE_SIZE),
        "shading": Field("enum", "gouraud", "shading model", choices=SHADINGS),
        "background": Field("color", [135, 180, 225], "sky colour behind the terrain"),
        "shadows": Field("bool", True, "cast shadows with a shadow map"),
        "shadow_map": Field("int", 1024, "shadow map size in texels per side", 64, 8192),
        "shadow_filter": Field("enum", "pcf3", "shadow edges: none (hard), pcf3 or pcf5 (soft)", choices=SHADOW_FILTERS),
    },
    "erosion": {
        "droplets": Field("int", 0, "hydraulic erosion: water droplets to run (0: none; ~0.6 per map cell is "
                          "a good start)", 0, 50_000_000),
        "seed": Field("int", None, "where droplets start; null uses terrain.seed", 0, 2**31 - 1, nullable=True),
        "lifetime": Field("int", 30, "steps a droplet lives", 1, 1000),
        "inertia": Field("float", 0.05, "how much a droplet keeps its direction (0: always downhill)", 0.0, 1.0),
        "capacity": Field("float", 2.0, "sediment a droplet carries per unit of slope, speed and water", 0.0, 100.0),
        "min_slope": Field("float", 0.01, "slope used for the capacity on flat ground", 0.0, 1.0),
        "erosion_rate": Field("float", 0.2, "fraction of free capacity taken from the ground per step", 0.0, 1.0),
        "deposition_rate": Field("float", 0.2, "fraction of excess sediment dropped per step", 0.0, 1.0),
        "evaporation": Field("float", 0.01, "fraction of water lost per step", 0.0, 1.0),
        "gravity": Field("float", 4.0, "how fast droplets speed up downhill", 0.0, 100.0),
        "radius": Field("int", 3, "erosion brush radius in cells", 1, 16),
        "parts": Field("int", 2, "droplet shares eroded at once (threads); the same bytes for a given value "
                       "on any machine; 1 runs droplets strictly one after another", 1, 16),
        "thermal": {
            "iterations": Field("int", 0, "thermal erosion passes (0: none)", 0, 10000),
            "talus_deg": Field("float", 35.0, "steepest stable slope, degrees; steeper ground slides", 0.0, 89.0),
            "rate": Field("float", 0.5, "fraction of the excess moved per pass", 0.0, 1.0),
        },
    },
    "animation": {
        "camera_orbit": {
            "enabled": Field("bool", False, "circle the camera around its target (demos and the window)"),
            "period_s": Field("float", 30.0, "seconds per revolution", 0.0, 1e6, open_lo=True),
            "clockwise": Field("bool", False, "direction of travel, seen from above"),
        },
    },
}

TOP_LEVEL: dict[str, Field] = {
    "description": Field("str", "", "one line shown by `relief presets`"),
}
ROOT: dict[str, Any] = {**TOP_LEVEL, **SCHEMA}
ROOT_KEYS = (*ROOT, "materials")


def iter_fields(schema: dict[str, Any] = ROOT, prefix: str = ""):
    """Every (dotted key, Field) of a schema, depth first, in declaration order."""
    for name, f in schema.items():
        key = f"{prefix}{name}"
        if isinstance(f, dict):
            yield from iter_fields(f, key + ".")
        else:
            yield key, f


def _defaults(schema: dict[str, Any]) -> dict[str, Any]:
    return {k: _defaults(f) if isinstance(f, dict) else copy.deepcopy(f.default) for k, f in schema.items()}


def defaults() -> dict[str, Any]:
    """The effective preset of an empty file."""
    out = _defaults(ROOT)
    out["materials"] = copy.deepcopy(DEFAULT_MATERIALS)
    return out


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
    hm = out["terrain"]["heightmap"]
    if hm is not None and base_dir is not None and not Path(hm).is_absolute():
        out["terrain"]["heightmap"] = str((base_dir / hm).resolve())
    return out


def _cross_checks(p: dict[str, Any], source: str) -> None:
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
        if key == "terrain.heightmap" and value is not None:
            out["terrain"]["heightmap"] = str(Path(value).resolve())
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


def dump_preset(preset: dict[str, Any]) -> str:
    """The effective preset as YAML (keys in schema order) that :func:`validate` loads back to
    the same preset. Paths are absolute, so it loads the same from any folder."""
    return yaml.dump(preset, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)


class _Dumper(yaml.SafeDumper):
    """Block mappings, and lists of plain values on one line ([x, y, z], [r, g, b])."""

    def represent_list(self, data):
        flow = all(not isinstance(v, (list, dict)) for v in data)
        return self.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _Dumper.represent_list)
