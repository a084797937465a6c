"""Numba's threads one CPU each while frames are drawn, and everything given back after."""

import os
import subprocess
import sys
import threading

import numba
import pytest

from relief.engine import threads
from relief.engine.threads import ThreadPlacement, spread_threads

needs_cpus = pytest.mark.skipif(threads._spreadable() is None,
                                reason="numba's threads do not fill this machine's CPUs (or RELIEF_SPREAD_THREADS=0)")


def masks(tids):
    return [os.sched_getaffinity(t) for t in tids]


@needs_cpus
def test_spread_pins_each_numba_thread_to_a_cpu_of_its_own_and_restore_gives_them_back():
    cpus = sorted(os.sched_getaffinity(0))
    p = ThreadPlacement()
    assert p.spread()
    assert len(set(p.tids)) == len(cpus) == numba.get_num_threads()
    assert threading.get_native_id() in p.tids  # the main thread draws too
    assert sorted(min(m) for m in masks(p.tids)) == cpus and all(len(m) == 1 for m in masks(p.tids))
    assert p.spread()  # again: nothing changes
    p.restore()
    assert all(m == set(cpus) for m in masks(p.tids))


@needs_cpus
def test_no_placement_when_asked_not_to_or_when_the_threads_do_not_fill_the_cpus(monkeypatch):
    everything = os.sched_getaffinity(0)
    monkeypatch.setenv(threads.ENV, "0")
    assert not ThreadPlacement().spread()
    monkeypatch.delenv(threads.ENV)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)  # as NUMBA_NUM_THREADS=1: one thread, left where the system puts it
        assert not ThreadPlacement().spread()
    finally:
        numba.set_num_threads(before)
    assert os.sched_getaffinity(0) == everything


@needs_cpus
def test_a_process_started_while_spread_gets_every_cpu_back():
    everything = os.sched_getaffinity(0)
    with spread_threads() as spread:
        assert spread and len(os.sched_getaffinity(0)) == 1
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
        try:
            assert len(os.sched_getaffinity(child.pid)) == 1  # inherited from the pinned thread
            threads.placement.free(child.pid)
            assert os.sched_getaffinity(child.pid) == everything
        finally:
            child.kill()
            child.wait()
    assert os.sched_getaffinity(0) == everything


@needs_cpus
def test_the_window_spreads_its_threads_while_it_runs_and_not_after():
    from relief.engine.app import run_window
    from relief.engine.preset import apply_overrides, defaults

    everything = os.sched_getaffinity(0)
    seen = {}

    def on_frame(world, n):
        seen[n] = os.sched_getaffinity(0)

    preset = apply_overrides(defaults(), ["terrain.size=33", "render.width=160", "render.height=120"], "test")
    run_window(preset, max_frames=3, on_frame=on_frame)
    assert len(seen[2]) == 1 and seen[2] < everything
    assert os.sched_getaffinity(0) == everything


def test_a_loop_under_chunk_size_hands_its_pieces_to_whichever_thread_is_free():
    """With ``chunk_size(1)`` a loop's pieces go one at a time to the free thread: while one
    thread is held up by a long piece, the other takes the rest (numba's default would give
    each thread one block of 8 of the 16); the setting is back to numba's default afterwards."""
    import numpy as np
    from numba import njit, prange

    from relief.engine.jit import chunk_size

    if numba.get_num_threads() < 2:
        pytest.skip("one thread")

    @njit(parallel=True)
    def pieces(work, who, sink):
        old = chunk_size(1)
        for p in prange(work.shape[0]):
            acc = 0.0
            for i in range(work[p]):
                acc = acc * 0.5 + i
            who[p] = numba.get_thread_id()
            sink[p] = acc
        chunk_size(old)

    work = np.full(16, 1000, np.int64)
    work[0] = 200_000_000  # about 0.2 s
    who, sink = np.zeros(16, np.int64), np.zeros(16)
    pieces(work, who, sink)
    assert (who == who[0]).sum() < 8  # the thread on the long piece did not keep its half
    assert numba.get_parallel_chunksize() == 0


