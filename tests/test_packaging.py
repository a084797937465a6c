"""The distribution installs one import package, ``relief``, with every subpackage of the
repository's folders, and nothing else at the top of site-packages."""

import shutil
import subprocess
import sys
import sysconfig
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
FOLDERS = {"relief.engine": "engine", "relief.systems": "systems", "relief.assets": "assets"}


def test_every_package_is_listed_and_mapped_from_its_folder():
    assert SETUPTOOLS["package-dir"] == {"relief": "relief", **FOLDERS}
    found = {"relief"} | {
        ".".join((package, *p.parent.relative_to(ROOT / folder).parts))
        for package, folder in FOLDERS.items()
        for p in (ROOT / folder).rglob("__init__.py")
    }
    assert found == set(SETUPTOOLS["packages"])


def test_built_in_presets_and_heightmaps_are_package_data():
    data = SETUPTOOLS["package-data"]["relief.assets"]
    assert "presets/*.yaml" in data and "heightmaps/*.png" in data


def test_python_m_relief_runs_the_cli():
    out = subprocess.run([sys.executable, "-m", "relief", "presets"], capture_output=True, text=True, timeout=120,
                         cwd=ROOT.parent)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("alpine ") and "topdown-300" in out.stdout


@pytest.mark.slow
def test_the_wheel_installs_only_relief(tmp_path):
    """Build the wheel, install it (without dependencies: they are this interpreter's) into a
    fresh virtual environment, and check what lands at the top of site-packages and that the
    installed command runs from there, not from this checkout."""
    pip = [sys.executable, "-m", "pip"]
    source = tmp_path / "source"  # a copy: building in the checkout would leave build/ and egg-info there
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    for folder in ("relief", *FOLDERS.values()):
        shutil.copytree(ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    subprocess.run([*pip, "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"), str(source)],
                   check=True, timeout=600, cwd=tmp_path)
    (wheel,) = (tmp_path / "dist").glob("relief-*.whl")
    tops = {name.split("/")[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"relief"}
    names = zipfile.ZipFile(wheel).namelist()
    assert "relief/engine/world.py" in names and "relief/assets/presets/default.yaml" in names
    assert "relief/assets/heightmaps/usgs_ned_real1_512.png" in names
    assert not any(n.startswith(("relief/tests", "relief/tools")) for n in names)

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                               capture_output=True, text=True, check=True).stdout.strip())
    assert not site.exists() or not any(site.iterdir())  # a fresh environment
    # The dependencies are this interpreter's: a path line puts its site-packages on the new
    # environment's path (without processing its .pth files, so its editable relief stays out).
    site.mkdir(parents=True, exist_ok=True)
    deps = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "_dependencies.pth").write_text("\n".join(sorted(deps)) + "\n")
    # --target, not --prefix: pip would uninstall this interpreter's own (editable) relief first
    subprocess.run([*pip, "install", "--no-deps", "--no-index", "-q", "--target", str(site), str(wheel)],
                   check=True, timeout=600)
    # (--target puts the `relief` script in site/bin, where an ordinary install puts it in the
    # environment's bin: not a package)
    top = {p.name for p in site.iterdir() if p.name not in ("__pycache__", "bin", "_dependencies.pth")}
    assert {t for t in top if not t.endswith(".dist-info")} == {"relief"}
    out = subprocess.run([str(python), "-m", "relief", "presets"], capture_output=True, text=True, timeout=120,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "default" in out.stdout
    where = subprocess.run([str(python), "-c", "import relief.engine.world as w; print(w.__file__)"],
                           capture_output=True, text=True, timeout=120, cwd=tmp_path, check=True).stdout.strip()
    assert Path(where).is_relative_to(site / "relief" / "engine")  # the installed copy, not this checkout
