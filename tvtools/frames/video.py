"""Video files and streams through ffmpeg (the binary imageio-ffmpeg ships).

Reading: any container/codec ffmpeg decodes, from a file or from stdin. The
first video stream is decoded to raw frames: ``gray`` (uint8 mono) for grey
sources, ``rgb24`` (uint8 RGB) for 8-bit colour, ``gray16le``/``rgb48le``
(uint16, full 0..65535 scale) for sources of more than 8 bits. Decoded
video is display-encoded, not linear: ``metadata["transfer"]`` says which
curve (the stream's tag, else ``"bt709"`` assumed).

Timing: ffmpeg's own timestamps are not used; frame ``i`` starts at
``i / fps`` with ``fps`` the container's rate, or the ``fps=`` option to
re-time a clip (high-speed clips store 600 fps captures at a 29.97 fps
playback rate: ``fps=600``). Each frame is exposed ``exposure=`` seconds,
by default the whole period ``1 / fps`` (``metadata["exposure_assumed"]``).

Writing: MP4/MOV/MKV/TS as H.264 (libx264, yuv420p, CRF 18), WebM as VP9,
AVI as MPEG-4 part 2, GIF with an optimised palette, anything else by
ffmpeg's default codec for the extension. uint8 frames go in as they are;
uint16/float32 frames are scaled linearly to 8 bits between the header's
black and white levels (clipped, with a warning); Bayer frames are refused.
``-`` (stdout) writes fragmented MP4.

We run our own ffmpeg subprocesses rather than ``imageio_ffmpeg.read_frames``
/``write_frames``: those own the child's stdin (so no stdin input), return
each frame as a fresh ``bytes`` (no ``out=``), resize to macro-blocks on
write, and give no control over how the child is stopped.
"""

from __future__ import annotations

import collections
import math
import os
import re
import subprocess
import sys
import threading
import warnings
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache

import numpy as np

from .base import FrameReader, FrameWriter
from .errors import FormatError, TruncatedError, UserError
from .model import FrameMeta, StreamHeader
from .streams import enlarge_pipe, is_special_file, is_stdio

#: Files up to this size get an exact frame count at open (a demux-only
#: pass, no decoding: ~20 ms for a few MB); larger ones report None.
COUNT_MAX_BYTES = 1 << 30
#: Stdin probing: ffmpeg is shown a growing prefix of the stream (peeked,
#: so still delivered to the decoder) until it finds the video parameters.
PROBE_START = 64 << 10
PROBE_MAX = 16 << 20
_FEED_CHUNK = 64 << 10
_LITTLE = sys.byteorder == "little"

# ffmpeg's colour transfer names -> our metadata["transfer"] values
_TRANSFERS = {
    "bt709": "bt709",
    "smpte170m": "bt709",  # same OETF as BT.709
    "bt2020-10": "bt709",
    "bt2020-12": "bt709",
    "bt1361e": "bt709",
    "iec61966-2-1": "srgb",
    "iec61966-2-4": "bt709",
    "gamma22": "gamma 2.2",
    "gamma28": "gamma 2.8",
    "linear": "linear",
    "smpte2084": "pq",
    "arib-std-b67": "hlg",
    "smpte240m": "smpte240m",
    "smpte428": "smpte428",
}
# ... and back, for tagging what we write
_TRC_TAGS = {"bt709": "bt709", "srgb": "iec61966-2-1", "gamma 2.2": "gamma22", "gamma 2.8": "gamma28", "linear": "linear"}
# codecs whose pictures are RGB images (display sRGB) rather than video
_RGB_CODECS = {"gif", "png", "apng", "webp", "bmp", "tiff", "qtrle", "ppm", "pgm"}


def ffmpeg_exe() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def _drain(pipe, keep: collections.deque) -> None:
    """Read a child's stderr to its end, keeping the last lines: ffmpeg
    blocks once a full stderr pipe is left unread."""
    try:
        for line in pipe:
            keep.append(line.decode("utf-8", "replace"))
    except (OSError, ValueError):
        pass


def _tail(lines, n: int = 6) -> str:
    text = [s for s in lines if s.strip()][-n:]
    return "; ".join(s.strip() for s in text) or "no message"


