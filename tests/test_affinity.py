"""Thread placement (tvtools.affinity) and where tv-prefilter's threads run,
checked against what the kernel itself reports (/proc's Cpus_allowed_list and
sched_getaffinity of the very thread)."""

from __future__ import annotations

import os
import pathlib
import re
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tvtools import affinity
from tvtools.frames import Frame, FrameMeta, StreamHeader, open_reader, open_writer

HAVE_AFFINITY = hasattr(os, "sched_getaffinity")
CPUS = frozenset(os.sched_getaffinity(0)) if HAVE_AFFINITY else frozenset()
needs_two = pytest.mark.skipif(len(CPUS) < 2, reason="needs at least two CPUs this process may run on")


def in_thread(fn):
    """``fn()`` in a fresh thread (affinity is per thread: the test's own thread keeps its mask)."""
    out = {}

    def body():
        try:
            out["value"] = fn()
        except BaseException as e:  # pragma: no cover - re-raised below
            out["error"] = e

    t = threading.Thread(target=body)
    t.start()
    t.join()
    if "error" in out:
        raise out["error"]
    return out["value"]


def parse_linux_list(text: str) -> set[int]:
    """A Linux CPU list ("0-2,5") as a set, the way the kernel documents the format (cpuset(7))."""
    out: set[int] = set()
    for part in text.strip().split(","):
        a, _, b = part.partition("-")
        out.update(range(int(a), int(b or a) + 1))
    return out


@given(st.sets(st.integers(0, 200), min_size=1))
def test_cpu_list_round_trips_the_linux_format(cpus):
    text = affinity.cpu_list(cpus)
    assert parse_linux_list(text) == cpus
    # ranges are maximal: no two parts touch
    parts = [parse_linux_list(p) for p in text.split(",")]
    assert all(max(a) + 1 < min(b) for a, b in zip(parts, parts[1:], strict=False))


@pytest.mark.skipif(not pathlib.Path("/proc/self/status").exists(), reason="no /proc")
def test_cpu_list_matches_the_kernels_own_text():
    status = pathlib.Path("/proc/thread-self/status").read_text()
    want = re.search(r"Cpus_allowed_list:\s*(\S+)", status).group(1)
    assert affinity.cpu_list(os.sched_getaffinity(0)) == want


@pytest.mark.skipif(not HAVE_AFFINITY, reason="no sched_getaffinity here")
def test_split_and_pin():
    c = min(CPUS)

    def confined():
        assert affinity.pin_this_thread({c})
        return affinity.allowed_cpus(), affinity.current_cpu(), affinity.reader_worker_split(1)

    allowed, now, split = in_thread(confined)
    assert allowed == {c} and now == c  # running where it was confined
    assert split is None  # one CPU: nothing to split
    assert os.sched_getaffinity(0) == CPUS  # the test's own thread untouched
    if len(CPUS) >= 2:
        reader, worker = in_thread(lambda: affinity.reader_worker_split(1))
        assert reader in CPUS and worker == CPUS - {reader}
        assert in_thread(lambda: affinity.reader_worker_split(len(CPUS))) is None  # kernels want every CPU
    assert not in_thread(lambda: affinity.pin_this_thread(set()))  # an empty mask is refused, not raised


def test_live_sources(tmp_path):
    f = tmp_path / "x.tvf"
    f.write_bytes(b"x")
    assert not affinity.is_live_source(str(f))
    assert not affinity.is_live_source(str(tmp_path / "missing"))
    r, w = os.pipe()
    a, b = socket.socketpair()
    try:
        assert affinity.is_live_source(f"/dev/fd/{r}")
        assert affinity.is_live_source(f"/dev/fd/{a.fileno()}")
    finally:
        os.close(r), os.close(w), a.close(), b.close()


@needs_two
def test_prefilter_worker_runs_where_it_was_put():
    from tvtools.frames.errors import UserError
    from tvtools.prefilter import Prefilter

    hd = StreamHeader(width=64, height=16, dtype="uint8", fps=500.0)
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (16, 64), dtype=np.uint8) for _ in range(60)]
    cpu = max(CPUS)
    seen, got = [], []

    def sink(fr):  # runs in the worker thread
        seen.append(frozenset(os.sched_getaffinity(0)))
        got.append(fr.data.copy())

    pf = Prefilter(hd, 60.0, "mitchell", asynchronous=True, sink=sink, worker_cpus=[cpu])
    for i, x in enumerate(frames):
        pf.push(x, FrameMeta.regular(i, 500.0))
    pf.finish()
    assert got and set(seen) == {frozenset({cpu})} and pf.worker_cpus == {cpu}
    ref = Prefilter(hd, 60.0, "mitchell", engine="numpy")
    want = [o.data for i, x in enumerate(frames) for o in ref.push(x, FrameMeta.regular(i, 500.0))]
    want += [o.data for o in ref.finish()]
    assert len(want) == len(got)
    for a, b in zip(got, want, strict=True):
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1  # float32 kernel against the float64 reference
    with pytest.raises(UserError):
        Prefilter(hd, 60.0, "mitchell", asynchronous=True, worker_cpus=[])


