"""tv-codedsr: optimal coded sampling for temporal super-resolution (002).

Subcommands, each reading top to bottom (options -> one dataclass or the
API call -> output):

* ``codes``: search the code matrix of least noise factor F, print it,
  write a code file;
* ``analyze``: 002 Fig. 3 (10 log10 F against N and against K);
* ``simulate``: N camera streams from a high-speed stream (the replay
  driver under the coded/point/box program), noise in the paper's model;
* ``reconstruct``: N camera streams -> the N x rate stream, block by block;
* ``align``: per-camera homographies (and colour transforms) from a
  checkerboard view, for ``reconstruct --align/--color``.

Frames go to stdout or ``-o``; text results to stdout; logs and warnings
to stderr.
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass

import click

from tvtools.cli.common import (
    StopAtError,
    common_options,
    entry_point,
    log,
    output_stream,
    parse_duration,
    stdout_is_terminal_for_frames,
    warn,
)
from tvtools.frames.errors import UserError

EXAMPLES = """\b
Examples:
  tv-codedsr codes --n 4 -o codes4.json
  tv-codedsr codes --n 15 --method smatrix -o s15.json
  tv-codedsr codes --n 4 --continuous
  tv-codedsr analyze --n-max 20 --plot fig3.png
  tv-capture --scene fan --size 128x120 --fps 480 --dtype float32 --frames 96 -o hs.tvf
  tv-codedsr simulate -i hs.tvf --codes codes4.json --sigma 0.01 -o cams.tvf
  tv-codedsr reconstruct -i cams.tvf -o sr.tvf
  tv-codedsr simulate -i hs.tvf --program box --cameras 4 --sigma 0.01 | tv-codedsr reconstruct -o box.tvf
"""

CONTEXT = {"help_option_names": ["-h", "--help"]}


def _positive_int(name, v):
    if v is not None and v < 1:
        raise UserError(f"{name} must be at least 1, got {v}")
    return v


@click.group(epilog=EXAMPLES, context_settings=CONTEXT)
@common_options
def cli(quiet, debug):
    """Optimal coded sampling for temporal super-resolution with N cameras
    (Agrawal et al.): code search, noise analysis, simulation, reconstruction."""


# -- codes ---------------------------------------------------------------------------

CODES_EXAMPLES = """\b
Examples:
  tv-codedsr codes --n 4 -o codes4.json        # exhaustive: 0011,0101,1001,1110-class, F = 0.694 (-1.58 dB)
  tv-codedsr codes --n 15                       # S-matrix, F = 4N/(N+1)^2 (-6.30 dB)
  tv-codedsr codes --n 4 --continuous           # one exposure per camera and frame (+3.52 dB)
  tv-codedsr codes --n 12 --method greedy --seed 3 --json
