"""The house decorators for numba kernels.

Kernels take arrays and scalars only, with explicit dtypes (float32 geometry and depth, int32
indices, uint8 pixels), and are cached on disk so that a second launch does not recompile.
No ``fastmath``: the depth buffer is cleared to +inf and NaN checks must keep working.
"""

from __future__ import annotations

import numba

kernel = numba.njit(cache=True, nogil=True)
"""Decorator for a serial kernel."""

parallel_kernel = numba.njit(cache=True, nogil=True, parallel=True)
"""Decorator for a kernel with ``numba.prange`` loops. Every prange iteration must write
memory no other iteration writes."""

inline_kernel = numba.njit(cache=True, nogil=True, inline="always")
"""Decorator for small helpers that must be inlined into their caller (triangle setup)."""


def num_threads() -> int:
    return int(numba.get_num_threads())


def cache_is_warm(dispatcher) -> bool | None:
    """Whether ``dispatcher`` (a cached kernel) has an on-disk cache index, i.e. whether this
    launch will load compiled code rather than compile it; None when numba does not say (the
    check reads numba internals, so it may stop answering in a later numba)."""
    import os

    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:
        return None
