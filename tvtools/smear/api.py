"""The Python API: :func:`smear` (whole arrays) and :class:`Smearer` (a stream, frame by frame).

Conventions: frames are arrays (row, column[, channel]) of linear
intensities, any numeric type; times in seconds (a frame's time is the
instant the stop-motion camera sampled, e.g. the middle of its exposure);
motion vectors (dx, dy) in pixels; the virtual shutter ``shutter`` in
seconds, centred on each frame's time (half before, half after).

Per frame i (paper 003): moving pixels against the background plate
(Eq. 1) -> blobs -> each blob's rigid motion into frame i + 1 (forward) and
into frame i - 1 (backward, the sequence in reverse) by rotated-template
NCC -> flow correction by TV-L1 between the rigid prediction and the actual
neighbour -> loci (linear, or Catmull-Rom through i - 1 .. i + 2) -> Eq. 5
accumulation of both halves -> compositing with the static pixel.
"""

from __future__ import annotations

import itertools
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from tvtools.frames.errors import UserError

from . import background as bg
from .blobs import Blob, find_blobs, grow_labels
from .edges import MIN_TRAVEL, slide_off, straight_weights
from .pairs import FG_SCORE, SKIP_RESIDUAL, TrackSetup, track_pair  # noqa: F401  (re-exported)
from .paths import PATHS, tangents
from .splat import Weight, compose, parse_weight, splat

REFINE = ("none", "fast", "balanced", "accurate")

#: the static image S behind moving pixels (see Smearer._fill)
FILLS = ("neighbours", "plate", "frame")
#: motion along straight edges: removed before smearing (``across``: tvtools.smear.edges) or kept (``full``)
EDGE_MOTION = ("across", "full")
#: names each stream (a Smearer) for the worker process, which keeps its last frames
_STREAMS = itertools.count()
#: where the second direction of a pair is tracked (SmearParams.parallel)
PARALLEL = ("process", "thread")


class InputError(UserError, ValueError):
    """Frames, times or parameters tv-smear cannot take."""


