"""NumPy ``.npz`` archives of frames, schema in ``docs/FORMAT.md``.

Entries (all optional but ``frames``)::

    frames      (T, H, W) or (T, H, W, C)  uint8 | uint16 | float32
    t_start     (T,) float64   exposure start, seconds
    t_end       (T,) float64   exposure end, seconds
    index       (T,) int64
    gain        (T,) float64
    camera_id   (T,) int32
    tags        (T,) str       one JSON object per frame
    header      ()   str       StreamHeader as JSON

so ``np.savez('in.npz', frames=f, t_start=a, t_end=b)`` is a valid input:
the header is inferred (type and mono/RGB from ``frames``, the rate from the
median spacing of ``t_start``). Without times the frames are taken to be
regular at the header's rate, each exposed for the whole period.

Streaming: the reader parses ``frames.npy`` inside the zip and reads one
frame at a time (stored or deflated members alike), so memory stays
O(one frame). The writer spools frames to a temporary file and assembles the
archive at close, also O(one frame) in memory.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile

import numpy as np

from .base import FrameReader, FrameWriter
from .errors import FormatError
from .model import DTYPES, FrameMeta, StreamHeader
from .streams import ByteSink

_FIELDS = ("t_start", "t_end", "index", "gain", "camera_id", "tags")


def _read_small(zf: zipfile.ZipFile, key: str, name: str, length: int | None):
    member = key + ".npy"
    if member not in zf.namelist():
        return None
    with zf.open(member) as f:
        try:
            arr = np.lib.format.read_array(f, allow_pickle=False)
        except ValueError as exc:
            raise FormatError(f"{name}: entry {key!r} is unreadable ({exc})") from None
    if length is not None and key != "header" and arr.shape != (length,):
        raise FormatError(f"{name}: entry {key!r} has shape {arr.shape}, expected ({length},)")
    return arr


class Reader(FrameReader):
    def __init__(self, inp, fps: float | None = None, **options):
        super().__init__(**options)
        self.name = inp.name
        self._tmp = None
        if inp.path is not None and inp.stream is not None:
            inp.stream.close()
            file = inp.path
        else:
            # zip needs seeking: spool stdin to a temporary file (disk, not memory).
            self._tmp = tempfile.TemporaryFile()
            buf = bytearray(1 << 20)
            while n := inp.stream.readinto(buf):
                self._tmp.write(memoryview(buf)[:n])
                if n < len(buf):
                    break
            self._tmp.seek(0)
            file = self._tmp
        try:
            self._zf = zipfile.ZipFile(file)
        except (zipfile.BadZipFile, OSError) as exc:
            raise FormatError(f"{self.name}: not a readable .npz archive ({exc})") from None
        try:
            self._open(fps)
        except zipfile.BadZipFile as exc:
            raise FormatError(f"{self.name}: corrupt .npz archive ({exc})") from None
        except (EOFError, OSError) as exc:
            raise FormatError(f"{self.name}: truncated .npz archive ({exc})") from None

    def _open(self, fps):
        zf, name = self._zf, self.name
        if "frames.npy" not in zf.namelist():
            raise FormatError(f"{name}: .npz has no 'frames' entry")
        self._f = zf.open("frames.npy")
        try:
            version = np.lib.format.read_magic(self._f)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read_header(self._f)
        except ValueError as exc:
            raise FormatError(f"{name}: 'frames' entry is not a valid .npy array ({exc})") from None
        if fortran:
            raise FormatError(f"{name}: 'frames' is stored in Fortran order; save a C-ordered array")
        if len(shape) not in (3, 4) or (len(shape) == 4 and shape[3] not in (1, 3)):
            raise FormatError(f"{name}: 'frames' has shape {shape}; expected (T, H, W) or (T, H, W, 1|3)")
        if dtype.hasobject:
            raise FormatError(f"{name}: 'frames' holds Python objects")
        self._file_dtype = dtype
        out_dtype = dtype.newbyteorder("=").name if dtype.byteorder not in ("=", "|") else dtype.name
        if out_dtype == "float64":
            out_dtype = "float32"  # accepted for convenience; float32 is our float type
        if out_dtype not in DTYPES:
            raise FormatError(f"{name}: frames of type {dtype} are not supported (uint8, uint16, float32)")
        T = int(shape[0])
        self.n_frames = T
        hjson = _read_small(zf, "header", name, None)
        if hjson is not None:
            try:
                hd = json.loads(str(hjson[()]))
            except ValueError as exc:
                raise FormatError(f"{name}: 'header' entry is not JSON ({exc})") from None
        else:
            hd = {}
        cols = {k: _read_small(zf, k, name, T) for k in _FIELDS}
        channels = shape[3] if len(shape) == 4 else 1
        hd.setdefault("width", shape[2])
        hd.setdefault("height", shape[1])
        hd.setdefault("channels", channels)
        hd.setdefault("dtype", out_dtype)
        hd.setdefault("layout", "rgb" if channels == 3 else "mono")
        if fps is not None:
            hd["fps"] = fps
        elif hd.get("fps") is None and cols["t_start"] is not None and T > 1:
            step = float(np.median(np.diff(cols["t_start"].astype(np.float64))))
            if step > 0 and np.isfinite(step):
                hd["fps"] = 1.0 / step
        self.header = StreamHeader.from_dict(hd)
        if (self.header.height, self.header.width, self.header.channels) != (shape[1], shape[2], channels):
            raise FormatError(f"{name}: 'header' describes {self.header.shape}, 'frames' holds {tuple(shape[1:])}")
        if self.header.dtype != out_dtype:
            raise FormatError(f"{name}: 'header' says {self.header.dtype}, 'frames' holds {dtype}")
        if cols["t_start"] is None:
            metas = [FrameMeta.regular(i, self.header.fps) for i in range(T)]
            cols["t_start"] = np.array([m.t_start for m in metas])
            if cols["t_end"] is None:
                cols["t_end"] = np.array([m.t_end for m in metas])
            self.header.metadata.setdefault("exposure_assumed", True)
        if cols["t_end"] is None:
            cols["t_end"] = cols["t_start"]
        if cols["tags"] is not None:
            cols["tags"] = [str(s) for s in cols["tags"]]
        self._cols = cols
        self._i = 0
        self._frame_bytes = int(np.prod(shape[1:])) * dtype.itemsize
        self._frame_shape = tuple(int(s) for s in shape[1:])

    def _read(self, out):
        if self._i >= self.n_frames:
            return None
        i = self._i
        buf = np.empty(self._frame_shape, dtype=self._file_dtype)
        try:
            n = self._f.readinto(memoryview(buf).cast("B"))
        except (zipfile.BadZipFile, EOFError, OSError) as exc:
            raise FormatError(f"{self.name}: corrupt 'frames' data at frame {i} ({exc})") from None
        if n != self._frame_bytes:
            raise FormatError(f"{self.name}: 'frames' data ends inside frame {i}")
        data = buf.reshape(self.header.shape)
        if out is not None:
            self.header.check_frame(out)
            out[...] = data
            data = out
        elif data.dtype != self.header.np_dtype:
            data = data.astype(self.header.np_dtype)
        c = self._cols
        tags = {}
        if c["tags"] is not None and c["tags"][i]:
            try:
                tags = json.loads(c["tags"][i])
            except ValueError:
                raise FormatError(f"{self.name}: tags of frame {i} are not JSON") from None
            if not isinstance(tags, dict):
                raise FormatError(f"{self.name}: tags of frame {i} are not a JSON object")
        meta = FrameMeta(
            index=int(c["index"][i]) if c["index"] is not None else i,
            t_start=float(c["t_start"][i]),
            t_end=float(c["t_end"][i]),
            gain=float(c["gain"][i]) if c["gain"] is not None else 1.0,
            camera_id=int(c["camera_id"][i]) if c["camera_id"] is not None else 0,
            tags=tags,
        )
        self._i += 1
        return data, meta

    def close(self):
        self._zf.close()
        if self._tmp is not None:
            self._tmp.close()


class Writer(FrameWriter):
    """Spools frames to a temporary file, writes the archive at close."""

    def __init__(self, dest, header: StreamHeader, compress: bool = False, **options):
        super().__init__(header)
        self._dest = dest
        self._compress = compress
        tmpdir = None if dest == "-" else (os.path.dirname(str(dest)) or ".")
        self._spool = tempfile.TemporaryFile(dir=tmpdir)
        self._metas: list[FrameMeta] = []
        self._closed = False

    def _write(self, frame):
        self._spool.write(memoryview(np.ascontiguousarray(frame.data)).cast("B"))
        self._metas.append(frame.meta)

    def close(self):
        if self._closed:
            return
        self._closed = True
        h, ms, T = self.header, self._metas, len(self._metas)
        sink = ByteSink(self._dest)
        try:
            with zipfile.ZipFile(
                SinkFile(sink), "w", zipfile.ZIP_DEFLATED if self._compress else zipfile.ZIP_STORED,
                allowZip64=True,
            ) as zf:
                with zf.open("frames.npy", "w", force_zip64=True) as f:
                    hdr = {"descr": np.lib.format.dtype_to_descr(h.np_dtype), "fortran_order": False,
                           "shape": (T,) + h.shape}
                    np.lib.format.write_array_header_2_0(f, hdr)
                    self._spool.seek(0)
                    shutil.copyfileobj(self._spool, f, 1 << 20)
                cols = {
                    "t_start": np.array([m.t_start for m in ms], np.float64),
                    "t_end": np.array([m.t_end for m in ms], np.float64),
                    "index": np.array([m.index for m in ms], np.int64),
                    "gain": np.array([m.gain for m in ms], np.float64),
                    "camera_id": np.array([m.camera_id for m in ms], np.int32),
                    "tags": np.array([json.dumps(m.tags, separators=(",", ":")) for m in ms], dtype=str),
                    "header": np.array(json.dumps(h.to_dict(), separators=(",", ":"))),
                }
                for key, arr in cols.items():
                    with zf.open(key + ".npy", "w") as f:
                        np.lib.format.write_array(f, arr, allow_pickle=False)
        finally:
            self._spool.close()
            sink.close()


class SinkFile:
    """The minimal non-seekable file object zipfile needs for streaming."""

    def __init__(self, sink: ByteSink):
        self._sink = sink
        self._pos = 0

    def write(self, b):
        self._sink.write(b)
        self._pos += len(b)
        return len(b)

    def tell(self):
        return self._pos

    def flush(self):
        pass

