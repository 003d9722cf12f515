"""Photron FASTCAM recordings: a ``.cih`` (text) or ``.cihx`` (XML) header
beside a headerless ``.mraw`` file of frames (byte layouts in ``docs/FORMAT.md``).

The ``.mraw`` holds ``Total Frame`` frames back to back, each
``width * height`` samples row-major, packed by ``Color Bit``:

* 8: one byte per sample (emitted as uint8);
* 12: two samples in three bytes, most significant bits first
  (``b0 = s0[11:4]``, ``b1 = s0[3:0] s1[11:8]``, ``b2 = s1[7:0]``), as
  Photron writes and pyMRAW reads (emitted as uint16);
* 16: little-endian uint16.

Sample values are kept as stored; ``white_level`` follows the header's
``EffectiveBit Depth``/``Side`` (e.g. 12 effective bits in 16, "Higher":
``0xFFF0``). Frame ``i`` is recorded frame ``Start Frame + i * Save Step``,
so ``t_start = (Start Frame + i * Save Step) / Record Rate`` seconds and the
stream's rate is ``Record Rate / Save Step``; ``t_end = t_start + shutter``.
Colour recordings are raw Bayer mosaics; their pattern comes from the header
where it names one, else from the reader's ``bayer_pattern=`` option.

Read-only, one frame in memory at a time (each is read at its offset).
"""

from __future__ import annotations

import os
import re
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from .base import FrameReader
from .errors import FormatError, TruncatedError, UserError
from .model import BAYER_PATTERNS, FrameMeta, StreamHeader

CIH_MAGIC = b"#Camera Information Header"
MAX_HEADER = 16 << 20  # a header file is a few KiB; refuse absurd ones before reading
PACKINGS = (8, 12, 16)  # bits per sample this reader unpacks
_LITTLE = sys.byteorder == "little"


@dataclass
class PhotronInfo:
    """The recording parameters, from either header kind (times in seconds)."""

    path: str
    kind: str  # "cih" or "cihx"
    rate: float  # recorded frames per second
    width: int
    height: int
    total: int  # frames in the .mraw
    color_bit: int
    start: int = 0
    step: int = 1
    shutter: float | None = None
    color: str = "mono"  # "mono" or "bayer"
    bayer_pattern: str | None = None
    effective_depth: int | None = None
    effective_side: str = "lower"
    file_format: str = "mraw"
    extra: dict = field(default_factory=dict)

    @property
    def frame_bytes(self) -> int:
        return self.width * self.height * self.color_bit // 8

    @property
    def white_level(self) -> float:
        bits = self.color_bit
        eff = min(self.effective_depth or bits, bits)
        top = (1 << eff) - 1
        return float(top << (bits - eff) if self.effective_side == "higher" else top)


# -- header parsing ---------------------------------------------------------------------------


def _read_header_bytes(path: str) -> bytes:
    try:
        size = os.path.getsize(path)
        if size > MAX_HEADER:
            raise FormatError(f"{path}: {size} bytes is far too large for a Photron header")
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError:
        raise FormatError(f"{path}: the recording's header file is missing") from None
    except OSError as exc:
        raise FormatError(f"{path}: cannot read ({exc.strerror})") from None


def parse_cih(path: str, data: bytes | None = None) -> dict[str, str]:
    """The ``Key : Value`` pairs of a text ``.cih`` (first occurrence of each
    key; reading stops at the first ``END`` line)."""
    data = _read_header_bytes(path) if data is None else data
    text = data.decode("utf-8", "replace").lstrip("\ufeff")
    if not text.startswith(CIH_MAGIC.decode()):
        raise FormatError(f"{path}: not a Photron .cih header (it must start with {CIH_MAGIC.decode()!r})")
    fields: dict[str, str] = {}
    for line in text.splitlines():
        line = line.strip()
        if line == "END":
            break
        if not line or line.startswith("#") or ":" not in line:
            continue
        key, value = line.split(":", 1)
        fields.setdefault(key.strip(), value.strip())
    return fields


