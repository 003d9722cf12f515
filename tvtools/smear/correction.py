"""Flow correction of the rigid blob motion (paper 003, Sec. 2.3).

The rigid motions of the blobs give a vector map V_i; applying it to frame
i predicts frame i + 1 (:func:`predict`: every destination pixel of a blob
looks its source up through the inverse motion, so the prediction has no
holes; elsewhere the background plate). Optical flow from the prediction to
the actual frame i + 1 (tv-aeiflow's two-frame TV-L1, on the region the
blobs cover in either image only) then refines each pixel's destination:
d = T(p) + f(T(p)) (:func:`corrected`).

Coordinates: x column, y row; flows (dx, dy) in pixels.
"""

from __future__ import annotations

import numpy as np

from .blobs import Blob
from .matching import Rigid


def predict(gray_a: np.ndarray, plate_gray: np.ndarray, labels: np.ndarray, blobs: list[Blob],
            rigids: list[Rigid | None]) -> tuple[np.ndarray, np.ndarray]:
    """Frame b predicted from frame a (I_p(i+1)): (prediction float32 (H, W), covered (H, W) int32: the
    label of the blob predicted at each pixel, 0 where the plate shows)."""
    from scipy import ndimage

    H, W = gray_a.shape
    pred = plate_gray.astype(np.float32, copy=True)
    covered = np.zeros((H, W), np.int32)
    for blob, r in zip(blobs, rigids, strict=True):
        if r is None:
            continue
        ys, xs = np.nonzero(labels == blob.label)
        if ys.size == 0:
            continue
        dx, dy = r.apply(xs, ys)
        x0, x1 = max(int(np.floor(dx.min())) - 1, 0), min(int(np.ceil(dx.max())) + 2, W)
        y0, y1 = max(int(np.floor(dy.min())) - 1, 0), min(int(np.ceil(dy.max())) + 2, H)
        if x1 <= x0 or y1 <= y0:
            continue  # the blob left the frame
        qy, qx = np.mgrid[y0:y1, x0:x1]
        px, py = r.inverse(qx, qy)
        iy, ix = np.rint(py).astype(np.intp), np.rint(px).astype(np.intp)
        ok = (iy >= 0) & (iy < H) & (ix >= 0) & (ix < W)
        ok[ok] &= labels[iy[ok], ix[ok]] == blob.label
        if not ok.any():
            continue
        vals = ndimage.map_coordinates(gray_a, [py[ok], px[ok]], order=1, mode="nearest", prefilter=False)
        pred[qy[ok], qx[ok]] = vals
        covered[qy[ok], qx[ok]] = blob.label
    return pred, covered


def correction_flow(pred: np.ndarray, gray_b: np.ndarray, region: np.ndarray, *, preset: str = "fast",
                    max_motion: float = 8.0, margin: int = 12, threads: int | None = None):
    """TV-L1 flow from the prediction to frame b on the bounding box of ``region`` grown by ``margin``:
    (flow (h, w, 2) float32, (y0, x0)) or None when the region is empty or too small."""
    from tvtools.aeiflow.api import tvl1_flow

    ys, xs = np.nonzero(region)
    if ys.size == 0:
        return None
    H, W = region.shape
    y0, y1 = max(int(ys.min()) - margin, 0), min(int(ys.max()) + 1 + margin, H)
    x0, x1 = max(int(xs.min()) - margin, 0), min(int(xs.max()) + 1 + margin, W)
    if y1 - y0 < 8 or x1 - x0 < 8:
        return None
    flow = tvl1_flow(pred[y0:y1, x0:x1], gray_b[y0:y1, x0:x1], preset=preset, max_motion=max_motion,
                     threads=threads)
    return flow, (y0, x0)


def corrected(dx: np.ndarray, dy: np.ndarray, flow, *, limit: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Destinations (dx, dy) moved by the correction flow sampled there (bilinear; none outside its box),
    each correction clipped to ``limit`` px."""
    if flow is None or dx.size == 0:
        return dx, dy
    from scipy import ndimage

    f, (y0, x0) = flow
    h, w = f.shape[:2]
    ly, lx = dy - y0, dx - x0
    inside = (ly >= 0) & (ly <= h - 1) & (lx >= 0) & (lx <= w - 1)
    cx = np.zeros_like(dx)
    cy = np.zeros_like(dy)
    if inside.any():
        coords = [ly[inside], lx[inside]]
        cx[inside] = ndimage.map_coordinates(f[..., 0], coords, order=1, prefilter=False)
        cy[inside] = ndimage.map_coordinates(f[..., 1], coords, order=1, prefilter=False)
    mag = np.hypot(cx, cy)
    scale = np.where(mag > limit, limit / np.maximum(mag, 1e-12), 1.0)
    return dx + cx * scale, dy + cy * scale


__all__ = ["corrected", "correction_flow", "predict"]
