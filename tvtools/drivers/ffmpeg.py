"""Live capture through the ffmpeg binary that imageio-ffmpeg ships.

    with open_camera("ffmpeg", device="lavfi:testsrc2=size=640x480:rate=30",
                     fps=25, layout="mono", dtype="uint8", frames=100) as cam:
        for frame in cam.frames():
            ...

Options
-------
device : str
    A capture device, opened with the platform's input format: a V4L2 path
    on Linux (``/dev/video0`` -> ``-f v4l2 -i /dev/video0``), an
    AVFoundation index or name on macOS, a DirectShow name on Windows
    (``video=`` is added when missing). Or ``FORMAT:SPEC``, meaning ffmpeg's
    ``-f FORMAT -i SPEC`` (``lavfi:testsrc2=size=640x480:rate=30``,
    ``v4l2:/dev/video2``, ``x11grab::0.0``).
timeout : float
    Seconds to wait for the first frame, and for each frame's timestamp
    (default 10).
realtime : bool
    Read the input at its native rate (ffmpeg's ``-re``): a virtual
    ``lavfi`` source then paces like a camera instead of running flat out
    (after ffmpeg's initial burst, half a second of frames by default).

Settings
--------
width, height
    Devices: the capture mode (``-video_size``). Other inputs (``lavfi``),
    which have their own size: a ``scale`` filter to that size.
roi
    ``(x, y, w, h)`` cropped (``crop`` filter) from the width x height
    picture; the frames are then w x h.
fps
    Devices: ``-framerate`` (the device's mode; ffmpeg never duplicates
    frames for it), and the header's ``fps`` is the rate the device then
    reports (``metadata["requested_fps"]`` the one asked for). Other inputs:
    an ``fps`` filter, which drops or repeats source frames to that rate.
layout, dtype
    ``mono`` or ``rgb`` (``-pix_fmt gray|rgb24``, ``gray16le|rgb48le`` for
    uint16; float32 is the 16-bit output scaled to 0..1). Bayer layouts are
    refused: ffmpeg cannot mosaic.
exposure, gain, trigger
    ffmpeg cannot set them: anything but the defaults is refused.

Timestamps come from ffmpeg itself: the last filter is ``showinfo``, which
logs each frame's integer ``pts`` and the filter's time base on stderr; a
reader thread pairs them with the frames read from stdout by showinfo's frame
number ``n``. For V4L2 these are the kernel's capture times, for ``lavfi``
the source's (or the fps filter's) exact times. Times are relative to the
first frame (``t_start`` of frame 0 is 0). ffmpeg cannot say how long a
frame was exposed: ``t_end = t_start + 1/fps`` and the header says
``metadata["exposure_assumed"] = True``. A gap of more than 1.5 frame
periods counts the missing frames in ``camera.dropped`` and in the next
frame's ``tags["dropped"]``. A frame without a usable timestamp (no pts, or
one not after the previous frame's) gets the previous time plus one period
and ``tags["timestamp_estimated"] = True``. Frames are display-encoded
video, not linear light: ``metadata["transfer"] = "srgb"`` (assumed).
"""

from __future__ import annotations

import collections
import queue
import re
import subprocess
import sys
import threading
import weakref
from collections.abc import Iterator
from fractions import Fraction
from typing import Any

import numpy as np

from tvtools.frames.errors import MissingDependencyError, UserError
from tvtools.frames.model import Frame, FrameMeta, StreamHeader

from .base import Camera

OPTIONS = ("device", "timeout", "realtime")
#: ffmpeg input formats whose size and rate are filters, not input options
_VIRTUAL = ("lavfi",)
#: (layout, dtype) -> ffmpeg pix_fmt, numpy type read from the pipe
_PIX_FMTS = {
    ("mono", "uint8"): ("gray", "u1"),
    ("mono", "uint16"): ("gray16le", "<u2"),
    ("mono", "float32"): ("gray16le", "<u2"),
    ("rgb", "uint8"): ("rgb24", "u1"),
    ("rgb", "uint16"): ("rgb48le", "<u2"),
    ("rgb", "float32"): ("rgb48le", "<u2"),
}
_FORMAT_PREFIX = re.compile(r"^([a-z][a-z0-9_]+):(.*)$", re.S)
_SHOWINFO = re.compile(r"\bn:\s*(\d+)\s+pts:\s*(\S+)\s+pts_time:")
_CONFIG = re.compile(r"config in time_base:\s*(\d+)/(\d+),\s*frame_rate:\s*(\d+)/(\d+)")
_LEVEL = re.compile(r"^(?:\[[^\]]*@[^\]]*\]\s*)?\[(\w+)\]\s?(.*)$")
_SIZE = re.compile(r",\s(\d+)x(\d+)")
_FPS = re.compile(r"(\d+(?:\.\d+)?)(k?) fps")


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def ffmpeg_exe() -> str:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise MissingDependencyError("the ffmpeg driver needs imageio-ffmpeg (pip install imageio-ffmpeg)") from None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:
        raise MissingDependencyError(f"no ffmpeg binary: {exc}") from None


