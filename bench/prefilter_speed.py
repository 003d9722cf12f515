"""tv-prefilter speed, beside ffmpeg tmix+fps and the raw pipe, in one run.

Input (the same bytes for every contender): 1000x1024 (paper 000's 1 MPixel
at 480-500 Hz) and 240x256 uint8 frames at 500 frames/s, made with numpy (a
sinusoid moving 7.3 px per frame, 16 distinct frames cycled: scene rendering
is far slower than the filter, so it cannot feed a throughput test), output
60 frames/s with the Mitchell-Netravali kernel (4 output periods, ~33 taps).

Rows (input frames/s; CPU ms per input frame of the process doing the work,
user + system over all its threads, from wait4's rusage for a child and
process_time in-process: the machine is shared, and CPU time says what the
work costs when wall-clock says mostly how loaded the machine was; ratios in
the last columns; the load average printed before and after):

* raw pipe: a writer process os.write()s the frame bytes into a 1 MiB pipe,
  a reader readinto()s them (what ``cat`` does): the ceiling the goal
  names, for a tool that reads the pipe itself (one that first splices it
  into a pipe of its own ran faster still: docs/PREFILTER.md, section 6).
* raw pipe into a ring: the same reader, each frame into the next of as
  many buffers as tv-prefilter's ring has slots (69 at 1 MPixel): what a
  filter that keeps its input frames must do. The kernel then copies into
  memory last written 69 frames ago, not into one buffer that stays in
  cache, which cost the pipe a quarter to a half of its speed here
  (docs/PREFILTER.md, section 6).
* the raw pipe, into one buffer and into a ring, and tv-prefilter end to
  end (default options) in five interleaved rounds, each row the median run
  (the VM drifts by up to 1.4x within minutes; the rounds are printed after
  the table); the other variants one run each.
* tv-prefilter end to end: a writer process emits the native .tvf stream
  (with per-frame metadata) into ``tv-prefilter --rate 60 --kernel
  mitchell``, output to /dev/null; rate from its own first-frame-to-last-
  output timing (its stderr summary), and wall clock including start-up.
* ffmpeg: the same frames as rawvideo through ``tmix=frames=33`` with the
  Mitchell weights (sampled at the input frame centres) and ``fps=60``, to
  the null muxer (ffmpeg mixes at every input frame, then drops 7 of 8).
* kernel through the Python API, no pipe: ``Prefilter.push`` with frames
  copied in, and with each frame already in the ring slot (what the CLI's
  ``read(out=input_buffer())`` achieves), on one Numba thread and on two,
  each in a fresh process (Numba fixes its vector width when it loads);
  synchronous (each output computed in ``push``, one at a time), and
  asynchronous as the CLI runs it (a worker thread, outputs to a sink) with
  ``batch=8`` (queued outputs computed together: the API's default),
  ``batch=4`` and ``batch=1``; each API row the median of three runs in its
  process. tv-prefilter end to end (default ``--batch 1``) also with
  ``--batch 8``.
* with 512-bit vectors (``tvtools.prefilter.vectors``, what tv-prefilter
  does by default on AVX-512 hosts) and, in the same run, without them
  (``TVTOOLS_WIDE_VECTORS=0``: the 256-bit build LLVM picks by default).
* with stdin read through a private pipe (``splice``, then ``readv``: what
  tvtools' readers do with a pipe, ``tvtools.frames.streams``) and, one run,
  directly (``TVTOOLS_PIPE_STAGE=0``). The raw-pipe rows read directly, as
  ``cat`` does: the goal's ceiling.

Then the CPU bound of the median rounds: the writer's CPU ms per frame in its frame loop (no start-up) plus
the reader's (tv-prefilter: all its threads from its first input frame), the rate the machine's cores
allow over that sum with every core busy, and how close each run came to it. A run far below its bound
lost its time to waiting (the writer and the reader of a pipe take turns under its lock), one near it to
the CPU its processes need; the line under the table says how much CPU a frame 80 % of the raw pipe
leaves to writer and tool together.

Then the time to the first output frame (process start to first frame on
stdout; Numba cache warm and cold), the static-tile skip on the
``static-mover`` scene (sim camera, 512x480, rendered once), and the check
against ffmpeg tmix on a testsrc2 stream at an integer ratio.

    python bench/prefilter_speed.py [--frames 1500] [--ffmpeg-frames 300] [--quick] [--plot prefilter_speed.png]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time

import numpy as np
from _plot import add_plot_option, bars_panel, check, plot_panels, scatter_panel

ME = os.path.abspath(__file__)
STAGE_REF: dict[str, tuple[float, float]] = {}  # size -> (raw pipe reader, API kernel) CPU ms per input frame
FPS, RATE = 500.0, 60.0


def make_frames(w: int, h: int) -> list[np.ndarray]:
    x = np.arange(w)
    rows = [(127.5 + 100 * np.sin(2 * np.pi * (x - 7.3 * i) / 64)).astype(np.uint8) for i in range(16)]
    return [np.ascontiguousarray(np.broadcast_to(r, (h, w))) for r in rows]


def role_write(fmt: str, n: int, w: int, h: int, report_cpu: bool = False) -> None:
    """Write ``n`` frames to stdout; ``report_cpu``: then the CPU ms per frame of the writing loop (no start-up)
    on stderr."""
    frames = make_frames(w, h)
    if fmt == "raw":
        from tvtools.frames.streams import enlarge_pipe

        enlarge_pipe(1)
        fd = sys.stdout.fileno()
        c0 = time.process_time()
        for i in range(n):
            v = memoryview(frames[i % 16]).cast("B")
            while v:
                v = v[os.write(fd, v):]
    else:
        from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer

        hd = StreamHeader(width=w, height=h, dtype="uint8", fps=FPS)
        with open_writer("-", hd) as wr:
            metas = [FrameMeta.regular(i, FPS) for i in range(n)]
            c0 = time.process_time()
            for i in range(n):
                wr.write(Frame(frames[i % 16], metas[i]))
    if report_cpu:
        print(f"writer-cpu {1e3 * (time.process_time() - c0) / n:.4f}", file=sys.stderr)


def role_read_raw(w: int, h: int, slots: int = 1) -> None:
    from _pipe import read_raw_frames

    c0 = time.process_time()  # before the first frame the reader only waits: this is the reading loop's CPU
    count, t_first = read_raw_frames(w * h, slots=slots)
    print(count, time.perf_counter() - t_first, time.process_time() - c0)


def writer(fmt, n, w, h, cpu: bool = False):
    """The writer process; ``cpu``: its stderr is a pipe, for :func:`writer_cpu`."""
    return subprocess.Popen([sys.executable, ME, "--role", "write", "--fmt", fmt, "--frames", str(n),
                             "--size", f"{w}x{h}", *(["--report-cpu"] if cpu else [])], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE if cpu else None, text=cpu)


def writer_cpu(wp: subprocess.Popen) -> float:
    """Wait for a ``writer(..., cpu=True)``; the CPU ms per frame of its writing loop."""
    err = wp.stderr.read()
    wp.wait()
    m = re.search(r"writer-cpu ([\d.]+)", err)
    if not m:
        raise SystemExit(f"writer: {err}")
    return float(m.group(1))


def _wait_cpu(p: subprocess.Popen) -> float:
    """Wait for a child; its CPU seconds (user + system, all its threads) from wait4's rusage."""
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return ru.ru_utime + ru.ru_stime


