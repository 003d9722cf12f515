"""Camera RAW stills (DNG, CR2, NEF, ARW, KDC, ...) through rawpy/LibRaw, as a Bayer stream.

One file is one frame; a folder, glob or list of files is a sequence, read
one file at a time (O(one frame) memory). Frames are the sensor's *visible*
area (``raw_image_visible``) as uint16 code values, untouched: no black
subtraction, scaling, white balance or demosaicking. The layout names the
colour filter of the top-left 2x2 cell of the emitted frame.

How the pattern and levels are derived (details in ``docs/FORMAT.md``):

* rawpy's ``raw_pattern`` and ``raw_color(row, col)`` are in *full-raw*
  coordinates (``raw_color`` subtracts LibRaw's margins before asking
  LibRaw's ``COLOR``), so the visible area's top-left cell is
  ``raw_color(top_margin + y, left_margin + x)`` for y, x in {0, 1}, mapped
  to letters through ``color_desc`` (``b"RGBG"``: indices 0..3 are R, G, B,
  G). Odd margins therefore shift the pattern correctly.
* ``black_level`` is the mean of LibRaw's ``black_level_per_channel``; the
  per-channel list and the per-site 2x2 levels of the emitted cell are kept
  in the header metadata (``black_level_per_channel``, ``black_level_cfa``).
  ``white_level`` is LibRaw's ``white_level``.
* Odd visible sizes are cropped to even (last row/column dropped, so the
  origin and pattern stay); ``metadata["cropped_to_even"]`` says by how much.

Time: EXIF ``DateTimeOriginal`` (+ ``SubSecTimeOriginal``) of TIFF-based
raws, read by a small parser here, gives ``t_start`` relative to the first
file when every file has one and they strictly increase; otherwise
``t_start`` is the frame index and ``metadata["time_source"]`` says
``"index"``. ``t_end - t_start`` is the exposure time (EXIF
``ExposureTime``, else LibRaw's shutter), 0 where unknown.

The format is read-only (no ``Writer``).
"""

from __future__ import annotations

import datetime as _dt
import os
import struct

import numpy as np

from .base import FrameReader
from .errors import FormatError, MissingDependencyError, StreamMismatchError, UserError
from .model import BAYER_PATTERNS, FrameMeta, StreamHeader
from .registry import RAW_EXTENSIONS

try:  # rawpy is a core dependency; keep the import error readable anyway
    import rawpy
except ImportError:  # pragma: no cover - depends on the install
    rawpy = None


# -- a minimal TIFF/EXIF reader (rawpy exposes neither make/model nor sub-second times) --------

_TIFF_MAGIC = {42, 0x4F52, 0x5352, 0x55}  # TIFF/DNG/CR2/NEF/..., Olympus ORF (2), Panasonic RW2
_TAGS = {
    0x010F: "make",
    0x0110: "model",
    0x0132: "datetime",
    0xC614: "unique_camera_model",
    0x829A: "exposure_time",
    0x8827: "iso",
    0x9003: "datetime_original",
    0x9291: "subsec_original",
}
_EXIF_IFD = 0x8769
_TYPE_SIZE = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 7: 1, 9: 4, 10: 8}


def tiff_info(path: str) -> dict:
    """Make, model, capture time and exposure from a TIFF-based raw's IFD0
    and EXIF IFD, read without decoding the image; ``{}`` when the file is
    not TIFF-based or the tags are absent or unreadable (never raises)."""
    try:
        with open(path, "rb") as f:
            return _tiff_info(f)
    except (OSError, ValueError, struct.error, UnicodeDecodeError):
        return {}


