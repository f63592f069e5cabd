"""The extension's batch threads (``pyext.c.j2``, section "threads"): a batch cut into
chunks that the calling thread and a pool of persistent workers take from an atomic
counter.

Whatever the thread count, the results are the same to the bit and an error names the
first failing sample in order; the pool follows ``set_batch_threads``, survives a fork
(the child has none of the parent's workers) and is stopped at interpreter exit.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sdt_sym import load_dynamics
from sdt_sym.codegen.lanes import LANES

from helpers import needs_cc

pytestmark = [needs_cc, pytest.mark.cc]

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sdt():
    d = load_dynamics("sdt", backend="c")
    before = d.batch_threads()
    yield d
    d.set_batch_threads(before)


def _states(sdt, count: int, seed: int):
    rng = np.random.default_rng(seed)
    q, qd = rng.uniform(-2, 2, (count, 4)), rng.uniform(-2, 2, (count, 4))
    tau = 1e3 * rng.uniform(-1, 1, (count, 4))
    return q, qd, tau


def _split_size(sdt, key: str, threads: int, extra: int) -> int:
    """A batch that ``threads`` threads split (each gets at least the function's share), plus ``extra``."""
    return threads * sdt.extension.BATCH_THREAD_SAMPLES[key] + extra


def test_results_are_the_same_bits_for_1_2_3_and_7_threads_at_odd_sizes(sdt):
    """Forward dynamics and the mass matrix over batches that 7 threads split, of sizes that
    are no multiple of the lane width (and one just past the split's threshold), each
    against the one-thread call of the same rows and, at sampled rows, the one-sample
    call (the scalar function: the lane kernels' results lie within 1e-15 of it, and a
    row's bits do not depend on the thread count)."""
    key = "forward_dynamics"
    sizes = [_split_size(sdt, key, 7, 2 * LANES + 5), _split_size(sdt, key, 2, 1)]
    assert all(s % LANES for s in sizes)
    for count in sizes:
        q, qd, tau = _states(sdt, count, count)
        runs = {}
        for threads in (1, 2, 3, 7):
            sdt.set_batch_threads(threads)
            runs[threads] = (sdt.forward_dynamics(q, qd, tau), sdt.mass_matrix(q))
        sdt.set_batch_threads(1)
        for threads in (2, 3, 7):
            for a, b in zip(runs[1], runs[threads]):
                np.testing.assert_array_equal(a, b, err_msg=f"{threads} threads, {count} samples")
        for s in (0, count // 3, count - 1):
            np.testing.assert_allclose(runs[7][0][s], sdt.forward_dynamics(q[s], qd[s], tau[s]), rtol=1e-12,
                                       atol=1e-12 * np.abs(runs[7][0]).max())


@pytest.mark.parametrize("threads", [2, 3, 7])
def test_an_error_names_the_first_failing_sample_in_order(sdt, threads):
    """Inputs that are not finite at several samples in different chunks (the first one
    early, in the calling thread's first chunk, or late, past the batch's middle, and
    others after it, in chunks the workers take): the error names the first in sample
    order, whichever thread met which first, and an input of a later sample that comes
    earlier in the argument order (q before qd) does not take its place."""
    key = "forward_dynamics"
    count = _split_size(sdt, key, threads, 3 * LANES + 1)
    q, qd, tau = _states(sdt, count, 11)
    sdt.set_batch_threads(threads)
    for first, later in ((5, (count // 2, count - 2)), (count // 2 + 9, (count // 2 + 4000, count - 1))):
        qq, qqd = q.copy(), qd.copy()
        qqd[first, 1] = np.nan
        for s in later:
            qq[s, 0] = np.inf
        for _ in range(5):           # the workers' timing differs from call to call
            with pytest.raises(ValueError, match=rf"^sdt\.forward_dynamics: qd\[{first}, 1\] is not finite \(nan\)$"):
                sdt.forward_dynamics(qq, qqd, tau)
    # after the failed calls the pool still splits a good batch, with the one-thread call's bits
    got = sdt.forward_dynamics(q, qd, tau)
    sdt.set_batch_threads(1)
    np.testing.assert_array_equal(got, sdt.forward_dynamics(q, qd, tau))


def _threads() -> int:
    return len(os.listdir("/proc/self/task"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="counts the process's threads in /proc")
def test_set_batch_threads_after_a_call_stops_and_restarts_the_workers(sdt):
    """Threaded calls between changes of the count (up, down, to one, back to the
    default): each returns the previous count, the results stay the same bits, and the
    process has the pool's workers it should (counted in /proc/self/task): none before the
    first split batch and after a change to one thread, threads - 1 once a batch that
    many threads split ran, the extra ones gone when the count drops."""
    key = "inverse_dynamics"
    count = _split_size(sdt, key, 4, 77)
    rng = np.random.default_rng(4)
    q, qd, qdd = (rng.uniform(-1, 1, (count, 4)) for _ in range(3))
    sdt.set_batch_threads(1)
    base = _threads()                      # the pool is empty at one thread
    ref = sdt.inverse_dynamics(q, qd, qdd)
    assert _threads() == base
    previous = 1
    default = len(os.sched_getaffinity(0))
    workers = 0
    for threads in (2, 4, 3, 1, None, 2, 2):
        assert sdt.set_batch_threads(threads) == previous
        previous = sdt.batch_threads()
        assert previous == (threads if threads is not None else default)
        if previous < workers + 1:
            workers = 0                    # stopped; rebuilt at the next split batch
        assert _threads() == base + workers, (threads, workers)
        for _ in range(3):
            np.testing.assert_array_equal(sdt.inverse_dynamics(q, qd, qdd), ref)
        workers = max(workers, min(previous, 4) - 1)
        assert _threads() == base + workers, (threads, workers)


def test_concurrent_callers_share_the_pool_and_get_their_own_results(sdt):
    """Four Python threads run threaded batches at once (the GIL is released): one holds
    the pool, the others run on their own threads; every result is the one-thread one."""
    key = "inverse_dynamics"
    count = _split_size(sdt, key, 2, 5)
    rng = np.random.default_rng(8)
    data = [tuple(rng.uniform(-1, 1, (count, 4)) for _ in range(3)) for _ in range(4)]
    sdt.set_batch_threads(1)
    refs = [sdt.inverse_dynamics(*a) for a in data]
    sdt.set_batch_threads(2)
    bad = []

    def run(k):
        for _ in range(15):
            if not np.array_equal(sdt.inverse_dynamics(*data[k]), refs[k]):
                bad.append(k)

    ts = [threading.Thread(target=run, args=(k,)) for k in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(60)
    assert not any(t.is_alive() for t in ts) and bad == []


def _wait(pid: int, seconds: float) -> int:
    """The child's exit status, or kill it and fail past ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        time.sleep(0.01)
    os.kill(pid, 9)
    os.waitpid(pid, 0)
    pytest.fail(f"the child {pid} did not finish in {seconds} s (waiting for workers it does not have?)")


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork")
def test_a_fork_after_a_threaded_call_and_during_one_gets_a_working_pool(sdt):
    """After threaded calls (the workers exist in the parent) and while another thread
    runs them (the pool is held at the fork), a child runs threaded batches of its own:
    they end, with the parent's results to the bit; the parent's pool still works."""
    key = "inverse_dynamics"
    count = _split_size(sdt, key, 2, 9)
    rng = np.random.default_rng(6)
    q, qd, qdd = (rng.uniform(-1, 1, (count, 4)) for _ in range(3))
    sdt.set_batch_threads(2)
    ref = sdt.inverse_dynamics(q, qd, qdd)
    stop = threading.Event()

    def busy():
        while not stop.is_set():
            sdt.inverse_dynamics(q, qd, qdd)

    for during in (False, True):
        other = threading.Thread(target=busy) if during else None
        if other:
            other.start()
            time.sleep(0.02)
        try:
            pid = os.fork()
            if pid == 0:                                    # the child: no pytest from here on
                code = 1
                try:
                    ok = all(np.array_equal(sdt.inverse_dynamics(q, qd, qdd), ref) for _ in range(5))
                    code = 0 if ok and sdt.batch_threads() == 2 else 1
                finally:
                    os._exit(code)
            assert _wait(pid, 30) == 0, f"child (forked {'during' if during else 'after'} a threaded call)"
        finally:
            stop.set()
            if other:
                other.join(30)
            stop.clear()
    np.testing.assert_array_equal(sdt.inverse_dynamics(q, qd, qdd), ref)


def test_the_interpreter_exits_with_the_workers_running():
    """A process that ran threaded batches (and one whose daemon thread is inside one at
    exit) exits with status 0, promptly: the workers are stopped, not waited for forever."""
    code = f"""
import sys, threading, numpy as np
sys.path.insert(0, {str(ROOT)!r})
from sdt_sym import load_dynamics
d = load_dynamics("sdt", backend="c")
d.set_batch_threads(2)
q = np.random.default_rng(1).uniform(-1, 1, (4 * d.extension.BATCH_THREAD_SAMPLES["inverse_dynamics"], 4))
r = d.inverse_dynamics(q, q, q)
if sys.argv[1] == "daemon":
    threading.Thread(target=lambda: [d.inverse_dynamics(q, q, q) for _ in iter(int, 1)], daemon=True).start()
print("ok", r.shape[0])
"""
    for mode in ("plain", "daemon"):
        t0 = time.monotonic()
        out = subprocess.run([sys.executable, "-c", code, mode], capture_output=True, text=True, timeout=60,
                             cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert out.returncode == 0, (mode, out.stderr[-2000:])
        assert out.stdout.split()[0] == "ok", mode
        assert time.monotonic() - t0 < 30, mode


def _allowed(tid: str) -> set[int]:
    """The processors a thread of this process may run on, from /proc (Cpus_allowed_list)."""
    for line in Path(f"/proc/self/task/{tid}/status").read_text().splitlines():
        if line.startswith("Cpus_allowed_list:"):
            cpus = set()
            for part in line.split(":", 1)[1].strip().split(","):
                lo, _, hi = part.partition("-")
                cpus.update(range(int(lo), int(hi or lo) + 1))
            return cpus
    raise AssertionError("no Cpus_allowed_list")


@pytest.mark.skipif(not os.path.isdir("/proc/self/task") or len(os.sched_getaffinity(0)) < 2,
                    reason="reads thread affinities in /proc, needs two processors")
def test_the_worker_is_kept_off_the_callers_processor(sdt):
    """After a split batch the pool's worker may run on every processor the caller may
    except one of them (the caller's at that batch), so a worker woken from sleep does not
    take turns with the caller on its processor."""
    key = "inverse_dynamics"
    count = _split_size(sdt, key, 2, 3)
    q = np.random.default_rng(12).uniform(-1, 1, (count, 4))
    sdt.set_batch_threads(1)
    before = set(os.listdir("/proc/self/task"))
    sdt.set_batch_threads(2)
    sdt.inverse_dynamics(q, q, q)
    new = set(os.listdir("/proc/self/task")) - before
    assert len(new) == 1
    caller = os.sched_getaffinity(0)
    worker = _allowed(new.pop())
    assert worker < caller and len(caller - worker) == 1, (worker, caller)


def test_the_casadi_fallback_names_the_same_first_failing_sample(sdt):
    """The fallback (no compiled extension) names the same element as the extension: the
    first element not finite of the first sample that has one, not the first in the
    argument order."""
    cs = load_dynamics("sdt", backend="casadi")
    rng = np.random.default_rng(13)
    q, qd, tau = (rng.uniform(-1, 1, (30, 4)) for _ in range(3))
    q[20, 0], qd[7, 3], qd[7, 1], tau[25, 2] = np.inf, -np.inf, np.nan, np.nan
    for d in (sdt, cs):
        with pytest.raises(ValueError, match=r"^sdt\.forward_dynamics: qd\[7, 1\] is not finite \(nan\)$"):
            d.forward_dynamics(q, qd, tau)
        with pytest.raises(ValueError, match=r"^sdt\.forward_dynamics: q\[0\] is not finite \(inf\)$"):
            d.forward_dynamics(q[20], qd[7], tau[25])