_CIHX_FIELDS = {  # our .cih key names for the .cihx elements
    "Record Rate(fps)": "recordInfo/recordRate",
    "Shutter Speed(s)": "recordInfo/shutterSpeed",
    "Total Frame": "frameInfo/totalFrame",
    "Original Total Frame": "frameInfo/recordedFrame",
    "Start Frame": "frameInfo/startFrame",
    "Save Step": "frameInfo/skipFrame",
    "Image Width": "imageDataInfo/resolution/width",
    "Image Height": "imageDataInfo/resolution/height",
    "Color Type": "imageDataInfo/colorInfo/type",
    "Color Bit": "imageDataInfo/colorInfo/bit",
    "EffectiveBit Depth": "imageDataInfo/effectiveBit/depth",
    "EffectiveBit Side": "imageDataInfo/effectiveBit/side",
    "File Format": "imageFileInfo/fileFormat",
    "Camera Type": "deviceInfo/deviceName",
    "Date": "fileInfo/date",
    "Time": "fileInfo/time",
}


def parse_cihx(path: str, data: bytes | None = None) -> dict[str, str]:
    """The fields of an XML ``.cihx``, under the ``.cih`` key names. The XML
    ``<cih>...</cih>`` element may follow a binary preamble (Photron's
    software writes one), which is skipped."""
    data = _read_header_bytes(path) if data is None else data
    a, b = data.find(b"<cih>"), data.rfind(b"</cih>")
    if a < 0 or b < a:
        raise FormatError(f"{path}: not a Photron .cihx header (no <cih>...</cih> element)")
    try:
        root = ET.fromstring(data[a : b + len(b"</cih>")])
    except ET.ParseError as exc:
        raise FormatError(f"{path}: corrupt .cihx XML ({exc})") from None
    fields: dict[str, str] = {}
    for key, xpath in _CIHX_FIELDS.items():
        el = root.find(xpath)
        if el is not None and el.text is not None and el.text.strip():
            fields[key] = el.text.strip()
    for el in root.iter():  # a colour filter named anywhere ("bayer..." elements)
        if "bayer" in el.tag.lower() and el.text and el.text.strip():
            fields.setdefault("Bayer Pattern", el.text.strip())
    return fields


def _number(fields: dict, key: str, path: str, kind=float, default=None):
    v = fields.get(key)
    if v is None or v == "":
        if default is None:
            raise FormatError(f"{path}: the header lacks {key!r}")
        return default
    try:
        x = float(v)
        if kind is int:
            if x != int(x):
                raise ValueError
            return int(x)
        return x
    except ValueError:
        raise FormatError(f"{path}: header field {key!r} = {v!r} is not a {kind.__name__}") from None


def _shutter(fields: dict) -> float | None:
    """Exposure in seconds: ``1/15371`` (the .cih form), a decimal number of
    seconds (< 1), or a bare ``N`` >= 1 meaning 1/N s (no high-speed frame
    is exposed for a second or more); else ``Shutter Type2(nsec)``."""
    v = fields.get("Shutter Speed(s)") or next((x for k, x in fields.items() if k.startswith("Shutter Speed")), None)
    try:
        if v:
            if "/" in v:
                num, den = v.split("/", 1)
                t = float(num) / float(den)
            else:
                t = float(v)
                t = 1.0 / t if t >= 1 else t
            if np.isfinite(t) and t > 0:
                return t
        ns = fields.get("Shutter Type2(nsec)")
        if ns:
            t = float(ns) * 1e-9
            if np.isfinite(t) and t > 0:
                return t
    except (ValueError, ZeroDivisionError):
        pass
    return None


