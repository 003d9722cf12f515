"""The public API: :func:`tvl1_flow` (two frames) and :func:`aei_flow`
(short, long, short), with input checks, normalisation, presets and the
exposure-metadata helpers.

Conventions: arrays (row, column[, channel]); flow (H, W, 2) with [..., 0]
= dx and [..., 1] = dy in pixels; intensities linear; time in seconds for
metadata, and in units of the long exposure (0: its start, 1: its end) for
the AEI unknowns s, tau1, tau2 and the interpolation time t.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import threading
from dataclasses import dataclass, field

import numpy as np

from tvtools.frames.errors import UserError
from tvtools.openmp import GOMP_SPIN, quiet_spin  # noqa: F401  (re-exported: part of tv-aeiflow's API)

from . import morph as _morph
from .params import Params, preset
from .solver import SolveInfo

LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)


class InputError(UserError, ValueError):
    """Input images the solvers cannot take (shape, NaN/Inf, exposure metadata)."""


# -- inputs ------------------------------------------------------------------------

def to_gray(img, name: str = "image") -> np.ndarray:
    """(H, W) or (H, W, 1|3) array -> float32 (H, W) (Rec. 709 luminance for
    RGB). Raises :class:`InputError` for other shapes and for NaN/Inf."""
    a = np.asarray(img)
    if a.dtype.kind not in "fiub":
        raise InputError(f"{name}: expected a numeric array, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim == 3 and a.shape[2] == 3:
        a = a.astype(np.float32) @ LUMA
    elif a.ndim != 2:
        raise InputError(f"{name}: expected an (H, W) or (H, W, 3) image, got shape {a.shape}")
    a = a.astype(np.float32)
    if a.shape[0] < 2 or a.shape[1] < 2:
        raise InputError(f"{name}: {a.shape[1]}x{a.shape[0]} is too small for a flow field (at least 2x2)")
    if not np.isfinite(a).all():
        n = int(np.count_nonzero(~np.isfinite(a)))
        raise InputError(f"{name}: {n} NaN/Inf samples (flow needs finite intensities)")
    return np.ascontiguousarray(a)


def normalise(*images: np.ndarray) -> tuple[list[np.ndarray], float, float]:
    """Map all images jointly onto [0, 1] by their common minimum and
    maximum (so the parameters mean the same for any contrast); a constant
    input is only shifted. Returns (images, offset, scale) with
    normalised = (image - offset) / scale."""
    lo = min(float(a.min()) for a in images)
    hi = max(float(a.max()) for a in images)
    scale = hi - lo if hi - lo > 1e-12 else 1.0
    return [((a - lo) / scale).astype(np.float32) for a in images], lo, scale


def _same_shape(*arrays):
    shapes = {a.shape for a in arrays}
    if len(shapes) != 1:
        raise InputError(f"the images differ in size: {', '.join(f'{s[1]}x{s[0]}' for s in shapes)}")


def auto_threads() -> int:
    """The default thread count: all the cores Numba may use. The solvers
    then choose per pyramid level between these and one thread by timing a
    warp of each (:class:`~tvtools.aeiflow.solver.ThreadTuner`), so a busy
    machine costs at most one slower warp per level. (An earlier default,
    the cores less the 1-minute load average, counted a long run's own
    threads as load and fell back to one thread on an idle machine.)"""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


@contextlib.contextmanager
def _threads(n: int | None):
    quiet_spin()
    import numba

    n = auto_threads() if not n else n
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


_SOLVE_LOCK = threading.Lock()


def _exclusive(backend: str):
    """The guard of :func:`tvl1_flow`'s GIL-free kernels: nothing where Numba's threading layer lets several
    Python threads enter parallel regions at once (omp, tbb: :func:`~tvtools.aeiflow._kernels.concurrent_safe`);
    elsewhere (workqueue) one solve at a time, process-wide."""
    if backend != "numba":
        return contextlib.nullcontext()
    from . import _kernels

    return contextlib.nullcontext() if _kernels.concurrent_safe() else _SOLVE_LOCK


def _params(mode: str, name: str, overrides: dict) -> Params:
    try:
        p = preset(mode, name).replace(**overrides)
        p.check()
    except ValueError as exc:
        raise InputError(str(exc)) from None
    return p


# -- two frames ----------------------------------------------------------------------

def tvl1_flow(i0, i1, *, preset: str = "balanced", alpha: float | None = None, theta: float | None = None,
              levels: int | None = None, factor: float | None = None, max_motion: float | None = None,
              warps: int | None = None, iterations: int | None = None, tol: float | None = None,
              median: int | None = None, edge: float | None = None, init=None, threads: int | None = None,
              backend: str = "numba", return_info: bool = False):
    """Dense optical flow from ``i0`` to ``i1`` by TV-L1 (Zach, Pock, Bischof 2007).

    Minimises ``int |i1(x + u(x)) - i0(x)| + alpha |grad u| dx`` (TV of each
    component; optionally weighted by image edges) coarse-to-fine, with
    warping, the thresholding step and Chambolle's dual TV step, a median
    filter after each warp (Wedel et al.) and early stopping.

    Parameters
    ----------
    i0, i1 : array_like (H, W) or (H, W, 3)
        The two frames, any numeric type (RGB is reduced to luminance).
        Both are mapped jointly onto [0, 1] first, so ``alpha`` does not
        depend on the units.
    preset : {"fast", "balanced", "accurate", "paper"}
        Iteration budgets; the keyword arguments below override it.
    alpha : float
        TV weight (default 1/40).
    theta : float
        Coupling of the alternating scheme (default 0.3).
    levels : int
        Pyramid depth (default: from the size and ``max_motion``).
    factor : float
        Pyramid scale factor (default 0.5).
    max_motion : float
        Expected largest motion in px (chooses the depth; default: as deep as the size allows).
    warps, iterations : int
        Warps per level and inner iterations per warp (upper bounds; both stop early).
    tol : float
        Inner loop stop: RMS update below ``tol`` px.
    median : int
        Median filter radius after each warp (0: none; default 2, a 5x5 median).
    edge : float
        Edge weighting of the TV, g = exp(-edge |grad i0|^0.8) (0: plain TV).
    init : ndarray (H, W, 2), optional
        Initial flow (e.g. the previous frame's).
    threads : int, optional
        Numba threads, at most (default: :func:`auto_threads`, all cores; per pyramid level the solver
        falls back to one thread where a timed warp shows that is faster).
    backend : {"numba", "numpy"}
        ``numpy`` runs the plain references (slow; for tests).
    return_info : bool
        Also return a :class:`~tvtools.aeiflow.solver.SolveInfo` (per level:
        warps, iterations, fraction of tiles visited, seconds).

    Returns
    -------
    ndarray (H, W, 2) float32
        (dx, dy) in pixels: pixel (r, c) of ``i0`` moves to (c + dx, r + dy) in ``i1``.

    Examples
    --------
    >>> import numpy as np
    >>> from tvtools.aeiflow import tvl1_flow
    >>> rng = np.random.default_rng(0)
    >>> a = rng.random((64, 64)).astype(np.float32)
    >>> b = np.roll(a, 2, axis=1)                 # content moves 2 px right
    >>> flow = tvl1_flow(a, b)
    >>> bool(abs(np.median(flow[..., 0]) - 2) < 0.1)
    True
    """
    from .solver import solve_tvl1

    a = to_gray(i0, "first image")
    b = to_gray(i1, "second image")
    _same_shape(a, b)
    p = _params("tvl1", preset, dict(alpha=alpha, theta=theta, levels=levels, factor=factor,
                                      max_motion=max_motion, warps=warps, iterations=iterations, tol=tol,
                                      median=median, edge=edge))
    if init is not None:
        init = np.asarray(init, np.float32)
        if init.shape != a.shape + (2,) or not np.isfinite(init).all():
            raise InputError(f"init must be a finite ({a.shape[0]}, {a.shape[1]}, 2) flow")
    (a, b), _, _ = normalise(a, b)
    with _exclusive(backend), _threads(threads):
        flow, info = solve_tvl1(a, b, p, init=init, kernels=backend)
    flow = np.nan_to_num(flow, nan=0.0, posinf=0.0, neginf=0.0)
    return (flow, info) if return_info else flow


# -- short, long, short -------------------------------------------------------------

@dataclass
class AEIFlow:
    """The result of :func:`aei_flow`.

    Attributes
    ----------
    w1, w2 : ndarray (H, W, 2) float32
        The linear motion paths (Eq. 8), (dx, dy) px per long exposure, on
        the long image's grid: B-pixel x saw the point at x - t w1 of I1
        and the point at x + t w2 of I2.
    s : ndarray (H, W) float32
        Moment of occlusion in [0, 1] (long-exposure time): x shows the I1
        object before s and the I2 object after it.
    forward, backward : ndarray (H, W, 2) float32
        Displacements I1 -> I2 (on I1's grid) and I2 -> I1 (on I2's grid),
        obtained by morphing the paths.
    tau1, tau2 : float
        The gaps, in units of the long exposure.
    """

    w1: np.ndarray
    w2: np.ndarray
    s: np.ndarray
    forward: np.ndarray
    backward: np.ndarray
    tau1: float
    tau2: float
    params: Params
    info: SolveInfo = field(default_factory=SolveInfo)
    gain: float = 1.0

    def interpolate(self, short1, short2, t: float, occlusion: bool = True) -> np.ndarray:
        """The frame at normalised time ``t`` (Eq. 9): 0 is the start of the
        long exposure, 1 its end, -tau1 the first short image and 1 + tau2
        the second. ``short1``, ``short2``: the short images in any units,
        (H, W) or (H, W, C); returns float32 of that shape. ``occlusion=False``
        blends the two warps by time instead of switching at s."""
        a = np.asarray(short1, np.float32)
        b = np.asarray(short2, np.float32)
        if a.shape[:2] != self.s.shape or b.shape != a.shape:
            raise InputError(f"interpolation needs two {self.s.shape[1]}x{self.s.shape[0]} images of one shape")
        if not np.isfinite(t):
            raise InputError("the interpolation time must be finite")
        return _morph.interpolate(a, b, self.w1, self.w2, self.s, float(t), self.tau1, self.tau2, occlusion)

    def time_fraction(self, t: float) -> float:
        """Normalised time ``t`` -> fraction of the way from I1 (0) to I2 (1)."""
        return (t + self.tau1) / (1.0 + self.tau1 + self.tau2)

    def arrays(self) -> dict[str, np.ndarray]:
        """The npz entries: w1, w2, s, forward, backward, tau (tau1, tau2), gain, params (JSON)."""
        return {"w1": self.w1, "w2": self.w2, "s": self.s, "forward": self.forward, "backward": self.backward,
                "tau": np.array([self.tau1, self.tau2]), "gain": np.array(self.gain),
                "params": np.array(json.dumps(dataclasses.asdict(self.params)))}


def aei_flow(short1, long, short2, *, tau1: float = 0.0, tau2: float = 0.0, long_gain: float = 1.0,
             preset: str = "balanced", alpha: float | None = None, beta: float | None = None,
             lam: float | None = None, theta: float | None = None, levels: int | None = None,
             factor: float | None = None, max_motion: float | None = None, warps: int | None = None,
             iterations: int | None = None, tol: float | None = None, s_step: str | None = None,
             edge: float | None = None, occ_refine: bool | None = None, threads: int | None = None,
             backend: str = "numba") -> AEIFlow:
    """Motion fields and occlusion timing from alternate exposure images
    (Sellent, Eisemann, Goldluecke, Cremers, Magnor).

    Minimises Eq. 13, ``int rho1 + lam rho2 + alpha (|grad w1| + |grad w2|)
    + beta |grad s| dx``, where rho1 compares the long image with the one
    predicted from the short images along linear paths with the occlusion
    time s and the gaps (Eq. 7, 8, 10) and rho2 is brightness constancy at
    the moment s (Eq. 11); coarse to fine (s = 0.5, w = 0 at the coarsest
    level), warping, and the alternating TV-L1 scheme for w1, w2 and s in
    turn (pointwise step by descent on the regularised L1, eps = 0.001, or
    an exact search over s; TV step by Chambolle's dual method).

    Parameters
    ----------
    short1, long, short2 : array_like (H, W) or (H, W, 3)
        The short exposure before, the long exposure, the short exposure
        after; linear intensities, brightness-matched (a static scene looks
        the same in all three; see ``long_gain``). RGB is reduced to
        luminance. All three are mapped jointly onto [0, 1].
    tau1, tau2 : float
        Gap between the first short image and the start of the long
        exposure, and between its end and the second short image, in units
        of the long exposure (:func:`gaps_from_meta` computes them).
    long_gain : float
        Factor applied to the long image first (:func:`long_gain_from_meta`).
    preset : {"fast", "balanced", "accurate", "paper"}
        ``paper``: 5 levels, 10 warps, 10 iterations, no early stops, the
        descent for s.
    alpha, beta, lam : float
        Weights of Eq. 13 (defaults 0.01, 0.1, 0.2; paper ranges (0, 0.1],
        [0, 0.5], (0, 1]).
    theta, levels, factor, max_motion, warps, iterations, tol
        As for :func:`tvl1_flow`; ``max_motion`` is per long exposure.
    edge : float
        Edge weighting of the TV: w1's by exp(-edge |grad I1|^0.8), w2's by
        I2's, looked up along the paths across the gaps, and only where the
        gap is at most 0.05 long exposures (default 3 in fast and balanced,
        0 in accurate and paper; 0: plain TV).
    s_step : {"search", "descent"}
        Pointwise step of s: exact minimisation of the (not linearised)
        data term over a grid of s values refined between grid points, or
        the paper's descent on the linearised, regularised L1.
    occ_refine : bool
        The occlusion post-pass after the solve (default: on in ``accurate``
        only; :mod:`tvtools.aeiflow.occlusion_refine`): fills the unseen part
        of each path, re-decides the tiles where the forward field fails the
        photometric test by Eq. 13, verified geodesic fill; skipped when a
        gap exceeds 0.05 long exposures.
    threads : int, optional
        Numba threads, at most (default: :func:`auto_threads`; as for :func:`tvl1_flow`).

    Returns
    -------
    AEIFlow
        w1, w2, s, forward, backward, tau1, tau2 and the solver's stats.
    """
    from .solver import solve_aei

    a = to_gray(short1, "first short image")
    b = to_gray(long, "long image")
    c = to_gray(short2, "second short image")
    _same_shape(a, b, c)
    for name, v in (("tau1", tau1), ("tau2", tau2)):
        if not (np.isfinite(v) and 0 <= v <= 100):
            raise InputError(f"{name} must be a gap in units of the long exposure in [0, 100], got {v}")
    if not (np.isfinite(long_gain) and long_gain > 0):
        raise InputError(f"the long image's gain factor must be positive, got {long_gain}")
    p = _params("aei", preset, dict(alpha=alpha, beta=beta, lam=lam, theta=theta, levels=levels, factor=factor,
                                     max_motion=max_motion, warps=warps, iterations=iterations, tol=tol,
                                     s_step=s_step, edge=edge, occ_refine=occ_refine))
    if p.s_step not in ("search", "descent"):
        raise InputError(f"s_step must be search or descent, got {p.s_step!r}")
    (a, b, c), _, _ = normalise(a, b * np.float32(long_gain), c)
    with _threads(threads):
        st, info = solve_aei(a, b, c, float(tau1), float(tau2), p, kernels=backend)
    w1 = np.nan_to_num(np.stack([st.w1x, st.w1y], axis=-1))
    w2 = np.nan_to_num(np.stack([st.w2x, st.w2y], axis=-1))
    s = np.clip(np.nan_to_num(st.s, nan=0.5), 0, 1)
    if p.occ_refine:
        from .occlusion_refine import refine

        with _threads(threads):
            w1, w2, s, fw, bw = refine(a, b, c, w1, w2, s, float(tau1), float(tau2), p, kernels=backend)
    else:
        fw, bw = _morph.morph_fields(a, c, w1, w2, s, float(tau1), float(tau2))
    return AEIFlow(w1, w2, s, fw, bw, float(tau1), float(tau2), p, info, float(long_gain))


# -- exposure metadata ------------------------------------------------------------------

def gaps_from_meta(short1, long, short2) -> tuple[float, float]:
    """(tau1, tau2) from three frames' metadata (``FrameMeta`` or anything
    with ``t_start``/``t_end`` in seconds): the short exposures count as
    instants at their mid-exposure times, so tau1 = (long.t_start -
    mid(short1)) / T and tau2 = (mid(short2) - long.t_end) / T with T the
    long exposure. :class:`InputError` if the exposures overlap or are out
    of order."""
    t_long = long.t_end - long.t_start
    if not t_long > 0:
        raise InputError(f"the long frame's exposure window [{long.t_start}, {long.t_end}] is empty")
    m1 = 0.5 * (short1.t_start + short1.t_end)
    m2 = 0.5 * (short2.t_start + short2.t_end)
    tau1 = (long.t_start - m1) / t_long
    tau2 = (m2 - long.t_end) / t_long
    if tau1 < -1e-9 or tau2 < -1e-9:
        raise InputError("the short exposures must end before and start after the long one "
                         f"(short1 mid {m1:.6g} s, long [{long.t_start:.6g}, {long.t_end:.6g}] s, short2 mid {m2:.6g} s)")
    return max(0.0, tau1), max(0.0, tau2)


def long_gain_from_meta(short1, long, short2) -> float:
    """Factor that brings the long frame to the short frames' brightness,
    from exposure times and gains: a frame's value is proportional to
    gain x exposure time x scene intensity, so the factor is
    mean(gain_s T_s) / (gain_l T_l) (1 for gain-compensated programs such
    as tv-capture's ``alternate``)."""
    def light(m):
        return m.gain * (m.t_end - m.t_start)

    den = light(long)
    num = 0.5 * (light(short1) + light(short2))
    if not (den > 0 and num > 0):
        raise InputError("exposure times and gains must be positive to normalise the long image")
    return num / den
