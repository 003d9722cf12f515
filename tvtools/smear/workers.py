"""One worker process for the second direction of a pair's tracking.

Why a process: the tracking of a pair's two directions (a into b, b into a) is independent, but about
half of its CPU time is Python and small-array numpy work that holds the GIL between the parts that
release it (FFTs, Numba kernels), so two threads used 1.4-1.7x the CPU of one for at most 1.1x less wall
time on 2 cores (docs/SMEAR.md, "Parallel work"). A second interpreter has its own GIL.

Why not :mod:`multiprocessing`: its ``spawn`` and ``forkserver`` children import the parent's ``__main__``
script again (a user's script that calls :func:`tvtools.smear.smear` without an ``if __name__ ==
"__main__"`` guard would run twice), and ``fork`` is unsafe once OpenMP threads exist (Numba's threading
layer). So the worker is ``python -m tvtools.smear.workers``, started with :mod:`subprocess`, and requests
and replies are length-prefixed pickles over two pipes of its own (its stdout goes to stderr: nothing it
prints can reach a frame stream on stdout).

One worker per Python process, started on first use and kept (its start-up, an interpreter with numpy,
scipy and the tracking's modules, is paid once); until it has started, :func:`submit` returns None and the
caller tracks both directions itself. The result is the same either way (the tracking is a function of its
inputs). The worker ignores SIGINT (Ctrl-C is the parent's to handle) and exits when the parent closes its
request pipe or exits.
"""

from __future__ import annotations

import atexit
import os
import pickle
import signal
import struct
import subprocess
import sys
import threading

_HEADER = struct.Struct("<Q")
_lock = threading.Lock()
_worker = None


def _write(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    for part in (_HEADER.pack(len(data)), data):  # the header, then the pickle itself (not a copy of both)
        view = memoryview(part)
        while view:
            view = view[os.write(fd, view):]


def _read(fd: int):
    """The next message, or raise EOFError."""
    def exactly(n):
        chunks, left = [], n
        while left:
            b = os.read(fd, min(left, 1 << 22))
            if not b:
                raise EOFError
            chunks.append(b)
            left -= len(b)
        return b"".join(chunks)

    (n,) = _HEADER.unpack(exactly(_HEADER.size))
    return pickle.loads(exactly(n))


class _Worker:
    def __init__(self):
        req_r, self.req = os.pipe()
        self.res, res_w = os.pipe()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self.proc = subprocess.Popen([sys.executable, "-m", "tvtools.smear.workers", str(req_r), str(res_w)],
                                     pass_fds=(req_r, res_w), stdin=subprocess.DEVNULL, stdout=sys.stderr.fileno()
                                     if _has_fileno(sys.stderr) else subprocess.DEVNULL, env=env)
        os.close(req_r)
        os.close(res_w)
        self.started = threading.Event()
        self.alive = True
        self.busy = False
        #: requests sent (for tests: whether the worker was used)
        self.sent = 0
        #: (stream, frame indices) the worker holds
        self.held = (None, set())
        threading.Thread(target=self._wait_ready, daemon=True).start()

    def _wait_ready(self):
        try:
            self.alive = _read(self.res) == "ready"
        except (EOFError, OSError, pickle.UnpicklingError):
            self.alive = False
        self.started.set()

    def close(self):
        self.alive = False
        for fd in (self.req, self.res):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def _has_fileno(f) -> bool:
    try:
        f.fileno()
        return True
    except (AttributeError, OSError, ValueError):
        return False


def _worker_now():
    global _worker
    with _lock:
        if _worker is None:
            try:
                _worker = _Worker()
                atexit.register(_worker.close)
            except (OSError, ValueError, TypeError):  # no subprocess here (pass_fds is POSIX): threads then
                _worker = False
        return _worker or None


class Pending:
    """A request sent to the worker: :meth:`result` waits for its reply."""

    def __init__(self, w: _Worker):
        self.w = w

    def result(self):
        """(dest, evidence, stats) from :func:`tvtools.smear.pairs.track_pair`; re-raises the worker's error;
        EOFError if the worker died."""
        try:
            ok, value = _read(self.w.res)
        except (EOFError, OSError, pickle.UnpicklingError) as e:
            self.w.alive = False
            raise EOFError("the tracking worker process ended") from e
        except BaseException:
            self.w.alive = False  # interrupted (Ctrl-C) mid-reply: the pipe's framing is lost, no more requests
            raise
        finally:
            self.w.busy = False
        if not ok:
            raise value
        return value

    def discard(self) -> None:
        """Wait for the reply and drop it (the caller is unwinding)."""
        try:
            self.result()
        except Exception:  # noqa: BLE001, S110  (the caller's own error is the one to report)
            pass


def submit(setup, a, b, threads: int, stream=None):
    """Send ``track_pair(setup, a, b, Stats(), threads)`` to the worker: a :class:`Pending`, or None while the
    worker is starting, busy or gone (track in this process then). ``stream``: a hashable naming the stream
    the frames (``_Frame``, by their ``index``) and ``setup`` belong to: the worker keeps the last request's
    frames and setup, and what it holds is not sent again (each frame of a stream is sent once)."""
    w = _worker_now()
    with _lock:  # one request at a time (several streams in threads share the worker)
        if w is None or not w.started.is_set() or not w.alive or w.busy:
            return None
        w.busy = True
    held = w.held if stream is not None and w.held[0] == stream else (None, set())
    msg = ("track", stream, None if held[0] is not None else setup,
           [f.index if f.index in held[1] else slim(f) for f in (a, b)], threads)
    try:
        _write(w.req, msg)
    except OSError:
        w.alive = w.busy = False
        return None
    except BaseException:
        w.alive = w.busy = False  # interrupted mid-request: the worker waits for the rest; no more requests
        raise
    w.sent += 1
    w.held = (stream, {a.index, b.index}) if stream is not None else (None, set())
    return Pending(w)


def slim(frame):
    """A copy of a stream frame (``tvtools.smear.api._Frame``) with what tracking reads only (its grayscale,
    labels, blobs and moving pixels; not its colour data, mask, moving image or motions): less to send."""
    import dataclasses

    return dataclasses.replace(frame, data=None, mask=None, fwd=None, bwd=None, _dense={}, _moving=None)


def ready(timeout: float | None = None) -> bool:
    """Start the worker if needed and wait up to ``timeout`` s for it: whether it can take requests."""
    w = _worker_now()
    return w is not None and w.started.wait(timeout) and w.alive


def _serve(req: int, res: int) -> None:
    from .api import Stats
    from .pairs import track_pair

    try:
        _write(res, "ready")
    except OSError:
        return
    stream, setup, frames = None, None, {}
    while True:
        try:
            kind, *args = _read(req)
        except EOFError:
            return
        try:
            if kind != "track":
                raise ValueError(f"unknown request {kind!r}")
            s, new_setup, pair, threads = args
            if new_setup is not None or s != stream:
                stream, setup, frames = s, new_setup, {}
            a, b = (frames[f] if isinstance(f, int) else f for f in pair)
            frames = {a.index: a, b.index: b} if stream is not None else {}
            st = Stats()
            dest, evidence = track_pair(setup, a, b, st, threads)
            reply = (True, (dest, evidence, st))
        except Exception as e:  # noqa: BLE001  (the parent re-raises it)
            reply = (False, e)
        try:
            _write(res, reply)
        except (OSError, pickle.PicklingError):
            return  # the parent is gone (or its error cannot be sent): nothing to answer


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _serve(int(sys.argv[1]), int(sys.argv[2]))
