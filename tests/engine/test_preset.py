import math
from pathlib import Path

import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from relief.engine.errors import PresetError, ReliefError
from relief.engine.preset import apply_overrides, defaults, dump_preset, iter_fields, load_preset_file, parse_yaml, validate
from relief.engine.sources import builtin_presets, resolve


def test_empty_document_is_the_defaults():
    assert validate(None, "p.yaml") == defaults()
    assert validate({}, "p.yaml") == defaults()


def test_every_builtin_preset_loads():
    names = builtin_presets()
    assert "default" in names
    for path in names.values():
        preset = load_preset_file(path)
        assert preset["description"], f"{path} has no description"


@pytest.mark.parametrize(
    ("doc", "key", "fragment"),
    [
        ({"terrain": {"sze": 3}}, "terrain.sze", "did you mean 'size'"),
        ({"terain": {}}, "terain", "did you mean 'terrain'"),
        ({"terrain": {"size": "big"}}, "terrain.size", "an integer in [2, 16385]"),
        ({"terrain": {"size": 1}}, "terrain.size", "an integer in [2, 16385]"),
        ({"terrain": {"size": True}}, "terrain.size", "an integer"),
        ({"terrain": {"max_height": float("nan")}}, "terrain.max_height", "a number"),
        ({"terrain": {"max_height": 0}}, "terrain.max_height", "(0, 100000]"),
        ({"terrain": {"persistence": float("inf")}}, "terrain.persistence", "a number in [0, 1]"),
        ({"camera": {"fov_y": 180}}, "camera.fov_y", "[1, 179]"),
        ({"camera": {"position": [1, 2]}}, "camera.position", "a list of 3 finite numbers"),
        ({"camera": {"near": 10, "far": 5}}, "camera.far", "a number > camera.near"),
        ({"camera": {"up": [0, 0, 0]}}, "camera.up", "a non-zero vector"),
        ({"light": {"type": "spot"}}, "light.type", "one of directional, point"),
        ({"render": {"background": [0, 0, 256]}}, "render.background", "from 0 to 255"),
        ({"render": {"shading": "toon"}}, "render.shading", "one of flat, gouraud, phong"),
        ({"light": {"orbit": {"period_s": 0}}}, "light.orbit.period_s", "a number in (0, 1000000]"),
        ({"light": {"orbit": {"enabeld": True}}}, "light.orbit.enabeld", "did you mean 'enabled'"),
        ({"light": {"orbit": 3}}, "light.orbit", "a mapping"),
        ({"render": {"shadow_filter": "soft"}}, "render.shadow_filter", "one of none, pcf3, pcf5"),
        ({"materials": []}, "materials", "a non-empty list"),
        ({"materials": [{"name": "x", "up_tp": 1}]}, "materials.0.up_tp", "did you mean 'up_to'"),
        ({"materials": [{"kd": -1}]}, "materials.0.kd", "a number in [0, 4]"),
        ({"terrain": []}, "terrain", "a mapping"),
        ([1, 2], "", "a mapping"),
    ],
)
def test_errors_name_file_key_expected_and_got(doc, key, fragment):
    with pytest.raises(PresetError) as info:
        validate(doc, "my.yaml")
    err = info.value
    assert err.key == key
    assert fragment in str(err)
    assert str(err).startswith(f"my.yaml: {key}" if key else "my.yaml")
    assert "got" in str(err)


def test_relative_heightmap_path_is_resolved_against_the_preset(tmp_path):
    (tmp_path / "p.yaml").write_text("terrain: {heightmap: maps/h.png}\n")
    preset = load_preset_file(tmp_path / "p.yaml")
    assert preset["terrain"]["heightmap"] == str(tmp_path / "maps" / "h.png")


def test_yaml_syntax_error_gives_line_and_column(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("terrain:\n  size: [1, 2\n")
    with pytest.raises(ReliefError, match=r"bad\.yaml: YAML syntax error at line \d+, column \d+"):
        load_preset_file(p)


def test_non_utf8_and_missing_files(tmp_path):
    p = tmp_path / "latin.yaml"
    p.write_bytes(b"description: caf\xe9\n")
    with pytest.raises(ReliefError, match="not UTF-8"):
        load_preset_file(p)
    with pytest.raises(ReliefError, match="cannot read preset"):
        load_preset_file(tmp_path / "missing.yaml")


def test_alias_bomb_is_refused(tmp_path):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        prev = f"*a{i - 1}"
        lines.append(f"a{i}: &a{i} [{', '.join([prev] * 10)}]")
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ReliefError, match="more than"):
        load_preset_file(p)