# -- probing ------------------------------------------------------------------


@dataclass
class StreamInfo:
    """What ffmpeg's input dump says of the first video stream."""

    codec: str
    pix_fmt: str
    width: int
    height: int
    fps: float | None  # container rate (frames per second), None: unknown
    color: list[str] = field(default_factory=list)  # e.g. ["pc", "bt470bg/unknown/unknown"]
    n_packets: int | None = None

    @property
    def trc(self) -> str | None:
        """The stream's transfer tag (``"bt709"``, ``"smpte2084"``...), or None."""
        for c in self.color:
            parts = c.split("/")
            if len(parts) == 3:
                return None if parts[2] == "unknown" else parts[2]
            if c in _TRANSFERS:  # one name: space, primaries and transfer agree
                return c
        return None


def _split_top(s: str) -> list[str]:
    """Split on commas outside parentheses/brackets."""
    out, depth, cur = [], 0, []
    for ch in s:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _rate(value: str, unit: str) -> float:
    """A rate as ffmpeg prints it (two decimals at most, ``1k``) -> fps.

    The rounding is undone where a likely exact rate lies within it: the
    NTSC rates (29.97 -> 30000/1001) and fractions of small denominator
    (a GIF's 600 ms frames print as 1.67 -> 5/3)."""
    v = float(value) * (1000 if unit == "k" else 1)
    if unit == "k" or v == int(v):
        return v
    for base in (15, 24, 30, 48, 60, 120, 240):
        exact = base * 1000 / 1001
        if abs(v - exact) < 0.0051:
            return exact
    for q in range(2, 17):
        p = round(v * q)
        if abs(v - p / q) < 0.0051:
            return p / q
    return v


_FIELD_ORDER = re.compile(r"(progressive|top |bottom )")


def parse_stream_info(text: str) -> StreamInfo | None:
    """The first video stream of an ffmpeg ``-i`` dump (stderr text)."""
    m = re.search(r"^\s*Stream #\d+:\d+.*?: Video: (.*)$", text, re.M)
    if not m:
        return None
    fields = _split_top(m.group(1))
    codec = fields[0].split()[0] if fields[0] else "?"
    pix_fmt, color = "none", []
    if len(fields) > 1:
        pm = re.match(r"([\w-]+)(?:\((.*)\))?", fields[1])
        if pm:
            pix_fmt = pm.group(1)
            # (range, space/primaries/transfer, field order): keep the colour part
            color = [c.strip() for c in (pm.group(2) or "").split(",") if c.strip() and not _FIELD_ORDER.match(c.strip())]
    width = height = 0
    for f in fields[1:]:
        sm = re.match(r"(\d+)x(\d+)", f)
        if sm:
            width, height = int(sm.group(1)), int(sm.group(2))
            break
    fps = None
    for unit in ("fps", "tbr"):
        fm = re.search(r"(?:^|,\s*)(\d+(?:\.\d+)?)(k?) " + unit + r"\b", m.group(1))
        if fm:
            fps = _rate(fm.group(1), fm.group(2)) or None
            break
    # Phones store a display rotation; ffmpeg applies it when decoding.
    after = text[m.end() :]
    rm = re.search(r"rotation of (-?\d+(?:\.\d+)?) degrees", after.split("Stream #")[0])
    if rm and round(abs(float(rm.group(1)))) % 180 == 90:
        width, height = height, width
    info = StreamInfo(codec, pix_fmt, width, height, fps, color)
    counts = re.findall(r"frame=\s*(\d+)", text)
    if counts:
        info.n_packets = int(counts[-1])
    return info


