"""The coarse-to-fine TV-L1 solvers: two-frame (Zach et al.) and AEI (Sellent et al.).

Both share the pyramid, the warping loop, Chambolle's dual TV step, the
stopping rules and the tile skipping; they differ in the pointwise step:
Zach's closed-form thresholding for the single linearised residual of two
frames, and a descent on the eps-regularised L1 for the two residuals of
AEI (the paper's choice, Sect. V-B), applied to w1, w2 and s in turn.

Inputs here are already normalised float32 images; see :mod:`.api`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import pyramid as pyr
from .params import Params

TILE = 16

#: Let :class:`ThreadTuner` fall back to one thread where that is faster
#: (False: always the threads asked for; the benchmark compares both).
TUNE_THREADS = True


def backend(name: str = "numba"):
    """The kernels: ``"numba"`` (compiled, parallel) or ``"numpy"`` (the references)."""
    if name == "numba":
        from . import _kernels

        return _kernels
    if name == "numpy":
        from . import reference

        return reference
    raise ValueError(f"unknown backend {name!r} (numba or numpy)")


@dataclass
class LevelStats:
    """What one pyramid level cost: size, warps and inner iterations done,
    the fraction of tile-iterations actually visited (tile skipping)."""

    size: tuple[int, int]
    warps: int = 0
    iterations: int = 0
    visited: int = 0
    possible: int = 0
    seconds: float = 0.0
    fused: int = 0
    threads: int = 1
    static: int = 0

    @property
    def visited_fraction(self) -> float:
        return self.visited / self.possible if self.possible else 1.0


@dataclass
class SolveInfo:
    levels: list[LevelStats] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def visited_fraction(self) -> float:
        """Tile-iterations visited over those a full iteration would visit, weighted by tile area."""
        v = sum(s.visited * s.size[0] * s.size[1] / max(1, _ntiles(s.size)) for s in self.levels)
        p = sum(s.possible * s.size[0] * s.size[1] / max(1, _ntiles(s.size)) for s in self.levels)
        return v / p if p else 1.0

    def summary(self) -> str:
        parts = [f"{s.size[1]}x{s.size[0]}: {s.warps} warps, {s.iterations} it, "
                 f"{100 * s.visited_fraction:.0f}% tiles, {s.threads} thr" for s in self.levels]
        return "; ".join(parts)


def _ntiles(size):
    return ((size[0] + TILE - 1) // TILE) * ((size[1] + TILE - 1) // TILE)


def _tiles_shape(size):
    return ((size[0] + TILE - 1) // TILE, (size[1] + TILE - 1) // TILE)


def _tile_max(a: np.ndarray, shape) -> np.ndarray:
    """Per-tile maximum of a (H, W) array."""
    h, w = a.shape
    th, tw = shape
    pad = np.zeros((th * TILE, tw * TILE), a.dtype)
    pad[:h, :w] = a
    return pad.reshape(th, TILE, tw, TILE).max(axis=(1, 3))


def _dilate(m: np.ndarray) -> np.ndarray:
    out = m.copy()
    out[1:, :] |= m[:-1, :]
    out[:-1, :] |= m[1:, :]
    out[:, 1:] |= out[:, :-1].copy()
    out[:, :-1] |= out[:, 1:].copy()
    return out


class ThreadTuner:
    """Chooses, per pyramid level, between all the threads allowed and one.

    The solvers run thousands of short parallel regions; on cores that are
    busy with other work each region's barrier waits for a descheduled
    thread, and more threads can be slower than one. At each level with
    at least two warps the first warp runs with ``n`` threads and the second
    with one; the remaining warps use whichever took less time per
    tile-iteration visited. A level after one where ``n`` threads were
    clearly faster (below ``CLEAR`` times one thread's time) skips the probe
    and uses ``n``, so that on an idle machine the finest, costliest level
    pays no single-threaded warp; the level after that probes again.
    Results do not depend on the thread count (the parallel loops write
    disjoint rows and reduce per row; the banded w and s iterations
    recompute each band's halo row with the same arithmetic as its owner).
    ``n`` <= 1 or the numpy backend: nothing to choose.
    """

    CLEAR = 0.75

    def __init__(self, kernels: str):
        self.numba = None
        self.n = 1
        if kernels == "numba":
            import numba

            self.numba = numba
            self.n = numba.get_num_threads()
        self.times: dict[int, float] = {}
        self.probe = False
        self.clear = False
        self.chosen = self.n

    def level(self, warps: int) -> None:
        self.probe = TUNE_THREADS and self.n > 1 and warps >= 2 and not self.clear
        self.times = {}
        self.chosen = self.n

    def end_level(self) -> None:
        """After a level: whether the next one may skip its probe."""
        if self.probe and len(self.times) == 2:
            self.clear = self.times[self.n] < self.CLEAR * self.times[1]
        else:
            self.clear = False

    def threads(self, warp: int) -> int:
        """Threads for this warp (and set them)."""
        if not self.probe:
            t = self.n
        elif len(self.times) < 2:
            t = self.n if self.n not in self.times else 1
        else:
            t = min(self.times, key=self.times.get)
        self.chosen = t
        if self.numba is not None:
            self.numba.set_num_threads(t)
        return t

    def record(self, threads: int, seconds: float, work: int) -> None:
        if self.probe and len(self.times) < 2 and threads not in self.times:
            self.times[threads] = seconds / max(1, work)

    def restore(self) -> None:
        if self.numba is not None:
            self.numba.set_num_threads(self.n)


def _levels(shape, p: Params) -> list[tuple[int, int]]:
    n = p.levels if p.levels is not None else pyr.choose_levels(shape, p.factor, p.max_motion, p.min_size)
    # never let a level fall below 4 px: the derivative stencils need room
    sizes = pyr.level_sizes(shape, p.factor, n)
    return [s for s in sizes if min(s) >= 4] or [shape]


def _zeros(size, n):
    return [np.zeros(size, np.float32) for _ in range(n)]


def _median(K, u: np.ndarray, radius: int) -> np.ndarray:
    out = np.empty_like(u)
    K.median_filter(u, radius, out)
    return out


def _median_tvl1(K, u: np.ndarray, radius: int) -> np.ndarray:
    """:func:`_median` of the two-frame solver: the 5x5 window (radius 2) by the vectorised
    selection network :func:`~tvtools.aeiflow._kernels.median5` (the same values as
    ``median_filter``, borders included; the numpy backend has the plain filter only)."""
    if radius != 2 or not hasattr(K, "median5"):
        return _median(K, u, radius)
    out = np.empty_like(u)
    K.median5(u, K.MEDIAN25, out)
    return out


def edge_weight(img: np.ndarray, a: float, b: float) -> np.ndarray:
    """TV weight g = exp(-a |grad I|^b) in (0, 1] (1 where the image is flat;
    a = 0: plain TV). Motion discontinuities cost less across image edges."""
    if a <= 0:
        return np.ones(img.shape, np.float32)
    gx, gy = pyr.gradient(img)
    g = np.exp(-a * np.hypot(gx, gy) ** b)
    return np.ascontiguousarray(np.maximum(g, 1e-3), np.float32)


# -- two-frame TV-L1 ---------------------------------------------------------------

def solve_tvl1(i0: np.ndarray, i1: np.ndarray, p: Params, init: np.ndarray | None = None,
               kernels: str = "numba") -> tuple[np.ndarray, SolveInfo]:
    """Flow (H, W, 2) (dx, dy) px with i0(x) = i1(x + u(x)), and the stats."""
    K = backend(kernels)
    t_start = time.perf_counter()
    shape = i0.shape
    sizes = _levels(shape, p)
    p0 = pyr.build(i0, sizes, p.factor, p.presmooth)
    p1 = pyr.build(i1, sizes, p.factor, p.presmooth)
    info = SolveInfo()
    coarse = sizes[-1]
    if init is not None:
        u1 = pyr.resize(init[..., 0], coarse) * np.float32(coarse[1] / shape[1])
        u2 = pyr.resize(init[..., 1], coarse) * np.float32(coarse[0] / shape[0])
    else:
        u1, u2 = _zeros(coarse, 2)
    lt = p.theta / p.alpha
    tuner = ThreadTuner(kernels)
    for lev in range(len(sizes) - 1, -1, -1):
        t_lev = time.perf_counter()
        size = sizes[lev]
        if u1.shape != size:
            u1, u2 = pyr.upsample_flow(u1, u2, size)
        u1 = np.ascontiguousarray(u1, np.float32)
        u2 = np.ascontiguousarray(u2, np.float32)
        stats = LevelStats(size)
        img0 = p0[lev]
        img3 = pyr.with_gradient(p1[lev])
        cubic = p.interp == "cubic" and min(size) >= 4
        if cubic:
            img3 = pyr.spline_coefficients(img3)
        g = edge_weight(img0, p.edge, p.edge_power)
        warped = np.empty_like(img3)
        duals = _zeros(size, 4)
        active = np.ones(_tiles_shape(size), np.uint8)
        tuner.level(p.warps)
        for wi in range(p.warps):
            t_warp = time.perf_counter()
            nthr = tuner.threads(wi)
            (K.warp3_cubic if cubic else K.warp3)(img3, u1, u2, warped)
            gx = np.ascontiguousarray(warped[..., 1])
            gy = np.ascontiguousarray(warped[..., 2])
            rho_c = (warped[..., 0] - gx * u1 - gy * u2 - img0).astype(np.float32)
            b1, b2 = u1.copy(), u2.copy()
            it, vis = K.tvl1_inner(rho_c, gx, gy, u1, u2, *duals, lt, p.theta, p.tau, p.iterations, p.tol,
                                   p.tile_tol, active, g)
            stats.iterations += it
            stats.visited += vis
            stats.possible += it * active.size
            if p.median and (wi % p.median_every == p.median_every - 1 or wi == p.warps - 1):
                m1, m2 = _median_tvl1(K, u1, p.median), _median_tvl1(K, u2, p.median)
                if p.tile_tol >= 0:
                    moved = _tile_max(np.abs(m1 - u1) + np.abs(m2 - u2), active.shape) > p.tile_tol
                    active |= _dilate(moved).astype(np.uint8)
                u1, u2 = m1, m2
            stats.warps += 1
            tuner.record(nthr, time.perf_counter() - t_warp, vis + active.size)
            change = float(np.mean((u1 - b1) ** 2 + (u2 - b2) ** 2))
            if change < p.level_tol ** 2 or (p.tile_tol >= 0 and not active.any()):
                break
        stats.seconds = time.perf_counter() - t_lev
        stats.threads = tuner.chosen
        tuner.end_level()
        info.levels.append(stats)
    tuner.restore()
    info.seconds = time.perf_counter() - t_start
    return np.stack([u1, u2], axis=-1), info


# -- AEI ---------------------------------------------------------------------------

@dataclass
class AEIState:
    """The unknowns at one level (float32 (H, W) each)."""

    w1x: np.ndarray
    w1y: np.ndarray
    w2x: np.ndarray
    w2y: np.ndarray
    s: np.ndarray

    def arrays(self):
        return self.w1x, self.w1y, self.w2x, self.w2y, self.s


def _gap_weights(g1: np.ndarray, g2: np.ndarray, st: AEIState, tau1: float, tau2: float):
    """The TV edge weights of w1 and w2 in the long image's frame: the
    surface that B-pixel x sees at the start of the exposure was at
    x - tau1 w1(x) in I1 (and the one it sees at the end will be at
    x + tau2 w2(x) in I2), so w1 jumps where I1's edges are, moved by the
    gap along the current w1 (bilinear look-up of I1's weights there)."""
    from .morph import sample

    h, w = st.s.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    a = sample(g1, xx - tau1 * st.w1x, yy - tau1 * st.w1y) if tau1 > 0 else g1
    b = sample(g2, xx + tau2 * st.w2x, yy + tau2 * st.w2y) if tau2 > 0 else g2
    return np.ascontiguousarray(a, np.float32), np.ascontiguousarray(b, np.float32)


def _near_boundary(st: AEIState, active, radius: int, jump_px: float = 0.25) -> np.ndarray:
    """Pixels of the active tiles within ``radius`` px of a jump of w1 or w2
    (more than ``jump_px`` between 4-neighbours)."""
    from scipy.ndimage import maximum_filter

    h, w = st.s.shape
    jump = np.zeros((h, w), bool)
    for a in (st.w1x, st.w1y, st.w2x, st.w2y):
        dx = np.abs(np.diff(a, axis=1)) > jump_px
        dy = np.abs(np.diff(a, axis=0)) > jump_px
        jump[:, 1:] |= dx
        jump[:, :-1] |= dx
        jump[1:, :] |= dy
        jump[:-1, :] |= dy
    near = maximum_filter(jump, size=2 * radius + 1)
    px = np.repeat(np.repeat(active.astype(bool), TILE, 0), TILE, 1)[:h, :w]
    return near & px


def _fuse(K, img1, img2, blur, st: AEIState, v, active, tau1, tau2, p: Params) -> int:
    """Neighbour fusion (:func:`~tvtools.aeiflow._kernels.aei_fuse`) at the
    pixels of the active tiles near a jump of w1 or w2; the state and the
    pointwise variables ``v`` take the result. Returns the number of pixels changed."""
    radii = np.asarray(p.fuse_radii, np.int64)
    rows, cols = np.nonzero(_near_boundary(st, active, int(radii.max()), p.fuse_jump))
    if rows.size == 0:
        return 0
    out = np.empty((5, rows.size), np.float32)
    lam = p.lam if p.fuse_lam is None else p.fuse_lam
    K.aei_fuse(img1, img2, blur, st.w1x, st.w1y, st.w2x, st.w2y, st.s, rows.astype(np.int64), cols.astype(np.int64),
               radii, tau1, tau2, p.spacing, lam, p.eps, p.s_grid, p.fuse, 0.002, p.fuse_cap, out)
    fields = st.arrays()
    changed = np.zeros(rows.size, bool)
    for k in range(5):
        changed |= out[k] != fields[k][rows, cols]
    for k in range(5):
        fields[k][rows, cols] = out[k]
        v[k][rows, cols] = out[k]
    return int(changed.sum())


def static_score(img1: np.ndarray, img2: np.ndarray, blur: np.ndarray, nk: int, lam: float,
                 eps: float) -> np.ndarray:
    """(H, W) exact data term (Eq. 10 + lam Eq. 11, regularised L1) of no
    motion, w1 = w2 = 0, at its best s on the grid s_k = k / nk: the paths
    stay at x, so B_pred(s) = s I1(x) + (1 - s) I2(x) and Eq. 11 is
    I1(x) - I2(x) for any gaps (the column of :func:`aei_s_table` for zero flows)."""
    sk = (np.arange(nk + 1) / nk).astype(np.float32)
    a, b, c = (np.asarray(x, np.float32) for x in (img1, img2, blur))
    e2 = np.float32(eps * eps)
    d1 = None
    for k in range(nk + 1):  # one (H, W) plane per grid value: no (H, W, nk + 1) temporaries
        z1 = sk[k] * a + (np.float32(1) - sk[k]) * b - c
        dk = np.sqrt(z1 * z1 + e2)
        d1 = dk if d1 is None else np.minimum(d1, dk, out=d1)
    z2 = a - b
    return (d1 + lam * np.sqrt(z2 * z2 + e2)).astype(np.float32)


def _table_min(table: np.ndarray) -> np.ndarray:
    """table.min(axis=2), plane by plane (numpy's reduction over a short last axis is ~10x slower)."""
    cur = table[..., 0].copy()
    for k in range(1, table.shape[2]):
        np.minimum(cur, table[..., k], out=cur)
    return cur


def _window_sum(a: np.ndarray, p: Params) -> np.ndarray:
    """The no-motion test's window mean (2 ``static_radius`` + 1)^2, replicated border."""
    from scipy.ndimage import uniform_filter

    return uniform_filter(a, 2 * p.static_radius + 1, mode="nearest")


def _static_test(st: AEIState, table: np.ndarray, zero: np.ndarray, active, p: Params,
                 zero_sum: np.ndarray | None = None) -> int:
    """Where no motion explains the three images better than the current
    flows, take no motion: the aliasing guard for repeated patterns (the
    coarse levels of ``fence`` give the static background the bars' motion,
    which the linearised steps cannot undo). ``table``: the s table of the
    current flows (:func:`aei_s_table`), ``zero``: :func:`static_score`.
    Each pair's score is its data term at its best s, summed over a
    (2 ``static_radius`` + 1)^2 window; the pixels of the active tiles whose
    zero score is below ``static_test`` times the current one take
    w1 = w2 = 0 (s unchanged). ``zero_sum``: :func:`_window_sum` of ``zero``
    when the caller has it (it is fixed per level). Returns the number of
    pixels changed."""
    cur = _table_min(table)
    if zero_sum is None:
        zero_sum = _window_sum(zero, p)
    take = zero_sum < p.static_test * _window_sum(cur, p)
    h, w = zero.shape
    take &= np.repeat(np.repeat(active.astype(bool), TILE, 0), TILE, 1)[:h, :w]
    take &= (st.w1x != 0) | (st.w1y != 0) | (st.w2x != 0) | (st.w2y != 0)
    for arr in (st.w1x, st.w1y, st.w2x, st.w2y):
        arr[take] = 0.0
    return int(take.sum())


def solve_aei(i1: np.ndarray, blur: np.ndarray, i2: np.ndarray, tau1: float, tau2: float, p: Params,
              kernels: str = "numba") -> tuple[AEIState, SolveInfo]:
    """w1, w2 (px per long exposure, in the long image's frame) and s in [0, 1].

    Minimises Eq. 13 over a pyramid of factor ``p.factor``: s = 0.5 and
    w = 0 at the coarsest level; at each level up to ``p.warps`` warps; at
    each warp the data terms are re-linearised (Eq. 10, 11 along the linear
    paths Eq. 8 with the gaps of Eq. 7) and w1, w2, s are updated in turn,
    each by up to ``p.iterations`` alternations of the pointwise step (17)
    and the TV step (16).
    """
    K = backend(kernels)
    t_start = time.perf_counter()
    shape = i1.shape
    sizes = _levels(shape, p)
    py1 = pyr.build(i1, sizes, p.factor, p.presmooth)
    pyb = pyr.build(blur, sizes, p.factor, p.presmooth)
    py2 = pyr.build(i2, sizes, p.factor, p.presmooth)
    info = SolveInfo()
    coarse = sizes[-1]
    st = AEIState(*_zeros(coarse, 4), np.full(coarse, 0.5, np.float32))
    inv_c = p.alpha / p.theta
    inv_cs = p.beta / p.theta if p.beta > 0 else 1e-6
    theta_s = p.theta if p.beta > 0 else 0.0
    search = p.s_step == "search"
    tuner = ThreadTuner(kernels)
    for lev in range(len(sizes) - 1, -1, -1):
        t_lev = time.perf_counter()
        size = sizes[lev]
        if st.s.shape != size:
            w1x, w1y = pyr.upsample_flow(st.w1x, st.w1y, size)
            w2x, w2y = pyr.upsample_flow(st.w2x, st.w2y, size)
            st = AEIState(w1x, w1y, w2x, w2y, np.clip(pyr.resize(st.s, size), 0, 1))
        st = AEIState(*(np.ascontiguousarray(a, np.float32) for a in st.arrays()))
        stats = LevelStats(size)
        img1 = pyr.with_gradient(py1[lev])
        img2 = pyr.with_gradient(py2[lev])
        bl = np.ascontiguousarray(pyb[lev], np.float32)
        # edge-weighted TV of w1 (w2) on I1's (I2's) edges only where the gap is short (see Params.edge_gap)
        g1 = g1_base = edge_weight(py1[lev], p.edge if tau1 <= p.edge_gap else 0.0, p.edge_power)
        g2 = g2_base = edge_weight(py2[lev], p.edge if tau2 <= p.edge_gap else 0.0, p.edge_power)
        gs = np.ones(size, np.float32)
        coef = np.zeros(size + (12,), np.float32)
        table = np.zeros(size + (p.s_grid + 1,), np.float32) if search else None
        d1, d2, ds = _zeros(size, 4), _zeros(size, 4), _zeros(size, 2)
        active = np.ones(_tiles_shape(size), np.uint8)
        static = p.static_test > 0 and search and lev < len(sizes) - 1
        if static:
            zero = static_score(py1[lev], py2[lev], bl, p.s_grid, p.lam, p.eps)
            zero_sum = _window_sum(zero, p)
            K.aei_s_table(img1, img2, bl, st.w1x, st.w1y, st.w2x, st.w2y, tau1, tau2, p.spacing, p.lam, p.eps,
                          active, table)
            stats.static = _static_test(st, table, zero, active, p, zero_sum)
        v1x, v1y, v2x, v2y, vs = (a.copy() for a in st.arrays())
        tuner.level(p.warps)
        for wi in range(p.warps):
            t_warp = time.perf_counter()
            nthr = tuner.threads(wi)
            work = int(active.sum())
            before = [a.copy() for a in st.arrays()]
            K.aei_linearise(img1, img2, bl, *st.arrays(), tau1, tau2, p.spacing, active, coef)
            if p.edge > 0 and (0 < tau1 <= p.edge_gap or 0 < tau2 <= p.edge_gap):
                g1, g2 = _gap_weights(g1_base, g2_base, st, tau1 if tau1 <= p.edge_gap else 0.0,
                                      tau2 if tau2 <= p.edge_gap else 0.0)
            a1, a2, a3 = active.copy(), active.copy(), active.copy()
            it1, vis1 = K.aei_inner_w(coef, 1, st.w1x, st.w1y, v1x, v1y, st.w2x, st.w2y, st.s, *d1, p.lam, inv_c,
                                      p.theta, p.tau, p.eps, p.irls, p.iterations, p.tol, p.tile_tol, a1, g1)
            it2, vis2 = K.aei_inner_w(coef, 2, st.w2x, st.w2y, v2x, v2y, st.w1x, st.w1y, st.s, *d2, p.lam, inv_c,
                                      p.theta, p.tau, p.eps, p.irls, p.iterations, p.tol, p.tile_tol, a2, g2)
            if search:
                K.aei_s_table(img1, img2, bl, st.w1x, st.w1y, st.w2x, st.w2y, tau1, tau2, p.spacing, p.lam, p.eps,
                              active, table)
                it3, vis3 = K.aei_inner_s_search(table, st.s, vs, *ds, inv_cs, theta_s, p.tau, p.iterations, p.tol,
                                                 p.tile_tol, a3, gs)
            else:
                it3, vis3 = K.aei_inner_s(coef, st.w1x, st.w1y, st.w2x, st.w2y, st.s, vs, *ds, p.lam, inv_cs,
                                          theta_s, p.tau, p.eps, p.irls, p.iterations, p.tol, p.tile_tol, a3, gs)
            if static and p.static_warps:
                n_st = _static_test(st, table, zero, active, p, zero_sum)  # table: this warp's, of the current flows
                if n_st:
                    for src, dst in zip(st.arrays()[:4], (v1x, v1y, v2x, v2y), strict=True):
                        dst[...] = src
                stats.static += n_st
            if search and p.fuse > 0:
                stats.fused += _fuse(K, img1, img2, bl, st, (v1x, v1y, v2x, v2y, vs), active, tau1, tau2, p)
            stats.iterations += it1 + it2 + it3
            stats.visited += vis1 + vis2 + vis3
            stats.possible += (it1 + it2 + it3) * active.size
            if p.median:
                for name in ("w1x", "w1y", "w2x", "w2y"):
                    setattr(st, name, _median(K, getattr(st, name), p.median))
            stats.warps += 1
            tuner.record(nthr, time.perf_counter() - t_warp, work + vis1 + vis2 + vis3)
            after = st.arrays()
            dflow = sum(np.abs(a - b) for a, b in zip(after[:4], before[:4], strict=True))
            change = float(np.mean(sum((a - b) ** 2 for a, b in zip(after[:4], before[:4], strict=True))))
            if p.tile_tol >= 0:
                moved = _tile_max(dflow + 10 * np.abs(after[4] - before[4]), active.shape) > p.tile_tol
                active = (a1 | a2 | a3 | _dilate(moved)).astype(np.uint8)
                if not active.any():
                    break
            if change < p.level_tol ** 2:
                break
        stats.seconds = time.perf_counter() - t_lev
        stats.threads = tuner.chosen
        tuner.end_level()
        info.levels.append(stats)
    tuner.restore()
    info.seconds = time.perf_counter() - t_start
    return st, info
