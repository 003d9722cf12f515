"""From motion paths to displacement fields, and frame interpolation (Eq. 9).

The unknowns live in the long exposure's frame: B-pixel x sees, in the
long exposure's normalised time u in [0, 1], the object visible in I1 for
u < s(x) (it was at x - (tau1 + u) w1(x) in I1) and the object visible in
I2 for u > s(x) (it will be at x + (tau2 + 1 - u) w2(x) in I2). The short
exposures are taken as instants at normalised times -tau1 and 1 + tau2, so
I1 and I2 are T = 1 + tau1 + tau2 apart.

Morphing (Sect. IV-C: "we morph the motion curves according to the
estimated motion and occlusion parameters"): the I1 pixel y is where the
object seen by B-pixel x at u = 0 was, y = x - tau1 w1(x); its forward
displacement is T w1(x). Where s(x) is small the I1 part of x's path is
short and w1(x) is poorly seen by the data (at s = 0 not at all: the object
at x in I1 is then the one B sees there from u = 0 on, the I2 object), so
T w2(x) is used instead where s(x) < s0 and w2 maps I1 onto I2 better than
w1 and consistently (mean |I1(y) - I2(y + T w2)| over 3x3 below the match
level): a covered pixel, which neither hypothesis maps onto I2, keeps w1.
The backward field is the mirror image (s > 1 - s0, w1 instead of w2).
"""

from __future__ import annotations

import numpy as np


def sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear look-up of (H, W[, C]) ``img`` at positions (x, y) (index
    units, x = column), clamped to the border; float32."""
    h, w = img.shape[:2]
    xc = np.clip(x, 0, w - 1)
    yc = np.clip(y, 0, h - 1)
    x0 = np.minimum(np.floor(xc).astype(np.intp), max(w - 2, 0))
    y0 = np.minimum(np.floor(yc).astype(np.intp), max(h - 2, 0))
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    fx = (xc - x0).astype(np.float32)
    fy = (yc - y0).astype(np.float32)
    if img.ndim == 3:
        fx = fx[..., None]
        fy = fy[..., None]
    a = img.astype(np.float32, copy=False)
    return ((1 - fx) * (1 - fy) * a[y0, x0] + fx * (1 - fy) * a[y0, x1]
            + (1 - fx) * fy * a[y1, x0] + fx * fy * a[y1, x1])


def _grid(shape):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return xx.astype(np.float32), yy.astype(np.float32)


def _box3(a: np.ndarray) -> np.ndarray:
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    return sum(p[i:i + h, j:j + w] for i in range(3) for j in range(3)) / 9.0


def _source(field: np.ndarray, shift: float, sign: float, xx, yy, iterations: int = 3):
    """Resample ``field`` (H, W, 2) at x with x = y + sign * shift * field(x)
    (fixed point from x = y): the B pixel whose path passes y at the gap's end."""
    if shift == 0:
        return field
    f = field
    for _ in range(iterations):
        f = sample(field, xx + sign * shift * f[..., 0], yy + sign * shift * f[..., 1])
    return f


def morph_fields(i1: np.ndarray, i2: np.ndarray, w1: np.ndarray, w2: np.ndarray, s: np.ndarray, tau1: float = 0.0,
          tau2: float = 0.0, s0: float = 0.5, match: float | None = None):
    """Forward (I1 -> I2, on I1's grid) and backward (I2 -> I1, on I2's grid)
    displacement fields, (H, W, 2) (dx, dy) px each.

    Parameters
    ----------
    i1, i2 : ndarray (H, W)
        The short exposures (normalised intensities).
    w1, w2 : ndarray (H, W, 2)
        The linear paths (px per long exposure), B's grid.
    s : ndarray (H, W)
        Occlusion time in [0, 1].
    tau1, tau2 : float
        Gaps in units of the long exposure.
    s0 : float
        Below this s (above 1 - s0 for the backward field) w2 (w1) may
        replace w1 (w2), see the module docstring.
    match : float or None
        Largest mean |I1 - I2(warped)| (3x3 mean) that counts as a
        consistent match; None: 2.5 times the median of the better
        hypothesis' residual, at least 0.02.
    """
    t_total = 1.0 + tau1 + tau2
    xx, yy = _grid(s.shape)
    fw1 = _source(w1, tau1, 1.0, xx, yy)
    fw2 = _source(w2, tau1, 1.0, xx, yy)
    s_f = sample(s, xx + tau1 * fw1[..., 0], yy + tau1 * fw1[..., 1]) if tau1 else s
    bw2 = _source(w2, tau2, -1.0, xx, yy)
    bw1 = _source(w1, tau2, -1.0, xx, yy)
    s_b = sample(s, xx - tau2 * bw2[..., 0], yy - tau2 * bw2[..., 1]) if tau2 else s

    def residual(src, dst, d):
        return _box3(np.abs(src - sample(dst, xx + d[..., 0], yy + d[..., 1])))

    c1 = residual(i1, i2, t_total * fw1)
    c2 = residual(i1, i2, t_total * fw2)
    b2 = residual(i2, i1, -t_total * bw2)
    b1 = residual(i2, i1, -t_total * bw1)
    if match is None:
        m_f = max(2.5 * float(np.median(np.minimum(c1, c2))), 0.02)
        m_b = max(2.5 * float(np.median(np.minimum(b1, b2))), 0.02)
    else:
        m_f = m_b = float(match)
    use2 = (s_f < s0) & (c2 < np.minimum(c1, m_f))
    use1 = (s_b > 1.0 - s0) & (b1 < np.minimum(b2, m_b))
    forward = t_total * np.where(use2[..., None], fw2, fw1)
    backward = -t_total * np.where(use1[..., None], bw1, bw2)
    return forward.astype(np.float32), backward.astype(np.float32)


def interpolate(i1: np.ndarray, i2: np.ndarray, w1: np.ndarray, w2: np.ndarray, s: np.ndarray, t: float,
                tau1: float = 0.0, tau2: float = 0.0, occlusion: bool = True) -> np.ndarray:
    """The frame at normalised time ``t`` by Eq. 9.

    ``t`` is in the long exposure's normalised time (0: its start, 1: its
    end; I1 at -tau1, I2 at 1 + tau2)::

        I(x, t) = I1(x - (t + tau1) w1(x))      if t <= s(x)
                  I2(x + (1 - t + tau2) w2(x))  otherwise

    With ``occlusion=False`` the two warps are blended by the time fraction
    instead (what an interpolation that knows no occlusion times does).
    ``i1``, ``i2``: (H, W) or (H, W, C) in any units; returns float32 of
    the same shape.
    """
    xx, yy = _grid(s.shape)
    a = t + tau1
    b = 1.0 - t + tau2
    from1 = sample(i1, xx - a * w1[..., 0], yy - a * w1[..., 1])
    from2 = sample(i2, xx + b * w2[..., 0], yy + b * w2[..., 1])
    if occlusion:
        sel = t <= s
        if from1.ndim == 3:
            sel = sel[..., None]
        return np.where(sel, from1, from2).astype(np.float32)
    k = np.float32(a / (1.0 + tau1 + tau2))
    return ((1 - k) * from1 + k * from2).astype(np.float32)