@lru_cache(maxsize=1)
def _pix_fmts() -> dict[str, tuple[str, int, int]]:
    """ffmpeg's pixel formats: name -> (flags, components, largest bit depth)."""
    out = subprocess.run([ffmpeg_exe(), "-hide_banner", "-pix_fmts"], capture_output=True, text=True).stdout
    table = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 4 and len(parts[0]) == 5 and parts[2].isdigit():
            depths = [int(d) for d in parts[4].split("-")] if len(parts) > 4 and parts[4][0].isdigit() else []
            table[parts[1]] = (parts[0], int(parts[2]), max(depths) if depths else int(parts[3]) // int(parts[2]))
    return table


def output_pix_fmt(src: str) -> tuple[str, int, str]:
    """Raw pixel format to decode a ``src`` stream to: (pix_fmt, channels, dtype).

    Grey sources (one component, or grey + alpha) decode to ``gray`` or
    ``gray16le``, colour (and palette) sources to ``rgb24`` or ``rgb48le``;
    16 bits where the source has more than 8.
    """
    flags, ncomp, depth = _pix_fmts().get(src, ("", 0, 0))
    if not flags:  # not in the table (older ffmpeg): guess from the name
        ncomp = 1 if re.match(r"(gray|ya|mono|y\d)", src) else 3
        m = re.search(r"(\d+)(?:le|be)?$", src)
        depth = int(m.group(1)) if m else 8
        if depth > 16:  # rgb48, rgba64: bits per pixel, not per component
            depth = 16
    paletted = "P" in flags or src == "pal8"
    grey = not paletted and ncomp in (1, 2)
    deep = depth > 8 and not paletted
    if grey:
        return ("gray16le", 1, "uint16") if deep else ("gray", 1, "uint8")
    return ("rgb48le", 3, "uint16") if deep else ("rgb24", 3, "uint8")


def _input_error(name: str, text: str) -> FormatError:
    if "moov atom not found" in text or "partial file" in text:
        return FormatError(
            f"{name}: MP4 without its index (moov atom) where ffmpeg can reach it: an interrupted recording, "
            "or, on a pipe, an MP4 whose index is at the end (give the file, or remux it with -movflags +faststart)"
        )
    skip = ("Input #", "At least one output file", "Consider increasing")
    lines = [s for s in text.splitlines() if s.strip() and not s.startswith((" ",) + skip)]
    return FormatError(f"{name}: ffmpeg finds no video stream ({_tail(lines, 2)})")


def probe_file(path: str, count: bool = True) -> StreamInfo:
    """Probe a video file; with ``count`` (and a file under
    :data:`COUNT_MAX_BYTES`) also count its frames by a demux-only pass."""
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-i", "file:" + path]
    count = count and os.path.getsize(path) <= COUNT_MAX_BYTES
    if count:
        cmd += ["-map", "0:v:0", "-c", "copy", "-f", "null", "-"]
    try:
        p = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, timeout=300)
    except subprocess.TimeoutExpired:
        raise FormatError(f"{path}: ffmpeg took over 300 s to probe it") from None
    text = p.stderr.decode("utf-8", "replace")
    info = parse_stream_info(text)
    if info is None or info.pix_fmt == "none" or not info.width:
        raise _input_error(path, text)
    if not count or p.returncode != 0:
        info.n_packets = None
    return info


def probe_prefix(src, name: str) -> StreamInfo:
    """Probe a non-seekable stream by showing ffmpeg growing prefixes of it
    (peeked, not consumed), so a live pipe is not held for megabytes."""
    n = PROBE_START
    while True:
        data = src.peek(n)
        p = subprocess.run(
            [ffmpeg_exe(), "-hide_banner", "-nostats", "-i", "pipe:0"], input=data, capture_output=True, timeout=300
        )
        text = p.stderr.decode("utf-8", "replace")
        info = parse_stream_info(text)
        if info is not None and info.pix_fmt != "none" and info.width:
            return info
        if len(data) < n or n >= PROBE_MAX:
            raise _input_error(name, text)
        n *= 4


# -- reading ------------------------------------------------------------------


