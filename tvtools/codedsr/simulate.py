"""N low-speed cameras from one high-speed stream, in 002's model u = C s + n.

The cameras are the ``replay`` driver (:class:`tvtools.drivers.replay.ReplayCamera`)
running the ``coded``, ``point`` or ``box`` program of
:mod:`tvtools.drivers.programs`: the same code path as ``tv-capture --driver
replay --program coded``. Each sub-frame s_j of the recording (its value in
units of white) stands for one slot of the camera frame time T = N / fps.

Photometry and the scale factor to the paper's u
------------------------------------------------
The replay driver writes ``gain * sum_j s_j * slot / t_ref`` (units of
white; ``t_ref`` the reference exposure, here the program's longest open
time, so no noise-free frame exceeds white). The paper's camera frame is the
plain sum ``u = sum_j s_j`` of the sub-frames its code lets in, so

    u = frame * u_scale / gain,     u_scale = t_ref / slot

(``u_scale`` = the most ones of any code: 3 for 0011,0101,1001,1110; N for
box; 1 for point). ``u_scale``, ``slot`` and ``t_ref`` are written into the
stream's ``metadata["codedsr"]`` and ``tv-codedsr reconstruct`` applies the
factor, so its output is in the recording's units.

Noise
-----
``sigma`` is the standard deviation of the paper's n, i.e. of u, the same
for every camera and program. The replay driver's ``read_noise`` is
Gaussian, independent per pixel and frame, added once per frame *before*
the gain in units of white, i.e. to ``frame / gain``: exactly an additive n
on u scaled by ``slot / t_ref``. So the driver's own noise is used, with
``read_noise = sigma / u_scale``, and reconstruct's output MSE is
``sigma^2 F``. Two conditions keep the model exact and are the defaults
here: float32 samples (no quantisation) and no saturation (a noisy frame may
exceed white or fall below 0; ``saturate=True`` clips like a real sensor).
``photons`` (Q) adds Poisson shot noise first: Q photo-electrons per slot
at white, i.e. ``u ~ Poisson(Q u) / Q`` (the driver's ``full_well`` =
``Q * u_scale``).

Trigger gaps (002 footnote 3: cameras that need dead time between triggered
frames): ``trigger_gap`` seconds (a whole number of sub-frames) of no
exposure after every frame time; the sub-frames inside it are not seen.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tvtools.drivers.programs import Box, Coded, Point, Program
from tvtools.frames.base import FrameReader
from tvtools.frames.errors import UserError
from tvtools.frames.model import FrameMeta, StreamHeader

from .matrices import check_codes


class ArrayReader(FrameReader):
    """Frames from an in-memory array ``(T, H, W[, 3])`` (float32 in units of
    white, or uint8/uint16), regular at ``fps`` with 100 % duty cycle: a
    high-speed stream for the API, the tests and benchmarks."""

    format_name = "array"

    def __init__(self, frames: np.ndarray, fps: float, metadata: dict | None = None, **options):
        super().__init__(**options)
        frames = np.asarray(frames)
        if frames.ndim not in (3, 4):
            raise UserError(f"frames must be (T, H, W) or (T, H, W, 3), got shape {frames.shape}")
        self.frames = frames
        self.fps = float(fps)
        self.header = StreamHeader.for_array(frames[0], fps=self.fps, metadata=dict(metadata or {}))
        self.n_frames = len(frames)
        self.name = "array"
        self._i = 0

    def _read(self, out):
        if self._i >= len(self.frames):
            return None
        i = self._i
        self._i += 1
        data = self.frames[i]
        if out is not None:
            out[...] = data
            data = out
        return data, FrameMeta.regular(i, self.fps)


class GappedProgram(Program):
    """A coded/point program with ``gap`` seconds of dead time after each
    frame time (cycle = frame time + gap). Reuses the wrapped program's
    exposures, shifted by ``k * gap`` for cycle k."""

    def __init__(self, inner: Program, gap: float):
        self.inner = inner
        self.gap = float(gap)
        self.name = inner.name
        self.cameras = inner.cameras
        self.frames_per_cycle = inner.frames_per_cycle
        self.cycle = inner.cycle + self.gap
        self.codes = getattr(inner, "codes", None)

    def exposures(self, k):
        shift = k * self.gap
        return [dataclasses.replace(e, t_start=e.t_start + shift, t_end=e.t_end + shift,
                                    slots=tuple((a + shift, b + shift) for a, b in e.slots), tags=dict(e.tags))
                for e in self.inner.exposures(k)]

    def describe(self):
        d = self.inner.describe()
        d["trigger_gap"] = self.gap
        return d


@dataclass
class SimulationInfo:
    """What ``metadata["codedsr"]`` of a simulated stream says."""

    program: str
    cameras: int
    codes: list[str] | None
    slot: float
    frame_time: float
    trigger_gap: float
    reference_exposure: float
    u_scale: float
    sigma: float
    photons: float | None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["model"] = ("u = C s + n per frame time; u = frame * u_scale / gain (sum of the sub-frames the code lets "
                      "in, units of white of the high-speed stream); n ~ N(0, sigma^2)"
                      + (", after Poisson(photons * u) / photons" if self.photons else ""))
        return d


def make_program(program: str, *, codes: list[str] | None, cameras: int | None, slot: float,
                 trigger_gap: float = 0.0) -> Program:
    """The driver program for ``coded`` (codes), ``point`` or ``box``
    (cameras) with slot length ``slot`` seconds and a trigger gap."""
    if program == "coded":
        if not codes:
            raise UserError("the coded program needs --codes")
        check_codes(codes, n=cameras, where="--codes")
        prog: Program = Coded(list(codes), len(codes[0]) * slot)
    elif program in ("point", "box"):
        if not cameras or cameras < 1:
            raise UserError(f"the {program} program needs --cameras N")
        prog = (Point if program == "point" else Box)(int(cameras), int(cameras) * slot)
    else:
        raise UserError(f"unknown program {program!r} (coded, point, box)")
    if trigger_gap:
        if program == "box":
            raise UserError("--trigger-gap applies to coded and point sampling (box cameras are staggered)")
        if not (trigger_gap > 0 and math.isfinite(trigger_gap)):
            raise UserError("--trigger-gap must be a positive duration")
        ratio = trigger_gap / slot
        if abs(ratio - round(ratio)) > 1e-6:
            raise UserError(f"--trigger-gap {trigger_gap * 1e3:.6g} ms is not a whole number of "
                            f"{slot * 1e3:.6g} ms sub-frames")
        prog = GappedProgram(prog, round(ratio) * slot)
    return prog


def open_simulation(source="-", *, codes: list[str] | None = None, program: str = "coded",
                    cameras: int | None = None, sigma: float = 0.0, photons: float | None = None, seed: int = 0,
                    source_fps: float | None = None, trigger_gap: float = 0.0, dtype: str = "float32",
                    saturate: bool = False, frames: int | None = None, reader: FrameReader | None = None,
                    source_format: str | None = None):
    """Open the N simulated cameras: ``(camera, info)``.

    ``camera`` is an unstarted ``replay`` camera (``open_camera("replay",
    ...)``); its ``start()`` gives the header and ``frames()`` the camera
    frames, every camera's frame of a frame time in camera order, each
    tagged with its camera id and code. ``source``: the high-speed
    recording (any input; or ``reader``, e.g. an :class:`ArrayReader`).
    ``sigma``: noise standard deviation of the paper's u (see the module
    docstring); ``photons``: Poisson photo-electrons per slot at white.
    ``frames``: stop after this many camera frames (all cameras)."""
    from tvtools.drivers import open_camera
    from tvtools.frames import open_reader

    if not (sigma >= 0 and math.isfinite(sigma)):
        raise UserError(f"--sigma must be a non-negative number, got {sigma!r}")
    if photons is not None and not (photons > 0 and math.isfinite(photons)):
        raise UserError(f"--photons must be positive, got {photons!r}")
    if reader is None:
        reader = open_reader(source, format=source_format)
    try:
        h = reader.header
        fps = source_fps or h.fps
        if not fps:
            raise UserError("the recording has no frame rate: give --source-fps (its real capture rate)")
        slot = 1.0 / fps
        prog = make_program(program, codes=codes, cameras=cameras, slot=slot, trigger_gap=trigger_gap)
        t_ref = prog.longest_open_time()
        u_scale = t_ref / slot
        settings: dict[str, Any] = {"program": prog, "dtype": dtype}
        if frames is not None:
            settings["frames"] = int(frames)
        cam = open_camera("replay", settings=settings, source=source, reader=reader, source_fps=source_fps,
                          read_noise=sigma / u_scale, full_well=None if photons is None else photons * u_scale,
                          noise_seed=seed, reference_exposure=t_ref, saturate=saturate)
    except BaseException:
        reader.close()
        raise
    info = SimulationInfo(program=program, cameras=prog.cameras, codes=getattr(prog, "codes", None), slot=slot,
                          frame_time=prog.cameras * slot if program != "coded" else len(codes[0]) * slot,
                          trigger_gap=float(getattr(prog, "gap", 0.0)), reference_exposure=t_ref,
                          u_scale=u_scale, sigma=float(sigma), photons=photons)
    return cam, info


def simulate(frames: np.ndarray, fps: float, **kw) -> tuple[StreamHeader, list, SimulationInfo]:
    """In-memory convenience: high-speed ``frames`` (T, H, W[, 3]) at ``fps``
    -> (header, camera frames, info). Keyword arguments as
    :func:`open_simulation`."""
    cam, info = open_simulation(reader=ArrayReader(frames, fps), source="array", **kw)
    with cam:
        header = cam.start()
        out = list(cam.frames())
    header.metadata["codedsr"] = info.to_dict()
    return header, out, info
