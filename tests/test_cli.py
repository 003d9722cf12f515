"""Shared CLI behaviour of tv-info and tv-convert, run as real processes:
exit codes, one-line errors, broken pipes, Ctrl-C, bounded memory on long
streams."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer, read_all

PRODUCER = """
import sys, time, numpy as np
from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer
n, h, w, delay = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
frame = (np.arange(h * w) % 251).astype(np.uint8).reshape(h, w)
with open_writer("-", StreamHeader.for_array(frame, fps=500.0)) as out:
    for i in range(n):
        frame[0, 0] = i % 256
        out.write(Frame(frame, FrameMeta.regular(i, 500.0, 1.9e-3)))
        if delay:
            time.sleep(delay)
"""

CONSUMER = """
import sys
from tvtools.frames import open_reader
n = 0
with open_reader("-") as r:
    buf = r.header.empty_frame()
    while (f := r.read(out=buf)) is not None:
        assert f.data[0, 0] == n % 256 and f.meta.index == n
        n += 1
# VmHWM, not ru_maxrss: Linux carries the parent's peak RSS across fork + exec into ru_maxrss
hwm = [int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0]
print(n, hwm)
"""


def peak_rss_kib(pid: int, until) -> int:
    """Poll a running process's VmHWM (KiB) until ``until()`` is true."""
    peak = 0
    while not until():
        try:
            with open(f"/proc/{pid}/status") as f:
                peak = max([peak] + [int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:")])
        except OSError:
            break
        time.sleep(0.05)
    return peak


def producer(n, h=16, w=16, delay=0.0, **kw):
    return subprocess.Popen([sys.executable, "-c", PRODUCER, str(n), str(h), str(w), str(delay)],
                            stdout=subprocess.PIPE, **kw)


def write_file(path, n=5, dtype="uint8"):
    f = np.arange(n * 4 * 6).reshape(n, 4, 6).astype(dtype)
    with open_writer(path, StreamHeader.for_array(f[0], fps=25.0)) as w:
        for i in range(n):
            w.write(Frame(f[i], FrameMeta.regular(i, 25.0)))
    return f


def run(args, **kw):
    return subprocess.run(args, capture_output=True, timeout=60, **kw)


def assert_one_line_error(r, *words):
    assert r.returncode == 2, r
    err = r.stderr.decode()
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def test_help_version_and_examples(tv):
    for name in ("tv-info", "tv-convert", "tv-capture"):
        r = run([tv(name), "--help"])
        assert r.returncode == 0 and b"Examples:" in r.stdout and r.stderr == b""
        r = run([tv(name), "--version"])
        assert r.returncode == 0 and r.stdout.startswith(b"tvtools ")


def test_user_errors_are_one_line(tv, tmp_path):
    bad = tmp_path / "garbage.tvf"
    bad.write_bytes(b"\x89TVF\r\n\x1a\nxxxxxxxxxxxxxxxx")
    assert_one_line_error(run([tv("tv-info"), str(bad)]), "tv-info:", "garbage.tvf")
    assert_one_line_error(run([tv("tv-info"), str(tmp_path / "missing.tvf")]), "no such file")
    assert_one_line_error(run([tv("tv-info"), "-"], input=b""), "empty")
    assert_one_line_error(run([tv("tv-convert"), "--frames", "x:y", "-i", str(bad)]), "frame range")
    assert_one_line_error(run([tv("tv-convert"), "--bogus"]), "--bogus", "--help")
    good = tmp_path / "g.tvf"
    write_file(good)
    assert_one_line_error(run([tv("tv-convert"), "-i", str(good), "--demosaic", "-o", str(tmp_path / "o.tvf")]),
                          "Bayer")
    r = run([tv("tv-info"), "--debug", str(bad)])
    assert r.returncode == 2 and b"Traceback" in r.stderr


def test_frames_already_produced_are_flushed_on_error(tv, tmp_path):
    good = tmp_path / "g.tvf"
    frames = write_file(good, n=6)
    data = good.read_bytes()
    cut = tmp_path / "cut.tvf"
    cut.write_bytes(data[: len(data) - 30])  # inside the last frame
    out = tmp_path / "o.tvf"
    r = run([tv("tv-convert"), "-i", str(cut), "-o", str(out)])
    assert_one_line_error(r, "input ends inside frame 5")
    got = []
    from tvtools.frames import UserError, open_reader

    with pytest.raises(UserError, match="without its end record"), open_reader(out) as rd:
        for f in rd:
            got.append(f.data.copy())
    assert len(got) == 5 and np.array_equal(np.stack(got), frames[:5])


def test_info_json_and_frames(tv, tmp_path):
    p = tmp_path / "g.tvf"
    write_file(p, n=5)
    r = run([tv("tv-info"), "--json", "--frames", str(p)])
    assert r.returncode == 0
    d = json.loads(r.stdout)
    assert d["summary"]["frames"] == 5 and d["header"]["width"] == 6
    assert d["summary"]["measured_fps"] == pytest.approx(25.0)
    expect = np.arange(5 * 24).reshape(5, 4, 6)
    assert [fr["max"] for fr in d["frame_list"]] == [float(x.max()) for x in expect]
    assert d["summary"]["exposure"]["mean"] == pytest.approx(0.04)


def test_info_on_a_live_pipe_prints_as_frames_arrive(tv):
    p = producer(3, delay=1.0)
    info = subprocess.Popen([tv("tv-info"), "--frames"], stdin=p.stdout, stdout=subprocess.PIPE)
    p.stdout.close()
    t0 = time.monotonic()
    lines = []
    while len(lines) < 6:  # 4 header lines, then frame 0, frame 1
        lines.append(info.stdout.readline())
    # frame 1 arrives ~1 s in, long before the producer's 3 s end
    assert time.monotonic() - t0 < 2.8 and lines[-1].split()[0] == b"1"
    info.wait(timeout=30)
    p.wait(timeout=30)


def test_closed_downstream_pipe_is_quiet(tv):
    p = producer(5000, 64, 64)
    conv = subprocess.Popen([tv("tv-convert")], stdin=p.stdout, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()
    head = subprocess.run(["head", "-c", "1000"], stdin=conv.stdout, capture_output=True)
    conv.stdout.close()
    err = conv.stderr.read()
    assert conv.wait(timeout=30) == 141 and err == b""
    assert len(head.stdout) == 1000
    p.wait(timeout=30)


def test_ctrl_c_finishes_the_output_cleanly(tv, tmp_path):
    out = tmp_path / "o.tvf"
    p = producer(200, delay=0.02, start_new_session=True)
    # SIGINT at its default in the child: a test run started in the background (an `&` job of a
    # non-interactive shell) ignores SIGINT, children inherit that, and Python then installs no handler
    conv = subprocess.Popen([tv("tv-convert"), "-o", str(out)], stdin=p.stdout, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    p.stdout.close()
    time.sleep(1.5)
    conv.send_signal(signal.SIGINT)
    assert conv.wait(timeout=30) == 130
    assert b"Traceback" not in conv.stderr.read()
    p.kill()
    p.wait()
    h, frames, ms = read_all(out)  # a complete stream, with its end record
    assert 5 < len(frames) < 200 and [m.index for m in ms] == list(range(len(frames)))


def test_two_thousand_megapixel_frames_with_bounded_memory(tv):
    n = 2000
    p = producer(n, 1024, 1024)
    conv = subprocess.Popen([tv("tv-convert")], stdin=p.stdout, stdout=subprocess.PIPE)
    p.stdout.close()
    cons = subprocess.Popen([sys.executable, "-c", CONSUMER], stdin=conv.stdout, stdout=subprocess.PIPE)
    conv.stdout.close()
    conv_peak = peak_rss_kib(conv.pid, lambda: conv.poll() is not None)
    out, _ = cons.communicate(timeout=300)
    assert conv.wait(timeout=60) == 0 and p.wait(timeout=60) == 0
    count, rss_kib = map(int, out.split())
    assert count == n
    # 2000 MB went through; each process holds a few frames at most.
    assert rss_kib < 200 * 1024 and 0 < conv_peak < 200 * 1024


def test_convert_display_helpers(tv, tmp_path):
    rng = np.random.default_rng(5)
    raw = rng.integers(512, 4095, (2, 8, 10), endpoint=True).astype(np.uint16)
    src = tmp_path / "bayer.npz"
    np.savez(src, frames=raw, header=json.dumps({"layout": "bayer_rggb", "black_level": 512,
                                                  "white_level": 4095, "width": 10, "height": 8}))
    out = tmp_path / "rgb.npz"
    r = run([tv("tv-convert"), "-i", str(src), "--black-level", "auto", "--demosaic", "--dtype", "float32",
             "--crop", "8x6+1+1", "-o", str(out)])
    assert r.returncode == 0, r.stderr
    h, got, _ = read_all(out)
    assert h.layout == "rgb" and got.shape == (2, 6, 8, 3) and h.white_level == 1.0
    # independent reference: the crop starts at (1, 1) so the pattern there is BGGR;
    # measured sites keep their values, e.g. the top-left pixel is blue.
    unit = (raw.astype(np.float64) - 512) / (4095 - 512)
    c = unit[:, 1:7, 1:9]
    np.testing.assert_allclose(got[:, 0, 0, 2], c[:, 0, 0], rtol=1e-6)  # B site
    np.testing.assert_allclose(got[:, 1, 1, 0], c[:, 1, 1], rtol=1e-6)  # R site
    np.testing.assert_allclose(got[:, 0, 1, 1], c[:, 0, 1], rtol=1e-6)  # G site
    # the green at an R site (interior) is the mean of its 4 neighbours
    full = unit
    g_at_r = (full[:, 1, 2] + full[:, 3, 2] + full[:, 2, 1] + full[:, 2, 3]) / 4
    np.testing.assert_allclose(got[:, 1, 1, 1], g_at_r, rtol=1e-6)

    r = run([tv("tv-convert"), "-i", str(src), "--dtype", "uint8", "--gamma", "srgb", "--frames", "1",
             "-o", str(tmp_path / "g.npz")])
    assert r.returncode == 0, r.stderr
    h, got, ms = read_all(tmp_path / "g.npz")
    u = np.clip((raw[1].astype(float) - 512) / (4095 - 512), 0, 1)
    srgb = np.where(u <= 0.0031308, 12.92 * u, 1.055 * u ** (1 / 2.4) - 0.055)
    assert got.shape == (1, 8, 10) and np.abs(got[0].astype(int) - np.rint(srgb * 255)).max() == 0
    assert h.metadata["transfer"] == "srgb" and ms[0].index == 1


def test_retime_and_exposure(tv, tmp_path):
    p = tmp_path / "g.tvf"
    write_file(p, n=4)  # 25 fps, full-period exposure
    out = tmp_path / "r.tvf"
    r = run([tv("tv-convert"), "-i", str(p), "--fps", "600", "--exposure", "0.5ms", "-o", str(out)])
    assert r.returncode == 0, r.stderr
    h, _, ms = read_all(out)
    assert h.fps == 600.0
    np.testing.assert_allclose([m.t_start for m in ms], np.arange(4) / 600.0, rtol=1e-12)
    np.testing.assert_allclose([m.exposure for m in ms], 0.5e-3, rtol=1e-9)
    assert h.metadata["history"][-1]["tool"] == "tv-convert"


def test_startup_is_lazy():
    """--help must not import numba or imageio-ffmpeg (the 0.3 s budget)."""
    code = ("import sys; from tvtools import convert, info; import tvtools.capture.cli; "
            "print(sorted(m for m in ('numba', 'imageio_ffmpeg', 'imageio', 'scipy', 'rawpy') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]"
    assert os.environ.get("PYTHONPATH", "") == os.environ.get("PYTHONPATH", "")