def read_info(path: str) -> PhotronInfo:
    """Parse a ``.cih`` or ``.cihx`` header (chosen by content: XML or text)."""
    data = _read_header_bytes(path)
    kind = "cihx" if (path.lower().endswith(".cihx") or b"<cih>" in data[:65536]) else "cih"
    fields = parse_cihx(path, data) if kind == "cihx" else parse_cih(path, data)

    rate = _number(fields, "Record Rate(fps)", path)
    if not (np.isfinite(rate) and rate > 0):
        raise FormatError(f"{path}: record rate {rate} fps is not a positive number")
    info = PhotronInfo(
        path=path,
        kind=kind,
        rate=rate,
        width=_number(fields, "Image Width", path, int),
        height=_number(fields, "Image Height", path, int),
        total=_number(fields, "Total Frame", path, int),
        color_bit=_number(fields, "Color Bit", path, int),
        start=_number(fields, "Start Frame", path, int, 0),
        step=_number(fields, "Save Step", path, int, 1),
        shutter=_shutter(fields),
        effective_depth=_number(fields, "EffectiveBit Depth", path, int, 0) or None,
        effective_side=fields.get("EffectiveBit Side", "Lower").strip().lower(),
        file_format=fields.get("File Format", "MRaw").strip().lower(),
    )
    if info.step < 1:
        raise FormatError(f"{path}: Save Step {info.step} must be at least 1")
    if info.total < 0:
        raise FormatError(f"{path}: Total Frame {info.total} is negative")
    if info.effective_side not in ("lower", "higher"):
        raise FormatError(f"{path}: EffectiveBit Side {fields['EffectiveBit Side']!r} is neither Lower nor Higher")
    if info.file_format != "mraw":
        raise FormatError(f"{path}: File Format {fields['File Format']!r}: only MRaw recordings are read")
    color = fields.get("Color Type", "Mono").strip().lower()
    if color in ("color", "raw", "rawbayer", "bayer"):
        info.color = "bayer"
        m = re.search("|".join(BAYER_PATTERNS), fields.get("Bayer Pattern", "").upper())
        info.bayer_pattern = m.group(0) if m else None
    elif color != "mono":
        raise FormatError(f"{path}: Color Type {fields['Color Type']!r} is neither Mono nor Color")
    if info.color_bit not in PACKINGS:
        raise FormatError(
            f"{path}: unknown packing: Color Bit {info.color_bit} ({'/'.join(map(str, PACKINGS))} are read; "
            "24/48-bit RGB and 10-bit packed recordings are not)"
        )
    if info.color_bit == 12 and (info.width * info.height) % 2:
        raise FormatError(f"{path}: 12-bit packing needs an even pixel count per frame, got {info.width}x{info.height}")
    keep = ("Camera Type", "Date", "Time", "Original Total Frame", "Trigger Mode", "Shutter Type2(nsec)")
    info.extra = {k: fields[k] for k in keep if k in fields}
    return info


# -- files ------------------------------------------------------------------------------------


def _sibling(base: str, exts: tuple[str, ...]) -> str | None:
    """``base + ext`` for the first ext that exists (any letter case)."""
    folder = os.path.dirname(base) or "."
    stem = os.path.basename(base)
    try:
        names = {n.lower(): n for n in os.listdir(folder)}
    except OSError:
        names = {}
    for ext in exts:
        n = names.get((stem + ext).lower())
        if n is not None:
            return os.path.join(os.path.dirname(base), n)
    return None


def find_files(path: str) -> tuple[str, str]:
    """``(header, mraw)`` paths of the recording ``path`` names (either file)."""
    base, ext = os.path.splitext(path)
    if ext.lower() == ".mraw":
        header = _sibling(base, (".cih", ".cihx"))
        if header is None:
            raise FormatError(f"{path}: the recording's header {base}.cih (or .cihx) is missing")
        return header, path
    mraw = _sibling(base, (".mraw",))
    if mraw is None:
        raise FormatError(f"{path}: the recording's data file {base}.mraw is missing")
    return path, mraw


