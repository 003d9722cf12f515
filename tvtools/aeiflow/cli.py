"""tv-aeiflow: motion fields and occlusion timing from alternate exposure
images (short, long, short), or two-frame TV-L1 optical flow.

Reads top to bottom: options -> :class:`Options`; then open the inputs ->
frames in unit intensity -> one solve per short-long-short triple (or per
frame pair in ``--mode tvl1``) -> write the fields (npz, .flo, PNG) and,
if asked, interpolated frames as a stream.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field

import click

from tvtools.cli.common import common_options, entry_point, log, output_stream, warn
from tvtools.cli.progress import Progress
from tvtools.frames.errors import UserError

EXAMPLES = """\b
Examples:
  tv-aeiflow short1.png long.png short2.png -o flow.npz --png flow.png
  tv-capture --scene square --program alternate --frames 3 -o aei.tvf
  tv-aeiflow aei.tvf -o flow.npz --flo flow --png flow.png --interpolate 8 --frames-output slow.tvf
  tv-capture --scene translate --program alternate --frames 9 | tv-aeiflow -o flow%02d.npz --interpolate 4 > slow.tvf
  tv-aeiflow --mode tvl1 frame10.png frame11.png -o flow.npz --flo flow.flo --png flow.png
"""

PNG_FIELDS = ("forward", "backward", "w1", "w2")


@dataclass
class Options:
    """Everything the user asked for, parsed."""

    inputs: list[str]
    mode: str = "aei"
    output: str | None = None
    flo: str | None = None
    png: str | None = None
    png_field: str = "forward"
    arrows: int = 16
    max_flow: float | None = None
    interpolate: int | None = None
    times: list[float] | None = None
    occlusion: bool = True
    frames_output: str | None = None
    format: str | None = None
    preset: str = "balanced"
    solver: dict = field(default_factory=dict)
    gaps: tuple[float, float] | None = None
    gain: str = "auto"
    linear: bool = False
    threads: int | None = None
    quiet: bool = False


# -- inputs -----------------------------------------------------------------------

class Image:
    """One input frame: unit (linear unless it is tvl1 mode on sRGB input)
    intensities (H, W) or (H, W, 3), its metadata and whether its exposure
    window is real."""

    def __init__(self, data, meta, timed: bool, source: str):
        self.data = data
        self.meta = meta
        self.timed = timed
        self.source = source


def srgb_to_linear(x):
    import numpy as np

    x = np.clip(x, 0.0, None)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def to_unit_image(data, header, o: Options):
    """Frame samples -> float32 unit intensities (black 0, white 1); Bayer
    demosaiced; sRGB decoded to linear light in AEI mode (the blur model
    adds light) unless ``--linear``."""
    import numpy as np

    from tvtools.frames import ops

    v = ops.to_unit(data.astype(np.float64), header.black_level, header.white_level)
    if header.is_bayer:
        v = ops.demosaic_bilinear(v, header.bayer_pattern)
    v = v.astype(np.float32)
    if o.mode == "aei" and not o.linear and str(header.metadata.get("transfer", "")).lower() == "srgb":
        v = srgb_to_linear(v)
    return v


def _timed(header, meta) -> bool:
    return not header.metadata.get("exposure_assumed") and meta.t_end > meta.t_start


def read_stream(path: str, o: Options):
    """Yield :class:`Image` for every frame of ``path``, and the header first."""
    from tvtools.frames import open_reader

    with open_reader(path, nonfinite="error") as r:
        yield r.header
        for f in r:
            yield Image(to_unit_image(f.data, r.header, o), f.meta, _timed(r.header, f.meta), path)


def read_single(path: str, o: Options):
    it = read_stream(path, o)
    header = next(it)
    img = next(it, None)
    if img is None:
        raise UserError(f"{path}: no frames")
    if next(it, None) is not None:
        warn(f"{path}: has more than one frame; using the first")
    it.close()
    return header, img


def exposure_kind(img: Image) -> str | None:
    tag = img.meta.tags.get("exposure") if isinstance(img.meta.tags, dict) else None
    return tag if tag in ("short", "long") else None


# -- the work -----------------------------------------------------------------------

@dataclass
class Triple:
    index: int
    short1: Image
    long: Image
    short2: Image


def gain_and_gaps(t: Triple, o: Options):
    """(tau1, tau2, long gain, how it was obtained)."""
    import numpy as np

    from .api import gaps_from_meta, long_gain_from_meta

    timed = t.short1.timed and t.long.timed and t.short2.timed
    if o.gaps is not None:
        tau1, tau2 = o.gaps
        gap_how = "--gaps"
    elif timed:
        tau1, tau2 = gaps_from_meta(t.short1.meta, t.long.meta, t.short2.meta)
        gap_how = "exposure metadata"
    else:
        tau1, tau2 = 0.0, 0.0
        gap_how = "no exposure metadata: taken as 0"
    g = o.gain
    if g == "auto":
        g = "metadata" if timed else "none"
    if g == "metadata":
        if not timed:
            raise UserError("--gain metadata needs frames with exposure windows (t_start < t_end)")
        k = long_gain_from_meta(t.short1.meta, t.long.meta, t.short2.meta)
        how = (f"exposure metadata: short {1e3 * t.short1.meta.exposure:.4g} ms x gain {t.short1.meta.gain:.4g}, "
               f"long {1e3 * t.long.meta.exposure:.4g} ms x gain {t.long.meta.gain:.4g}")
    elif g == "match":
        m_short = 0.5 * (float(np.mean(t.short1.data)) + float(np.mean(t.short2.data)))
        m_long = float(np.mean(t.long.data))
        if not m_long > 0:
            raise UserError("--gain match: the long image is black")
        k = m_short / m_long
        how = "matched means"
    elif g == "none":
        k, how = 1.0, "none: taken as brightness-matched"
    else:
        k, how = float(g), "--gain"
    return tau1, tau2, k, f"gaps tau1={tau1:.4g}, tau2={tau2:.4g} ({gap_how}); long image x{k:.4g} ({how})"


def _name(pattern: str | None, index: int, count_known_single: bool, suffix: str = "") -> str | None:
    """Output path for triple ``index``: printf pattern, or the plain name
    for a single result, or name-NNNN for several."""
    if pattern is None:
        return None
    if "%" in pattern:
        try:
            return pattern % index
        except (TypeError, ValueError):
            raise UserError(f"output pattern {pattern!r} needs one %d for the triple/pair number") from None
    if count_known_single:
        return pattern
    root, ext = os.path.splitext(pattern)
    return f"{root}-{index:04d}{ext or suffix}"


def write_flo_files(prefix: str, fields: dict) -> list[str]:
    from tvtools.frames.flo import write_flo

    base = prefix[:-4] if prefix.endswith(".flo") else prefix
    written = []
    for name, f in fields.items():
        path = f"{base}.{name}.flo"
        write_flo(path, f)
        written.append(path)
    return written


def write_png(path: str, flow, o: Options) -> None:
    import imageio.v3 as iio

    from .colour import flow_image

    try:
        iio.imwrite(path, flow_image(flow, o.max_flow, o.arrows))
    except OSError as exc:
        raise UserError(f"{path}: cannot write ({exc})") from None


def solve_triple(t: Triple, o: Options):
    import numpy as np

    from .api import aei_flow

    tau1, tau2, k, statement = gain_and_gaps(t, o)
    res = aei_flow(t.short1.data, t.long.data, t.short2.data, tau1=tau1, tau2=tau2, long_gain=k, preset=o.preset,
                   threads=o.threads, **o.solver)
    vis = res.info.visited_fraction
    log(f"triple {t.index}: {statement}; {res.info.seconds:.2f} s, {100 * vis:.0f}% of tile-iterations visited")
    if not all(np.isfinite(a).all() for a in (res.w1, res.w2, res.s, res.forward, res.backward)):
        raise RuntimeError("non-finite flow")  # a bug: the solver guarantees finite output
    return res


def interpolation_times(res, o: Options) -> list[tuple[float, float]]:
    """(normalised time t, fraction I1 -> I2) of each frame to interpolate:
    --times, or the fractions k / N, k < N (the caller adds the final I2)."""
    if o.times is not None:
        return [(t, res.time_fraction(t)) for t in o.times]
    n = o.interpolate
    fracs = [k / n for k in range(n)]
    total = 1.0 + res.tau1 + res.tau2
    return [(f * total - res.tau1, f) for f in fracs]


class FrameSink:
    """The interpolated frames' output stream, opened on the first frame."""

    def __init__(self, o: Options, header):
        self.o = o
        self.inh = header
        self.ctx = None
        self.writer = None
        self.count = 0

    def write(self, data, t_abs: float, tags: dict) -> None:
        import numpy as np

        from tvtools.frames.model import Frame, FrameMeta

        if self.writer is None:
            from tvtools.cli.common import stdout_is_terminal_for_frames

            dest = self.o.frames_output or "-"
            stdout_is_terminal_for_frames(dest)
            channels = 3 if data.ndim == 3 else 1
            meta = dict(self.inh.metadata)
            meta.pop("transfer", None)
            meta.pop("transfer_assumed", None)
            h = self.inh.with_history("tv-aeiflow", {"interpolate": self.o.interpolate, "times": self.o.times,
                                                    "occlusion": self.o.occlusion, "preset": self.o.preset},
                                      channels=channels, layout="rgb" if channels == 3 else "mono",
                                      dtype="float32", black_level=0.0, white_level=1.0, fps=None)
            h.metadata = {**meta, "history": h.metadata.get("history", []), "aeiflow": "interpolated frames (Eq. 9)"}
            self.ctx = output_stream(dest, h, format=self.o.format)
            self.writer = self.ctx.__enter__()
        arr = np.ascontiguousarray(data, np.float32)
        self.writer.write(Frame(arr, FrameMeta(index=self.count, t_start=t_abs, t_end=t_abs, tags=tags)))
        self.count += 1

    def close(self, exc=None) -> None:
        if self.ctx is not None:
            if exc is None:
                self.ctx.__exit__(None, None, None)
            else:
                self.ctx.__exit__(type(exc), exc, exc.__traceback__)
            self.ctx = None


