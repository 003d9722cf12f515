"""The structural interface every format plugin implements.

A reader has a ``header`` and yields :class:`~tvtools.frames.model.Frame`
objects one at a time (O(one frame) memory); ``read(out=buf)`` fills a
caller's preallocated array instead of allocating. A writer takes a header
at construction and frames through ``write``. Both are context managers.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from .errors import NonFiniteError, TimestampError, UserError
from .model import Frame, FrameMeta, StreamHeader

NONFINITE_POLICIES = ("error", "keep", "zero")


class FrameReader:
    """Base class of format readers.

    Subclasses set ``self.header`` in ``__init__`` and implement
    ``_read(out)`` returning ``(array, FrameMeta)`` or None at the end.
    ``n_frames`` is the frame count where known without reading (files),
    else None (pipes).
    """

    header: StreamHeader
    n_frames: int | None = None
    format_name: str = "?"
    name: str = "input"

    def __init__(self, nonfinite: str = "error", check_times: bool = True):
        """``nonfinite``: what to do with NaN/Inf samples in float frames:
        ``"error"`` (the default: a :class:`NonFiniteError` naming the
        frame), ``"keep"`` them, or replace them by ``"zero"``.
        ``check_times``: refuse exposure windows that end before they start
        or starts that do not increase (per camera id)."""
        if nonfinite not in NONFINITE_POLICIES:
            raise UserError(f"nonfinite policy must be one of {', '.join(NONFINITE_POLICIES)}")
        self.nonfinite = nonfinite
        self.check_times = check_times
        self._last_start: dict[int, float] = {}

    def _check(self, data: np.ndarray, meta: FrameMeta) -> None:
        if data.dtype.kind == "f" and self.nonfinite != "keep":
            finite = np.isfinite(data)
            if not finite.all():
                if self.nonfinite == "zero":
                    data[~finite] = 0
                else:
                    n = int(data.size - np.count_nonzero(finite))
                    raise NonFiniteError(
                        f"{self.name}: frame {meta.index} holds {n} NaN/Inf samples "
                        "(refused; tv-convert --nonfinite zero|keep lets them through)"
                    )
        if self.check_times:
            t0, t1 = meta.t_start, meta.t_end
            if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0:
                raise TimestampError(
                    f"{self.name}: frame {meta.index} has exposure window [{t0!r}, {t1!r}] (end before start)"
                )
            last = self._last_start.get(meta.camera_id)
            if last is not None and not t0 > last:
                raise TimestampError(
                    f"{self.name}: frame {meta.index} (camera {meta.camera_id}) starts at {t0!r} s, "
                    f"not after the previous frame's {last!r} s"
                )
            self._last_start[meta.camera_id] = t0

    def _read(self, out: np.ndarray | None) -> tuple[np.ndarray, FrameMeta] | None:
        raise NotImplementedError

    def read(self, out: np.ndarray | None = None) -> Frame | None:
        """The next frame, or None at the end of the stream. With ``out``
        (an array of the header's shape and type) the samples are written
        into it and the returned frame's ``data`` is ``out``."""
        r = self._read(out)
        if r is None:
            return None
        data, meta = r
        self._check(data, meta)
        return Frame(data, meta)

    def __iter__(self) -> Iterator[Frame]:
        while True:
            f = self.read()
            if f is None:
                return
            yield f

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class FrameWriter:
    """Base class of format writers: ``write(frame)`` then ``close()``."""

    format_name: str = "?"

    def __init__(self, header: StreamHeader):
        self.header = header
        self.frames_written = 0

    def write(self, frame: Frame) -> None:
        self.header.check_frame(frame.data)
        self._write(frame)
        self.frames_written += 1

    def _write(self, frame: Frame) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Finish the output (end record, container index...)."""

    def abort(self) -> None:
        """Close after an error: keep every frame written so far but mark
        the output incomplete where the format can (default: close)."""
        self.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:
            self.abort()