"""


@cli.command("codes", epilog=CODES_EXAMPLES, context_settings=CONTEXT)
@click.option("--n", "n", type=int, required=True, help="Number of cameras = slots per frame time.")
@click.option("--continuous", is_flag=True, help="Each code's ones contiguous (one trigger + one exposure).")
@click.option("--min-light", type=float, default=0.5, show_default=True,
              help="Least fraction of the frame time each camera is open.")
@click.option("--method", type=click.Choice(["auto", "smatrix", "exhaustive", "greedy"]), default="auto",
              show_default=True, help="Search method.")
@click.option("--seed", type=int, default=0, show_default=True, help="greedy: random seed.")
@click.option("--restarts", type=int, default=64, show_default=True, help="greedy: random starts.")
@click.option("--time-limit", type=float, default=60.0, show_default=True, metavar="SECONDS",
              help="Stop a search after this long with the best so far (not proven optimal).")
@click.option("--no-symmetry", is_flag=True, help="exhaustive: visit every matrix (no permutation pruning).")
@click.option("--json", "as_json", is_flag=True, help="Print the code file's JSON instead of the text summary.")
@click.option("-o", "--output", default=None, metavar="FILE", help="Write the code file (JSON) here.")
@common_options
def codes_cmd(n, continuous, min_light, method, seed, restarts, time_limit, no_symmetry, as_json, output, quiet,
              debug):
    """Find the N codes of least noise factor F = trace((C^T C)^-1)/N."""
    import json

    from .matrices import code_document, db, write_code_file
    from .search import exhaustive, find_codes

    _positive_int("--n", n)
    _positive_int("--restarts", restarts)
    if not time_limit > 0:
        raise UserError("--time-limit must be positive")
    if no_symmetry and method != "exhaustive":
        raise UserError("--no-symmetry applies to --method exhaustive")
    if no_symmetry:
        res = exhaustive(n, min_light, continuous, symmetry=False, time_limit=time_limit)
    else:
        res = find_codes(n, min_light, continuous, method, seed=seed, time_limit=time_limit, restarts=restarts)
    extra = {"min_light": min_light, **res.document()}
    doc = code_document(res.codes, **extra)
    if output:
        write_code_file(output, res.codes, **extra)
        log(f"wrote {output}")
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    for i, c in enumerate(res.codes):
        click.echo(f"camera {i:>2}: {c}   open {c.count('1')}/{n}")
    click.echo(f"F = {res.F:.6g}   10 log10 F = {res.F_db:+.4f} dB   (S-matrix bound {doc['smatrix_bound']:.6g}, "
               f"{db(doc['smatrix_bound']):+.2f} dB)")
    what = {"smatrix": "S-matrix from a Hadamard matrix", "exhaustive": "exhaustive search",
            "greedy": "randomised greedy search"}[res.method]
    proven = "optimal" if res.optimal else "not proven optimal"
    space = f", {res.visited} matrices visited" if res.method == "exhaustive" else ""
    if res.represents and res.method == "exhaustive":
        space += f" for {res.represents} with rows of >= {res.min_ones} ones"
    click.echo(f"method: {what} ({proven}{space}, {res.seconds:.3g} s)")
    for note in res.notes:
        click.echo(f"note: {note}")


# -- analyze -------------------------------------------------------------------------

@cli.command("analyze", context_settings=CONTEXT, epilog="""\b
Examples:
  tv-codedsr analyze
  tv-codedsr analyze --n-max 31 --frames 30 --plot fig3.png --json fig3.json
""")
@click.option("--n-min", type=int, default=2, show_default=True, help="Smallest N.")
@click.option("--n-max", type=int, default=20, show_default=True, help="Largest N.")
@click.option("--frames", "k", type=int, default=30, show_default=True, metavar="K",
              help="Box sampling: frame times in the system (002: 30).")
@click.option("--k-max", type=int, default=30, show_default=True, help="Right panel: largest K.")
@click.option("--n-right", type=int, default=4, show_default=True, help="Right panel: N.")
@click.option("--min-light", type=float, default=0.5, show_default=True, help="Least open fraction per code.")
@click.option("--seed", type=int, default=0, show_default=True, help="Greedy searches: random seed.")
@click.option("--time-limit", type=float, default=20.0, show_default=True, metavar="SECONDS",
              help="Per search.")
@click.option("--plot", "plot_path", default=None, metavar="FILE.png", help="Plot both panels (needs matplotlib).")
@click.option("--json", "json_path", default=None, metavar="FILE", help="Write the numbers as JSON.")
@common_options
def analyze_cmd(n_min, n_max, k, k_max, n_right, min_light, seed, time_limit, plot_path, json_path, quiet, debug):
    """The noise analysis of paper 002, figure 3: 10 log10 F against N and K."""
    import json

    from . import analysis
    from .search import find_codes

    for name, v in (("--n-min", n_min), ("--frames", k), ("--k-max", k_max), ("--n-right", n_right)):
        _positive_int(name, v)
    if n_min < 2 or n_max < n_min:
        raise UserError("need 2 <= --n-min <= --n-max")
    if n_max > 64:
        raise UserError("--n-max is at most 64")
    if plot_path:  # fail before the work if matplotlib is missing
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UserError("--plot needs matplotlib: pip install 'tvtools[plot]'") from None
    rows = analysis.noise_vs_n(range(n_min, n_max + 1), k=k, min_light=min_light, seed=seed,
                               time_limit=time_limit, log=None if quiet else log)
    best = find_codes(n_right, min_light, False, "auto", seed=seed, time_limit=time_limit)
    krows = analysis.noise_vs_k(n_right, analysis.default_k_values(k_max), best.codes)
    click.echo(analysis.format_tables(rows, krows, k, n_right), nl=False)
    if json_path:
        with open(json_path, "w", encoding="utf-8") as f:
            json.dump(analysis.to_json(rows, krows, k, n_right), f, indent=2)
        log(f"wrote {json_path}")
    if plot_path:
        analysis.plot(rows, krows, k, n_right, plot_path)
        log(f"wrote {plot_path}")


# -- simulate ------------------------------------------------------------------------

@dataclass
class SimOptions:
    input: str
    input_format: str | None
    source_fps: float | None
    codes: str | None
    program: str
    cameras: int | None
    sigma: float
    photons: float | None
    seed: int
    trigger_gap: float
    dtype: str
    saturate: bool
    frames: int | None
    split: bool
    output: str
    format: str | None
    quiet: bool


@cli.command("simulate", context_settings=CONTEXT, epilog="""\b
Examples:
  tv-capture --scene fan --size 128x120 --fps 480 --dtype float32 --frames 96 \\
      | tv-codedsr simulate --codes 0011,0101,1001,1110 --sigma 0.01 -o cams.tvf
  tv-codedsr simulate -i hs.tvf --codes s15.json --sigma 0.1 --split -o cam%d.tvf
  tv-codedsr simulate -i guitar.mp4 --source-fps 600 --program box --cameras 4 -o box.tvf
