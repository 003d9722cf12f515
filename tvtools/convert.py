"""tv-convert: any supported input to any supported output, with display
helpers (black level, demosaic, scaling, gamma, crop, frame range, re-timing).

Order of operations on each selected frame, in float64 on linear values:
crop -> black-level subtraction -> bilinear demosaic -> scaling to the
output type's range -> gamma -> rounding. With none of the value options
the samples pass through untouched (bit-exact).
"""

from __future__ import annotations

from dataclasses import dataclass

import click
import numpy as np

from tvtools.cli.common import (
    common_options,
    entry_point,
    input_option,
    output_options,
    output_stream,
    parse_duration,
    warn,
)
from tvtools.cli.progress import Progress
from tvtools.frames import ops
from tvtools.frames.errors import UserError
from tvtools.frames.model import DTYPES, dtype_max

EXAMPLES = """\b
Examples:
  tv-convert -i clip.tvf -o clip.y4m
  ffmpeg -i in.mp4 -f yuv4mpegpipe - | tv-convert -o frames.npz
  tv-convert -i raws/ --black-level auto --demosaic --dtype uint8 --gamma srgb -o preview/frame_%04d.png
  tv-convert -i guitar.mp4 --fps 600 --frames 0:64 -o guitar.tvf
"""


@dataclass
class Options:
    input: str
    output: str
    format: str | None
    input_format: str | None
    frames: str | None
    crop: str | None
    black_level: str | None
    demosaic: bool
    dtype: str | None
    scale: str
    gamma: str | None
    fps: float | None
    exposure: float | None
    nonfinite: str
    quiet: bool
    y4m_meta: bool = False


class Converter:
    """The per-frame transform and the output header it implies."""

    def __init__(self, o: Options, header):
        self.o = o
        self.inh = header
        self.crop = ops.parse_crop(o.crop) if o.crop else None
        h = header
        changes: dict = {}
        if self.crop:
            x, y, w, hh = self.crop
            if x + w > h.width or y + hh > h.height:
                raise UserError(f"crop {o.crop} lies outside the {h.width}x{h.height} frame")
            if h.is_bayer and (w % 2 or hh % 2):
                raise UserError("a crop of a Bayer frame needs even width and height")
            changes.update(width=w, height=hh, layout=ops.crop_layout(h.layout, x, y))
        self.layout = changes.get("layout", h.layout)
        self.black = None
        if o.black_level is not None:
            self.black = h.black_level if o.black_level == "auto" else float(o.black_level)
        if o.demosaic and not h.is_bayer:
            raise UserError(f"--demosaic needs Bayer input, this stream is {h.layout}")
        self.out_dtype = o.dtype or h.dtype
        if self.out_dtype not in DTYPES:
            raise UserError(f"--dtype must be one of {', '.join(DTYPES)}")
        self.value_ops = bool(self.black is not None or o.demosaic or self.out_dtype != h.dtype or o.gamma)
        black, white = h.black_level, h.white_level
        if self.black is not None:
            black, white = 0.0, white - self.black
            changes.update(black_level=0.0, white_level=white)
        if o.demosaic:
            changes.update(layout="rgb", channels=3)
        self.src_black, self.src_white = black, white
        if self.value_ops:
            changes["dtype"] = self.out_dtype
            if o.scale == "range" and (self.out_dtype != h.dtype or o.gamma):
                changes.update(black_level=0.0, white_level=dtype_max(self.out_dtype))
        if o.fps is not None:
            changes["fps"] = o.fps
        self.header = h.with_history("tv-convert", {k: v for k, v in vars(o).items()
                                                    if v not in (None, False) and k not in ("quiet",)}, **changes)
        if o.gamma:
            self.header.metadata["transfer"] = "srgb" if o.gamma.lower() == "srgb" else f"gamma {o.gamma}"
        self.clipped = 0

    def frame(self, data: np.ndarray) -> np.ndarray:
        o = self.o
        if self.crop:
            x, y, w, h = self.crop
            data = data[y : y + h, x : x + w]
        if not self.value_ops:
            return np.ascontiguousarray(data)
        v = data.astype(np.float64)
        if self.black is not None:
            v -= self.black
        if o.demosaic:
            v = ops.demosaic_bilinear(v, self.layout[6:].upper())
        rescale = o.scale == "range" and (self.out_dtype != self.inh.dtype or o.gamma)
        if rescale:
            unit = ops.to_unit(v, self.src_black, self.src_white)
            if o.gamma:
                unit = ops.apply_gamma(unit, o.gamma)
            out, clipped = ops.quantise(unit, self.out_dtype)
        elif self.out_dtype == "float32":
            out, clipped = v.astype(np.float32), 0
        else:
            top = dtype_max(self.out_dtype)
            r = np.rint(v)
            clipped = int(np.count_nonzero((r < 0) | (r > top)))
            out = np.clip(r, 0, top).astype(self.out_dtype)
        self.clipped += clipped
        return out


