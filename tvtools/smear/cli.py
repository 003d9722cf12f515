"""tv-smear: image-based motion blur for stop-motion footage (paper 003).

Reads top to bottom: options -> :class:`Options`, then the background
plate (a file, or the temporal median: a first pass over a re-readable
input, the first frames of a pipe) -> open input -> header -> frame loop
through a :class:`~tvtools.smear.Smearer` (a sliding window of 3 or 5
frames) -> close -> summary on stderr.
"""

from __future__ import annotations

import math
import re
import sys
import time
from dataclasses import dataclass

import click

from tvtools.cli.common import (
    common_options,
    entry_point,
    input_option,
    log,
    output_options,
    output_stream,
    warn,
)
from tvtools.cli.progress import Progress
from tvtools.frames.errors import UserError

EXAMPLES = """\b
Examples:
  tv-capture --scene stopmotion --param fps=24 --fps 24 --exposure 0.1ms --frames 24 \\
      | tv-smear | tv-convert --dtype uint8 --gamma srgb -o blur.mp4
  tv-smear -i frames.tvf -o blurred.tvf --shutter 0.5
  tv-smear -i anim.tvf --shutter 20ms --path spline -o arcs.tvf
  tv-smear -i anim.tvf --shutter 270deg --weight comet:head=end,decay=5 -o comets.tvf
  tv-smear -i shots/ --background plate.png --foreground auto -o out_%04d.png
"""


@dataclass
class Options:
    input: str
    output: str
    format: str | None
    input_format: str | None
    shutter: str
    path: str
    background: str
    median_frames: int
    threshold: float
    min_area: int
    grow: int
    min_score: float
    search: int
    ncc: str
    refine: str
    max_correction: float
    weight: str
    foreground: str
    fill: str
    match: str
    max_residual: float
    edge_motion: str
    linearize: str
    engine: str
    threads: int | None
    quiet: bool
    parallel: str = "process"


_SHUTTER = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:e[-+]?[0-9]+)?)\s*(ms|us|µs|ns|s|deg|°)?\s*$", re.I)


