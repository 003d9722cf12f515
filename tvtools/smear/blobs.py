"""Blobs: connected regions of moving pixels and their orientation (paper 003, Sec. 2.1-2.2, Eq. 2-3).

Coordinates: x is the column, y the row (down), in pixels; angles in
radians, positive turning x towards y (clockwise on screen), as in
:mod:`tvtools.scenes.motion`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Blob:
    """One connected region of moving pixels.

    Attributes
    ----------
    label : int
        Its value in the label image (1, 2, ...).
    ys, xs : ndarray of int
        Rows and columns of its pixels.
    cx, cy : float
        Centroid (weighted by the moving image's intensities), px.
    theta : float
        Orientation of the principal axis from the normalised central moments, radians in (-pi/2, pi/2].
    mu20, mu02, mu11 : float
        Normalised central moments (Eq. 3), px^2.
    """

    label: int
    ys: np.ndarray
    xs: np.ndarray
    cx: float
    cy: float
    theta: float
    mu20: float
    mu02: float
    mu11: float

    @property
    def area(self) -> int:
        return int(self.ys.size)

    @property
    def bbox(self) -> tuple[int, int, int, int]:
        """(y0, y1, x0, x1), end exclusive."""
        return int(self.ys.min()), int(self.ys.max()) + 1, int(self.xs.min()), int(self.xs.max()) + 1

    @property
    def elongation(self) -> float:
        """Ratio of the principal second moments (1: no preferred axis, orientation meaningless)."""
        d = np.hypot(0.5 * (self.mu20 - self.mu02), self.mu11)
        m = 0.5 * (self.mu20 + self.mu02)
        return float((m + d) / max(m - d, 1e-12))


def moments(xs, ys, weights) -> tuple[float, float, float, float, float]:
    """Centroid and normalised central moments of weighted points (Eq. 3):
    mu_pq = sum (x - x0)^p (y - y0)^q I_m(x, y) / sum I_m. Returns (x0, y0, mu20, mu02, mu11)."""
    w = np.asarray(weights, np.float64)
    tot = w.sum()
    if not tot > 0:
        w = np.ones_like(w)
        tot = w.sum()
    x = np.asarray(xs, np.float64)
    y = np.asarray(ys, np.float64)
    x0, y0 = (w * x).sum() / tot, (w * y).sum() / tot
    dx, dy = x - x0, y - y0
    return x0, y0, (w * dx * dx).sum() / tot, (w * dy * dy).sum() / tot, (w * dx * dy).sum() / tot


def orientation(mu20: float, mu02: float, mu11: float) -> float:
    """Principal-axis angle (Eq. 2): theta = atan2(2 mu11, mu20 - mu02) / 2, in (-pi/2, pi/2]."""
    return 0.5 * float(np.arctan2(2.0 * mu11, mu20 - mu02))


def find_blobs(mask: np.ndarray, intensity: np.ndarray, *, min_area: int = 1) -> tuple[np.ndarray, list[Blob]]:
    """Connected regions (8-connected, scipy.ndimage.label) of ``mask`` with at least ``min_area``
    pixels. ``intensity``: the grayscale frame; its values weight the moments (the paper's I_m).

    Returns (labels, blobs): labels (H, W) int32 with 0 outside every kept blob.
    """
    from scipy import ndimage

    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    labels = labels.astype(np.int32, copy=False)
    blobs: list[Blob] = []
    if n == 0:
        return labels, blobs
    objs = ndimage.find_objects(labels)
    keep = np.zeros(n + 1, np.int32)
    for i, sl in enumerate(objs, start=1):
        if sl is None:
            continue
        sub = labels[sl] == i
        yy, xx = np.nonzero(sub)
        if yy.size < min_area:
            continue
        ys = yy + sl[0].start
        xs = xx + sl[1].start
        x0, y0, m20, m02, m11 = moments(xs, ys, intensity[ys, xs])
        k = len(blobs) + 1
        keep[i] = k
        blobs.append(Blob(k, ys.astype(np.intp), xs.astype(np.intp), x0, y0, orientation(m20, m02, m11),
                          m20, m02, m11))
    return keep[labels], blobs


def grow_labels(labels: np.ndarray, pixels: int) -> np.ndarray:
    """Labels grown by ``pixels`` (chessboard distance) into unlabelled pixels, each grown pixel
    taking the label of a nearest blob pixel: the outline pixels that the threshold missed
    (partly covered by the object) move with it."""
    if pixels <= 0 or not labels.any():
        return labels
    from scipy import ndimage

    dist, (iy, ix) = ndimage.distance_transform_cdt(labels == 0, metric="chessboard", return_indices=True)
    grown = labels[iy, ix]
    grown[dist > pixels] = 0
    return grown.astype(np.int32, copy=False)


__all__ = ["Blob", "find_blobs", "grow_labels", "moments", "orientation"]