def test_threads_running_one_kernel_take_every_piece_exactly_once():
    """run_on_threads runs a nogil kernel on n threads at once; fetch_add hands each piece of
    work to exactly one of them (an atomic add: 200 000 pieces, none lost or taken twice)."""
    import numpy as np
    from numba import njit

    from relief.engine.jit import fetch_add
    from relief.engine.threads import run_on_threads

    @njit(nogil=True)
    def take(counts, hits):
        while True:
            k = fetch_add(counts, 0, 1)
            if k >= hits.shape[0]:
                break
            hits[k] += 1

    for n in (1, 2, 3):
        counts, hits = np.zeros(1, np.int64), np.zeros(200_000, np.int64)
        run_on_threads(take, (counts, hits), n)
        assert (hits == 1).all() and counts[0] == hits.shape[0] + n  # each thread's last look found none left


def test_run_on_threads_uses_that_many_threads_and_raises_what_one_raised():
    from relief.engine.threads import run_on_threads, workers

    seen, gate = [], threading.Barrier(3, timeout=30)

    def job(out):
        gate.wait()  # all three at once, or the barrier times out
        out.append(threading.get_native_id())

    run_on_threads(job, (seen,), 3)
    assert len(set(seen)) == 3 and threading.get_native_id() in seen  # this thread and two workers
    assert len(workers.inboxes) >= 2

    def fails(where):
        if threading.get_native_id() != where:
            raise ValueError("a worker failed")

    with pytest.raises(ValueError, match="a worker failed"):
        run_on_threads(fails, (threading.get_native_id(),), 2)
    seen.clear()
    run_on_threads(lambda out: out.append(1), (seen,), 2)  # and the workers still work
    assert seen == [1, 1]


@needs_cpus
def test_spread_pins_the_workers_as_numba_s_threads():
    from relief.engine.threads import run_on_threads, workers

    cpus = sorted(os.sched_getaffinity(0))
    run_on_threads(lambda: None, (), len(cpus))
    p = ThreadPlacement()
    assert p.spread()
    try:
        pinned = masks(workers.tids[: len(cpus) - 1])
        assert all(m == {cpus[k % len(cpus)]} for k, m in enumerate(pinned, start=1))
    finally:
        p.restore()
    assert all(m == set(cpus) for m in masks(workers.tids))


def test_a_forked_child_starts_its_own_workers():
    """A child forked after the workers started has none of their threads: run_on_threads
    there starts new ones instead of waiting on queues nobody reads."""
    from relief.engine.threads import run_on_threads, workers

    run_on_threads(lambda: None, (), 2)
    assert workers.inboxes
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report whether two threads ran, then leave at once
        ok = not workers.inboxes
        seen = []
        run_on_threads(lambda out: out.append(threading.get_native_id()), (seen,), 2)
        os.write(write, b"1" if ok and len(set(seen)) == 2 else b"0")
        os._exit(0)
    os.close(write)
    try:
        assert os.read(read, 1) == b"1"
    finally:
        os.close(read)
        os.waitpid(pid, 0)