@needs_two
def test_placement_lets_go_when_the_worker_waits_for_its_cpu():
    """A worker thread pinned to one CPU beside a busy process pinned to the same CPU waits for it about as long
    as it runs (the OS's own schedstat): the placement gives every thread the CPUs they started with back."""
    import hashlib

    cpu = max(CPUS)
    stop = threading.Event()
    tid = []

    def worker():  # hashing a large buffer releases the GIL: the thread competes for the CPU, not for the GIL
        tid.append(threading.get_native_id())
        affinity.pin_this_thread({cpu})
        buf = bytes(1 << 20)
        while not stop.is_set():
            hashlib.sha256(buf).digest()

    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        os.sched_setaffinity(hog.pid, {cpu})
        t = threading.Thread(target=worker)
        t.start()
        while not tid:
            time.sleep(0.01)
        placement = affinity.Placement(min(CPUS - {cpu}), frozenset({cpu}), CPUS, window=0.1, patience=2)
        deadline = time.monotonic() + 20
        while placement.active and time.monotonic() < deadline:
            placement.check(tid[0], time.perf_counter())
            time.sleep(0.02)
        assert not placement.active and placement.released_after is not None, placement.wait_share
        assert placement.wait_share > 0.5
        assert os.sched_getaffinity(tid[0]) == CPUS  # the worker may move again
    finally:
        stop.set()
        hog.kill()
        hog.wait()
    t.join()


def _allowed_by_thread(pid: int) -> dict[int, set[int]]:
    out = {}
    for task in pathlib.Path(f"/proc/{pid}/task").iterdir():
        try:
            text = (task / "status").read_text()
        except OSError:
            continue
        out[int(task.name)] = parse_linux_list(re.search(r"Cpus_allowed_list:\s*(\S+)", text).group(1))
    return out


@needs_two
@pytest.mark.parametrize("pin", ["auto", "no"])
def test_cli_places_its_threads_on_a_pipe(tv, pin):
    """From a pipe, ``--pin auto`` keeps the reading (main) thread on one CPU and the worker on the others, as
    /proc reports them while it runs; ``--pin no`` leaves every thread on every CPU."""
    hd = StreamHeader(width=64, height=16, dtype="uint8", fps=500.0)
    p = subprocess.Popen([tv("tv-prefilter"), "--rate", "60", "--kernel", "mitchell", "--pin", pin, "--threads",
                          "1"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        with open_writer(f"/dev/fd/{p.stdin.fileno()}", hd, format="tvf") as w, \
                open_reader(f"/dev/fd/{p.stdout.fileno()}", format="tvf") as r:
            for i in range(60):  # several outputs
                w.write(Frame(np.full((16, 64), i, np.uint8), FrameMeta.regular(i, 500.0)))
            assert r.read() is not None  # the worker wrote it: it has started, and placed itself first
            masks = _allowed_by_thread(p.pid)  # while the tool waits for more input
            w.close()
            p.stdin.close()
            rest = sum(1 for _ in r)
        err = p.stderr.read().decode()
        assert p.wait(timeout=60) == 0 and rest >= 1, err
    finally:
        p.kill()
    main = masks.pop(p.pid)
    if pin == "no":
        assert main == CPUS and all(m == CPUS for m in masks.values()), (main, masks)
        assert "reading thread on CPU" not in err
        return
    assert len(main) == 1, main
    (reader,) = main
    assert CPUS - {reader} in masks.values(), masks
    m = re.search(r"reading thread on CPU (\d+), worker on CPU (\S+)", err)
    assert m and int(m.group(1)) == reader and parse_linux_list(m.group(2)) == CPUS - {reader}, err


@needs_two
def test_cli_file_input_is_not_pinned_by_default(tv, tmp_path):
    src = tmp_path / "in.tvf"
    hd = StreamHeader(width=64, height=16, dtype="uint8", fps=500.0)
    with open_writer(str(src), hd) as w:
        for i in range(60):
            w.write(Frame(np.full((16, 64), i, np.uint8), FrameMeta.regular(i, 500.0)))
    for pin, placed in (("auto", False), ("yes", True)):
        r = subprocess.run([tv("tv-prefilter"), "-i", str(src), "--rate", "60", "--pin", pin, "--threads", "1",
                            "-o", str(tmp_path / "o.tvf")], capture_output=True, timeout=240)
        assert r.returncode == 0, r.stderr
        assert ("reading thread on CPU" in r.stderr.decode()) == placed, r.stderr


def test_help_mentions_pin(tv):
    r = subprocess.run([tv("tv-prefilter"), "--help"], capture_output=True, text=True, timeout=60)
    assert "--pin" in r.stdout


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-v"]))
