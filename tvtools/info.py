"""tv-info: describe a stream: header, frame count, timing, statistics.

Reads any supported input (a live pipe too: with ``--frames`` each frame's
line is printed as the frame arrives) and writes text, or JSON with
``--json``, on stdout. Memory is O(one frame).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass

import click
import numpy as np

from tvtools.cli.common import common_options, entry_point, input_option

EXAMPLES = """\b
Examples:
  tv-info clip.tvf
  tv-capture --driver sim --scene fan --frames 100 | tv-info --frames
  tv-info --json frames/ | python -m json.tool
"""


@dataclass
class Options:
    input: str
    input_format: str | None
    frames: bool
    as_json: bool
    stats: bool
    nonfinite: str


class TimingSummary:
    """Running exposure-timing and value statistics (O(1) memory)."""

    def __init__(self) -> None:
        self.n = 0
        self.first_start = self.last_start = None
        self.exp_min, self.exp_max, self.exp_sum = math.inf, -math.inf, 0.0
        self.gap_min, self.gap_max = math.inf, -math.inf
        self.period_min, self.period_max = math.inf, -math.inf
        self.cameras: dict[int, int] = {}
        self.exposures: dict[float, int] = {}
        self.gains: set[float] = set()
        self.vmin, self.vmax, self.vsum, self.vcount = math.inf, -math.inf, 0.0, 0
        self.nonfinite, self.nonfinite_frames = 0, 0  # NaN/Inf samples kept (--nonfinite keep), excluded
        self._last_end: dict[int, float] = {}
        self._last_start: dict[int, float] = {}

    def add(self, meta, stats, nonfinite: int = 0) -> None:
        self.n += 1
        if nonfinite:
            self.nonfinite += nonfinite
            self.nonfinite_frames += 1
        if self.first_start is None:
            self.first_start = meta.t_start
        self.last_start = meta.t_start
        e = meta.exposure
        self.exp_min, self.exp_max, self.exp_sum = min(self.exp_min, e), max(self.exp_max, e), self.exp_sum + e
        if len(self.exposures) < 16:
            key = round(e, 9)
            self.exposures[key] = self.exposures.get(key, 0) + 1
        cam = meta.camera_id
        self.cameras[cam] = self.cameras.get(cam, 0) + 1
        if len(self.gains) < 16:
            self.gains.add(meta.gain)
        if cam in self._last_end:
            gap = meta.t_start - self._last_end[cam]
            self.gap_min, self.gap_max = min(self.gap_min, gap), max(self.gap_max, gap)
            p = meta.t_start - self._last_start[cam]
            self.period_min, self.period_max = min(self.period_min, p), max(self.period_max, p)
        self._last_end[cam] = meta.t_end
        self._last_start[cam] = meta.t_start
        if stats is not None:
            lo, hi, mean, count = stats
            self.vmin, self.vmax = min(self.vmin, lo), max(self.vmax, hi)
            self.vsum += mean * count
            self.vcount += count

    def to_dict(self) -> dict:
        d: dict = {"frames": self.n}
        if not self.n:
            return d
        d["t_first"] = self.first_start
        d["t_last"] = self.last_start
        per_cam = max(self.cameras.values())
        if per_cam > 1 and self.last_start > self.first_start:
            d["measured_fps"] = (per_cam - 1) / (self.last_start - self.first_start)
        d["exposure"] = {"min": self.exp_min, "mean": self.exp_sum / self.n, "max": self.exp_max}
        if len(self.exposures) < 16 and len(self.exposures) > 1:
            d["exposure"]["distinct"] = {str(k): v for k, v in sorted(self.exposures.items())}
        if self.period_max > -math.inf:
            d["period"] = {"min": self.period_min, "max": self.period_max}
            d["gap"] = {"min": self.gap_min, "max": self.gap_max}
        d["cameras"] = {str(k): v for k, v in sorted(self.cameras.items())}
        d["gains"] = sorted(self.gains) if len(self.gains) < 16 else "many"
        if self.vcount:
            d["values"] = {"min": self.vmin, "max": self.vmax, "mean": self.vsum / self.vcount}
        if self.nonfinite:
            d.setdefault("values", {}).update(nonfinite=self.nonfinite, nonfinite_frames=self.nonfinite_frames)
        return d


def frame_stats(data: np.ndarray) -> tuple[float, float, float, int]:
    """(min, max, mean, count) of finite samples (NaN-safe for float)."""
    if data.dtype.kind == "f":
        finite = data[np.isfinite(data)]
        if not finite.size:
            return math.nan, math.nan, math.nan, 0
        data = finite
    return float(data.min()), float(data.max()), float(data.mean(dtype=np.float64)), int(data.size)


def _ms(t: float) -> str:
    return f"{t * 1e3:.4g} ms"


def _frame_line(meta, stats, nonfinite: int = 0) -> str:
    s = f"{meta.index:8d}  t={meta.t_start:.9f}..{meta.t_end:.9f} s  exp={_ms(meta.exposure)}  "
    s += f"gain={meta.gain:g}  cam={meta.camera_id}"
    if stats is not None:
        s += f"  min={stats[0]:g} mean={stats[2]:.6g} max={stats[1]:g}"
    if nonfinite:
        s += f"  nonfinite={nonfinite}"
    if meta.tags:
        s += "  tags=" + json.dumps(meta.tags, separators=(",", ":"), sort_keys=True)
    return s


def describe(header, fmt: str, name: str, n_frames) -> list[str]:
    h = header
    lines = [
        f"input:     {name} ({fmt})",
        f"size:      {h.width}x{h.height}, {h.channels} channel{'s' if h.channels > 1 else ''}, {h.dtype}, {h.layout}",
        f"rate:      {h.fps:g} fps (nominal)" if h.fps else "rate:      unknown (see frame times)",
        f"levels:    black {h.black_level:g}, white {h.white_level:g}",
    ]
    meta = dict(h.metadata)
    hist = meta.pop("history", None)
    if meta:
        lines.append("metadata:  " + json.dumps(meta, sort_keys=True, default=str))
    if hist:
        lines.append("history:   " + " | ".join(str(e.get("tool", "?")) for e in hist if isinstance(e, dict)))
    if n_frames is not None:
        lines.append(f"declared:  {n_frames} frames")
    return lines


def summary_lines(d: dict) -> list[str]:
    lines = [f"frames:    {d['frames']}"]
    if not d["frames"]:
        return lines
    lines.append(f"timing:    t_start {d['t_first']:.9g} .. {d['t_last']:.9g} s")
    if "measured_fps" in d:
        lines[-1] += f", measured {d['measured_fps']:.6g} fps per camera"
    e = d["exposure"]
    line = f"exposure:  min {_ms(e['min'])}, mean {_ms(e['mean'])}, max {_ms(e['max'])}"
    if "distinct" in e:
        line += "; distinct: " + ", ".join(f"{_ms(float(k))} x{v}" for k, v in e["distinct"].items())
    lines.append(line)
    if "gap" in d:
        lines.append(
            f"gaps:      {_ms(d['gap']['min'])} .. {_ms(d['gap']['max'])} between exposures; "
            f"period {_ms(d['period']['min'])} .. {_ms(d['period']['max'])}"
        )
    lines.append("cameras:   " + ", ".join(f"{k} ({v} frames)" for k, v in d["cameras"].items()))
    lines.append("gains:     " + (", ".join(f"{g:g}" for g in d["gains"]) if isinstance(d["gains"], list) else "many"))
    if "values" in d:
        v = d["values"]
        line = f"values:    min {v['min']:g}, mean {v['mean']:.6g}, max {v['max']:g}" if "min" in v else "values:   "
        if v.get("nonfinite"):
            line += (f"{';' if 'min' in v else ''} {v['nonfinite']} NaN/Inf samples in {v['nonfinite_frames']} "
                     "frame(s), excluded from the statistics")
        lines.append(line)
    return lines


def run_info(o: Options) -> None:
    from tvtools.frames import open_reader

    out = sys.stdout
    with open_reader(o.input, format=o.input_format, nonfinite=o.nonfinite) as r:
        summary = TimingSummary()
        if not o.as_json:
            out.write("\n".join(describe(r.header, r.format_name, r.name, r.n_frames)) + "\n")
            out.flush()
        frames_json = []
        buf = r.header.empty_frame()
        try:
            while (f := r.read(out=buf)) is not None:
                stats = frame_stats(f.data) if o.stats else None
                bad = f.data.size - stats[3] if stats is not None and f.data.dtype.kind == "f" else 0
                summary.add(f.meta, stats, bad)
                if o.frames:
                    if o.as_json:
                        d = f.meta.to_dict()
                        if stats:
                            d.update(min=stats[0], max=stats[1], mean=stats[2])
                        if bad:
                            d["nonfinite"] = bad
                        frames_json.append(d)
                    else:
                        out.write(_frame_line(f.meta, stats, bad) + "\n")
                        out.flush()
        finally:
            # A truncated or corrupt stream still gets the summary of what arrived.
            if o.as_json:
                doc = {"format": r.format_name, "input": r.name, "header": r.header.to_dict(),
                       "declared_frames": r.n_frames, "summary": summary.to_dict()}
                if o.frames:
                    doc["frame_list"] = frames_json
                out.write(json.dumps(doc, indent=2, default=str) + "\n")
            else:
                out.write("\n".join(summary_lines(summary.to_dict())) + "\n")
            out.flush()


@click.command(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("file", required=False, metavar="[FILE|-]")
@input_option
@click.option("--input-format", default=None, metavar="NAME", help="Force the input format (default: detected).")
@click.option("--frames", "list_frames", is_flag=True, help="List every frame's metadata and statistics.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable JSON instead of text.")
@click.option("--no-stats", is_flag=True, help="Skip the per-frame sample statistics (faster).")
@click.option("--nonfinite", type=click.Choice(["error", "keep", "zero"]), default="keep", show_default=True,
              help="NaN/Inf in float frames: refuse, keep (reported in the stats as excluded), or zero.")
@common_options
def cli(file, input_, input_format, list_frames, as_json, no_stats, nonfinite, quiet, debug):
    """Describe a frame stream or file: header, frame count, exposure timing,
    per-frame statistics."""
    run_info(Options(input=file or input_, input_format=input_format, frames=list_frames, as_json=as_json,
                     stats=not no_stats, nonfinite=nonfinite))


main = entry_point(cli, "tv-info")

if __name__ == "__main__":  # pragma: no cover
    main()