def emit_fields(index: int, single: bool, arrays: dict, flows: dict, o: Options, collected: list) -> None:
    import numpy as np

    if o.output is not None:
        if "%" in o.output:
            path = _name(o.output, index, single)
            try:
                np.savez(path, **arrays)
            except OSError as exc:
                raise UserError(f"{path}: cannot write ({exc})") from None
        else:
            collected.append(arrays)
    if o.flo:
        write_flo_files(_name(o.flo, index, single), flows)
    if o.png:
        if o.png_field not in flows:
            raise UserError(f"--png-field {o.png_field} is not a field of this mode ({', '.join(flows)})")
        write_png(_name(o.png, index, single, ".png"), flows[o.png_field], o)


def save_collected(o: Options, collected: list) -> None:
    import numpy as np

    if not collected or o.output is None or "%" in o.output:
        return
    if len(collected) == 1:
        out = collected[0]
        try:
            np.savez(o.output, **out)
        except OSError as exc:
            raise UserError(f"{o.output}: cannot write ({exc})") from None
        return
    keys = [k for k in collected[0] if k != "params" and all(k in c for c in collected)]
    out = {k: np.stack([c[k] for c in collected]) for k in keys}
    if "params" in collected[0]:  # AEI fields carry their parameters; two-frame flows have none
        out["params"] = collected[0]["params"]
    try:
        np.savez(o.output, **out)
    except OSError as exc:
        raise UserError(f"{o.output}: cannot write ({exc})") from None


