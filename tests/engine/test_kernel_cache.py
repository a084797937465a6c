"""numba's disk cache follows the modules a kernel's file imports (relief.engine.kernel_cache)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import relief.systems.raster.kernels as raster_kernels
import relief.systems.shadow.kernels as shadow_kernels
from relief.engine import kernel_cache

ENGINE = Path(kernel_cache.__file__).parent
SYSTEMS = Path(raster_kernels.__file__).parent.parent


def test_a_kernel_file_depends_on_the_relief_modules_it_imports_and_theirs():
    raster = kernel_cache.dependencies("relief.systems.raster.kernels", raster_kernels.__file__)
    assert SYSTEMS / "raster" / "primitives.py" in raster  # from .primitives import ...
    assert ENGINE / "jit.py" in raster
    assert ENGINE / "kernel_cache.py" in raster  # through jit.py
    assert Path(raster_kernels.__file__).resolve() in raster
    assert all(p.suffix == ".py" and p.is_file() for p in raster)
    assert not any("site-packages" in str(p) for p in raster)  # numpy, numba: not ours
    shadow = kernel_cache.dependencies("relief.systems.shadow.kernels", shadow_kernels.__file__)
    assert SYSTEMS / "raster" / "primitives.py" in shadow and SYSTEMS / "shading.py" not in shadow


def test_relief_kernels_find_their_cache_through_the_locators_that_follow_imports():
    cache = raster_kernels.vertex_kernel._cache
    locator = cache._impl.locator
    assert isinstance(locator, kernel_cache._FollowsImports)
    stamp = locator.get_source_stamp()
    assert stamp == kernel_cache.dependency_stamp("relief.systems.raster.kernels", raster_kernels.__file__)


def _package(root: Path, helper_value: int) -> None:
    """A package rct_pkg whose kernel ``a.f`` inlines a helper from another file, ``b.helper``."""
    pkg = root / "rct_pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "b.py").write_text(textwrap.dedent(f"""
        import numba

        @numba.njit(cache=True, inline="always")
        def helper():
            return {helper_value}
        """))
    (pkg / "a.py").write_text(textwrap.dedent("""
        import numba

        from .b import helper

        @numba.njit(cache=True)
        def f():
            return helper() * 10
        """))


RUN = """
import sys
import relief.engine.kernel_cache as kc
warm = "-"
if sys.argv[1] == "follow":
    kc.TRACKED.add("rct_pkg")
    from relief.engine.jit import cache_is_warm  # installs the locators
import rct_pkg.a
if sys.argv[1] == "follow":
    warm = cache_is_warm(rct_pkg.a.f)
print(rct_pkg.a.f(), warm, flush=True)
"""


def _run(root: Path, mode: str) -> tuple[str, str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(root / "cache"), "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", RUN, mode], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    value, warm = out.stdout.split()
    return value, warm


def test_a_kernel_is_compiled_again_when_a_helper_it_inlines_from_another_file_changes(tmp_path):
    # numba alone keeps the kernel's cached machine code when only the helper's file changes
    # (the premise); with the locators that follow imports the next launch compiles it again,
    # and cache_is_warm (which decides a first launch's notice and helper) says so beforehand.
    root = tmp_path / "numba"
    root.mkdir()
    _package(root, 1)
    assert _run(root, "numba")[0] == _run(root, "numba")[0] == "10"
    _package(root, 2)  # only the helper's file changes
    assert _run(root, "numba")[0] == "10"  # stale
    root = tmp_path / "follow"
    root.mkdir()
    _package(root, 1)
    assert _run(root, "follow") == ("10", "False")
    assert _run(root, "follow") == ("10", "True")  # from the cache
    _package(root, 2)
    assert _run(root, "follow") == ("20", "False")
    assert _run(root, "follow") == ("20", "True")