@dataclass
class SmearParams:
    """Everything the method needs (see ``man tv-smear`` for the defaults' reasons).

    Attributes
    ----------
    shutter : float
        Virtual shutter s in seconds (half before, half after each frame's time).
    path : {"linear", "spline"}
        Loci between frames.
    threshold : float
        Moving pixels: |gray - gray(plate)| above this fraction of ``value_range`` (paper: 7.8 %).
    value_range : float or None
        The intensity scale's range (None: 1 for float frames, the type's maximum for integers).
    min_area : int
        Blobs smaller than this (pixels) are noise: not tracked, not smeared.
    grow : int
        Pixels each blob is grown by before it moves (its soft outline, which the threshold misses).
    min_score : float
        A blob whose best NCC is below this has no match (its motion comes from the other side).
    search : int
        Largest displacement of a blob between frames, px: the template search is local to its bounding
        box widened by this, with rotation candidates from the next frame's blobs that close and of
        similar area (within a factor 4); 0: the global search over the whole next frame (the paper).
    ncc : {"zero-mean", "plain"}
        Normalised cross-correlation with means removed, or Eq. 4 as printed.
    refine : {"fast", "balanced", "accurate", "none"}
        Flow correction by TV-L1 (tv-aeiflow's preset), or none.
    max_correction : float
        Largest correction of a rigid destination, px (also the TV-L1's expected motion).
    weight : Weight or str
        ``box`` or ``comet[:head=end|start][,decay=D]``.
    foreground : None, "auto" or ndarray (H, W) bool
        Occluders that moving pixels are not smeared over.
    fill : {"neighbours", "plate", "frame"}
        Static pixel for the time a moving pixel's own position is not visited (what the object uncovers):
        the background as the previous or next frame shows it there, else the frame (``neighbours``); the
        background plate (Sec. 3.2 as printed); or the frame itself.
    min_motion : float
        Pixels moving less than this (px) in both directions are static (copied).
    match : {"frame", "moving"}
        Template matching against the next frame itself with the masked NCC (only the blob's pixels count),
        near its moving pixels; or against its moving image (Eq. 4 literally: zero outside moving pixels).
    max_residual : float
        Photometric check of every blob's motion, as a fraction of ``value_range``: the median
        |a(x) - b(x')| over the blob's pixels must be below this and below that of no motion, else the
        motion is unknown (from the other side); a blob that no motion explains better is static.
    engine : {"numba", "numpy"}
        Eq. 5 kernel or its numpy reference.
    consistency : float
        Forward-backward check: a blob's motion into a neighbour is kept only if, for at least this fraction
        of its pixels, the neighbour's motion back leads home (within 1.5 px + 20 % of the displacement);
        else it is unknown (see ``Smearer._consistency``). 0: no check.
    edge_motion : {"across", "full"}
        ``across``: the component of a pixel's motion along a straight edge through it (the structure tensor's
        coherence times the edge's strength, where the pixel travels up to 1-2 px per half of the shutter) is removed
        before smearing: such motion does not change what the camera sees and would only resample the edge; a
        pixel that then travels less than 0.5 px in both halves is copied (:mod:`tvtools.smear.edges`).
        ``full``: every moving pixel smeared along its whole motion (Eq. 5 as printed).
    threads : int or None
        Threads of the blob tracking (blobs in parallel) and Numba threads of the TV-L1 (default: the
        cores); with more than one, the two directions of a pair are tracked at once, each with half of
        them. The result does not depend on it.
    parallel : {"process", "thread"}
        Where the second direction of a pair runs when ``threads`` > 1: in a worker process
        (:mod:`tvtools.smear.workers`; a thread until it has started), or in a thread of this process (the
        tracking's Python work then shares one GIL). The result does not depend on it.
    """

    shutter: float
    path: str = "linear"
    threshold: float = bg.DEFAULT_THRESHOLD
    value_range: float | None = None
    min_area: int = 16
    grow: int = 1
    min_score: float = 0.5
    search: int = 128
    ncc: str = "zero-mean"
    refine: str = "fast"
    max_correction: float = 8.0
    weight: Weight | str = "box"
    foreground: object = None
    fill: str = "neighbours"
    min_motion: float = 0.05
    match: str = "frame"
    max_residual: float = 0.02
    engine: str = "numba"
    threads: int | None = None
    consistency: float = 0.5
    edge_motion: str = "across"
    parallel: str = "process"

    def check(self) -> None:
        if not (math.isfinite(self.shutter) and self.shutter >= 0):
            raise InputError(f"the shutter must be a finite duration >= 0 s, got {self.shutter}")
        if self.path not in PATHS:
            raise InputError(f"path must be one of {', '.join(PATHS)}, got {self.path!r}")
        if not (math.isfinite(self.threshold) and 0 < self.threshold < 1):
            raise InputError(f"threshold must be a fraction in (0, 1), got {self.threshold}")
        if self.value_range is not None and not (math.isfinite(self.value_range) and self.value_range > 0):
            raise InputError(f"value_range must be positive, got {self.value_range}")
        if self.ncc not in ("zero-mean", "plain"):
            raise InputError(f"ncc must be zero-mean or plain, got {self.ncc!r}")
        if self.refine not in REFINE:
            raise InputError(f"refine must be one of {', '.join(REFINE)}, got {self.refine!r}")
        if self.fill not in FILLS:
            raise InputError(f"fill must be one of {', '.join(FILLS)}, got {self.fill!r}")
        if self.min_area < 1 or self.grow < 0:
            raise InputError("min_area must be >= 1 and grow >= 0")
        if self.search < 0:
            raise InputError(f"search must be >= 0 px, got {self.search}")
        if not (-1 <= self.min_score <= 1):
            raise InputError(f"min_score must be in [-1, 1], got {self.min_score}")
        if not (math.isfinite(self.max_correction) and self.max_correction >= 0):
            raise InputError("max_correction must be >= 0")
        if self.match not in ("frame", "moving"):
            raise InputError(f"match must be frame or moving, got {self.match!r}")
        if not (math.isfinite(self.max_residual) and self.max_residual > 0):
            raise InputError(f"max_residual must be > 0, got {self.max_residual}")
        if not (math.isfinite(self.consistency) and 0 <= self.consistency <= 1):
            raise InputError(f"consistency must be a fraction in [0, 1], got {self.consistency}")
        if self.edge_motion not in EDGE_MOTION:
            raise InputError(f"edge_motion must be one of {', '.join(EDGE_MOTION)}, got {self.edge_motion!r}")
        if self.parallel not in PARALLEL:
            raise InputError(f"parallel must be one of {', '.join(PARALLEL)}, got {self.parallel!r}")
        if self.engine not in ("numba", "numpy"):
            raise InputError(f"engine must be numba or numpy, got {self.engine!r}")
        if isinstance(self.weight, str):
            self.weight = parse_weight(self.weight)


