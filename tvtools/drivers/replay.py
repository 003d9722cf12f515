"""The ``replay`` driver: a slower camera made from a high-speed recording.

Each sub-frame j of the recording stands for the light of its period
``[t_j, t_{j+1})`` (its own exposure window's start to the next frame's
start: the recording is taken as a piecewise-constant signal, exact when it
was captured with a 100 % duty cycle). An output exposure collects

    s = gain * sum_j v_j * p_j / t_ref      (v_j in units of white, p_j its period)

over the sub-frames inside its open intervals: the same photometry as the
``sim`` driver, so replaying a ``sim`` high-speed stream reproduces
``sim``'s direct long, alternate or coded exposures (how 002 emulated 15
cameras from 500 fps footage). Program times are measured from the first
sub-frame's start. Every open interval must start and end on sub-frame
boundaries (within 1e-6 of a period); a program that cuts a sub-frame
is refused with the offending times. Memory: one accumulator per exposure
open at once (N for ``box``, 1 or 2 otherwise), never the recording.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import numpy as np

from tvtools.frames.errors import UserError
from tvtools.frames.model import Frame, FrameMeta

from .base import Camera
from .sensor import Sensor
from .sim import exposure_tags

_TOL = 1e-6  # of a sub-frame period


class _Pending:
    """An output exposure being accumulated."""

    def __init__(self, e, t0: float):
        self.e = e
        self.slots = [(a + t0, b + t0) for a, b in e.slots]
        self.t_end = e.t_end + t0
        self.acc = None
        self.covered = 0.0  # seconds of open shutter covered by sub-frames so far


class ReplayCamera(Camera):
    """Options: ``source`` (any readable input, a path or ``-``),
    ``source_format``, ``read_noise``, ``full_well``, ``noise_seed``,
    ``reference_exposure``, ``source_fps`` (re-time the recording: its real
    capture rate, e.g. 600 for a clip stored at 29.97 fps; not ``fps``, which
    is the camera's own frame-rate setting)."""

    name = "replay"
    programs = ("continuous", "alternate", "coded", "point", "box")

    def __init__(self, source="-", source_format: str | None = None, read_noise: float = 0.0,
                 full_well: float | None = None, noise_seed: int = 0, reference_exposure: float | None = None,
                 source_fps: float | None = None, saturate: bool = True, reader=None):
        super().__init__()
        self.source, self.source_format, self.source_fps = source, source_format, source_fps
        self.sensor_opts = dict(read_noise=read_noise, full_well=full_well, seed=noise_seed, saturate=saturate)
        self.reference_exposure = reference_exposure
        self._reader = reader

    def configure(self, **settings):
        super().configure(**settings)
        self._dtype_given = getattr(self, "_dtype_given", False) or "dtype" in settings

    def _start(self):
        from tvtools.frames import open_reader

        s = self.settings
        self.program = s.resolved_program()
        if self._reader is None:
            self._reader = open_reader(self.source, format=self.source_format)
        rh = self._reader.header
        if s.roi is not None:
            raise UserError("the replay driver has no roi; crop the recording with tv-convert --crop")
        layout = rh.layout if s.layout in (None, "mono") and rh.layout != "mono" else s.layout
        if layout != rh.layout:
            raise UserError(f"the replay driver keeps the recording's layout ({rh.layout}); {layout} was asked")
        self.in_black, self.in_white = rh.black_level, rh.white_level
        self.retime = None
        if self.source_fps is not None and rh.fps:
            self.retime = rh.fps / self.source_fps
        dtype = s.dtype if getattr(self, "_dtype_given", False) else rh.dtype
        self.sensor = Sensor(layout=rh.layout, dtype=dtype, **self.sensor_opts)
        self.t_ref = self.reference_exposure or self.program.longest_open_time()
        src = dict(rh.metadata.get("source", {})) if isinstance(rh.metadata.get("source"), dict) else {}
        meta = {
            "source": {"driver": "replay", "recording": str(self.source), "recording_fps": self.source_fps or rh.fps,
                       "recording_source": src},
            "program": self.program.describe(),
            "photometry": {"reference_exposure": self.t_ref,
                           "model": "gain * sum of sub-frame value x sub-frame period over the open shutter "
                                    "/ reference_exposure"},
            "sensor": self.sensor.describe(),
        }
        if "history" in rh.metadata:
            meta["history"] = list(rh.metadata["history"])
        return self.sensor.header(rh.width, rh.height, self.program.nominal_fps(), meta)

    def _subframes(self) -> Iterator[tuple[np.ndarray, float, float]]:
        """(value in units of white, period start, period end), one sub-frame ahead."""
        prev = None
        for f in self._reader:
            if self.retime is not None:
                t, t_end = f.meta.t_start * self.retime, f.meta.t_end * self.retime
            elif self.source_fps is not None:  # no rate in the recording: frame numbers give the time
                t = f.meta.index / self.source_fps
                t_end = t + 1.0 / self.source_fps
            else:
                t, t_end = f.meta.t_start, f.meta.t_end
            if prev is not None:
                yield prev[0], prev[1], t
            v = (f.data.astype(np.float64) - self.in_black) / (self.in_white - self.in_black)
            prev = (v, t, t_end)
        if prev is not None:
            # the last frame's period: the previous spacing where known, else its exposure
            period = self._last_period if self._last_period else prev[2] - prev[1]
            yield prev[0], prev[1], prev[1] + period

    def _frames(self) -> Iterator[Frame]:
        self._last_period = None
        pending: deque[_Pending] = deque()
        t_origin = None
        k = 0  # next program cycle to schedule
        n = 0
        for v, a, b in self._subframes():
            if t_origin is None:
                t_origin = a
            period = b - a
            self._last_period = period
            eps = _TOL * period
            # schedule every exposure that starts before this sub-frame ends
            while True:
                ex = self.program.exposures(k)
                if min(e.t_start for e in ex) + t_origin >= b - eps:
                    break
                pending.extend(_Pending(e, t_origin) for e in ex)
                k += 1
            for p in pending:
                for s0, s1 in p.slots:
                    if s1 <= a + eps or s0 >= b - eps:
                        continue
                    if s0 > a + eps or s1 < b - eps:
                        raise UserError(
                            f"the program cuts the recording's sub-frame [{a:.9g}, {b:.9g}] s with an open "
                            f"interval [{s0:.9g}, {s1:.9g}] s: choose exposures that are multiples of its "
                            f"{period * 1e3:.6g} ms period"
                        )
                    contrib = v * period
                    p.acc = contrib if p.acc is None else p.acc + contrib
                    p.covered += period
            # emit, in program order, every exposure that is complete
            while pending and pending[0].t_end <= b + eps:
                p = pending.popleft()
                yield self._finish(p, n)
                n += 1
        # the recording ended: exposures not fully covered are dropped (never emitted partial)

    def _finish(self, p: _Pending, n: int) -> Frame:
        e = p.e
        want = e.open_time
        if abs(p.covered - want) > 1e-6 * max(want, 1e-12) + 1e-12:
            raise UserError(f"frame {n}: sub-frames cover {p.covered * 1e3:.6g} ms of a {want * 1e3:.6g} ms exposure "
                            "(the recording has gaps or irregular timing)")
        acc = p.acc if p.acc is not None else 0.0
        data = self.sensor.capture(np.asarray(acc) * (e.gain / self.t_ref), e.gain)
        tags = exposure_tags(e)
        meta = FrameMeta(index=n, t_start=e.t_start + self._origin_of(p), t_end=p.t_end, gain=e.gain,
                         camera_id=e.camera_id, tags=tags)
        return Frame(data, meta)

    @staticmethod
    def _origin_of(p: _Pending) -> float:
        return p.slots[0][0] - p.e.slots[0][0]

    def _stop(self):
        if self._reader is not None:
            self._reader.close()