class Reader(FrameReader):
    """Frames of a video decoded by ffmpeg, one at a time.

    Parameters
    ----------
    inp : registry.Input
        A file (``inp.path``) or stdin (``inp.path`` None, ``inp.stream``).
    fps : float, optional
        Capture rate in frames per second; re-times the stream (default:
        the container's rate).
    exposure : float, optional
        Exposure of every frame in seconds (default: ``1 / fps``, flagged
        by ``metadata["exposure_assumed"]``).
    **options
        ``nonfinite``/``check_times`` of :class:`FrameReader`.
    """

    def __init__(self, inp, fps: float | None = None, exposure: float | None = None, **options):
        super().__init__(**options)
        self.name = inp.name
        self._proc = None
        self._feeder = None
        self._done = False
        self._i = 0
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise UserError(f"fps must be a positive number, got {fps!r}")
        if exposure is not None and not (math.isfinite(exposure) and exposure >= 0):
            raise UserError(f"exposure must be a non-negative number of seconds, got {exposure!r}")
        self._src = None
        if inp.path is not None:
            if inp.stream is not None:
                inp.stream.close()  # ffmpeg opens the file itself
            info = probe_file(inp.path)
            self.n_frames = info.n_packets
        else:
            self._src = inp.stream
            info = probe_prefix(self._src, self.name)
            self.n_frames = None
        self.info = info
        self._pix_fmt, channels, dtype = output_pix_fmt(info.pix_fmt)
        self._fps = fps if fps is not None else info.fps
        self._exposure = exposure
        meta = {
            "transfer": self._transfer(info),
            "source_codec": info.codec,
            "source_pix_fmt": info.pix_fmt,
        }
        if info.trc is None:
            meta["transfer_assumed"] = True
        if info.color:
            meta["source_color"] = ", ".join(info.color)
        if info.fps is not None:
            meta["container_fps"] = info.fps
        if exposure is None:
            meta["exposure_assumed"] = True
        self.header = StreamHeader(
            width=info.width,
            height=info.height,
            channels=channels,
            dtype=dtype,
            layout="rgb" if channels == 3 else "mono",
            fps=self._fps,
            metadata=meta,
        )
        self._start(inp.path)

    @staticmethod
    def _transfer(info: StreamInfo) -> str:
        trc = info.trc
        if trc is not None:
            return _TRANSFERS.get(trc, trc)
        return "srgb" if info.codec in _RGB_CODECS else "bt709"

    def _start(self, path: str | None) -> None:
        cmd = [ffmpeg_exe(), "-hide_banner", "-nostats", "-v", "error"]
        if path is not None:
            cmd += ["-nostdin", "-i", "file:" + path]
        else:
            cmd += ["-i", "pipe:0"]
        cmd += ["-map", "0:v:0", "-an", "-sn", "-dn", "-f", "rawvideo", "-pix_fmt", self._pix_fmt, "pipe:1"]
        self._proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL if path is not None else subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            bufsize=0,
        )
        enlarge_pipe(self._proc.stdout.fileno())  # fewer, larger reads for big frames
        self._errors: collections.deque[str] = collections.deque(maxlen=40)
        self._drain = threading.Thread(target=_drain, args=(self._proc.stderr, self._errors), daemon=True)
        self._drain.start()
        if path is None:
            self._feeder = threading.Thread(target=self._feed, args=(self._src, self._proc.stdin), daemon=True)
            self._feeder.start()

    @staticmethod
    def _feed(src, pipe) -> None:
        """Copy our stdin (the peeked prefix first) into ffmpeg's stdin."""
        buf = bytearray(_FEED_CHUNK)
        try:
            while True:
                n = src.readinto(buf)
                if n:
                    pipe.write(memoryview(buf)[:n])
                if n < len(buf):
                    break
        except (OSError, ValueError):  # ffmpeg gone (closed early): nothing left to do
            pass
        finally:
            try:
                pipe.close()
            except OSError:
                pass

    def _read(self, out):
        if self._done:
            return None
        h = self.header
        if out is None:
            out = np.empty(h.shape, dtype=h.np_dtype)
        else:
            h.check_frame(out)
            if not out.flags.c_contiguous:
                raise ValueError("out must be C-contiguous")
        mv = memoryview(out).cast("B")
        got, n = 0, mv.nbytes
        stdout = self._proc.stdout
        while got < n:
            r = stdout.readinto(mv[got:])
            if not r:
                break
            got += r
        if got < n:
            self._finish(partial=got)
            return None
        if not _LITTLE and out.dtype.itemsize > 1:  # pragma: no cover - big-endian hosts
            out.byteswap(inplace=True)
        i = self._i
        self._i += 1
        meta = FrameMeta.regular(i, self._fps, self._exposure)
        return out, meta

    def _finish(self, partial: int) -> None:
        """End of ffmpeg's output: reap it and report its failure, if any."""
        self._done = True
        rc = self._proc.wait()
        self._drain.join(5)
        if rc != 0 or partial:
            msg = _tail(self._errors)
            if self._i == 0 and self._src is not None and ("partial file" in msg or "moov" in msg):
                raise FormatError(
                    f"{self.name}: cannot decode this MP4 from a pipe (its index is at the end); "
                    "give the file, or remux it with -movflags +faststart"
                )
            if partial:
                raise TruncatedError(f"{self.name}: ffmpeg stopped inside frame {self._i} ({msg})")
            raise FormatError(f"{self.name}: ffmpeg failed after {self._i} frames ({msg})")

    def close(self) -> None:
        """Stop ffmpeg (also mid-stream) and reap it: no zombie, no hang."""
        p, self._proc = self._proc, None
        if p is None:
            return
        self._done = True
        try:
            p.stdout.close()  # a blocked write in ffmpeg now fails (EPIPE)
        except OSError:
            pass
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(3)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if p.stdin is not None:
            try:
                p.stdin.close()
            except OSError:
                pass
        self._drain.join(1)
        p.stderr.close()
        if self._feeder is not None:
            # Blocked only while waiting on our own stdin; it is a daemon.
            self._feeder.join(0.2)
        if self._src is not None:
            self._src.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass


# -- writing ------------------------------------------------------------------

# extension -> (codec, container-specific output arguments)
_H264 = ("libx264", [])
_CODECS = {
    ".mp4": ("libx264", ["-movflags", "+faststart"]),
    ".m4v": ("libx264", ["-movflags", "+faststart"]),
    ".mov": ("libx264", ["-movflags", "+faststart"]),
    ".mkv": _H264,
    ".ts": _H264,
    ".webm": ("libvpx-vp9", []),
    ".avi": ("mpeg4", []),
    ".mpg": ("mpeg2video", []),
    ".mpeg": ("mpeg2video", []),
    ".gif": ("gif", ["-loop", "0"]),
}
#: encoders whose bitstream carries colour tags (others stay untagged BT.601,
#: which is also what ffmpeg assumes when reading them back)
_TAGGED = {"libx264", "libx265", "libvpx-vp9", "libaom-av1", "libsvtav1", "mpeg2video"}
_MPEG_RATES = (24000 / 1001, 24.0, 25.0, 30000 / 1001, 30.0, 50.0, 60000 / 1001, 60.0)
DEFAULT_FPS = 30.0
DEFAULT_CRF = {"libx264": 18, "libvpx-vp9": 31}
DEFAULT_QUALITY = 2  # -q:v of MPEG-4 part 2 / MPEG-2 / MJPEG (1 best .. 31)


def _rate_arg(fps: float) -> str:
    return str(Fraction(fps).limit_denominator(1001000))


def to_uint8(data: np.ndarray, black: float, white: float) -> np.ndarray:
    """uint16/float frame -> uint8: ``(v - black) / (white - black) * 255``,
    rounded and clipped to 0..255 (NaN -> 0). No transfer curve is applied."""
    scale = 255.0 / (white - black) if white != black else 0.0
    v = (np.asarray(data, dtype=np.float32) - np.float32(black)) * np.float32(scale)
    v = np.nan_to_num(v, nan=0.0, posinf=255.0, neginf=0.0)
    return np.clip(np.rint(v), 0, 255).astype(np.uint8)


