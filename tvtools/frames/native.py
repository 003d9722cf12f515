"""The native tvtools stream (``.tvf``), byte by byte in ``docs/FORMAT.md``.

Layout (all integers and floats little-endian)::

    magic    8 bytes  89 54 56 46 0D 0A 1A 0A  ("\\x89TVF\\r\\n\\x1a\\n")
    version  u16 major (1), u16 minor (0)
    hlen     u32      length of the header JSON (<= 16 MiB)
    header   hlen bytes UTF-8 JSON object (StreamHeader.to_dict())
    then records, each starting with a 4-byte tag:
    "FRAM"   u32 tags_len, u64 payload_len, i64 index, f64 t_start,
             f64 t_end, f64 gain, i32 camera_id, u32 flags (0),
             tags_len bytes UTF-8 JSON object, payload_len bytes of samples
             (row-major (H, W[, C]), little-endian)
    "TEND"   u32 0, u64 frame_count            -- the stream's clean end

The magic's CR LF / ^Z bytes catch text-mode mangling as PNG's do. The end
record distinguishes a complete stream from one cut at a frame boundary: a
reader delivers every complete frame, then reports the missing end as an
error, so truncation is never silent.
"""

from __future__ import annotations

import json
import struct
import sys

import numpy as np

from .base import FrameReader, FrameWriter
from .errors import FormatError, TruncatedError
from .model import FrameMeta, StreamHeader
from .streams import ByteSink, ByteSource

MAGIC = b"\x89TVF\r\n\x1a\n"
VERSION = (1, 0)
MAX_JSON = 16 << 20
_PRE = struct.Struct("<8sHHI")  # magic, major, minor, header length
_REC = struct.Struct("<4sIQqdddiI")  # tag, tags_len, payload_len, index, t0, t1, gain, cam, flags
_END = struct.Struct("<4sIQ")
assert _REC.size == 56 and _END.size == 16
_LITTLE = sys.byteorder == "little"


def _json_dumps(obj) -> bytes:
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise FormatError(f"metadata is not JSON-serialisable: {exc}") from None


