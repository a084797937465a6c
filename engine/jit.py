"""The house decorators for numba kernels.

Kernels take arrays and scalars only, with explicit dtypes (float32 geometry and depth, int32
indices, uint8 pixels), and are cached on disk so that a second launch does not recompile.
No ``fastmath``: the depth buffer is cleared to +inf and NaN checks must keep working.
"""

from __future__ import annotations

import numba
from numba import types

kernel = numba.njit(cache=True, nogil=True)
"""Decorator for a serial kernel."""

parallel_kernel = numba.njit(cache=True, nogil=True, parallel=True)
"""Decorator for a kernel with ``numba.prange`` loops. Every prange iteration must write
memory no other iteration writes."""

inline_kernel = numba.njit(cache=True, nogil=True, inline="always")
"""Decorator for small helpers that must be inlined into their caller (triangle setup)."""


chunk_size = types.ExternalFunction("set_parallel_chunksize", types.uintp(types.uintp))
"""``old = chunk_size(n)`` inside a kernel, just before a ``prange`` over pieces of work (bands,
spans), makes that loop hand its iterations out ``n`` at a time to whichever thread is free,
instead of one equal block per thread; ``chunk_size(old)`` after it puts the setting back.

numba splits a prange into exactly one block per thread unless told otherwise, so a thread
whose core is shared with another program holds the whole loop up (issue 16: two threads were
no faster than one beside a busy process). The pieces must be coarse (a few hundred at most):
each is one task. This is numba's own ``set_parallel_chunksize``, declared by its C symbol so
that the kernels calling it stay cacheable (numba's Python binding is a ctypes pointer, which
is not)."""


def num_threads() -> int:
    return int(numba.get_num_threads())


BANDS_PER_THREAD = 4
"""A pass split into bands of rows (the raster, the shadow map) makes this many a thread, handed
out by :data:`chunk_size`: a thread that loses its core for a while leaves its other bands to
the threads that run (measured in issue 16: with one band a thread, two threads beside one busy
process were no faster than one)."""


def bands() -> int:
    """How many bands a banded pass splits its rows into."""
    return max(1, num_threads()) * BANDS_PER_THREAD


def cache_is_warm(dispatcher) -> bool | None:
    """Whether ``dispatcher`` (a cached kernel) has an on-disk cache index, i.e. whether this
    launch will load compiled code rather than compile it; None when numba does not say (the
    check reads numba internals, so it may stop answering in a later numba)."""
    import os

    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:
        return None
