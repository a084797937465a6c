"""The house decorators for numba kernels.

Kernels take arrays and scalars only, with explicit dtypes (float32 geometry and depth, int32
indices, uint8 pixels), and are cached on disk so that a second launch does not recompile —
keyed by their own file and every relief module it imports (:mod:`relief.engine.kernel_cache`),
so that a helper inlined from another file is never stale. No ``fastmath``: the depth buffer is cleared to +inf and NaN checks must keep working.
"""

from __future__ import annotations

import sys

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from relief.engine.kernel_cache import install as _follow_imports

_follow_imports()  # before any kernel is made, this module's own included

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


CLAIMS_HEAD = 2
"""A band dealer's ``claims`` (1-D int64, :func:`reset_claims`): [0] the slots taken so far,
[1] the threads that share the pass, then one flag a band."""


def reset_claims(claims, threads: int) -> None:
    """Make ``claims`` (at least ``CLAIMS_HEAD`` + bands long) ready for a pass by ``threads``
    threads (:func:`claim_slot`, :func:`try_band`)."""
    claims[:] = 0
    claims[1] = max(1, threads)


@inline_kernel
def claim_slot(claims):
    """This thread's slot in a pass dealt by :func:`try_band`: 0 for the first to arrive, 1 for
    the next..."""
    return fetch_add(claims, 0, 1) % claims[1]


@inline_kernel
def try_band(claims, slot, n_bands, j):
    """The band that slot ``slot`` tries ``j``-th (0 <= j < n_bands), if it is the first to
    claim it; -1 if another thread has. Calling this for j = 0, 1, ..., n_bands - 1 draws every
    band once, whoever runs: slot k first takes the bands of its own run (the k-th of as many
    equal runs as there are slots) front to back, then each other slot's run from its back, so
    that a thread draws neighbouring bands (they share chunks, and their vertices in cache: a
    thread taking every other band made the raster 4% slower) and takes over the last bands of
    a thread that has lost its core."""
    n_slots = claims[1]
    band = np.int64(-1)
    k = np.int64(j)
    for m in range(n_slots):
        o = (slot + m) % n_slots
        lo = o * n_bands // n_slots
        hi = (o + 1) * n_bands // n_slots
        if k < hi - lo:
            band = lo + k if m == 0 else hi - 1 - k
            break
        k -= hi - lo
    if band < 0 or fetch_add(claims, CLAIMS_HEAD + band, 1) != 0:
        return np.int64(-1)
    return band


# The team of numba threads sharing a pass dealt by try_band (:func:`begin_share`,
# :func:`end_share`): each thread's words in a flat int64 array, indexed by numba's thread id.
TEAM_TID = 0  # its Linux thread id, 0 when the threads are not pinned (nothing to lend)
TEAM_BEGUN = 1  # shares it has begun, and ended, in this pass (reset before each)
TEAM_ENDED = 2
TEAM_MASK = 3  # its CPU mask (a cpu_set_t, 16 words), as relief.engine.threads pins it
TEAM_CLOCK = 19  # scratch for a struct timespec
TEAM_WORDS = 21
LEND_WINDOW_NS = 100_000  # how long a thread watches another's CPU clock before lending its CPU
_sched_setaffinity = types.ExternalFunction("sched_setaffinity", types.int32(types.int32, types.uintp, types.uintp))
_sched_yield = types.ExternalFunction("sched_yield", types.int32())
_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.uintp))
_CLOCK_MONOTONIC = 1


def new_team() -> np.ndarray:
    """A team array for numba's threads (:func:`begin_share`), none pinned."""
    return np.zeros(numba.config.NUMBA_NUM_THREADS * TEAM_WORDS, np.int64)


@inline_kernel
def _clock_ns(team, me, clock):
    """``clock``'s reading in ns (CLOCK_MONOTONIC, or another thread's CPU clock), read into
    thread ``me``'s scratch words."""
    at = me * TEAM_WORDS + TEAM_CLOCK
    _clock_gettime(np.int32(clock), team.ctypes.data + np.uint64(8 * at))
    return fetch_add(team, at, 0) * np.int64(1_000_000_000) + fetch_add(team, at + 1, 0)


@inline_kernel
def _thread_clock(tid):
    """The clock id of thread ``tid``'s CPU time (Linux: ``MAKE_THREAD_CPUCLOCK(tid, CPUCLOCK_SCHED)``)."""
    return (~np.int64(tid) << 3) | 6