""")
@click.option("-i", "--input", "input_", default="-", show_default=True, metavar="IN",
              help="The high-speed stream (any input); - is stdin.")
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format.")
@click.option("--source-fps", type=float, default=None, help="The recording's real capture rate (frames/s).")
@click.option("--codes", default=None, metavar="CODES|FILE", help="coded: 0011,0101,1001,1110 or a code file.")
@click.option("--program", type=click.Choice(["coded", "point", "box"]), default=None,
              help="Sampling (default: coded with --codes).")
@click.option("--cameras", type=int, default=None, help="point/box: number of cameras.")
@click.option("--sigma", type=float, default=0.0, show_default=True,
              help="Gaussian noise std of each camera frame u (the paper's model, units of white).")
@click.option("--photons", type=float, default=None, metavar="Q",
              help="Poisson shot noise: Q photo-electrons per sub-frame at white.")
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed.")
@click.option("--trigger-gap", default=None, metavar="DURATION",
              help="Dead time after every frame time (whole sub-frames).")
@click.option("--dtype", type=click.Choice(["float32", "uint16", "uint8"]), default="float32", show_default=True,
              help="Camera sample type (integers quantise and clip).")
@click.option("--saturate", is_flag=True, help="Clip at white like a real sensor (off: the exact linear model).")
@click.option("--frames", type=int, default=None, help="Stop after N camera frames (all cameras).")
@click.option("--split", is_flag=True, help="One stream per camera: OUT must hold %d for the camera id.")
@click.option("-o", "--output", default="-", show_default=True, metavar="OUT", help="Output; - is stdout.")
@click.option("--format", "format_", default=None, metavar="NAME", help="Output format (default from OUT).")
@common_options
def simulate_cmd(input_, input_format, source_fps, codes, program, cameras, sigma, photons, seed, trigger_gap, dtype,
                 saturate, frames, split, output, format_, quiet, debug):
    """N camera streams from a high-speed stream: u = C s + n."""
    o = SimOptions(input=input_, input_format=input_format, source_fps=source_fps, codes=codes,
                   program=program or ("coded" if codes else ""), cameras=cameras, sigma=sigma, photons=photons,
                   seed=seed, trigger_gap=parse_duration(trigger_gap) or 0.0, dtype=dtype, saturate=saturate,
                   frames=frames, split=split, output=output, format=format_, quiet=quiet)
    run_simulate(o)


def run_simulate(o: SimOptions) -> None:
    from tvtools.cli.progress import Progress

    from .matrices import resolve_codes
    from .simulate import open_simulation

    if not o.program:
        raise UserError("give --codes (coded sampling) or --program point|box --cameras N")
    if o.program == "coded" and not o.codes:
        raise UserError("the coded program needs --codes")
    if o.program != "coded" and o.codes:
        raise UserError(f"--codes is for coded sampling, not {o.program}")
    if o.source_fps is not None and not o.source_fps > 0:
        raise UserError("--source-fps must be positive")
    _positive_int("--cameras", o.cameras)
    codes = resolve_codes(o.codes, n=o.cameras) if o.codes else None
    if not o.split:
        stdout_is_terminal_for_frames(o.output)
    from tvtools.frames import open_reader

    # a recording that goes bad ends like a clean one: every frame time its good sub-frames complete is
    # written, then the error is reported
    source = StopAtError(open_reader(o.input, format=o.input_format))
    cam, info = open_simulation(o.input, codes=codes, program=o.program, cameras=o.cameras, sigma=o.sigma,
                                photons=o.photons, seed=o.seed, source_fps=o.source_fps, trigger_gap=o.trigger_gap,
                                dtype=o.dtype, saturate=o.saturate, frames=o.frames, reader=source)
    try:
        header = cam.start()
        params = {k: v for k, v in vars(o).items() if v not in (None, False, "-") and k != "quiet"}
        header = header.with_history("tv-codedsr simulate", params)
        header.metadata["codedsr"] = info.to_dict()
        log(f"{info.program} sampling, {info.cameras} cameras, frame time {info.frame_time * 1e3:.6g} ms "
            f"({info.slot * 1e3:.6g} ms sub-frames); frame = u / {info.u_scale:g}; sigma(u) = {info.sigma:g}"
            + (f", Poisson {info.photons:g} e-/sub-frame" if info.photons else ""))
        n = 0
        with contextlib.ExitStack() as stack:
            prog = stack.enter_context(Progress(o.frames, quiet=o.quiet))
            writers: dict = {}
            if not o.split:
                writers[None] = stack.enter_context(output_stream(o.output, header, format=o.format))
            elif "%" not in o.output:
                raise UserError("--split needs an output pattern with %d for the camera id, e.g. cam%d.tvf")
            for f in cam.frames():
                key = f.meta.camera_id if o.split else None
                if key not in writers:
                    h = header.replace()
                    h.metadata["camera_id"] = key
                    writers[key] = stack.enter_context(output_stream(o.output % key, h, format=o.format))
                writers[key].write(f)
                n += 1
                prog.update()
            source.raise_error()
    finally:
        cam.stop()
    if n == 0:
        warn("the recording is shorter than one frame time: no camera frames")


# -- reconstruct ---------------------------------------------------------------------

@cli.command("reconstruct", context_settings=CONTEXT, epilog="""\b
Examples:
  tv-codedsr reconstruct -i cams.tvf -o sr.tvf
  tv-codedsr reconstruct -i cam0.tvf -i cam1.tvf -i cam2.tvf -i cam3.tvf --codes codes4.json -o sr.tvf
  tv-codedsr reconstruct -i cams.tvf --align calib.json --color calib.json --crop 600x400+40+30 -o sr.tvf
  tv-codedsr reconstruct -i box.tvf --window 8 --lambda 0.05 -o box_sr.tvf
  tv-codedsr reconstruct -i cams.mp4 --codes 0011,0101,1001,1110 --frame-time 60ms --trigger-gap 5ms -o sr.tvf
