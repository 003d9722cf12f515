"""tv-fourier: the Fourier camera (paper 000, Sec. 5) as a command.

``tv-fourier MODE``: ``power`` (band power, or the paper's 3x3 mosaic),
``maxfreq`` (dominant band, colour-coded with a legend), ``edit`` (per-band
gains, then the inverse transform), ``spectrum`` (the complex coefficients
as .npz). Reads top to bottom: options -> :class:`Options` -> open ->
header -> chunk loop (fill the ring, slide, hand each output window to the
mode) -> close.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import click

from tvtools.cli.common import (
    StopAtError,
    common_options,
    entry_point,
    input_option,
    log,
    output_options,
    output_stream,
    stdout_is_terminal_for_frames,
    warn,
)
from tvtools.frames.errors import UserError

MODES = ("power", "maxfreq", "edit", "spectrum")

EXAMPLES = """\b
Examples:
  tv-capture --scene fan --fps 500 --frames 1000 | tv-fourier power --mosaic --log -o fan_bands.mp4
  tv-fourier maxfreq -i fan.tvf --threshold 0.01 -o fan_maxfreq.mp4
  tv-fourier edit -i fan.tvf --gain 0=0 --abs --at input | tv-convert --dtype uint8 -o motion.mp4
  tv-fourier edit -i clip.tvf --gain 1-3=2.5 --gain 8=0.5 -o boosted.tvf
  tv-fourier spectrum -i guitar.mp4 --fps 600 --window 60 --bands 4-14 -o guitar_spectrum.npz
