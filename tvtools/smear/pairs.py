"""Tracking one ordered pair of frames: every blob of frame a into frame b (paper 003, Sec. 2.2-2.3).

Rigid motions by rotated-template NCC (:mod:`tvtools.smear.matching`), the TV-L1 correction of the rigid
prediction (:mod:`tvtools.smear.correction`) and the photometric check of each blob's motion. Functions of
their inputs only (no stream state), so that the two directions of a pair can run at once, in threads or in
a worker process (:mod:`tvtools.smear.workers`), with the same result.

Conventions: destinations (n, 2) = (x', y') in pixels of frame b for frame a's moving pixels (a.xs, a.ys),
NaN where the motion is unknown.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .correction import corrected, correction_flow, predict
from .matching import residual, track_blobs

#: automatic foreground: only blobs matched at least this well give evidence of occluders
FG_SCORE = 0.6
#: the masked search (``match="frame"``) is skipped for a blob whose Eq. 4 match explains the next frame
#: within this fraction of ``max_residual`` (the texture could not explain it much better)
SKIP_RESIDUAL = 0.25


@dataclass
class TrackSetup:
    """What tracking needs of the stream: the parameters (a ``SmearParams``), the intensity range, the
    plate's grayscale (H, W) float32 and whether occluders are found automatically."""

    p: object
    range: float
    plate_gray: np.ndarray
    auto_fg: bool


def track_pair(setup: TrackSetup, a, b, st, threads: int = 1):
    """Destinations (n_a, 2) of frame a's moving pixels in frame b, and the occluder evidence (pred, covered)
    from the confident Eq. 4 matches (``setup.auto_fg``; else None) for the caller to add up. Counts into
    ``st`` (a ``Stats``). ``threads``: this tracking's threads, for its blobs and its TV-L1 correction (whose
    boxes are solved one after the other with all of them: boxes in parallel threads did not measurably pay
    on the loaded 2-core box). The result does not depend on ``threads``."""
    p = setup.p
    dest = np.full((a.ys.size, 2), np.nan)
    if not a.blobs:
        return dest, None
    t0 = time.perf_counter()
    kw = dict(plain=p.ncc == "plain", min_score=p.min_score, radius=p.search, threads=threads)
    silhouette = track_blobs(a.gray, a.labels0, a.blobs, b.moving_image, b.blobs, **kw)
    rigids = silhouette
    lab = a.labels[a.ys, a.xs]
    if p.match == "frame":
        # both matches, Eq. 4 on the moving image (the silhouette counts: flat blobs) and the masked NCC
        # on the frame (only the blob's texture counts: fragments, occlusion); per blob the one whose
        # motion explains frame b best (median |a(x) - b(x')| over the blob's thresholded pixels)
        # the masked search is skipped for a blob whose Eq. 4 match already explains frame b within
        # SKIP_RESIDUAL of the tolerance
        core = a.labels0[a.ys, a.xs] > 0
        tol = p.max_residual * setup.range
        res_s, need = [], []
        for k, (blob, rs) in enumerate(zip(a.blobs, silhouette, strict=True)):
            chk = (lab == blob.label) & core
            xs, ys = a.xs[chk], a.ys[chk]
            rr = math.nan if rs is None else residual(a.gray, ys, xs, b.gray, np.stack(rs.apply(xs, ys), -1))
            res_s.append(rr)
            if not (rs is not None and rr <= SKIP_RESIDUAL * tol):
                need.append(k)
        masked = [None] * len(a.blobs)
        if need:
            sub = track_blobs(a.gray, a.labels0, [a.blobs[k] for k in need], b.moving_image, b.blobs,
                              gray_b=b.gray, **kw)
            for k, r in zip(need, sub, strict=True):
                masked[k] = r
        st.masked_searches += len(need)
        rigids = []
        for blob, rs, rm, r0 in zip(a.blobs, silhouette, masked, res_s, strict=True):
            if rs is None or rm is None:
                rigids.append(rs if rm is None else rm)
                continue
            chk = (lab == blob.label) & core
            xs, ys = a.xs[chk], a.ys[chk]
            r1 = residual(a.gray, ys, xs, b.gray, np.stack(rm.apply(xs, ys), -1))
            rigids.append(rm if r1 < r0 or not math.isfinite(r0) else rs)
    st.blobs += len(a.blobs)
    st.matched += sum(r is not None for r in rigids)
    st.scores += [r.score for r in rigids if r is not None]
    for blob, r in zip(a.blobs, rigids, strict=True):
        if r is None:
            continue
        sel = lab == blob.label
        dx, dy = r.apply(a.xs[sel], a.ys[sel])
        dest[sel, 0], dest[sel, 1] = dx, dy
    t1 = time.perf_counter()
    st.seconds["track"] += t1 - t0
    rigid_dest = dest
    evidence = None
    if any(r is not None for r in rigids) and (p.refine != "none" or setup.auto_fg):
        pred, covered = predict(a.gray, setup.plate_gray, a.labels, a.blobs, rigids)
        if p.refine != "none":
            flow = correction_flow(pred, b.gray, (covered > 0) | (b.labels > 0), preset=p.refine,
                                   max_motion=max(p.max_correction, 1.0), threads=threads, box_threads=False)
            ok = np.isfinite(dest[:, 0])
            rigid_dest = dest.copy()
            cx, cy = corrected(dest[ok, 0], dest[ok, 1], flow, limit=p.max_correction)
            dest[ok, 0], dest[ok, 1] = cx, cy
        if setup.auto_fg:
            # occluder evidence from the confident Eq. 4 matches (silhouette and texture)
            sure = [r if r is not None and r.score >= FG_SCORE else None for r in silhouette]
            if any(r is not None for r in sure):
                evidence = predict(a.gray, setup.plate_gray, a.labels, a.blobs, sure)
        st.seconds["correct"] += time.perf_counter() - t1
    return verify(setup, a, b, dest, rigid_dest, rigids, st), evidence


def verify(setup: TrackSetup, a, b, dest, rigid_dest, rigids, st) -> np.ndarray:
    """The photometric check of each blob's motion (``max_residual``), on the blob's own (thresholded)
    pixels: the flow-corrected motion, else the rigid one, must explain frame b within the tolerance
    and better than no motion; a blob that no motion explains best is static (destination = itself);
    otherwise the motion is unknown (NaN). ``dest`` is updated in place and returned."""
    tol = setup.p.max_residual * setup.range
    lab = a.labels[a.ys, a.xs]
    core = a.labels0[a.ys, a.xs] > 0
    p0 = np.stack([a.xs, a.ys], -1).astype(np.float64)
    for blob, r in zip(a.blobs, rigids, strict=True):
        sel = lab == blob.label
        chk = sel & core
        ys, xs = a.ys[chk], a.xs[chk]
        r0 = residual(a.gray, ys, xs, b.gray, p0[chk])
        best, rb = None, math.inf
        if r is not None:
            for cand in ((dest, rigid_dest) if rigid_dest is not dest else (dest,)):
                rr = residual(a.gray, ys, xs, b.gray, cand[chk])
                if rr < rb:
                    best, rb = cand, rr
        if best is not None and rb <= tol and not (r0 <= rb):
            dest[sel] = best[sel]
            st.verified += 1
        elif math.isfinite(r0) and r0 <= tol:
            dest[sel] = p0[sel]          # nothing moved: static
            st.static_blobs += 1
        else:
            dest[sel] = np.nan           # no motion explains it: unknown
            st.rejected += int(r is not None)
    return dest


__all__ = ["FG_SCORE", "SKIP_RESIDUAL", "TrackSetup", "track_pair", "verify"]