def run_convert(o: Options) -> None:
    from tvtools.frames import open_reader
    from tvtools.frames.model import Frame

    start, stop, step = ops.parse_range(o.frames) if o.frames else (0, None, 1)
    with open_reader(o.input, format=o.input_format, nonfinite=o.nonfinite) as r:
        conv = Converter(o, r.header)
        ratio = None
        if o.fps is not None and r.header.fps:
            ratio = r.header.fps / o.fps
        total = None
        if r.n_frames is not None:
            end = r.n_frames if stop is None else min(stop, r.n_frames)
            total = max(0, (end - start + step - 1) // step)
        wopts = {}
        if o.y4m_meta:
            from tvtools.frames.registry import output_format

            if output_format(o.output, o.format).name != "y4m":
                raise UserError("--y4m-meta applies to y4m output only")
            wopts["tvmeta"] = True
        with output_stream(o.output, conv.header, format=o.format, **wopts) as w, Progress(total, quiet=o.quiet) as prog:
            pos = -1
            while True:
                if stop is not None and pos + 1 >= stop:
                    break
                f = r.read()
                if f is None:
                    break
                pos += 1
                if pos < start or (pos - start) % step:
                    continue
                meta = f.meta
                if o.fps is not None:
                    # Re-time: the clip plays as if captured at o.fps, all times scaled.
                    if ratio is not None:
                        t0, t1 = meta.t_start * ratio, meta.t_end * ratio
                    else:
                        t0 = pos / o.fps
                        t1 = t0 + 1.0 / o.fps
                    meta = meta.copy(t_start=t0, t_end=t1)
                if o.exposure is not None:
                    meta = meta.copy(t_end=meta.t_start + o.exposure)
                w.write(Frame(conv.frame(f.data), meta))
                prog.update()
    if conv.clipped:
        warn(f"{conv.clipped} samples were clipped to the {conv.out_dtype} range")


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@input_option
@output_options
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format (default: detected).")
@click.option("--frames", default=None, metavar="START:STOP[:STEP]",
              help="Select frames by position (0-based, STOP exclusive), or one frame N.")
@click.option("--crop", default=None, metavar="WxH+X+Y", help="Crop to a rectangle (pixels). Bayer patterns follow.")
@click.option("--black-level", default=None, metavar="auto|VALUE",
              help="Subtract the header's black level (auto) or VALUE; the white level follows.")
@click.option("--demosaic", is_flag=True, help="Bilinear demosaic of Bayer frames into RGB.")
@click.option("--dtype", type=click.Choice(DTYPES), default=None, help="Output sample type.")
@click.option("--scale", type=click.Choice(["range", "none"]), default="range", show_default=True,
              help="range: when the sample type changes or --gamma is given, map [black, white] onto the output "
                   "type's range (float: 0..1); otherwise, and with none, code values are kept (the header's "
                   "levels say what they mean).")
@click.option("--gamma", default=None, metavar="srgb|G", help="Encode for display: sRGB curve or power 1/G.")
@click.option("--fps", type=float, default=None, help="Re-time: the stream plays as if captured at this rate.")
@click.option("--exposure", default=None, metavar="DURATION", help="Set every frame's exposure (e.g. 1.9ms).")
@click.option("--nonfinite", type=click.Choice(["error", "keep", "zero"]), default="error", show_default=True,
              help="NaN/Inf samples in float input: refuse, pass through, or replace by 0.")
@click.option("--y4m-meta", is_flag=True,
              help="y4m output: carry the whole header and per-frame metadata in X parameters "
                   "(exact for tvtools readers; ffmpeg refuses such streams).")
@common_options
def cli(input_, output, format_, input_format, frames, crop, black_level, demosaic, dtype, scale, gamma, fps,
        exposure, nonfinite, y4m_meta, quiet, debug):
    """Convert frames between formats (tvf, y4m, npz, video, image
    sequences, RAW stills, Photron recordings), with display helpers."""
    if fps is not None and not fps > 0:
        raise UserError("--fps must be positive")
    if black_level not in (None, "auto"):
        try:
            float(black_level)
        except ValueError:
            raise UserError(f"--black-level must be auto or a number, got {black_level!r}") from None
    run_convert(Options(input=input_, output=output, format=format_, input_format=input_format, frames=frames,
                        crop=crop, black_level=black_level, demosaic=demosaic, dtype=dtype, scale=scale,
                        gamma=gamma, fps=fps, exposure=parse_duration(exposure), nonfinite=nonfinite, quiet=quiet,
                        y4m_meta=y4m_meta))


main = entry_point(cli, "tv-convert")

if __name__ == "__main__":  # pragma: no cover
    main()
