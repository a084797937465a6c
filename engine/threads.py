"""Where numba's threads run while frames are drawn: one CPU each; and the workers that run
the raster beside them (:func:`run_on_threads`).

Beside another busy program on a two-core machine, Linux tends to keep both of our threads on
one core (a woken thread goes to its waker's CPU when none is idle) while the other program
has the second core to itself: two threads then do one core's work (issue 16, measured with
``relief bench SOURCE --load 1`` and per-thread ``/proc/self/task/*/schedstat``). Pinning each
of numba's threads to a CPU of its own, as OpenMP's ``OMP_PROC_BIND`` does, means a busy
program shares a core with at most one of them, and the frame's pieces (handed out dynamically,
:func:`relief.engine.jit.chunk_size`) go to whichever thread runs. While they are spread,
:attr:`ThreadPlacement.team` holds each thread's id and CPU, so that a thread done with its
share of the raster or the shadow map can lend its CPU to one that has lost its own
(:func:`relief.engine.jit.end_share`), as :func:`run_on_threads` does for its workers.

The placement is used only around frame loops (the window and ``relief demo`` after their
first frame, the benchmarks) and only when numba's threads are exactly the CPUs this process
may use (one a CPU; with fewer threads than CPUs, pinning would keep a thread off an idle
core). ``RELIEF_SPREAD_THREADS=0`` turns it off.
Processes started while it holds would inherit the pinned thread's CPU, so such a process is
given the whole set back (:meth:`ThreadPlacement.free`). Its one small kernel compiles when the
placement is first used, after the window's first frame (not in the first launch's helper,
whose time every command's first frame waits for).

On a first launch the raster's bands are drawn by this process's own threads (:data:`workers`,
started on first use) rather than by numba's ``prange``: that parallel loop over a kernel taking
some forty arrays takes 3 s to compile on top of the kernel, and its band kernel, drawing a grid
cell's two triangles at once, 3 s more than the one-by-one kernel these threads run, in the
helper the first frame waits for (``relief.systems.raster.kernels.DISPATCH``). Worker k is
pinned with numba's thread k.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from contextlib import contextmanager

import numba
import numpy as np
from numba import prange, types

from relief.engine.jit import TEAM_MASK, TEAM_TID, TEAM_WORDS, chunk_size, new_team, parallel_kernel

ENV = "RELIEF_SPREAD_THREADS"
_gettid = types.ExternalFunction("gettid", types.int32())  # glibc >= 2.30


@parallel_kernel
def _thread_ids_kernel(tids: np.ndarray, sink: np.ndarray, spin: np.int64) -> None:
    """tids[k] = the Linux thread id of numba thread k, for the threads that took a piece
    (``sink[k]``, the spin's result, keeps the spin from being optimised away)."""
    old = chunk_size(1)
    for piece in prange(tids.shape[0] * 8):
        acc = np.float64(piece)
        for i in range(spin):  # long enough that every thread wakes and takes a piece
            acc = acc * np.float64(0.5) + np.float64(i)
        k = numba.get_thread_id()
        if k < tids.shape[0]:
            tids[k] = np.int64(_gettid())
            sink[k] = acc
    chunk_size(old)


def _spreadable() -> tuple[int, ...] | None:
    """The CPUs to spread numba's threads over, or None when the placement should not apply."""
    if os.environ.get(ENV, "1") == "0" or not hasattr(os, "sched_setaffinity"):
        return None
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    n = numba.get_num_threads()
    return cpus if 2 <= n == len(cpus) else None


LENDING_CHECK_S = 0.25


def _runnable_tasks() -> int:
    """The system's runnable tasks now (the fourth field of ``/proc/loadavg``: running/total);
    0 when it cannot be read."""
    try:
        with open("/proc/loadavg") as f:
            return int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return 0


def _running(tid: int) -> bool:
    """Whether thread ``tid`` of this process is running or runnable now."""
    try:
        with open(f"/proc/self/task/{tid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "R"
    except (OSError, IndexError):
        return False


class ThreadPlacement:
    """Pins numba's threads one a CPU (:meth:`spread`) and puts their masks back (:meth:`restore`)."""

    def __init__(self) -> None:
        self.cpus: tuple[int, ...] | None = None  # the whole set, saved before any pinning
        self.tids: list[int] = []
        self.spread_now = False
        # numba's threads for the kernels that lend a waiting thread's CPU to another
        # (relief.engine.jit.end_share): their tids and masks while spread, no tid otherwise
        self.team = new_team()
        self.lending = True
        self._checked = -LENDING_CHECK_S

    def _find_threads(self, n: int) -> list[int] | None:
        tids = np.full(numba.config.NUMBA_NUM_THREADS, -1, np.int64)
        sink = np.zeros(len(tids), np.float64)
        spin = 20_000
        for _ in range(12):
            _thread_ids_kernel(tids, sink, np.int64(spin))
            if (tids[:n] >= 0).all():
                return [int(t) for t in tids[:n]]
            spin *= 2
        return None  # a thread never took a piece: leave the placement alone

    def spread(self) -> bool:
        """Pin numba thread k to the k-th allowed CPU; True when the threads are now spread."""
        if self.spread_now:
            return True
        cpus = _spreadable()  # unpinned now, so this thread's mask is the whole set
        if cpus is None:
            return False
        self.cpus = cpus
        if not self.tids or not all(os.path.exists(f"/proc/self/task/{t}") for t in self.tids):
            try:
                found = self._find_threads(len(cpus))
            except Exception:  # no gettid in this C library: nothing to pin by
                found = None
            if found is None:
                return False
            self.tids = found
        try:
            for tid, cpu in zip(self.tids, cpus, strict=True):
                os.sched_setaffinity(tid, {cpu})
            for k, tid in enumerate(workers.tids, start=1):
                os.sched_setaffinity(tid, {cpus[k % len(cpus)]})
        except OSError:  # a thread has gone, or the mask is refused: back to where we were
            self.restore(force=True)
            return False
        for k, cpu in enumerate(cpus):  # numba thread k's mask (its tid: check_lending)
            at = k * TEAM_WORDS
            mask = np.zeros(16, np.uint64)  # a cpu_set_t
            mask[cpu // 64] = np.uint64(1) << np.uint64(cpu % 64)
            self.team[at + TEAM_MASK:at + TEAM_MASK + 16] = mask.view(np.int64)
        self.spread_now = True
        self._checked = -LENDING_CHECK_S
        self.check_lending()  # writes the tids, or none
        return True

    def adopt(self, tid: int, k: int) -> None:
        """Pin worker ``k`` of :data:`workers` (thread ``tid``), started while the threads are
        spread, as numba's thread k is."""
        if self.spread_now and self.cpus:
            try:
                os.sched_setaffinity(tid, {self.cpus[k % len(self.cpus)]})
            except OSError:
                pass

    def restore(self, force: bool = False) -> None:
        """Give every thread pinned by :meth:`spread` the whole set of CPUs again."""
        if not (self.spread_now or force) or self.cpus is None:
            return
        self.team[TEAM_TID::TEAM_WORDS] = 0  # nothing pinned: nothing to lend
        for tid in (*self.tids, *workers.tids):
            try:
                os.sched_setaffinity(tid, set(self.cpus))
            except OSError:
                pass  # the thread has ended
        self.spread_now = False

    def check_lending(self, now: float | None = None) -> bool:
        """Whether a thread done with its share may lend its CPU (:func:`relief.engine.jit.end_share`),
        looked at again at most every LENDING_CHECK_S: only while other programs keep fewer CPUs
        busy than there are, so that a CPU is left for a lent thread. With a busy program on every
        core, lending moved a thread from one shared core to another: two busy processes beside
        ``relief bench topdown-300``, the two-thread frame 20.4 and 19.3 ms against 17.3 without
        lending. Counts the runnable tasks (``/proc/loadavg``) less this process's numba threads
        that are running; returns the setting in force."""
        now = time.monotonic() if now is None else now
        if not self.spread_now or now - self._checked < LENDING_CHECK_S:
            return self.lending
        self._checked = now
        others = _runnable_tasks() - sum(_running(tid) for tid in self.tids)
        self.lending = others < len(self.cpus or ())
        for k, tid in enumerate(self.tids):
            self.team[k * TEAM_WORDS + TEAM_TID] = tid if self.lending else 0
        return self.lending

    def team_now(self) -> np.ndarray:
        """:attr:`team` for a band pass about to run, lending on or off as :meth:`check_lending`
        finds it now."""
        self.check_lending()
        return self.team

    def lend(self, tids) -> list[int]:
        """Let the threads ``tids`` (pinned by :meth:`spread`) run on this thread's CPU while it
        waits for them (:func:`run_on_threads`), while :meth:`check_lending` allows it; returns
        those lent, for :meth:`take_back`."""
        if not self.spread_now or not self.cpus or not self.check_lending():
            return []
        mine = os.sched_getaffinity(0)
        lent = []
        for tid in tids:
            try:
                os.sched_setaffinity(tid, mine)
                lent.append(tid)
            except OSError:
                pass  # the thread has ended
        return lent

    def take_back(self, lent) -> None:
        """Pin the workers :meth:`lend` lent to their own CPUs again."""
        for tid in lent:
            if tid in workers.tids:
                self.adopt(tid, workers.tids.index(tid) + 1)

    def free(self, pid: int) -> None:
        """Give a process started while the threads were spread the whole set of CPUs."""
        if self.cpus is not None:
            try:
                os.sched_setaffinity(pid, set(self.cpus))
            except OSError:
                pass  # it has ended already


class Workers:
    """Threads of this process that run a kernel beside the calling thread
    (:func:`run_on_threads`): started on first use, kept for the process's life, each waiting
    on its own queue for the next call."""

    def __init__(self) -> None:
        self.inboxes: list[queue.SimpleQueue] = []
        self.tids: list[int] = []  # Linux thread ids, for the placement
        self.lock = threading.Lock()

    def forget(self) -> None:
        """A forked child has none of its parent's threads: start afresh there."""
        self.inboxes, self.tids, self.lock = [], [], threading.Lock()

    def ensure(self, n: int) -> None:
        """At least ``n`` workers."""
        with self.lock:
            while len(self.inboxes) < n:
                inbox: queue.SimpleQueue = queue.SimpleQueue()
                started: queue.SimpleQueue = queue.SimpleQueue()
                thread = threading.Thread(target=_work, args=(inbox, started), daemon=True,
                                          name=f"relief-worker-{len(self.inboxes) + 1}")
                thread.start()
                self.inboxes.append(inbox)
                self.tids.append(started.get())
                placement.adopt(self.tids[-1], len(self.tids))


def _work(inbox: queue.SimpleQueue, started: queue.SimpleQueue) -> None:
    started.put(threading.get_native_id())
    while True:
        fn, args, done = inbox.get()
        try:
            fn(*args)
            done.put(None)
        except BaseException as error:  # handed to the caller, which raises it
            done.put(error)


workers = Workers()
"""The process's workers for :func:`run_on_threads`."""
os.register_at_fork(after_in_child=workers.forget)


def run_on_threads(fn, args: tuple, n: int | None = None) -> None:
    """Run ``fn(*args)`` on ``n`` threads at once (default: numba's thread count), this one and
    ``n - 1`` :data:`workers`, and return when all have; the first error any raised is raised
    here. ``fn`` is a kernel that releases the GIL (``nogil``) and shares its work out among the
    threads running it (:func:`relief.engine.jit.fetch_add`).

    A first launch deals the raster's bands so rather than by a ``prange``: numba's parallel
    loop over a kernel that takes some forty arrays compiles for 3 s on top of the kernel (and
    its band kernel draws cells in pairs, 3 s longer to compile), where these threads compile
    nothing. Later launches use numba's threads, which hold up better
    beside a busy process (no GIL to take between frames' pieces)."""
    n = numba.get_num_threads() if n is None else n
    if n <= 1:
        fn(*args)
        return
    workers.ensure(n - 1)
    done: queue.SimpleQueue = queue.SimpleQueue()
    for inbox in workers.inboxes[: n - 1]:
        inbox.put((fn, args, done))
    error = None
    try:
        fn(*args)
    except BaseException as e:
        error = e
    waiting = n - 1
    lent: list[int] | None = None
    while waiting:  # every worker's end, even through a Ctrl-C: none may still write when this returns
        try:
            try:
                result = done.get_nowait() if lent is None else done.get()
            except queue.Empty:
                # A worker is still at its share. Beside another busy program it may have lost
                # its core while holding a piece, and get it back only at the scheduler's next
                # tick or later (4-8 ms, measured), the frame waiting with this thread's core
                # idle: so it may run on this one meanwhile.
                lent = placement.lend(workers.tids[: n - 1])
                continue
        except BaseException as e:  # KeyboardInterrupt while waiting: raised once all are done
            error = error or e
            continue
        waiting -= 1
        if error is None and result is not None:
            error = result
    if lent:
        placement.take_back(lent)
    if error is not None:
        raise error


placement = ThreadPlacement()
"""The process's one placement (numba's threads are the process's)."""


@contextmanager
def spread_threads():
    """Numba's threads one a CPU while the block runs (see the module's docstring)."""
    spread = placement.spread()
    try:
        yield spread
    finally:
        if spread:
            placement.restore()
