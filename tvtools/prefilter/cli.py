"""tv-prefilter: a high-rate stream in, a lower-rate stream out, every output
frame the input convolved with a temporal kernel that may span several
output periods (000, Sec. 3-4).

Reads top to bottom: options -> :class:`Options`, then open input -> header
-> :class:`~tvtools.prefilter.Prefilter` -> frame loop (each input frame is
read straight into the filter's ring buffer) -> finish -> summary on stderr.
"""

from __future__ import annotations

import gc
import math
import sys
import time
from dataclasses import dataclass
from fractions import Fraction

import click

from tvtools.cli.common import (
    StopAtError,
    common_options,
    entry_point,
    input_option,
    log,
    output_options,
    output_stream,
    parse_duration,
    warn,
)
from tvtools.cli.progress import Progress
from tvtools.frames.errors import UserError

MAX_BATCH = 8  # tvtools.prefilter.stream.MAX_BATCH, not imported here: --help stays free of numpy (a test checks)
# Frames from a pipe or a file: one output at a time. The reader's copy into the ring bounds the run, so batches
# do not make it faster (end to end at 1 MPixel, 500 -> 60 Hz, six runs each: --batch 1 a median 1,968 input
# frames/s, --batch 8 1,880; docs/PREFILTER.md, "Batches") and they need a ring almost three times as large
# (195 MB against 69 MB). Holding outputs for full batches while the pipe has more frames was slower still
# (docs/PREFILTER.md, section 6). They pay where the frames are already in memory: the API's default is 8.
DEFAULT_BATCH = 1

EXAMPLES = """\b
Examples:
  tv-capture --scene fan --fps 500 --frames 1000 | tv-prefilter --rate 60 --kernel mitchell | tv-convert -o fan60.mp4
  tv-prefilter -i hs.tvf --rate 60 --kernel box:width=0.5 -o halfbox.tvf
  tv-prefilter -i hs.tvf --rate 60 --kernel optimal --display linear --dtype float32 -o lin.tvf
  tv-prefilter -i raw_bayer.tvf --rate 60 --black-frame dark.tvf --demosaic --dtype uint8 -o view.mp4
  tv-prefilter --kernel optimal --display linear --print-kernel
"""

KERNEL_HELP = ("Temporal kernel NAME[:k=v,...], times in output periods: point, halfbox, fullbox, box:width=W, "
               "triangle, gaussian:sigma=S, mitchell:B=1/3,C=1/3, sinc:width=6, strobe:pulses=4,width=0.05, npr, "
               "bspline:n=3, transient:alpha=5, custom:file=F, optimal (with --display).")


@dataclass
class Options:
    input: str
    output: str
    format: str | None
    input_format: str | None
    rate: float
    kernel: str
    display: str | None
    phase: float | None
    origin: float | None
    dtype: str | None
    accumulate: str
    drop_taps: float
    static_tol: float | str | None
    edges: str
    linearize: str
    demosaic: bool
    black_frame: str | None
    engine: str
    threads: int | None
    quiet: bool
    batch: int = DEFAULT_BATCH


def parse_rate(text: str) -> float:
    """``60``, ``59.94`` or ``60000/1001`` -> frames/s."""
    try:
        v = float(Fraction(text.strip())) if "/" in text else float(text)
    except (ValueError, ZeroDivisionError):
        raise UserError(f"--rate {text!r} is not a frame rate (e.g. 60 or 60000/1001)") from None
    if not (math.isfinite(v) and v > 0):
        raise UserError(f"--rate {text!r} must be positive")
    return v


def load_black_frame(path: str, shape) -> object:
    """The mean of every frame in ``path`` (float64), checked against the stream's frame shape."""
    import numpy as np

    from tvtools.frames import open_reader

    with open_reader(path) as r:
        acc, n = None, 0
        for f in r:
            d = f.data.astype(np.float64)
            acc = d if acc is None else acc + d
            n += 1
    if not n:
        raise UserError(f"--black-frame {path}: no frames")
    b = acc / n
    if b.shape != tuple(shape):
        raise UserError(f"--black-frame {path}: frames are {b.shape}, the input's {tuple(shape)}")
    return b