def ring_slots(w: int, h: int) -> int:
    """Ring slots tv-prefilter keeps for this stream (its default --batch 1): the frames a temporal filter holds."""
    from tvtools.frames import StreamHeader
    from tvtools.prefilter import Prefilter

    pf = Prefilter(StreamHeader(width=w, height=h, dtype="uint8", fps=FPS), RATE, "mitchell", asynchronous=True,
                   batch=1)
    pf.input_buffer()
    return pf.stats.ring_slots


def bench_raw_pipe(n, w, h, slots: int = 1) -> tuple[float, float, float, float]:
    """(input frames/s, the reader's CPU ms per frame, the writer's and the reader's CPU ms per frame in their
    frame loops); ``slots`` > 1: the reader cycles through that many buffers (a ring) instead of reading
    every frame into one."""
    wp = writer("raw", n, w, h, cpu=True)
    r = subprocess.Popen([sys.executable, ME, "--role", "read", "--size", f"{w}x{h}", "--slots", str(slots)],
                         stdin=wp.stdout, stdout=subprocess.PIPE, text=True)
    wp.stdout.close()
    text = r.stdout.read()
    cpu = _wait_cpu(r)
    wcpu = writer_cpu(wp)
    count, elapsed, loop_cpu = text.split()
    return (int(count) - 1) / float(elapsed), 1e3 * cpu / n, wcpu, 1e3 * float(loop_cpu) / n


