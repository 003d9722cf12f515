"""tv-capture: frames from a camera (synthetic, replayed, ffmpeg device,
GenICam) under an exposure program, to stdout or a file.

Reads top to bottom: options -> :class:`Take` (everything one capture
needs), then open camera -> header -> frame loop -> close. ``--plan``
runs a TOML list of takes.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field, fields
from typing import Any

import click

from tvtools.cli.common import StopAtError, common_options, entry_point, log, output_stream, parse_duration, warn
from tvtools.cli.progress import Progress
from tvtools.frames.errors import UserError

EXAMPLES = """\b
Examples:
  tv-capture --driver sim --scene fan --size 256x240 --fps 500 --frames 1000 --exposure 1.9ms -o fan.tvf
  tv-capture --scene square --program alternate --short 6.02ms --long 39.65ms --frames 6 | tv-info --frames
  tv-capture --scene fan --program coded --codes 0011,0101,1001,1110 --frame-time 16ms --frames 400 \\
      --split -o cam%d.tvf
  tv-capture --driver replay --source guitar.mp4 --source-fps 600 --program box --cameras 4 \\
      --frame-time 20ms -o box.tvf
  tv-capture --driver ffmpeg --device lavfi:testsrc2=size=320x240:rate=30 --frames 60 -o live.tvf
  tv-capture --plan takes.toml