def parse_shutter(text: str, period: float | None) -> float:
    """``0.5`` (fraction of the frame period), ``180deg`` (shutter angle), ``20ms`` / ``0.02s`` (seconds)
    -> seconds. The locus is known one frame period each way, so at most 2 periods."""
    m = _SHUTTER.match(text or "")
    if not m:
        raise UserError(f"--shutter {text!r}: expected a fraction of the frame period (0.5), an angle (180deg) "
                        "or a duration (20ms, 0.02s)")
    v = float(m.group(1))
    unit = (m.group(2) or "").lower()
    if not math.isfinite(v):
        raise UserError(f"--shutter {text!r} must be finite")
    if unit in ("ms", "us", "µs", "ns", "s"):
        sec = v * {"ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9, "s": 1.0}[unit]
        frac = None if period is None else sec / period
    else:
        frac = v / 360.0 if unit in ("deg", "°") else v
        if period is None:
            return 0.0  # one frame and no frame rate: nothing to smear towards
        sec = frac * period
    if frac is not None and frac > 2.0 + 1e-9:
        raise UserError(f"--shutter {text!r} is {frac:.3g} frame periods; at most 2 (the loci reach one frame "
                        "each way)")
    return sec


def read_image(path: str, what: str, shape=None):
    """The median of the frames of ``path`` (any input format), float64, checked against ``shape``."""
    import numpy as np

    from tvtools.frames import open_reader

    from .background import median_plate

    try:
        with open_reader(path) as r:
            frames = [f.data for _, f in zip(range(64), r, strict=False)]
    except FileNotFoundError:
        raise UserError(f"{what} {path}: no such file") from None
    if not frames:
        raise UserError(f"{what} {path}: no frames")
    img = np.asarray(median_plate(frames) if len(frames) > 1 else frames[0].astype(np.float64))
    if shape is not None and img.shape[:2] != tuple(shape[:2]):
        raise UserError(f"{what} {path} is {img.shape[1]}x{img.shape[0]}, the input {shape[1]}x{shape[0]}")
    if shape is not None and img.shape != tuple(shape) and not (img.ndim == 2 and len(shape) == 3
                                                                 and shape[2] == 1):
        if what == "--background":
            raise UserError(f"--background {path} has {1 if img.ndim == 2 else img.shape[2]} channels, "
                            f"the input {shape[2] if len(shape) == 3 else 1}")
    return img


class _Linear:
    """Decode an encoded stream (srgb, bt709, gamma G) to linear light and back (as tv-prefilter does)."""

    def __init__(self, header, mode: str):
        from tvtools.prefilter.transfer import Transfer, curve_name

        t = header.metadata.get("transfer")
        self.curve = None
        if mode == "no":
            return
        try:
            self.curve = curve_name(t)
        except UserError:
            if mode == "yes":
                raise
            warn(f"transfer {t!r} unknown: smearing code values")
            self.curve = None
        if mode == "yes" and self.curve is None:
            raise UserError("--linearize yes: the stream's header names no transfer curve (it is linear)")
        self.t = Transfer(self.curve, header.black_level, header.white_level) if self.curve else None

    def decode(self, data):
        return data if self.t is None else self.t.decode(data)

    def encode(self, lin, original, dtype):
        """Back to code values of ``dtype``; pixels the smear did not touch are the original codes."""
        import numpy as np

        if self.t is None:
            return lin
        same = lin == self.t.decode(original)
        code = self.t.encode(lin)
        if np.dtype(dtype).kind in "iu":
            info = np.iinfo(dtype)
            code = np.clip(np.rint(code), info.min, info.max)
        return np.where(same, original, code.astype(dtype))


def _read(r):
    """One frame of ``r`` (a :class:`StopAtError`), or None at its end, at its first error, or on Ctrl-C while
    waiting for input (then ``r.interrupted`` is set: the frames read so far are smeared and written, and the
    interrupt is raised again once they are out)."""
    if getattr(r, "interrupted", False):
        return None
    try:
        return r.read()
    except KeyboardInterrupt:
        r.interrupted = True
        return None


def run_smear(o: Options) -> None:
    import numpy as np

    from tvtools.cli.common import StopAtError
    from tvtools.frames import open_reader
    from tvtools.frames.model import Frame

    from .api import Smearer, SmearParams
    from .background import PlateSampler, estimate_plate
    from .splat import parse_weight

    weight = parse_weight(o.weight)
    with open_reader(o.input, format=o.input_format) as r0:
        r = StopAtError(r0)
        r.interrupted = False
        h = r.header
        if h.is_bayer:
            raise UserError("tv-smear needs demosaiced frames (mono or RGB); run tv-convert --demosaic first")
        lin = _Linear(h, o.linearize)
        shape = h.shape if len(h.shape) == 3 else h.shape + (1,)
        plate = None
        vr0 = float(h.white_level - h.black_level) if h.white_level > h.black_level else None
        if vr0 is None or lin.t is not None:
            vr0 = 1.0 if (lin.t is not None or np.dtype(h.np_dtype).kind == "f") else float(
                np.iinfo(h.np_dtype).max)
        from_pipe = False
        if o.background not in ("median", "mode"):
            plate = read_image(o.background, "--background", shape)
            plate = lin.decode(plate)
        elif o.input != "-":
            # a re-readable input: the plate of frames spread across the whole stream (a first pass); a stream
            # that goes bad ends this pass like a clean end: the plate of the good frames (the second pass stops
            # at the same error, after smearing them)
            sampler = PlateSampler(o.median_frames)
            with open_reader(o.input, format=o.input_format) as r1:
                for f in StopAtError(r1):
                    sampler.add(lin.decode(f.data))
            if sampler.seen:
                plate = sampler.plate(o.background, threshold=o.threshold, value_range=vr0)
                log(f"background: {o.background} of {len(sampler.frames)} of {sampler.seen} frames")
        else:
            from_pipe = True  # the plate of the first --median-frames frames (held until then; see below)
        foreground = None
        if o.foreground == "auto":
            foreground = "auto"
        elif o.foreground != "none":
            fgimg = read_image(o.foreground, "--foreground", shape)
            fg2 = fgimg if fgimg.ndim == 2 else fgimg.max(axis=2)
            foreground = fg2 > 0.5 * float(fg2.max()) if fg2.max() > 0 else np.zeros(fg2.shape, bool)
        period = 1.0 / h.fps if h.fps else None
        buffered = []  # frames read and not yet pushed
        first = _read(r)
        if first is not None:
            buffered.append(first)
            if period is None:
                second = _read(r)
                if second is not None:
                    buffered.append(second)
                    period = second.meta.t_mid - first.meta.t_mid
                    if not period > 0:
                        period = None
        if first is None:
            if r.interrupted:
                raise KeyboardInterrupt
            r.raise_error()
            out_h = h.with_history("tv-smear", {"shutter": o.shutter})
            with output_stream(o.output, out_h, format=o.format):
                pass
            warn("no input frames")
            return
        s = parse_shutter(o.shutter, period)
        value_range = float(h.white_level - h.black_level) if h.white_level > h.black_level else None
        params = SmearParams(shutter=s, path=o.path, threshold=o.threshold, value_range=value_range,
                             min_area=o.min_area, grow=o.grow, min_score=o.min_score, search=o.search, ncc=o.ncc,
                             refine=o.refine,
                             max_correction=o.max_correction, weight=weight, foreground=foreground, fill=o.fill,
                             match=o.match, max_residual=o.max_residual, engine=o.engine, threads=o.threads,
                             edge_motion=o.edge_motion, parallel=o.parallel)
        out_h = h.with_history("tv-smear", {"shutter_s": s, "shutter": o.shutter, "path": o.path,
                                            "threshold": o.threshold, "weight": weight.spec(), "refine": o.refine,
                                            "fill": o.fill, "match": o.match, "max_residual": o.max_residual,
                                            "edge_motion": o.edge_motion,
                                            "background": o.background,
                                            "foreground": o.foreground})
        pending = {}
        t_start = time.perf_counter()
        # the output (its header) is open from the first frame on, also while a pipe's plate frames are held
        with output_stream(o.output, out_h, format=o.format) as w, \
                Progress(r.n_frames, quiet=o.quiet, label="frames") as prog:
            if from_pipe:
                while len(buffered) < o.median_frames and (f := _read(r)) is not None:
                    buffered.append(f)
                plate = estimate_plate([lin.decode(f.data) for f in buffered], o.background,
                                       threshold=o.threshold, value_range=vr0)
                log(f"background: {o.background} of the first {len(buffered)} frames")
            if plate is None:
                plate = lin.decode(first.data).astype(np.float64)
            sm = Smearer(plate, params, dtype=np.float64 if lin.t is not None else h.np_dtype)

            def emit(outs):
                for arr, _t in outs:
                    src = pending.pop(min(pending))
                    data = lin.encode(arr, src.data, h.np_dtype) if lin.t is not None else arr
                    meta = src.meta.copy(t_start=src.meta.t_mid - 0.5 * s, t_end=src.meta.t_mid + 0.5 * s,
                                         tags={**src.meta.tags, "shutter": s, "exposure_in": src.meta.exposure})
                    w.write(Frame(np.ascontiguousarray(data.reshape(src.data.shape)), meta))
                    prog.update()

            def frames():
                yield from buffered
                buffered.clear()
                while (f := _read(r)) is not None:
                    yield f

            try:
                for f in frames():
                    pending[sm.count] = f
                    emit(sm.push(lin.decode(f.data), f.meta.t_mid))
            except UserError:
                emit(sm.finish())  # frames already computed reach downstream before the error
                raise
            # a clean end, the first stream error or Ctrl-C while waiting for input: every output the frames
            # read determine, then the error (no end record) or the interrupt (the output finished)
            emit(sm.finish())
            if r.interrupted:
                raise KeyboardInterrupt
            r.raise_error()
    st = sm.stats
    el = time.perf_counter() - t_start
    sec = st.seconds
    mean_score = float(np.mean(st.scores)) if st.scores else float("nan")
    log(f"{st.frames} frames ({st.static_frames} static, copied), shutter {s * 1e3:.4g} ms, {st.blobs} blob "
        f"trackings ({st.matched} matched, mean NCC {mean_score:.3f}); {el:.3f} s: segment {sec['segment']:.2f}, "
        f"track {sec['track']:.2f}, flow correction {sec['correct']:.2f}, smear {sec['smear']:.2f}")
    if o.foreground == "auto" and sm.fg.any():
        log(f"automatic foreground mask: {int(sm.fg.sum())} occluder pixels")


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@input_option
@output_options
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format (default: detected).")
@click.option("--shutter", default="0.5", show_default=True, metavar="S",
              help="Virtual shutter centred on each frame: a fraction of the frame period (0.5: 180 degrees), "
                   "an angle (270deg) or a duration (20ms, 0.02s); at most 2 periods.")
@click.option("--path", type=click.Choice(["linear", "spline"]), default="linear", show_default=True,
              help="Pixel loci between frames: straight, or Catmull-Rom through the neighbouring frames (arcs).")
@click.option("--background", default="mode", show_default=True, metavar="mode|median|FILE",
              help="Background plate: the per-pixel temporal mode, the median, or an image/stream FILE "
                   "(median of its frames).")
@click.option("--median-frames", type=int, default=50, show_default=True, metavar="N",
              help="Frames in the median: spread over the whole input if it is a file, the first N of a pipe.")
@click.option("--threshold", type=float, default=0.078, show_default=True, metavar="FRACTION",
              help="Moving pixels: grayscale difference from the plate above this fraction of the range.")
@click.option("--min-area", type=int, default=16, show_default=True, metavar="PX",
              help="Blobs smaller than this are noise: neither tracked nor smeared.")
@click.option("--grow", type=int, default=1, show_default=True, metavar="PX",
              help="Grow each blob by PX pixels (its soft outline moves with it).")
@click.option("--min-score", type=float, default=0.5, show_default=True,
              help="A blob whose best NCC is lower has no match (its motion comes from the other side).")
@click.option("--search", type=int, default=128, show_default=True, metavar="PX",
              help="Largest blob displacement between frames: the template search is local to it (0: global).")
@click.option("--ncc", type=click.Choice(["zero-mean", "plain"]), default="zero-mean", show_default=True,
              help="Template matching score: zero-mean NCC, or the paper's Eq. 4 as printed.")
@click.option("--refine", type=click.Choice(["fast", "balanced", "accurate", "none"]), default="fast",
              show_default=True, help="Flow correction of the rigid motion by TV-L1 (tv-aeiflow preset), or none.")
@click.option("--max-correction", type=float, default=8.0, show_default=True, metavar="PX",
              help="Largest flow correction of a rigid destination.")
@click.option("--weight", default="box", show_default=True, metavar="SPEC",
              help="Shutter weighting: box, or comet[:head=end|start][,decay=D] for stylised streaks.")
@click.option("--foreground", default="none", show_default=True, metavar="none|auto|FILE",
              help="Occluders moving pixels are not smeared over: none, detected (auto), or a mask image.")
@click.option("--match", type=click.Choice(["frame", "moving"]), default="frame", show_default=True,
              help="Match each blob against the next frame (masked NCC) or its moving image (Eq. 4 literally).")
@click.option("--max-residual", type=float, default=0.02, show_default=True, metavar="FRACTION",
              help="Photometric check of each blob's motion: median |a(x) - b(x')| over its pixels at most this "
                   "fraction of the range and below no motion's, else static or unknown.")
@click.option("--edge-motion", type=click.Choice(["across", "full"]), default="across", show_default=True,
              help="Smear only the motion across straight edges where pixels travel up to 1-2 px per half shutter "
                   "(along them it only resamples the edge; pixels travelling under 0.5 px are copied), or every "
                   "pixel's full motion (Eq. 5 as printed).")
@click.option("--fill", type=click.Choice(["neighbours", "plate", "frame"]), default="neighbours", show_default=True,
              help="What a moving pixel uncovers for the rest of the shutter: the background as the previous or "
                   "next frame shows it (else the frame), the plate, or the frame itself.")
@click.option("--linearize", type=click.Choice(["auto", "yes", "no"]), default="auto", show_default=True,
              help="Smear in linear light when the header names a transfer curve (srgb, bt709, gamma G).")
@click.option("--engine", type=click.Choice(["numba", "numpy"]), default="numba", show_default=True,
              help="Eq. 5 kernel, or its slow numpy reference.")
@click.option("--threads", type=int, default=None,
              help="Threads of the tracking and its flow correction (default: the cores); with more than one, "
                   "both directions of a pair at once, each with half of them; the output does not depend on it.")
@click.option("--parallel", type=click.Choice(["process", "thread"]), default="process", show_default=True,
              help="With more than one thread, track the second direction of each pair in a worker process (its "
                   "own Python interpreter: 1.3-1.4x faster on 2 cores) or in a thread; the output does not "
                   "depend on it.")
@common_options
def cli(input_, output, format_, input_format, shutter, path, background, median_frames, threshold, min_area, grow,
        min_score, search, ncc, refine, max_correction, weight, foreground, match, max_residual, edge_motion, fill,
        linearize, engine, threads, parallel, quiet, debug):
    """Image-based motion blur for stop-motion footage: track the moving
    blobs between frames and smear each moving pixel along its locus for a
    virtual shutter (Brostow and Essa). One output frame per input frame."""
    if not (math.isfinite(threshold) and 0 < threshold < 1):
        raise UserError("--threshold must be a fraction in (0, 1)")
    if median_frames < 1:
        raise UserError("--median-frames must be at least 1")
    if min_area < 1 or grow < 0:
        raise UserError("--min-area must be >= 1 and --grow >= 0")
    if not -1 <= min_score <= 1:
        raise UserError("--min-score must be in [-1, 1]")
    if not (math.isfinite(max_correction) and max_correction >= 0):
        raise UserError("--max-correction must be >= 0")
    if search < 0:
        raise UserError("--search must be >= 0 (0: the whole frame)")
    if not (math.isfinite(max_residual) and max_residual > 0):
        raise UserError("--max-residual must be > 0")
    if threads is not None and threads < 1:
        raise UserError("--threads must be at least 1")
    from .splat import parse_weight

    parse_weight(weight)
    parse_shutter(shutter, 1.0)  # the syntax and range now; seconds once the frame period is known
    if output == "-" and sys.stdout.isatty():
        raise UserError("refusing to write binary frames to a terminal; use -o FILE or a pipe")
    run_smear(Options(input=input_, output=output, format=format_, input_format=input_format, shutter=shutter,
                      path=path, background=background, median_frames=median_frames, threshold=threshold,
                      min_area=min_area, grow=grow, min_score=min_score, search=search, ncc=ncc, refine=refine,
                      max_correction=max_correction, weight=weight, foreground=foreground, fill=fill, match=match,
                      max_residual=max_residual, edge_motion=edge_motion,
                      linearize=linearize, engine=engine, threads=threads, quiet=quiet,
                      parallel=parallel))


main = entry_point(cli, "tv-smear")

if __name__ == "__main__":  # pragma: no cover
    main()