def show_kernel(o: Options) -> None:
    """The kernel as text on stdout: a comment header, then ``u m(u)`` rows."""
    from tvtools.prefilter.kernels import parse_kernel

    k = parse_kernel(o.kernel, o.display)
    click.echo(f"# kernel {k.spec()}  support [{k.lo:g}, {k.hi:g}] output periods  integral {k.total:.12g}  "
               f"L1 {k.l1():.6g}")
    for key in ("condition", "shifts", "coefficients_dropped_l1"):
        if key in k.info:
            click.echo(f"# {key} {k.info[key]}")
    if "coefficients" in k.info:
        c = k.info["coefficients"]
        l0 = k.info["shifts"][0]
        click.echo("# dual coefficients b_l: " + " ".join(f"{l0 + i}:{v:.6g}" for i, v in enumerate(c)))
    if k.delta:
        click.echo("0 inf")
        return
    n = int(round((k.hi - k.lo) * 64)) + 1
    u, m = k.samples(max(n, 129))
    for a, b in zip(u, m, strict=True):
        click.echo(f"{a:.6f} {b:.9g}")


def run_prefilter(o: Options) -> None:
    import os

    # Numba's OpenMP threads spin only briefly at a barrier (tvtools.openmp.quiet_spin, set by every command at
    # start-up), so they do not take the core our reader thread needs beside the kernels.
    from tvtools.prefilter.vectors import wide_vectors

    wide_vectors()  # 512-bit vectors on AVX-512 hosts: must precede the first numba import
    import numba

    from tvtools.frames import open_reader
    from tvtools.prefilter import Prefilter

    # the main thread reads the input while the kernels run: by default they get the other cores
    threads = o.threads or max(1, (os.cpu_count() or 2) - 1)
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    with open_reader(o.input, format=o.input_format) as raw:
        r = StopAtError(raw)  # a stream error ends the input: the outputs of the good frames come first
        h = r.header
        black = load_black_frame(o.black_frame, h.shape) if o.black_frame else None
        pf = Prefilter(h, o.rate, o.kernel, display=o.display, phase=o.phase, origin=o.origin, dtype=o.dtype,
                       accumulate=o.accumulate, drop_taps=o.drop_taps, static_tol=o.static_tol, edges=o.edges,
                       linearize=o.linearize, black_frame=black, demosaic=o.demosaic, engine=o.engine,
                       asynchronous=True, batch=o.batch)
        for msg in pf.warnings:
            warn(msg)
        if pf.curve is not None:
            assumed = ", assumed by the reader" if h.metadata.get("transfer_assumed") else ""
            log(f"blending in linear light (transfer {pf.curve}{assumed}; --linearize no blends code values)")
        cond = pf.kernel.info.get("condition")
        if cond is not None and cond > 1e4:
            warn(f"the display's Gram system is ill-conditioned (condition number {cond:.3g})")
        pf.warm_up()  # the kernels load while the producer starts, not at the first output
        # start-up made some 100,000 Python objects (numba, scipy) that live to the end: frozen, the cyclic
        # collector no longer walks them all (a full collection took ~0.1 s, the GIL held, stalling the reader)
        gc.freeze()
        t_first = None
        with output_stream(o.output, pf.header, format=o.format) as w, \
                Progress(r.n_frames, quiet=o.quiet, label="input frames") as prog:
            # each output is written by the worker thread as soon as it is computed, not at the next input
            # frame: a live camera pipeline sees it while the input stalls
            pf.sink = w.write
            try:
                while True:
                    f = r.read(out=pf.input_buffer())
                    if f is None:
                        break
                    if t_first is None:
                        t_first, c_first, m_first = time.perf_counter(), time.process_time(), time.thread_time()
                        w_first = pf.stats.worker_cpu
                    for out in pf.push(f.data, f.meta):
                        w.write(out)
                    prog.update()
                for out in pf.finish():
                    w.write(out)
                r.raise_error()
            except (UserError, KeyboardInterrupt):
                # the outputs already being computed reach downstream before the error (or Ctrl-C)
                for out in pf.drain():
                    w.write(out)
                raise
            finally:
                pf.close()
        elapsed = time.perf_counter() - t_first if t_first is not None else 0.0
        cpu = time.process_time() - c_first if t_first is not None else 0.0  # all threads: reader + kernels
        main_cpu = time.thread_time() - m_first if t_first is not None else 0.0  # this thread: reading, bookkeeping
        worker_cpu = pf.stats.worker_cpu - w_first if t_first is not None else 0.0  # kernels and writing
    s = pf.stats
    if s.outputs:
        rate = (s.inputs - 1) / elapsed if elapsed > 0 and s.inputs > 1 else float("nan")
        extra = ""
        if pf.static:
            extra = f", {100 * s.static_fraction:.1f}% of tiles static (tol {pf.static_tol:g})"
        log(f"{s.inputs} frames in, {s.outputs} out ({pf.kernel.spec()}, up to {s.taps_max} taps, "
            f"{s.held_max} frames held){extra}{f', {s.batched} computed in batches' if s.batched else ''}; "
            f"{elapsed:.3f} s, {rate:.0f} input frames/s"
            + (f", {1e3 * cpu / (s.inputs - 1):.3f} ms CPU per input frame" if s.inputs > 1 else "")
            + (f" (reading thread {1e3 * main_cpu / (s.inputs - 1):.3f}, worker {1e3 * worker_cpu / (s.inputs - 1):.3f})"
               if s.inputs > 1 and worker_cpu > 0 else ""))
    else:
        warn(f"{s.inputs} input frames give no complete output frame (the {pf.kernel.name} kernel spans "
             f"{(pf.hi - pf.lo) * pf.T * 1e3:.4g} ms; --edges keep emits partial ones)")
    if s.dropped_taps:
        log(f"dropped {s.dropped_taps} negligible taps (at most {s.dropped_weight_max:.3g} of an output's weight)")
    if s.empty:
        warn(f"{s.empty} output instants had no input exposure inside their kernel (gaps); none written for them")
    if s.clipped:
        warn(f"{s.clipped} output samples were clipped to the {pf.out_dtype} range (negative lobes or overshoot; "
             "--dtype float32 keeps them)")


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@input_option
@output_options
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format (default: detected).")
@click.option("--rate", default=None, metavar="HZ", help="Output frame rate, frames/s (60, 60000/1001). Required.")
@click.option("--kernel", default="mitchell", show_default=True, metavar="SPEC", help=KERNEL_HELP)
@click.option("--display", default=None, metavar="SPEC",
              help="The display's reconstruction kernel for --kernel optimal: box, linear, bspline:n=N, "
                   "transient:alpha=A, sinc:width=W.")