def _tiff_info(f) -> dict:
    head = f.read(8)
    if len(head) < 8 or head[:2] not in (b"II", b"MM"):
        return {}
    bo = "<" if head[:2] == b"II" else ">"
    magic, ifd0 = struct.unpack(bo + "HI", head[2:8])
    if magic not in _TIFF_MAGIC:
        return {}
    out: dict = {}
    seen: set[int] = set()
    queue = [ifd0]
    while queue and len(seen) < 4:  # IFD0 and the EXIF IFD are all we need
        off = queue.pop(0)
        if off in seen or off < 8:
            continue
        seen.add(off)
        f.seek(off)
        (n,) = struct.unpack(bo + "H", f.read(2))
        if n > 4096:
            break
        raw = f.read(12 * n)
        for k in range(len(raw) // 12):
            tag, typ, count = struct.unpack(bo + "HHI", raw[12 * k : 12 * k + 8])
            field = raw[12 * k + 8 : 12 * k + 12]
            if tag == _EXIF_IFD:
                queue.append(struct.unpack(bo + "I", field)[0])
                continue
            name = _TAGS.get(tag)
            if name is None or name in out or typ not in _TYPE_SIZE:
                continue
            size = _TYPE_SIZE[typ] * count
            if size > 4096:
                continue
            if size <= 4:
                data = field[:size]
            else:
                pos = f.tell()
                f.seek(struct.unpack(bo + "I", field)[0])
                data = f.read(size)
                f.seek(pos)
            value = _tiff_value(bo, typ, count, data)
            numeric = name in ("exposure_time", "iso")
            if value is not None and isinstance(value, str) != numeric:  # drop mistyped tags
                out[name] = value
    return out


def _tiff_value(bo: str, typ: int, count: int, data: bytes):
    if typ == 2:
        s = data.split(b"\0", 1)[0].decode("latin-1").strip()
        return s or None
    if count < 1:
        return None
    if typ == 3:
        return struct.unpack(bo + "H", data[:2])[0]
    if typ == 4:
        return struct.unpack(bo + "I", data[:4])[0]
    if typ in (5, 10):
        num, den = struct.unpack(bo + ("II" if typ == 5 else "ii"), data[:8])
        return num / den if den else None
    return None


def _exif_time(info: dict) -> _dt.datetime | None:
    """The capture time (camera clock, no time zone) from EXIF strings."""
    s = info.get("datetime_original") or info.get("datetime")
    if not s:
        return None
    try:
        t = _dt.datetime.strptime(s[:19], "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None
    sub = str(info.get("subsec_original", "")).strip() if "datetime_original" in info else ""
    if sub.isdigit():
        t += _dt.timedelta(seconds=int(sub) / 10 ** len(sub))
    return t


# -- the reader -------------------------------------------------------------------------------


def _need_rawpy():
    if rawpy is None:  # pragma: no cover - depends on the install
        raise MissingDependencyError("camera RAW input needs rawpy (pip install rawpy)")


def _open(path: str, decode: bool):
    """A rawpy object for ``path``; with ``decode`` the raw data are unpacked
    (LibRaw reports most damage only then)."""
    try:
        raw = rawpy.imread(path)
    except (rawpy.LibRawError, OSError, ValueError) as exc:
        raise FormatError(f"{path}: LibRaw cannot read it as a camera RAW file ({exc})") from None
    if decode:
        try:
            raw.unpack()
        except (rawpy.LibRawError, OSError, ValueError) as exc:
            raw.close()
            raise FormatError(f"{path}: corrupt camera RAW data ({exc})") from None
    return raw


def _even_size(raw) -> tuple[int, int]:
    s = raw.sizes
    return s.height - s.height % 2, s.width - s.width % 2


def _layout(raw, path: str) -> dict:
    """Pattern (of the visible area's top-left cell), levels and sizes of an
    unpacked rawpy object. Raises :class:`UserError` for non-Bayer raws."""
    if raw.raw_type != rawpy.RawType.Flat or raw.raw_pattern is None:
        raise UserError(
            f"{path}: not a colour-filter-array raw (LibRaw gives {raw.raw_type.name} data: a scanner, "
            "a linear DNG or a Foveon sensor); use an image format for it"
        )
    n = raw.raw_pattern.shape[0]
    if n != 2:
        kind = {1: "monochrome (no colour filter)", 6: "X-Trans 6x6"}.get(n, f"{n}x{n}")
        raise UserError(f"{path}: the sensor's colour filter is {kind}, not a 2x2 Bayer pattern")
    desc = raw.color_desc.decode("ascii", "replace")
    s = raw.sizes
    # raw_color takes full-raw coordinates, so (top_margin, left_margin) is
    # raw_image_visible's origin: this holds for odd margins too.
    idx = [[raw.raw_color(s.top_margin + y, s.left_margin + x) for x in (0, 1)] for y in (0, 1)]
    try:
        pattern = "".join(desc[i] for row in idx for i in row)
    except IndexError:
        pattern = "?"
    if pattern not in BAYER_PATTERNS:
        raise UserError(
            f"{path}: colour filter {pattern!r} (LibRaw colours {desc!r}) is not an RGB Bayer pattern "
            f"({', '.join(BAYER_PATTERNS)})"
        )
    blacks = [float(b) for b in raw.black_level_per_channel]
    return {
        "pattern": pattern,
        "shape": _even_size(raw),
        "black_per_channel": blacks,
        "black_cfa": [[blacks[i] for i in row] for row in idx],
        "black": float(np.mean(blacks)),
        "white": float(raw.white_level),
    }


def _exposure(raw, info: dict) -> float | None:
    """Exposure time in seconds: EXIF ExposureTime where the tag exists (0:
    unknown), else LibRaw's shutter (which turns an APEX ShutterSpeedValue
    of 0, as Magic Lantern writes, into a bogus 1 s: hence EXIF first)."""
    if "exposure_time" in info:
        t = info["exposure_time"]
        return t if 0 < t < 1e5 else None
    try:
        t = float(raw.other.shutter_speed)
    except (AttributeError, ValueError):  # pragma: no cover - old rawpy
        return None
    return t if 0 < t < 1e5 else None


def _iso(raw, info: dict) -> float | None:
    try:
        v = float(raw.other.iso_speed)
    except (AttributeError, ValueError):  # pragma: no cover - old rawpy
        v = 0.0
    if v > 0:
        return v
    v = info.get("iso")
    return float(v) if isinstance(v, int) and v > 0 else None


def _matrix(m) -> list | None:
    a = np.asarray(m, dtype=np.float64)
    return a.round(6).tolist() if a.size and np.isfinite(a).all() and np.any(a) else None


class Reader(FrameReader):
    """Camera RAW files as a uint16 Bayer stream (one file per frame).

    Parameters
    ----------
    inp : registry.Input
        ``inp.paths``: the files in frame order (a folder's files are
        naturally sorted; files without a RAW extension are skipped when
        others have one, e.g. JPEG or XMP sidecars, and listed in
        ``metadata["skipped_files"]``).
    **options
        ``nonfinite``/``check_times`` for :class:`FrameReader`.
    """

    _first = None  # the first file's decoded rawpy object, until frame 0 is read

    def __init__(self, inp, **options):
        super().__init__(**options)
        if inp.stream is not None:
            inp.stream.close()  # LibRaw opens the files itself
        _need_rawpy()
        paths = list(inp.paths or ([inp.path] if inp.path else []))
        if not paths:
            raise UserError("camera RAW input needs files (it cannot come from stdin)")
        skipped = []
        if any(os.path.splitext(p)[1].lower() in RAW_EXTENSIONS for p in paths):
            skipped = [p for p in paths if os.path.splitext(p)[1].lower() not in RAW_EXTENSIONS]
            paths = [p for p in paths if os.path.splitext(p)[1].lower() in RAW_EXTENSIONS]
        self.name = inp.name
        self._paths = paths
        self.n_frames = len(paths)
        self._index = 0

        # Cheap pass over every file (metadata only, no decoding): sizes must
        # agree, and the capture times decide the time base.
        self._info = [tiff_info(p) for p in paths]
        first = _open(paths[0], decode=True)
        try:
            lay = _layout(first, paths[0])
        except BaseException:
            first.close()
            raise
        self._first = first  # decoded already: frame 0 reuses it
        self._pattern = lay["pattern"]
        try:
            for p in paths[1:]:
                r = _open(p, decode=False)
                try:
                    shape = _even_size(r)
                finally:
                    r.close()
                if shape != lay["shape"]:
                    raise StreamMismatchError(
                        f"{p}: visible area {shape[1]}x{shape[0]} differs from {lay['shape'][1]}x{lay['shape'][0]} "
                        f"of {paths[0]} (all files of a RAW sequence must match)"
                    )
        except BaseException:
            self.close()
            raise
        times = [_exif_time(i) for i in self._info]
        if all(t is not None for t in times) and all(b > a for a, b in zip(times, times[1:], strict=False)):
            self._t = [(t - times[0]).total_seconds() for t in times]
            time_meta = {"time_source": "exif", "time_origin": times[0].isoformat()}
        else:
            self._t = [float(i) for i in range(len(paths))]
            time_meta = {
                "time_source": "index",
                "time_note": "no strictly increasing EXIF capture times: t_start is the frame index, not seconds",
            }

        s = first.sizes
        h, w = lay["shape"]
        info = self._info[0]
        make, model = info.get("make"), info.get("model") or info.get("unique_camera_model")
        meta = {
            "source_format": f"camera RAW (rawpy {getattr(rawpy, '__version__', '?')}, LibRaw)",
            "camera": {"make": make, "model": model},
            "cfa_pattern": self._pattern,
            "color_desc": first.color_desc.decode("ascii", "replace"),
            "black_level_per_channel": lay["black_per_channel"],
            "black_level_cfa": lay["black_cfa"],
            "black_level_note": "black_level is the mean of black_level_per_channel; black_level_cfa is per 2x2 site",
            "camera_whitebalance": [round(float(v), 6) for v in first.camera_whitebalance],
            "daylight_whitebalance": [round(float(v), 6) for v in first.daylight_whitebalance],
            "color_matrix": _matrix(first.color_matrix),
            "rgb_xyz_matrix": _matrix(first.rgb_xyz_matrix),
            "visible_area": {"top": s.top_margin, "left": s.left_margin, "raw_height": s.raw_height,
                             "raw_width": s.raw_width},
            "flip": s.flip,
            **time_meta,
        }
        if (h, w) != (s.height, s.width):
            meta["cropped_to_even"] = {"rows": s.height - h, "columns": s.width - w}
        if s.pixel_aspect != 1:
            meta["pixel_aspect"] = s.pixel_aspect
        iso = _iso(first, info)
        if iso:
            meta["iso"] = iso
        if skipped:
            meta["skipped_files"] = [os.path.basename(p) for p in skipped]
        self.header = StreamHeader(
            width=w,
            height=h,
            channels=1,
            dtype="uint16",
            layout="bayer_" + self._pattern.lower(),
            fps=None,
            black_level=lay["black"],
            white_level=lay["white"],
            metadata=meta,
        )

    def _read(self, out):
        if self._index >= len(self._paths):
            return None
        i = self._index
        path = self._paths[i]
        raw, self._first = self._first, None
        if raw is None:
            raw = _open(path, decode=True)
        try:
            lay = _layout(raw, path)
            if lay["shape"] != self.header.shape or lay["pattern"] != self._pattern:
                raise StreamMismatchError(
                    f"{path}: {lay['shape'][1]}x{lay['shape'][0]} {lay['pattern']} frame does not match the "
                    f"stream's {self.header.width}x{self.header.height} {self._pattern}"
                )
            h, w = self.header.shape
            src = raw.raw_image_visible[:h, :w]
            if out is None:
                out = np.empty((h, w), dtype=np.uint16)
            else:
                self.header.check_frame(out)
            np.copyto(out[..., 0] if out.ndim == 3 else out, src)
            exposure = _exposure(raw, self._info[i])
            iso = _iso(raw, self._info[i])
        finally:
            raw.close()
        self._index += 1
        tags: dict = {"file": os.path.basename(path)}
        if exposure is None:
            tags["exposure_unknown"] = True
        if iso:
            tags["iso"] = iso
        if lay["black"] != self.header.black_level:
            tags["black_level"] = lay["black"]
        if lay["white"] != self.header.white_level:
            tags["white_level"] = lay["white"]
        t0 = self._t[i]
        return out, FrameMeta(index=i, t_start=t0, t_end=t0 + (exposure or 0.0), tags=tags)

    def close(self):
        if self._first is not None:
            self._first.close()
            self._first = None
