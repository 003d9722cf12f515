"""Flow correction of the rigid blob motion (paper 003, Sec. 2.3).

The rigid motions of the blobs give a vector map V_i; applying it to frame
i predicts frame i + 1 (:func:`predict`: every destination pixel of a blob
looks its source up through the inverse motion, so the prediction has no
holes; elsewhere the background plate). Optical flow from the prediction to
the actual frame i + 1 (tv-aeiflow's two-frame TV-L1, on a box around each
part of the region the blobs cover in either image) then refines each pixel's destination:
d = T(p) + f(T(p)) (:func:`corrected`).

Coordinates: x column, y row; flows (dx, dy) in pixels.
"""

from __future__ import annotations

import os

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
    if not any(r is not None for r in rigids):
        return pred, covered
    where = ndimage.find_objects(labels)  # each label's bounding box: its pixels found there, not in the frame
    for blob, r in zip(blobs, rigids, strict=True):
        if r is None or blob.label > len(where) or where[blob.label - 1] is None:
            continue
        sy, sx = where[blob.label - 1]
        ys, xs = np.nonzero(labels[sy, sx] == blob.label)
        ys, xs = ys + sy.start, xs + sx.start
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


def _boxes(region: np.ndarray, margin: int) -> list[tuple[int, int, int, int]]:
    """Disjoint boxes (y0, y1, x0, x1) around the parts of ``region``: the bounding boxes of its connected parts
    (8-connected) grown by ``margin`` px and clipped to the image, merged while any two overlap, so that every
    region pixel lies in exactly one box with ``margin`` px of context (where the image has it)."""
    from scipy import ndimage

    H, W = region.shape
    lab, _ = ndimage.label(region, structure=np.ones((3, 3), bool))
    boxes = [(max(s[0].start - margin, 0), min(s[0].stop + margin, H), max(s[1].start - margin, 0),
              min(s[1].stop + margin, W)) for s in ndimage.find_objects(lab) if s is not None]
    merged = True
    while merged and len(boxes) > 1:
        merged = False
        out: list[tuple[int, int, int, int]] = []
        for b in boxes:
            for k, o in enumerate(out):
                if b[0] < o[1] and o[0] < b[1] and b[2] < o[3] and o[2] < b[3]:
                    out[k] = (min(b[0], o[0]), max(b[1], o[1]), min(b[2], o[2]), max(b[3], o[3]))
                    merged = True
                    break
            else:
                out.append(b)
        boxes = out
    return sorted(boxes)


def _span(*crops) -> tuple[float, float]:
    """(minimum, range) of the crops together, as tv-aeiflow's joint normalisation takes them (range 1 when they
    are constant)."""
    lo = min(float(c.min()) for c in crops)
    hi = max(float(c.max()) for c in crops)
    return lo, (hi - lo if hi - lo > 1e-12 else 1.0)


def _overlap_ok() -> bool:
    """Whether tv-aeiflow's TV-L1 may run in several Python threads at once (its threading layer)."""
    from tvtools.aeiflow._kernels import concurrent_safe

    return concurrent_safe()


