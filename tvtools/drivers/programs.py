"""Exposure programs: when each camera's shutter is open, frame by frame.

A program is a repeating *cycle* (one frame period for ``continuous``; a
short and a long exposure for ``alternate``; one frame time of N cameras for
``coded``/``point``/``box``). ``exposures(k)`` gives the exposures of cycle
``k`` in the order their frames are emitted. Each :class:`Exposure` states
its window ``[t_start, t_end]`` (seconds), the open intervals inside it
(``slots``: a coded shutter may close and reopen), the camera id, the gain
the camera applies, and the tags its frame carries. Every driver honours
programs through this one description, so a simulated, replayed or real
camera's frames say exactly what they were.

Programs (002 and 001 give the timings):

* ``continuous``: one exposure of ``exposure`` seconds per period ``1/fps``.
* ``alternate``: short, gap, long, gap, repeating (001's Flea2 HDR timing:
  6.02 ms, 27.31 ms, 39.65 ms, 0.48 ms); short frames get gain long/short so
  static regions match in brightness; frames tagged ``exposure: short|long``.
* ``coded``: N cameras share a frame time T cut into N slots; camera c is
  open during the slots where its code word has a 1 (002), tagged ``code``.
* ``point``: coded with one-hot codes, camera c open during slot c only.
* ``box``: N cameras each open for the whole frame time T, camera c
  starting c·T/N later (staggered box sampling, 002 Fig. 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from tvtools.frames.errors import UserError


@dataclass(frozen=True)
class Exposure:
    """One exposure: a camera's shutter over one frame.

    ``slots``: the open intervals ``((t0, t1), ...)`` in seconds, sorted,
    inside ``[t_start, t_end]``; a plain box exposure has one slot.
    """

    camera_id: int
    t_start: float
    t_end: float
    slots: tuple[tuple[float, float], ...]
    gain: float = 1.0
    tags: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)

    @property
    def open_time(self) -> float:
        """Total time the shutter is open, seconds."""
        return sum(b - a for a, b in self.slots)


class Program:
    """Base class: ``cameras``, ``cycle`` (seconds) and ``exposures(k)``."""

    name = "?"
    cameras = 1
    cycle = 1.0
    frames_per_cycle = 1

    def exposures(self, k: int) -> list[Exposure]:
        raise NotImplementedError

    def longest_open_time(self) -> float:
        return max(e.open_time for e in self.exposures(0))

    def describe(self) -> dict[str, Any]:
        return {"program": self.name}

    def nominal_fps(self) -> float:
        """Frames per second of the whole stream (all cameras)."""
        return self.frames_per_cycle / self.cycle


def _positive(name: str, v: float) -> float:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise UserError(f"{name} must be a positive duration, got {v!r}")
    return float(v)


class Continuous(Program):
    name = "continuous"

    def __init__(self, fps: float, exposure: float | None = None, gain: float = 1.0):
        self.fps = _positive("frame rate", fps)
        self.cycle = 1.0 / self.fps
        self.exposure = self.cycle if exposure is None else float(exposure)
        if not self.exposure >= 0:
            raise UserError(f"exposure must be >= 0, got {exposure!r}")
        if self.exposure > self.cycle * (1 + 1e-9):
            raise UserError(
                f"an exposure of {self.exposure * 1e3:.4g} ms is longer than the frame period "
                f"{self.cycle * 1e3:.4g} ms at {self.fps:g} fps"
            )
        self.exposure = min(self.exposure, self.cycle)
        self.gain = gain

    def exposures(self, k):
        t0 = k / self.fps  # correctly rounded for every k (k * (1 / fps) is not)
        return [Exposure(0, t0, t0 + self.exposure, ((t0, t0 + self.exposure),), self.gain)]

    def describe(self):
        return {"program": self.name, "fps": self.fps, "exposure": self.exposure}


class Alternate(Program):
    """Short, gap1, long, gap2, repeating; two frames per cycle."""

    name = "alternate"
    frames_per_cycle = 2

    def __init__(self, short: float = 6.02e-3, long: float = 39.65e-3, gaps: tuple[float, float] = (27.31e-3, 0.48e-3),
                 compensate_gain: bool = True, gain: float = 1.0):
        self.short = _positive("short exposure", short)
        self.long = _positive("long exposure", long)
        if len(gaps) != 2 or any(not (math.isfinite(g) and g >= 0) for g in gaps):
            raise UserError(f"gaps must be two non-negative durations, got {gaps!r}")
        self.gaps = (float(gaps[0]), float(gaps[1]))
        self.cycle = self.short + self.gaps[0] + self.long + self.gaps[1]
        self.gain = gain
        self.short_gain = gain * (self.long / self.short if compensate_gain else 1.0)

    def exposures(self, k):
        t0 = k * self.cycle
        t1 = t0 + self.short + self.gaps[0]
        return [
            Exposure(0, t0, t0 + self.short, ((t0, t0 + self.short),), self.short_gain, {"exposure": "short"}),
            Exposure(0, t1, t1 + self.long, ((t1, t1 + self.long),), self.gain, {"exposure": "long"}),
        ]

    def describe(self):
        return {"program": self.name, "short": self.short, "long": self.long, "gaps": list(self.gaps),
                "short_gain": self.short_gain}


def parse_codes(text: str) -> list[str]:
    """``"0011,0101,1001,1110"`` -> code words (equal length, 0/1 only)."""
    codes = [c.strip() for c in text.replace(";", ",").split(",") if c.strip()]
    if not codes:
        raise UserError("no codes given")
    n = len(codes[0])
    for c in codes:
        if set(c) - {"0", "1"}:
            raise UserError(f"code {c!r} has characters other than 0 and 1")
        if len(c) != n:
            raise UserError(f"codes must all have {n} slots, {c!r} has {len(c)}")
        if "1" not in c:
            raise UserError(f"code {c!r} never opens the shutter")
    return codes


def _slots_of(code: str, t0: float, slot: float) -> tuple[tuple[float, float], ...]:
    """Merge runs of 1s into open intervals."""
    out = []
    j = 0
    n = len(code)
    while j < n:
        if code[j] == "1":
            s = j
            while j < n and code[j] == "1":
                j += 1
            out.append((t0 + s * slot, t0 + j * slot))
        else:
            j += 1
    return tuple(out)


class Coded(Program):
    """N cameras, each open during the slots where its code has a 1."""

    name = "coded"

    def __init__(self, codes: list[str], frame_time: float, gain: float = 1.0):
        self.codes = list(codes)
        self.cameras = len(self.codes)
        self.frames_per_cycle = self.cameras
        self.frame_time = self.cycle = _positive("frame time", frame_time)
        self.slots = len(self.codes[0])
        self.slot = self.frame_time / self.slots
        self.gain = gain

    def exposures(self, k):
        t0 = k * self.frame_time
        out = []
        for c, code in enumerate(self.codes):
            slots = _slots_of(code, t0, self.slot)
            out.append(Exposure(c, slots[0][0], slots[-1][1], slots, self.gain, {"code": code}))
        return out

    def describe(self):
        return {"program": self.name, "codes": self.codes, "frame_time": self.frame_time}


class Point(Coded):
    name = "point"

    def __init__(self, cameras: int, frame_time: float, gain: float = 1.0):
        if cameras < 1:
            raise UserError("point sampling needs at least one camera")
        super().__init__(["".join("1" if j == c else "0" for j in range(cameras)) for c in range(cameras)],
                         frame_time, gain)


class Box(Program):
    """N cameras, each exposed the whole frame time, staggered by T/N."""

    name = "box"

    def __init__(self, cameras: int, frame_time: float, gain: float = 1.0):
        if cameras < 1:
            raise UserError("box sampling needs at least one camera")
        self.cameras = self.frames_per_cycle = int(cameras)
        self.frame_time = self.cycle = _positive("frame time", frame_time)
        self.gain = gain

    def exposures(self, k):
        out = []
        for c in range(self.cameras):
            t0 = k * self.frame_time + c * self.frame_time / self.cameras
            out.append(Exposure(c, t0, t0 + self.frame_time, ((t0, t0 + self.frame_time),), self.gain,
                                {"phase": c / self.cameras}))
        return out

    def describe(self):
        return {"program": self.name, "cameras": self.cameras, "frame_time": self.frame_time}


PROGRAMS = ("continuous", "alternate", "coded", "point", "box")