"""

CONVENTION = ("X_k = sum_{m=0}^{W-1} w[m] (x[first_frame + m] - black_level) exp(-2 pi i k m / W); "
              "numpy rfft convention (negative exponent, unnormalised); w the periodic taper; "
              "band k centred on k * fps / W Hz")


@dataclass
class Options:
    """Everything the user asked for, as the program uses it."""

    mode: str
    input: str = "-"
    output: str = "-"
    format: str | None = None
    input_format: str | None = None
    fps: float | None = None
    window: int = 32
    hop: int | None = None
    rate: float | None = None
    bands: str | None = None
    taper: str = "rect"
    static_threshold: str = "0"
    precision: str = "single"
    nonfinite: str = "error"
    mosaic: bool = False
    scale: str = "shared"
    log_scale: bool = False
    decades: float = 6.0
    threshold: float = 0.005
    legend: bool = True
    gains: list[str] = field(default_factory=list)
    at: str = "output"
    absolute: bool = False
    quiet: bool = False


def check_mode_options(o: Options, given: set[str]) -> None:
    """Refuse options that the chosen mode does not use (one clear line)."""
    only = {
        "mosaic": {"power"}, "scale": {"power"}, "log_scale": {"power"}, "decades": {"power"},
        "threshold": {"maxfreq"}, "legend": {"maxfreq"},
        "gains": {"edit"}, "at": {"edit"}, "absolute": {"edit"},
    }
    names = {"log_scale": "--log", "gains": "--gain", "absolute": "--abs", "legend": "--legend/--no-legend"}
    for key, modes in only.items():
        if key in given and o.mode not in modes:
            flag = names.get(key, "--" + key.replace("_", "-"))
            raise UserError(f"{flag} applies to {' and '.join(sorted(modes))} only, not to {o.mode}")
    if o.mode == "edit" and "bands" in given:
        raise UserError("edit transforms exactly the bands --gain names; --bands does not apply")
    if o.mode == "edit" and not o.gains:
        raise UserError("edit needs at least one --gain BANDS=GAIN (e.g. --gain 0=0)")
    if (o.scale not in ("shared", "band")) and not _is_number(o.scale):
        raise UserError(f"--scale must be shared, band or a reference power, got {o.scale!r}")
    if o.hop is not None and o.rate is not None:
        raise UserError("give --hop or --rate, not both")
    if o.at == "input" and o.rate is not None:
        raise UserError("--at input writes every input frame; --rate does not apply (use --hop for the analysis)")


def _is_number(s: str) -> bool:
    try:
        return math.isfinite(float(s)) and float(s) > 0
    except ValueError:
        return False


class Schedule:
    """The output windows: last frames ``W - 1 + round(o * hop)``."""

    def __init__(self, window: int, hop: float):
        self.window, self.hop, self.o = window, hop, 0

    def peek(self) -> int:
        return self.window - 1 + int(math.floor(self.o * self.hop + 0.5))

    def take_before(self, count: int) -> list[int]:
        ends = []
        while self.peek() < count:
            ends.append(self.peek())
            self.o += 1
        return ends


def _npz_output(o: Options) -> bool:
    from tvtools.frames.registry import output_format

    return output_format(o.output, o.format).name == "npz" if (o.format or o.output != "-") else False


class Sink:
    """Where the outputs go: frames through tvtools' writers, or analysis
    arrays into an .npz (:class:`~tvtools.fourier.npzout.ArraysWriter`)."""

    def __init__(self):
        self.arrays = None
        self.lists: dict[str, list] = {}


def run_fourier(o: Options) -> None:
    import numpy as np

    from tvtools.cli.progress import Progress
    from tvtools.fourier import (
        Editor,
        SlidingDFT,
        band_frequencies,
        colour_code,
        dominant_band,
        input_rate_padding,
        legend_strip,
        mosaic,
        noise_threshold,
        parse_bands,
        parse_gains,
        taper_weights,
    )
    from tvtools.fourier.npzout import ArraysWriter
    from tvtools.frames import Frame, open_reader

    W = o.window
    if W < 2:
        raise UserError(f"--window must be at least 2, got {W}")
    taper_weights(o.taper, W)  # validates the name
    with open_reader(o.input, format=o.input_format, nonfinite=o.nonfinite) as raw:
        r = StopAtError(raw)  # a stream error ends the input: the windows of the good frames come first
        h = r.header
        fs = o.fps or h.fps
        ratio = (h.fps / o.fps) if (o.fps and h.fps) else None
        # the hop
        if o.hop is not None:
            if o.hop < 1:
                raise UserError(f"--hop must be at least 1, got {o.hop}")
            hop: float = float(o.hop)
        elif o.rate is not None:
            if not fs:
                raise UserError("--rate needs the input's frame rate; this input has none (give --fps)")
            if not (o.rate > 0 and o.rate <= fs):
                raise UserError(f"--rate must be in (0, {fs:g}] Hz (the input rate), got {o.rate:g}")
            hop = fs / o.rate
        elif o.mode == "edit" and o.at == "input":
            hop = float(max(1, W // 4))
        else:
            hop = max(1.0, float(round(fs / 50.0))) if fs else 10.0
        if o.mode == "edit" and o.at == "input" and hop > W:
            raise UserError(f"overlap-add needs --hop <= --window ({hop:g} > {W})")
        out_rate = fs / hop if fs else None
        # the bands
        gains: dict[int, complex] = {}
        editor = None
        if o.mode == "edit":
            gains = parse_gains(o.gains, W)
            editor = Editor(gains, W, o.taper, o.at, h.black_level, o.absolute)
            bands = editor.bands
        else:
            bands = parse_bands(o.bands, W)
            if o.mode == "maxfreq" and o.taper != "rect" and 0 not in bands:
                bands = [0] + bands  # to remove the window mean's taper leakage (dominant_band)
        span = h.white_level - h.black_level
        auto = o.static_threshold.strip().lower() == "auto"
        if o.static_threshold.strip().lower() == "off":
            tau = -1.0
        elif auto:
            tau = 0.0  # set from the first chunk's noise below
        else:
            try:
                tau = float(o.static_threshold) * span
            except ValueError:
                raise UserError(f"--static-threshold must be a fraction of the white level, auto or off, "
                                f"got {o.static_threshold!r}") from None
            if not tau >= 0:
                raise UserError("--static-threshold must be >= 0 (or off)")
        # edit: gains on the plain DFT of each window, the taper weighs the overlap-add (Editor)
        sd = SlidingDFT(h.shape, h.np_dtype, window=W, bands=bands, taper="rect" if o.mode == "edit" else o.taper,
                        offset=h.black_level, static_threshold=tau, precision=o.precision)
        freqs = band_frequencies(sd.bands, W, fs).tolist()
        info = {"mode": o.mode, "window": W, "hop": hop, "taper": o.taper, "bands": sd.bands,
                "frequency_hz": freqs if fs else None, "input_fps": fs, "convention": CONVENTION}
        params = {k: v for k, v in vars(o).items() if v not in (None, False, [], "-") and k not in ("quiet",)}
        params["gains"] = {str(b): [g.real, g.imag] for b, g in gains.items()} if gains else None
        if editor is not None:
            editor = Editor(gains, W, o.taper, o.at, h.black_level, o.absolute, span=sd.ring.shape[0] + W)
            info["gains"] = params["gains"]
            info["at"] = o.at
            info["synthesis"] = "direct" if editor.direct else "correction"

        # -- the output ---------------------------------------------------------------------------
        npz = _npz_output(o)
        sink = Sink()
        if o.mode == "spectrum" and not npz and not (o.output == "-" and o.format in (None, "npz")):
            raise UserError("spectrum writes an .npz archive: give -o NAME.npz (or - for stdout)")
        arrays_mode = o.mode == "spectrum" or (npz and o.mode in ("maxfreq",)) or \
            (npz and o.mode == "power" and not o.mosaic)
        legend = None
        if arrays_mode:
            if o.output == "-":
                stdout_is_terminal_for_frames("-")
            consts = {"bands": np.asarray(sd.bands, np.int64), "frequency_hz": np.asarray(freqs),
                      "window": np.int64(W), "hop": np.float64(hop), "taper": np.array(o.taper),
                      "fps": np.float64(fs or np.nan), "convention": np.array(CONVENTION),
                      "black_level": np.float64(h.black_level),
                      "header": np.array(json.dumps(h.with_history("tv-fourier", params).to_dict()))}
            sink.arrays = ArraysWriter(o.output, consts)
            K = len(sd.bands)
            if o.mode == "spectrum":
                sink.arrays.declare("coefficients", (K,) + h.shape, np.complex64)
            elif o.mode == "power":
                sink.arrays.declare("power", (K,) + h.shape, np.float32)
            else:
                sink.arrays.declare("band", (h.height, h.width), np.int16)
                sink.arrays.declare("rms", (h.height, h.width), np.float32)
            for k in ("first_frame", "last_frame", "t_start", "t_end"):
                sink.lists[k] = []
            out_header = None
        else:
            stdout_is_terminal_for_frames(o.output)
            changes = {"dtype": "float32", "fps": out_rate}
            if o.mode == "edit":
                changes.update(white_level=h.white_level, black_level=h.black_level)
                if o.at == "input":
                    changes["fps"] = fs
            elif o.mode == "power" and o.mosaic:
                cols = 3
                rows = -(-min(len(sd.bands), 9) // cols)
                changes.update(width=h.width * cols, height=h.height * rows, black_level=0.0, white_level=1.0)
            elif o.mode == "power":
                changes.update(black_level=0.0, white_level=float((W * span) ** 2) or 1.0)
            elif o.mode == "maxfreq":
                legend = legend_strip(h.width, sd.bands, fs, W) if o.legend else None
                extra = 0 if legend is None else legend.shape[0]
                changes.update(layout="rgb", channels=3, height=h.height + extra, black_level=0.0, white_level=1.0)
            out_header = h.with_history("tv-fourier", params, **changes)
            out_header.metadata["fourier"] = info
            if o.mode in ("power", "maxfreq"):
                out_header.metadata.pop("transfer", None)

        # -- the loop ----------------------------------------------------------------------------------
        sched = Schedule(W, hop)
        # power and (rect) maxfreq need only |X|^2, computed in the kernel; one output buffer, reused
        use_power = o.mode == "power" or (o.mode == "maxfreq" and o.taper == "rect")
        outbuf = np.empty((int(sd.capacity // hop) + 2, len(sd.bands)) + h.shape,
                          np.float32 if use_power else np.complex64)
        metas: dict[int, object] = {}
        gains_seen: set[float] = set()
        state = {"next_emit": 0, "out_index": 0, "n_real": 0}
        edit_input = o.mode == "edit" and o.at == "input"
        pad = W - int(hop) if edit_input else 0  # copies of the first frame before the stream (overlap-add)
        maxfreq_thr = o.threshold * span

        def meta_of(t: int):
            m = metas[t]
            if o.fps:
                if ratio is not None:
                    return m.copy(t_start=m.t_start * ratio, t_end=m.t_end * ratio)
                return m.copy(t_start=t / o.fps, t_end=(t + 1) / o.fps)
            return m

        def window_meta(e: int, **tags):
            first, last = e - W + 1, e
            a, b = meta_of(max(first, 0)), meta_of(last)
            m = b.copy(index=state["out_index"], t_start=a.t_start, t_end=b.t_end)
            m.tags = {"first_frame": first, "last_frame": last, **tags}
            return m

        def emit(ends, coeffs, w):
            for j, e in enumerate(ends):
                c = coeffs[j]
                if sink.arrays is not None:
                    wm = window_meta(e)
                    for k, v in (("first_frame", e - W + 1), ("last_frame", e), ("t_start", wm.t_start),
                                 ("t_end", wm.t_end)):
                        sink.lists[k].append(v)
                    if o.mode == "spectrum":
                        sink.arrays.append(coefficients=c)
                    elif o.mode == "power":
                        sink.arrays.append(power=c)
                    else:
                        band, rms = dominant_band(c, sd.bands, W, o.taper, threshold=maxfreq_thr, layout=h.layout,
                                                  is_power=use_power)
                        sink.arrays.append(band=band, rms=rms)
                elif o.mode == "power" and o.mosaic:
                    scale = o.scale if o.scale in ("shared", "band") else float(o.scale)
                    img = mosaic(c, scale=scale, log=o.log_scale, decades=o.decades)
                    w.write(Frame(img, window_meta(e)))
                elif o.mode == "power":
                    p = c
                    for bi, b in enumerate(sd.bands):
                        m = window_meta(e, band=b, frequency_hz=freqs[bi] if fs else None)
                        m.camera_id = bi
                        w.write(Frame(p[bi], m))
                elif o.mode == "maxfreq":
                    band, rms = dominant_band(c, sd.bands, W, o.taper, threshold=maxfreq_thr, layout=h.layout,
                                              is_power=use_power)
                    img = colour_code(band, sd.bands)
                    if legend is not None:
                        img = np.concatenate([img, legend], axis=0)
                    w.write(Frame(np.ascontiguousarray(img), window_meta(e)))
                elif o.at == "output":
                    ci = e - W + 1 + W // 2
                    y = editor.at_output(sd.frame(ci), c)
                    m = meta_of(ci).copy(index=state["out_index"])
                    m.tags = {**m.tags, "first_frame": e - W + 1, "last_frame": e, "centre_frame": ci}
                    w.write(Frame(y, m))
                else:
                    editor.add_window(e - W + 1, c)
                state["out_index"] += 1

        def emit_input_rate(w, upto: int):
            """Write the finished frames (input-rate edit) below internal frame ``upto``."""
            for t in range(state["next_emit"], upto):
                if pad <= t < pad + state["n_real"]:  # not one of the copies padding the ends
                    w.write(Frame(editor.pop(t, sd.frame(t)), meta_of(t - pad)))
                else:
                    editor.discard(t)
            state["next_emit"] = max(state["next_emit"], upto)

        def step(w, final: bool):
            ends = sched.take_before(sd.count)
            emit(ends, sd.process(ends, power=use_power, out=outbuf), w)
            if edit_input:
                emit_input_rate(w, sd.count if final else max(0, min(sched.peek() - W + 1, sd.count)))
            for t in [t for t in metas if t < sd.count - pad - sd.ring.shape[0]]:
                del metas[t]

        import contextlib

        with contextlib.ExitStack() as stack:
            w = None
            if sink.arrays is None:
                w = stack.enter_context(output_stream(o.output, out_header, format=o.format))
            prog = stack.enter_context(Progress(r.n_frames, quiet=o.quiet))
            eof = False
            interrupted = None
            try:
                while not eof:
                    try:
                        while sd.pending < sd.capacity:
                            f = r.read(out=sd.slot())
                            if f is None:
                                eof = True
                                break
                            metas[state["n_real"]] = f.meta
                            gains_seen.add(f.meta.gain)
                            if edit_input and state["n_real"] == 0 and pad:
                                sd.push(np.repeat(f.data[None], pad, axis=0))  # copies of the first frame before it
                                sd.slot()[...] = f.data
                            sd.commit()
                            state["n_real"] += 1
                            prog.update()
                    except KeyboardInterrupt as exc:  # Ctrl-C: transform the frames read so far, then stop
                        interrupted, eof = exc, True
                    if auto and not state.get("auto_done"):
                        k = min(sd.count, sd.capacity)
                        if k >= 2:
                            sd.static_threshold = noise_threshold(np.stack([sd.frame(t) for t in range(k)]))
                            log(f"static threshold from the noise: {sd.static_threshold:.4g} "
                                f"({sd.static_threshold / span:.3g} of the white level)")
                        state["auto_done"] = True
                    if eof and edit_input and state["n_real"]:
                        # copies of the last frame after it, until the last window covering a real frame is full
                        _, q, _ = input_rate_padding(state["n_real"], W, int(hop))
                        last = sd.frame(sd.count - 1).copy()
                        while q:
                            k = min(q, sd.capacity - sd.pending)
                            if k == 0:
                                step(w, False)
                                continue
                            sd.push(np.repeat(last[None], k, axis=0))
                            q -= k
                    step(w, eof)
                r.raise_error()
                if interrupted is not None:
                    raise interrupted
            finally:
                if sink.arrays is not None:
                    for k, v in sink.lists.items():
                        sink.arrays.constants[k] = np.asarray(v, np.float64 if k.startswith("t_") else np.int64)
                    sink.arrays.close()
        n_in = state["n_real"]
    if n_in < W and not edit_input:
        warn(f"the input has {n_in} frames, fewer than the {W}-frame window: no output")
    if len(gains_seen) > 1:
        warn(f"the frames' gains vary ({min(gains_seen):g}..{max(gains_seen):g}); the transform sees the raw "
             "values")
    if editor is not None and editor.unedited:
        warn(f"{editor.unedited} frames have zero taper weight in every window: passed through unedited")
    if sd.stats["static"] and not o.quiet:
        log(f"{100 * sd.skipped_fraction:.1f}% of tile-chunks were static and skipped")


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("mode", type=click.Choice(MODES), metavar="MODE")
@input_option
@output_options
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format (default: detected).")
@click.option("--fps", type=float, default=None,
              help="The input's capture rate, frames/s (re-times it: guitar.mp4 --fps 600).")
@click.option("--window", type=int, default=32, show_default=True, help="W: frames per DFT window.")
@click.option("--hop", type=int, default=None,
              help="Input frames between outputs (default: the input rate / 50 Hz, 10 without a rate; "
                   "edit --at input: W/4).")
@click.option("--rate", type=float, default=None, help="Or the output rate in Hz (a fractional hop is rounded "
              "per output).")
@click.option("--bands", default=None, metavar="LIST", help="Bands to compute, e.g. 0-8 or 0,2,5-7 (default 0-8).")
@click.option("--taper", type=click.Choice(["rect", "hann", "hamming", "blackman", "blackmanharris"]),
              default="rect", show_default=True, help="Window taper (rect: the paper's plain DFT).")
@click.option("--static-threshold", default="0", show_default=True, metavar="FRACTION|auto|off",
              help="Skip tiles whose samples vary at most this fraction of the white level (0: only unchanging "
                   "tiles, exact; auto: 8x the noise of the first frames).")
@click.option("--precision", type=click.Choice(["single", "double"]), default="single", show_default=True,
              help="The sliding state: float32 re-anchored every 256 frames (1024 for 8- and 16-bit samples; fast), "
                   "or float64 every 65,536.")
@click.option("--nonfinite", type=click.Choice(["error", "keep", "zero"]), default="error", show_default=True,
              help="NaN/Inf in float input: refuse, keep (NaN in the windows holding them), or zero.")
@click.option("--mosaic", is_flag=True, help="power: the paper's 3x3 tiled display of the first nine bands.")
@click.option("--scale", default="shared", show_default=True, metavar="shared|band|P",
              help="power --mosaic: one scale for all bands, one per band, or a fixed reference power.")
@click.option("--log", "log_scale", is_flag=True, help="power --mosaic: logarithmic display.")
@click.option("--decades", type=float, default=6.0, show_default=True, help="power --mosaic --log: decades shown.")
@click.option("--threshold", type=float, default=0.005, show_default=True,
              help="maxfreq: AC RMS (fraction of the white level) below which a pixel is static.")
@click.option("--legend/--no-legend", default=True, show_default=True, help="maxfreq: append a colour legend.")
@click.option("--gain", "gains", multiple=True, metavar="BANDS=GAIN",
              help="edit: a complex gain for bands, e.g. 0=0, 1-3=2.5, 2=1@90 (repeatable).")
@click.option("--at", type=click.Choice(["output", "input"]), default="output", show_default=True,
              help="edit: inverse at the output rate (window centres) or at the input rate (overlap-add).")
@click.option("--abs", "absolute", is_flag=True, help="edit: write |edited - black| + black (motion magnitude).")
@common_options
def cli(mode, input_, output, format_, input_format, fps, window, hop, rate, bands, taper, static_threshold,
        precision, nonfinite, mosaic, scale, log_scale, decades, threshold, legend, gains, at, absolute, quiet, debug):
    """The Fourier camera: a per-pixel sliding temporal DFT. MODE is power,
    maxfreq, edit or spectrum."""
    ctx = click.get_current_context()
    given = {k for k, v in ctx.params.items()
             if ctx.get_parameter_source(k) not in (click.core.ParameterSource.DEFAULT, None)}
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise UserError("--fps must be a positive number")
    if not decades > 0:
        raise UserError("--decades must be positive")
    if not threshold >= 0:
        raise UserError("--threshold must be >= 0")
    o = Options(mode=mode, input=input_, output=output, format=format_, input_format=input_format, fps=fps,
                window=window, hop=hop, rate=rate, bands=bands, taper=taper, static_threshold=static_threshold,
                precision=precision, nonfinite=nonfinite, mosaic=mosaic, scale=scale, log_scale=log_scale, decades=decades,
                threshold=threshold, legend=legend, gains=list(gains), at=at, absolute=absolute, quiet=quiet)
    check_mode_options(o, given)
    run_fourier(o)


main = entry_point(cli, "tv-fourier")

if __name__ == "__main__":  # pragma: no cover
    main()