"""

DEFAULT_DTYPE = {"sim": "uint16", "ffmpeg": "uint8"}


@dataclass
class Take:
    """Everything one capture needs (one CLI invocation or one plan entry)."""

    driver: str = "sim"
    scene: str = "grating"
    params: dict[str, str] = field(default_factory=dict)
    source: str | None = None
    source_fps: float | None = None
    device: str | None = None
    cti: str | None = None
    serial: str | None = None
    size: str | None = None
    roi: str | None = None
    pixel_format: str | None = None
    dtype: str | None = None
    fps: float | None = None
    exposure: str | None = None
    gain: float | None = None
    trigger: str | None = None
    program: str = "continuous"
    short: str | None = None
    long: str | None = None
    gaps: str | None = None
    no_gain_compensation: bool = False
    codes: str | None = None
    frame_time: str | None = None
    cameras: int | None = None
    frames: int | None = None
    duration: str | None = None
    read_noise: float = 0.0
    full_well: float | None = None
    noise_seed: int = 0
    split: bool = False
    output: str = "-"
    format: str | None = None
    name: str | None = None

    @classmethod
    def from_mapping(cls, d: dict[str, Any], where: str) -> Take:
        known = {f.name: f for f in fields(cls)}
        kw = {}
        for k, v in d.items():
            key = k.replace("-", "_")
            if key == "param":
                key = "params"
            if key not in known:
                raise UserError(f"{where}: unknown key {k!r}")
            kw[key] = v
        if "params" in kw and not isinstance(kw["params"], dict):
            raise UserError(f"{where}: params must be a table of scene parameters")
        return cls(**kw)


def parse_size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    try:
        if not sep:
            raise ValueError
        width, height = int(w), int(h)
    except ValueError:
        raise UserError(f"size {text!r} is not WIDTHxHEIGHT (e.g. 256x240)") from None
    if width < 1 or height < 1:
        raise UserError(f"size {text!r} must be positive")
    return width, height


def read_codes(spec: str) -> list[str]:
    """Codes given inline (``0011,0101``) or in a file: JSON with a
    ``"codes"`` list (what ``tv-codedsr codes`` writes), or one code word
    per line (the first word of each line; ``#`` starts a comment)."""
    from tvtools.drivers.programs import parse_codes

    if os.path.isfile(spec):
        with open(spec, encoding="utf-8") as f:
            text = f.read()
        try:
            doc = json.loads(text)
        except ValueError:
            words = [ln.split("#")[0].split() for ln in text.splitlines()]
            return parse_codes(",".join(w[0] for w in words if w))
        if isinstance(doc, dict) and isinstance(doc.get("codes"), list):
            return parse_codes(",".join(str(c) for c in doc["codes"]))
        raise UserError(f"{spec}: JSON code file needs a 'codes' list")
    if set(spec) - set("01,; "):
        raise UserError(f"--codes {spec!r} is neither a file nor a list like 0011,0101,1001,1110")
    return parse_codes(spec)


def make_program(t: Take):
    from tvtools.drivers import programs as P

    name = t.program
    gain = 1.0 if t.gain is None else float(t.gain)
    if name == "continuous":
        if t.fps is None:
            return None  # the driver's own rate (ffmpeg, genicam) or an error from the driver
        return P.Continuous(float(t.fps), parse_duration(t.exposure), gain)
    if name == "alternate":
        kw = {}
        if t.short:
            kw["short"] = parse_duration(t.short)
        if t.long:
            kw["long"] = parse_duration(t.long)
        if t.gaps:
            parts = [p for p in str(t.gaps).split(",") if p.strip()]
            if len(parts) != 2:
                raise UserError(f"--gaps {t.gaps!r} needs two durations: after short, after long")
            kw["gaps"] = tuple(parse_duration(p) for p in parts)
        return P.Alternate(compensate_gain=not t.no_gain_compensation, gain=gain, **kw)
    if t.frame_time is None:
        if t.fps is None:
            raise UserError(f"the {name} program needs --frame-time (or --fps, one frame time per 1/fps)")
        frame_time = 1.0 / float(t.fps)
    else:
        frame_time = parse_duration(t.frame_time)
    if name == "coded":
        if not t.codes:
            raise UserError("the coded program needs --codes")
        return P.Coded(read_codes(t.codes), frame_time, gain)
    if name in ("point", "box"):
        if not t.cameras:
            raise UserError(f"the {name} program needs --cameras N")
        return (P.Point if name == "point" else P.Box)(int(t.cameras), frame_time, gain)
    raise UserError(f"unknown program {name!r} (known: {', '.join(P.PROGRAMS)})")


def open_take_camera(t: Take):
    """``(camera, source)``: the configured camera, and the replay driver's
    recording read through :class:`StopAtError` (None for other drivers):
    a recording that goes bad ends like a clean one, so every frame its good
    sub-frames complete is written, and ``source.raise_error()`` reports it."""
    from tvtools.drivers import open_camera
    from tvtools.frames import open_reader
    from tvtools.frames.ops import parse_crop

    settings: dict[str, Any] = {}
    if t.size:
        settings["width"], settings["height"] = parse_size(t.size)
    if t.roi:
        x, y, w, h = parse_crop(t.roi)
        settings["roi"] = (x, y, w, h)
    dtype = t.dtype or DEFAULT_DTYPE.get(t.driver)
    if dtype:
        settings["dtype"] = dtype
    if t.pixel_format:
        settings["layout"] = t.pixel_format
    if t.trigger:
        settings["trigger"] = t.trigger
    if t.gain is not None:
        settings["gain"] = float(t.gain)
    prog = make_program(t)
    if prog is not None:
        settings["program"] = prog
    elif t.exposure:
        settings["exposure"] = parse_duration(t.exposure)
    if t.fps is not None:
        settings["fps"] = float(t.fps)
    if t.frames is not None:
        settings["frames"] = int(t.frames)
    if t.duration is not None:
        settings["duration"] = parse_duration(t.duration)

    options: dict[str, Any] = {}
    if t.driver == "sim":
        options.update(scene=t.scene, params=t.params, read_noise=t.read_noise, full_well=t.full_well,
                       noise_seed=t.noise_seed)
    elif t.driver == "replay":
        if not t.source:
            raise UserError("the replay driver needs --source (a high-speed recording)")
        options.update(source=t.source, source_fps=t.source_fps, read_noise=t.read_noise, full_well=t.full_well,
                       noise_seed=t.noise_seed)
    elif t.driver == "ffmpeg":
        if not t.device:
            raise UserError("the ffmpeg driver needs --device (e.g. /dev/video0 or lavfi:testsrc2)")
        options["device"] = t.device
    elif t.driver == "genicam":
        if t.cti:
            options["cti"] = t.cti
        if t.serial:
            options["serial"] = t.serial
    if t.driver != "sim" and t.params:
        raise UserError(f"--param sets scene parameters; the {t.driver} driver has no scene")
    if t.frames is None and t.duration is None and t.driver == "sim":
        raise UserError("give --frames N or --duration D (a synthetic camera never ends)")
    source = None
    if t.driver == "replay":
        source = options["reader"] = StopAtError(open_reader(t.source))
    try:
        return open_camera(t.driver, settings=settings, **options), source
    except BaseException:
        if source is not None:
            source.close()
        raise


def run_take(t: Take, quiet: bool) -> int:
    """Capture one take; returns the number of frames written."""
    cam, source = open_take_camera(t)
    try:
        header = cam.start()
        params = {k: v for k, v in vars(t).items() if v not in (None, False, {}, "-") and k != "name"}
        header = header.with_history("tv-capture", params)
        if t.split:
            n = _run_split(cam, header, t, quiet, source)
        else:
            n = 0
            with output_stream(t.output, header, format=t.format) as w, Progress(t.frames, quiet=quiet) as prog:
                for f in cam.frames():
                    w.write(f)
                    n += 1
                    prog.update()
                if source is not None:
                    source.raise_error()
    finally:
        cam.stop()
    if n == 0 and source is not None:
        warn("the recording ends before the program's first frame is complete: no frames")
    if cam.dropped:
        log(f"{cam.dropped} frames were dropped by the camera (see the frames' 'dropped' tags)")
    return n


def _run_split(cam, header, t: Take, quiet: bool, source=None) -> int:
    """One output stream per camera id: OUT must hold %d."""
    import contextlib

    if "%" not in t.output:
        raise UserError("--split needs an output pattern with %d for the camera id, e.g. cam%d.tvf")
    n = 0
    with contextlib.ExitStack() as stack:
        writers: dict[int, Any] = {}
        prog = stack.enter_context(Progress(t.frames, quiet=quiet))
        for f in cam.frames():
            cid = f.meta.camera_id
            if cid not in writers:
                h = header.replace()
                h.metadata["camera_id"] = cid
                writers[cid] = stack.enter_context(output_stream(t.output % cid, h, format=t.format))
            writers[cid].write(f)
            n += 1
            prog.update()
        if source is not None:
            source.raise_error()
    return n


def run_plan(path: str, quiet: bool) -> None:
    """Run every ``[[take]]`` of a TOML plan; ``[defaults]`` apply to all.
    Relative paths (output, source, codes, cti) are taken relative to the
    plan file's folder."""
    import tomllib

    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML ({exc})") from None
    takes = doc.get("take")
    if not isinstance(takes, list) or not takes:
        raise UserError(f"{path}: no [[take]] entries")
    defaults = doc.get("defaults", {})
    unknown = set(doc) - {"take", "defaults"}
    if unknown:
        raise UserError(f"{path}: unknown section(s) {', '.join(sorted(unknown))}")
    base = os.path.dirname(os.path.abspath(path))
    for i, entry in enumerate(takes):
        where = f"{path}: take {i + 1}"
        t = Take.from_mapping({**defaults, **entry}, where)
        for attr in ("output", "source", "codes", "cti"):
            v = getattr(t, attr)
            if v and v != "-" and not os.path.isabs(v) and not (attr == "codes" and not os.path.exists(
                    os.path.join(base, v)) and not set(v) - set("01,; ")):
                setattr(t, attr, os.path.join(base, v))
        if t.output == "-":
            raise UserError(f"{where}: every take of a plan needs its own output file")
        try:
            n = run_take(t, quiet)
        except UserError as exc:
            raise UserError(f"{where} ({t.name or t.output}): {exc}") from None
        log(f"take {i + 1}/{len(takes)} {t.name or ''}: {n} frames -> {os.path.relpath(t.output)}")


def list_scenes() -> None:
    from tvtools.scenes import list_scenes as scenes

    for s in scenes():
        click.echo(f"{s.name:14} {s.summary}")
        for p in s.params:
            click.echo(f"    {p.describe()}")


def list_drivers() -> None:
    from tvtools.drivers import list_drivers as drivers

    for name, summary in drivers():
        click.echo(f"{name:9} {summary}")


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--driver", type=click.Choice(["sim", "replay", "ffmpeg", "genicam"]), default="sim", show_default=True,
              help="Where frames come from.")
