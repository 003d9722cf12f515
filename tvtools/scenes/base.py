"""The :class:`Scene` interface every synthetic scene implements.

Conventions
-----------
* Images are float64 arrays of shape (H, W) (mono) or (H, W, 3) (RGB),
  indexed (row, column[, channel]), linear intensity in [0, 1].
* Continuous image coordinates: x to the right, y down, in pixels; pixel
  (row r, column c) covers [c, c + 1] x [r, r + 1] and its centre is
  (x, y) = (c + 0.5, r + 0.5).
* Time t is in seconds (float64).
* Flow is (dx, dy) in pixels, stored as (H, W, 2) with ``[..., 0] = dx``.
* Exposures are time AVERAGES over the time the shutter is open (so a
  static scene looks the same at any exposure length); pass
  ``integral=True`` for the integral (average x open time, in
  intensity x seconds), which is what a sensor collects.
* ``roi=(x, y, w, h)`` restricts any result to a window of the frame
  (pixel coordinates as above; results are (h, w, ...)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .params import Param, SceneError, SceneInfo
from .quadrature import adaptive_average, panels_for, unknown_rects

#: Half a least significant bit of 16-bit output (full scale 1): the default exposure tolerance.
HALF_LSB16 = 0.5 / 65535
#: Refinement limit of the exposure quadrature (panels per window).
MAX_PANELS = 1 << 15
#: Fewest panels of the first quadrature level (see :data:`tvtools.scenes._kernels.MIN_PANELS`).
MIN_PANELS = 4

COMMON = (
    Param("width", "int", 256, "frame width in pixels", minimum=1, maximum=65536),
    Param("height", "int", 240, "frame height in pixels", minimum=1, maximum=65536),
    Param("seed", "int", 0, "seed of the procedural textures and random layout", minimum=0),
)


@dataclass
class ExposureInfo:
    """How an exposure was computed.

    Attributes
    ----------
    method : str
        ``"analytic"`` (closed form), ``"romberg"`` (adaptive supersampling) or
        ``"mixed"`` (closed form where the scene allows, supersampled elsewhere).
    error : float
        Estimated maximum absolute error over the pixels (intensity units of the
        returned array; for ``integral=True`` multiplied by the open time).
        Analytic results report a float64 rounding bound.
    samples : int
        Largest number of rendered time samples of any pixel (0 for analytic).
    mean_samples : float
        Mean number of time samples per pixel.
    converged : bool
        False when some pixel hit the refinement limit before meeting ``tol``.
    tol : float
        The requested tolerance.
    """

    method: str
    error: float
    samples: int
    mean_samples: float
    converged: bool
    tol: float


@dataclass
class Occlusion:
    """Ground-truth occlusion between two times, in the frame at ``t0``.

    Attributes
    ----------
    mask : ndarray of bool, shape (H, W)
        The surface point seen at the pixel at ``t0`` is hidden behind another
        surface at ``t1`` (still inside the frame).
    outside : ndarray of bool, shape (H, W)
        The surface point has left the frame (or ROI) at ``t1``.
    time : ndarray of float64, shape (H, W)
        Moment of occlusion in seconds (the point stays hidden from then until
        ``t1``) where ``mask``; NaN elsewhere or where the scene cannot say.
    t0, t1 : float
        The two times (``t1 < t0`` gives disocclusion seen backwards).
    """

    mask: np.ndarray
    outside: np.ndarray
    time: np.ndarray
    t0: float
    t1: float

    @property
    def valid(self) -> np.ndarray:
        """Pixels whose flow is observable at both times: ``~mask & ~outside``."""
        return ~self.mask & ~self.outside


def normalise_code(code) -> np.ndarray:
    """``"0110"`` or ``[0, 1, 1, 0]`` -> bool array of the slots."""
    if isinstance(code, str):
        s = code.strip()
        if not s or set(s) - {"0", "1"}:
            raise SceneError(f"code {code!r} is not a string of 0 and 1")
        return np.array([c == "1" for c in s])
    arr = np.asarray(code)
    if arr.ndim != 1 or arr.size == 0 or not np.isin(arr, (0, 1)).all():
        raise SceneError(f"code {code!r} is not a sequence of 0 and 1")
    return arr.astype(bool)


def code_windows(t0: float, frame_time: float, code) -> list[tuple[float, float]]:
    """Open windows ``[(start, end), ...]`` (seconds) of a binary code over ``frame_time``.

    Slot ``i`` of an N-slot code covers ``[t0 + i T/N, t0 + (i + 1) T/N]``;
    runs of consecutive open slots become one window.
    """
    bits = normalise_code(code)
    n = bits.size
    out = []
    i = 0
    while i < n:
        if bits[i]:
            j = i
            while j + 1 < n and bits[j + 1]:
                j += 1
            out.append((t0 + frame_time * i / n, t0 + frame_time * (j + 1) / n))
            i = j + 1
        else:
            i += 1
    return out


class Scene:
    """A deterministic synthetic scene with ground truth.

    Subclasses set ``name``, ``summary``, ``PARAMS`` and implement
    :meth:`_setup` and :meth:`_render_block`; they may add closed forms
    (:meth:`_exposure_exact`, :meth:`_exposure_plan`) and ground truth
    (:meth:`_track`, :meth:`_surface_ids`, :meth:`mixed`).

    Parameters
    ----------
    **params
        Values (typed, or strings as from ``--param key=value``) of the
        parameters the scene declares in ``PARAMS``; see
        :func:`tvtools.scenes.list_scenes`.
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    PARAMS: ClassVar[tuple[Param, ...]] = COMMON
    #: Motion (pixels) allowed between the first level's time samples (see quadrature).
    SAMPLE_STEP: ClassVar[float] = 0.5
    #: Use the scene's fast exposure method where it has one (False: always the generic Romberg
    #: path of :mod:`tvtools.scenes.quadrature`, the reference the fast methods are tested against).
    _fast: bool = True

    def __init__(self, **params: Any):
        known = {p.name: p for p in self.PARAMS}
        unknown = sorted(set(params) - set(known))
        if unknown:
            raise SceneError(
                f"scene {self.name!r} has no parameter {', '.join(unknown)} (it has: {', '.join(known)})"
            )
        self.params: dict[str, Any] = {
            k: (p.parse(params[k]) if k in params else p.default) for k, p in known.items()
        }
        self.width = int(self.params.get("width", 256))
        self.height = int(self.params.get("height", 240))
        self.channels = 1
        self._setup()

    # -- description -------------------------------------------------------

    @classmethod
    def info(cls) -> SceneInfo:
        return SceneInfo(cls.name, cls.summary, tuple(cls.PARAMS))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.width, self.height)

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of a rendered frame: (H, W) or (H, W, 3)."""
        return (self.height, self.width) if self.channels == 1 else (self.height, self.width, self.channels)

    def describe(self) -> dict[str, Any]:
        """JSON-compatible ``{"scene": name, "params": {...}}`` for stream metadata."""
        return {"scene": self.name, "params": dict(self.params)}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"

    # -- hooks for subclasses ----------------------------------------------

    def _setup(self) -> None:
        """Build textures and layout from ``self.params`` (deterministically)."""

    def _render_block(self, ts: np.ndarray, region: tuple[int, int, int, int]) -> np.ndarray:
        """Instantaneous images, shape (len(ts), r1 - r0, c1 - c0, channels), for rows r0:r1, cols c0:c1."""
        raise NotImplementedError

    def _exposure_exact(self, t0: float, t1: float, region) -> np.ndarray | None:
        """Closed-form time average over [t0, t1] on ``region`` (h, w, C), or None."""
        return None

    def _exposure_fast(self, t0: float, t1: float, region, tol: float, base: np.ndarray, known: np.ndarray):
        """Fill the pixels of ``base`` that ``known`` leaves open by a fast scene-specific method.

        Returns (err (h, w), samples (h, w), converged) or None (then the generic Romberg path runs).
        """
        return None

    def _exposure_plan(self, t0: float, t1: float, region):
        """(base, known): ``base`` (h, w, C) holds the exact average where ``known`` (h, w) is True.

        Either may be None (nothing known); the other pixels are integrated numerically.
        """
        return None, None

    def speed_bound(self, t0: float, t1: float) -> float:
        """Upper bound of the image-plane speed (px/s) of anything visible during [t0, t1]."""
        return 0.0

    def _track(self, t0: float, region):
        """The surface points seen at the pixel centres of ``region`` at ``t0``.

        Returns ``ids`` (N,) int (which surface each pixel sees; pixels in
        row-major order) and ``anchor``, a tuple of arrays with leading axis N
        that :meth:`_move` understands (e.g. the points in object coordinates).
        """
        r0, r1, c0, c1 = region
        yy, xx = np.mgrid[r0:r1, c0:c1]
        x = (xx + 0.5).ravel()
        return np.zeros(x.size, int), (x, (yy + 0.5).ravel())

    def _move(self, anchor, ts):
        """Positions (xs, ys) in pixels of the anchored points at times ``ts``.

        ``ts`` broadcasts against the points: shape (nt, 1) gives (nt, N), shape (N,) one time per point.
        """
        x, y = anchor
        shape = np.broadcast_shapes(np.shape(ts), x.shape)
        return np.broadcast_to(x, shape), np.broadcast_to(y, shape)

    def _surface_ids(self, xs: np.ndarray, ys: np.ndarray, ts) -> np.ndarray:
        """Id of the surface visible at points (xs, ys) at times ``ts`` (broadcast against the points)."""
        return np.zeros(np.shape(xs), int)

    # -- regions -----------------------------------------------------------

    def _region(self, roi) -> tuple[int, int, int, int]:
        if roi is None:
            return (0, self.height, 0, self.width)
        x, y, w, h = (int(v) for v in roi)
        if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > self.width or y + h > self.height:
            raise SceneError(f"roi {roi} is not inside the {self.width}x{self.height} frame")
        return (y, y + h, x, x + w)

    def _out(self, arr: np.ndarray) -> np.ndarray:
        return arr[..., 0] if self.channels == 1 else arr

    # -- rendering -----------------------------------------------------------

    def render(self, t: float, *, roi=None) -> np.ndarray:
        """The instantaneous image at time ``t``.

        Parameters
        ----------
        t : float
            Time in seconds.
        roi : tuple of int, optional
            (x, y, w, h) window; default the whole frame.

        Returns
        -------
        ndarray of float64, shape (H, W) or (H, W, 3)
            Linear intensity in [0, 1] (each scene documents its pixel response).
        """
        return self._out(self._render_block(np.array([float(t)]), self._region(roi))[0])

    def render_many(self, ts, *, roi=None) -> np.ndarray:
        """Instantaneous images at each time of ``ts``: shape (n, H, W) or (n, H, W, 3)."""
        ts = np.asarray(ts, float).ravel()
        return self._out(self._render_block(ts, self._region(roi)))

    # -- exposures -----------------------------------------------------------

    def _average(self, t0, t1, region, tol, samples=None):
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        exact = self._exposure_exact(t0, t1, region)
        if exact is not None:
            return exact, ExposureInfo("analytic", 1e-14, 0, 0.0, True, tol)
        base, known = self._exposure_plan(t0, t1, region)
        if samples is None and self._fast and base is not None and known is not None:
            fast = self._exposure_fast(t0, t1, region, tol, base, known)
            if fast is not None:
                err, nsamp, ok = fast
                emax = float(err.max(initial=0.0))
                method = "analytic" if known.all() else "mixed"
                return base, ExposureInfo(method, emax, int(nsamp.max(initial=0)),
                                          float(nsamp.mean()) if nsamp.size else 0.0, bool(ok and emax <= tol), tol)
        out = np.zeros((h, w, self.channels)) if base is None else base
        if known is None:
            known = np.zeros((h, w), bool)
        rects = unknown_rects(known, (r0, c0))
        err = np.zeros((h, w))
        nsamp = np.zeros((h, w), int)
        ok = True
        if samples is not None:
            # a fixed rule: the adaptive scheme from one panel up to exactly ``samples`` panels
            if samples < 2 or samples & (samples - 1):
                raise SceneError(f"samples={samples} is not a power of two >= 2")
            first, max_panels, tol_eff = 1, int(samples), -1.0
        else:
            # at least MIN_PANELS: with one or two panels a smooth S-shaped profile can fool the estimate
            first = max(MIN_PANELS, panels_for(self.speed_bound(t0, t1), t1 - t0, self.SAMPLE_STEP))
            max_panels, tol_eff = MAX_PANELS, tol
        for rect in rects:
            ok &= adaptive_average(
                self._render_block,
                t0,
                t1,
                rect,
                self.channels,
                tol=tol_eff,
                n_min=first,
                max_panels=max_panels,
                out=out,
                err=err,
                samples=nsamp,
                origin=(r0, c0),
                known=known,
            )
        method = "romberg" if base is None else ("analytic" if known.all() else "mixed")
        if samples is not None:
            ok = bool(err.max(initial=0.0) <= tol)
        return out, ExposureInfo(method, float(err.max(initial=0.0)), int(nsamp.max(initial=0)),
                                 float(nsamp.mean()) if nsamp.size else 0.0, bool(ok), tol)

    def exposure(self, t0: float, t1: float, *, tol: float = HALF_LSB16, integral: bool = False,
                 info: bool = False, roi=None, samples: int | None = None):
        """The exposure of a box shutter open over ``[t0, t1]``.

        Closed form where the scene has one, else adaptive Romberg
        supersampling until the estimated error of every pixel is at most
        ``tol`` (see :mod:`tvtools.scenes.quadrature`).

        Parameters
        ----------
        t0, t1 : float
            Shutter opening and closing times in seconds (``t1 >= t0``;
            ``t1 == t0`` is a point sample, i.e. :meth:`render`).
        tol : float
            Error bound of the average (default half an LSB of 16-bit output, 0.5/65535).
        integral : bool
            Return the integral over the window (average x (t1 - t0)) instead of the average.
        info : bool
            Also return an :class:`ExposureInfo`.
        roi : tuple of int, optional
            (x, y, w, h) window.
        samples : int, optional
            Testing aid: refine every pixel from one panel to exactly this many (a power of two >= 2;
            samples + 1 time samples), without the resolution rule or early stops; ``info.error``
            is then the Romberg estimate at that level (against half as many panels).

        Returns
        -------
        ndarray of float64, shape (H, W) or (H, W, 3)
            Time average (or integral) of the linear intensity.
        ExposureInfo
            Only with ``info=True``.
        """
        t0, t1 = float(t0), float(t1)
        if not t1 >= t0:
            raise SceneError(f"exposure window [{t0}, {t1}] ends before it starts")
        region = self._region(roi)
        if t1 == t0:
            img = self._render_block(np.array([t0]), region)[0]
            inf = ExposureInfo("analytic", 0.0, 1, 1.0, True, tol)
        else:
            img, inf = self._average(t0, t1, region, tol, samples)
        if integral:
            img = img * (t1 - t0)
            inf.error *= t1 - t0
        img = self._out(img)
        return (img, inf) if info else img

    def exposure_windows(self, windows, *, tol: float = HALF_LSB16, integral: bool = False,
                         info: bool = False, roi=None):
        """Exposure of a shutter open over several disjoint windows (a box with gaps).

        Parameters
        ----------
        windows : sequence of (t_start, t_end)
            Open intervals in seconds; zero-length ones are ignored.
        tol, integral, info, roi
            As for :meth:`exposure`. The average is weighted by window length
            (the integral over all windows divided by the total open time), so its
            error is at most the largest window's.
        """
        wins = [(float(a), float(b)) for a, b in windows]
        for a, b in wins:
            if not b >= a:
                raise SceneError(f"exposure window [{a}, {b}] ends before it starts")
        wins = [(a, b) for a, b in wins if b > a]
        region = self._region(roi)
        total = sum(b - a for a, b in wins)
        if total == 0:
            if not integral:
                raise SceneError("the shutter is never open (no window of positive length)")
            h, w = region[1] - region[0], region[3] - region[2]
            img = self._out(np.zeros((h, w, self.channels)))
            return (img, ExposureInfo("analytic", 0.0, 0, 0.0, True, tol)) if info else img
        acc = None
        infos = []
        for a, b in wins:
            img, inf = self._average(a, b, region, tol)
            acc = img * (b - a) if acc is None else acc + img * (b - a)
            infos.append((inf, b - a))
        methods = {i.method for i, _ in infos}
        err = sum(i.error * d for i, d in infos)
        merged = ExposureInfo(
            methods.pop() if len(methods) == 1 else "mixed",
            err if integral else err / total,
            max(i.samples for i, _ in infos),
            sum(i.mean_samples for i, _ in infos),
            all(i.converged for i, _ in infos),
            tol,
        )
        img = self._out(acc if integral else acc / total)
        return (img, merged) if info else img

    def exposure_coded(self, t0: float, frame_time: float, code, *, tol: float = HALF_LSB16,
                       integral: bool = False, info: bool = False, roi=None):
        """Exposure of a binary shutter code: N slots of ``frame_time / N`` starting at ``t0``.

        Parameters
        ----------
        t0 : float
            Start of the frame in seconds.
        frame_time : float
            Length of the frame in seconds (all N slots).
        code : str or sequence of {0, 1}
            Open (1) and closed (0) slots, e.g. ``"0110"``.
        tol, integral, info, roi
            As for :meth:`exposure`; the average is over the open slots only, the
            integral is what the sensor collects over the frame.
        """
        if not frame_time > 0:
            raise SceneError(f"frame time {frame_time} is not positive")
        return self.exposure_windows(code_windows(float(t0), float(frame_time), code), tol=tol,
                                     integral=integral, info=info, roi=roi)

    # -- ground truth ------------------------------------------------------

    def flow(self, t0: float, t1: float, *, roi=None) -> np.ndarray:
        """Ground-truth flow from ``t0`` to ``t1``.

        Returns
        -------
        ndarray of float64, shape (H, W, 2)
            (dx, dy) in pixels: the surface point seen at the centre of pixel
            (r, c) at ``t0`` is at (c + 0.5 + dx, r + 0.5 + dy) at ``t1``. At
            anti-aliased boundaries the point is that of the surface in front
            whose outline contains the pixel centre.
        """
        region = self._region(roi)
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        _, anchor = self._track(float(t0), region)
        xs, ys = self._move(anchor, np.float64(t1))
        yy, xx = np.mgrid[r0:r1, c0:c1]
        return np.stack([xs.reshape(h, w) - (xx + 0.5), ys.reshape(h, w) - (yy + 0.5)], axis=-1)

    def occlusion(self, t0: float, t1: float, *, roi=None, samples: int = 64) -> Occlusion:
        """Which surface points seen at ``t0`` are hidden or gone at ``t1``, and when they got hidden.

        The visibility of each tracked point is checked at ``samples + 1``
        equally spaced times; the moment of occlusion is then refined by
        bisection to (t1 - t0) * 2**-30 (a visibility change shorter than one
        sample spacing can be missed).

        Returns
        -------
        Occlusion
            Masks of shape (H, W) in the frame at ``t0``.
        """
        t0, t1 = float(t0), float(t1)
        region = self._region(roi)
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        ts = np.linspace(t0, t1, samples + 1)
        ids, anchor = self._track(t0, region)
        xs, ys = self._move(anchor, ts[:, None])
        vis = self._surface_ids(xs, ys, ts[:, None]) == ids[None, :]
        x1, y1 = xs[-1], ys[-1]
        outside = (x1 < c0) | (x1 > c1) | (y1 < r0) | (y1 > r1)
        mask = ~vis[-1] & ~outside
        when = np.full(ids.size, np.nan)
        idx = np.flatnonzero(mask)
        if idx.size and t1 != t0:
            # last sample at which the point was visible: it got hidden in the following interval
            v = vis[:, idx]
            last = v.shape[0] - 1 - np.argmax(v[::-1], axis=0)
            visible_once = v.any(axis=0)
            lo = ts[np.minimum(last, samples)]
            hi = ts[np.minimum(last + 1, samples)]
            sub_ids = ids[idx]
            sub_anchor = tuple(a[idx] for a in anchor)
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                mx, my = self._move(sub_anchor, mid)
                seen = self._surface_ids(mx, my, mid) == sub_ids
                lo = np.where(seen, mid, lo)
                hi = np.where(seen, hi, mid)
            when[idx] = np.where(visible_once, 0.5 * (lo + hi), np.nan)
        return Occlusion(mask.reshape(h, w), outside.reshape(h, w), when.reshape(h, w), t0, t1)

    def mixed(self, t: float, *, roi=None) -> np.ndarray:
        """Pixels whose value blends two surfaces at ``t`` (anti-aliased boundaries): bool (H, W)."""
        r0, r1, c0, c1 = self._region(roi)
        return np.zeros((r1 - r0, c1 - c0), bool)