""")
@click.option("-i", "--input", "inputs", multiple=True, metavar="IN",
              help="One interleaved stream (camera ids in the frames), or N files, one per camera, in camera "
                   "order (repeat -i). Default: stdin.")
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format.")
@click.option("--codes", default=None, metavar="CODES|FILE", help="The cameras' codes (default: from the input).")
@click.option("--program", type=click.Choice(["auto", "coded", "point", "box"]), default="auto", show_default=True,
              help="How the cameras sampled (auto: from the input's metadata).")
@click.option("--cameras", type=int, default=None, help="Number of cameras (point/box without metadata).")
@click.option("--frame-time", default=None, metavar="DURATION",
              help="Timing by frame number instead of timestamps: each camera's frame time.")
@click.option("--trigger-gap", default=None, metavar="DURATION",
              help="With --frame-time: dead time between frame times.")
@click.option("--reference-exposure", default=None, metavar="DURATION",
              help="Exposure at which a white scene reads white (default: the input's photometry).")
@click.option("--align", "align_path", default=None, metavar="FILE", help="Per-camera homographies (JSON).")
@click.option("--color", "color_path", default=None, metavar="FILE", help="Per-camera 3x3 colour transforms (JSON).")
@click.option("--crop", default=None, metavar="WxH+X+Y", help="Crop the aligned views (the common field of view).")
@click.option("--window", type=int, default=8, show_default=True, metavar="K",
              help="box: frame times per least-squares window.")
@click.option("--lambda", "lam", type=float, default=0.05, show_default=True,
              help="box: weight of the temporal smoothness term (0: minimum norm).")
@click.option("--nonfinite", type=click.Choice(["error", "keep", "zero"]), default="error", show_default=True,
              help="NaN/Inf samples in float input.")
@click.option("-o", "--output", default="-", show_default=True, metavar="OUT", help="Output; - is stdout.")
@click.option("--format", "format_", default=None, metavar="NAME", help="Output format (default from OUT).")
@common_options
def reconstruct_cmd(inputs, input_format, codes, program, cameras, frame_time, trigger_gap, reference_exposure,
                    align_path, color_path, crop, window, lam, nonfinite, output, format_, quiet, debug):
    """N camera streams -> the N x rate stream, one frame time at a time."""
    from tvtools.cli.progress import Progress
    from tvtools.frames import open_reader
    from tvtools.frames.ops import parse_crop

    from .align import read_calibration
    from .matrices import resolve_codes
    from .reconstruct import Preprocess, ReconstructOptions, reconstruct_stream

    _positive_int("--cameras", cameras)
    _positive_int("--window", window)
    stdout_is_terminal_for_frames(output)
    ft = parse_duration(frame_time)
    if ft is not None and not ft > 0:
        raise UserError("--frame-time must be positive")
    gap = parse_duration(trigger_gap) or 0.0
    if gap and ft is None:
        raise UserError("--trigger-gap goes with --frame-time (with timestamps the gaps are seen in the frames)")
    code_list = resolve_codes(codes, n=cameras) if codes else None
    pre = None
    if align_path or color_path or crop:
        n_hint = len(code_list) if code_list else cameras
        pre = Preprocess(homographies=read_calibration(align_path, "homographies", n_hint) if align_path else None,
                         color=read_calibration(color_path, "color_transforms", n_hint) if color_path else None,
                         crop=parse_crop(crop) if crop else None)
    o = ReconstructOptions(program=program, codes=code_list, cameras=cameras, frame_time=ft, trigger_gap=gap,
                           reference_exposure=parse_duration(reference_exposure), window=window, lam=lam, pre=pre)
    sources = list(inputs) or ["-"]
    if sources.count("-") > 1:
        raise UserError("stdin can be only one of the inputs")
    with contextlib.ExitStack() as stack:
        readers = [stack.enter_context(open_reader(s, format=input_format, nonfinite=nonfinite)) for s in sources]
        header, frames = reconstruct_stream(readers, o, warn=warn, log=log)
        n = 0
        with output_stream(output, header, format=format_) as w, Progress(None, quiet=quiet) as prog:
            for f in frames:
                w.write(f)
                n += 1
                prog.update()
                if n == 1 and pre is not None and pre.valid is not None:
                    _report_view(pre)
    log(f"{n} frames reconstructed")


def _report_view(pre) -> None:
    import numpy as np

    v = pre.valid
    rows, cols = np.flatnonzero(v.all(axis=1)), np.flatnonzero(v.all(axis=0))
    frac = v.mean()
    if rows.size and cols.size:
        log(f"aligned views: {frac:.1%} of the frame is seen by every camera; rows {rows[0]}..{rows[-1]} and columns "
            f"{cols[0]}..{cols[-1]} are whole (--crop {cols[-1] - cols[0] + 1}x{rows[-1] - rows[0] + 1}"
            f"+{cols[0]}+{rows[0]} keeps them)")
    else:
        warn(f"aligned views: only {frac:.1%} of the frame is seen by every camera")


# -- align ---------------------------------------------------------------------------

@cli.command("align", context_settings=CONTEXT, epilog="""\b
Examples:
  tv-codedsr align -i board_cams.tvf -o calib.json
  tv-codedsr align -i cam0.png -i cam1.png -i cam2.png -i cam3.png --codes codes4.json --color -o calib.json
  tv-codedsr align -i board_cams.tvf --method corners --pattern 9x6 -o calib.json