@dataclass
class Stats:
    """Counters and seconds per stage, over the whole stream (the two directions of a pair are tracked at once:
    their seconds add up, and may exceed the wall time)."""

    frames: int = 0
    static_frames: int = 0
    blobs: int = 0
    matched: int = 0
    moving_pixels: int = 0
    verified: int = 0
    static_blobs: int = 0
    rejected: int = 0
    masked_searches: int = 0
    inconsistent: int = 0
    seconds: dict = field(default_factory=lambda: dict(segment=0.0, track=0.0, correct=0.0, smear=0.0))
    scores: list = field(default_factory=list)

    def add(self, other: Stats) -> None:
        """Add ``other``'s counts, seconds and scores to these."""
        for k, v in vars(other).items():
            if k == "seconds":
                for s, t in v.items():
                    self.seconds[s] += t
            else:
                setattr(self, k, getattr(self, k) + v)


@dataclass
class _Frame:
    index: int
    t: float
    data: np.ndarray          # float64 (H, W, C)
    gray: np.ndarray          # float32 (H, W)
    mask: np.ndarray          # Eq. 1
    labels0: np.ndarray       # blobs of the moving mask
    labels: np.ndarray        # grown
    blobs: list[Blob]
    ys: np.ndarray            # pixels that move with a blob (labels > 0)
    xs: np.ndarray
    fwd: np.ndarray | None = None   # (n, 2) destinations in frame i + 1, NaN: unknown
    bwd: np.ndarray | None = None   # (n, 2) destinations in frame i - 1
    _dense: dict = field(default_factory=dict)
    _moving: np.ndarray | None = None

    @property
    def moving_image(self) -> np.ndarray:
        """The grayscale with every pixel outside the blobs (of the moving mask) set to 0 (made once)."""
        if self._moving is None:
            self._moving = np.where(self.labels0 > 0, self.gray, np.float32(0))
        return self._moving

    def dense(self, which: str) -> np.ndarray:
        """Displacement map (H, W, 2), NaN where unknown or static."""
        if which not in self._dense:
            H, W = self.gray.shape
            m = np.full((H, W, 2), np.nan, np.float64)
            dest = self.fwd if which == "fwd" else self.bwd
            if dest is not None and self.ys.size:
                m[self.ys, self.xs, 0] = dest[:, 0] - self.xs
                m[self.ys, self.xs, 1] = dest[:, 1] - self.ys
            self._dense[which] = m
        return self._dense[which]


