"""Motion along an edge: the part of a locus that only resamples the image (tv-smear's ``edge_motion``).

A straight edge that slides along itself looks the same at every instant of
the shutter: its true exposure is the still. Eq. 5's unit squares moved by a
fraction of a pixel along it do not give the still back, though: the overlap
of two unit squares is the bilinear weight, and a sampled (anti-aliased)
edge interpolated between its samples is up to twice as wide. Where the
motion is small (a puppet turning in place: its outline moves mostly along
itself, the true blur is a fraction of a pixel) that resampling error is
larger than the blur (bench/smear.py's rotate scene: even the scene's true
motion and silhouettes, smeared as Eq. 5 has it, end 3 dB below the stills).

So, before smearing, the component of each pixel's motion along the local
edge is removed in proportion to how much the pixel is on a straight edge:
with the structure tensor J = G_sigma * (grad I grad I^T) of the frame's
grayscale (Sobel derivatives per px, ``sigma`` px Gaussian window), its
eigenvalues l1 >= l2 and the unit normal n (the eigenvector of l1; t the
tangent),

    w = (l1 - l2) / (l1 + l2) * l1 / (l1 + k^2),     v' = v - w_p (w_q |t_p . t_q|)^(1/2) (v . t_p) t_p

(coherence: 1 on a straight edge, 0 at a corner or in isotropic texture;
strength: 1 on an edge of contrast well above ``k`` per px, 0 in flat areas;
p the pixel, q where its travel along t_p during the half of the shutter
ends: the edge must be straight all the way, so a pixel that would slide
off an edge's end or round a corner keeps its motion); in full for a
travel of up to ``SLIDE_FULL`` (1 px) per half of the
shutter, not at all from ``SLIDE_NONE`` (2 px): resampling matters at small
travels, and fast motion keeps Eq. 5 as printed. A pixel that then travels
less than ``MIN_TRAVEL`` (0.5 px) in both halves is not smeared at all (its
true blur is smaller than the splat's resampling blur; it is copied).
Motion across the edge, and every motion at corners, in texture and in flat
areas, is kept: a square's streaks and an object's leading and trailing edges
are smeared as before. Intensities are fractions of the value range.
"""

from __future__ import annotations

import numpy as np

#: Gaussian window of the structure tensor, px
SIGMA = 1.0
#: edge strength scale: gradient (fraction of the range per px) at which the weight is 1/2
K = 0.03
#: margin of the crop around the pixels (Sobel 1 px + the Gaussian's 4 sigma)
MARGIN = 6
#: the motion along an edge is removed in full where the pixel travels up to this far during a half of the
#: shutter (px), not at all from SLIDE_NONE on (linearly between): resampling matters at small travels, and a
#: long or fast-turning locus leaves the straight part of an edge in ways the tensor at its two ends cannot tell
#: (measured on bench/smear.py: 2-3 px cost 0.17 dB on the peer table's arc scene with spline loci, 1-2 px none)
SLIDE_FULL, SLIDE_NONE = 1.0, 2.0
#: a pixel that travels less than this during both halves of the shutter (px, after the above) is not smeared:
#: its blur is below what unit squares can render (their bilinear overlap blurs it more than it moves)
MIN_TRAVEL = 0.5