def aei_triples(o: Options):
    """The (header, triples) of the inputs: three files, or one stream."""
    if len(o.inputs) == 3:
        h1, s1 = read_single(o.inputs[0], o)
        _, lg = read_single(o.inputs[1], o)
        _, s2 = read_single(o.inputs[2], o)
        return h1, iter([Triple(0, s1, lg, s2)]), True
    it = read_stream(o.inputs[0], o)
    header = next(it)

    def triples():
        prev_short = None
        long = None
        k = 0
        pos = 0
        for img in it:
            kind = exposure_kind(img) or ("short" if pos % 2 == 0 else "long")
            pos += 1
            if kind == "short":
                if prev_short is not None and long is not None:
                    yield Triple(k, prev_short, long, img)
                    k += 1
                elif prev_short is not None:
                    warn(f"frame {img.meta.index}: two short exposures in a row; starting a new triple")
                prev_short, long = img, None
            else:
                if prev_short is None:
                    warn(f"frame {img.meta.index}: a long exposure without a short one before it; skipped")
                    continue
                if long is not None:
                    warn(f"frame {img.meta.index}: two long exposures in a row; starting again")
                    prev_short = None
                    long = None
                    continue
                long = img
        if k == 0:
            raise UserError(f"{o.inputs[0]}: no short-long-short triple in the stream "
                            "(frames tagged exposure short/long, or alternating from a short one)")

    return header, triples(), False


