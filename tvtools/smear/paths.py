"""Pixel loci between frames (paper 003, Sec. 3): L_i(x, y, t), linear or a spline through neighbouring frames.

Every half of the virtual shutter is one cubic Hermite segment in the
segment parameter u (u = 0: the frame's time t_i; u = 1: the neighbour's
time, t_{i+1} for the forward half, t_{i-1} for the backward half)::

    L(u) = h00(u) P0 + h10(u) m0 + h01(u) P1 + h11(u) m1

with P0 the pixel, P1 its position in the neighbour. ``linear``: m0 = m1 =
P1 - P0 (a straight line at constant speed). ``spline``: Catmull-Rom
(cardinal) tangents through the neighbours on both sides,
m0 = (P1 - P-1) dt / (dt + dt_other) and m1 = (P2 - P0) dt / (dt + dt_far),
P-1 the pixel's position in the frame on the other side and P2 its position
two frames away (the neighbour's own motion chained at P1); where P2 is
unknown the parabola through P-1, P0, P1 gives m1 = (3 P1 - 4 P0 + P-1) / 2
(Catmull-Rom reproduces parabolas, so both agree on quadratic motion).
Positions (x, y) in pixels.
"""

from __future__ import annotations

import numpy as np

PATHS = ("linear", "spline")


def tangents(p0, p1, pm1=None, p2=None, *, mode: str = "linear", dt: float = 1.0, dt_other: float = 1.0,
             dt_far: float = 1.0):
    """Hermite tangents (m0, m1) of the segment p0 -> p1, arrays (n, 2) in px per segment.

    ``pm1``: position on the other side of p0 (or None / NaN rows: unknown); ``p2``: beyond p1.
    """
    p0 = np.asarray(p0, np.float64)
    p1 = np.asarray(p1, np.float64)
    lin = p1 - p0
    if mode == "linear" or pm1 is None:
        return lin, lin.copy()
    if mode != "spline":
        raise ValueError(f"unknown path {mode!r} (linear or spline)")
    pm1 = np.asarray(pm1, np.float64)
    have_m1 = np.isfinite(pm1).all(axis=-1, keepdims=True)
    m0 = np.where(have_m1, (p1 - pm1) * (dt / (dt + dt_other)), lin)
    quad = 0.5 * (3 * p1 - 4 * p0 + pm1)
    m1 = np.where(have_m1, quad, lin)
    if p2 is not None:
        p2 = np.asarray(p2, np.float64)
        have_p2 = np.isfinite(p2).all(axis=-1, keepdims=True)
        m1 = np.where(have_p2, (p2 - p0) * (dt / (dt + dt_far)), m1)
    return m0, m1


def hermite(p0, p1, m0, m1, u):
    """Positions on the segments at parameters ``u`` (broadcast: (n, 2) points, u (n, 1) or (n, k, 1))."""
    u = np.asarray(u, np.float64)
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1)


__all__ = ["PATHS", "hermite", "tangents"]
