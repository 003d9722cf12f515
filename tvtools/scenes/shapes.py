"""Anti-aliased shapes in object coordinates (pixels).

The pixel response of every layered scene is an isotropic Gaussian PSF of
standard deviation ``sigma`` pixels (parameter ``psf``, default 0.5 px: the
box of a pixel has a standard deviation of 0.29 px, the rest stands for the
lens). A shape's *coverage* at a pixel is the PSF-weighted fraction of the
PSF footprint inside the shape:

* rectangles (and periodic bars): exact, the Gaussian being separable,
  (Phi((u + a)/s) - Phi((u - a)/s)) (Phi((v + b)/s) - Phi((v - b)/s)),
  at any rotation because the PSF is isotropic;
* polygons (stars, fan blades, puppets): exact, by Owen's T function
  (see :class:`Polygon`);
* discs and rounded rectangles: Phi(-d / sigma) with d the signed distance
  to the outline (exact for a straight edge; for a curvature radius R the
  relative error is O(sigma^2 / R^2)).

Why a Gaussian rather than the pixel box: every moving edge then has a
smooth (C-infinity) intensity profile in time, so Romberg integration of an
exposure converges quickly and flow ground truth is meaningful to sub-pixel
accuracy; and the textures' PSF is an exact per-frequency gain.

Coverage is exactly 0 beyond ``CUTOFF`` sigma outside (the Gaussian tail
there is below 1e-9), so a region farther than ``margin(sigma)`` from a
shape's bounding circle sees only what is behind it.
"""

from __future__ import annotations

import numpy as np

#: Coverage is cut to exactly 0 (and 1) beyond this many sigma from an outline.
CUTOFF = 6.0


def margin(sigma: float) -> float:
    """Pixels beyond a shape's outline where its coverage is exactly 0."""
    return CUTOFF * sigma + 1.0


def edge(d, sigma):
    """Coverage of the half-plane at signed distance ``d`` (negative inside)."""
    from scipy.special import ndtr  # lazily: scipy.special costs 0.15 s to import (tv-capture --list-scenes)

    z = -np.asarray(d, float) / sigma
    out = (z >= CUTOFF).astype(float)
    ramp = np.abs(z) < CUTOFF  # only there is the normal CDF worth evaluating
    out[ramp] = ndtr(z[ramp])
    return out


def _band(u, a, sigma):
    """Coverage of the slab |u| <= a (exact for the Gaussian PSF)."""
    u = np.asarray(u, float)
    return np.clip(edge(u - a, sigma) + edge(-u - a, sigma) - 1.0, 0.0, 1.0)


class Shape:
    """Base: ``coverage(u, v, sigma)`` in [0, 1] and ``inside(u, v)`` (bool), elementwise."""

    #: Bounding radius about the object origin (inf: unbounded).
    radius: float = np.inf

    def coverage(self, u, v, sigma):
        return edge(self.sdf(u, v), sigma)

    def inside(self, u, v):
        return self.sdf(u, v) <= 0

    def sdf(self, u, v):
        raise NotImplementedError


class Rect(Shape):
    """Axis-aligned rectangle |u| <= a, |v| <= b (half sizes in pixels), centred on the origin."""

    def __init__(self, a: float, b: float):
        self.a, self.b = float(a), float(b)
        self.radius = float(np.hypot(a, b))

    def coverage(self, u, v, sigma):
        return _band(u, self.a, sigma) * _band(v, self.b, sigma)

    def inside(self, u, v):
        return (np.abs(u) <= self.a) & (np.abs(v) <= self.b)

    def sdf(self, u, v):
        qx, qy = np.abs(u) - self.a, np.abs(v) - self.b
        return np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)