@needs_cpus
def test_a_worker_still_at_its_share_when_the_caller_is_done_may_run_on_the_caller_s_cpu(monkeypatch):
    """Beside a busy program a worker can lose its core while it holds a piece: the caller,
    done with its own share, lets it run on its CPU while it waits, and pins it back after;
    not while other programs keep every CPU busy (check_lending)."""
    from relief.engine.threads import placement, run_on_threads, workers

    cpus = sorted(os.sched_getaffinity(0))
    seen = {}

    def job():
        if threading.get_native_id() in workers.tids:
            threading.Event().wait(0.3)  # still at it when the caller is done
            seen["worker"] = os.sched_getaffinity(0)

    run_on_threads(lambda: None, (), len(cpus))
    monkeypatch.setattr(threads, "_runnable_tasks", lambda: 0)  # no other program
    with spread_threads() as spread:
        assert spread
        caller = os.sched_getaffinity(0)
        run_on_threads(job, (), 2)
        assert seen["worker"] == caller == {cpus[0]}  # where the caller is pinned, not its own CPU
        assert masks(workers.tids[:1]) == [{cpus[1]}]  # pinned back
        assert placement.spread_now
    monkeypatch.setattr(threads, "_runnable_tasks", lambda: 100)  # a busy program on every CPU
    with spread_threads() as spread:
        assert spread
        run_on_threads(job, (), 2)
        assert seen["worker"] == {cpus[1]}  # left on its own CPU


def test_workers_done_before_the_caller_are_left_where_they_are(monkeypatch):
    from relief.engine.threads import placement, run_on_threads, workers

    lent = []
    monkeypatch.setattr(placement, "lend", lambda tids: lent.append(list(tids)) or list(tids))
    monkeypatch.setattr(placement, "take_back", lambda tids: lent.append(("back", list(tids))))

    def job(slow):
        if (threading.get_native_id() in workers.tids) == slow:
            threading.Event().wait(0.3)

    run_on_threads(job, (False,), 2)  # the caller is the slow one: nobody to wait for
    assert lent == []
    run_on_threads(job, (True,), 2)  # the worker is: lent while the caller waits, then taken back
    assert lent == [workers.tids[:1], ("back", workers.tids[:1])]