def test_python_tags_are_not_executed(tmp_path):
    p = tmp_path / "evil.yaml"
    p.write_text("description: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ReliefError, match="unsupported YAML tag at line 1"):
        load_preset_file(p)


def test_overrides_apply_and_validate():
    p = apply_overrides(defaults(), ["terrain.seed=7", "camera.position=[1, 2, 3]", "materials.0.up_to=0.1",
                                     "light.orbit.enabled=true", "light.orbit={period_s: 3}"], "x")
    assert p["light"]["orbit"]["enabled"] is True and p["light"]["orbit"]["period_s"] == 3.0
    assert p["terrain"]["seed"] == 7
    assert p["camera"]["position"] == [1.0, 2.0, 3.0]
    assert p["materials"][0]["up_to"] == pytest.approx(0.1)
    for bad, key in [("terrain.seed=-1", "terrain.seed"), ("camera.fvo_y=3", "camera.fvo_y"),
                     ("materials.9.kd=1", "materials.9.kd"), ("nope=1", "nope"),
                     ("light.orbit.speed=2", "light.orbit.speed"), ("light.ambient.x=1", "light.ambient.x")]:
        with pytest.raises(PresetError) as info:
            apply_overrides(defaults(), [bad], "x")
        assert info.value.key == key and info.value.source == "--set"
    with pytest.raises(ReliefError, match="KEY=VALUE"):
        apply_overrides(defaults(), ["terrain.seed"], "x")


def test_resolve_sources(tmp_path):
    assert resolve(None) == load_preset_file(builtin_presets()["default"])
    assert resolve(None, size=(64, 32))["render"]["width"] == 64
    with pytest.raises(ReliefError, match="expected a preset .yaml"):
        resolve("something.txt")
    with pytest.raises(ReliefError, match="no such heightmap"):
        resolve(str(tmp_path / "gone.png"))


# -- any document: success or the project's error, never anything else ------------------------
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=8))
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=12)
known_keys = st.sampled_from([key for key, _ in iter_fields() if "." in key])


@st.composite
def documents(draw):
    doc = {}
    for key in draw(st.lists(known_keys, max_size=6)):
        *sections, name = key.split(".")
        node = doc
        for section in sections:
            node = node.setdefault(section, {})
        node[name] = draw(values)
    if draw(st.booleans()):
        doc[draw(st.text(max_size=6))] = draw(values)
    return doc


@given(documents())
def test_random_documents_load_or_raise_preset_errors(doc):
    try:
        out = validate(doc, "fuzz.yaml")
    except ReliefError:
        return
    for fields_ in out.values():
        if isinstance(fields_, dict):
            for v in fields_.values():
                assert not (isinstance(v, float) and not math.isfinite(v))


@given(documents())
def test_random_documents_survive_a_yaml_round_trip(doc):
    """A document means the same after a trip through YAML text: the same preset, or the same
    error; and a valid preset dumped by ``dump_preset`` loads back to itself."""
    try:
        direct = validate(doc, "fuzz.yaml")
    except ReliefError as exc:
        with pytest.raises(ReliefError) as again:
            validate(yaml.safe_load(yaml.safe_dump(doc, sort_keys=False)), "fuzz.yaml")
        assert str(again.value) == str(exc)
        return
    assert validate(yaml.safe_load(yaml.safe_dump(doc, sort_keys=False)), "fuzz.yaml") == direct
    assert validate(parse_yaml(dump_preset(direct), "dumped.yaml"), "dumped.yaml") == direct


