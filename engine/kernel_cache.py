"""numba's disk cache, kept true to the code a kernel is compiled from.

numba keys a cached kernel by its own source file only: a kernel that inlines a helper from
another file (``relief.systems.raster.primitives.edge_setup`` in the raster's fill, the band
dealing of :mod:`relief.engine.jit` in every band pass) keeps loading its old machine code after
that helper changes — a student editing the renderer would see no change, and a benchmark would
time the old code. Here every relief kernel's cache is keyed by its own file and by every relief
module that file imports, directly or through others: editing any of them compiles the kernel
afresh on its next launch, and nothing else changes.

:func:`install` (called by :mod:`relief.engine.jit`, which every kernel's module imports for
its decorators, before any kernel exists) puts locators of its own before numba's for the
modules of :data:`TRACKED`; they find the same cache files as numba's own, and the stamp numba
compares is the digest of the kernel's file and its dependencies. Without numba's locator classes (another version's
internals) it leaves numba as it is.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import re
from pathlib import Path

TRACKED = {"relief"}  # top-level packages whose kernels' caches follow their imports


def _tracked(module: str) -> bool:
    return module.split(".", 1)[0] in TRACKED


@functools.lru_cache(maxsize=None)
def _package_dir(name: str) -> Path | None:
    """The folder of package ``name`` (``relief.systems`` → the repository's systems/), as the
    import system finds it (an editable install maps the top-level folders), without importing
    it: only its parent, which is imported already."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    locations = list(spec.submodule_search_locations or ()) if spec is not None else []
    return Path(locations[0]) if locations else None


def module_file(name: str) -> Path | None:
    """The source file of module ``name`` of a tracked package (its ``__init__.py`` for a
    package), or None if there is none (an attribute, or not ours). The file is looked for
    under the package's second-level folder, then its top-level one: ``relief.engine`` and
    ``relief.systems`` are folders of their own (pyproject.toml's package-dir)."""
    parts = name.split(".")
    if not _tracked(name):
        return None
    for depth in (2, 1):
        base = _package_dir(".".join(parts[:depth])) if len(parts) >= depth else None
        if base is None:
            continue
        path = base.joinpath(*parts[depth:])
        if path.with_suffix(".py").is_file() and len(parts) > depth:
            return path.with_suffix(".py")
        if (path / "__init__.py").is_file():
            return path / "__init__.py"
    return None


# An import statement, found in the text rather than by parsing the file (ast.parse of the
# modules the kernels import took 0.4 s of every launch): a word in a docstring that reads like
# one only adds a module, which is safe.
_FROM = re.compile(r"^[ \t]*from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#]*)", re.M)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([\w., \t]+)", re.M)


@functools.lru_cache(maxsize=None)
def _imported(module: str, path: Path, mtime_ns: int, size: int) -> frozenset[tuple[str, Path]]:
    """The tracked modules that ``path`` (module ``module``) imports, by name and file (read
    again when the file's time or size changes)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return frozenset()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names = []
    for source, what in _FROM.findall(text):
        dots = len(source) - len(source.lstrip("."))
        if dots:
            base = package.split(".")
            base = base[:len(base) - dots + 1]
            rest = source[dots:]
            source = ".".join(base + ([rest] if rest else []))
        names.append(source)
        for alias in what.strip("()").replace("\n", " ").split(","):
            alias = alias.split()[0] if alias.split() else ""
            if alias.isidentifier():
                names.append(f"{source}.{alias}")
    for group in _IMPORT.findall(text):
        names.extend(alias.split()[0] for alias in group.split(",") if alias.split())
    found = set()
    for name in names:
        file = module_file(name)
        if file is not None:
            found.add((name, file.resolve()))
    return frozenset(found)


def dependencies(module: str, path: str | os.PathLike) -> list[Path]:
    """``path`` (module ``module``) and every tracked module it imports, directly or through
    the others, sorted."""
    seen: set[Path] = set()
    todo = [(module, Path(path).resolve())]
    while todo:
        name, file = todo.pop()
        if file in seen:
            continue
        seen.add(file)
        todo.extend(_imported(name, file, *_signature(file)))
    return sorted(seen)


@functools.lru_cache(maxsize=None)
def _file_digest(path: Path, mtime_ns: int, size: int) -> bytes:
    # keyed by the file's time and size too, so that a file changed while we run is read again
    return hashlib.sha256(path.read_bytes()).digest()


_stamps: dict[tuple[str, str], tuple[tuple, str]] = {}  # (module, path) -> (files' times and sizes, digest)


def dependency_stamp(module: str, path: str | os.PathLike) -> str:
    """A digest of the contents of ``path`` and of every tracked module it imports (worked out
    once per file while none of them changes: a module's kernels share it)."""
    key = (module, str(path))
    known = _stamps.get(key)
    if known is not None:
        try:
            if all(_signature(f) == sig for f, sig in known[0]):
                return known[1]
        except OSError:
            pass
    files = dependencies(module, path)
    signatures = tuple((file, _signature(file)) for file in files)
    digest = hashlib.sha256()
    for file, (mtime_ns, size) in signatures:
        digest.update(str(file).encode())
        digest.update(_file_digest(file, mtime_ns, size))
    _stamps[key] = (signatures, digest.hexdigest())
    return digest.hexdigest()


def _signature(file: Path) -> tuple[int, int]:
    st = os.stat(file)
    return st.st_mtime_ns, st.st_size


class _FollowsImports:
    """A locator mixin: numba's locator's cache files, stamped with the dependencies too."""

    @classmethod
    def from_function(cls, py_func, py_file):
        module = getattr(py_func, "__module__", None) or ""
        if not _tracked(module):
            return None
        locator = super().from_function(py_func, py_file)
        if locator is not None:
            locator._relief_module = module
        return locator

    def get_source_stamp(self):
        # the digest covers the kernel's own file too: numba's own stamp would add nothing
        return dependency_stamp(self._relief_module, self._py_file)


def install() -> bool:
    """Put the tracked modules' locators before numba's own (once); False where numba's
    caching has not the classes this relies on (numba then keys by the kernel's file alone)."""
    try:
        from numba.core import caching
    except ImportError:
        return False
    classes = getattr(getattr(caching, "CacheImpl", None), "_locator_classes", None)
    bases = [getattr(caching, name, None) for name in ("UserProvidedCacheLocator", "InTreeCacheLocator",
                                                        "UserWideCacheLocator")]
    if not isinstance(classes, list) or any(base is None or base not in classes for base in bases):
        return False
    if any(issubclass(cls, _FollowsImports) for cls in classes):
        return True
    for base in bases:
        ours = type(f"Relief{base.__name__}", (_FollowsImports, base), {"__module__": __name__})
        classes.insert(classes.index(base), ours)
    return True