def correction_flow(pred: np.ndarray, gray_b: np.ndarray, region: np.ndarray, *, preset: str = "fast",
                    max_motion: float = 8.0, margin: int = 12, threads: int | None = None, split: bool = True,
                    box_threads: bool = True):
    """TV-L1 flow from the prediction to frame b around ``region`` (the pixels the blobs cover in either frame):
    a list of (flow (h, w, 2) float32, (y0, x0)), one per disjoint box, empty when the region is empty or every
    box is too small (under 8 px a side).

    ``split`` (default): one box per part of the region (:func:`_boxes`: its connected parts' bounding boxes
    grown by ``margin``, merged where they overlap) instead of one box around all of it, a fraction of its
    pixels where the blobs are spread over the frame. tv-aeiflow maps each pair of crops onto [0, 1] by their
    own minimum and maximum; a crop k times the contrast of the one box around all of them would weigh its data
    term k times as much, so each box's TV weight is alpha k and its edge weight's scale edge / k^0.8 (g =
    exp(-edge |grad I|^0.8) of the normalised image): every box solves the energy of the one box, restricted to
    itself (the flows still differ a little near the boxes' edges and by the solver's tiles and early stops).
    ``split=False``: the one box (the previous behaviour). ``threads``: boxes solved at once, one Numba thread
    each (default: the cores; 1: one after the other); with ``split=False``, tv-aeiflow's threads.
    ``box_threads=False``: the boxes one after the other, each with ``threads`` Numba threads. tv-aeiflow's
    two-frame kernels release Python's GIL, so boxes in Python threads run at once; where Numba's threading
    layer cannot take parallel regions from several threads at once (workqueue:
    :func:`tvtools.aeiflow._kernels.concurrent_safe`), the boxes run one after the other. The flows do not
    depend on any of this (tv-aeiflow's results do not depend on its thread count)."""
    from tvtools.aeiflow.api import tvl1_flow
    from tvtools.aeiflow.params import preset as aei_preset

    ys, xs = np.nonzero(region)
    if ys.size == 0:
        return []
    H, W = region.shape
    y0, y1 = max(int(ys.min()) - margin, 0), min(int(ys.max()) + 1 + margin, H)
    x0, x1 = max(int(xs.min()) - margin, 0), min(int(xs.max()) + 1 + margin, W)
    if y1 - y0 < 8 or x1 - x0 < 8:
        return []
    if not split:
        flow = tvl1_flow(pred[y0:y1, x0:x1], gray_b[y0:y1, x0:x1], preset=preset, max_motion=max_motion,
                         threads=threads)
        return [(flow, (y0, x0))]
    p = aei_preset("tvl1", preset)
    _, scale = _span(pred[y0:y1, x0:x1], gray_b[y0:y1, x0:x1])
    boxes = [b for b in _boxes(region, margin) if b[1] - b[0] >= 8 and b[3] - b[2] >= 8]
    n = int(threads) if threads else (os.cpu_count() or 1)

    def one(box, nthreads):
        by0, by1, bx0, bx1 = box
        a, b = pred[by0:by1, bx0:bx1], gray_b[by0:by1, bx0:bx1]
        k = scale / _span(a, b)[1]
        flow = tvl1_flow(a, b, preset=preset, max_motion=max_motion, threads=nthreads, alpha=p.alpha * k,
                         edge=p.edge / k ** p.edge_power if p.edge > 0 else None)
        return flow, (by0, bx0)

    if len(boxes) > 1 and n > 1 and box_threads and _overlap_ok():
        # the boxes in parallel, one Numba thread each (small boxes gain little from threads of their own);
        # the largest first. tv-aeiflow's result does not depend on its thread count
        from concurrent.futures import ThreadPoolExecutor

        order = sorted(range(len(boxes)), key=lambda i: -(boxes[i][1] - boxes[i][0]) * (boxes[i][3] - boxes[i][2]))
        with ThreadPoolExecutor(min(n, len(boxes))) as pool:
            done = dict(zip(order, pool.map(lambda i: one(boxes[i], 1), order), strict=True))
        return [done[i] for i in range(len(boxes))]
    return [one(b, threads) for b in boxes]


def corrected(dx: np.ndarray, dy: np.ndarray, flows, *, limit: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Destinations (dx, dy) moved by the correction flow sampled there (bilinear; none outside the boxes),
    each correction clipped to ``limit`` px. ``flows``: :func:`correction_flow`'s list (disjoint boxes), or
    one (flow, (y0, x0))."""
    if flows is None or dx.size == 0:
        return dx, dy
    from scipy import ndimage

    if isinstance(flows, tuple):
        flows = [flows]
    cx = np.zeros_like(dx)
    cy = np.zeros_like(dy)
    free = np.ones(dx.shape, bool)
    for f, (y0, x0) in flows:
        h, w = f.shape[:2]
        ly, lx = dy - y0, dx - x0
        inside = free & (ly >= 0) & (ly <= h - 1) & (lx >= 0) & (lx <= w - 1)
        if inside.any():
            coords = [ly[inside], lx[inside]]
            cx[inside] = ndimage.map_coordinates(f[..., 0], coords, order=1, prefilter=False)
            cy[inside] = ndimage.map_coordinates(f[..., 1], coords, order=1, prefilter=False)
            free &= ~inside
    mag = np.hypot(cx, cy)
    scale = np.where(mag > limit, limit / np.maximum(mag, 1e-12), 1.0)
    return dx + cx * scale, dy + cy * scale


__all__ = ["corrected", "correction_flow", "predict"]
