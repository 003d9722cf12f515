"""Thread placement: which CPUs a streaming tool's reading thread and its
worker may run on (Linux ``sched_setaffinity``; elsewhere nothing is pinned).

Why a tool pins at all (docs/PREFILTER.md, "Placement"): a tool that reads
frames from a pipe alternates with its producer, strictly, because the
kernel's pipe lock serialises the producer's copy in and the reader's copy
out, and each wakes the other with a *sync* wakeup, which the scheduler
answers by running the wakee on the waker's CPU. Left to itself the
scheduler also puts the producer or the reader on the CPU where the
tool's compute worker runs whenever that CPU is idle for a moment; the
worker then waits for its CPU while the pipe waits for the worker's
neighbour. With the reading thread on one CPU and the worker on the others,
the producer follows the reader (its sync wakeups) and the worker has its
CPUs to itself.

Only this process's own threads are ever pinned, the reading thread to the
CPU it was on, and only for as long as it pays (:class:`Placement`: pinned
threads cannot move to an idle CPU, which costs more than it saves where the
CPUs are oversubscribed).
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Iterable


def allowed_cpus() -> frozenset[int] | None:
    """The CPUs this thread may run on, or None where the OS has no affinity API."""
    try:
        return frozenset(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None


def current_cpu() -> int | None:
    """The CPU this thread is running on now (glibc's ``sched_getcpu``), or None where unknown."""
    try:
        cpu = ctypes.CDLL(None, use_errno=True).sched_getcpu()
    except (AttributeError, OSError):
        return None
    return cpu if cpu >= 0 else None


def reader_worker_split(worker_threads: int) -> tuple[int, frozenset[int]] | None:
    """``(reader CPU, worker CPUs)``: the CPU the calling thread runs on now for the reading thread, the
    other allowed CPUs for the worker (and the OpenMP threads it starts, which inherit its mask). None, and
    nothing should be pinned, where fewer than two CPUs are allowed, where the worker's ``worker_threads``
    kernel threads want every allowed CPU (pinning would take one from them), or where the OS cannot say."""
    cpus = allowed_cpus()
    if cpus is None or len(cpus) < 2 or worker_threads >= len(cpus):
        return None
    cpu = current_cpu()
    if cpu not in cpus:
        cpu = min(cpus)
    return cpu, cpus - {cpu}


def thread_schedstat(tid: int) -> tuple[int, int] | None:
    """``(ns on a CPU, ns runnable but waiting for one)`` of this process's thread ``tid`` so far (Linux
    /proc/self/task/TID/schedstat), or None where unknown."""
    try:
        with open(f"/proc/self/task/{tid}/schedstat") as f:
            run_ns, wait_ns, _ = f.read().split()
        return int(run_ns), int(wait_ns)
    except (OSError, ValueError):
        return None


class Placement:
    """The reading thread pinned to one CPU and a worker thread to the others, for as long as it pays.

    Pinned, a thread cannot move to an idle CPU: where the CPUs are oversubscribed (two pipelines at once
    on two cores, another busy program) that costs more than it saves. :meth:`check`, called by the reading
    thread as often as it likes, measures how long the worker was runnable but waiting for a CPU (its
    schedstat) against how long it ran, over windows of ``window`` seconds; after ``patience`` windows in a
    row above ``max_wait`` every thread of the process gets the CPUs it started with back. Measured at
    1 MPixel, 500 -> 60 Hz on two cores (docs/PREFILTER.md, "Placement"): one pipeline, the worker waited
    4-7 % of its run time pinned (11-20 % unpinned); two pipelines at once, 90-100 %."""

    def __init__(self, reader_cpu: int, worker_cpus: frozenset[int], allowed: frozenset[int], *,
                 window: float = 0.25, max_wait: float = 0.5, patience: int = 2):
        self.reader_cpu, self.worker_cpus, self.allowed = reader_cpu, worker_cpus, allowed
        self.window, self.max_wait, self.patience = window, max_wait, patience
        self.active = True
        self.released_after: float | None = None  # seconds from the first check, when released
        self.wait_share: float | None = None  # the worker's wait / run over the last window
        self._t0: float | None = None
        self._last: tuple[float, int, int] | None = None
        self._over = 0

    @classmethod
    def start(cls, worker_threads: int, **kw) -> Placement | None:
        """Pin the calling (reading) thread and return the placement; None where
        :func:`reader_worker_split` says it cannot pay or the OS refuses."""
        allowed = allowed_cpus()
        split = reader_worker_split(worker_threads)
        if allowed is None or split is None or not pin_this_thread({split[0]}):
            return None
        return cls(split[0], split[1], allowed, **kw)

    def check(self, worker_tid: int | None, now: float) -> None:
        """One look at the worker (``now``: time.perf_counter()); releases the pins when it keeps waiting."""
        if not self.active or worker_tid is None:
            return
        if self._last is not None and now - self._last[0] < self.window:
            return
        st = thread_schedstat(worker_tid)
        if st is None:
            return
        if self._t0 is None:
            self._t0 = now
        if self._last is not None:
            run, wait = st[0] - self._last[1], st[1] - self._last[2]
            if run > 0:
                self.wait_share = wait / run
                self._over = self._over + 1 if self.wait_share > self.max_wait else 0
                if self._over >= self.patience:
                    self.release()
                    self.released_after = now - self._t0
                    return
        self._last = (now, st[0], st[1])

    def release(self) -> None:
        """Every thread of this process back on the CPUs the process started with."""
        self.active = False
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:
            tids = [0]
        for tid in tids:
            try:
                os.sched_setaffinity(tid, self.allowed)
            except OSError:  # a thread that ended meanwhile
                pass


def pin_this_thread(cpus: Iterable[int]) -> bool:
    """Confine the calling thread (only it: Linux applies ``sched_setaffinity(0)`` per thread) to ``cpus``.
    Returns whether it took effect."""
    try:
        os.sched_setaffinity(0, set(cpus))
    except (AttributeError, OSError, ValueError):
        return False
    return True


def is_live_source(path: str) -> bool:
    """Whether the input ``path`` ("-" for stdin) is a pipe, FIFO or socket: a producer process the reading
    thread alternates with, where the placement pays (a regular file or a device: False)."""
    import stat

    try:
        mode = os.fstat(0).st_mode if path == "-" else os.stat(path).st_mode
    except (OSError, ValueError):
        return False
    return stat.S_ISFIFO(mode) or stat.S_ISSOCK(mode)


def cpu_list(cpus: Iterable[int]) -> str:
    """``cpus`` as Linux writes a CPU list (``Cpus_allowed_list`` in /proc: "0", "1-3,6")."""
    out: list[tuple[int, int]] = []
    for c in sorted(set(cpus)):
        if out and out[-1][1] == c - 1:
            out[-1] = (out[-1][0], c)
        else:
            out.append((c, c))
    return ",".join(f"{a}" if a == b else f"{a}-{b}" for a, b in out)
