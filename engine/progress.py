"""A one-line progress bar for long headless work (demos, erosion)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on stderr on a terminal; elsewhere (a log, a pipe) a plain line
    every ``LOG_EVERY_S`` seconds of long work, so that it never looks stalled."""

    LOG_EVERY_S = 10.0

    def __init__(self, total: int, label: str, stream=None, unit: str = "frames") -> None:
        self.total = total
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self.logged = self.start

    def update(self, done: int) -> None:
        now = time.perf_counter()
        rate = done / max(now - self.start, 1e-9)
        left = f", {format_seconds((self.total - done) / rate)} left" if 0 < done < self.total else ""
        if not self.enabled:
            if now - self.logged >= self.LOG_EVERY_S and done < self.total:
                self.logged = now
                self.stream.write(f"{self.label}: {done}/{self.total} {self.unit}, {rate:.1f} {self.unit}/s{left}\n")
                self.stream.flush()
            return
        width = 30
        filled = int(width * done / self.total)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} "
                          f"{rate:5.1f} {self.unit}/s{left}  ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def format_seconds(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``2 h 07 min``: a duration for people."""
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"
