"""Imports point one way: core <- systems <- app <- commands, and pygame only in the window room.

Every ``import`` in the product's source (module level and inside functions alike) is read
with ``ast``, so an upward import fails here whether or not it would run. Run it alone with
``pytest tests/test_layers.py``; a failure names the file, the line and the import.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = {"relief": "relief", "relief.engine": "engine", "relief.systems": "systems", "relief.assets": "assets"}
LAYERS = ("core", "systems", "app", "commands")
WINDOW = "relief.systems.window"


def layer(module: str) -> str:
    if module.startswith(("relief.engine.commands", "relief.__main__")):
        return "commands"
    if module.startswith("relief.engine.app"):
        return "app"
    if module.startswith("relief.systems"):
        return "systems"
    return "core"  # relief.engine (the rest), relief.assets, relief itself


def modules() -> dict[str, Path]:
    out = {}
    for package, folder in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join((package, *parts))] = path
    return out


def imports(module: str, path: Path, top_level_only: bool = False) -> list[tuple[int, str]]:
    """(line, imported module) for every import in the file; relative imports resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    nodes = tree.body if top_level_only else ast.walk(tree)
    found = []
    for node in nodes:
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            found.append((node.lineno, name))
            # `from relief.systems import camera` imports the module relief.systems.camera
            found += [(node.lineno, f"{name}.{alias.name}") for alias in node.names if f"{name}.{alias.name}" in MODULES]
    return found


MODULES = modules()


def test_the_product_has_every_layer():
    assert {layer(m) for m in MODULES} == set(LAYERS)
    assert "relief.engine.world" in MODULES and "relief.systems.window.loop" in MODULES


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_downwards(module):
    path = MODULES[module]
    mine = LAYERS.index(layer(module))
    for line, name in imports(module, path):
        where = f"{path.relative_to(ROOT)}:{line} imports {name}"
        if name.split(".")[0] in ("pygame", "pygame_gui"):
            assert module.startswith(WINDOW), f"{where}: pygame belongs in the window room ({WINDOW})"
        if not name.startswith("relief"):
            continue
        assert LAYERS.index(layer(name)) <= mine, f"{where}: a {layer(module)} module imports the {layer(name)} layer above it"
        if layer(module) == "systems" and not module.startswith(WINDOW):
            assert not name.startswith(WINDOW), f"{where}: a system imports the window room"


def test_no_import_cycles():
    """No cycle among module-level imports (what runs when a module is first imported)."""
    graph = {m: {n for _, n in imports(m, p, top_level_only=True) if n in MODULES and n != m} for m, p in MODULES.items()}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        # A package's __init__ runs before its submodule starts: importing a.b imports a first,
        # while a.b is not yet in progress (a's own import of a.b then runs a.b whole).
        parent = m.rpartition(".")[0]
        if parent in MODULES and parent != "relief" and parent not in state:
            visit(parent, stack)
            if m in state:
                return
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1 and not m.startswith(n + "."):
                # a submodule importing its own package (already being imported) is no cycle
                cycle = stack[stack.index(n):] + [m, n] if n in stack else [m, n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n, stack + [m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_the_checker_catches_an_upward_import(tmp_path):
    """The rule itself can fail: a core module that imports a system is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from relief.systems.raster import raster_system\n")
    (line, name), = imports("relief.engine.bad", bad)
    assert (line, name) == (2, "relief.systems.raster") and LAYERS.index(layer(name)) > LAYERS.index(layer("relief.engine.bad"))