def parse_device(device: str, platform: str | None = None) -> tuple[str, str]:
    """``device=`` -> (ffmpeg input format, input spec).

    ``FORMAT:SPEC`` (FORMAT: two or more lower-case letters, digits or ``_``)
    gives ``-f FORMAT -i SPEC``; anything else is a device of the platform's
    capture format: v4l2 (Linux), avfoundation (macOS), dshow (Windows).
    """
    if not isinstance(device, str) or not device:
        raise UserError("the ffmpeg driver needs device=: a device (/dev/video0) or FORMAT:SPEC "
                        "(e.g. lavfi:testsrc2=size=640x480:rate=30)")
    m = _FORMAT_PREFIX.match(device)
    if m:
        return m.group(1), m.group(2)
    platform = platform or sys.platform
    if platform.startswith("linux"):
        return "v4l2", device
    if platform == "darwin":
        return "avfoundation", device
    if platform in ("win32", "cygwin"):
        return "dshow", device if "=" in device else "video=" + device
    raise UserError(f"no default ffmpeg capture format on {platform}: give device=FORMAT:SPEC")


class _Stderr:
    """Reads ffmpeg's stderr (``-loglevel level+info``) on a thread: showinfo
    timestamps go to a queue, the output stream's size and rate are noted
    (``ready`` is set once they are, or at EOF), error lines are kept."""

    def __init__(self, pipe):
        self.pipe = pipe
        self.pts: queue.Queue = queue.Queue()
        self.ready = threading.Event()
        self.errors: list[str] = []
        self.tail: collections.deque = collections.deque(maxlen=20)
        self.size: tuple[int, int] | None = None
        self.fps: float | None = None  # the Output line's (rounded) rate
        self.frame_rate: Fraction | None = None  # showinfo's exact one
        self._time_base = Fraction(1, 1)
        self._in_output = False
        self.thread = threading.Thread(target=self._run, name="ffmpeg-stderr", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            for raw in self.pipe:
                self._line(raw.decode("utf-8", "replace").rstrip("\r\n"))
        except (OSError, ValueError):
            pass
        finally:
            self.ready.set()
            self.pts.put(None)  # EOF: no more timestamps

    def _line(self, line: str) -> None:
        m = _LEVEL.match(line)
        level, text = (m.group(1), m.group(2)) if m else ("info", line)
        if level in ("error", "fatal", "panic"):
            self.errors.append(text.strip())
        self.tail.append(text.strip())
        s = _SHOWINFO.search(text)
        if s:
            pts = s.group(2)
            self.pts.put((int(s.group(1)), int(pts) if pts.lstrip("-").isdigit() else None, self._time_base))
            return
        c = _CONFIG.search(text)
        if c:
            num, den, rn, rd = (int(v) for v in c.groups())
            if num > 0 and den > 0:
                self._time_base = Fraction(num, den)
            if rn > 0 and rd > 0:  # 0/0: a variable or unknown rate
                self.frame_rate = Fraction(rn, rd)
        elif text.startswith("Output #0"):
            self._in_output = True
        elif self._in_output and text.lstrip().startswith("Stream #0:0"):
            size = _SIZE.search(text)
            if size:
                self.size = (int(size.group(1)), int(size.group(2)))
            fps = _FPS.search(text)
            if fps:
                self.fps = float(fps.group(1)) * (1000 if fps.group(2) else 1)
            self._in_output = False
            self.ready.set()

    def message(self) -> str:
        """ffmpeg's first error line (its own words), else its last lines."""
        if self.errors:
            return self.errors[0]
        lines = [s for s in self.tail if s]
        return "; ".join(lines[-3:]) or "no message"


def _reap(proc: subprocess.Popen, wait: float = 3.0) -> None:
    """End ffmpeg: SIGTERM (graceful), close our end of its stdout so a
    write it is blocked in fails, wait; kill if it still hangs."""
    if proc.poll() is None:
        try:
            proc.terminate()
        except OSError:
            pass
    if proc.stdout is not None:
        proc.stdout.close()
    try:
        proc.wait(wait)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class FfmpegCamera(Camera):
    """A live ffmpeg input (device or virtual source) as a camera; see the
    module docstring for the options, settings and timestamps."""

    name = "ffmpeg"

    def __init__(self, **options: Any):
        unknown = set(options) - set(OPTIONS)
        if unknown:
            raise UserError(f"driver ffmpeg has no option {sorted(unknown)[0]!r} (options: {', '.join(OPTIONS)})")
        super().__init__(**options)
        self.device = options.get("device")
        self.input_format, self.input_spec = parse_device(self.device)
        self.timeout = float(options.get("timeout", 10.0))
        if not self.timeout > 0:
            raise UserError("the ffmpeg driver's timeout must be positive (seconds)")
        self.realtime = bool(options.get("realtime", False))
        self._proc: subprocess.Popen | None = None
        self._err: _Stderr | None = None
        self._finalizer = None

    # -- settings ---------------------------------------------------------
    def configure(self, **settings: Any) -> None:
        super().configure(**settings)
        s = self.settings
        if (s.layout, s.dtype) not in _PIX_FMTS:
            raise UserError(f"driver ffmpeg delivers mono or rgb frames, not {s.layout} (ffmpeg cannot mosaic)")
        if s.exposure is not None:
            raise UserError("ffmpeg cannot set a device's exposure: leave exposure unset "
                            "(frames are assumed exposed for the whole frame period)")
        if s.gain != 1:
            raise UserError("ffmpeg cannot set a device's gain: leave gain at 1")
        if s.trigger != "free":
            raise UserError(f"ffmpeg devices are free-running: trigger {s.trigger!r} is not possible")
        prog = s.program
        if prog is not None:
            # a Continuous program without an exposure has exposure == its period
            if abs(prog.exposure - prog.cycle) > 1e-12 * prog.cycle:
                raise UserError("ffmpeg cannot set a device's exposure: give a continuous program without one")
            if prog.gain != 1:
                raise UserError("ffmpeg cannot set a device's gain: give a continuous program with gain 1")
        if (s.width is None) != (s.height is None):
            raise UserError("give both width and height (or neither)")
        for name in ("width", "height"):
            v = getattr(s, name)
            if v is not None and not (_is_int(v) and v > 0):
                raise UserError(f"{name} must be a positive number of pixels, got {v!r}")
        if s.roi is not None:
            roi = tuple(s.roi)
            if len(roi) != 4 or not all(_is_int(v) for v in roi) or min(roi[:2]) < 0 or min(roi[2:]) <= 0:
                raise UserError(f"roi must be (x, y, w, h) in pixels, x, y >= 0 and w, h > 0; got {s.roi!r}")
            if s.width is not None and (roi[0] + roi[2] > s.width or roi[1] + roi[3] > s.height):
                raise UserError(f"roi {roi} does not fit in the {s.width}x{s.height} picture")
        fps = self._fps()
        if fps is not None and not fps > 0:
            raise UserError(f"the frame rate must be positive, got {fps!r}")

    def _fps(self) -> float | None:
        s = self.settings
        if s.program is not None:
            return s.program.fps
        return None if s.fps is None else float(s.fps)

    def command(self) -> list[str]:
        """The ffmpeg command line this camera runs."""
        s = self.settings
        fps = self._fps()
        virtual = self.input_format in _VIRTUAL
        cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-loglevel", "level+info"]
        if not virtual:
            if fps is not None:
                cmd += ["-framerate", f"{fps:.10g}"]
            if s.width is not None:
                cmd += ["-video_size", f"{s.width}x{s.height}"]
        if self.realtime:
            cmd += ["-re"]
        cmd += ["-f", self.input_format, "-i", self.input_spec]
        filters = []
        if virtual and fps is not None:
            filters.append(f"fps={fps:.10g}")
        if virtual and s.width is not None:
            filters.append(f"scale={s.width}:{s.height}")
        if s.roi is not None:
            x, y, w, h = s.roi
            filters.append(f"crop={w}:{h}:{x}:{y}")
        # last, so that its frame numbers and pts are those of the frames we read
        filters.append("showinfo=checksum=0")
        cmd += ["-vf", ",".join(filters), "-fps_mode", "passthrough", "-an", "-sn", "-dn"]
        if s.frames:  # ffmpeg then ends the stream cleanly after that many frames
            cmd += ["-frames:v", str(s.frames)]
        pix_fmt, _ = _PIX_FMTS[(s.layout, s.dtype)]
        cmd += ["-f", "rawvideo", "-pix_fmt", pix_fmt, "pipe:1"]
        return cmd

    # -- life cycle ---------------------------------------------------------
    def _start(self) -> StreamHeader:
        s = self.settings
        self.dropped = 0
        cmd = self.command()
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, bufsize=0)
        except OSError as exc:
            raise UserError(f"cannot run ffmpeg: {exc}") from None
        self._finalizer = weakref.finalize(self, _reap, self._proc, 1.0)
        self._err = err = _Stderr(self._proc.stderr)
        # ffmpeg describes its output once the first frame has gone through
        # the filters, or fails: either way ``ready`` is set.
        if not err.ready.wait(self.timeout) or err.size is None:
            if not err.ready.is_set():
                msg = f"no frame within {self.timeout:g} s"
            else:
                try:
                    self._proc.wait(self.timeout)
                except subprocess.TimeoutExpired:
                    pass
                err.thread.join(self.timeout)
                msg = err.message()
            self._stop()
            raise UserError(f"ffmpeg cannot capture from {self.device}: {msg}")
        width, height = err.size
        # the rate ffmpeg runs at: a device's negotiated mode may differ from the one asked for
        reported = float(err.frame_rate) if err.frame_rate else err.fps
        asked = self._fps()
        fps = asked if self.input_format in _VIRTUAL and asked else reported or asked
        pix_fmt, raw = _PIX_FMTS[(s.layout, s.dtype)]
        self._raw_dtype = np.dtype(raw)
        meta: dict[str, Any] = {
            "driver": "ffmpeg",
            "device": self.device,
            "ffmpeg_input": {"format": self.input_format, "spec": self.input_spec, "pix_fmt": pix_fmt},
            "transfer": "srgb",
            "transfer_assumed": True,
            "exposure_assumed": True,
            "timestamps": "ffmpeg pts (showinfo), relative to the first frame",
        }
        if asked is not None:
            meta["requested_fps"] = asked
        header = StreamHeader(width=width, height=height, channels=3 if s.layout == "rgb" else 1, dtype=s.dtype,
                              layout=s.layout, fps=fps, metadata=meta)
        return header

    def _read_exactly(self, out: np.ndarray) -> int:
        """Fill ``out`` from ffmpeg's stdout; the number of bytes read."""
        mv = memoryview(out).cast("B")
        got = 0
        while got < len(mv):
            n = self._proc.stdout.readinto(mv[got:])
            if not n:
                break
            got += n
        return got

    def _timestamp(self, index: int) -> tuple[int | None, Fraction]:
        """showinfo's (pts, time base) of output frame ``index``."""
        while True:
            try:
                item = self._err.pts.get(timeout=self.timeout)
            except queue.Empty:
                return None, Fraction(1)
            if item is None:  # stderr ended
                self._err.pts.put(None)
                return None, Fraction(1)
            n, pts, tb = item
            if n == index:
                return pts, tb
            if n > index:  # a line was lost: keep it for its own frame
                return None, Fraction(1)

    def _frames(self) -> Iterator[Frame]:
        header = self.header
        shape = header.shape
        period = 1.0 / header.fps if header.fps else None
        convert = header.dtype == "float32"
        pts0 = None
        t_prev = None
        index = 0
        while True:
            raw = np.empty(shape, self._raw_dtype)
            got = self._read_exactly(raw)
            if got == 0:
                break
            if got < raw.nbytes:
                self._end(f"ffmpeg's output ended inside frame {index}")
            pts, tb = self._timestamp(index)
            tags: dict[str, Any] = {}
            if pts is not None and pts0 is None:
                pts0 = pts
            t = float((pts - pts0) * tb) if pts is not None else None
            if t_prev is None:
                t = 0.0 if t is None else t
            elif t is None or not t > t_prev:
                t = t_prev + (period or 0.0)
                tags["timestamp_estimated"] = True
            elif period is not None and t - t_prev > 1.5 * period:
                missed = max(1, round((t - t_prev) / period) - 1)
                self.dropped += missed
                tags["dropped"] = missed
            t_prev = t
            if convert:
                data = raw.astype(np.float32)
                data *= np.float32(1.0 / 65535.0)
            else:
                data = raw.astype(header.np_dtype, copy=False)  # '<u2' is uint16 on little-endian machines
            yield Frame(data, FrameMeta(index=index, t_start=t, t_end=t + (period or 0.0), gain=1.0, tags=tags))
            index += 1
        # end of stream: clean when ffmpeg ran out of frames (-frames:v, a finite source)
        try:
            rc = self._proc.wait(self.timeout)
        except subprocess.TimeoutExpired:
            rc = None
        if rc != 0:
            self._end(f"ffmpeg stopped capturing from {self.device}")

    def _end(self, what: str) -> None:
        if self._err is not None:
            self._err.thread.join(1.0)
        msg = self._err.message() if self._err is not None else ""
        self.stop()
        raise UserError(f"{what}: {msg}" if msg else what)

    def _stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if self._finalizer is not None:
            self._finalizer.detach()
            self._finalizer = None
        _reap(proc)
        if self._err is not None:
            self._err.thread.join(3.0)
        if proc.stderr is not None:
            proc.stderr.close()