class EdgeField:
    """The unit tangent (tx, ty) and weight w (see the module) of ``gray`` (H, W) on the box of rows y0..y1,
    columns x0..x1 (end exclusive, clipped to the image; computed on the box widened by ``MARGIN``: the same
    values as on the whole image, the filters reach no further)."""

    def __init__(self, gray: np.ndarray, box, value_range: float, *, sigma: float = SIGMA, k: float = K):
        from scipy import ndimage

        H, W = gray.shape
        y0, y1, x0, x1 = box
        self.y0, self.x0 = max(int(y0), 0), max(int(x0), 0)
        self.y1, self.x1 = min(int(y1), H), min(int(x1), W)
        cy0, cx0 = max(self.y0 - MARGIN, 0), max(self.x0 - MARGIN, 0)
        # single precision: the weights need no more, and the filters take 2/3 of the time
        g = np.asarray(gray[cy0:min(self.y1 + MARGIN, H), cx0:min(self.x1 + MARGIN, W)], np.float32) \
            * np.float32(1.0 / value_range)
        gx = ndimage.sobel(g, 1) * np.float32(1 / 8)
        gy = ndimage.sobel(g, 0) * np.float32(1 / 8)
        inner = (slice(self.y0 - cy0, self.y1 - cy0), slice(self.x0 - cx0, self.x1 - cx0))
        jxx = ndimage.gaussian_filter(gx * gx, sigma)[inner]
        jyy = ndimage.gaussian_filter(gy * gy, sigma)[inner]
        jxy = ndimage.gaussian_filter(gx * gy, sigma)[inner]
        tr = jxx + jyy
        det = np.hypot(jxx - jyy, 2 * jxy)            # l1 - l2
        l1 = 0.5 * (tr + det)
        coh = np.where(tr > 0, det / np.where(tr > 0, tr, np.float32(1)), np.float32(0))
        self.w = coh * l1 / (l1 + k * k)
        ang = 0.5 * np.arctan2(2 * jxy, jxx - jyy)    # the normal's angle
        self.tx, self.ty = -np.sin(ang), np.cos(ang)

    def at(self, x, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tx, ty, w) at the pixels nearest to positions (x, y) (arrays); w = 0 outside the box."""
        ix, iy = np.rint(np.asarray(x)).astype(np.intp), np.rint(np.asarray(y)).astype(np.intp)
        ok = (ix >= self.x0) & (ix < self.x1) & (iy >= self.y0) & (iy < self.y1)
        jx, jy = np.where(ok, ix - self.x0, 0), np.where(ok, iy - self.y0, 0)
        return (self.tx[jy, jx].astype(np.float64), self.ty[jy, jx].astype(np.float64),
                np.where(ok, self.w[jy, jx], 0.0).astype(np.float64))


def edge_frame(gray: np.ndarray, ys: np.ndarray, xs: np.ndarray, value_range: float, *, sigma: float = SIGMA,
               k: float = K) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit tangent (tx, ty) and weight w (see the module) at pixels (ys, xs) of ``gray`` (H, W): three arrays of
    shape ``ys.shape``."""
    f = EdgeField(gray, (ys.min(), ys.max() + 1, xs.min(), xs.max() + 1), value_range, sigma=sigma, k=k)
    return f.at(xs, ys)


def straight_weights(gray: np.ndarray, xs: np.ndarray, ys: np.ndarray, travels, value_range: float, lengths=None):
    """Per pixel (xs, ys) of ``gray``: its unit tangent (tx, ty) and, for each displacement in ``travels``
    (arrays (n, 2): how far the pixel travels during a half of the shutter, px), the weight of the motion along
    the edge to remove: w at the pixel times the square root of (w where its travel along the tangent ends times
    |cos| of the angle between their tangents): the edge must be straight along the whole way, at an edge's end
    or round a corner the motion is kept; times 1 for a travel of up to SLIDE_FULL px, falling to 0 at SLIDE_NONE
    (``lengths``: per travel, the length (n,) to compare instead of |travel|, e.g. the largest of a
    curved locus' chord and tangents). Returns (tx, ty, [w per travel])."""
    n = xs.size
    lens = [np.hypot(t[:, 0], t[:, 1]) if lengths is None else np.asarray(lengths[i]) for i, t in enumerate(travels)]
    gates = [np.clip((SLIDE_NONE - ln) / (SLIDE_NONE - SLIDE_FULL), 0.0, 1.0) for ln in lens]
    tx, ty = np.zeros(n), np.zeros(n)
    out = [np.zeros(n) for _ in travels]
    sel = np.flatnonzero(np.any([g > 0 for g in gates], axis=0)) if gates else np.zeros(0, np.intp)
    if sel.size == 0:
        return tx, ty, out   # fast motion only: the tensor is not needed
    xs, ys = xs[sel], ys[sel]
    reach = max(float(np.abs(t[sel]).max()) for t in travels)
    r = int(np.ceil(reach)) + 1
    f = EdgeField(gray, (ys.min() - r, ys.max() + 1 + r, xs.min() - r, xs.max() + 1 + r), value_range)
    tx[sel], ty[sel], w0 = f.at(xs, ys)
    for t, g, o in zip(travels, gates, out, strict=True):
        t = t[sel]
        along = t[:, 0] * tx[sel] + t[:, 1] * ty[sel]
        ex, ey, w1 = f.at(xs + along * tx[sel], ys + along * ty[sel])
        o[sel] = g[sel] * w0 * np.sqrt(w1 * np.abs(tx[sel] * ex + ty[sel] * ey))
    return tx, ty, out


def slide_off(v: np.ndarray, tx: np.ndarray, ty: np.ndarray, w: np.ndarray) -> np.ndarray:
    """v (n, 2) less w times its component along the unit tangent (tx, ty): v - w (v . t) t."""
    along = w * (v[:, 0] * tx + v[:, 1] * ty)
    return np.stack([v[:, 0] - along * tx, v[:, 1] - along * ty], -1)


__all__ = ["K", "MIN_TRAVEL", "SIGMA", "SLIDE_FULL", "SLIDE_NONE", "EdgeField", "edge_frame", "slide_off",
           "straight_weights"]
