"""tv-prefilter as a command: against ffmpeg's tmix on a real testsrc2
stream, against the grating's closed form through a tv-capture pipe, error
handling, pipes, the man page and the example pipeline."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer, read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]


def run(args, **kw):
    kw.setdefault("capture_output", True)
    return subprocess.run(args, timeout=240, **kw)


@pytest.fixture(scope="module")
def testsrc2(tmp_path_factory, ffmpeg_exe):
    """96 frames of ffmpeg's testsrc2 at 480 frames/s, gray, as y4m."""
    path = tmp_path_factory.mktemp("ts") / "ts.y4m"
    subprocess.run([ffmpeg_exe, "-v", "error", "-f", "lavfi", "-i", "testsrc2=size=160x120:rate=480", "-frames:v",
                    "96", "-pix_fmt", "gray", "-f", "yuv4mpegpipe", str(path)], check=True, timeout=60)
    return path


def tmix(ffmpeg_exe, src, weights):
    """ffmpeg: tmix with these weights (oldest frame first), then every 8th frame."""
    vf = f"tmix=frames={len(weights)}:weights={' '.join(str(w) for w in weights)},select=not(mod(n\\,8))"
    out = subprocess.run([ffmpeg_exe, "-v", "error", "-i", str(src), "-vf", vf, "-fps_mode", "passthrough",
                          "-pix_fmt", "gray", "-f", "rawvideo", "-"], capture_output=True, check=True, timeout=60).stdout
    return np.frombuffer(out, np.uint8).reshape(-1, 120, 160)