def test_docs_presets_md_is_generated_from_the_schema():
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("gen_preset_docs", root / "tools" / "gen_preset_docs.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    current = (root / "docs" / "presets.md").read_text(encoding="utf-8")
    assert current == gen.render(), "docs/presets.md is stale: run python tools/gen_preset_docs.py"


@pytest.mark.parametrize("name", sorted(builtin_presets()))
def test_preset_show_loads_back_to_the_same_preset(tmp_path, capsys, name):
    from relief.engine.commands.cli import main

    assert main(["preset", "show", name, "--set", "terrain.seed=5"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "shown.yaml").write_text(text)
    assert load_preset_file(tmp_path / "shown.yaml") == resolve(name, ["terrain.seed=5"])


def test_preset_show_of_a_loaded_map_says_the_generator_keys_are_unused(tmp_path, capsys):
    import numpy as np

    from relief.engine.commands.cli import main

    path = tmp_path / "map.npy"
    np.save(path, np.linspace(0, 1, 33 * 65, dtype=np.float32).reshape(33, 65))
    assert main(["preset", "show", str(path)]) == 0
    text = capsys.readouterr().out
    head = text.splitlines()[:2]
    assert head[0].startswith(f"# The terrain is loaded from {path} (65x33 samples): terrain.size")
    assert "not used while terrain.heightmap is set" in head[1]
    (tmp_path / "shown.yaml").write_text(text)
    assert load_preset_file(tmp_path / "shown.yaml") == resolve(str(path), [])  # a comment: it loads the same
    assert main(["preset", "show"]) == 0
    assert not capsys.readouterr().out.startswith("#")


@pytest.mark.parametrize("key", [key for key, _ in iter_fields() if "." in key])
def test_every_key_refuses_a_wrong_type(key):
    *sections, name = key.split(".")
    doc: dict = {}
    node = doc
    for section in sections:
        node = node.setdefault(section, {})
    node[name] = {"not": "a value"}  # no key takes a mapping
    with pytest.raises(PresetError) as info:
        validate(doc, "p.yaml")
    assert info.value.key == key


@given(st.text(alphabet=st.characters(codec="utf-8"), max_size=120))
def test_random_yaml_text_loads_or_raises_relief_error(text):
    """Any text is a complete preset or one ReliefError that names the file (never another
    exception, never a half-filled preset)."""
    try:
        preset = validate(parse_yaml(text, "fuzz.yaml"), "fuzz.yaml")
    except ReliefError as exc:
        assert str(exc).startswith("fuzz.yaml")
        return
    assert set(preset) == set(defaults())
    assert all(set(preset[k]) == set(v) for k, v in defaults().items() if isinstance(v, dict))


def test_water_only_where_the_preset_asks_for_it(tmp_path):
    """auto (the default) floods up to the bands marked water; a band named water is marked; a
    heightmap opened as SOURCE, and materials without water, stay dry; a number or null wins."""
    from relief.engine.preset import water_level
    from relief.engine.sources import resolve

    assert water_level(resolve(None)) == pytest.approx(0.30)  # the default preset's water band
    dry = ["materials=[{name: low, up_to: 0.4}, {name: high, up_to: 1.0}]"]
    assert water_level(resolve(None, [*dry, "terrain.water_level=auto"])) is None
    marked = ["materials=[{name: lake, up_to: 0.2, water: true}, {name: land, up_to: 1.0}]",
              "terrain.water_level=auto"]
    assert water_level(resolve(None, marked)) == pytest.approx(0.2)
    assert water_level(resolve(None, [*marked, "terrain.water_level=0.1"])) == pytest.approx(0.1)
    assert water_level(resolve(None, [*marked, "terrain.water_level=null"])) is None
    real = resolve(str(Path(__file__).parents[2] / "assets" / "heightmaps" / "usgs_ned_real1_512.png"))
    assert water_level(real) is None and not any(b["water"] for b in real["materials"])
    with pytest.raises(PresetError, match="a number in \\[0, 1\\], auto or null"):
        resolve(None, ["terrain.water_level=deep"])


def test_built_in_heightmaps_are_written_portably(tmp_path):
    """preset show names a built-in heightmap relief:heightmaps/..., not a path into one
    install folder, and the file loads back to the same preset from anywhere."""
    preset = resolve("usgs-real1")
    text = dump_preset(preset)
    assert "heightmap: relief:heightmaps/usgs_ned_real1_512.png" in text
    (tmp_path / "mine.yaml").write_text(text, encoding="utf-8")
    assert load_preset_file(tmp_path / "mine.yaml") == preset
    assert resolve(None, ["terrain.heightmap=relief:heightmaps/usgs_ned_real1_512.png"])["terrain"]["heightmap"] == \
        preset["terrain"]["heightmap"]



def test_preset_show_names_a_built_in_heightmap_portably_in_its_note_too(capsys):
    from relief.engine.commands.cli import main
    from relief.engine.preset import builtin_path

    assert main(["preset", "show", "usgs-real1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# The terrain is loaded from relief:heightmaps/usgs_ned_real1_512.png (512x512 samples)")
    assert str(builtin_path("relief:heightmaps/x.png").parent) not in out
