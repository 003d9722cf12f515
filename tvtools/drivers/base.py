"""The one camera interface every driver implements.

    with open_camera("sim", scene="fan", width=256, height=240, fps=500,
                     exposure=1.9e-3, frames=1000) as cam:
        header = cam.header
        for frame in cam.frames():
            ...

Life cycle: ``configure(**settings)`` (any number of times before start;
raises :class:`~tvtools.frames.errors.UserError` naming the setting a
driver cannot honour), ``start()`` -> the stream header, ``frames()`` ->
frames with full metadata, ``stop()``. Settings:

==============  ==========================================================
width, height   frame size in pixels (the sensor size, or the ROI's)
roi             (x, y, w, h) region of interest on the sensor, pixels
dtype           ``uint8`` | ``uint16`` | ``float32``
layout          pixel format: ``mono`` | ``rgb`` | ``bayer_rggb`` ...
fps             frame rate of a continuous program, frames/s
exposure        exposure of a continuous program, seconds
gain            analogue gain factor (1 = unity)
trigger         ``free`` (free-running) | ``software`` | ``external``
program         a :class:`~tvtools.drivers.programs.Program` (default:
                continuous at fps/exposure)
frames          stop after this many frames (None: until the source ends)
duration        or after this many seconds of capture time
==============  ==========================================================

Each frame's ``meta.tags["dropped"]`` counts frames the driver lost before
it (only present when non-zero); ``camera.dropped`` is the running total.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from dataclasses import dataclass, fields
from typing import Any

from tvtools.frames.errors import UserError
from tvtools.frames.model import DTYPES, LAYOUTS, Frame, StreamHeader

from .programs import Continuous, Program

TRIGGERS = ("free", "software", "external")


@dataclass
class Settings:
    width: int | None = None
    height: int | None = None
    roi: tuple[int, int, int, int] | None = None
    dtype: str = "uint16"
    layout: str = "mono"
    fps: float | None = None
    exposure: float | None = None
    gain: float = 1.0
    trigger: str = "free"
    program: Program | None = None
    frames: int | None = None
    duration: float | None = None

    def check(self) -> None:
        if self.dtype not in DTYPES:
            raise UserError(f"pixel type {self.dtype!r} is not one of {', '.join(DTYPES)}")
        if self.layout not in LAYOUTS:
            raise UserError(f"pixel format {self.layout!r} is not one of {', '.join(LAYOUTS)}")
        if self.trigger not in TRIGGERS:
            raise UserError(f"trigger {self.trigger!r} is not one of {', '.join(TRIGGERS)}")
        if self.frames is not None and self.frames < 0:
            raise UserError("the frame count must be >= 0")
        if self.duration is not None and not self.duration > 0:
            raise UserError("the duration must be positive")
        if not self.gain > 0:
            raise UserError("the gain must be positive")

    def resolved_program(self) -> Program:
        if self.program is not None:
            return self.program
        if self.fps is None:
            raise UserError("give a frame rate (fps) or a program")
        return Continuous(self.fps, self.exposure, self.gain)


class Camera:
    """Base class of drivers. Subclasses implement ``_start`` (returning the
    header) and ``_frames`` (yielding frames); they may override
    ``configure`` to refuse settings they cannot honour."""

    name = "?"
    #: programs the driver can honour
    programs: tuple[str, ...] = ("continuous",)

    def __init__(self, **options: Any):
        self.options = options
        self.settings = Settings()
        self.header: StreamHeader | None = None
        self.dropped = 0
        self._running = False

    def configure(self, **settings: Any) -> None:
        known = {f.name for f in fields(Settings)}
        for k, v in settings.items():
            if k not in known:
                raise UserError(f"driver {self.name} has no setting {k!r}")
            setattr(self.settings, k, v)
        self.settings.check()
        prog = self.settings.program
        if prog is not None and prog.name not in self.programs:
            raise UserError(f"driver {self.name} cannot run the {prog.name} program "
                            f"(it can run: {', '.join(self.programs)})")

    def start(self) -> StreamHeader:
        if self._running:
            raise UserError(f"camera {self.name} is already started")
        self.header = self._start()
        self._running = True
        return self.header

    def frames(self) -> Iterator[Frame]:
        if not self._running:
            self.start()
        s = self.settings
        t_first = None
        for n, frame in enumerate(self._frames()):
            if s.frames is not None and n >= s.frames:
                break
            if s.duration is not None:
                if t_first is None:
                    t_first = frame.meta.t_start
                if frame.meta.t_start - t_first >= s.duration:
                    break
            yield frame

    def stop(self) -> None:
        if self._running:
            self._running = False
            self._stop()

    # -- for subclasses ---------------------------------------------------
    def _start(self) -> StreamHeader:
        raise NotImplementedError

    def _frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def _stop(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


DRIVERS = {
    "sim": ("tvtools.drivers.sim", "SimCamera", "renders the synthetic scenes, honouring every program exactly"),
    "replay": ("tvtools.drivers.replay", "ReplayCamera",
               "a slower camera made from a high-speed recording by summing its sub-frames"),
    "ffmpeg": ("tvtools.drivers.ffmpeg", "FfmpegCamera",
               "live devices through ffmpeg: V4L2, AVFoundation, DirectShow, lavfi"),
    "genicam": ("tvtools.drivers.genicam", "GenicamCamera",
                "machine-vision cameras through harvesters and a GenTL producer (extra: genicam)"),
}


def list_drivers() -> list[tuple[str, str]]:
    return [(k, v[2]) for k, v in DRIVERS.items()]


def driver_class(name: str) -> type[Camera]:
    if name not in DRIVERS:
        raise UserError(f"unknown driver {name!r} (known: {', '.join(DRIVERS)})")
    module, cls, _ = DRIVERS[name]
    return getattr(importlib.import_module(module), cls)


def open_camera(driver: str, *, settings: dict[str, Any] | None = None, **options: Any) -> Camera:
    """Make and configure a camera. Keyword arguments that are settings
    (see the module docstring) configure it; the rest are the driver's own
    options (``scene=``, ``source=``, ``device=``, ``cti=`` ...)."""
    known = {f.name for f in fields(Settings)}
    conf = dict(settings or {})
    for k in list(options):
        if k in known:
            conf[k] = options.pop(k)
    cam = driver_class(driver)(**options)
    cam.configure(**conf)
    return cam