""")
@click.option("-i", "--input", "inputs", multiple=True, metavar="IN",
              help="Views of a static checkerboard: one interleaved stream, or one input per camera. Default: stdin.")
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format.")
@click.option("--codes", default=None, metavar="CODES|FILE",
              help="The cameras' codes (their ones scale the brightness; default: from the input).")
@click.option("--block", type=int, default=0, show_default=True, help="Which frame time of the input to use.")
@click.option("--reference", type=int, default=0, show_default=True, help="The camera the others are aligned to.")
@click.option("--method", type=click.Choice(["intensity", "corners"]), default="intensity", show_default=True,
              help="intensity: Gauss-Newton on the images; corners: OpenCV checkerboard corners.")
@click.option("--pattern", default=None, metavar="COLSxROWS", help="corners: inner corners of the board.")
@click.option("--color", "fit_color", is_flag=True, help="Also fit 3x3 colour transforms (RGB views).")
@click.option("--geometry", default=None, metavar="FILE",
              help="Take the homographies from this calibration file (e.g. a colour chart after a checkerboard).")
@click.option("-o", "--output", required=True, metavar="FILE", help="The calibration file (JSON).")
@common_options
def align_cmd(inputs, input_format, codes, block, reference, method, pattern, fit_color, geometry, output, quiet,
              debug):
    """Per-camera homographies (and colour transforms) from a checkerboard view."""
    from tvtools.frames import open_reader

    from .align import calibrate, read_calibration, write_calibration
    from .matrices import resolve_codes

    if block < 0:
        raise UserError("--block must be >= 0")
    pat = None
    if pattern:
        try:
            a, b = pattern.lower().split("x")
            pat = (int(a), int(b))
        except ValueError:
            raise UserError(f"--pattern {pattern!r} is not COLSxROWS (e.g. 9x6)") from None
    sources = list(inputs) or ["-"]
    code_list = resolve_codes(codes) if codes else None
    views: dict[int, object] = {}
    seen: dict[int, int] = {}
    with contextlib.ExitStack() as stack:
        readers = [stack.enter_context(open_reader(s, format=input_format)) for s in sources]
        h0 = readers[0].header
        if code_list is None:
            prog = h0.metadata.get("program") if isinstance(h0.metadata.get("program"), dict) else {}
            if isinstance(prog.get("codes"), list):
                code_list = [str(c) for c in prog["codes"]]
        if len(readers) > 1:
            for i, r in enumerate(readers):
                for k, f in enumerate(r):
                    if k == block:
                        views[i] = f
                        break
        else:
            for f in readers[0]:
                c = f.meta.camera_id
                seen[c] = seen.get(c, -1) + 1
                if seen[c] == block:
                    views[c] = f
                if code_list and len(views) == len(code_list):
                    break
    n = len(readers) if len(readers) > 1 else (len(code_list) if code_list else len(views))
    missing = [c for c in range(n) if c not in views]
    if missing or n < 2:
        raise UserError(f"no frame {block} for camera(s) {', '.join(map(str, missing)) or '1'}: alignment needs "
                        "one view per camera (at least 2)")
    weights = [float(c.count("1")) for c in code_list] if code_list and len(code_list) == n else [1.0] * n
    if code_list is None:
        warn("no codes: the views' brightness is not normalised for the colour fit (give --codes)")
    datas = []
    for c in range(n):
        f = views[c]
        hh = readers[c].header if len(readers) > 1 else h0
        datas.append((f.data.astype("float64") - hh.black_level) / (hh.white_level - hh.black_level) / f.meta.gain)
    known = read_calibration(geometry, "homographies", n) if geometry else None
    doc = calibrate(datas, weights, reference=reference, method=method, pattern=pat, color=fit_color,
                    homographies=known, log=None if quiet else log)
    write_calibration(output, doc)
    log(f"wrote {output} ({n} cameras, common view {doc['common_view_fraction']:.1%} of the frame)")


main = entry_point(cli, "tv-codedsr")

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
