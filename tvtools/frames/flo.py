"""Middlebury ``.flo`` optical-flow fields (a plain API, not a frame stream).

Layout, all little-endian (``docs/FORMAT.md``)::

    bytes 0-3    float32 202021.25, i.e. the ASCII bytes "PIEH" (the magic)
    bytes 4-7    int32 width W
    bytes 8-11   int32 height H
    bytes 12-    W*H*2 float32: (u, v) of each pixel, row-major, interleaved
                 (u0 v0 u1 v1 ...); file size exactly 12 + 8*W*H

``u`` (dx) and ``v`` (dy) are in pixels: pixel (x, y) of the first frame
moves to (x + u, y + v) in the second. Unknown flow (occlusions) is stored
as a huge value (1e9 or more; the Middlebury ground truth uses 1.666e9):
:func:`unknown_mask` finds it.
"""

from __future__ import annotations

import os
import struct
import sys

import numpy as np

from .errors import FormatError, TruncatedError, UserError
from .model import MAX_DIMENSION, max_frame_bytes

MAGIC = b"PIEH"  # float32 202021.25, little-endian
MAGIC_FLOAT = 202021.25
#: Middlebury's threshold: |u| or |v| above it means "unknown flow".
UNKNOWN_THRESHOLD = 1e9
_HEAD = struct.Struct("<4sii")
_LITTLE = sys.byteorder == "little"


def read_flo(path) -> np.ndarray:
    """Read a ``.flo`` file.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    ndarray, shape (H, W, 2), float32
        ``[..., 0]`` is dx (u) and ``[..., 1]`` dy (v), in pixels; unknown
        flow is returned as stored (see :func:`unknown_mask`).

    Raises
    ------
    FormatError
        Bad magic, a size outside 1..65536 or over the frame-size limit
        (``TVTOOLS_MAX_FRAME_BYTES``, checked before allocating), data after
        the field; :class:`TruncatedError` for a short file.
    """
    name = os.fspath(path)
    try:
        f = open(name, "rb")
    except FileNotFoundError:
        raise UserError(f"{name}: no such file") from None
    except OSError as exc:
        raise UserError(f"{name}: cannot open ({exc.strerror})") from None
    with f:
        head = f.read(_HEAD.size)
        if len(head) < _HEAD.size:
            if head and not MAGIC.startswith(head[:4]):
                raise FormatError(f"{name}: not a Middlebury .flo file (bad magic {head[:4]!r})")
            raise TruncatedError(f"{name}: {len(head)} bytes: too short for a .flo header (12 bytes)")
        magic, w, h = _HEAD.unpack(head)
        if magic != MAGIC:
            raise FormatError(f"{name}: not a Middlebury .flo file (bad magic {magic!r}, expected {MAGIC!r})")
        if not (1 <= w <= MAX_DIMENSION and 1 <= h <= MAX_DIMENSION):
            raise FormatError(f"{name}: flow field size {w}x{h} is outside 1..{MAX_DIMENSION}")
        nbytes = 8 * w * h
        limit = max_frame_bytes()
        if nbytes > limit:
            raise FormatError(
                f"{name}: a {w}x{h} flow field needs {nbytes / 2**30:.1f} GiB, over the "
                f"{limit / 2**30:.1f} GiB limit (TVTOOLS_MAX_FRAME_BYTES)"
            )
        # Compare with the file's length before allocating: a corrupt header
        # must not make us allocate a huge buffer for a small file.
        size = os.fstat(f.fileno()).st_size
        if size < _HEAD.size + nbytes:
            raise TruncatedError(
                f"{name}: truncated: {size} bytes, a {w}x{h} flow field needs {_HEAD.size + nbytes}"
            )
        if size > _HEAD.size + nbytes:
            raise FormatError(f"{name}: {size - _HEAD.size - nbytes} bytes after the {w}x{h} flow field")
        flow = np.empty((h, w, 2), dtype=np.float32)
        got = f.readinto(memoryview(flow).cast("B"))
        if got != nbytes:  # the file shrank under us
            raise TruncatedError(f"{name}: truncated: read {got} of {nbytes} flow bytes")
    if not _LITTLE:  # pragma: no cover - big-endian hosts
        flow.byteswap(inplace=True)
    return flow


def write_flo(path, flow) -> None:
    """Write a flow field as a ``.flo`` file.

    Parameters
    ----------
    path : str or path-like
    flow : array_like, shape (H, W, 2)
        (dx, dy) in pixels; stored as little-endian float32 (unknown flow
        should be a value above 1e9, as Middlebury's 1.666e9).
    """
    a = np.asarray(flow)
    if a.ndim != 3 or a.shape[2] != 2:
        raise UserError(f"a flow field must be an (H, W, 2) array, got shape {a.shape}")
    h, w = a.shape[:2]
    if not (1 <= w <= MAX_DIMENSION and 1 <= h <= MAX_DIMENSION):
        raise UserError(f"flow field size {w}x{h} is outside 1..{MAX_DIMENSION}")
    if a.dtype.kind not in "fiu":
        raise UserError(f"a flow field must be numeric, got {a.dtype}")
    data = np.ascontiguousarray(a, dtype="<f4")
    with open(os.fspath(path), "wb") as f:
        f.write(_HEAD.pack(MAGIC, w, h))
        f.write(memoryview(data).cast("B"))


def unknown_mask(flow, threshold: float = UNKNOWN_THRESHOLD) -> np.ndarray:
    """Where the flow is unknown: ``|dx| > threshold`` or ``|dy| >
    threshold`` (Middlebury's convention, 1e9) or either is NaN/Inf.

    Returns
    -------
    ndarray, shape (H, W), bool
    """
    a = np.asarray(flow)
    with np.errstate(invalid="ignore"):
        big = (np.abs(a) > threshold) | ~np.isfinite(a)
    return big[..., 0] | big[..., 1]