@pytest.mark.parametrize("kernel,weights", [
    ("fullbox", [1] * 8),
    ("box:width=1.5", [1] * 12),
    ("triangle", [1, 3, 5, 7, 9, 11, 13, 15, 15, 13, 11, 9, 7, 5, 3, 1]),
    ("custom", [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]),  # asymmetric: checks the weights' time order
])
def test_equals_ffmpeg_tmix_at_an_integer_ratio(tv, tmp_path, ffmpeg_exe, testsrc2, kernel, weights):
    """480 -> 60 frames/s (ratio 8): tmix's output at input n mixes frames
    n-N+1..n; ours with the phase that puts a kernel support on those frames
    matches within rounding (tmix blends code values: --linearize no)."""
    n = len(weights)
    if kernel == "custom":
        f = tmp_path / "w.txt"
        f.write_text("\n".join(str(w) for w in weights) + "\n")
        kernel = f"custom:file={f},width={n / 8},interp=step"
    phase = (1 - n / 2) / 8  # support [(8j - n + 1) / 480, (8j + 1) / 480]
    out = tmp_path / "pf.tvf"
    r = run([tv("tv-prefilter"), "-i", str(testsrc2), "--rate", "60", "--kernel", kernel, "--phase", str(phase),
             "--linearize", "no", "-o", str(out)])
    assert r.returncode == 0, r.stderr.decode()
    h, ours, metas = read_all(out)
    theirs = tmix(ffmpeg_exe, testsrc2, weights)
    assert len(metas) >= 9 and h.fps == 60
    for o, m in zip(ours, metas, strict=True):
        first, last = m.tags["inputs"]
        assert last % 8 == 0 and last - first == n - 1
        d = np.abs(o.astype(int) - theirs[last // 8].astype(int))
        assert d.max() <= 1 and d.mean() < 0.02, (kernel, last, d.max(), d.mean())
    # and asymmetric weights reversed would not match: the order matters
    if kernel.startswith("custom"):
        rev = tmix(ffmpeg_exe, testsrc2, weights[::-1])
        assert max(np.abs(o.astype(int) - rev[m.tags["inputs"][1] // 8].astype(int)).max()
                   for o, m in zip(ours, metas, strict=True)) > 5


def test_pipe_from_tv_capture_gives_the_closed_form_average(tv, tmp_path):
    """tv-capture (grating, 480 Hz, full exposures, float32) | tv-prefilter fullbox at 60 Hz:
    each output is the scene's exact time average over its support."""
    cap = subprocess.Popen([tv("tv-capture"), "--scene", "grating", "--size", "48x4", "--fps", "480", "--frames",
                            "96", "--dtype", "float32"], stdout=subprocess.PIPE)
    r = run([tv("tv-prefilter"), "--rate", "60", "--kernel", "fullbox"], stdin=cap.stdout)
    cap.stdout.close()
    assert cap.wait() == 0 and r.returncode == 0, r.stderr.decode()
    from tvtools.frames import open_reader

    (tmp_path / "o.tvf").write_bytes(r.stdout)
    with open_reader(tmp_path / "o.tvf") as rd:
        h = rd.header
        outs = list(rd)
    assert [e["tool"] for e in h.metadata["history"]] == ["tv-capture", "tv-prefilter"]
    assert h.metadata["prefilter"]["kernel"]["name"] == "fullbox" and h.fps == 60.0
    assert len(outs) == 12
    lam, v = 16.0, 100.0
    x = np.arange(48) + 0.5
    k = 2 * np.pi / lam
    for f in outs:
        a, b = f.meta.t_start, f.meta.t_end
        want = 0.5 + 0.4 * (np.cos(k * (x - v * b)) - np.cos(k * (x - v * a))) / (k * v * (b - a))
        np.testing.assert_allclose(f.data[2], want, atol=2e-6)
        assert f.meta.tags["t_center"] == pytest.approx((a + b) / 2)
    assert b"8 taps" in r.stderr and b"96 frames in, 12 out" in r.stderr
    # the CPU split by thread: each part non-negative, together within the process's total (all threads)
    import re

    m = re.search(r"([\d.]+) ms CPU per input frame \(reading thread ([\d.]+), worker ([\d.]+)\)", r.stderr.decode())
    assert m, r.stderr.decode()
    total, main, worker = (float(g) for g in m.groups())
    assert worker > 0 and main > 0 and main + worker <= total + 0.002


def test_errors_are_one_line_with_status_2(tv, tmp_path):
    src = tmp_path / "in.npz"
    np.savez(src, frames=np.zeros((4, 4, 4), np.uint8), t_start=np.arange(4) / 100.0, t_end=np.arange(1, 5) / 100.0)

    def one_line(args, word, stdin=None):
        r = run([tv("tv-prefilter")] + args, stdin=stdin)
        err = r.stderr.decode()
        assert r.returncode == 2 and err.count("\n") == 1 and word in err and "Traceback" not in err, err

    one_line(["-i", str(src)], "--rate")
    one_line(["-i", str(src), "--rate", "0"], "positive")
    one_line(["-i", str(src), "--rate", "60", "--kernel", "wobble"], "unknown kernel")
    one_line(["-i", str(src), "--rate", "60", "--kernel", "optimal"], "--display")
    one_line(["-i", str(src), "--rate", "60", "--display", "linear"], "--kernel optimal")
    one_line(["-i", str(src), "--rate", "60", "--kernel", "optimal", "--display", "crt"], "unknown display")
    one_line(["-i", str(src), "--rate", "60", "--static-tol", "lots"], "--static-tol")
    one_line(["-i", str(src), "--rate", "60", "--demosaic"], "Bayer")
    one_line(["-i", str(src), "--rate", "60", "--black-frame", str(tmp_path / "nope.tvf")], "nope")
    one_line(["-i", str(tmp_path / "missing.tvf"), "--rate", "60"], "missing")


def test_print_kernel_shows_the_dual(tv):
    r = run([tv("tv-prefilter"), "--kernel", "optimal:tol=1e-9", "--display", "linear", "--print-kernel"])
    assert r.returncode == 0
    rows = [ln.split() for ln in r.stdout.decode().splitlines() if not ln.startswith("#")]
    u, m = np.array(rows, float).T
    assert m[np.argmin(np.abs(u))] == pytest.approx(np.sqrt(3), rel=1e-6)
    assert m[np.argmin(np.abs(u - 1))] == pytest.approx(np.sqrt(3) * (np.sqrt(3) - 2), rel=1e-6)
    r = run([tv("tv-prefilter"), "--list-kernels"])
    assert r.returncode == 0 and b"mitchell" in r.stdout and b"optimal" in r.stdout


def write_stream(path, frames, fps, layout="mono", abort_after=None, **hkw):
    h = StreamHeader.for_array(frames[0], fps=fps, layout=layout, **hkw)
    w = open_writer(path, h)
    for i, f in enumerate(frames):
        w.write(Frame(f, FrameMeta.regular(i, fps)))
        if abort_after is not None and i + 1 == abort_after:
            w.abort()
            return
    w.close()


def test_truncated_input_keeps_the_outputs_already_made(tv, tmp_path):
    src = tmp_path / "cut.tvf"
    write_stream(src, np.random.default_rng(0).integers(0, 255, (80, 6, 8)).astype(np.uint8), 480.0,
                 abort_after=60)
    out = tmp_path / "out.tvf"
    r = run([tv("tv-prefilter"), "-i", str(src), "--rate", "60", "--kernel", "fullbox", "-o", str(out)])
    err = r.stderr.decode()
    assert r.returncode == 2 and "end record" in err and "Traceback" not in err
    from tvtools.frames import open_reader

    got = []
    with pytest.raises(Exception, match="end record"):
        with open_reader(out) as rd:
            for f in rd:
                got.append(f)
    assert len(got) == 7  # outputs completed before the cut (frames 0..55)


SLOW_PRODUCER = """
import sys, time
sys.stdout.buffer.write(open(sys.argv[1], 'rb').read())
sys.stdout.buffer.flush()
time.sleep(float(sys.argv[2]))  # the pipe stays open with no more frames: a stalled camera
"""


def test_outputs_reach_downstream_while_the_input_stalls(tv, tmp_path):
    """A live camera pipeline: the outputs the frames so far determine come out while the producer is
    silent (they were computed in the worker thread and once waited for the next input frame)."""
    import threading
    import time

    from tvtools.frames import open_reader

    frames = np.random.default_rng(4).integers(0, 256, (40, 6, 8)).astype(np.uint8)
    src = tmp_path / "part.tvf"
    write_stream(src, frames, 480.0, abort_after=40)  # no end record: the stream goes on, later
    prod = subprocess.Popen([sys.executable, "-c", SLOW_PRODUCER, str(src), "120"], stdout=subprocess.PIPE)
    p = subprocess.Popen([tv("tv-prefilter"), "--rate", "60", "--kernel", "fullbox", "--linearize", "no"],
                         stdin=prod.stdout, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    prod.stdout.close()
    got, arrived = [], threading.Event()

    def consume():
        try:
            with open_reader(f"/dev/fd/{p.stdout.fileno()}") as rd:
                for f in rd:
                    got.append(f.data.copy())
                    if len(got) == 4:
                        arrived.set()
        except Exception:
            pass

    th = threading.Thread(target=consume, daemon=True)
    th.start()
    try:
        # frame 39 starts after output 3's support ends: outputs 0-3 are determined (numba may load slowly)
        assert arrived.wait(90), f"{len(got)} of 4 outputs came out while the input stalled"
        assert prod.poll() is None  # the producer is still silent, the pipe still open
        time.sleep(0.3)
        assert len(got) == 4
    finally:
        prod.kill()
        prod.wait()
        p.wait(timeout=60)
        th.join(timeout=10)
    # the producer's end (no end record) then completes output 4 (frames 32-39) before the error
    assert len(got) == 5 and p.returncode == 2
    mean = frames.astype(np.float64).reshape(5, 8, 6, 8).mean(axis=1)
    np.testing.assert_array_equal(np.stack(got), np.floor(mean + 0.5).astype(np.uint8))


def test_output_to_a_named_pipe_is_written_in_place(tv, tmp_path, fifo_reader):
    """-o FIFO (or /dev/null): the stream goes into it, and it stays what it was (files are written to a
    temporary name and renamed, which would replace a FIFO or device with a regular file)."""
    import stat

    frames = np.random.default_rng(6).integers(0, 256, (32, 4, 8)).astype(np.uint8)
    src = tmp_path / "in.tvf"
    write_stream(src, frames, 480.0)
    fifo = tmp_path / "out.tvf"
    os.mkfifo(fifo)
    th, got = fifo_reader(fifo)
    r = run([tv("tv-prefilter"), "-i", str(src), "--rate", "60", "--kernel", "fullbox", "--linearize", "no",
             "-o", str(fifo)])
    th.join(timeout=60)
    assert r.returncode == 0, r.stderr.decode()
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not list(tmp_path.glob(".out.tvf.part*"))
    (tmp_path / "copy.tvf").write_bytes(bytes(got))
    _, data, _ = read_all(tmp_path / "copy.tvf")
    mean = frames.astype(np.float64).reshape(4, 8, 4, 8).mean(axis=1)
    np.testing.assert_array_equal(data, np.floor(mean + 0.5).astype(np.uint8))


def test_closed_downstream_pipe_ends_quietly(tv, tmp_path):
    src = tmp_path / "in.tvf"
    write_stream(src, np.zeros((400, 32, 32), np.uint8), 480.0)
    p = subprocess.Popen([tv("tv-prefilter"), "-i", str(src), "--rate", "60", "--kernel", "fullbox"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.read(100)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 141 and "Traceback" not in err


def test_bayer_black_frame_and_demosaic_through_the_cli(tv, tmp_path):
    from tvtools.frames.ops import demosaic_bilinear

    rng = np.random.default_rng(1)
    raw = rng.integers(100, 3000, (48, 8, 12)).astype(np.uint16)
    dark = rng.integers(60, 70, (8, 12)).astype(np.uint16)
    write_stream(tmp_path / "raw.tvf", raw, 480.0, layout="bayer_rggb")
    write_stream(tmp_path / "dark.tvf", np.stack([dark, dark]), 480.0, layout="bayer_rggb")
    r = run([tv("tv-prefilter"), "-i", str(tmp_path / "raw.tvf"), "--rate", "60", "--kernel", "fullbox",
             "--black-frame", str(tmp_path / "dark.tvf"), "--demosaic", "--dtype", "float32",
             "-o", str(tmp_path / "rgb.tvf")])
    assert r.returncode == 0, r.stderr.decode()
    h, out, metas = read_all(tmp_path / "rgb.tvf")
    assert h.layout == "rgb" and out.shape == (6, 8, 12, 3) and h.black_level == 0
    for j, o in enumerate(out):
        want = demosaic_bilinear(raw[8 * j:8 * j + 8].astype(np.float64).mean(axis=0) - dark, "RGGB")
        np.testing.assert_allclose(o, want, atol=2e-3)


def test_integer_output_counts_clipped_samples(tv, tmp_path):
    frames = np.zeros((200, 2, 4), np.uint8)
    frames[100:] = 255
    write_stream(tmp_path / "step.tvf", frames, 1000.0)
    r = run([tv("tv-prefilter"), "-i", str(tmp_path / "step.tvf"), "--rate", "50", "--kernel", "sinc",
             "-o", str(tmp_path / "o.tvf")])
    assert r.returncode == 0 and b"samples were clipped" in r.stderr
    r = run([tv("tv-prefilter"), "-i", str(tmp_path / "step.tvf"), "--rate", "50", "--kernel", "sinc",
             "--dtype", "float32", "-o", str(tmp_path / "f.tvf")])
    assert r.returncode == 0 and b"clipped" not in r.stderr
    _, out, _ = read_all(tmp_path / "f.tvf")
    assert out.min() < -1 and out.max() > 256


def test_help_does_not_load_numba():
    code = "import sys, tvtools.prefilter.cli, tvtools.prefilter; assert 'numba' not in sys.modules, 'numba loaded'"
    r = run([sys.executable, "-c", code])
    assert r.returncode == 0, r.stderr.decode()


def test_man_page_documents_every_option():
    from tvtools.cli.manpages import command_options, page_options

    have = command_options("tvtools.prefilter.cli")
    documented = page_options(ROOT / "man" / "tv-prefilter.1")
    assert have == documented, (have - documented, documented - have)


def test_example_pipeline_runs_on_small_input(tmp_path):
    env = dict(os.environ, SCENE="grating", SIZE="32x24", FRAMES="160", FPS="480", RATE="60")
    env["PATH"] = str(pathlib.Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    r = run(["bash", str(ROOT / "examples" / "prefilter.sh"), str(tmp_path / "ex")], env=env)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    for name in ("point", "fullbox", "mitchell", "npr", "optimal_linear", "bayer_rgb"):
        h, frames, metas = read_all(tmp_path / "ex" / f"{name}.tvf")
        assert len(metas) >= 2 and h.fps == 60
    assert (tmp_path / "ex" / "mitchell.mp4").stat().st_size > 0
    assert "1.73205" in (tmp_path / "ex" / "optimal_linear.kernel.txt").read_text()


def test_cli_batch_limits_are_the_librarys():
    """The CLI keeps its own copy of the batch limit (so --help never imports numpy): it must be the library's,
    and --batch above it is refused as a user error."""
    from tvtools.prefilter import cli, stream

    assert cli.MAX_BATCH == stream.MAX_BATCH and 1 <= cli.DEFAULT_BATCH <= stream.MAX_BATCH
    r = subprocess.run([sys.executable, "-m", "tvtools.prefilter.cli", "--rate", "60", "--batch",
                        str(stream.MAX_BATCH + 1), "-i", "-"], input=b"", capture_output=True)
    assert r.returncode == 2 and b"--batch" in r.stderr and b"Traceback" not in r.stderr
