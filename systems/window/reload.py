"""Live preset reload: when the preset file being explored changes on disk, apply it.

An edit that does not load (a YAML slip, a bad value, a missing heightmap) changes nothing: the
last good scene stays, and the error is shown in the window until the next good edit.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from relief.engine.errors import ReliefError
from relief.engine.preset import apply_overrides, load_preset_file
from relief.engine.scene import apply_preset
from relief.engine.world import World

CHECK_EVERY_S = 0.5


@dataclass
class PresetWatch:
    """The ``preset_watch`` resource: which file to follow and what became of the last edit."""

    path: Path
    overrides: list[str] = field(default_factory=list)
    stamp: tuple[int, int] | None = None  # (mtime_ns, size) of the version last looked at
    next_check: float = 0.0
    error: str | None = None  # why the latest edit was refused; None once a good one loads
    reloads: int = 0

    def __post_init__(self) -> None:
        self.stamp = self._stamp()

    def _stamp(self) -> tuple[int, int] | None:
        try:
            st = os.stat(self.path)
        except OSError:
            return None
        return st.st_mtime_ns, st.st_size


def preset_reload_system(world: World) -> None:
    """Every CHECK_EVERY_S, reload the watched preset if its file changed."""
    watch: PresetWatch = world.resource("preset_watch")
    now = time.monotonic()
    if now < watch.next_check:
        return
    watch.next_check = now + CHECK_EVERY_S
    stamp = watch._stamp()
    if stamp is None or stamp == watch.stamp:
        return  # unchanged, or in the middle of being saved (missing for an instant)
    watch.stamp = stamp
    try:
        preset = load_preset_file(watch.path)
        if watch.overrides:
            preset = apply_overrides(preset, watch.overrides, str(watch.path))
        apply_preset(world, preset, previous=world.resource("preset"))
    except ReliefError as exc:
        watch.error = str(exc)
        return
    watch.error = None
    watch.reloads += 1