def run_aei(o: Options) -> None:
    header, triples, single = aei_triples(o)
    sink = FrameSink(o, header) if (o.interpolate or o.times) else None
    collected: list = []
    try:
        last = None
        error = None
        with Progress(None, label="triples", quiet=o.quiet or single) as prog:
            while True:
                try:
                    t = next(triples)
                    res = solve_triple(t, o)
                except StopIteration:
                    break
                except UserError as exc:  # the input went bad: the good triples' output is finished first
                    error = exc
                    break
                _finish_triple(t, res, o, sink, collected, single)
                last = (t, res)
                prog.update()
        if sink is not None and last is not None and o.interpolate and error is None:
            _interpolate(*last, o, sink, [(1.0 + last[1].tau2, 1.0)])  # the last triple ends on its I2
        if error is None or collected:  # the fields of the good triples are kept too
            save_collected(o, collected)
        if error is not None:
            raise error
    except BaseException as exc:
        if sink is not None:
            sink.close(exc)
        raise
    if sink is not None:
        sink.close()
        log(f"{sink.count} interpolated frames written")


def _finish_triple(t: Triple, res, o: Options, sink, collected, single: bool) -> None:
    """Write one triple's fields and its interpolated frames (the frames go
    out at once: a later error keeps them)."""
    import numpy as np

    arrays = res.arrays()
    if t.short1.timed and t.long.timed and t.short2.timed:
        for name, img in (("short1", t.short1), ("long", t.long), ("short2", t.short2)):
            arrays[f"window_{name}"] = np.array([img.meta.t_start, img.meta.t_end])
    flows = {"forward": res.forward, "backward": res.backward, "w1": res.w1, "w2": res.w2}
    emit_fields(t.index, single, arrays, flows, o, collected)
    if sink is not None:
        _interpolate(t, res, o, sink, interpolation_times(res, o))


def _interpolate(t: Triple, res, o: Options, sink, times) -> None:
    a, b = t.short1.data, t.short2.data
    if a.ndim != b.ndim:
        raise UserError("the short images differ in colour layout")
    timed = t.short1.timed and t.short2.timed
    t1 = t.short1.meta.t_mid if timed else float(t.index)
    t2 = t.short2.meta.t_mid if timed else float(t.index + 1)
    for tn, frac in times:
        img = res.interpolate(a, b, tn, occlusion=o.occlusion)
        sink.write(img, t1 + frac * (t2 - t1), {"interpolated": True, "t": tn, "fraction": frac,
                                                "triple": t.index})


def run_tvl1(o: Options) -> None:
    import time

    from .api import tvl1_flow

    if o.interpolate or o.times:
        raise UserError("--interpolate and --times need --mode aei (the occlusion times come from the long image)")
    if len(o.inputs) == 2:
        _, a = read_single(o.inputs[0], o)
        _, b = read_single(o.inputs[1], o)
        pairs = iter([(0, a, b)])
        single = True
    else:
        it = read_stream(o.inputs[0], o)
        next(it)

        def gen():
            prev = None
            for k, img in enumerate(it):
                if prev is not None:
                    yield k - 1, prev, img
                prev = img

        pairs = gen()
        single = False
    collected: list = []
    n = 0
    with Progress(None, label="pairs", quiet=o.quiet or single) as prog:
        for k, a, b in pairs:
            t0 = time.perf_counter()
            flow, info = tvl1_flow(a.data, b.data, preset=o.preset, threads=o.threads, return_info=True,
                                   **{key: v for key, v in o.solver.items() if key not in ("beta", "lam", "s_step", "occ_refine")})
            log(f"pair {k}: {time.perf_counter() - t0:.2f} s, "
                f"{100 * info.visited_fraction:.0f}% of tile-iterations visited")
            emit_fields(k, single, {"flow": flow, "forward": flow}, {"forward": flow}, o, collected)
            n += 1
            prog.update()
    if n == 0:
        raise UserError(f"{o.inputs[0]}: needs at least two frames")
    save_collected(o, collected)