@click.option("--phase", type=float, default=None,
              help="Output instants at origin + (k + PHASE) T, in output periods (default: the first output's "
                   "kernel support starts at the origin).")
@click.option("--origin", default=None, metavar="TIME",
              help="Time the output grid is anchored to (default: the first input frame's start).")
@click.option("--dtype", type=click.Choice(["uint8", "uint16", "float32"]), default=None,
              help="Output sample type (default: the input's; values stay on its code scale).")
@click.option("--accumulate", type=click.Choice(["float32", "float64"]), default="float32", show_default=True,
              help="Accumulator type (float64 for kernels thousands of frames long).")
@click.option("--drop-taps", type=float, default=1e-5, show_default=True, metavar="FRACTION",
              help="Drop each output's smallest taps while their |weight| sums to at most this fraction.")
@click.option("--static-tol", default="off", show_default=True, metavar="off|auto|VALUE",
              help="Copy tiles that stayed within VALUE code values over the kernel window from the previous "
                   "output instead of recomputing them (auto: 4 sigma of the noise).")
@click.option("--edges", type=click.Choice(["drop", "keep"]), default="drop", show_default=True,
              help="drop: only outputs whose kernel support the input covers; keep: partial ones too.")
@click.option("--linearize", type=click.Choice(["auto", "yes", "no"]), default="auto", show_default=True,
              help="Filter in linear light when the header names a transfer curve (srgb, bt709, gamma G).")
