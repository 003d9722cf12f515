"""The data model every tool shares: stream header, per-frame metadata, frame.

Conventions (used everywhere: API, file formats, docs):

* Arrays are indexed (row, column) or (row, column, channel); a stream of
  frames as (frame, row, column[, channel]).
* Time is in seconds (float64). A frame's exposure window is
  ``[t_start, t_end]``; instantaneous samples have ``t_start == t_end``.
* Intensities are linear in scene radiance unless the header's metadata says
  otherwise (``metadata["transfer"]``, e.g. ``"srgb"`` for decoded video).
  ``black_level`` is the code value of no light and ``white_level`` the code
  value of saturation.
* ``gain`` is the factor the camera (or a tool) applied to the signal; a
  frame's value divided by ``gain`` is comparable across frames.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import FormatError, StreamMismatchError, UserError

DTYPES = ("uint8", "uint16", "float32")
BAYER_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")
LAYOUTS = ("mono", "rgb") + tuple("bayer_" + p.lower() for p in BAYER_PATTERNS)

#: Largest frame (in bytes) any reader will allocate. Headers asking for more
#: are refused before any allocation; override with TVTOOLS_MAX_FRAME_BYTES.
DEFAULT_MAX_FRAME_BYTES = 2 << 30
#: Largest width or height accepted.
MAX_DIMENSION = 65536


def max_frame_bytes() -> int:
    value = os.environ.get("TVTOOLS_MAX_FRAME_BYTES")
    if value:
        try:
            return int(value)
        except ValueError:
            raise UserError(f"TVTOOLS_MAX_FRAME_BYTES={value!r} is not an integer") from None
    return DEFAULT_MAX_FRAME_BYTES


def dtype_max(dtype: str) -> float:
    """Default white level of a sample type: the largest code, 1.0 for float."""
    return {"uint8": 255.0, "uint16": 65535.0, "float32": 1.0}[dtype]


@dataclass
class StreamHeader:
    """What is true of every frame of a stream.

    Parameters
    ----------
    width, height : int
        Frame size in pixels.
    channels : int
        1 (mono or Bayer raw) or 3 (RGB).
    dtype : str
        Sample type: ``"uint8"``, ``"uint16"`` or ``"float32"``.
    layout : str
        ``"mono"``, ``"rgb"`` or ``"bayer_rggb"``/``"bayer_bggr"``/
        ``"bayer_grbg"``/``"bayer_gbrg"`` (pattern of the top-left 2x2 cell).
    fps : float or None
        Nominal frame rate in frames per second (None: unknown/irregular;
        the per-frame exposure windows are authoritative).
    black_level, white_level : float
        Code values of no light and of saturation.
    metadata : dict
        Free-form JSON-compatible mapping (strings, numbers, lists, dicts).
        ``metadata["history"]`` is a list of ``{"tool": ..., "params": ...}``
        entries, one appended by each tool that processed the stream.
    """

    width: int
    height: int
    channels: int = 1
    dtype: str = "uint8"
    layout: str = "mono"
    fps: float | None = None
    black_level: float = 0.0
    white_level: float | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.width = int(self.width)
        self.height = int(self.height)
        self.channels = int(self.channels)
        self.dtype = str(np.dtype(self.dtype)) if self.dtype in DTYPES else str(self.dtype)
        if self.white_level is None and self.dtype in DTYPES:
            self.white_level = dtype_max(self.dtype)
        self.validate()

    # -- checks ---------------------------------------------------------
    def validate(self) -> None:
        """Raise :class:`FormatError` unless the header is self-consistent
        and its frames fit within :func:`max_frame_bytes`."""
        if self.dtype not in DTYPES:
            raise FormatError(f"unsupported sample type {self.dtype!r} (expected one of {', '.join(DTYPES)})")
        if self.layout not in LAYOUTS:
            raise FormatError(f"unsupported layout {self.layout!r} (expected one of {', '.join(LAYOUTS)})")
        if self.channels not in (1, 3):
            raise FormatError(f"unsupported channel count {self.channels} (expected 1 or 3)")
        expected = 3 if self.layout == "rgb" else 1
        if self.channels != expected:
            raise FormatError(f"layout {self.layout} needs {expected} channel(s), header says {self.channels}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not 1 <= v <= MAX_DIMENSION:
                raise FormatError(f"frame {name} {v} is outside 1..{MAX_DIMENSION}")
        if self.is_bayer and (self.width % 2 or self.height % 2):
            raise FormatError(f"Bayer frames need even width and height, got {self.width}x{self.height}")
        limit = max_frame_bytes()
        if self.frame_nbytes > limit:
            raise FormatError(
                f"a {self.width}x{self.height}x{self.channels} {self.dtype} frame needs "
                f"{self.frame_nbytes / 2**30:.1f} GiB, over the {limit / 2**30:.1f} GiB limit "
                "(TVTOOLS_MAX_FRAME_BYTES)"
            )
        if self.fps is not None:
            if not (math.isfinite(self.fps) and self.fps > 0):
                raise FormatError(f"frame rate must be a positive number, got {self.fps!r}")
            self.fps = float(self.fps)
        for name in ("black_level", "white_level"):
            v = getattr(self, name)
            if v is None or not math.isfinite(float(v)):
                raise FormatError(f"{name} must be a finite number, got {v!r}")
            setattr(self, name, float(v))
        if not isinstance(self.metadata, dict):
            raise FormatError("header metadata must be a mapping")

    # -- derived --------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of one frame's array: (H, W) or (H, W, C)."""
        if self.channels == 1:
            return (self.height, self.width)
        return (self.height, self.width, self.channels)

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)

    @property
    def frame_nbytes(self) -> int:
        return self.width * self.height * self.channels * np.dtype(self.dtype).itemsize

    @property
    def is_bayer(self) -> bool:
        return self.layout.startswith("bayer_")

    @property
    def bayer_pattern(self) -> str | None:
        """``"RGGB"`` etc. for Bayer layouts, else None."""
        return self.layout[6:].upper() if self.is_bayer else None

    def empty_frame(self) -> np.ndarray:
        return np.empty(self.shape, dtype=self.np_dtype)

    # -- conversion -----------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "channels": self.channels,
            "dtype": self.dtype,
            "layout": self.layout,
            "fps": self.fps,
            "black_level": self.black_level,
            "white_level": self.white_level,
            "metadata": self.metadata,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StreamHeader:
        if not isinstance(d, dict):
            raise FormatError("stream header is not a mapping")
        known = {f.name for f in dataclasses.fields(cls)}
        missing = {"width", "height"} - d.keys()
        if missing:
            raise FormatError(f"stream header lacks {', '.join(sorted(missing))}")
        try:
            return cls(**{k: v for k, v in d.items() if k in known})
        except (TypeError, ValueError) as exc:
            raise FormatError(f"bad stream header: {exc}") from None

    @classmethod
    def for_array(cls, frame: np.ndarray, layout: str | None = None, **kw: Any) -> StreamHeader:
        """A header describing frames shaped and typed like ``frame``."""
        if frame.ndim == 2:
            channels = 1
        elif frame.ndim == 3 and frame.shape[2] in (1, 3):
            channels = frame.shape[2]
        else:
            raise UserError(f"frames must be (H, W) or (H, W, 1|3) arrays, got shape {frame.shape}")
        dtype = str(frame.dtype)
        if dtype not in DTYPES:
            raise UserError(f"frames of type {dtype} are not supported (use uint8, uint16 or float32)")
        if layout is None:
            layout = "rgb" if channels == 3 else "mono"
        return cls(width=frame.shape[1], height=frame.shape[0], channels=channels, dtype=dtype, layout=layout, **kw)

    def replace(self, **changes: Any) -> StreamHeader:
        """A copy with some fields changed (metadata deep-copied)."""
        d = self.to_dict()
        d["metadata"] = copy.deepcopy(self.metadata)
        d.update(changes)
        if "dtype" in changes and "white_level" not in changes:
            d["white_level"] = None
        return StreamHeader(**d)

    def with_history(self, tool: str, params: dict[str, Any] | None = None, **changes: Any) -> StreamHeader:
        """A copy with ``{"tool": tool, "params": params}`` appended to
        ``metadata["history"]`` (the provenance chain)."""
        h = self.replace(**changes)
        h.metadata.setdefault("history", []).append({"tool": tool, "params": params or {}})
        return h

    def check_frame(self, data: np.ndarray) -> None:
        """Raise :class:`StreamMismatchError` unless ``data`` fits this header."""
        if data.shape != self.shape and not (self.channels == 1 and data.shape == self.shape + (1,)):
            raise StreamMismatchError(f"frame of shape {data.shape} does not match the stream's {self.shape}")
        if data.dtype != self.np_dtype:
            raise StreamMismatchError(f"frame of type {data.dtype} does not match the stream's {self.dtype}")