def parse_floats(text: str | None, what: str, count: int | None = None) -> list[float] | None:
    if text is None:
        return None
    import math

    try:
        vals = [float(x) for x in text.replace(";", ",").split(",") if x.strip()]
    except ValueError:
        raise UserError(f"{what}: {text!r} is not a comma-separated list of numbers") from None
    if not vals or (count is not None and len(vals) != count) or not all(math.isfinite(v) for v in vals):
        raise UserError(f"{what}: {text!r} needs {count or 'one or more'} finite numbers")
    return vals


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("inputs", nargs=-1, metavar="[SHORT1 LONG SHORT2 | STREAM | I0 I1]")
@click.option("-i", "--input", "input_", default=None, metavar="IN",
              help="A stream of alternate exposures (or of frames, --mode tvl1); - is stdin.")
@click.option("-o", "--output", default=None, metavar="FLOW.npz",
              help="The fields as .npz (w1, w2, s, forward, backward); %d: one file per triple.")
@click.option("--mode", type=click.Choice(["aei", "tvl1"]), default="aei", show_default=True,
              help="aei: short, long, short; tvl1: two-frame TV-L1.")
@click.option("--preset", type=click.Choice(["fast", "balanced", "accurate", "paper"]), default="balanced",
              show_default=True, help="Iteration budgets (paper: 5 levels, 10 warps, 10 iterations).")
@click.option("--alpha", type=float, default=None, help="TV weight of the flows.")
@click.option("--beta", type=float, default=None, help="aei: TV weight of the occlusion time s.")
@click.option("--lambda", "lam", type=float, default=None, help="aei: weight of brightness constancy (Eq. 11).")
@click.option("--theta", type=float, default=None, help="Coupling of the alternating scheme.")
@click.option("--levels", type=int, default=None, help="Pyramid levels (default: from size and --max-motion).")
@click.option("--factor", type=float, default=None, help="Pyramid scale factor (0.5).")
@click.option("--max-motion", type=float, default=None, metavar="PX",
              help="Expected largest motion in px (per long exposure in aei mode); sets the depth.")
@click.option("--warps", type=int, default=None, help="Warps per level (at most).")
@click.option("--iterations", type=int, default=None, help="Inner iterations per warp (at most).")
@click.option("--tol", type=float, default=None, metavar="PX", help="Stop inner iterations below this RMS update.")
@click.option("--s-step", type=click.Choice(["search", "descent"]), default=None,
              help="aei: pointwise step of s (exact search, or the paper's descent).")
@click.option("--edge", type=float, default=None,
              help="Edge weighting of the TV, exp(-A |grad I|^0.8) (0: plain TV; aei: w1 on I1's edges, w2 on I2's, "
                   "where the gap is <= 0.05, default 3 in fast and balanced, 0 in accurate and paper; tvl1: default 5).")
@click.option("--occ-refine/--no-occ-refine", default=None,
              help="aei: the occlusion post-pass after the solve (default: on in accurate only; skipped when a gap "
                   "exceeds 0.05 long exposures).")
@click.option("--gaps", default=None, metavar="T1,T2",
              help="aei: gaps before and after the long exposure in units of it (default: from metadata, else 0).")
@click.option("--gain", default="auto", show_default=True, metavar="auto|metadata|match|none|K",
              help="aei: normalisation of the long image to the short ones' brightness.")
@click.option("--linear", is_flag=True, help="Treat sRGB-tagged input as linear (no decoding).")
@click.option("--flo", default=None, metavar="PREFIX", help="Write PREFIX.forward.flo etc. (Middlebury .flo).")
@click.option("--png", default=None, metavar="FILE.png", help="Colour-coded flow (Middlebury wheel) with arrows.")
@click.option("--png-field", type=click.Choice(PNG_FIELDS), default="forward", show_default=True,
              help="Which field the PNG shows.")