def _as_float(frame) -> np.ndarray:
    a = np.asarray(frame)
    if a.dtype.kind not in "fiub":
        raise InputError(f"frames must be numeric, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3:
        raise InputError(f"a frame must be (H, W) or (H, W, C), got shape {np.shape(frame)}")
    return a


def default_range(dtype) -> float:
    dt = np.dtype(dtype)
    return float(np.iinfo(dt).max) if dt.kind in "iu" else 1.0


class Smearer:
    """Image-based motion blur of a frame stream with a sliding window.

    ``push(frame, t)`` returns the output frames that became ready (a list of (array, t));
    ``finish()`` the rest. Output k is frame k smeared over [t_k - s/2, t_k + s/2], of the input's
    shape and dtype. Holds 3 frames (``path="linear"``) or 5 (``"spline"``).

    Parameters
    ----------
    plate : ndarray (H, W[, C])
        The background plate (see :func:`tvtools.smear.background.median_plate`).
    params : SmearParams
    dtype : numpy dtype, optional
        Output type (default: the first frame's).
    """

    def __init__(self, plate, params: SmearParams, dtype=None):
        params.check()
        self.p = params
        self.plate = _as_float(plate)
        self.shape = self.plate.shape
        if not np.isfinite(self.plate).all():
            raise InputError("the background plate has NaN/Inf samples")
        self.plate2 = self.plate[..., 0] if self.shape[2] == 1 else self.plate
        self.plate_gray = bg.gray(self.plate2)
        self.dtype = None if dtype is None else np.dtype(dtype)
        self.range = params.value_range
        self.window: deque[_Frame] = deque()
        self.next_out = 0
        self.count = 0
        self.stats = Stats()
        fg = params.foreground
        self.auto_fg = isinstance(fg, str) and fg == "auto"
        self.fg_votes = np.zeros(self.shape[:2], np.int32)
        if fg is None or self.auto_fg:
            self.fg = np.zeros(self.shape[:2], bool)
        else:
            self.fg = np.asarray(fg, bool)
            if self.fg.shape != self.shape[:2]:
                raise InputError(f"the foreground mask is {self.fg.shape[1]}x{self.fg.shape[0]}, the frames "
                                 f"{self.shape[1]}x{self.shape[0]}")
        self.lag = 2 if params.path == "spline" else 1
        self._lock = threading.Lock()
        self._setup = TrackSetup(params, self.range, self.plate_gray, self.auto_fg)
        self._stream = next(_STREAMS)  # names this stream's frames and setup for the worker process
        self._last_t = None

    def _threads(self) -> int:
        return self.p.threads or min(os.cpu_count() or 1, 8)

    # -- per frame ------------------------------------------------------------

    def _segment(self, data: np.ndarray, index: int, t: float) -> _Frame:
        t0 = time.perf_counter()
        g = bg.gray(data[..., 0] if data.shape[2] == 1 else data)
        mask = bg.moving_mask(data[..., 0] if data.shape[2] == 1 else data, self.plate2, self.p.threshold * self.range)
        labels0, blobs = find_blobs(mask, g, min_area=self.p.min_area)
        labels = grow_labels(labels0, self.p.grow)
        ys, xs = np.nonzero(labels)
        self.stats.seconds["segment"] += time.perf_counter() - t0
        return _Frame(index, t, data, g, mask, labels0, labels, blobs, ys, xs)

    def _track(self, a: _Frame, b: _Frame, st: Stats, threads: int | None = None) -> np.ndarray:
        """Destinations (n_a, 2) of a's moving pixels in b; NaN where the blob has no match
        (:func:`tvtools.smear.pairs.track_pair`, with ``threads`` of its own, default all); counts into ``st``;
        the occluder evidence added to the stream's."""
        dest, evidence = track_pair(self._setup, a, b, st, threads or self._threads())
        self._add_evidence(evidence, b)
        return dest

    def _add_evidence(self, evidence, b: _Frame) -> None:
        if evidence is not None:
            with self._lock:  # the votes add up: the same mask whichever direction comes first
                self._foreground_evidence(*evidence, b)

    def _consistency(self, a: _Frame, b: _Frame) -> None:
        """Forward-backward check of both trackings between neighbours a and b: a blob's motion (a into b,
        or b into a) is kept only if for at least ``consistency`` of its pixels the other direction's motion,
        looked up at the destination (nearest pixel), leads back within 1.5 px + 20 % of the displacement;
        otherwise it is unknown (NaN: from the other side, or not smeared). A wrong match (a fragment that
        fits somewhere it did not go) is rarely confirmed by the reverse search; a true one is. Blobs that
        did not move (below ``min_motion``) pass."""
        H, W = a.gray.shape
        maps = {}
        for f, dest in ((a, a.fwd), (b, b.bwd)):
            m = np.full((H, W, 2), np.nan, np.float64)
            if dest is not None and f.ys.size:
                m[f.ys, f.xs, 0] = dest[:, 0] - f.xs
                m[f.ys, f.xs, 1] = dest[:, 1] - f.ys
            maps[id(f)] = m
        for f, g in ((a, b), (b, a)):
            dest = f.fwd if f is a else f.bwd
            if dest is None or not f.blobs:
                continue
            back = maps[id(g)]
            lab = f.labels[f.ys, f.xs]
            p0 = np.stack([f.xs, f.ys], -1).astype(np.float64)
            for blob in f.blobs:
                sel = lab == blob.label
                d = dest[sel]
                known = np.isfinite(d[:, 0])
                if not known.any():
                    continue
                mag = np.hypot(*(d - p0[sel]).T)
                if np.nanmedian(mag) < self.p.min_motion:
                    continue
                ix, iy = np.rint(d[:, 0]), np.rint(d[:, 1])
                inside = known & (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
                err = np.full(d.shape[0], np.inf)
                ii = np.nonzero(inside)[0]
                v = back[iy[ii].astype(np.intp), ix[ii].astype(np.intp)]
                e = np.hypot(*(d[ii] + v - p0[sel][ii]).T)
                err[ii] = np.where(np.isfinite(e), e, np.inf)
                ok = err <= 1.5 + 0.2 * np.where(np.isfinite(mag), mag, 0.0)
                if ok.sum() < self.p.consistency * sel.sum():
                    dest[sel] = np.nan
                    self.stats.inconsistent += 1
            f._dense.clear()

    def _foreground_evidence(self, pred, covered, b: _Frame) -> None:
        """Automatic occluders: where a blob is predicted (well inside its outline) and would be visible
        against the plate, but frame b shows the static plate, something static stands in front."""
        from scipy import ndimage

        inner = ndimage.binary_erosion(covered > 0, iterations=2)
        thr = self.p.threshold * self.range
        ev = inner & ~b.mask & (np.abs(pred - self.plate_gray) > 2 * thr)
        ev = ndimage.binary_opening(ev, structure=np.ones((3, 3), bool))
        self.fg_votes += ev
        self.fg = ndimage.binary_closing(self.fg_votes > 0, structure=np.ones((3, 3), bool))

    # -- output ---------------------------------------------------------------

    def _period(self, f: _Frame, other: _Frame | None) -> float | None:
        return abs(other.t - f.t) if other is not None and other.t != f.t else None

    def _render(self, k: int) -> tuple[np.ndarray, float]:
        idx = {f.index: f for f in self.window}
        f = idx[k]
        prv, nxt = idx.get(k - 1), idx.get(k + 1)
        self.stats.frames += 1
        s = self.p.shutter
        if f.ys.size == 0 or s == 0 or (prv is None and nxt is None):
            self.stats.static_frames += 1
            return self._cast(f.data, f.data, None), f.t
        t0 = time.perf_counter()
        tf = self._period(f, nxt)
        tb = self._period(f, prv)
        tf = tf or tb
        tb = tb or tf
        p0 = np.stack([f.xs, f.ys], -1).astype(np.float64)
        fd = (f.fwd - p0) if f.fwd is not None else np.full_like(p0, np.nan)
        bd = (f.bwd - p0) if f.bwd is not None else np.full_like(p0, np.nan)
        fk, bk = np.isfinite(fd[:, 0]), np.isfinite(bd[:, 0])
        # one side unknown (an end of the stream, no match): constant velocity from the other
        fd = np.where((~fk & bk)[:, None], -bd * (tf / tb), fd)
        bd = np.where((~bk & fk)[:, None], -fd * (tb / tf), bd)
        fd, bd = np.nan_to_num(fd), np.nan_to_num(bd)
        moving = np.maximum(np.hypot(*fd.T), np.hypot(*bd.T)) >= self.p.min_motion
        if not moving.any():
            self.stats.static_frames += 1
            return self._cast(f.data, f.data, None), f.t
        self.stats.moving_pixels += int(moving.sum())
        p0, fd, bd = p0[moving], fd[moving], bd[moving]
        ys, xs = f.ys[moving], f.xs[moving]
        p1, q1 = p0 + fd, p0 + bd
        p2 = q2 = None
        dt_far_f = dt_far_b = tf
        if self.p.path == "spline":
            nn = idx.get(k + 2)
            p2 = self._chain(nxt, "fwd", p1)
            q2 = self._chain(prv, "bwd", q1)
            dt_far_f = self._period(nxt, nn) or tf if nxt is not None else tf
            pp = idx.get(k - 2)
            dt_far_b = self._period(prv, pp) or tb if prv is not None else tb
        m0f, m1f = tangents(p0, p1, q1, p2, mode=self.p.path, dt=tf, dt_other=tb, dt_far=dt_far_f)
        m0b, m1b = tangents(p0, q1, p1, q2, mode=self.p.path, dt=tb, dt_other=tf, dt_far=dt_far_b)
        if self.p.edge_motion == "across":
            # along a straight edge the motion only resamples it: dropped (tvtools.smear.edges)
            ff, fb = 0.5 * s / tf, 0.5 * s / tb  # the fraction of the way to each neighbour travelled in a half
            lengths = [fr * np.max([np.hypot(*v.T) for v in vs], axis=0)
                       for fr, vs in ((ff, (p1 - p0, m0f, m1f)), (fb, (q1 - p0, m0b, m1b)))]
            tx, ty, (wf, wb) = straight_weights(f.gray, xs, ys, (ff * (p1 - p0), fb * (q1 - p0)), self.range, lengths)
            p1, q1 = p0 + slide_off(p1 - p0, tx, ty, wf), p0 + slide_off(q1 - p0, tx, ty, wb)
            m0f, m1f = slide_off(m0f, tx, ty, wf), slide_off(m1f, tx, ty, wf)
            m0b, m1b = slide_off(m0b, tx, ty, wb), slide_off(m1b, tx, ty, wb)
            # a pixel that hardly travels during the shutter is copied (its blur is below the splat's own)
            keep = np.maximum(np.hypot(*(p1 - p0).T) * ff, np.hypot(*(q1 - p0).T) * fb) >= MIN_TRAVEL
            if not keep.any():
                self.stats.static_frames += 1
                return self._cast(f.data, f.data, None), f.t
            p0, p1, q1, m0f, m1f, m0b, m1b = (x[keep] for x in (p0, p1, q1, m0f, m1f, m0b, m1b))
            ys, xs = ys[keep], xs[keep]
        H, W, C = f.data.shape
        acc = np.zeros((H, W, C), np.float64)
        occ = np.zeros((H, W), np.float64)
        colours = f.data[ys, xs]
        w = self.p.weight
        splat(xs, ys, colours, np.concatenate([p1, m0f, m1f], 1), 0.5 * s / tf, 0.5 * s, w, True, self.fg, acc, occ,
              engine=self.p.engine)
        splat(xs, ys, colours, np.concatenate([q1, m0b, m1b], 1), 0.5 * s / tb, 0.5 * s, w, False, self.fg, acc,
              occ, engine=self.p.engine)
        mov = np.zeros((H, W), bool)
        mov[ys, xs] = True
        static = self._fill(f, prv, nxt, mov)
        out = compose(f.data, static, acc, occ, mov, s, dtype=np.float64)
        self.stats.seconds["smear"] += time.perf_counter() - t0
        return self._cast(out, f.data, (occ > 0) | mov), f.t

    def _fill(self, f: _Frame, prv: _Frame | None, nxt: _Frame | None, mov: np.ndarray) -> np.ndarray:
        """The static image S of Sec. 3.2 (what a moving pixel shows for the rest of the shutter): the
        background plate I_b at moving pixels (``fill="plate"``, the paper), the frame itself (``"frame"``),
        or (``"neighbours"``) what the previous or next frame shows at that pixel where it is static there
        (no moving pixel of theirs: the background observed, not estimated; the mean of both when both
        are), else the frame itself (the pixel is covered in both neighbours: the object's own interior,
        or a part of it that the threshold missed, stays there)."""
        if self.p.fill == "frame":
            return f.data
        if self.p.fill == "plate":
            return np.where(mov[..., None], self.plate, f.data)
        static = f.data.copy()
        if self.p.fill == "neighbours":
            acc = np.zeros(f.data.shape, np.float64)
            cnt = np.zeros(f.data.shape[:2], np.int32)
            for nb in (prv, nxt):
                if nb is not None:
                    vis = mov & ~nb.mask & (nb.labels == 0)
                    acc[vis] += nb.data[vis]
                    cnt += vis
            seen = cnt > 0
            static[seen] = acc[seen] / cnt[seen][:, None]
        return static

    def _chain(self, nb: _Frame | None, which: str, pts: np.ndarray) -> np.ndarray | None:
        """Positions two frames away: the neighbour's own motion looked up at ``pts`` (nearest pixel)."""
        if nb is None:
            return None
        m = nb.dense(which)
        H, W = m.shape[:2]
        ix, iy = np.rint(pts[:, 0]).astype(np.intp), np.rint(pts[:, 1]).astype(np.intp)
        ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
        d = np.full_like(pts, np.nan)
        d[ok] = m[iy[ok], ix[ok]]
        return pts + d

    def _cast(self, out: np.ndarray, src: np.ndarray, touched) -> np.ndarray:
        dt = self.dtype
        if dt.kind in "iu":
            info = np.iinfo(dt)
            res = np.clip(np.rint(out), info.min, info.max).astype(dt)
        else:
            res = out.astype(dt)
        return res[..., 0] if self._gray_in else res

    # -- the stream -------------------------------------------------------------

    def push(self, frame, t: float) -> list[tuple[np.ndarray, float]]:
        """Add frame ``count`` at time ``t`` (seconds); returns the outputs now complete."""
        raw = np.asarray(frame)
        if self.dtype is None:
            self.dtype = raw.dtype
        if self.range is None:
            self.range = default_range(raw.dtype)
        self._gray_in = raw.ndim == 2
        data = _as_float(raw)
        if data.shape != self.shape:
            raise InputError(f"frame {self.count} is {data.shape[1]}x{data.shape[0]}x{data.shape[2]}, "
                             f"the plate {self.shape[1]}x{self.shape[0]}x{self.shape[2]}")
        if not np.isfinite(data).all():
            raise InputError(f"frame {self.count} has {int((~np.isfinite(data)).sum())} NaN/Inf samples")
        t = float(t)
        if not math.isfinite(t) or (self._last_t is not None and not t > self._last_t):
            raise InputError(f"frame {self.count}: times must be finite and increasing (got {t} after "
                             f"{self._last_t})")
        self._last_t = t
        if self._setup.range != self.range:
            self._setup = TrackSetup(self.p, self.range, self.plate_gray, self.auto_fg)
            self._stream = next(_STREAMS)
        cur = self._segment(data, self.count, t)
        self.count += 1
        if self.window:
            prev = self.window[-1]
            # both directions of the pair at once (independent: each reads the two frames and writes its own
            # destinations and counts), each with half of the threads: the backward one in the worker process
            # (``parallel="process"``, once it has started), else in a thread
            st_f, st_b = Stats(), Stats()
            n = self._threads()
            if n > 1 and prev.blobs and cur.blobs:
                from . import workers

                fut = workers.submit(self._setup, cur, prev, n // 2, self._stream) if self.p.parallel == "process" else None
                if fut is not None:
                    try:
                        prev.fwd = self._track(prev, cur, st_f, n - n // 2)
                    except BaseException:
                        fut.discard()
                        raise
                    try:
                        cur.bwd, evidence, st = fut.result()
                    except EOFError:  # the worker died: this direction here
                        cur.bwd, evidence, st = *track_pair(self._setup, cur, prev, st_b, n), None
                    if st is not None:
                        st_b.add(st)
                    self._add_evidence(evidence, prev)
                else:
                    from concurrent.futures import ThreadPoolExecutor

                    with ThreadPoolExecutor(1) as pool:
                        fut = pool.submit(self._track, cur, prev, st_b, n // 2)
                        prev.fwd = self._track(prev, cur, st_f, n - n // 2)
                        cur.bwd = fut.result()
            else:
                prev.fwd = self._track(prev, cur, st_f)
                cur.bwd = self._track(cur, prev, st_b)
            for st in (st_f, st_b):
                self.stats.add(st)
            if self.p.consistency > 0:
                self._consistency(prev, cur)
        self.window.append(cur)
        out = []
        while self.next_out <= cur.index - self.lag:
            out.append(self._emit())
        return out

    def _emit(self):
        r = self._render(self.next_out)
        self.next_out += 1
        while self.window and self.window[0].index < self.next_out - 2:
            self.window.popleft()
        return r

    def finish(self) -> list[tuple[np.ndarray, float]]:
        """The remaining outputs (the last ``lag`` frames, with what is known of their motion)."""
        out = []
        while self.next_out < self.count:
            out.append(self._emit())
        return out


def smear(frames, times, shutter: float, *, background=None, plate: str = "mode", **params) -> np.ndarray:
    """Motion blur for stop-motion frames (paper 003).

    Parameters
    ----------
    frames : array_like (N, H, W) or (N, H, W, C)
        The frames, linear intensities, any numeric type.
    times : array_like (N,)
        Each frame's time in seconds (increasing).
    shutter : float
        The virtual shutter s in seconds, centred on each frame's time.
    background : array_like (H, W[, C]), optional
        The clean background plate; default estimated from ``frames`` by ``plate``.
    plate : {"mode", "median"}
        The estimate: the per-pixel temporal mode (default) or median
        (:func:`tvtools.smear.background.estimate_plate`).
    **params
        Any :class:`SmearParams` field (``path``, ``threshold``, ``weight``, ``foreground`` ...).

    Returns
    -------
    ndarray like ``frames``
        Frame k smeared over [t_k - s/2, t_k + s/2].

    Examples
    --------
    >>> import numpy as np
    >>> from tvtools.smear import smear
    >>> frames = np.zeros((3, 32, 48), np.float32)
    >>> for k in range(3):
    ...     frames[k, 10:20, 8 + 8 * k : 18 + 8 * k] = 1.0      # a square, 8 px right per frame
    >>> out = smear(frames, [0.0, 1.0, 2.0], 0.5, background=np.zeros((32, 48), np.float32), refine="none")
    >>> frames[1, 15, 14], frames[1, 15, 27]                 # the square covers columns 16..25
    (np.float32(0.0), np.float32(0.0))
    >>> bool(out[1, 15, 14] > 0.1 and out[1, 15, 27] > 0.1)   # streaks 2 px to both sides
    True
    """
    arr = np.asarray(frames)
    if arr.ndim not in (3, 4) or arr.shape[0] == 0:
        raise InputError(f"frames must be (N, H, W) or (N, H, W, C) with N >= 1, got shape {arr.shape}")
    times = np.asarray(times, np.float64).reshape(-1)
    if times.size != arr.shape[0]:
        raise InputError(f"{arr.shape[0]} frames but {times.size} times")
    if not np.isfinite(arr).all():
        raise InputError(f"{int((~np.isfinite(arr)).sum())} NaN/Inf samples in the frames")
    if background is None:
        vr = params.get("value_range")
        plate = bg.estimate_plate(arr, plate, threshold=params.get("threshold", bg.DEFAULT_THRESHOLD),
                                  value_range=vr if vr is not None else default_range(arr.dtype))
    else:
        plate = np.asarray(background)
    if plate.shape != arr.shape[1:]:
        raise InputError(f"the background is {plate.shape}, a frame {arr.shape[1:]}")
    sm = Smearer(plate, SmearParams(shutter=float(shutter), **params), dtype=arr.dtype)
    out = np.empty_like(arr)
    k = 0
    for i in range(arr.shape[0]):
        for o, _ in sm.push(arr[i], times[i]):
            out[k] = o
            k += 1
    for o, _ in sm.finish():
        out[k] = o
        k += 1
    return out


__all__ = ["InputError", "REFINE", "SmearParams", "Smearer", "Stats", "default_range", "smear"]