def test_every_band_is_drawn_once_whoever_claims_it_and_each_thread_starts_on_its_own_run():
    import numpy as np
    from numba import njit

    from relief.engine.jit import CLAIMS_HEAD, claim_slot, reset_claims, try_band

    @njit
    def slot_of(claims):
        return claim_slot(claims)

    @njit
    def attempt(claims, slot, n_bands, j):
        return try_band(claims, slot, n_bands, j)

    rng = np.random.default_rng(5)
    for n_slots in (1, 2, 3, 4):
        for n_bands in (0, 1, 2, 3, 7, 8, 13):
            for _ in range(20):
                claims = np.full(CLAIMS_HEAD + n_bands, 7, np.int64)
                reset_claims(claims, n_slots)
                slots = [slot_of(claims) for _ in range(n_slots)]
                assert sorted(slots) == list(range(n_slots))
                tried = [0] * n_slots
                drawn = [[] for _ in range(n_slots)]
                while any(t < n_bands for t in tried):  # the threads' steps in a random interleaving
                    s = int(rng.choice([s for s in range(n_slots) if tried[s] < n_bands]))
                    band = attempt(claims, s, n_bands, tried[s])
                    tried[s] += 1
                    if band >= 0:
                        drawn[s].append(int(band))
                assert sorted(b for d in drawn for b in d) == list(range(n_bands))
            for s in range(n_slots):  # alone, slot s takes its own run front to back, then the others' from their backs
                claims = np.zeros(CLAIMS_HEAD + n_bands, np.int64)
                reset_claims(claims, n_slots)
                runs = [list(range(o * n_bands // n_slots, (o + 1) * n_bands // n_slots)) for o in range(n_slots)]
                want = runs[s] + [b for m in range(1, n_slots) for b in reversed(runs[(s + m) % n_slots])]
                assert [int(attempt(claims, s, n_bands, j)) for j in range(n_bands)] == want
                assert [int(attempt(claims, s, n_bands, j)) for j in range(n_bands)] == [-1] * n_bands  # all taken


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_a_thread_done_with_its_share_lends_its_cpu_to_one_off_its_core_and_takes_it_back():
    """end_share: a thread still at its share whose CPU clock stands still (here: asleep) is
    allowed on the waiting thread's CPU until it ends its share, then pinned back."""
    import numpy as np
    from numba import njit

    from relief.engine.jit import LEND_WINDOW_NS, TEAM_BEGUN, TEAM_ENDED, TEAM_MASK, TEAM_TID, TEAM_WORDS, end_share

    @njit(nogil=True)
    def finish(team):
        end_share(team, 0, 2)

    cpu_a, cpu_b = sorted(os.sched_getaffinity(0))[:2]
    team = np.zeros(2 * TEAM_WORDS, np.int64)
    finish(np.zeros_like(team))  # compiled (no thread pinned: nothing to wait for)
    ready, finished, seen = threading.Event(), threading.Event(), {}

    def off_its_core():
        team[TEAM_WORDS + TEAM_TID] = threading.get_native_id()
        os.sched_setaffinity(0, {cpu_b})
        ready.set()
        threading.Event().wait(max(0.2, 100 * LEND_WINDOW_NS / 1e9))  # at its share, not running
        seen["while waited for"] = os.sched_getaffinity(0)
        team[TEAM_WORDS + TEAM_ENDED] += 1
        finished.wait(10)
        seen["after"] = os.sched_getaffinity(0)

    for k, cpu in ((0, cpu_a), (1, cpu_b)):
        team[k * TEAM_WORDS + TEAM_MASK + cpu // 64] = 1 << (cpu % 64)
    team[TEAM_TID] = threading.get_native_id()
    team[TEAM_BEGUN] = 1  # thread 0 (this one) began its share, ended by finish
    team[TEAM_WORDS + TEAM_BEGUN] = 1  # thread 1 began its share
    other = threading.Thread(target=off_its_core)
    other.start()
    ready.wait(10)
    finish(team)
    finished.set()
    other.join()
    assert seen["while waited for"] == {cpu_a}  # lent this thread's CPU
    assert seen["after"] == {cpu_b}  # and pinned back once its share ended
    assert team[TEAM_ENDED] == 1


def test_threads_lend_their_cpu_only_while_a_cpu_is_left_for_it(monkeypatch):
    """With another busy program on every CPU, lending moves a thread from one shared core to
    another (slower: measured): the placement turns it off, from /proc/loadavg's runnable count
    less this process's running threads, looked at again every LENDING_CHECK_S."""
    from relief.engine.jit import TEAM_TID, TEAM_WORDS

    p = ThreadPlacement()
    p.spread_now, p.cpus, p.tids = True, (0, 1), [101, 102]
    for k, tid in enumerate(p.tids):
        p.team[k * TEAM_WORDS + TEAM_TID] = tid
    runnable = {"n": 3}
    monkeypatch.setattr(threads, "_runnable_tasks", lambda: runnable["n"])
    monkeypatch.setattr(threads, "_running", lambda tid: True)  # both of ours running: 3 - 2 = one other program
    assert p.check_lending(now=100.0)
    assert [p.team[k * TEAM_WORDS + TEAM_TID] for k in range(2)] == [101, 102]
    runnable["n"] = 4  # two other programs on two CPUs
    assert p.check_lending(now=100.0 + threads.LENDING_CHECK_S / 2)  # not looked at again yet
    assert not p.check_lending(now=100.0 + threads.LENDING_CHECK_S)
    assert [p.team[k * TEAM_WORDS + TEAM_TID] for k in range(2)] == [0, 0]  # end_share lends nothing
    runnable["n"] = 2
    assert p.check_lending(now=100.0 + 2 * threads.LENDING_CHECK_S)
    assert [p.team[k * TEAM_WORDS + TEAM_TID] for k in range(2)] == [101, 102]


@pytest.mark.skipif(not os.path.exists("/proc/loadavg"), reason="no /proc")
def test_the_runnable_counts_read_this_thread_as_running():
    assert threads._running(threading.get_native_id())
    assert threads._runnable_tasks() >= 1  # this one
    assert not threads._running(2**22 + 12345)  # no such thread
