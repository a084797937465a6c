"""The house decorators for numba kernels.

Kernels take arrays and scalars only, with explicit dtypes (float32 geometry and depth, int32
indices, uint8 pixels), and are cached on disk so that a second launch does not recompile.
No ``fastmath``: the depth buffer is cleared to +inf and NaN checks must keep working.
"""

from __future__ import annotations

import numba
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

kernel = numba.njit(cache=True, nogil=True)
"""Decorator for a serial kernel."""

parallel_kernel = numba.njit(cache=True, nogil=True, parallel=True)
"""Decorator for a kernel with ``numba.prange`` loops. Every prange iteration must write
memory no other iteration writes."""

inline_kernel = numba.njit(cache=True, nogil=True, inline="always")
"""Decorator for small helpers that must be inlined into their caller (triangle setup)."""

uncounted_kernel = numba.njit(cache=True, nogil=True, _nrt=False)
"""Decorator for a serial kernel that allocates nothing, compiled without numba's reference
counting. A serial kernel counts every array it passes into an inlined helper, atomically, at
each call; a parallel loop's body does not. The raster's band kernel, compiled plainly, spent
half its time there (topdown-300's raster on one thread: 113 ms against 41 ms without).

The house pattern for a parallel kernel with a big loop body: the ``prange`` loop calls one of
these per piece (a band, a span of vertices, a row). numba's passes over a parallel loop's body
cost about as much again as compiling the body, and a first launch waits for every kernel it
calls: measured from an empty cache, the raster kernel 50–54 s → 36–37 s, the noise 9.3 →
6.7 s, the shading's, the haze's, the sky's and the vertex stage's kernels 0.4–0.9 s each,
the frame as fast as before."""

vector_kernel = numba.njit(cache=True, nogil=True, _nrt=False, error_model="numpy")
"""Decorator for an :data:`uncounted_kernel` whose loops should vectorise: float division as
IEEE's (inf or NaN), without numba's test for a zero divisor, which is an exit from every loop
holding a division and keeps LLVM's vectoriser out of it. Only for kernels whose divisors
cannot be zero, or that drop the quotients of those that can (the raster's pair fill computes
the depth of every pixel of a cell's box and keeps the covered ones':
``relief.systems.raster.kernels._draw_band_pairs``). (Loops that vectorise also index from 0,
or from a view's start: numba tests an index from ``range(start, end)`` for being negative,
another obstacle.)"""


# numba's own C entry points, declared by symbol (its Python bindings are ctypes pointers, which
# make a kernel uncacheable) with the very types its parallel-loop lowering declares them with,
# since a kernel's module holds one declaration of each.
_get_chunks = types.ExternalFunction("get_parallel_chunksize", types.uintp())
_threads_now = types.ExternalFunction("get_num_threads", types.intp())


@intrinsic
def _set_chunks(typingctx, n):
    """numba's ``set_parallel_chunksize(n)``, which returns nothing (an ExternalFunction of
    void cannot be called: its result would have to be stored)."""

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [context.get_value_type(types.uintp)])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "set_parallel_chunksize")
        builder.call(fn, [context.cast(builder, args[0], signature.args[0], types.uintp)])
        return context.get_dummy_value()

    return types.none(n), codegen


@intrinsic
def fetch_add(typingctx, counts, i, n):
    """``old = fetch_add(counts, i, n)``: add ``n`` to ``counts[i]`` (a 1-D int64 array) as one
    atomic step and return what it held, so that threads running one kernel side by side (see
    :func:`relief.engine.threads.run_on_threads`) can hand out pieces of work among themselves."""
    if not (isinstance(counts, types.Array) and counts.dtype == types.int64 and counts.ndim == 1
            and isinstance(i, types.Integer) and isinstance(n, types.Integer)):
        return None

    def codegen(context, builder, signature, args):
        array_type = signature.args[0]
        array = context.make_array(array_type)(context, builder, args[0])
        index = context.cast(builder, args[1], signature.args[1], types.intp)
        ptr = cgutils.get_item_pointer(context, builder, array_type, array, [index], wraparound=False)
        step = context.cast(builder, args[2], signature.args[2], types.int64)
        return builder.atomic_rmw("add", ptr, step, "seq_cst")

    return types.int64(counts, i, n), codegen


class _WholeStore(ir.StoreInstr):
    """``store volatile``: see :func:`store_whole`."""

    def descr(self, buf):
        value, ptr = self.operands
        buf.append(f"store volatile {value.type} {value.get_reference()}, {ptr.type} {ptr.get_reference()}, "
                   f"align {self.align}\n")


def store_whole(builder, value, ptr, align):
    """In an intrinsic's code generation: store the vector ``value`` at ``ptr``, all of it.

    A store of ``select(mask, x, load ptr)`` to ``ptr`` — an intrinsic that rewrites some
    elements of a row and writes the others back — is turned by LLVM's x86 back end into a
    masked store (``vmaskmovps``), which on this project's AMD machines cost the shadow pass
    more than the select saves (the pass 0.861x with a plain store, one process, alternating).
    A volatile store is stored as it is. (llvmlite's IR builder has no volatile flag.) This runs
    while a kernel in another file compiles, and numba's disk cache is keyed by that kernel's
    file: after changing it, clear the cache (as after editing ``relief.systems.raster.primitives``)."""
    store = _WholeStore(builder.block, value, ptr)
    store.align = align
    builder._insert(store)
    return store


@inline_kernel
def chunk_size(n):
    """``old = chunk_size(n)`` inside a kernel, just before a ``prange`` over pieces of work
    (bands, spans, rows), makes that loop hand its iterations out ``n`` at a time to whichever
    thread is free, instead of one equal block per thread; ``chunk_size(old)`` after it puts the
    setting back.

    numba splits a prange into exactly one block per thread unless told otherwise, so a thread
    whose core is shared with another program holds the whole loop up (issue 16: two threads
    were no faster than one beside a busy process). The pieces must be coarse (a few hundred at
    most): each is one task."""
    old = _get_chunks()
    _set_chunks(n)
    return old


ROW_PIECES_PER_THREAD = 16


@inline_kernel
def row_chunk(rows):
    """The :func:`chunk_size` for a prange over ``rows`` rows: about 16 pieces a thread, so that a
    thread that loses its core leaves its other rows to the others."""
    return max(1, rows // (ROW_PIECES_PER_THREAD * max(1, _threads_now())))


def num_threads() -> int:
    return int(numba.get_num_threads())


BANDS_PER_THREAD = 4
"""A pass split into bands of rows (the raster, the shadow map) makes this many a thread, handed
out by :func:`chunk_size`: a thread that loses its core for a while leaves its other bands to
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
