"""Progress for long headless work (demos, erosion, world builds): tqdm's bar on a terminal, a
plain line now and then elsewhere."""

from __future__ import annotations

import sys
import time


class Progress:
    """A progress bar on stderr on a terminal (tqdm: it fits the terminal's width, smooths the
    rate and the time left, and cleans up after itself); elsewhere (a log, a pipe) a plain line
    every ``LOG_EVERY_S`` seconds of long work, so that it never looks stalled, where a bar's
    carriage returns would pile up in the file."""

    LOG_EVERY_S = 10.0
    MIN_INTERVAL_S = 0.1  # the bar redraws at most this often

    def __init__(self, total: int, label: str, stream=None, unit: str = "frames") -> None:
        self.total = total
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self.logged = self.start
        self._bar = None
        if self.enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit=f" {unit}", file=self.stream, dynamic_ncols=True,
                             mininterval=self.MIN_INTERVAL_S, leave=True,
                             bar_format="{desc} {bar} {n_fmt}/{total_fmt} {rate_noinv_fmt}, {remaining} left")

    def update(self, done: int) -> None:
        if self._bar is not None:
            self._bar.update(done - self._bar.n)
            return
        now = time.perf_counter()
        if now - self.logged >= self.LOG_EVERY_S and done < self.total:
            rate = done / max(now - self.start, 1e-9)
            left = f", {format_seconds((self.total - done) / rate)} left" if 0 < done < self.total else ""
            self.logged = now
            self.stream.write(f"{self.label}: {done}/{self.total} {self.unit}, {rate:.1f} {self.unit}/s{left}\n")
            self.stream.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def format_seconds(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``2 h 07 min``: a duration for people."""
    seconds = max(0, int(round(seconds)))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"