class Writer(FrameWriter):
    """Encode frames to a video file (or fragmented MP4 on stdout) with ffmpeg.

    Parameters
    ----------
    dest : str
        Output file; its extension picks the container (``.mp4``, ``.mkv``,
        ``.mov``, ``.avi``, ``.webm``, ``.gif``...). ``"-"``: stdout.
    header : StreamHeader
        uint8 frames are encoded as they are; uint16/float32 ones are scaled
        to 8 bits between ``black_level`` and ``white_level`` (see
        :func:`to_uint8`). Bayer layouts are refused.
    fps : float, optional
        Playback rate of the file (default: ``header.fps``, else 30).
    crf : int, optional
        Constant rate factor of libx264 (default 18) / VP9 (default 31).
    quality : int, optional
        ``-q:v`` of MPEG-4/MPEG-2/MJPEG (1 best .. 31, default 2).
    preset : str
        libx264 speed preset (default ``"medium"``).
    codec : str, optional
        Any ffmpeg encoder, instead of the container's default.
    pix_fmt : str, optional
        Encoded pixel format (default ``yuv420p``, what players expect).
    container : str, optional
        ffmpeg muxer name (default: from the extension; ``mp4`` for stdout).
    """

    def __init__(
        self,
        dest,
        header: StreamHeader,
        fps: float | None = None,
        crf: int | None = None,
        quality: int | None = None,
        preset: str = "medium",
        codec: str | None = None,
        pix_fmt: str | None = None,
        container: str | None = None,
        **options,
    ):
        super().__init__(header)
        if options:
            raise UserError(f"video output takes no option {', '.join(sorted(options))}")
        if header.is_bayer:
            raise UserError(
                f"{dest}: video cannot hold Bayer ({header.layout}) frames; demosaic first (tv-convert --demosaic)"
            )
        self.name = "stdout" if is_stdio(dest) else str(dest)
        self._to_stdout = is_stdio(dest)
        ext = ".mp4" if self._to_stdout else os.path.splitext(str(dest))[1].lower()
        self._convert = header.dtype != "uint8"
        if self._convert:
            warnings.warn(
                f"{self.name}: {header.dtype} frames are scaled to 8 bits for video: (v - {header.black_level:g}) / "
                f"({header.white_level:g} - {header.black_level:g}) * 255, clipped (no transfer curve applied)",
                stacklevel=2,
            )
        rate = fps if fps is not None else (header.fps or DEFAULT_FPS)
        if not (math.isfinite(rate) and rate > 0):
            raise UserError(f"frame rate must be positive, got {rate!r}")
        self.fps = float(rate)
        default_codec, extra = _CODECS.get(ext, (None, []))
        codec = codec or default_codec
        if codec in ("mpeg1video", "mpeg2video") and not any(abs(self.fps - r) < 1e-6 for r in _MPEG_RATES):
            # ffmpeg would pick the nearest allowed rate and drop frames to fit it.
            raise UserError(
                f"{self.name}: MPEG-1/2 video plays only at 23.976, 24, 25, 29.97, 30, 50, 59.94 or 60 fps, "
                f"not {self.fps:g}; give the playback rate (fps=) or write .mp4"
            )
        in_fmt = "rgb24" if header.channels == 3 else "gray"
        cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-v", "error", "-y", "-f", "rawvideo"]
        cmd += ["-pix_fmt", in_fmt, "-s", f"{header.width}x{header.height}", "-framerate", _rate_arg(self.fps)]
        cmd += ["-i", "pipe:0"]
        out_args = self._codec_args(codec, pix_fmt or "yuv420p", crf, quality, preset)
        cmd += out_args
        self._final = self._tmp = None
        if self._to_stdout:
            # A fragmented MP4 needs no seek back to write its index.
            cmd += ["-f", container or "mp4"]
            if (container or "mp4") in ("mp4", "mov"):
                cmd += ["-movflags", "frag_keyframe+empty_moov+default_base_moof"]
            cmd += ["pipe:1"]
            sys.stdout.flush()
            stdout = sys.stdout.fileno()
        else:
            # Written under a temporary name (same extension: ffmpeg picks
            # the muxer by it), renamed when ffmpeg finished cleanly.
            self._final = str(dest)
            d, base = os.path.split(self._final)
            stem, e = os.path.splitext(base)
            self._tmp = os.path.join(d, f".{stem}.part{os.getpid()}{e}")
            target = self._tmp
            if is_special_file(self._final):  # /dev/null, a FIFO: written in place, never replaced
                target, self._final, self._tmp = self._final, None, None
            cmd += extra
            if container:
                cmd += ["-f", container]
            cmd += ["file:" + target]
            stdout = subprocess.DEVNULL
        self._cmd = cmd
        self._errors: collections.deque[str] = collections.deque(maxlen=40)
        try:
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=stdout, stderr=subprocess.PIPE, bufsize=0)
        except OSError as exc:
            raise UserError(f"cannot run ffmpeg: {exc}") from None
        enlarge_pipe(self._proc.stdin.fileno())
        self._drain = threading.Thread(target=_drain, args=(self._proc.stderr, self._errors), daemon=True)
        self._drain.start()
        self._closed = False

    def _codec_args(self, codec: str | None, out_fmt: str, crf, quality, preset: str) -> list[str]:
        """ffmpeg output arguments: filters, encoder, pixel format, quality."""
        header, w, h = self.header, self.header.width, self.header.height
        if codec == "gif":
            if header.channels == 3:  # one palette for the clip (ffmpeg keeps the frames to build it)
                return ["-vf", "split[a][b];[a]palettegen=stats_mode=full[p];[b][p]paletteuse", "-c:v", "gif"]
            return ["-c:v", "gif"]
        filters: list[str] = []
        if out_fmt.startswith(("yuv420", "yuvj420", "nv12")) and (w % 2 or h % 2):
            # 4:2:0 chroma needs even sizes: pad one black row/column.
            filters.append("pad=ceil(iw/2)*2:ceil(ih/2)*2")
            warnings.warn(f"{self.name}: {w}x{h} padded to an even size for {out_fmt}", stacklevel=3)
        if out_fmt.startswith("yuv") and codec in _TAGGED:
            # Convert with BT.709 and say so in the stream (swscale's default
            # is BT.601, untagged); the transfer tag tells players (and our
            # reader) the curve: "linear" where the header names none.
            trc = _TRC_TAGS.get(header.metadata.get("transfer", "linear"))
            params = "colorspace=bt709:color_primaries=bt709:range=tv" + (f":color_trc={trc}" if trc else "")
            filters.append(f"scale=out_color_matrix=bt709:out_range=tv,setparams={params}")
        args = ["-vf", ",".join(filters)] if filters else []
        if codec:
            args += ["-c:v", codec]
        args += ["-pix_fmt", out_fmt]
        if codec in ("libx264", "libx265"):
            args += ["-preset", preset, "-crf", str(crf if crf is not None else DEFAULT_CRF["libx264"])]
        elif codec == "libvpx-vp9":
            args += ["-crf", str(crf if crf is not None else DEFAULT_CRF[codec]), "-b:v", "0"]
            args += ["-row-mt", "1", "-deadline", "good", "-cpu-used", "4"]
        elif codec in ("mpeg4", "mpeg2video", "mjpeg", "mpeg1video"):
            args += ["-q:v", str(quality if quality is not None else DEFAULT_QUALITY)]
        return args

    def _fail(self, what: str) -> FormatError:
        self._proc.wait()
        self._drain.join(5)
        return FormatError(f"{self.name}: ffmpeg {what} ({_tail(self._errors)})")

    def _write(self, frame) -> None:
        data = frame.data
        if self._convert:
            data = to_uint8(data, self.header.black_level, self.header.white_level)
        data = np.ascontiguousarray(data)
        try:
            self._proc.stdin.write(memoryview(data).cast("B"))
        except (BrokenPipeError, ValueError):
            raise self._fail(f"stopped taking frames at frame {self.frames_written}") from None

    def close(self) -> None:
        """Finish the file (ffmpeg writes the index) and give it its name."""
        if self._closed:
            return
        self._closed = True
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        rc = self._proc.wait()
        self._drain.join(5)
        self._proc.stderr.close()
        if self.frames_written == 0:
            self._discard()
            raise UserError(f"{self.name}: no frames to write (a video needs at least one); nothing written")
        if rc != 0:
            self._discard()
            raise FormatError(f"{self.name}: ffmpeg failed to encode ({_tail(self._errors)})")
        if self._tmp is not None:
            os.replace(self._tmp, self._final)

    def abort(self) -> None:
        """After an error: still finish the file with the frames written so far."""
        try:
            self.close()
        except UserError:
            pass

    def _discard(self) -> None:
        if self._tmp is not None:
            try:
                os.unlink(self._tmp)
            except OSError:
                pass
