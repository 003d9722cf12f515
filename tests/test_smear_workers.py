"""tv-smear's worker process (tvtools/smear/workers.py): the second direction of a pair tracked in a second
interpreter gives the same output as one process, whatever happens to the worker; its message framing; what
it must never do (run a user's unguarded script again, write to stdout, die of Ctrl-C)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tvtools.smear import Smearer, SmearParams, workers


@pytest.fixture(scope="module")
def scene():
    """Two textured puppets of the stopmotion scene, translating and turning: blobs in every frame."""
    from tvtools.scenes import get_scene

    sc = get_scene("stopmotion", width=160, height=120, fps=24, color=True, motion="mixed", step=8, puppets=2)
    stills = np.stack([sc.still(k) for k in range(6)]).astype(np.float32)
    from tvtools.smear.background import estimate_plate

    return stills, estimate_plate(stills, "mode", value_range=1.0)


def run(stills, plate, **kw):
    sm = Smearer(plate, SmearParams(shutter=0.5 / 24, value_range=1.0, **kw))
    outs = [o for k in range(len(stills)) for o, _ in sm.push(stills[k], k / 24)] + [o for o, _ in sm.finish()]
    return np.stack(outs), sm.stats


@pytest.fixture
def own_worker(monkeypatch):
    """A fresh worker for this test only (the module's shared one is left as it was)."""
    w = workers._Worker()
    monkeypatch.setattr(workers, "_worker", w)
    assert w.started.wait(120) and w.alive
    yield w
    w.close()


def test_worker_output_equals_one_process(scene, own_worker):
    """threads=2: the backward direction in the worker, the forward one here; the output, and every count,
    equal the single-threaded run's and the two-thread run's in one process, bit for bit."""
    stills, plate = scene
    one, st1 = run(stills, plate, threads=1)
    thread, _ = run(stills, plate, threads=2, parallel="thread")
    sent = own_worker.sent
    proc, st2 = run(stills, plate, threads=2)
    assert own_worker.sent - sent == len(stills) - 1  # every pair's backward direction went to the worker
    assert st1.blobs > 4 and st1.matched > 0
    np.testing.assert_array_equal(proc, one)
    np.testing.assert_array_equal(thread, one)
    for k in ("blobs", "matched", "verified", "static_blobs", "rejected", "masked_searches", "inconsistent"):
        assert getattr(st2, k) == getattr(st1, k), k
    assert sorted(st2.scores) == sorted(st1.scores)


def test_each_frame_is_sent_once(scene, own_worker, monkeypatch):
    """The worker keeps the last request's frames: from the second pair on, the frame both pairs share goes
    by its index, not its pixels (and the setup once per stream)."""
    stills, plate = scene
    msgs = []
    real = workers._write

    def spy(fd, obj):
        if fd == own_worker.req:
            msgs.append(obj)
        real(fd, obj)

    monkeypatch.setattr(workers, "_write", spy)
    run(stills, plate, threads=2)
    assert len(msgs) == len(stills) - 1
    assert msgs[0][2] is not None and all(m[2] is None for m in msgs[1:])
    for k, (_, _, _, (a, b), _) in enumerate(msgs):
        assert not isinstance(a, int) and a.index == k + 1 and a.data is None  # the new frame, slimmed
        assert isinstance(b, int) == (k > 0) and (b if k else b.index) == k


def test_a_dead_worker_is_replaced_by_this_process(scene, own_worker, monkeypatch):
    """The worker killed during a pair (its request sent, no reply) and then found dead at the next pair: the
    stream goes on in this process, with the same output."""
    stills, plate = scene
    one, _ = run(stills, plate, threads=1)
    real = workers.submit
    calls = []

    def submit_then_kill(*args):
        fut = real(*args)
        calls.append(fut is not None)
        if len(calls) == 3:
            own_worker.proc.kill()
            own_worker.proc.wait()
        return fut

    monkeypatch.setattr(workers, "submit", submit_then_kill)
    out, _ = run(stills, plate, threads=2)
    assert calls == [True, True, True, False, False]
    assert not own_worker.alive
    np.testing.assert_array_equal(out, one)


def test_worker_errors_reach_the_caller(own_worker):
    """An error in the worker is raised here, with its type and message, and the worker serves the next
    request."""
    own_worker.busy = True
    workers._write(own_worker.req, ("nonsense", None))
    with pytest.raises(ValueError, match="unknown request 'nonsense'"):
        workers.Pending(own_worker).result()
    own_worker.busy = True
    workers._write(own_worker.req, ("track", None, None, [None, None], 1))  # frames that are not frames
    with pytest.raises(AttributeError):
        workers.Pending(own_worker).result()
    assert own_worker.alive and not own_worker.busy and own_worker.proc.poll() is None


def test_worker_ignores_ctrl_c_and_exits_with_its_parent(own_worker):
    """SIGINT to the worker (Ctrl-C reaches the whole process group) changes nothing; closing the request
    pipe (the parent exiting) ends it with status 0."""
    os.kill(own_worker.proc.pid, signal.SIGINT)
    time.sleep(0.5)
    assert own_worker.proc.poll() is None
    own_worker.close()
    assert own_worker.proc.returncode == 0


@settings(max_examples=30, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.binary(max_size=64)
                    | st.text(max_size=16), lambda c: st.lists(c, max_size=4) | st.tuples(c, c), max_leaves=20),
       st.integers(0, 3))
def test_framing_round_trip(obj, big):
    """Any picklable message, followed by a payload larger than a pipe's buffer, comes out as it went in,
    in order; a closed pipe reads as EOFError."""
    r, w = os.pipe()
    blob = np.arange(big * 300_000, dtype=np.float32)
    t = threading.Thread(target=lambda: (workers._write(w, obj), workers._write(w, blob), os.close(w)))
    t.start()
    try:
        assert workers._read(r) == obj
        np.testing.assert_array_equal(workers._read(r), blob)
        with pytest.raises(EOFError):
            workers._read(r)
    finally:
        t.join()
        os.close(r)


def test_an_unguarded_script_runs_once_and_stdout_stays_clean(tmp_path):
    """A user's script without an ``if __name__ == "__main__"`` guard that smears with the worker runs once
    (the worker does not import it again, as multiprocessing's spawn and forkserver would), and nothing but
    the script's own line reaches stdout."""
    script = tmp_path / "user_script.py"
    script.write_text(textwrap.dedent("""
        import numpy as np
        from tvtools.smear import smear, workers
        print("ran", flush=True)
        assert workers.ready(120)
        fr = np.full((5, 32, 48), 0.2, np.float32)
        for k in range(5):
            fr[k, 10:20, 4 + 6 * k : 14 + 6 * k] = 0.8
        out = smear(fr, np.arange(5.0), 0.5, background=np.full((32, 48), 0.2, np.float32), threads=2)
        assert workers._worker.sent >= 3, workers._worker.sent
        print("done", out.shape, flush=True)
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, env=env,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["ran", "done (5, 32, 48)"]


def test_without_a_worker_process_the_threads_do_it(scene, monkeypatch):
    """Where no worker can be started (no subprocess, or it dies on start), every pair is tracked in this
    process: the same output."""
    stills, plate = scene
    one, _ = run(stills, plate, threads=1)

    def no_subprocess():
        raise OSError("no processes here")

    monkeypatch.setattr(workers, "_worker", None)
    monkeypatch.setattr(workers, "_Worker", no_subprocess)
    out, _ = run(stills, plate, threads=2)
    assert workers._worker is False and not workers.ready(0)
    np.testing.assert_array_equal(out, one)
