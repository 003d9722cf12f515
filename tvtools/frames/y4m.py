"""YUV4MPEG2 (``.y4m``): ffmpeg's raw pipe format, both directions.

Byte-level description in ``docs/FORMAT.md`` (section "YUV4MPEG2").

A y4m stream is one ASCII header line, then per frame a ``FRAME`` line and
the raw planes (Y, then Cb and Cr if any; 9-16 bit samples as little-endian
u16). There is no end marker: EOF exactly at a frame boundary is the end.

What we write (``C`` tag by stream type; every header ``Ip A1:1``, F = a
rational approximation of fps, ``XCOLORRANGE=FULL``):

* mono and Bayer, uint8/uint16: ``Cmono``/``Cmono16``, codes bit-exact.
  Bayer streams add ``XTVL=<layout>``.
* RGB uint8/uint16: ``C444``/``C444p16``, full-range BT.601 YCbCr (as JPEG);
  reading converts back with an error of at most 1 code (see
  :func:`rgb_to_ycbcr`).
* float32: refused (:class:`UserError`): y4m holds integers only.

With ``tvmeta=True`` the writer also carries all our metadata: the stream
header as ``XTVH=<base64url JSON>`` and the frame metadata as ``XTV?=``
parameters on every ``FRAME`` line, so our reader restores both exactly.
This is off by default because ffmpeg cannot read such streams: its
demuxer refuses header lines over 96 bytes and frame lines over 80, and it
numbers packets by byte offset assuming bare ``FRAME`` lines, so any frame
parameter makes it drop or repeat frames.

What we read: ``Cmono``/``Cmono9..16`` as mono (raw codes), and 4:2:0
(``C420jpeg``, ``C420mpeg2``, ``C420paldv``, ``C420``, ``C420p9..16``),
4:2:2, 4:1:1, 4:4:4 (and ``C444alpha``, alpha dropped) converted to RGB:
chroma linearly upsampled respecting its siting, then BT.601 YCbCr -> RGB
with the range from ``XCOLORRANGE`` (absent: limited, as ffmpeg assumes).
A stream without ``XTVH`` (ffmpeg-made) gets derived metadata: fps from F,
``t_start = i/fps``, ``t_end = (i+1)/fps`` (exposure assumed to be the whole
frame period: ``metadata["exposure_assumed"] = True``; the reader's
``fps=``/``exposure=`` options re-time it), ``metadata["transfer"] =
"bt709"`` (assumed, as for decoded video) and the y4m tags in
``metadata["y4m"]``.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import re
import sys
from fractions import Fraction

import numpy as np

from .base import FrameReader, FrameWriter
from .errors import FormatError, TruncatedError, UserError
from .model import LAYOUTS, FrameMeta, StreamHeader
from .streams import ByteSink, ByteSource

MAGIC = b"YUV4MPEG2"
FRAME_LINE = b"FRAME\n"
#: Longest header or FRAME line we accept (XTVH may carry a long history).
MAX_LINE = 16 << 20
#: ffmpeg's demuxer limits (bytes, newline included); plain output stays within them.
FFMPEG_MAX_HEADER = 96
_LITTLE = sys.byteorder == "little"

# BT.601 luma weights (JFIF / ffmpeg's default matrix for y4m, which has no matrix tag).
KR, KB = 0.299, 0.114
KG = 1.0 - KR - KB

# C tag -> (chroma subsampling (sy, sx) or None for mono, bits, chroma siting).
# Siting: "center" (between luma samples, JPEG/MPEG-1), "left" (co-sited
# horizontally, centred vertically: MPEG-2), "topleft" (co-sited both ways).
_CHROMA = {"420": (2, 2), "422": (1, 2), "411": (1, 4), "444": (1, 1)}
_SITING = {"420jpeg": "center", "420mpeg2": "left", "420paldv": "topleft"}
COLORSPACES: dict[str, tuple[tuple[int, int] | None, int, str]] = {}
for _bits in (8, 9, 10, 12, 14, 16):
    COLORSPACES["mono" if _bits == 8 else f"mono{_bits}"] = (None, _bits, "")
    for _c, _sub in _CHROMA.items():
        # 4:2:2 and 4:1:1 are co-sited horizontally (BT.601); 4:2:0 defaults to JPEG siting.
        _site = "left" if _c in ("422", "411") else "center"
        COLORSPACES[_c if _bits == 8 else f"{_c}p{_bits}"] = (_sub, _bits, _site)
for _tag, _site in _SITING.items():
    COLORSPACES[_tag] = ((2, 2), 8, _site)
COLORSPACES["444alpha"] = ((1, 1), 8, "")
del _bits, _c, _sub, _site, _tag

_UINT = re.compile(rb"[0-9]{1,10}\Z")
_B64 = re.compile(r"[A-Za-z0-9_-]*\Z")


# -- colour conversion ------------------------------------------------------
def rgb_to_ycbcr(rgb: np.ndarray, out: np.ndarray, bits: int) -> np.ndarray:
    """Full-range BT.601 YCbCr planes of an (H, W, 3) RGB array.

    ``out`` is a (3, H, W) integer array receiving Y, Cb, Cr in ``bits``-bit
    codes (M = 2**bits - 1; chroma offset 2**(bits-1), as JPEG and ffmpeg):
    ``Y = Kr R + Kg G + Kb B``, ``Cb = (B - Y) / (2 (1 - Kb)) + off``,
    ``Cr = (R - Y) / (2 (1 - Kr)) + off``, rounded (half up) and clipped to
    [0, M].

    Round trip through :func:`ycbcr_to_rgb`: each of Y, Cb, Cr is off by at
    most 0.5 code (rounding, or clipping of the extreme blue/red chroma
    M + 0.5), so R, G, B before their final rounding are off by at most
    0.5 + 0.5 * 1.772 = 1.386 codes (B, the worst), hence at most 1 code
    after it; greys are exact. The same holds for 16 bits (float32 math
    adds < 0.02 code).
    """
    M, off = float((1 << bits) - 1), float(1 << (bits - 1))
    r, g, b = (rgb[..., i].astype(np.float32) for i in range(3))
    y = r * KR
    y += g * KG
    y += b * KB
    cb, cr = b, r  # reuse the buffers
    cb -= y
    cb *= 1.0 / (2.0 * (1.0 - KB))
    cb += off + 0.5
    cr -= y
    cr *= 1.0 / (2.0 * (1.0 - KR))
    cr += off + 0.5
    y += 0.5
    for plane, v in zip(out, (y, cb, cr), strict=True):
        np.clip(v, 0.0, M, out=v)
        plane[...] = v  # truncation of v + 0.5 >= 0: rounding half up
    return out


def ycbcr_to_rgb(y: np.ndarray, cb: np.ndarray, cr: np.ndarray, bits: int, full: bool, out: np.ndarray) -> np.ndarray:
    """Fill the (H, W, 3) integer array ``out`` with BT.601 RGB codes.

    ``y`` holds ``bits``-bit luma codes; ``cb``/``cr`` are float32 chroma
    codes already upsampled to the luma size (overwritten). ``full``: full
    range (Y in [0, M], M = 2**bits - 1, chroma offset 2**(bits-1));
    otherwise limited range (Y in [16, 235] * 2**(bits-8), chroma in
    [16, 240] * 2**(bits-8)) stretched to [0, M] (ITU-T H.273; ffmpeg's
    swscale stretches 9-16 bit limited white to 255 * 2**(bits-8) instead).
    Results are rounded and clipped to [0, M].
    """
    M, off = float((1 << bits) - 1), float(1 << (bits - 1))
    yf = y.astype(np.float32)
    cb -= off
    cr -= off
    if not full:
        q = float(1 << (bits - 8))
        yf -= 16.0 * q
        yf *= M / (219.0 * q)
        cb *= M / (224.0 * q)
        cr *= M / (224.0 * q)
    yf += 0.5  # rounding half up by the truncating cast below
    t = np.empty_like(yf)
    coef = (
        (2.0 * (1.0 - KR), 0.0),  # R = Y + 1.402 Cr
        (-2.0 * KR * (1.0 - KR) / KG, -2.0 * KB * (1.0 - KB) / KG),  # G = Y - 0.714 Cr - 0.344 Cb
        (0.0, 2.0 * (1.0 - KB)),  # B = Y + 1.772 Cb
    )
    for i, (kr, kb) in enumerate(coef):
        if kr:
            np.multiply(cr, kr, out=t)
            t += yf
        else:
            np.copyto(t, yf)
        if kb:
            t += cb * kb
        np.clip(t, 0.0, M, out=t)
        out[..., i] = t
    return out


def _interp_index(n_out: int, n_in: int, factor: int, cosited: bool):
    """Indices and weights to linearly upsample an axis of ``n_in`` chroma
    samples to ``n_out`` luma positions. Chroma sample k sits at luma
    position ``k f`` (co-sited) or ``k f + (f - 1) / 2`` (centred)."""
    x = np.arange(n_out, dtype=np.float64)
    u = x / factor if cosited else (x - (factor - 1) / 2.0) / factor
    u = np.clip(u, 0.0, n_in - 1)
    k0 = np.minimum(np.floor(u).astype(np.intp), n_in - 1)
    k1 = np.minimum(k0 + 1, n_in - 1)
    return k0, k1, (u - k0).astype(np.float32)


def _up2(c: np.ndarray, n_out: int, axis: int, cosited: bool) -> np.ndarray:
    """Linear 2x upsampling of float32 ``c`` along ``axis`` (0 or 1) by
    slicing: the fast path of :func:`_interp_index` for factor 2."""
    if axis == 1:
        return _up2(c.T, n_out, 0, cosited).T
    p = np.concatenate([c[:1], c, c[-1:]])  # edge samples repeated
    out = np.empty((2 * len(c),) + c.shape[1:], np.float32)
    if cosited:  # chroma k at luma 2k: copy, then midpoints
        out[0::2] = c
        np.add(c, p[2:], out=out[1::2])
        out[1::2] *= 0.5
    else:  # chroma k at luma 2k + 1/2: weights 3/4, 1/4 (libjpeg's "fancy" upsampling)
        mid = c * 0.75
        np.multiply(p[:-2], 0.25, out=out[0::2])
        out[0::2] += mid
        np.multiply(p[2:], 0.25, out=out[1::2])
        out[1::2] += mid
    return out[:n_out]


class _Upsampler:
    """Linear chroma upsampling from (ceil(H/sy), ceil(W/sx)) to (H, W)."""

    def __init__(self, height: int, width: int, sub: tuple[int, int], siting: str):
        sy, sx = sub
        self.height, self.width = height, width
        self.sx, self.sy = sx, sy
        self.cosited_x = siting in ("left", "topleft")
        self.cosited_y = siting == "topleft"
        self.x = _interp_index(width, -(-width // sx), sx, self.cosited_x) if sx > 2 else None

    def __call__(self, c: np.ndarray) -> np.ndarray:
        c = c.astype(np.float32)
        if self.sx == 2:
            c = np.ascontiguousarray(_up2(c, self.width, 1, self.cosited_x))
        elif self.x is not None:
            k0, k1, w = self.x
            a = c[:, k0]
            a += (c[:, k1] - a) * w
            c = a
        if self.sy == 2:
            c = _up2(c, self.height, 0, self.cosited_y)
        return c


# -- small encoders ---------------------------------------------------------
def _b64json(obj) -> str:
    try:
        raw = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise FormatError(f"metadata is not JSON-serialisable: {exc}") from None
    return base64.urlsafe_b64encode(raw).rstrip(b"=").decode("ascii")


def _unb64json(s: str, what: str):
    if not _B64.match(s):
        raise FormatError(f"corrupt {what} (not base64url)")
    try:
        raw = base64.b64decode(s + "=" * (-len(s) % 4), altchars=b"-_", validate=True)
        obj = json.loads(raw.decode("utf-8"))
    except (binascii.Error, ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise FormatError(f"corrupt {what} ({exc})") from None
    if not isinstance(obj, dict):
        raise FormatError(f"corrupt {what} (not a JSON object)")
    return obj


def frame_rate(fps: float | None) -> tuple[int, int]:
    """The y4m F ratio for ``fps``: a close fraction (denominator <= 1001,
    which keeps 24000:1001 & co. exact, finer where that is off by more than
    1 ppm), ``(0, 0)`` for unknown or unrepresentable rates."""
    if fps is None:
        return 0, 0
    lim32 = (1 << 31) - 1
    f = Fraction(fps).limit_denominator(1001)
    if f.numerator == 0 or abs(f - Fraction(fps)) > Fraction(fps) * Fraction(1, 10**6):
        f = Fraction(fps).limit_denominator(max(1, min(lim32, int(lim32 / fps))))
    if not 0 < f.numerator <= lim32:
        return 0, 0
    return f.numerator, f.denominator


# -- reader -----------------------------------------------------------------
class Reader(FrameReader):
    """Reads a y4m stream from ``inp.stream`` (a :class:`ByteSource`).

    ``fps`` re-times the stream (as the video reader's option: frame ``i``
    starts at ``i / fps``, ignoring F and any XTVS/XTVE times); ``exposure``
    (seconds) sets every frame's exposure, by default the whole period.
    """

    def __init__(self, inp, fps: float | None = None, exposure: float | None = None, **options):
        super().__init__(**options)
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise UserError(f"fps must be a positive number, got {fps!r}")
        if exposure is not None and not (math.isfinite(exposure) and exposure >= 0):
            raise UserError(f"exposure must be a non-negative number of seconds, got {exposure!r}")
        self._retime, self._exposure = fps, exposure
        self._src: ByteSource = inp.stream
        self.name = inp.name
        if not self._src.peek(len(MAGIC) + 1).startswith(MAGIC + b" "):
            raise FormatError(f"{self.name}: not a YUV4MPEG2 stream (bad magic)")
        line = self._src.readline(MAX_LINE, "the y4m stream header")
        self._count = 0
        self._line6 = bytearray(6)
        self._parse_header(line[:-1])

    def _err(self, msg: str) -> FormatError:
        return FormatError(f"{self.name}: {msg}")

    def _parse_header(self, line: bytes) -> None:
        width = height = None
        rate = (0, 0)
        cs = interlace = aspect = color_range = yscss = None
        x: dict[str, str] = {}
        for tok in line.split(b" ")[1:]:
            if not tok:
                continue
            key, val = tok[:1], tok[1:]
            if key in (b"W", b"H"):
                if not _UINT.match(val):
                    raise self._err(f"bad y4m frame size parameter {tok[:40]!r}")
                if key == b"W":
                    width = int(val)
                else:
                    height = int(val)
            elif key in (b"F", b"A"):
                parts = val.split(b":")
                if len(parts) != 2 or not all(_UINT.match(p) for p in parts):
                    raise self._err(f"bad y4m ratio parameter {tok[:40]!r}")
                if key == b"F":
                    rate = (int(parts[0]), int(parts[1]))
                else:
                    aspect = val.decode()
            elif key == b"I":
                if val not in (b"p", b"t", b"b", b"m", b"?"):
                    raise self._err(f"bad y4m interlacing parameter {tok[:40]!r}")
                interlace = val.decode()
            elif key == b"C":
                cs = val.decode("ascii", "replace")
                if cs not in COLORSPACES:
                    raise self._err(f"unknown y4m colour space C{cs[:40]}")
            elif key == b"X":
                k, eq, v = val.partition(b"=")
                try:
                    k, v = k.decode("ascii"), v.decode("ascii")
                except UnicodeDecodeError:
                    raise self._err("y4m header holds non-ASCII bytes") from None
                if k == "COLORRANGE":
                    color_range = v if v in ("FULL", "LIMITED") else None
                elif k == "YSCSS":
                    yscss = v.lower()
                x[k] = v if eq else ""
            else:
                raise self._err(f"unknown y4m header parameter {tok[:40]!r}")
        if width is None or height is None:
            raise self._err("y4m header lacks the frame size (W and H)")
        if cs is None:  # the y4m default, or the old mjpegtools spelling
            cs = yscss if yscss in COLORSPACES else "420jpeg"
        sub, bits, siting = COLORSPACES[cs]
        self._sub, self._bits, self._cs = sub, bits, cs
        self._full = color_range == "FULL"
        n, d = rate
        fps = n / d if n > 0 and d > 0 else None
        self._rate = (n, d) if fps else None
        dtype = "uint8" if bits == 8 else "uint16"
        channels, layout = (1, "mono") if sub is None else (3, "rgb")

        tvh = x.pop("TVH", None)
        tvl = x.pop("TVL", None)
        try:
            if tvh is not None:
                fields = _unb64json(tvh, "XTVH stream header")
                try:
                    header = StreamHeader.from_dict(fields)
                except (ArithmeticError, TypeError, ValueError) as exc:  # e.g. int(1e400)
                    raise FormatError(f"bad XTVH stream header: {exc}") from None
                if (header.width, header.height, header.channels, header.dtype) != (width, height, channels, dtype):
                    raise FormatError(
                        f"XTVH header ({header.width}x{header.height} {header.layout} {header.dtype}) "
                        f"contradicts the y4m header ({width}x{height} C{cs})"
                    )
            else:
                if tvl is not None:
                    if sub is not None or tvl not in LAYOUTS or tvl == "rgb":
                        raise FormatError(f"XTVL={tvl[:20]} does not fit colour space C{cs}")
                    layout = tvl
                M = (1 << bits) - 1
                black, white = 0.0, float(M)
                if sub is None and color_range == "LIMITED":  # codes kept; levels say where black/white are
                    black, white = float(16 << (bits - 8)), float(235 << (bits - 8))
                info = {
                    "colorspace": cs,
                    "color_range": color_range,
                    "matrix": None if sub is None else "bt601",
                    "chroma_siting": siting or None,
                    "bits": bits,
                    "frame_rate": f"{n}:{d}",
                    "interlace": interlace,
                    "aspect": aspect,
                    "x": x,
                }
                if cs == "444alpha":
                    info["alpha_dropped"] = True
                metadata = {"y4m": info, "exposure_assumed": True}
                if layout in ("mono", "rgb"):  # decoded video is display-encoded (as the video reader assumes)
                    metadata.update(transfer="bt709", transfer_assumed=True)
                header = StreamHeader(
                    width=width, height=height, channels=channels, dtype=dtype, layout=layout, fps=fps,
                    black_level=black, white_level=white, metadata=metadata,
                )
        except FormatError as exc:
            raise self._err(str(exc)) from None
        if self._retime:
            header.fps = float(self._retime)
        if self._exposure is not None:
            header.metadata.pop("exposure_assumed", None)
        elif self._retime:
            header.metadata["exposure_assumed"] = True
        self.header = header
        self._tvmeta = tvh is not None
        self._plane_dtype = np.dtype("<u1" if bits == 8 else "<u2")
        if sub is not None:
            ch, cw = -(-height // sub[0]), -(-width // sub[1])
            n_planes = 4 if cs == "444alpha" else 3
            self._buf = np.empty(height * width + (n_planes - 1) * ch * cw, self._plane_dtype)
            self._planes = (height * width, ch, cw)
            self._up = None if sub == (1, 1) else _Upsampler(height, width, sub, siting)

    def _frame_line(self) -> bytes | None:
        """Consume the next FRAME line; None at a clean end of stream."""
        src = self._src
        head = src.peek(6)
        if head == FRAME_LINE:
            src.readinto(self._line6)
            return b""
        if not head:
            return None
        if head == b"FRAME ":
            return src.readline(MAX_LINE, f"the FRAME line of frame {self._count}")[6:-1]
        if len(head) < 6 and FRAME_LINE.startswith(head):
            raise TruncatedError(f"{self.name}: input ends inside the FRAME line of frame {self._count}")
        raise self._err(f"frame {self._count}: expected a FRAME line, found {head!r}")

    def _meta(self, params: bytes) -> FrameMeta:
        k = self._count
        fps = self.header.fps
        if self._rate and not (self._tvmeta or self._retime):  # from F; int / int is correctly rounded
            n, d = self._rate
            meta = FrameMeta(index=k, t_start=k * d / n, t_end=(k + 1) * d / n)
        elif fps:
            meta = FrameMeta(index=k, t_start=k / fps, t_end=(k + 1) / fps)
        else:  # unknown rate: the index stands in for the time
            meta = FrameMeta(index=k, t_start=float(k), t_end=float(k + 1))
        times = not (self._retime or self._exposure is not None)  # the options override XTVS/XTVE
        for tok in params.split(b" "):
            if not tok or tok[:1] == b"I":  # per-frame interlacing (mixed streams): progressive to us
                continue
            if tok[:1] != b"X":
                raise self._err(f"frame {k}: unknown FRAME parameter {tok[:40]!r}")
            key, _, val = tok.partition(b"=")
            try:
                if key == b"XTVI":
                    meta.index = int(val)
                elif key in (b"XTVS", b"XTVE"):
                    t = float(val)  # parsed even when overridden: a garbled value is still an error
                    if times:
                        setattr(meta, "t_start" if key == b"XTVS" else "t_end", t)
                elif key == b"XTVG":
                    meta.gain = float(val)
                elif key == b"XTVC":
                    meta.camera_id = int(val)
                elif key == b"XTVT":
                    meta.tags = _unb64json(val.decode("ascii"), "XTVT frame tags")
            except (ValueError, UnicodeDecodeError):
                raise self._err(f"frame {k}: bad FRAME parameter {tok[:40]!r}") from None
            except FormatError as exc:
                raise self._err(f"frame {k}: {exc}") from None
        if self._exposure is not None:
            meta.t_end = meta.t_start + self._exposure
        return meta

    def _read(self, out):
        params = self._frame_line()
        if params is None:
            return None
        meta = self._meta(params)
        h = self.header
        if out is None:
            out = np.empty(h.shape, dtype=h.np_dtype)
        else:
            h.check_frame(out)
            if not out.flags.c_contiguous:
                raise ValueError("out must be C-contiguous")
        what = f"frame {self._count}"
        if self._sub is None:  # mono/Bayer: kernel -> array, no copy
            self._src.readinto_exact(out, what)
            if not _LITTLE and out.dtype.itemsize > 1:  # pragma: no cover - big-endian hosts
                out.byteswap(inplace=True)
        else:
            buf = self._buf
            self._src.readinto_exact(buf, what)
            nl, ch, cw = self._planes
            planes = buf if _LITTLE else buf.astype(self._plane_dtype.newbyteorder("="))
            y = planes[:nl].reshape(h.height, h.width)
            cb = planes[nl : nl + ch * cw].reshape(ch, cw)
            cr = planes[nl + ch * cw : nl + 2 * ch * cw].reshape(ch, cw)
            if self._up is None:
                cb, cr = cb.astype(np.float32), cr.astype(np.float32)
            else:
                cb, cr = self._up(cb), self._up(cr)
            ycbcr_to_rgb(y, cb, cr, self._bits, self._full, out.reshape(h.height, h.width, 3))
        self._count += 1
        return out, meta

    def close(self):
        self._src.close()


# -- writer -----------------------------------------------------------------
def header_line(header: StreamHeader, tvmeta: bool = False) -> bytes:
    """The y4m stream header line (with its newline) for ``header``."""
    if header.dtype not in ("uint8", "uint16"):
        raise UserError(
            f"y4m holds 8- or 16-bit integer samples, not {header.dtype}: convert first "
            "(e.g. tv-convert --dtype uint16), or write the native .tvf stream"
        )
    wide = header.dtype == "uint16"
    cs = ("444p16" if wide else "444") if header.layout == "rgb" else ("mono16" if wide else "mono")
    n, d = frame_rate(header.fps)
    parts = [f"YUV4MPEG2 W{header.width} H{header.height} F{n}:{d} Ip A1:1 C{cs} XCOLORRANGE=FULL"]
    if header.is_bayer and not tvmeta:
        parts.append(f"XTVL={header.layout}")
    if tvmeta:
        parts.append("XTVH=" + _b64json(header.to_dict()))
    return (" ".join(parts) + "\n").encode("ascii")


def frame_line(meta: FrameMeta) -> bytes:
    """A FRAME line carrying ``meta`` exactly (floats as ``repr``)."""
    parts = [f"FRAME XTVI={int(meta.index)} XTVS={float(meta.t_start)!r} XTVE={float(meta.t_end)!r}"]
    if float(meta.gain) != 1.0 or math.copysign(1.0, meta.gain) < 0:
        parts.append(f"XTVG={float(meta.gain)!r}")
    if meta.camera_id:
        parts.append(f"XTVC={int(meta.camera_id)}")
    if meta.tags:
        parts.append("XTVT=" + _b64json(meta.tags))
    return (" ".join(parts) + "\n").encode("ascii")


class Writer(FrameWriter):
    """Writes a y4m stream to ``dest`` (a path, or ``"-"`` for stdout).

    ``tvmeta``: also carry the stream header and the per-frame metadata in
    ``XTV*`` parameters (exact round trip through our reader; ffmpeg cannot
    read the result, see the module docstring). Default off: output for ffmpeg.
    """

    def __init__(self, dest, header: StreamHeader, tvmeta: bool = False, **options):
        super().__init__(header)
        line = header_line(header, tvmeta)  # refuses float32 before creating any file
        self._tvmeta = tvmeta
        self._buf = np.empty((3, header.height, header.width), header.np_dtype) if header.layout == "rgb" else None
        self._bits = 8 * header.np_dtype.itemsize
        self._sink = ByteSink(dest)
        self._closed = False
        self._sink.write(line)

    def _write(self, frame):
        self._sink.write(frame_line(frame.meta) if self._tvmeta else FRAME_LINE)
        if self._buf is not None:
            data = rgb_to_ycbcr(frame.data, self._buf, self._bits)
        else:
            data = np.ascontiguousarray(frame.data)
        if not _LITTLE and data.dtype.itemsize > 1:  # pragma: no cover - big-endian hosts
            data = data.byteswap()
        self._sink.write(data)

    def close(self):
        if not self._closed:
            self._closed = True
            self._sink.close()
