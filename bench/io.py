"""Pipe throughput of the frame formats against a raw byte copy.

For 1 MPixel (1024x1024) uint8 and uint16 frames, a writer process pipes N
frames into a reader process, through our native stream (.tvf) and y4m,
and the same bytes through a plain copy (``os.write`` -> ``readinto``, what
``cat`` does) with Linux's default 64 KiB pipe buffer and with the pipe
enlarged to 1 MiB (F_SETPIPE_SZ, what our readers and writers do). Each
figure is frames/s in steady state (first to last frame, timed by the
reader), the median of ``--repeat`` runs, all in this one run; the ratio
column is ours over the raw copy with the same (enlarged) pipe. Goal:
>= 80 %. The last column, CPU time per frame of both processes together
(interpreter start-up included), is the figure that stays meaningful when
other jobs share the cores and the wall-clock rates drift.

    python bench/io.py [--frames 2000] [--repeat 3] [--plot io.png]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time

from _plot import add_plot_option, bars_panel, check, plot_panels

W = H = 1024


def role_write(fmt: str, dtype: str, n: int, pipe: str) -> None:
    import numpy as np

    frame = (np.arange(W * H, dtype=np.uint32) % 251).astype(dtype).reshape(H, W)
    if fmt == "raw":
        from tvtools.frames.streams import enlarge_pipe

        if pipe == "big":
            enlarge_pipe(1)
        fd = sys.stdout.fileno()
        mv = memoryview(frame).cast("B")
        for _ in range(n):
            v = mv
            while v:
                v = v[os.write(fd, v):]
        return
    from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer

    h = StreamHeader.for_array(frame, fps=1000.0)
    with open_writer("-", h, format=fmt) as w:
        for i in range(n):
            w.write(Frame(frame, FrameMeta.regular(i, 1000.0)))


def role_read(fmt: str, dtype: str, pipe: str, reuse: bool = False) -> None:
    import numpy as np

    count, t_first = 0, None
    if fmt == "raw":
        from _pipe import read_raw_frames

        count, t_first = read_raw_frames(W * H * np.dtype(dtype).itemsize, big_pipe=pipe == "big")
    else:
        from tvtools.frames import open_reader

        with open_reader("-") as r:
            buf = r.header.empty_frame() if reuse else None
            while r.read(out=buf) is not None:
                count += 1
                if t_first is None:
                    t_first = time.perf_counter()
    elapsed = time.perf_counter() - t_first
    print(f"{count} {elapsed}")


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_pair(fmt: str, dtype: str, n: int, pipe: str) -> tuple[float, float]:
    """(frames/s, CPU seconds per frame of writer + reader together)."""
    me = os.path.abspath(__file__)
    cpu0 = _children_cpu()
    reuse = fmt.endswith("+buf")
    fmt = fmt.removesuffix("+buf")
    w = subprocess.Popen([sys.executable, me, "--role", "write", "--fmt", fmt, "--dtype", dtype,
                          "--frames", str(n), "--pipe", pipe], stdout=subprocess.PIPE)
    r = subprocess.run([sys.executable, me, "--role", "read", "--fmt", fmt, "--dtype", dtype, "--pipe", pipe]
                       + (["--reuse"] if reuse else []),
                       stdin=w.stdout, capture_output=True, text=True, check=True)
    w.stdout.close()
    w.wait()
    count, elapsed = r.stdout.split()
    if int(count) != n:
        raise SystemExit(f"{fmt}/{dtype}: reader got {count} of {n} frames")
    # CPU time includes both interpreters' start-up (~0.1 s each): measured, not subtracted
    return (int(count) - 1) / float(elapsed), (_children_cpu() - cpu0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", choices=["write", "read"])
    ap.add_argument("--fmt", default="tvf")
    ap.add_argument("--dtype", default="uint8")
    ap.add_argument("--pipe", default="big")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reuse", action="store_true", help=argparse.SUPPRESS)
    add_plot_option(ap)
    a = ap.parse_args()
    if a.role == "write":
        return role_write(a.fmt, a.dtype, a.frames, a.pipe)
    if a.role == "read":
        return role_read(a.fmt, a.dtype, a.pipe, a.reuse)
    check(a.plot)

    print(f"# bench/io.py: {W}x{H} frames, {a.frames} per run, median of {a.repeat}; "
          f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"{'dtype':7} {'path':26} {'frames/s':>9} {'MB/s':>8} {'vs raw (1 MiB pipe)':>20} {'CPU ms/frame':>13}")
    results = {}
    bars_fps, bars_cpu = [], []
    for dtype in ("uint8", "uint16"):
        fsize = W * H * (1 if dtype == "uint8" else 2)
        rows = [("raw", "small", "raw copy, 64 KiB pipe"), ("raw", "big", "raw copy, 1 MiB pipe"),
                ("tvf", "big", "tvf, new array per frame"), ("tvf+buf", "big", "tvf, read(out=buf)"),
                ("y4m", "big", "y4m, new array per frame"), ("y4m+buf", "big", "y4m, read(out=buf)")]
        for fmt, pipe, label in rows:
            runs, cpus = [], []
            for _ in range(a.repeat):
                n = a.frames if dtype == "uint8" else a.frames // 2
                fps, cpu = run_pair(fmt, dtype, n, pipe)
                runs.append(fps)
                cpus.append(cpu)
            fps = statistics.median(runs)
            results[(dtype, fmt, pipe)] = fps
            base = results.get((dtype, "raw", "big"))
            ratio = f"{100 * fps / base:.0f} %" if base and not fmt.startswith("raw") else ""
            print(f"{dtype:7} {label:26} {fps:9.0f} {fps * fsize / 1e6:8.0f} {ratio:>20} "
                  f"{1e3 * statistics.median(cpus):13.3f}", flush=True)
            ours = not fmt.startswith("raw")
            bars_fps.append((f"{dtype} {label}", fps * fsize / 1e6, ours, dtype))
            bars_cpu.append((f"{dtype} {label}", 1e3 * statistics.median(cpus), ours, dtype))
    if a.plot:
        plot_panels([bars_panel(bars_fps, "MB/s through the pipe (higher is better)", "throughput"),
                     bars_panel(bars_cpu, "CPU ms per frame, writer + reader (lower is better)", "CPU cost")],
                    a.plot, f"Frame formats through a pipe, {W}x{H} frames: ours (tvf, y4m) beside a raw copy")


if __name__ == "__main__":
    main()