def _json_loads(b: bytes, what: str, where: str):
    try:
        obj = json.loads(b.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise FormatError(f"{where}: corrupt {what} ({exc})") from None
    if not isinstance(obj, dict):
        raise FormatError(f"{where}: corrupt {what} (not a JSON object)")
    return obj


def encode_header(header: StreamHeader) -> bytes:
    body = _json_dumps(header.to_dict())
    return _PRE.pack(MAGIC, *VERSION, len(body)) + body


class Reader(FrameReader):
    def __init__(self, inp, strict_end: bool = True, **options):
        super().__init__(**options)
        self._src: ByteSource = inp.stream
        self.name = inp.name
        self.strict_end = strict_end
        pre = self._src.read(_PRE.size)
        if len(pre) < _PRE.size:
            raise TruncatedError(f"{self.name}: input ends inside the stream header")
        magic, major, _minor, hlen = _PRE.unpack(pre)
        if magic != MAGIC:
            raise FormatError(f"{self.name}: not a tvtools stream (bad magic)")
        if major != VERSION[0]:
            raise FormatError(f"{self.name}: stream format version {major} is not supported (this reader: {VERSION[0]})")
        if hlen > MAX_JSON:
            raise FormatError(f"{self.name}: header length {hlen} exceeds {MAX_JSON} bytes")
        raw = self._src.read_exact(hlen, "the stream header")
        self.header = StreamHeader.from_dict(_json_loads(raw, "stream header", self.name))
        self._rec = bytearray(_REC.size)
        self._have = 0  # bytes of the next record's header already in _rec (read with the previous samples)
        self._ended = False
        self._count = 0
        self._dtype = self.header.np_dtype.newbyteorder("<")
        self._shape = self.header.shape
        self._np_dtype = self.header.np_dtype
        self._nbytes = self.header.frame_nbytes

    def _read(self, out):
        if self._ended:
            return None
        src = self._src
        rec = self._rec
        mv = memoryview(rec)
        have, self._have = self._have, 0
        if have < _END.size:  # a record starts with at least the end record's 16 bytes
            have += src.readinto_some(mv[have:], _END.size - have)
        if have == 0:
            self._ended = True
            if self.strict_end:
                raise TruncatedError(
                    f"{self.name}: stream ends after {self._count} frames without its end record "
                    "(truncated, or the writer was killed)"
                )
            return None
        if have < 4:
            raise TruncatedError(f"{self.name}: input ends inside the record after frame {self._count}")
        tag = bytes(rec[:4])
        if tag == b"TEND":
            if have < _END.size:
                raise TruncatedError(f"{self.name}: input ends inside the end record")
            _, zero, count = _END.unpack_from(rec)
            self._ended = True
            if count != self._count:
                raise FormatError(f"{self.name}: end record says {count} frames, stream held {self._count}")
            if have > _END.size or not src.at_eof():
                raise FormatError(f"{self.name}: data after the end record")
            return None
        if tag != b"FRAM":
            raise FormatError(f"{self.name}: corrupt stream: bad record tag {tag!r} after frame {self._count}")
        if have < _REC.size:
            src.readinto_exact(mv[have:], f"the header of frame {self._count}")
        _, tags_len, plen, index, t0, t1, gain, cam, _flags = _REC.unpack(rec)
        if plen != self._nbytes:
            raise FormatError(
                f"{self.name}: frame {self._count} has {plen} bytes, the header promises {self._nbytes}"
            )
        if tags_len > MAX_JSON:
            raise FormatError(f"{self.name}: frame {self._count} tags length {tags_len} is absurd")
        tags = {}
        if tags_len:
            tags = _json_loads(src.read_exact(tags_len, f"the tags of frame {self._count}"), "frame tags", self.name)
        if out is None:
            out = np.empty(self._shape, dtype=self._np_dtype)
        elif out.shape != self._shape or out.dtype != self._np_dtype:
            self.header.check_frame(out)
        if not out.flags.c_contiguous:
            raise ValueError("out must be C-contiguous")
        # the samples, and with them the next record's header where it is already in (one system call a
        # frame from a pipe that runs ahead; a live pipe returns as soon as the samples are in)
        got = src.readv_some((out, mv), plen)
        if got < plen:
            raise TruncatedError(f"{self.name}: input ends inside frame {self._count} ({got} of {plen} bytes)")
        self._have = got - plen
        if not _LITTLE and out.dtype.itemsize > 1:  # pragma: no cover - big-endian hosts
            out.byteswap(inplace=True)
        self._count += 1
        return out, FrameMeta(index=index, t_start=t0, t_end=t1, gain=gain, camera_id=cam, tags=tags)

    def close(self):
        self._src.close()


class Writer(FrameWriter):
    def __init__(self, dest, header: StreamHeader, **options):
        super().__init__(header)
        self._sink = ByteSink(dest)
        self._sink.write(encode_header(header))
        self._closed = False

    def _write(self, frame):
        m = frame.meta
        tags = _json_dumps(m.tags) if m.tags else b""
        data = np.ascontiguousarray(frame.data)
        if not _LITTLE and data.dtype.itemsize > 1:  # pragma: no cover
            data = data.byteswap()
        rec = _REC.pack(
            b"FRAM", len(tags), data.nbytes, int(m.index), float(m.t_start), float(m.t_end), float(m.gain),
            int(m.camera_id), 0,
        )
        self._sink.write_parts((rec + tags, data))  # one system call: see ByteSink.write_parts

    def close(self):
        if self._closed:
            return
        self._closed = True
        try:
            self._sink.write(_END.pack(b"TEND", 0, self.frames_written))
        finally:
            self._sink.close()

    def abort(self):
        """Close without the end record: readers deliver every frame, then
        report the stream as truncated."""
        if not self._closed:
            self._closed = True
            self._sink.close()
