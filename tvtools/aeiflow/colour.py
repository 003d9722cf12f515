"""The Middlebury colour coding of flow fields, with sparse arrows.

The colour wheel of Baker et al. (the ``colorcode.cpp`` of the Middlebury
flow page): 55 hues in six ramps, red-yellow (15), yellow-green (6),
green-cyan (4), cyan-blue (11), blue-magenta (13), magenta-red (6); the
direction of (dx, dy) picks the hue (a = atan2(-dy, -dx) / pi mapped onto
the wheel: motion to the right is red, down (dy > 0) orange-yellow, left
cyan, up blue-violet), the magnitude over ``max_flow`` the
saturation (0: white; 1: the full hue; beyond: darkened by 0.75).
"""

from __future__ import annotations

import numpy as np

RAMPS = (("RY", 15), ("YG", 6), ("GC", 4), ("CB", 11), ("BM", 13), ("MR", 6))


def colour_wheel() -> np.ndarray:
    """(55, 3) float array of the wheel's colours, 0..255."""
    ry, yg, gc, cb, bm, mr = (n for _, n in RAMPS)
    wheel = np.zeros((ry + yg + gc + cb + bm + mr, 3))
    col = 0
    wheel[col:col + ry, 0] = 255
    wheel[col:col + ry, 1] = np.floor(255 * np.arange(ry) / ry)
    col += ry
    wheel[col:col + yg, 0] = 255 - np.floor(255 * np.arange(yg) / yg)
    wheel[col:col + yg, 1] = 255
    col += yg
    wheel[col:col + gc, 1] = 255
    wheel[col:col + gc, 2] = np.floor(255 * np.arange(gc) / gc)
    col += gc
    wheel[col:col + cb, 1] = 255 - np.floor(255 * np.arange(cb) / cb)
    wheel[col:col + cb, 2] = 255
    col += cb
    wheel[col:col + bm, 2] = 255
    wheel[col:col + bm, 0] = np.floor(255 * np.arange(bm) / bm)
    col += bm
    wheel[col:col + mr, 2] = 255 - np.floor(255 * np.arange(mr) / mr)
    wheel[col:col + mr, 0] = 255
    return wheel


def flow_to_colour(flow: np.ndarray, max_flow: float | None = None) -> np.ndarray:
    """Colour-code a flow field.

    Parameters
    ----------
    flow : ndarray (H, W, 2)
        (dx, dy) in pixels; non-finite or unknown (> 1e9) entries are shown black.
    max_flow : float or None
        Magnitude shown fully saturated; default the largest known magnitude.

    Returns
    -------
    ndarray (H, W, 3) uint8, RGB.
    """
    f = np.asarray(flow, np.float64)
    u, v = f[..., 0].copy(), f[..., 1].copy()
    bad = ~np.isfinite(u) | ~np.isfinite(v) | (np.abs(u) > 1e9) | (np.abs(v) > 1e9)
    u[bad] = 0
    v[bad] = 0
    rad = np.hypot(u, v)
    if max_flow is None:
        max_flow = float(rad.max()) if rad.size else 0.0
    scale = max_flow if max_flow > 0 else 1.0
    u, v, rad = u / scale, v / scale, rad / scale
    wheel = colour_wheel()
    n = wheel.shape[0]
    a = np.arctan2(-v, -u) / np.pi
    fk = (a + 1) / 2 * (n - 1)
    k0 = np.floor(fk).astype(int)
    k1 = (k0 + 1) % n
    frac = fk - k0
    out = np.zeros(f.shape[:2] + (3,), np.uint8)
    for i in range(3):
        col = ((1 - frac) * wheel[k0, i] + frac * wheel[k1, i]) / 255
        inside = rad <= 1
        col = np.where(inside, 1 - rad * (1 - col), col * 0.75)
        out[..., i] = np.floor(255 * col).astype(np.uint8)
    out[bad] = 0
    return out


def _line(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, colour) -> None:
    """Draw a 1-px line by sampling it densely (clipped to the image)."""
    h, w = img.shape[:2]
    n = int(max(abs(x1 - x0), abs(y1 - y0)) * 2) + 2
    t = np.linspace(0, 1, n)
    xs = np.rint(x0 + t * (x1 - x0)).astype(int)
    ys = np.rint(y0 + t * (y1 - y0)).astype(int)
    ok = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    img[ys[ok], xs[ok]] = colour


def draw_arrows(img: np.ndarray, flow: np.ndarray, spacing: int = 16, scale: float | None = None,
                colour=(0, 0, 0)) -> np.ndarray:
    """Sparse arrows of ``flow`` every ``spacing`` px on a copy of ``img``
    (H, W, 3) uint8; arrows are the flow times ``scale`` (default: so that
    the longest spans 0.9 ``spacing``), with two head strokes."""
    out = img.copy()
    f = np.nan_to_num(np.asarray(flow, np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    f[np.abs(f) > 1e9] = 0
    h, w = f.shape[:2]
    if spacing <= 0:
        return out
    ys = np.arange(spacing // 2, h, spacing)
    xs = np.arange(spacing // 2, w, spacing)
    if scale is None:
        m = float(np.hypot(f[..., 0], f[..., 1])[np.ix_(ys, xs)].max()) if ys.size and xs.size else 0.0
        scale = 0.9 * spacing / m if m > 0 else 1.0
    for y in ys:
        for x in xs:
            dx, dy = f[y, x] * scale
            if dx * dx + dy * dy < 1.0:
                out[y, x] = colour
                continue
            x1, y1 = x + dx, y + dy
            _line(out, x, y, x1, y1, colour)
            ang = np.arctan2(dy, dx)
            head = max(2.0, 0.3 * np.hypot(dx, dy))
            for da in (2.6, -2.6):
                _line(out, x1, y1, x1 + head * np.cos(ang + da), y1 + head * np.sin(ang + da), colour)
    return out


def flow_image(flow: np.ndarray, max_flow: float | None = None, arrows: int = 16) -> np.ndarray:
    """Colour-coded flow with sparse arrows every ``arrows`` px (0: none); (H, W, 3) uint8."""
    img = flow_to_colour(flow, max_flow)
    return draw_arrows(img, flow, arrows) if arrows else img
