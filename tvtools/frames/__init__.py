"""The common frame format: data model and every reader and writer.

>>> from tvtools.frames import open_reader, open_writer
>>> with open_reader("clip.y4m") as r, open_writer("clip.tvf", r.header) as w:  # doctest: +SKIP
...     for frame in r:
...         w.write(frame)

Nothing here knows any algorithm. Format plugins are imported on first use.
"""

from .base import FrameReader, FrameWriter
from .errors import (
    FormatError,
    MissingDependencyError,
    NonFiniteError,
    StreamMismatchError,
    TimestampError,
    TruncatedError,
    UserError,
)
from .model import BAYER_PATTERNS, DTYPES, LAYOUTS, Frame, FrameMeta, StreamHeader
from .registry import FORMATS, open_reader, open_writer

__all__ = [
    "BAYER_PATTERNS",
    "DTYPES",
    "FORMATS",
    "FormatError",
    "Frame",
    "FrameMeta",
    "FrameReader",
    "FrameWriter",
    "LAYOUTS",
    "MissingDependencyError",
    "NonFiniteError",
    "StreamHeader",
    "StreamMismatchError",
    "TimestampError",
    "TruncatedError",
    "UserError",
    "open_reader",
    "open_writer",
    "read_all",
]


def read_all(source="-", format=None, **options):
    """Read a whole input into memory: ``(header, frames, metas)`` with
    ``frames`` of shape (T, H, W[, C]). For tests and small clips; tools
    stream instead."""
    import numpy as np

    with open_reader(source, format=format, **options) as r:
        datas, metas = [], []
        for f in r:
            datas.append(f.data)
            metas.append(f.meta)
        header = r.header
    arr = np.stack(datas) if datas else np.empty((0,) + header.shape, header.np_dtype)
    return header, arr, metas
