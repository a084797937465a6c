"""Relief: terrain generation and exploration with its own CPU renderer.

The distribution installs this one import package. Its subpackages come from the repository's
top-level folders (see pyproject.toml): ``relief.engine`` (engine/: the core, and above the
systems the app and the commands), ``relief.systems`` (systems/) and ``relief.assets``
(assets/: built-in presets and heightmaps). ``python -m relief`` runs the command line.
"""

__version__ = "0.1.0"