@click.option("--scene", default="grating", show_default=True, help="sim: the scene (see --list-scenes).")
@click.option("--param", "params", multiple=True, metavar="KEY=VALUE", help="sim: a scene parameter (repeatable).")
@click.option("--source", default=None, metavar="IN", help="replay: the high-speed recording (any input).")
@click.option("--source-fps", type=float, default=None, help="replay: the recording's real capture rate.")
@click.option("--device", default=None, metavar="SPEC", help="ffmpeg: /dev/video0, or FORMAT:SPEC (lavfi:testsrc2).")
@click.option("--cti", default=None, metavar="FILE", help="genicam: the GenTL producer (.cti).")
@click.option("--serial", default=None, help="genicam: the camera's serial number.")
@click.option("--size", default=None, metavar="WxH", help="Frame size, WIDTHxHEIGHT (ffmpeg's order).")
@click.option("--roi", default=None, metavar="WxH+X+Y", help="Region of interest on the sensor.")
@click.option("--pixel-format", default=None, metavar="LAYOUT",
              help="mono, rgb, bayer_rggb, bayer_bggr, bayer_grbg or bayer_gbrg.")
@click.option("--dtype", type=click.Choice(["uint8", "uint16", "float32"]), default=None,
              help="Sample type (default: uint16 for sim, the recording's for replay, uint8 for ffmpeg).")