def tool(name: str) -> list[str]:
    """The command through this interpreter (immune to a stale console script)."""
    module = {"tv-prefilter": "tvtools.prefilter.cli"}[name]
    return [sys.executable, "-m", module]


def _env(wide: bool, staged: bool = True) -> dict:
    """The environment of a child: 512-bit vectors (the default where the CPU has them) or not; stdin read
    through a private pipe (the default: tvtools.frames.streams) or directly."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CPU_FEATURES", "TVTOOLS_WIDE_VECTORS", "TVTOOLS_PIPE_STAGE")}
    if not wide:
        env["TVTOOLS_WIDE_VECTORS"] = "0"
    if not staged:
        env["TVTOOLS_PIPE_STAGE"] = "0"
    return env


ROUNDS: dict[str, list[tuple[float, float]]] = {}  # size -> (raw pipe, tv-prefilter) input frames/s per round
STAGES: dict[str, tuple[float, float]] = {}  # size -> tv-prefilter's (reading thread, worker) CPU ms per input frame
BOUNDS: dict[str, list[tuple[str, float, float, float]]] = {}  # size -> (path, input fps, writer, reader CPU ms/fr)


def bench_prefilter_pipe(n, w, h, extra=(), wide=True, staged=True) -> tuple[float, float, float, float, float]:
    """(steady-state input frames/s and CPU ms per input frame from tv-prefilter's summary (first input
    frame to the end, all its threads), wall-clock input frames/s, CPU ms per input frame with start-up,
    the writer's CPU ms per frame in its loop). The summary's split (reading thread, worker thread) of the
    default run goes to ``STAGES``."""
    wp = writer("tvf", n, w, h, cpu=True)
    t0 = time.perf_counter()
    with open(os.devnull, "wb") as null:
        p = subprocess.Popen([*tool("tv-prefilter"), "--rate", str(RATE), "--kernel", "mitchell", *extra],
                             stdin=wp.stdout, stdout=null, stderr=subprocess.PIPE, text=True, env=_env(wide, staged))
        wp.stdout.close()
        err = p.stderr.read()
        cpu = _wait_cpu(p)
    wall = time.perf_counter() - t0
    wcpu = writer_cpu(wp)
    if p.returncode:
        raise SystemExit(err)
    m = re.search(r"(\d+) frames in, (\d+) out.*?; ([\d.]+) s, (\d+) input frames/s, ([\d.]+) ms CPU", err)
    if not m or int(m.group(1)) != n:
        raise SystemExit(f"unexpected tv-prefilter summary: {err}")
    st = re.search(r"\(reading thread ([\d.]+), worker ([\d.]+)\)", err)
    if st and not extra and wide and staged:
        STAGES.setdefault(f"{h}x{w}", (float(st.group(1)), float(st.group(2))))
    return float(m.group(4)), float(m.group(5)), n / wall, 1e3 * cpu / n, wcpu


def mitchell_weights(ratio: float, taps: int = 33) -> list[float]:
    from tvtools.prefilter import get_kernel

    k = get_kernel("mitchell")
    u = (np.arange(taps) - (taps - 1) / 2) / ratio
    w = k(u)
    return list(np.round(w / w.sum(), 6))


def bench_ffmpeg(n, w, h) -> tuple[float, int]:
    import imageio_ffmpeg

    ff = imageio_ffmpeg.get_ffmpeg_exe()
    weights = " ".join(f"{x:g}" for x in mitchell_weights(FPS / RATE))
    wp = writer("raw", n, w, h)
    t0 = time.perf_counter()
    r = subprocess.run([ff, "-hide_banner", "-nostats", "-v", "error", "-f", "rawvideo", "-pix_fmt", "gray", "-s",
                        f"{w}x{h}", "-r", str(FPS), "-i", "-", "-vf", f"tmix=frames=33:weights={weights},fps={RATE:g}",
                        "-f", "framemd5", "-"], stdin=wp.stdout, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    wp.stdout.close()
    wp.wait()
    if r.returncode:
        raise SystemExit(r.stderr)
    outs = sum(1 for ln in r.stdout.splitlines() if ln and not ln.startswith("#"))
    return n / elapsed, outs


def bench_api(n, w, h, zero_copy: bool, kernel="mitchell", threads: int = 1, **opts) -> tuple[float, float]:
    """(input frames/s, CPU ms per input frame: this process, all threads) with ``threads`` Numba threads."""
    import numba

    from tvtools.frames import FrameMeta, StreamHeader
    from tvtools.prefilter import Prefilter

    frames = make_frames(w, h)
    hd = StreamHeader(width=w, height=h, dtype="uint8", fps=FPS)
    if opts.get("asynchronous"):
        opts.setdefault("sink", lambda f: None)  # as the CLI: each output handed over as soon as it is computed
    pf = Prefilter(hd, RATE, kernel, **opts)
    pf.warm_up()  # as the CLI: the stream's kernels loaded before the first frame
    metas = [FrameMeta.regular(i, FPS) for i in range(n + 100)]
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    for i in range(100):  # warm-up: Numba kernels loaded, ring filled
        buf = pf.input_buffer()
        buf[...] = frames[i % 16]
        pf.push(buf, metas[i])
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(100, n + 100):
        if zero_copy:
            buf = pf.input_buffer()  # a ring slot already holding an earlier frame's samples
            pf.push(buf, metas[i])
        else:
            pf.push(frames[i % 16], metas[i])
    pf.finish()
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return n / dt, 1e3 * dc / n


def bench_api_child(n, w, h, zero_copy: bool, threads: int = 1, wide: bool = True,
                    batch: int | None = None) -> tuple[float, float]:
    """:func:`bench_api` in a fresh process (Numba's vector width is fixed when it first loads); ``batch``:
    asynchronous, as the CLI runs it (a worker thread, outputs to a sink), with that ``batch``."""
    cmd = [sys.executable, ME, "--role", "api", "--frames", str(n), "--size", f"{w}x{h}", "--threads", str(threads)]
    if batch is not None:
        cmd += ["--async-batch", str(batch)]
    r = subprocess.run(cmd + (["--zero-copy"] if zero_copy else []), capture_output=True, text=True,
                       env=_env(wide), check=True)
    fps, cpu, on = r.stdout.split()
    if wide and on != "wide":
        print(f"# note: 512-bit vectors not available here ({on})")
    return float(fps), float(cpu)


def time_to_first_output(path: str, cache: str) -> float:
    from tvtools.frames import open_reader

    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    t0 = time.perf_counter()
    p = subprocess.Popen([*tool("tv-prefilter"), "-i", path, "--rate", str(RATE), "--kernel", "mitchell", "-q"],
                         stdout=subprocess.PIPE, env=env)
    with open_reader(f"/dev/fd/{p.stdout.fileno()}") as r:
        f = r.read()
        dt = time.perf_counter() - t0
        assert f is not None
        for _ in r:
            pass
    p.wait()
    return dt


def write_clip(path: str, n: int, w: int, h: int) -> None:
    from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer

    frames = make_frames(w, h)
    with open_writer(path, StreamHeader(width=w, height=h, dtype="uint8", fps=FPS)) as wr:
        for i in range(n):
            wr.write(Frame(frames[i % 16], FrameMeta.regular(i, FPS)))


def static_mover(n: int, noise: float):
    from tvtools.drivers import Continuous, open_camera

    cam = open_camera("sim", scene="static-mover", width=512, height=480, dtype="uint8",
                      program=Continuous(FPS), read_noise=noise, tol=0.5 / 255)
    out = []
    with cam:
        header = cam.start()
        for f in cam.frames():
            out.append(f)
            if len(out) == n:
                break
    return header, out


def bench_static(header, frames, kernel, static_tol, repeat=3):
    """(input frames/s wall, CPU ms per input frame, outputs, filter) on one Numba thread: the
    detection runs serially, so one thread compares like with like; the best of ``repeat`` runs."""
    import numba

    from tvtools.prefilter import Prefilter

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    best, cpu, outs, pf = None, None, None, None
    try:
        for _ in range(repeat):
            pf = Prefilter(header, RATE, kernel, static_tol=static_tol)
            for f in frames[:60]:
                pf.push(f.data, f.meta)
            t0, c0 = time.perf_counter(), time.process_time()
            res = [pf.push(f.data, f.meta) for f in frames[60:]]
            res.append(pf.finish())
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            best = dt if best is None else min(best, dt)
            cpu = dc if cpu is None else min(cpu, dc)
            outs = [o for r in res for o in r]
    finally:
        numba.set_num_threads(threads)
    n = len(frames) - 60
    return n / best, 1e3 * cpu / n, np.stack([o.data.astype(np.float64) for o in outs]), pf


def ffmpeg_agreement() -> tuple[int, float]:
    """Box of width T at 480 -> 60 on testsrc2 against tmix=frames=8 + every 8th frame."""
    import imageio_ffmpeg

    from tvtools.frames import read_all

    ff = imageio_ffmpeg.get_ffmpeg_exe()
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "ts.y4m")
        subprocess.run([ff, "-v", "error", "-f", "lavfi", "-i", "testsrc2=size=320x240:rate=480", "-frames:v", "97",
                        "-pix_fmt", "gray", "-f", "yuv4mpegpipe", src], check=True)
        theirs = subprocess.run([ff, "-v", "error", "-i", src, "-vf", "tmix=frames=8,select=not(mod(n\\,8))",
                                 "-fps_mode", "passthrough", "-pix_fmt", "gray", "-f", "rawvideo", "-"],
                                capture_output=True, check=True).stdout
        theirs = np.frombuffer(theirs, np.uint8).reshape(-1, 240, 320)
        out = os.path.join(d, "pf.tvf")
        subprocess.run([*tool("tv-prefilter"), "-q", "-i", src, "--rate", "60", "--kernel", "fullbox", "--phase",
                        str(-3 / 8), "--linearize", "no", "-o", out], check=True)
        _, ours, metas = read_all(out)
    d = [np.abs(o.astype(int) - theirs[m.tags["inputs"][1] // 8].astype(int)) for o, m in
         zip(ours, metas, strict=True)]
    return int(max(x.max() for x in d)), float(np.mean([x.mean() for x in d]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", choices=["write", "read", "api"])
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--zero-copy", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--async-batch", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--slots", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--report-cpu", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--fmt", default="tvf")
    ap.add_argument("--size", default="1024x1000")
    ap.add_argument("--frames", type=int, default=1500, help="input frames per end-to-end run (1 MPixel)")
    ap.add_argument("--ffmpeg-frames", type=int, default=300, help="input frames for the (slow) ffmpeg run")
    ap.add_argument("--quick", action="store_true", help="fewer frames, no cold-cache run")
    add_plot_option(ap)
    a = ap.parse_args()
    w, h = (int(v) for v in a.size.split("x"))
    if a.role == "write":
        return role_write(a.fmt, a.frames, w, h, a.report_cpu)
    if a.role == "read":
        return role_read_raw(w, h, a.slots)
    from tvtools.prefilter.vectors import wide_vectors

    on = wide_vectors()  # as tv-prefilter does: before numba loads (TVTOOLS_WIDE_VECTORS=0: 256-bit)
    if a.role == "api":
        opts = {} if a.async_batch is None else {"asynchronous": True, "batch": a.async_batch}
        # the median of three runs (fresh streams, one process): this VM's speed drifts by up to 1.4x
        runs = sorted(bench_api(a.frames, w, h, a.zero_copy, threads=a.threads, **opts) for _ in range(3))
        fps, cpu = runs[1]
        return print(f"{fps:.1f} {cpu:.4f} {'wide' if on else 'narrow'}")

    check(a.plot)
    print(f"# 512-bit vectors (tvtools.prefilter.vectors, the tv-prefilter default): {'on' if on else 'off'}")
    speed_bars, static_points = [], []
    n = 400 if a.quick else a.frames
    nf = 100 if a.quick else a.ffmpeg_frames
    print(f"# bench/prefilter_speed.py: 500 -> 60 frames/s, mitchell (~33 taps); {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}; uint8 frames made with numpy")
    print(f"# load average at the start: {' '.join(f'{v:.1f}' for v in os.getloadavg())}; CPU ms/frame: user + "
          "system of the process doing the path (all its threads; end to end: the tool's own figure from its first "
          "input frame, or with start-up on the wall row; not the writer)")
    print(f"{'size':10} {'path':48} {'input fps':>10} {'CPU ms/fr':>10} {'vs pipe':>8} {'vs ffmpeg':>10}")
    for (W, H), n_e2e in (((1024, 1000), n), ((256, 240), 4 * n)):
        size = f"{H}x{W}"
        # this VM's speed drifts by up to 1.4x within minutes: the raw pipe (into one buffer, and into a ring of
        # tv-prefilter's size) and the default end to end alternate for five rounds, and their rows are the
        # median run of each (the other variants: one run each)
        slots = ring_slots(W, H)
        rounds = [(bench_raw_pipe(n_e2e, W, H), bench_raw_pipe(n_e2e, W, H, slots), bench_prefilter_pipe(n_e2e, W, H))
                  for _ in range(1 if a.quick else 5)]
        pipe, pipe_cpu, pipe_wcpu, pipe_rcpu = sorted(r[0] for r in rounds)[len(rounds) // 2]
        ringed, ringed_cpu, ringed_wcpu, ringed_rcpu = sorted(r[1] for r in rounds)[len(rounds) // 2]
        steady, steady_cpu, wall, wall_cpu, steady_wcpu = sorted(r[2] for r in rounds)[len(rounds) // 2]
        ROUNDS[size] = [(r[0][0], r[1][0], r[2][0]) for r in rounds]
        BOUNDS[size] = [("raw pipe", pipe, pipe_wcpu, pipe_rcpu), ("raw pipe into the ring", ringed, ringed_wcpu,
                                                                    ringed_rcpu),
                        ("tv-prefilter end to end", steady, steady_wcpu, steady_cpu)]
        steady2, steady2_cpu, *_ = bench_prefilter_pipe(n_e2e, W, H, ("--threads", "2"))
        steady_b8, steady_b8_cpu, *_ = bench_prefilter_pipe(n_e2e, W, H, ("--batch", "8"))
        steady_n, steady_n_cpu, *_ = bench_prefilter_pipe(n_e2e, W, H, wide=False)
        steady_d, steady_d_cpu, *_ = bench_prefilter_pipe(n_e2e, W, H, staged=False)
        ffr, fouts = bench_ffmpeg(nf if W > 300 else 4 * nf, W, H)
        api_copy, api_copy_cpu = bench_api_child(n_e2e, W, H, zero_copy=False)
        api_zero, api_zero_cpu = bench_api_child(n_e2e, W, H, zero_copy=True)
        api_zero2, api_zero2_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, threads=2)
        api_zero_n, api_zero_n_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, wide=False)
        api_zero2_n, api_zero2_n_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, threads=2, wide=False)
        api_b8, api_b8_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, batch=8)
        api_b1, api_b1_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, batch=1)
        api_b8t2, api_b8t2_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, threads=2, batch=8)
        api_b4t2, api_b4t2_cpu = bench_api_child(n_e2e, W, H, zero_copy=True, threads=2, batch=4)
        STAGE_REF[size] = (pipe_cpu, api_zero_cpu)
        rows = [("raw pipe (1 MiB), os.write -> readinto", pipe, pipe_cpu),
                (f"raw pipe into a ring of {slots} buffers in turn", ringed, ringed_cpu),
                ("tv-prefilter end to end (steady state)", steady, steady_cpu),
                ("tv-prefilter end to end (wall, with start-up)", wall, wall_cpu),
                ("tv-prefilter end to end, --threads 2", steady2, steady2_cpu),
                ("tv-prefilter end to end, --batch 8", steady_b8, steady_b8_cpu),
                ("tv-prefilter end to end, 256-bit vectors", steady_n, steady_n_cpu),
                ("tv-prefilter end to end, stdin not staged", steady_d, steady_d_cpu),
                (f"ffmpeg tmix=frames=33 + fps=60 ({fouts} out)", ffr, float("nan")),
                ("Prefilter.push, frames copied in (1 thread)", api_copy, api_copy_cpu),
                ("Prefilter.push, in the ring (1 thread)", api_zero, api_zero_cpu),
                ("Prefilter.push, in the ring, 2 Numba threads", api_zero2, api_zero2_cpu),
                ("Prefilter.push, in the ring, 1 thread, 256-bit", api_zero_n, api_zero_n_cpu),
                ("Prefilter.push, in the ring, 2 threads, 256-bit", api_zero2_n, api_zero2_n_cpu),
                ("Prefilter.push, in the ring, async batch 8 (1 thr)", api_b8, api_b8_cpu),
                ("Prefilter.push, in the ring, async batch 1 (1 thr)", api_b1, api_b1_cpu),
                ("Prefilter.push, in the ring, async batch 8, 2 thr", api_b8t2, api_b8t2_cpu),
                ("Prefilter.push, in the ring, async batch 4, 2 thr", api_b4t2, api_b4t2_cpu)]
        for name, v, cpu in rows:
            print(f"{size:10} {name:48} {v:10.0f} {cpu:10.3f} {100 * v / pipe:7.0f}% {v / ffr:9.1f}x")
            speed_bars.append((f"{size} {name}", v, "prefilter" in name.lower(), size))
        sys.stdout.flush()
    print(f"# load average at the end: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    for size, rr in ROUNDS.items():
        print(f"# {size} raw pipe / into a ring / tv-prefilter end to end per round (the rows: the median run of "
              "each): " + ", ".join(f"{p:.0f} / {q:.0f} / {e:.0f} ({100 * e / p:.0f}%)" for p, q, e in rr))
    print("\n# CPU ms per input frame by stage (same run): the raw pipe's reader; tv-prefilter end to end, its "
          "reading thread (read into the ring, bookkeeping) and its worker thread (kernel on frames fresh from the "
          "pipe, and writing the output); the kernel alone through the API on ring slots that stay in cache")
    print(f"{'size':10} {'raw reader':>10} {'tv read thr':>12} {'tv worker':>10} {'API kernel':>11}")
    for size, (rd, wk) in STAGES.items():
        print(f"{size:10} {STAGE_REF[size][0]:10.3f} {rd:12.3f} {wk:10.3f} {STAGE_REF[size][1]:11.3f}")

    cores = len(os.sched_getaffinity(0))
    print(f"\n# the CPU bound (same run, the median rounds): the writer's CPU ms per frame in its loop plus the "
          f"reader's (tv-prefilter: all its threads, from its first input frame); {cores} cores over that sum is "
          "the rate with every core busy, and the last column how close each run came to it")
    print(f"{'size':10} {'path':26} {'input fps':>10} {'writer':>7} {'reader':>7} {'sum':>6} {'CPU bound':>10} "
          f"{'of bound':>9}")
    for size, rows in BOUNDS.items():
        for name, fps, wc, rc in rows:
            bound = 1e3 * cores / (wc + rc)
            print(f"{size:10} {name:26} {fps:10.0f} {wc:7.3f} {rc:7.3f} {wc + rc:6.3f} {bound:10.0f} "
                  f"{100 * fps / bound:8.0f}%")
        pipe, ours = rows[0][1], rows[2]
        need = 1e3 * cores / (0.8 * pipe)
        print(f"# {size}: 80 % of the raw pipe is {0.8 * pipe:.0f} input frames/s, which leaves {need:.3f} ms of CPU a "
              f"frame for writer and tool together with every core busy; here they took {ours[2] + ours[3]:.3f}")

    print("\n# time to the first output frame (process start -> first frame on stdout; 34 input frames needed)")
    with tempfile.TemporaryDirectory() as d:
        for W, H in ((1024, 1000), (256, 240)):
            clip = os.path.join(d, f"clip{W}.tvf")
            write_clip(clip, 60, W, H)
            cache = os.path.join(d, f"cache{W}")
            cold = None if a.quick else time_to_first_output(clip, cache)
            warm = min(time_to_first_output(clip, cache) for _ in range(2))
            cold_s = "skipped" if cold is None else f"{cold:.2f} s"
            print(f"{H}x{W:<5} cold Numba cache {cold_s:>9}, warm {warm:.2f} s")

    print("\n# static tiles on static-mover (sim camera, 512x480 uint8 at 500 Hz, tiles 16x256), Prefilter.push, "
          "one Numba thread")
    print(f"{'kernel':18} {'noise':>6} {'static-tol':>10} {'input fps':>10} {'CPU ms/frame':>13} {'CPU speed-up':>13} "
          f"{'static':>7} {'max |err|':>10} {'bound':>7}")
    for noise in (0.0, 0.002):
        header, frames = static_mover(300 if a.quick else 600, noise)
        for kernel in ("mitchell", "gaussian:sigma=2"):
            base, base_cpu, ref_out, _ = bench_static(header, frames, kernel, None)
            print(f"{kernel:18} {noise:6.3f} {'off':>10} {base:10.0f} {base_cpu:13.3f} {1.0:12.2f}x {0.0:6.1f}% "
                  f"{0.0:10.2f} {'-':>7}")
            static_points.append((f"{kernel}, noise {noise:g}, off", base_cpu, 0.0, False, kernel))
            tol = 0.0 if noise == 0 else "auto"
            fps, cpu, out, pf = bench_static(header, frames, kernel, tol)
            err = float(np.abs(out - ref_out).max())
            bound = 2 * float(pf.static_tol) * pf.kernel.l1() + 1.0  # + the two outputs' rounding to uint8
            label = f"auto={pf.static_tol:.2f}" if tol == "auto" else str(tol)
            print(f"{kernel:18} {noise:6.3f} {label:>10} {fps:10.0f} {cpu:13.3f} {base_cpu / cpu:12.2f}x "
                  f"{100 * pf.stats.static_fraction:6.1f}% {err:10.2f} {bound:7.2f}")
            static_points.append((f"{kernel}, noise {noise:g}, {label}", cpu, err, True, kernel))
    mx, mean = ffmpeg_agreement()
    print(f"\n# vs ffmpeg tmix=frames=8 + every 8th frame (testsrc2 320x240 gray, 480 -> 60, fullbox): "
          f"max |diff| {mx} codes, mean {mean:.4f}")
    if a.plot:
        plot_panels([bars_panel(speed_bars, "input frames/s, 500 -> 60 Hz, mitchell (higher is better)",
                                "throughput: tv-prefilter beside the raw pipe and ffmpeg tmix+fps", log=True),
                     scatter_panel(static_points, "CPU ms per input frame (lower is better)",
                                   "max |error| against static tiles off (codes)",
                                   "static-tile skipping on static-mover (off: error 0, drawn at 0)",
                                   logx=False, logy=False)],
                    a.plot, "tv-prefilter speed (ours: filled / stars)")


if __name__ == "__main__":
    main()