@click.option("--arrows", type=int, default=16, show_default=True, metavar="PX",
              help="Arrow spacing on the PNG (0: none).")
@click.option("--max-flow", type=float, default=None, metavar="PX", help="PNG: magnitude shown saturated.")
@click.option("--interpolate", type=int, default=None, metavar="N",
              help="aei: N frames per triple from I1 towards I2 (Eq. 9) to the frame output.")
@click.option("--times", default=None, metavar="T,...",
              help="aei: interpolate at these normalised times (0..1: the long exposure).")
@click.option("--no-occlusion", is_flag=True, help="Interpolate by blending, ignoring the occlusion times.")
@click.option("--frames-output", default=None, metavar="OUT", help="Interpolated frames' output; - (default) is stdout.")
@click.option("--format", "format_", default=None, metavar="NAME", help="Format of the frame output.")
@click.option("--threads", type=int, default=None, help="Numba threads, at most (default: all cores; per pyramid level one where a timed warp shows it is faster).")
@common_options
def cli(inputs, input_, output, mode, preset, alpha, beta, lam, theta, levels, factor, max_motion, warps, iterations,
        tol, s_step, edge, occ_refine, gaps, gain, linear, flo, png, png_field, arrows, max_flow, interpolate, times,
        no_occlusion, frames_output, format_, threads, quiet, debug):
    """Estimate motion fields w1, w2 and occlusion times s from a short, a
    long and a short exposure (Sellent et al.), or two-frame TV-L1 flow."""
    inputs = list(inputs)
    if input_ is not None:
        inputs = [input_] + inputs
    if not inputs:
        inputs = ["-"]
    want = {"aei": (1, 3), "tvl1": (1, 2)}[mode]
    if len(inputs) not in want:
        raise UserError(f"--mode {mode} takes {' or '.join(map(str, want))} inputs, got {len(inputs)}")
    if interpolate is not None and interpolate < 1:
        raise UserError("--interpolate needs N >= 1")
    if interpolate and times:
        raise UserError("give --interpolate or --times, not both")
    if arrows < 0:
        raise UserError("--arrows must be >= 0")
    if threads is not None and threads < 1:
        raise UserError("--threads must be >= 1")
    g = gain.strip().lower()
    if g not in ("auto", "metadata", "match", "none"):
        try:
            k = float(g)
        except ValueError:
            raise UserError(f"--gain {gain!r}: expected auto, metadata, match, none or a factor") from None
        if not (k > 0 and k < float("inf")):
            raise UserError("--gain factor must be positive")
    gp = parse_floats(gaps, "--gaps", 2)
    if gp is not None and min(gp) < 0:
        raise UserError("--gaps must be >= 0")
    solver = {k: v for k, v in dict(alpha=alpha, beta=beta, lam=lam, theta=theta, levels=levels, factor=factor,
                                    max_motion=max_motion, warps=warps, iterations=iterations, tol=tol,
                                    s_step=s_step, edge=edge, occ_refine=occ_refine).items() if v is not None}
    o = Options(inputs=inputs, mode=mode, output=output, flo=flo, png=png, png_field=png_field, arrows=arrows,
                max_flow=max_flow, interpolate=interpolate, times=parse_floats(times, "--times"),
                occlusion=not no_occlusion, frames_output=frames_output, format=format_, preset=preset,
                solver=solver, gaps=tuple(gp) if gp else None, gain=g, linear=linear, threads=threads, quiet=quiet)
    if not (o.output or o.flo or o.png or o.interpolate or o.times):
        raise UserError("nothing to write: give -o FLOW.npz, --flo, --png or --interpolate")
    if o.output is not None and o.output == "-":
        raise UserError("-o takes a .npz file name (frames go to --frames-output, - for stdout)")
    if "-" in inputs and (o.frames_output in (None, "-")) and (o.interpolate or o.times) and sys.stdin.isatty():
        raise UserError("reading frames from a terminal; give an input file or a pipe")
    (run_aei if mode == "aei" else run_tvl1)(o)


main = entry_point(cli, "tv-aeiflow")

if __name__ == "__main__":  # pragma: no cover
    main()