@inline_kernel
def begin_share(team):
    """Inside a ``prange`` over a pass's shares (one a thread, :func:`try_band`): mark this
    thread at its share; returns its numba thread id, for :func:`end_share`."""
    me = numba.get_thread_id()
    fetch_add(team, me * TEAM_WORDS + TEAM_BEGUN, 1)
    return me


@uncounted_kernel
def end_share(team, me, n_threads):
    """This thread's share is drawn: wait here for the others still at theirs, and lend this
    thread's CPU to one that is not running (pinned by relief.engine.threads: its tid in
    ``team``), pinning it back once it is done.

    Beside another busy program a thread can lose its core while it holds the pass's last
    band, and get it back only at the scheduler's next tick or later (4-8 ms, measured), the
    pass waiting for it with this thread's core idle: two threads were then no faster than one
    (issue 16). A thread whose CPU clock advanced less than half the wall time over
    LEND_WINDOW_NS is waiting for its core: it is allowed on this thread's CPU only, which this
    thread then yields to it. One that runs is left where it is (moving it would cost its
    cache), and this thread does not yield while it watches: on a core it shares with a busy
    program, a yield gave that program the core for a whole turn (2-3 ms, measured).

    A kernel of its own: inlined into the raster's band kernel it made that compile 2-4 s
    longer. Its callers' cached code holds a copy of it; their cache follows this file too
    (:mod:`relief.engine.kernel_cache`), so a change here compiles them again."""
    fetch_add(team, me * TEAM_WORDS + TEAM_ENDED, 1)
    mine = me * TEAM_WORDS
    if team[mine + TEAM_TID] <= 0:
        return
    for k in range(n_threads):
        theirs = k * TEAM_WORDS
        if k == me or team[theirs + TEAM_TID] <= 0:
            continue
        lent = False
        while fetch_add(team, theirs + TEAM_BEGUN, 0) > fetch_add(team, theirs + TEAM_ENDED, 0):
            if lent:
                _sched_yield()
                continue
            clock = _thread_clock(team[theirs + TEAM_TID])
            cpu0 = _clock_ns(team, me, clock)
            wall0 = _clock_ns(team, me, _CLOCK_MONOTONIC)
            wall = np.int64(0)
            while wall < LEND_WINDOW_NS and fetch_add(team, theirs + TEAM_BEGUN, 0) > fetch_add(team, theirs + TEAM_ENDED, 0):
                wall = _clock_ns(team, me, _CLOCK_MONOTONIC) - wall0  # no yield: the core may be shared
            if wall >= LEND_WINDOW_NS and 2 * (_clock_ns(team, me, clock) - cpu0) < wall:
                _sched_setaffinity(np.int32(team[theirs + TEAM_TID]), np.uint64(128),
                                   team.ctypes.data + np.uint64(8 * (mine + TEAM_MASK)))
                lent = True
        if lent:  # back to its own CPU
            _sched_setaffinity(np.int32(team[theirs + TEAM_TID]), np.uint64(128),
                               team.ctypes.data + np.uint64(8 * (theirs + TEAM_MASK)))


if not sys.platform.startswith("linux"):  # no sched_setaffinity to link: nothing is pinned there

    @uncounted_kernel
    def end_share(team, me, n_threads):  # noqa: F811
        fetch_add(team, me * TEAM_WORDS + TEAM_ENDED, 1)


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
    while a kernel in another file compiles; that kernel's cache follows this file too
    (:mod:`relief.engine.kernel_cache`)."""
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
"""A pass split into bands of rows (the raster, the shadow map) makes this many a thread, dealt by
:func:`try_band`: a thread that loses its core for a while leaves its other bands to the threads
that run (measured in issue 16: with one band a thread, two threads beside one busy process were
no faster than one), and the one band it holds is finished on another's CPU
(:func:`end_share`)."""


def bands() -> int:
    """How many bands a banded pass splits its rows into."""
    return max(1, num_threads()) * BANDS_PER_THREAD


def cache_is_warm(dispatcher) -> bool | None:
    """Whether ``dispatcher`` (a cached kernel) has a fresh on-disk cache index — one written
    for its source and its imports as they are now (:mod:`relief.engine.kernel_cache`) — i.e.
    whether this launch will load compiled code rather than compile it; None when numba does
    not say (the check reads numba internals, so it may stop answering in a later numba)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except AttributeError:
        return None
