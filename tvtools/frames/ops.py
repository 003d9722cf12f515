"""Display helpers on single frames (used by ``tv-convert``).

All operate on one frame array and return a new array; none changes the
samples' meaning silently: each has a counterpart header change, applied by
:func:`header_after`. Arithmetic is done in float64 on linear values, so
the order black level -> demosaic -> scale -> gamma -> quantise is exact up
to the final rounding.
"""

from __future__ import annotations

import re

import numpy as np

from .errors import UserError
from .model import dtype_max

_GEOMETRY = re.compile(r"^(\d+)x(\d+)(?:\+(\d+)\+(\d+))?$")


def parse_crop(spec: str) -> tuple[int, int, int, int]:
    """``"WxH+X+Y"`` (or ``"WxH"``, at the origin) -> (x, y, w, h) in pixels."""
    m = _GEOMETRY.match(spec.strip())
    if not m:
        raise UserError(f"crop {spec!r} is not WIDTHxHEIGHT+X+Y")
    w, h = int(m[1]), int(m[2])
    x, y = int(m[3] or 0), int(m[4] or 0)
    if w < 1 or h < 1:
        raise UserError(f"crop {spec!r} is empty")
    return x, y, w, h


def crop_layout(layout: str, x: int, y: int) -> str:
    """The Bayer layout of a crop starting at column ``x``, row ``y``: an odd
    offset moves a different colour to the top-left corner."""
    if not layout.startswith("bayer_"):
        return layout
    p = layout[6:]
    rows = [p[0:2], p[2:4]]
    if y % 2:
        rows = rows[::-1]
    if x % 2:
        rows = [r[::-1] for r in rows]
    return "bayer_" + "".join(rows)


def bayer_masks(pattern: str, shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """Boolean masks of the R, G and B sites of a Bayer ``pattern`` (e.g.
    ``"RGGB"``: R at (0, 0), G at (0, 1) and (1, 0), B at (1, 1))."""
    h, w = shape
    masks = {c: np.zeros((h, w), bool) for c in "RGB"}
    for k, c in enumerate(pattern.upper()):
        masks[c][k // 2 :: 2, k % 2 :: 2] = True
    return masks


def demosaic_bilinear(raw: np.ndarray, pattern: str) -> np.ndarray:
    """Bilinear demosaic of a Bayer frame (H, W) -> float64 (H, W, 3) RGB.

    Each missing sample is the mean of its nearest same-colour neighbours
    (normalised convolution with scipy.ndimage, mirror boundaries), measured
    samples are kept as they are.
    """
    from scipy.ndimage import convolve

    raw = np.asarray(raw, dtype=np.float64)
    k_g = np.array([[0, 1, 0], [1, 4, 1], [0, 1, 0]], float) / 4.0
    k_rb = np.array([[1, 2, 1], [2, 4, 2], [1, 2, 1]], float) / 4.0
    out = np.empty(raw.shape + (3,))
    for ch, (c, m) in enumerate(bayer_masks(pattern, raw.shape).items()):
        k = k_g if c == "G" else k_rb
        num = convolve(raw * m, k, mode="mirror")
        den = convolve(m.astype(float), k, mode="mirror")
        out[..., ch] = np.where(m, raw, num / den)
    return out


def to_unit(frame: np.ndarray, black: float, white: float) -> np.ndarray:
    """Code values -> float64 in units of the signal range: black -> 0,
    white -> 1 (values outside stay outside; clip later if wanted)."""
    span = white - black
    if span <= 0:
        raise UserError(f"white level {white} is not above black level {black}")
    return (np.asarray(frame, dtype=np.float64) - black) / span


def apply_gamma(unit: np.ndarray, gamma: str | float) -> np.ndarray:
    """Encode linear [0, 1] values for display: ``"srgb"`` (IEC 61966-2-1)
    or a power 1/gamma. Negative values are clipped to 0 first."""
    u = np.clip(unit, 0.0, None)
    if isinstance(gamma, str) and gamma.lower() == "srgb":
        return np.where(u <= 0.0031308, 12.92 * u, 1.055 * np.power(u, 1 / 2.4) - 0.055)
    g = float(gamma)
    if not g > 0:
        raise UserError(f"gamma must be positive, got {gamma}")
    return np.power(u, 1.0 / g)


def quantise(unit: np.ndarray, dtype: str) -> tuple[np.ndarray, int]:
    """Unit-range float -> ``dtype`` (0..max for integers, unchanged for
    float32), rounding to nearest and clipping. Returns the array and the
    number of clipped samples."""
    if dtype == "float32":
        return unit.astype(np.float32), 0
    top = dtype_max(dtype)
    scaled = np.rint(unit * top)
    clipped = int(np.count_nonzero((scaled < 0) | (scaled > top)))
    return np.clip(scaled, 0, top).astype(dtype), clipped


def parse_range(spec: str) -> tuple[int, int | None, int]:
    """``"START:STOP[:STEP]"`` (Python slice of frame positions; STOP
    exclusive, either may be empty) or ``"N"`` (frame N only)."""
    try:
        if ":" not in spec:
            n = int(spec)
            return n, n + 1, 1
        parts = spec.split(":")
        if len(parts) > 3:
            raise ValueError
        start = int(parts[0]) if parts[0] else 0
        stop = int(parts[1]) if len(parts) > 1 and parts[1] else None
        step = int(parts[2]) if len(parts) > 2 and parts[2] else 1
    except ValueError:
        raise UserError(f"frame range {spec!r} is not START:STOP[:STEP]") from None
    if start < 0 or (stop is not None and stop < start) or step < 1:
        raise UserError(f"frame range {spec!r} must have 0 <= START <= STOP and STEP >= 1")
    return start, stop, step