@dataclass
class FrameMeta:
    """Per-frame metadata.

    ``index`` counts frames from 0 in capture order; ``t_start``/``t_end``
    are the exposure window in seconds; ``gain`` is the applied gain;
    ``camera_id`` tells frames of several cameras apart in one stream;
    ``tags`` holds free JSON-compatible values (``"code"``: a coded
    exposure's code word, ``"exposure"``: ``"short"``/``"long"``,
    ``"t_center"``: a filtered frame's sample time, ...).
    """

    index: int = 0
    t_start: float = 0.0
    t_end: float = 0.0
    gain: float = 1.0
    camera_id: int = 0
    tags: dict[str, Any] = field(default_factory=dict)

    FIELDS = ("index", "t_start", "t_end", "gain", "camera_id", "tags")

    @property
    def exposure(self) -> float:
        """Exposure time t_end - t_start in seconds."""
        return self.t_end - self.t_start

    @property
    def t_mid(self) -> float:
        return 0.5 * (self.t_start + self.t_end)

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "gain": self.gain,
            "camera_id": self.camera_id,
            "tags": self.tags,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FrameMeta:
        try:
            return cls(
                index=int(d.get("index", 0)),
                t_start=float(d.get("t_start", 0.0)),
                t_end=float(d.get("t_end", d.get("t_start", 0.0))),
                gain=float(d.get("gain", 1.0)),
                camera_id=int(d.get("camera_id", 0)),
                tags=dict(d.get("tags") or {}),
            )
        except (TypeError, ValueError) as exc:
            raise FormatError(f"bad frame metadata: {exc}") from None

    def copy(self, **changes: Any) -> FrameMeta:
        m = dataclasses.replace(self, tags=copy.deepcopy(self.tags))
        for k, v in changes.items():
            setattr(m, k, v)
        return m

    @classmethod
    def regular(cls, index: int, fps: float | None, exposure: float | None = None) -> FrameMeta:
        """Metadata of frame ``index`` of a regular stream at ``fps`` whose
        exposure (seconds, default: the whole frame period) starts at
        ``index / fps``. With no rate, the index stands in for the time."""
        # index / fps, not index * (1 / fps): correctly rounded for every index
        t0 = index / fps if fps else float(index)
        exp = (1.0 / fps if fps else 1.0) if exposure is None else exposure
        return cls(index=index, t_start=t0, t_end=t0 + exp)


@dataclass
class Frame:
    """One frame: its samples and its metadata."""

    data: np.ndarray
    meta: FrameMeta = field(default_factory=FrameMeta)

    @property
    def index(self) -> int:
        return self.meta.index