@click.option("--fps", type=float, default=None, help="Frame rate of a continuous program, frames/s.")
@click.option("--exposure", default=None, metavar="DURATION", help="Exposure of a continuous program (1.9ms).")
@click.option("--gain", type=float, default=None, help="Gain factor (1 = unity).")
@click.option("--trigger", type=click.Choice(["free", "software", "external"]), default=None, help="Trigger mode.")
@click.option("--program", type=click.Choice(["continuous", "alternate", "coded", "point", "box"]),
              default="continuous", show_default=True, help="Exposure program.")
@click.option("--short", default=None, metavar="DURATION", help="alternate: short exposure (6.02ms).")
@click.option("--long", default=None, metavar="DURATION", help="alternate: long exposure (39.65ms).")
@click.option("--gaps", default=None, metavar="G1,G2", help="alternate: gaps after short and long (27.31ms,0.48ms).")
@click.option("--no-gain-compensation", is_flag=True, help="alternate: no gain long/short on short frames.")
@click.option("--codes", default=None, metavar="CODES|FILE", help="coded: 0011,0101,1001,1110 or a code file.")
@click.option("--frame-time", default=None, metavar="DURATION", help="coded/point/box: frame time of each camera.")
@click.option("--cameras", type=int, default=None, help="point/box: number of cameras.")
@click.option("--frames", type=int, default=None, help="Stop after N frames (all cameras together).")
@click.option("--duration", default=None, metavar="DURATION", help="Or stop after this much capture time.")
@click.option("--read-noise", type=float, default=0.0, show_default=True,
              help="sim/replay: read noise sigma, in units of the white level.")
@click.option("--full-well", type=float, default=None, help="sim/replay: electrons at white (Poisson shot noise).")
@click.option("--noise-seed", type=int, default=0, show_default=True, help="sim/replay: seed of the noise.")
@click.option("--split", is_flag=True, help="One stream per camera: OUT must hold %d for the camera id.")
@click.option("--plan", default=None, metavar="TAKES.toml", help="Run a TOML list of takes (batch capture).")
@click.option("--list-scenes", "list_scenes_", is_flag=True, help="List the scenes and their parameters.")
@click.option("--list-drivers", "list_drivers_", is_flag=True, help="List the drivers.")
@click.option("-o", "--output", default="-", show_default=True, metavar="OUT", help="Output; - is stdout.")
@click.option("--format", "format_", default=None, metavar="NAME", help="Output format (default from OUT).")
@common_options
def cli(**kw):
    """Capture frames from a camera under an exposure program."""
    quiet = kw.pop("quiet")
    kw.pop("debug")
    if kw.pop("list_scenes_"):
        return list_scenes()
    if kw.pop("list_drivers_"):
        return list_drivers()
    plan = kw.pop("plan")
    if plan:
        return run_plan(plan, quiet)
    from tvtools.scenes.params import parse_assignments

    try:
        params = parse_assignments(kw.pop("params"))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    kw["format"] = kw.pop("format_")
    t = Take(params=params, **kw)
    if t.output == "-" and sys.stdout.isatty() and not t.split:
        raise UserError("refusing to write binary frames to a terminal; use -o FILE or a pipe")
    run_take(t, quiet)


main = entry_point(cli, "tv-capture")