class RoundRect(Shape):
    """Rectangle of half sizes (a, b) with corners rounded to radius r."""

    def __init__(self, a: float, b: float, r: float):
        self.a, self.b, self.r = float(a), float(b), float(r)
        self.radius = float(np.hypot(a, b))

    def sdf(self, u, v):
        qx, qy = np.abs(u) - self.a + self.r, np.abs(v) - self.b + self.r
        return np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0) - self.r


class Disc(Shape):
    """Disc of radius r about the origin."""

    def __init__(self, r: float):
        self.r = float(r)
        self.radius = self.r

    def sdf(self, u, v):
        return np.hypot(u, v) - self.r


class Polygon(Shape):
    """Simple polygon given by its vertices (n, 2) in object coordinates.

    Coverage is the exact Gaussian measure of the polygon: the winding
    indicator corrected, within ``TAIL`` sigma of each edge, by Owen's T
    function (the Gaussian measure of the wedge between an edge's line and
    the rays to its end points), so it is smooth in the pixel position even
    at sharp corners (which a distance-based ramp is not).
    """

    #: Beyond this many sigma from an edge its Owen's T correction is below 1e-17.
    TAIL = 8.5

    def __init__(self, vertices):
        self.vertices = np.asarray(vertices, float)
        self.radius = float(np.hypot(self.vertices[:, 0], self.vertices[:, 1]).max())
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        self.orient = 1.0 if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0 else -1.0

    def _edges(self):
        v = self.vertices
        return zip(v, np.roll(v, -1, axis=0), strict=True)

    def inside(self, u, v):
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        odd = np.zeros(u.shape, bool)
        for (x1, y1), (x2, y2) in self._edges():
            if y1 == y2:
                continue
            crosses = (y1 > v) != (y2 > v)
            xc = x1 + (v - y1) * ((x2 - x1) / (y2 - y1))
            odd ^= crosses & (u < xc)
        return odd

    def coverage(self, u, v, sigma):
        from scipy.special import owens_t

        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        shape = u.shape
        u, v = u.ravel(), v.ravel()
        cov = self.inside(u, v).astype(float)
        reach2 = (self.TAIL * sigma) ** 2
        for (x1, y1), (x2, y2) in self._edges():
            ex, ey = x2 - x1, y2 - y1
            length = np.hypot(ex, ey)
            if length == 0:
                continue
            dx, dy = ex / length, ey / length
            reach = np.sqrt(reach2)
            # cheap superset of the points within reach of the segment: a rectangle around it
            along = (u - x1) * dx + (v - y1) * dy
            across = (v - y1) * dx - (u - x1) * dy
            near = np.flatnonzero((np.abs(across) < reach) & (along > -reach) & (along < length + reach))
            if near.size == 0:
                continue
            qx, qy = x1 - u[near], y1 - v[near]  # P1 - p
            s1 = (qx * dx + qy * dy) / sigma
            s2 = s1 + length / sigma
            hs = (dx * qy - dy * qx) / sigma  # signed distance from p to the edge's line
            h = np.maximum(np.abs(hs), 1e-300)
            corr = np.sign(hs) * (owens_t(h, s2 / h) - owens_t(h, s1 / h))
            cov[near] += self.orient * corr
        return np.clip(cov, 0.0, 1.0).reshape(shape)

    def sdf(self, u, v):
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        vx, vy = self.vertices[:, 0], self.vertices[:, 1]
        d2 = (u - vx[0]) ** 2 + (v - vy[0]) ** 2
        for (x1, y1), (x2, y2) in self._edges():
            ex, ey = x2 - x1, y2 - y1
            wx, wy = u - x1, v - y1
            s = np.clip((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
            d2 = np.minimum(d2, (wx - ex * s) ** 2 + (wy - ey * s) ** 2)
        d = np.sqrt(d2)
        return np.where(self.inside(u, v), -d, d)


def _fold(u, v, n, offset=0.0):
    """Rotate each point into the sector of width 2 pi / n centred on angle ``offset``: (u', v')."""
    sector = 2.0 * np.pi / n
    ang = np.arctan2(v, u) - offset
    k = np.round(ang / sector)
    a = ang - k * sector
    r = np.hypot(u, v)
    return r * np.cos(a), r * np.sin(a)


class Star(Polygon):
    """Regular star with ``points`` tips at radius ``outer`` and notches at radius ``inner``, a tip on +u."""

    def __init__(self, points: int, outer: float, inner: float):
        self.n, self.outer, self.inner = int(points), float(outer), float(inner)
        k = np.arange(2 * self.n)
        rad = np.where(k % 2 == 0, self.outer, self.inner)
        ang = np.pi * k / self.n
        super().__init__(np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1))
        half = np.pi / self.n
        self._tip = np.array([self.outer, 0.0])
        self._notch = self.inner * np.array([np.cos(half), np.sin(half)])

    def inside(self, u, v):
        # fold into the half sector [0, pi / n], where the star is the triangle (0, tip, notch)
        fu, fv = _fold(u, v, self.n)
        fv = np.abs(fv)
        ex, ey = self._notch - self._tip
        return ex * fv - ey * (fu - self._tip[0]) >= 0


class Radial(Shape):
    """``n`` copies of ``blade`` (drawn along +u) evenly spaced in angle, by folding the angle."""

    def __init__(self, n: int, blade: Shape):
        self.n, self.blade = int(n), blade
        self.radius = blade.radius

    def coverage(self, u, v, sigma):
        fu, fv = _fold(u, v, self.n)
        return self.blade.coverage(fu, fv, sigma)

    def inside(self, u, v):
        fu, fv = _fold(u, v, self.n)
        return self.blade.inside(fu, fv)

    def sdf(self, u, v):
        fu, fv = _fold(u, v, self.n)
        return self.blade.sdf(fu, fv)


class Shifted(Shape):
    """``shape`` moved by (du, dv) in object coordinates."""

    def __init__(self, shape: Shape, du: float, dv: float = 0.0):
        self.shape, self.du, self.dv = shape, float(du), float(dv)
        self.radius = shape.radius + float(np.hypot(du, dv))

    def coverage(self, u, v, sigma):
        return self.shape.coverage(np.asarray(u) - self.du, np.asarray(v) - self.dv, sigma)

    def inside(self, u, v):
        return self.shape.inside(np.asarray(u) - self.du, np.asarray(v) - self.dv)

    def sdf(self, u, v):
        return self.shape.sdf(np.asarray(u) - self.du, np.asarray(v) - self.dv)


class Union(Shape):
    """Union of shapes; coverage 1 - prod(1 - c_i) (exact where they do not overlap)."""

    def __init__(self, *shapes: Shape):
        self.shapes = shapes
        self.radius = max(s.radius for s in shapes)

    def coverage(self, u, v, sigma):
        keep = 1.0
        for s in self.shapes:
            keep = keep * (1.0 - s.coverage(u, v, sigma))
        return 1.0 - keep

    def inside(self, u, v):
        out = False
        for s in self.shapes:
            out = out | s.inside(u, v)
        return out

    def sdf(self, u, v):
        return np.minimum.reduce([s.sdf(u, v) for s in self.shapes])


class Bars(Shape):
    """Infinite vertical bars |u - k period| <= half_width for every integer k (exact coverage)."""

    radius = np.inf

    def __init__(self, period: float, half_width: float):
        self.period, self.half = float(period), float(half_width)

    def _local(self, u):
        p = self.period
        return np.mod(np.asarray(u, float) + 0.5 * p, p) - 0.5 * p

    def coverage(self, u, v, sigma):
        return _band(self._local(u), self.half, sigma) * np.ones_like(np.asarray(v, float))

    def inside(self, u, v):
        return (np.abs(self._local(u)) <= self.half) & np.ones(np.shape(v), bool)

    def sdf(self, u, v):
        return np.abs(self._local(u)) - self.half + 0.0 * np.asarray(v, float)