@click.option("--demosaic", is_flag=True, help="Bilinear demosaic of Bayer output to RGB (after filtering).")
@click.option("--black-frame", default=None, metavar="FILE",
              help="Dark frame (mean of FILE's frames) subtracted from every output frame.")
@click.option("--engine", type=click.Choice(["numba", "numpy"]), default="numba", show_default=True,
              help="Numba kernels, or the slow float64 numpy reference.")
@click.option("--threads", type=int, default=None,
              help="Numba threads (default: all cores but one, which reads the input).")
@click.option("--batch", type=click.IntRange(1, MAX_BATCH), default=DEFAULT_BATCH, show_default=True,
              help="When outputs queue up (input faster than they are computed one by one), compute up to N "
                   f"(at most {MAX_BATCH}) together, each input frame read once for all of them; 1: one at a time "
                   "(from a pipe as fast, with a smaller ring).")
@click.option("--print-kernel", is_flag=True, help="Print the kernel as text (u in output periods, m(u)) and exit.")
@click.option("--list-kernels", is_flag=True, help="List the kernels and displays and exit.")
@common_options
def cli(input_, output, format_, input_format, rate, kernel, display, phase, origin, dtype, accumulate, drop_taps,
        static_tol, edges, linearize, demosaic, black_frame, engine, threads, batch, print_kernel, list_kernels,
        quiet, debug):
    """Temporal pre-filtering: resample a high-speed stream to RATE with an
    overlapping kernel of any shape, each input frame weighted by the kernel
    integrated over its exposure window."""
    if list_kernels:
        from tvtools.prefilter.kernels import KERNELS

        for name, text in KERNELS.items():
            click.echo(f"{name:10} {text}")
        click.echo("displays   box, linear, bspline:n=N, transient:alpha=A, sinc:width=W (for --kernel optimal)")
        return
    st: float | str | None
    s = static_tol.strip().lower()
    if s in ("off", "none", ""):
        st = None
    elif s == "auto":
        st = "auto"
    else:
        try:
            st = float(s)
        except ValueError:
            raise UserError(f"--static-tol must be off, auto or a number, got {static_tol!r}") from None
        if not st >= 0:
            raise UserError("--static-tol must be >= 0")
    if not 0 <= drop_taps < 1:
        raise UserError("--drop-taps must be in [0, 1)")
    if threads is not None and threads < 1:
        raise UserError("--threads must be at least 1")
    if phase is not None and not math.isfinite(phase):
        raise UserError("--phase must be finite")
    if display is not None and not kernel.strip().lower().startswith("optimal"):
        raise UserError("--display applies to --kernel optimal (the kernel derived from the display)")
    o = Options(input=input_, output=output, format=format_, input_format=input_format, rate=0.0, kernel=kernel,
                display=display, phase=phase, origin=_origin(origin), dtype=dtype, accumulate=accumulate,
                drop_taps=drop_taps, static_tol=st, edges=edges, linearize=linearize, demosaic=demosaic,
                black_frame=black_frame, engine=engine, threads=threads, quiet=quiet, batch=batch)
    if print_kernel:
        return show_kernel(o)
    if rate is None:
        raise UserError("give --rate HZ (the output frame rate)")
    o.rate = parse_rate(rate)
    if o.output == "-" and sys.stdout.isatty():
        raise UserError("refusing to write binary frames to a terminal; use -o FILE or a pipe")
    run_prefilter(o)


def _origin(text: str | None) -> float | None:
    if text is None:
        return None
    t = text.strip()
    if t.startswith("-"):
        v = parse_duration(t[1:])
        return -v if v is not None else None
    return parse_duration(t)


main = entry_point(cli, "tv-prefilter")

if __name__ == "__main__":  # pragma: no cover
    main()
