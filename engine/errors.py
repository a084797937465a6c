"""Errors a user can cause. The command line prints them as one line and exits with status 2."""

from __future__ import annotations


class ReliefError(Exception):
    """A mistake in what the user gave us: a file, a preset value, an option."""


class PresetError(ReliefError):
    """A preset value that is missing, of the wrong type, out of range or unknown.

    ``source`` is the file (or ``--set``), ``key`` the dotted key path (``camera.fov_y``).
    """

    def __init__(self, source: str, key: str, expected: str, got: object) -> None:
        self.source = source
        self.key = key
        self.expected = expected
        self.got = got
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: expected {expected}, got {_show(got)}")


def _show(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