def unpack12(packed: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Unpack 12-bit samples, two in three bytes, most significant first,
    into the uint16 array ``out`` (C-contiguous, ``2 * len(packed) / 3``
    samples)."""
    b = packed.reshape(-1, 3).astype(np.uint16)
    flat = out.reshape(-1)
    flat[0::2] = (b[:, 0] << 4) | (b[:, 1] >> 4)
    flat[1::2] = ((b[:, 1] & 0x0F) << 8) | b[:, 2]
    return out


class Reader(FrameReader):
    """A Photron recording as a mono or Bayer stream.

    Parameters
    ----------
    inp : registry.Input
        ``inp.path``: the ``.cih``, ``.cihx`` or ``.mraw`` file (the other
        one is found beside it, same name).
    bayer_pattern : str, optional
        ``"RGGB"``/``"BGGR"``/``"GRBG"``/``"GBRG"`` for colour recordings
        whose header names no pattern (it overrides the header's).
    **options
        ``nonfinite``/``check_times`` for :class:`FrameReader`.
    """

    def __init__(self, inp, bayer_pattern: str | None = None, **options):
        super().__init__(**options)
        if inp.stream is not None:
            inp.stream.close()  # frames are read at their offsets instead
        if not inp.path:
            raise UserError("Photron input needs a file (.cih, .cihx or .mraw), not stdin")
        header_path, self._mraw = find_files(inp.path)
        self.info = info = read_info(header_path)
        self.name = inp.name
        self.n_frames = info.total
        self._index = 0
        self._f = None

        layout = "mono"
        if info.color == "bayer":
            pattern = (bayer_pattern or info.bayer_pattern or "").upper()
            if pattern not in BAYER_PATTERNS:
                raise UserError(
                    f"{header_path}: colour (Bayer) recording whose header names no colour filter pattern; "
                    f"give bayer_pattern= one of {', '.join(BAYER_PATTERNS)}"
                )
            layout = "bayer_" + pattern.lower()
        meta = {
            "source_format": f"Photron MRAW (.{info.kind} header)",
            "camera": info.extra.get("Camera Type"),
            "record_rate": info.rate,
            "save_step": info.step,
            "start_frame": info.start,
            "shutter": info.shutter,
            "color_bit": info.color_bit,
            "effective_bit_depth": info.effective_depth,
            "effective_bit_side": info.effective_side,
            "photron": info.extra,
        }
        if info.shutter is None:
            meta["shutter_note"] = "the header gives no shutter time: exposure taken as the full recording period"
        self.header = StreamHeader(
            width=info.width,
            height=info.height,
            channels=1,
            dtype="uint8" if info.color_bit == 8 else "uint16",
            layout=layout,
            fps=info.rate / info.step,
            black_level=0.0,
            white_level=info.white_level,
            metadata=meta,
        )  # validates sizes against the frame-size limit before anything is allocated

        try:
            size = os.path.getsize(self._mraw)
        except OSError as exc:
            raise FormatError(f"{self._mraw}: cannot read ({exc.strerror})") from None
        expected = info.total * info.frame_bytes
        if size < expected:
            raise TruncatedError(
                f"{self._mraw}: truncated: {size} bytes hold {size // info.frame_bytes} complete frames, "
                f"{header_path} promises {info.total} ({expected} bytes)"
            )
        if size > expected:
            raise FormatError(
                f"{self._mraw}: {size} bytes, more than the {expected} that {header_path} describes "
                f"({info.total} frames of {info.frame_bytes} bytes): header and data disagree"
            )
        try:
            self._f = open(self._mraw, "rb", buffering=0)
        except OSError as exc:
            raise FormatError(f"{self._mraw}: cannot open ({exc.strerror})") from None
        self._packed = np.empty(info.frame_bytes, np.uint8) if info.color_bit == 12 else None

    def _read(self, out):
        if self._index >= self.info.total:
            return None
        i = self._index
        h = self.header
        if out is None:
            out = h.empty_frame()
        else:
            h.check_frame(out)
            if not out.flags.c_contiguous:
                raise ValueError("out must be C-contiguous")
        buf = self._packed if self._packed is not None else out
        self._f.seek(i * self.info.frame_bytes)
        mv = memoryview(buf).cast("B")
        got = 0
        while got < len(mv):
            n = self._f.readinto(mv[got:])
            if not n:
                raise TruncatedError(f"{self._mraw}: ends inside frame {i} (did the file shrink?)")
            got += n
        if self._packed is not None:
            unpack12(self._packed, out)
        elif out.dtype.itemsize > 1 and not _LITTLE:  # pragma: no cover - big-endian hosts
            out.byteswap(inplace=True)
        self._index += 1
        recorded = self.info.start + i * self.info.step
        t0 = recorded / self.info.rate
        exposure = self.info.shutter if self.info.shutter is not None else 1.0 / self.info.rate
        return out, FrameMeta(index=i, t_start=t0, t_end=t0 + exposure, tags={"frame": recorded})

    def close(self):
        if self._f is not None:
            self._f.close()
            self._f = None
