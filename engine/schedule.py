"""A fixed list of named stages, each a list of plain ``system(world)`` functions.

Every system run advances the world's tick and is timed into the ``frame_stats`` resource.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .world import World

STAGES: tuple[str, ...] = (
    "input",
    "update",
    "generation",
    "shadow",
    "shading",
    "raster",
    "present",
)

System = Callable[[World], None]


@dataclass
class FrameStats:
    """Milliseconds each system took in the last frame, and the whole frame's time."""

    frame: int = 0
    frame_ms: float = 0.0  # the last whole frame's (set when its run ends)
    started: float = 0.0  # time.perf_counter() when this frame's run began
    systems_ms: dict[str, float] = field(default_factory=dict)
    counters: dict[str, int] = field(default_factory=dict)  # what systems report (triangles …)


def system_name(system: System) -> str:
    return getattr(system, "system_name", None) or system.__name__.removesuffix("_system")


class Schedule:
    def __init__(self) -> None:
        self._stages: dict[str, list[System]] = {name: [] for name in STAGES}
        self._last_run: dict[System, int] = {}

    def add(self, stage: str, system: System) -> Schedule:
        if stage not in self._stages:
            raise KeyError(f"unknown stage {stage!r}; stages are {', '.join(STAGES)}")
        self._stages[stage].append(system)
        return self

    @property
    def systems(self) -> list[System]:
        return [s for stage in STAGES for s in self._stages[stage]]

    def run(self, world: World) -> FrameStats:
        """Run every stage once, in order (one tick of the app)."""
        stats: FrameStats = world.resource("frame_stats")
        start = stats.started = time.perf_counter()
        for system in self.systems:
            world.tick += 1
            world.last_run = self._last_run.get(system, 0)
            t0 = time.perf_counter()
            system(world)
            stats.systems_ms[system_name(system)] = (time.perf_counter() - t0) * 1e3
            self._last_run[system] = world.tick
        world.last_run = world.tick
        stats.frame_ms = (time.perf_counter() - start) * 1e3
        stats.frame += 1
        return stats
