"""Numba kernels of the TV-L1 solvers (imported on first use only: this
module imports numba at the top, so nothing imports it at start-up).

Every kernel has a plain numpy counterpart of the same name in
:mod:`tvtools.aeiflow.reference`; the tests compare them. Conventions:

* images are float32 ``(H, W)``; a *sampled image* ``img3`` is float32
  ``(H, W, 3)`` holding the intensity and its x and y derivatives, so one
  bilinear look-up gives all three;
* positions are in array index units: x = column, y = row; look-ups clamp
  to the image (replicated border);
* flow components are separate float32 arrays (x, then y);
* the TV dual iteration is Chambolle's, as in Zach et al.: forward
  differences for the gradient, their negative adjoint for the divergence;
* **tiles**: the image is cut into ``TILE`` x ``TILE`` tiles; an inner
  loop only visits the tiles whose ``active`` flag is set, and after every
  iteration a tile stays active only if it, or one of its 8 neighbours,
  changed by more than ``tile_tol`` px (squared change above
  ``tile_tol**2``). ``tile_tol < 0`` keeps every tile active (the exact
  reference iteration). Frozen tiles keep their values and act as boundary
  conditions for their active neighbours;
* the AEI w and s inner iterations (:func:`aei_inner_w`,
  :func:`aei_inner_s_search`) and the two-frame TV-L1 iteration
  (:func:`tvl1_inner`) run their pointwise, TV and dual steps in
  float32 arithmetic over contiguous rows, vectorised, one parallel region
  per iteration (see the comment above :func:`_irls2_step`); the kernel
  tests bound the difference to the float64 references;
* :func:`median5` (the two-frame solver's 5x5 median) has no counterpart of
  its own: its reference is :func:`median_filter` with radius 2 (same values);
* the kernels of the two-frame TV-L1 path (:func:`warp3`, :func:`warp3_cubic`,
  :func:`tvl1_inner`, :func:`median5`, :func:`median_filter`) release Python's
  GIL (``nogil``), so that solves in several Python threads run at once (tv-smear's
  boxes and directions); parallel regions entered from several threads at once
  need a thread-safe threading layer (:func:`concurrent_safe`).
"""

from __future__ import annotations

import math

import numpy as np

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import get_num_threads, njit, prange  # noqa: E402

TILE = 16

#: fastmath flags of the TV-L1 inner loops and of the AEI kernels (linearisation,
#: pointwise steps, s table and s search): reassociation, reciprocals, contraction,
#: approximate functions; no nnan/ninf (NaN/Inf still compare as IEEE). The kernel
#: tests bound the effect against the numpy references (tests/test_aeiflow_kernels.py).
FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}

#: float32 constants of the vectorised inner loops of the AEI steps (float32 lanes: twice
#: as many per vector as float64, and single-precision division and square root).
F0 = np.float32(0.0)
F1 = np.float32(1.0)
SBIG = np.float32(3e38)


#: Numba threading layers whose parallel regions may be entered from several Python threads at once
#: (``workqueue`` may not: a concurrent launch aborts the process).
CONCURRENT_LAYERS = ("omp", "tbb")


def concurrent_safe() -> bool:
    """Whether the GIL-free parallel kernels here may run in several Python threads at once: Numba's
    threading layer is one of :data:`CONCURRENT_LAYERS`. The layer is chosen at the first parallel launch;
    before that, one tiny launch (a 1 x 1 :func:`warp3`) chooses it."""
    import numba

    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run yet
        img3 = np.zeros((1, 1, 3), np.float32)
        z = np.zeros((1, 1), np.float32)
        warp3(img3, z, z, np.empty_like(img3))
        layer = numba.threading_layer()
    return layer in CONCURRENT_LAYERS


# -- look-ups -----------------------------------------------------------------

@njit(cache=True, inline="always")
def _cell(x, n):
    """Clamp a coordinate into [0, n-1] and return (i0, i1, frac)."""
    if x <= 0.0:
        return 0, 0, 0.0
    if x >= n - 1:
        return n - 1, n - 1, 0.0
    i0 = int(x)
    return i0, i0 + 1, x - i0


@njit(cache=True, inline="always")
def _sample3(img3, x, y):
    """Bilinear look-up of the 3 channels of ``img3`` at (x, y)."""
    h, w = img3.shape[0], img3.shape[1]
    c0, c1, fx = _cell(x, w)
    r0, r1, fy = _cell(y, h)
    w00 = (1.0 - fx) * (1.0 - fy)
    w01 = fx * (1.0 - fy)
    w10 = (1.0 - fx) * fy
    w11 = fx * fy
    a = w00 * img3[r0, c0, 0] + w01 * img3[r0, c1, 0] + w10 * img3[r1, c0, 0] + w11 * img3[r1, c1, 0]
    b = w00 * img3[r0, c0, 1] + w01 * img3[r0, c1, 1] + w10 * img3[r1, c0, 1] + w11 * img3[r1, c1, 1]
    c = w00 * img3[r0, c0, 2] + w01 * img3[r0, c1, 2] + w10 * img3[r1, c0, 2] + w11 * img3[r1, c1, 2]
    return a, b, c


@njit(cache=True, inline="always")
def _sample1(img3, x, y):
    """Bilinear look-up of the intensity channel of ``img3`` only at (x, y)."""
    h, w = img3.shape[0], img3.shape[1]
    c0, c1, fx = _cell(x, w)
    r0, r1, fy = _cell(y, h)
    return ((1.0 - fx) * (1.0 - fy) * img3[r0, c0, 0] + fx * (1.0 - fy) * img3[r0, c1, 0]
            + (1.0 - fx) * fy * img3[r1, c0, 0] + fx * fy * img3[r1, c1, 0])


@njit(cache=True, parallel=True, nogil=True)
def warp3(img3, fx, fy, out):
    """``out[r, c, :] = img3`` sampled at (c + fx[r, c], r + fy[r, c])."""
    h, w = fx.shape
    for r in prange(h):
        for c in range(w):
            a, b, d = _sample3(img3, c + fx[r, c], r + fy[r, c])
            out[r, c, 0] = a
            out[r, c, 1] = b
            out[r, c, 2] = d


@njit(cache=True, parallel=True)
def warp_channels(img, fx, fy, out):
    """Bilinear warp of an (H, W, C) image: ``out[r, c] = img(c + fx, r + fy)``."""
    h, w = fx.shape
    nc = img.shape[2]
    for r in prange(h):
        for c in range(w):
            c0, c1, ax = _cell(c + fx[r, c], w)
            r0, r1, ay = _cell(r + fy[r, c], h)
            for k in range(nc):
                out[r, c, k] = ((1.0 - ax) * (1.0 - ay) * img[r0, c0, k] + ax * (1.0 - ay) * img[r0, c1, k]
                                + (1.0 - ax) * ay * img[r1, c0, k] + ax * ay * img[r1, c1, k])


@njit(cache=True, inline="always")
def _bspline_taps(x, n):
    """Cubic B-spline weights and the first of the 4 tap indices at x
    (clamped into [0, n - 1]); taps outside the image are clamped (replicate)."""
    if x < 0.0:
        x = 0.0
    elif x > n - 1:
        x = n - 1.0
    i = int(math.floor(x))
    t = x - i
    t2 = t * t
    t3 = t2 * t
    w0 = (1.0 - t) ** 3 / 6.0
    w1 = (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0
    w2 = (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0
    w3 = t3 / 6.0
    return i - 1, w0, w1, w2, w3


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def warp3_cubic(coef3, fx, fy, out):
    """Cubic B-spline warp of the 3 channels: ``coef3`` holds each channel's
    spline coefficients (``scipy.ndimage.spline_filter``, order 3);
    ``out[r, c, :]`` = the spline at (c + fx, r + fy), coordinates clamped.
    Where all 4 x 4 taps lie inside the image (nearly everywhere) the taps are
    read without clamping, the 3 channels in one pass over them."""
    h, w = fx.shape
    for r in prange(h):
        for c in range(w):
            cx, a0, a1, a2, a3 = _bspline_taps(c + fx[r, c], w)
            ry, b0, b1, b2, b3 = _bspline_taps(r + fy[r, c], h)
            if cx >= 0 and cx + 3 <= w - 1 and ry >= 0 and ry + 3 <= h - 1:
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                for j in range(4):
                    wy = b0 if j == 0 else (b1 if j == 1 else (b2 if j == 2 else b3))
                    row = coef3[ry + j]
                    t0 = (a0 * row[cx, 0] + a1 * row[cx + 1, 0] + a2 * row[cx + 2, 0] + a3 * row[cx + 3, 0])
                    t1 = (a0 * row[cx, 1] + a1 * row[cx + 1, 1] + a2 * row[cx + 2, 1] + a3 * row[cx + 3, 1])
                    t2 = (a0 * row[cx, 2] + a1 * row[cx + 1, 2] + a2 * row[cx + 2, 2] + a3 * row[cx + 3, 2])
                    s0 += wy * t0
                    s1 += wy * t1
                    s2 += wy * t2
                out[r, c, 0] = s0
                out[r, c, 1] = s1
                out[r, c, 2] = s2
                continue
            for k in range(3):
                acc = 0.0
                for j in range(4):
                    rr = min(max(ry + j, 0), h - 1)
                    wy = b0 if j == 0 else (b1 if j == 1 else (b2 if j == 2 else b3))
                    row = (a0 * coef3[rr, min(max(cx, 0), w - 1), k]
                           + a1 * coef3[rr, min(max(cx + 1, 0), w - 1), k]
                           + a2 * coef3[rr, min(max(cx + 2, 0), w - 1), k]
                           + a3 * coef3[rr, min(max(cx + 3, 0), w - 1), k])
                    acc += wy * row
                out[r, c, k] = acc


# -- tiles and spans -----------------------------------------------------------
# The loops run over image rows (prange) and, in each row, over the column
# spans of the row's tile row that are active, so that a fully active image
# is processed in whole rows (which the compiler vectorises).

@njit(cache=True)
def _spans(active, w):
    """For each tile row, the column ranges [c0, c1) of its runs of active tiles."""
    nt, mt = active.shape
    spans = np.zeros((nt, mt, 2), np.int64)
    count = np.zeros(nt, np.int64)
    for i in range(nt):
        j = 0
        while j < mt:
            if active[i, j]:
                j0 = j
                while j < mt and active[i, j]:
                    j += 1
                spans[i, count[i], 0] = j0 * TILE
                spans[i, count[i], 1] = min(j * TILE, w)
                count[i] += 1
            else:
                j += 1
    return spans, count


@njit(cache=True)
def _tile_max(row_change, active, tile_change):
    """tile_change[i, j] = max over the tile's rows of row_change (active tiles only)."""
    nt, mt = active.shape
    h = row_change.shape[0]
    for i in range(nt):
        for j in range(mt):
            m = 0.0
            if active[i, j]:
                for r in range(i * TILE, min((i + 1) * TILE, h)):
                    if row_change[r, j] > m:
                        m = row_change[r, j]
            tile_change[i, j] = m


@njit(cache=True)
def _update_active(tile_change, active, tol2):
    """Active next = dilation (8-neighbourhood) of tiles that changed > tol2."""
    nt, mt = active.shape
    for i in range(nt):
        for j in range(mt):
            a = False
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    ii, jj = i + di, j + dj
                    if 0 <= ii < nt and 0 <= jj < mt and tile_change[ii, jj] > tol2:
                        a = True
            active[i, j] = a


@njit(cache=True, inline="always")
def _row_tiles(buf, s0, s1, row_change, r):
    """Per-tile maxima of buf[s0:s1] into row_change[r, :]."""
    for t0 in range(s0, s1, TILE):
        mx = 0.0
        for c in range(t0, min(t0 + TILE, s1)):
            if buf[c] > mx:
                mx = buf[c]
        row_change[r, t0 // TILE] = mx


@njit(cache=True)
def _finish_iteration(row_change, row_total, active, tile_tol, h, w):
    """Update the tile activity from the iteration's changes; return the
    mean squared update over the image."""
    total = 0.0
    for r in range(h):
        total += row_total[r]
    if tile_tol >= 0:
        tile_change = np.zeros(active.shape)
        _tile_max(row_change, active, tile_change)
        _update_active(tile_change, active, tile_tol * tile_tol)
    return total / (h * w)


@njit(cache=True)
def _count(active):
    n = 0
    for i in range(active.shape[0]):
        for j in range(active.shape[1]):
            if active[i, j]:
                n += 1
    return n


# -- TV dual step (shared) -------------------------------------------------------

@njit(cache=True, inline="always")
def _div(p1, p2, r, c, h, w):
    """Divergence of the dual field at (r, c): negative adjoint of the forward gradient."""
    return ((p1[r, c] if c < w - 1 else 0.0) - (p1[r, c - 1] if c > 0 else 0.0)
            + (p2[r, c] if r < h - 1 else 0.0) - (p2[r - 1, c] if r > 0 else 0.0))


@njit(cache=True, inline="always", fastmath=FAST)
def _dual_update(u, p1, p2, r, c, h, w, step, g):
    """Chambolle: p <- (p + step grad u) / (1 + step |grad u| / g), step =
    tau / theta; g in (0, 1] the local weight of the TV (1: plain TV; the
    dual variable is then confined to |p| <= g)."""
    gx = u[r, c + 1] - u[r, c] if c < w - 1 else 0.0
    gy = u[r + 1, c] - u[r, c] if r < h - 1 else 0.0
    ng = 1.0 + step * math.sqrt(gx * gx + gy * gy) / g
    p1[r, c] = (p1[r, c] + step * gx) / ng
    p2[r, c] = (p2[r, c] + step * gy) / ng


@njit(cache=True, parallel=True, fastmath=FAST)
def _dual_pass1(spans, count, u, p1, p2, step, g):
    h, w = u.shape
    for r in prange(h):
        tr = r // TILE
        for k in range(count[tr]):
            for c in range(spans[tr, k, 0], spans[tr, k, 1]):
                _dual_update(u, p1, p2, r, c, h, w, step, g[r, c])


# -- AEI: linearisation of the data terms ----------------------------------------

# coefficient layout of the (H, W, 12) array: the residuals as affine
# functions of the absolute unknowns,
#   r1 = B_pred - B  ~ k[0] + k[1] w1x + k[2] w1y + k[3] w2x + k[4] w2y + k[5] s
#   r2 = I1(p1(s)) - I2(p2(s)) ~ k[6] + k[7] w1x + ... + k[11] s

@njit(cache=True, parallel=True, fastmath=FAST)
def aei_linearise(img1, img2, blur, w1x, w1y, w2x, w2y, s, tau1, tau2, spacing, active, coef):
    """Linearise Eq. 10 (blur data term) and Eq. 11 (brightness constancy)
    around the current (w1, w2, s) on the active tiles.

    B_pred(x) = int_{tau1}^{tau1+s} I1(x - t w1) dt + int_{tau2}^{tau2+1-s} I2(x + t w2) dt   (Eq. 7, 8)

    by the midpoint rule on sub-intervals of at most ``spacing`` px of path;
    dB/dw1 = -int t grad I1 dt, dB/dw2 = +int t grad I2 dt, dB/ds = r2 (the
    fundamental theorem of calculus: the paper's remark that d/ds of Eq. 6
    is brightness constancy). Writes ``coef`` (H, W, 12).
    """
    h, w = blur.shape
    spans, count = _spans(active, w)
    for r in prange(h):
        tr = r // TILE
        for k in range(count[tr]):
            for c in range(spans[tr, k, 0], spans[tr, k, 1]):
                ax = w1x[r, c]
                ay = w1y[r, c]
                bx = w2x[r, c]
                by = w2y[r, c]
                sv = s[r, c]
                # part seen in I1: t in [tau1, tau1 + s]
                len1 = sv * math.sqrt(ax * ax + ay * ay)
                n1 = max(1, int(math.ceil(len1 / spacing)))
                dt = sv / n1
                b1 = 0.0
                d1x = 0.0
                d1y = 0.0
                for q in range(n1):
                    t = tau1 + (q + 0.5) * dt
                    v, gx, gy = _sample3(img1, c - t * ax, r - t * ay)
                    b1 += v
                    d1x -= t * gx
                    d1y -= t * gy
                b1 *= dt
                d1x *= dt
                d1y *= dt
                # part seen in I2: t in [tau2, tau2 + 1 - s]
                sm = 1.0 - sv
                len2 = sm * math.sqrt(bx * bx + by * by)
                n2 = max(1, int(math.ceil(len2 / spacing)))
                dt = sm / n2
                b2 = 0.0
                d2x = 0.0
                d2y = 0.0
                for q in range(n2):
                    t = tau2 + (q + 0.5) * dt
                    v, gx, gy = _sample3(img2, c + t * bx, r + t * by)
                    b2 += v
                    d2x += t * gx
                    d2y += t * gy
                b2 *= dt
                d2x *= dt
                d2y *= dt
                # brightness constancy at the moment s
                t1 = tau1 + sv
                t2 = tau2 + sm
                e1, g1x, g1y = _sample3(img1, c - t1 * ax, r - t1 * ay)
                e2, g2x, g2y = _sample3(img2, c + t2 * bx, r + t2 * by)
                rb = e1 - e2
                r1 = b1 + b2 - blur[r, c]
                # r2 derivatives
                q1x = -t1 * g1x
                q1y = -t1 * g1y
                q2x = -t2 * g2x
                q2y = -t2 * g2y
                qs = -(ax * g1x + ay * g1y) + (bx * g2x + by * g2y)
                coef[r, c, 0] = r1 - d1x * ax - d1y * ay - d2x * bx - d2y * by - rb * sv
                coef[r, c, 1] = d1x
                coef[r, c, 2] = d1y
                coef[r, c, 3] = d2x
                coef[r, c, 4] = d2y
                coef[r, c, 5] = rb
                coef[r, c, 6] = rb - q1x * ax - q1y * ay - q2x * bx - q2y * by - qs * sv
                coef[r, c, 7] = q1x
                coef[r, c, 8] = q1y
                coef[r, c, 9] = q2x
                coef[r, c, 10] = q2y
                coef[r, c, 11] = qs


# -- AEI: pointwise step by descent on the regularised L1 -----------------------

@njit(cache=True, inline="always", fastmath=FAST)
def _irls2(k1, a1, a2, k2, b1, b2, lam, inv_c, ux, uy, vx, vy, eps2, n_irls):
    """argmin_v |k1 + a.v|_eps + lam |k2 + b.v|_eps + |v - u|^2 / (2c),
    |z|_eps = sqrt(z^2 + eps^2), by iteratively reweighted least squares: a
    majorise-minimise descent (every step lowers the objective), from v."""
    for _ in range(n_irls):
        z1 = k1 + a1 * vx + a2 * vy
        z2 = k2 + b1 * vx + b2 * vy
        o1 = 1.0 / math.sqrt(z1 * z1 + eps2)
        o2 = lam / math.sqrt(z2 * z2 + eps2)
        m11 = o1 * a1 * a1 + o2 * b1 * b1 + inv_c
        m12 = o1 * a1 * a2 + o2 * b1 * b2
        m22 = o1 * a2 * a2 + o2 * b2 * b2 + inv_c
        f1 = -o1 * k1 * a1 - o2 * k2 * b1 + inv_c * ux
        f2 = -o1 * k1 * a2 - o2 * k2 * b2 + inv_c * uy
        det = m11 * m22 - m12 * m12
        vx = (m22 * f1 - m12 * f2) / det
        vy = (m11 * f2 - m12 * f1) / det
    return vx, vy


@njit(cache=True, inline="always", fastmath=FAST)
def _irls1(k1, a, k2, b, lam, inv_c, u, v, eps2, n_irls):
    for _ in range(n_irls):
        z1 = k1 + a * v
        z2 = k2 + b * v
        o1 = 1.0 / math.sqrt(z1 * z1 + eps2)
        o2 = lam / math.sqrt(z2 * z2 + eps2)
        v = (-o1 * k1 * a - o2 * k2 * b + inv_c * u) / (o1 * a * a + o2 * b * b + inv_c)
    return v


@njit(cache=True, parallel=True)
def _aei_pass_s(spans, count, coef, w1x, w1y, w2x, w2y, us, vs, p1, p2, lam, inv_c, theta, eps2, n_irls,
                row_change, row_total):
    h, w = us.shape
    for r in prange(h):
        tr = r // TILE
        buf = np.empty(w)
        acc = 0.0
        for k in range(count[tr]):
            s0 = spans[tr, k, 0]
            s1 = spans[tr, k, 1]
            for c in range(s0, s1):
                ax = w1x[r, c]
                ay = w1y[r, c]
                bx = w2x[r, c]
                by = w2y[r, c]
                k1 = coef[r, c, 0] + coef[r, c, 1] * ax + coef[r, c, 2] * ay + coef[r, c, 3] * bx + coef[r, c, 4] * by
                k2 = (coef[r, c, 6] + coef[r, c, 7] * ax + coef[r, c, 8] * ay + coef[r, c, 9] * bx
                      + coef[r, c, 10] * by)
                x0 = us[r, c]
                v = _irls1(k1, coef[r, c, 5], k2, coef[r, c, 11], lam, inv_c, x0, vs[r, c], eps2, n_irls)
                v = min(1.0, max(0.0, v))
                vs[r, c] = v
                if theta > 0:
                    n = min(1.0, max(0.0, v + theta * _div(p1, p2, r, c, h, w)))
                else:
                    n = v
                ch = (n - x0) * (n - x0)
                us[r, c] = n
                buf[c] = ch
                acc += ch
            _row_tiles(buf, s0, s1, row_change, r)
        row_total[r] = acc


# -- AEI: the w step, one parallel region per inner iteration ---------------------
# The inner loops run over contiguous rows of separate float32 planes with
# unsigned column indices (no negative-index wraparound), the boundary columns
# peeled off and error_model="numpy" (no ZeroDivisionError branch: every divisor
# is positive by construction), so that LLVM vectorises them. The pointwise
# step, the TV step and the dual step of one iteration share one parallel
# region: rows are cut into one band per thread; the dual step of a band's last
# row needs the next band's first row after its TV step, which the band
# recomputes (a halo row) from a snapshot of that row taken before the region,
# and a band's first row reads the dual field of the row above from a snapshot
# (its owner updates it in the same region). Same arithmetic in every band, so
# the results do not depend on the thread count.

@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _irls2_step(k1, a1, a2, k2, b1, b2, lam, inv_c, ux, uy, vx, vy, eps2):
    """One step of :func:`_irls2` (no loop: the caller's column loop vectorises); in the
    precision of its arguments (float32 in :func:`_w_row`)."""
    z1 = k1 + a1 * vx + a2 * vy
    z2 = k2 + b1 * vx + b2 * vy
    o1 = F1 / math.sqrt(z1 * z1 + eps2)
    o2 = lam / math.sqrt(z2 * z2 + eps2)
    m11 = o1 * a1 * a1 + o2 * b1 * b1 + inv_c
    m12 = o1 * a1 * a2 + o2 * b1 * b2
    m22 = o1 * a2 * a2 + o2 * b2 * b2 + inv_c
    f1 = -o1 * k1 * a1 - o2 * k2 * b1 + inv_c * ux
    f2 = -o1 * k1 * a2 - o2 * k2 * b2 + inv_c * uy
    det = m11 * m22 - m12 * m12
    return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _w_irls(c, K1, A1, A2, K2, B1, B2, ux, uy, vx, vy, lam, inv_c, eps2, n_irls):
    """Pointwise step at column c of a row: v <- the descent from v (rows of the planes)."""
    if n_irls == 1:
        nx, ny = _irls2_step(K1[c], A1[c], A2[c], K2[c], B1[c], B2[c], lam, inv_c, ux[c], uy[c], vx[c], vy[c], eps2)
    else:
        nx, ny = _irls2(K1[c], A1[c], A2[c], K2[c], B1[c], B2[c], lam, inv_c, ux[c], uy[c], vx[c], vy[c], eps2,
                        n_irls)
    vx[c] = nx
    vy[c] = ny


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _w_tv(c, cl, lf, rt, up, dn, ux, uy, vx, vy, p1, p2, p2u, p3, p4, p4u, theta, buf):
    """TV step u = v + theta div p at column c of a row (cl: the left neighbour's column;
    lf, rt, up, dn: 1.0 where the left/right/upper/lower neighbour exists, else 0.0, the
    divergence's boundary rule; p2u, p4u: the row above). buf[c] = the squared update."""
    x0 = ux[c]
    y0 = uy[c]
    d1 = rt * p1[c] - lf * p1[cl] + dn * p2[c] - up * p2u[c]
    d2 = rt * p3[c] - lf * p3[cl] + dn * p4[c] - up * p4u[c]
    n1 = vx[c] + theta * d1
    n2 = vy[c] + theta * d2
    ux[c] = n1
    uy[c] = n2
    buf[c] = (n1 - x0) * (n1 - x0) + (n2 - y0) * (n2 - y0)


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _dual2_px(c, cr, rt, dn, u, un, v, vn, p1, p2, p3, p4, step, g):
    """Chambolle's dual step (:func:`_dual_update`) of both components at column c
    (cr: the right neighbour's column, rt/dn: 1.0 where it / the row below exists)."""
    gx = rt * (u[cr] - u[c])
    gy = dn * (un[c] - u[c])
    hx = rt * (v[cr] - v[c])
    hy = dn * (vn[c] - v[c])
    sg = step / g[c]
    ng = F1 + sg * math.sqrt(gx * gx + gy * gy)
    nh = F1 + sg * math.sqrt(hx * hx + hy * hy)
    p1[c] = (p1[c] + step * gx) / ng
    p2[c] = (p2[c] + step * gy) / ng
    p3[c] = (p3[c] + step * hx) / nh
    p4[c] = (p4[c] + step * hy) / nh


@njit(cache=True, inline="always", error_model="numpy")
def _w_row(r, h, w, spans, count, K1, A1, A2, K2, B1, B2, ux, uy, vx, vy, p1, p2, p2u, p3, p4, p4u, lam, inv_c,
           theta, eps2, n_irls, buf):
    """Pointwise and TV step of row r on its active spans (ux ... p4u: that row's arrays)."""
    tr = r // TILE
    up = F1 if r > 0 else F0
    dn = F1 if r < h - 1 else F0
    lam = np.float32(lam)
    inv_c = np.float32(inv_c)
    theta = np.float32(theta)
    eps2 = np.float32(eps2)
    k1 = K1[r]
    a1 = A1[r]
    a2 = A2[r]
    k2 = K2[r]
    b1 = B1[r]
    b2 = B2[r]
    one = np.uint64(1)
    for k in range(count[tr]):
        lo = spans[tr, k, 0]
        hi = spans[tr, k, 1]
        if n_irls == 1:
            for c in range(np.uint64(lo), np.uint64(hi)):
                _w_irls(c, k1, a1, a2, k2, b1, b2, ux, uy, vx, vy, lam, inv_c, eps2, 1)
        else:
            for c in range(np.uint64(lo), np.uint64(hi)):
                _w_irls(c, k1, a1, a2, k2, b1, b2, ux, uy, vx, vy, lam, inv_c, eps2, n_irls)
        if lo == 0:
            _w_tv(np.uint64(0), np.uint64(0), F0, F1 if w > 1 else F0, up, dn, ux, uy, vx, vy, p1, p2, p2u, p3, p4,
                  p4u, theta, buf)
            lo = 1
        if hi == w and hi > lo:
            _w_tv(np.uint64(w - 1), np.uint64(w - 2), F1, F0, up, dn, ux, uy, vx, vy, p1, p2, p2u, p3, p4, p4u,
                  theta, buf)
            hi = w - 1
        for c in range(np.uint64(lo), np.uint64(hi)):
            _w_tv(c, c - one, F1, F1, up, dn, ux, uy, vx, vy, p1, p2, p2u, p3, p4, p4u, theta, buf)


@njit(cache=True, inline="always", error_model="numpy")
def _dual2_row(r, h, w, spans, count, u, un, v, vn, p1, p2, p3, p4, step, g):
    """Dual step of both components of row r on its active spans (un, vn: the row below)."""
    tr = r // TILE
    dn = F1 if r < h - 1 else F0
    step = np.float32(step)
    one = np.uint64(1)
    for k in range(count[tr]):
        lo = spans[tr, k, 0]
        hi = spans[tr, k, 1]
        if hi == w:
            _dual2_px(np.uint64(w - 1), np.uint64(w - 1), F0, dn, u, un, v, vn, p1, p2, p3, p4, step, g)
            hi = w - 1
        for c in range(np.uint64(lo), np.uint64(hi)):
            _dual2_px(c, c + one, F1, dn, u, un, v, vn, p1, p2, p3, p4, step, g)


@njit(cache=True, inline="always")
def _row_stats(buf, r, spans, count, row_change):
    """Per-tile maxima of buf on row r's active spans into row_change[r]; returns the row's sum."""
    tr = r // TILE
    acc = 0.0
    for k in range(count[tr]):
        lo = spans[tr, k, 0]
        hi = spans[tr, k, 1]
        for t0 in range(lo, hi, TILE):
            mx = 0.0
            for c in range(t0, min(t0 + TILE, hi)):
                mx = max(mx, buf[c])
                acc += buf[c]
            row_change[r, t0 // TILE] = mx
    return acc


@njit(cache=True, parallel=True, error_model="numpy")
def _w_bands(bands, spans, count, K1, A1, A2, K2, B1, B2, ux, uy, vx, vy, p1, p2, p3, p4, halo, upsnap, lam, inv_c,
             theta, eps2, n_irls, step, g, row_change, row_total):
    """One inner iteration of the w step in one parallel region (see the section's comment):
    band b owns rows bands[b] .. bands[b + 1] - 1; ``halo[b]`` holds the snapshot of the row
    below it (ux, uy, vx, vy, p1 .. p4) and is updated in place, ``upsnap[b]`` p2, p4 of the
    row above it."""
    h, w = ux.shape
    nb = bands.shape[0] - 1
    for b in prange(nb):
        r0 = bands[b]
        r1 = bands[b + 1]
        buf = np.empty(w)
        last = r1 + 1 if r1 < h else r1
        for r in range(r0, last):
            if r == r1:
                hx = halo[b]
                _w_row(r, h, w, spans, count, K1, A1, A2, K2, B1, B2, hx[0], hx[1], hx[2], hx[3], hx[4], hx[5],
                       p2[r - 1], hx[6], hx[7], p4[r - 1], lam, inv_c, theta, eps2, n_irls, buf)
                continue
            if r == r0 and r0 > 0:
                q2u = upsnap[b, 0]
                q4u = upsnap[b, 1]
            else:
                q2u = p2[max(r - 1, 0)]
                q4u = p4[max(r - 1, 0)]
            _w_row(r, h, w, spans, count, K1, A1, A2, K2, B1, B2, ux[r], uy[r], vx[r], vy[r], p1[r], p2[r], q2u,
                   p3[r], p4[r], q4u, lam, inv_c, theta, eps2, n_irls, buf)
            row_total[r] = _row_stats(buf, r, spans, count, row_change)
        for r in range(r0, r1):
            if r + 1 < r1:
                un = ux[r + 1]
                vn = uy[r + 1]
            elif r1 < h:
                un = halo[b, 0]
                vn = halo[b, 1]
            else:
                un = ux[r]
                vn = uy[r]
            _dual2_row(r, h, w, spans, count, ux[r], un, uy[r], vn, p1[r], p2[r], p3[r], p4[r], step, g[r])


@njit(cache=True)
def _band_rows(h, nb):
    """Row bounds of ``nb`` bands of (nearly) equal height (at most h bands)."""
    nb = max(1, min(nb, h))
    bands = np.empty(nb + 1, np.int64)
    for b in range(nb + 1):
        bands[b] = (b * h) // nb
    return bands


@njit(cache=True)
def _snapshot(bands, below, above, halo, upsnap):
    """The rows next to each band's boundary, before the region that updates them: ``halo[b, k]`` = row
    ``bands[b + 1]`` of plane ``below[k]`` (the row below band b, which it recomputes), ``upsnap[b, k]`` = row
    ``bands[b] - 1`` of ``above[k]`` (the dual field of the row above, which its owner updates meanwhile)."""
    h = below[0].shape[0]
    for b in range(bands.shape[0] - 1):
        r1 = bands[b + 1]
        if r1 < h:
            for k in range(len(below)):
                halo[b, k] = below[k][r1]
        r0 = bands[b]
        if r0 > 0:
            for k in range(len(above)):
                upsnap[b, k] = above[k][r0 - 1]


@njit(cache=True, parallel=True)
def _w_planes(coef, which, ox, oy, s, K1, A1, A2, K2, B1, B2):
    """The w step's data terms as planes: r1 ~ K1 + A1 wx + A2 wy, r2 ~ K2 + B1 wx + B2 wy
    for flow ``which`` with the other flow (ox, oy) and s fixed (from :func:`aei_linearise`'s coef)."""
    h, w = s.shape
    if which == 1:
        ia, ib, io = 1, 7, 3   # own coefficients of r1, r2; the other flow's r1 index
    else:
        ia, ib, io = 3, 9, 1
    for r in prange(h):
        for c in range(w):
            sv = s[r, c]
            K1[r, c] = coef[r, c, 0] + coef[r, c, io] * ox[r, c] + coef[r, c, io + 1] * oy[r, c] + coef[r, c, 5] * sv
            K2[r, c] = (coef[r, c, 6] + coef[r, c, io + 6] * ox[r, c] + coef[r, c, io + 7] * oy[r, c]
                        + coef[r, c, 11] * sv)
            A1[r, c] = coef[r, c, ia]
            A2[r, c] = coef[r, c, ia + 1]
            B1[r, c] = coef[r, c, ib]
            B2[r, c] = coef[r, c, ib + 1]


@njit(cache=True)
def _aei_inner_w(coef, which, ux, uy, vx, vy, ox, oy, s, p1, p2, p3, p4, lam, inv_c, theta, tau, eps, n_irls,
                 n_iter, tol, tile_tol, active, g, nthreads):
    h, w = ux.shape
    row_change = np.zeros((h, active.shape[1]))
    row_total = np.zeros(h)
    step = tau / theta
    eps2 = eps * eps
    K1 = np.empty((h, w), np.float32)
    A1 = np.empty((h, w), np.float32)
    A2 = np.empty((h, w), np.float32)
    K2 = np.empty((h, w), np.float32)
    B1 = np.empty((h, w), np.float32)
    B2 = np.empty((h, w), np.float32)
    _w_planes(coef, which, ox, oy, s, K1, A1, A2, K2, B1, B2)
    bands = _band_rows(h, nthreads)
    nb = bands.shape[0] - 1
    halo = np.zeros((nb, 8, w), np.float32)
    upsnap = np.zeros((nb, 2, w), np.float32)
    visited = 0
    it = 0
    while it < n_iter:
        if tile_tol < 0:
            active[:, :] = 1
        n = _count(active)
        if n == 0:
            break
        visited += n
        spans, count = _spans(active, w)
        _snapshot(bands, (ux, uy, vx, vy, p1, p2, p3, p4), (p2, p4), halo, upsnap)
        _w_bands(bands, spans, count, K1, A1, A2, K2, B1, B2, ux, uy, vx, vy, p1, p2, p3, p4, halo, upsnap, lam,
                 inv_c, theta, eps2, n_irls, step, g, row_change, row_total)
        it += 1
        if _finish_iteration(row_change, row_total, active, tile_tol, h, w) < tol * tol:
            break
    return it, visited


def aei_inner_w(coef, which, ux, uy, vx, vy, ox, oy, s, p1, p2, p3, p4, lam, inv_c, theta, tau, eps, n_irls,
                n_iter, tol, tile_tol, active, g):
    """Inner iterations for flow ``which`` (1: w1, 2: w2) with the other
    flow (ox, oy) and s fixed: pointwise step (IRLS descent on the
    eps-regularised L1, warm-started from v), TV step u = v + theta div p,
    Chambolle dual step with TV weights ``g``; one parallel region per
    iteration, one band of rows per Numba thread. Returns (iterations,
    tile-iterations visited)."""
    return _aei_inner_w(coef, which, ux, uy, vx, vy, ox, oy, s, p1, p2, p3, p4, lam, inv_c, theta, tau, eps, n_irls,
                        n_iter, tol, tile_tol, active, g, get_num_threads())


# -- two-frame TV-L1: thresholding step + TV step + dual step, one parallel region per inner iteration --
# As the AEI w step below (see the comment above :func:`_irls2_step`): contiguous float32 rows,
# unsigned column indices with the boundary columns peeled off, error_model="numpy" (the one
# divisor, |grad|^2 + 1e-12, is positive), one band of rows per thread with a halo row, so that
# the results do not depend on the thread count. The thresholding step needs u at the pixel only,
# so it is fused with the TV step into one vectorised column loop.

EPS12 = np.float32(1e-12)


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _tvl1_px(c, cl, lf, rt, up, dn, rc, ga, gb, ux, uy, p1, p2, p2u, p3, p4, p4u, lt, theta, buf):
    """Zach's thresholding v = u + t grad, t = clip(-rho / |grad|^2, -lt, lt) (branch-free), then the
    TV step u = v + theta div p at column c of a row (cl, lf, rt, up, dn as in :func:`_w_tv`).
    buf[c] = the squared update."""
    a = ga[c]
    b = gb[c]
    x1 = ux[c]
    x2 = uy[c]
    rho = rc[c] + a * x1 + b * x2
    t = min(max(-rho / (a * a + b * b + EPS12), -lt), lt)
    d1 = rt * p1[c] - lf * p1[cl] + dn * p2[c] - up * p2u[c]
    d2 = rt * p3[c] - lf * p3[cl] + dn * p4[c] - up * p4u[c]
    n1 = x1 + t * a + theta * d1
    n2 = x2 + t * b + theta * d2
    ux[c] = n1
    uy[c] = n2
    buf[c] = (n1 - x1) * (n1 - x1) + (n2 - x2) * (n2 - x2)


@njit(cache=True, inline="always", error_model="numpy")
def _tvl1_row(r, h, w, spans, count, rc, ga, gb, ux, uy, p1, p2, p2u, p3, p4, p4u, lt, theta, buf):
    """Thresholding and TV step of row r on its active spans (rc ... p4u: that row's arrays)."""
    tr = r // TILE
    up = F1 if r > 0 else F0
    dn = F1 if r < h - 1 else F0
    lt = np.float32(lt)
    theta = np.float32(theta)
    one = np.uint64(1)
    for k in range(count[tr]):
        lo = spans[tr, k, 0]
        hi = spans[tr, k, 1]
        if lo == 0:
            _tvl1_px(np.uint64(0), np.uint64(0), F0, F1 if w > 1 else F0, up, dn, rc, ga, gb, ux, uy, p1, p2, p2u,
                     p3, p4, p4u, lt, theta, buf)
            lo = 1
        if hi == w and hi > lo:
            _tvl1_px(np.uint64(w - 1), np.uint64(w - 2), F1, F0, up, dn, rc, ga, gb, ux, uy, p1, p2, p2u, p3, p4,
                     p4u, lt, theta, buf)
            hi = w - 1
        for c in range(np.uint64(lo), np.uint64(hi)):
            _tvl1_px(c, c - one, F1, F1, up, dn, rc, ga, gb, ux, uy, p1, p2, p2u, p3, p4, p4u, lt, theta, buf)


@njit(cache=True, parallel=True, error_model="numpy")
def _tvl1_bands(bands, spans, count, rho_c, gx, gy, u1, u2, p11, p12, p21, p22, halo, upsnap, lt, theta, step, g,
                row_change, row_total):
    """One inner iteration of two-frame TV-L1 in one parallel region: band b owns rows
    bands[b] .. bands[b + 1] - 1; ``halo[b]`` holds the snapshot of the row below it
    (u1, u2, p11, p12, p21, p22), updated in place, ``upsnap[b]`` p12, p22 of the row above it."""
    h, w = u1.shape
    nb = bands.shape[0] - 1
    for b in prange(nb):
        r0 = bands[b]
        r1 = bands[b + 1]
        buf = np.empty(w)
        last = r1 + 1 if r1 < h else r1
        for r in range(r0, last):
            if r == r1:
                hx = halo[b]
                _tvl1_row(r, h, w, spans, count, rho_c[r], gx[r], gy[r], hx[0], hx[1], hx[2], hx[3], p12[r - 1],
                          hx[4], hx[5], p22[r - 1], lt, theta, buf)
                continue
            if r == r0 and r0 > 0:
                q2u = upsnap[b, 0]
                q4u = upsnap[b, 1]
            else:
                q2u = p12[max(r - 1, 0)]
                q4u = p22[max(r - 1, 0)]
            _tvl1_row(r, h, w, spans, count, rho_c[r], gx[r], gy[r], u1[r], u2[r], p11[r], p12[r], q2u, p21[r],
                      p22[r], q4u, lt, theta, buf)
            row_total[r] = _row_stats(buf, r, spans, count, row_change)
        for r in range(r0, r1):
            if r + 1 < r1:
                un = u1[r + 1]
                vn = u2[r + 1]
            elif r1 < h:
                un = halo[b, 0]
                vn = halo[b, 1]
            else:
                un = u1[r]
                vn = u2[r]
            _dual2_row(r, h, w, spans, count, u1[r], un, u2[r], vn, p11[r], p12[r], p21[r], p22[r], step, g[r])


@njit(cache=True, nogil=True)
def _tvl1_inner(rho_c, gx, gy, u1, u2, p11, p12, p21, p22, lt, theta, tau, n_iter, tol, tile_tol, active, g,
                nthreads):
    h, w = u1.shape
    row_change = np.zeros((h, active.shape[1]))
    row_total = np.zeros(h)
    step = tau / theta
    bands = _band_rows(h, nthreads)
    nb = bands.shape[0] - 1
    halo = np.zeros((nb, 6, w), np.float32)
    upsnap = np.zeros((nb, 2, w), np.float32)
    visited = 0
    it = 0
    while it < n_iter:
        if tile_tol < 0:
            active[:, :] = 1
        n = _count(active)
        if n == 0:
            break
        visited += n
        spans, count = _spans(active, w)
        _snapshot(bands, (u1, u2, p11, p12, p21, p22), (p12, p22), halo, upsnap)
        _tvl1_bands(bands, spans, count, rho_c, gx, gy, u1, u2, p11, p12, p21, p22, halo, upsnap, lt, theta, step, g,
                    row_change, row_total)
        it += 1
        if _finish_iteration(row_change, row_total, active, tile_tol, h, w) < tol * tol:
            break
    return it, visited


def tvl1_inner(rho_c, gx, gy, u1, u2, p11, p12, p21, p22, lt, theta, tau, n_iter, tol, tile_tol, active, g):
    """The inner iterations of one warp of two-frame TV-L1 (Zach et al.).

    The data term is linearised: rho(u) = rho_c + gx u1 + gy u2 (float32 (H, W) planes, C-contiguous,
    as every array here). Each iteration: thresholding step v = TH(u) (closed form with weight
    ``lt`` = theta / alpha), TV step u = v + theta div p, dual step
    p <- (p + tau/theta grad u) / (1 + tau/theta |grad u| / g); in float32 arithmetic, one parallel
    region per iteration, one band of rows per Numba thread (the results do not depend on the
    thread count). Stops after ``n_iter`` iterations or when the mean squared update falls below
    ``tol**2``. ``active`` (uint8 tiles) is updated in place. Returns
    (iterations done, tile-iterations visited).
    """
    return _tvl1_inner(rho_c, gx, gy, u1, u2, p11, p12, p21, p22, lt, theta, tau, n_iter, tol, tile_tol, active, g,
                       get_num_threads())


@njit(cache=True)
def aei_inner_s(coef, w1x, w1y, w2x, w2y, us, vs, p1, p2, lam, inv_c, theta, tau, eps, n_irls, n_iter, tol,
                tile_tol, active, g):
    """Inner iterations for the occlusion time s in [0, 1] (flows fixed),
    pointwise step by the descent; ``theta = 0`` means no TV on s (beta = 0:
    the pointwise minimiser)."""
    h, w = us.shape
    row_change = np.zeros((h, active.shape[1]))
    row_total = np.zeros(h)
    step = tau / theta if theta > 0 else 0.0
    eps2 = eps * eps
    visited = 0
    it = 0
    while it < n_iter:
        if tile_tol < 0:
            active[:, :] = 1
        n = _count(active)
        if n == 0:
            break
        visited += n
        spans, count = _spans(active, w)
        _aei_pass_s(spans, count, coef, w1x, w1y, w2x, w2y, us, vs, p1, p2, lam, inv_c, theta, eps2, n_irls,
                    row_change, row_total)
        if theta > 0:
            _dual_pass1(spans, count, us, p1, p2, step, g)
        it += 1
        if _finish_iteration(row_change, row_total, active, tile_tol, h, w) < tol * tol:
            break
    return it, visited


# -- median filter -----------------------------------------------------------------

@njit(cache=True, inline="always")
def _select(buf, n, k):
    """The k-th smallest of buf[:n] (quickselect, median-of-three pivots; reorders buf)."""
    lo = 0
    hi = n - 1
    while hi > lo:
        mid = (lo + hi) // 2
        a, b, c = buf[lo], buf[mid], buf[hi]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
            if a > b:
                b = a
        pivot = b
        i = lo
        j = hi
        while i <= j:
            while buf[i] < pivot:
                i += 1
            while buf[j] > pivot:
                j -= 1
            if i <= j:
                t = buf[i]
                buf[i] = buf[j]
                buf[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return buf[k]
    return buf[k]


@njit(cache=True, parallel=True, nogil=True)
def median_filter(u, radius, out):
    """Median over the (2 radius + 1)^2 window, clipped at the border (the
    window shrinks; with an even count the mean of the two middle values)."""
    h, w = u.shape
    n = (2 * radius + 1) ** 2
    for r in prange(h):
        buf = np.empty(n, np.float32)
        r0 = max(0, r - radius)
        r1 = min(h, r + radius + 1)
        for c in range(w):
            m = 0
            for i in range(r0, r1):
                for j in range(max(0, c - radius), min(w, c + radius + 1)):
                    buf[m] = u[i, j]
                    m += 1
            if m % 2:
                out[r, c] = _select(buf, m, m // 2)
            else:
                hi = _select(buf, m, m // 2)
                lo = buf[0]
                for q in range(1, m // 2):
                    if buf[q] > lo:
                        lo = buf[q]
                out[r, c] = 0.5 * (lo + hi)


# -- 5x5 median by a selection network (the two-frame solver's median) -----------
# The comparators of Batcher's odd-even merge sort of 32 wires, less those that touch the 7
# wires past 25 (padded with +inf: they are no-ops) and those on which the middle output
# (wire 12) does not depend: 113 compare-exchanges. Each is applied to a whole image row
# at a time over 25 contiguous float32 planes (the window's 25 taps), so the column loop
# vectorises (min/max lanes); the border pixels, whose clipped windows have fewer taps,
# take :func:`median_filter`'s quickselect.

def _median25_network() -> np.ndarray:
    pairs = []
    p = 1
    while p < 32:
        k = p
        while k >= 1:
            for j in range(k % p, 32 - k, 2 * k):
                for i in range(min(k, 32 - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p) and i + j + k < 25:
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    need, keep = {12}, []
    for a, b in reversed(pairs):
        if a in need or b in need:
            keep.append((a, b))
            need |= {a, b}
    return np.array(keep[::-1], np.int64)


MEDIAN25 = _median25_network()


@njit(cache=True, inline="always")
def _median_px(u, r, c, radius, buf):
    """:func:`median_filter` at one pixel (window clipped at the border)."""
    h, w = u.shape
    m = 0
    for i in range(max(0, r - radius), min(h, r + radius + 1)):
        for j in range(max(0, c - radius), min(w, c + radius + 1)):
            buf[m] = u[i, j]
            m += 1
    if m % 2:
        return _select(buf, m, m // 2)
    hi = _select(buf, m, m // 2)
    lo = buf[0]
    for q in range(1, m // 2):
        if buf[q] > lo:
            lo = buf[q]
    return 0.5 * (lo + hi)


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def median5(u, network, out):
    """5x5 median of float32 ``u`` into ``out``, the same values as :func:`median_filter` with
    radius 2 (the window clipped at the border); ``network``: :data:`MEDIAN25`."""
    h, w = u.shape
    if h < 5 or w < 5:
        median_filter(u, 2, out)
        return
    n = np.uint64(w - 4)
    for r in prange(h):
        sbuf = np.empty(25, np.float32)
        if r < 2 or r >= h - 2:
            for c in range(w):
                out[r, c] = _median_px(u, r, c, 2, sbuf)
            continue
        taps = np.empty((25, w - 4), np.float32)
        for i in range(5):
            src = u[r - 2 + i]
            for j in range(5):
                dst = taps[i * 5 + j]
                for c in range(n):
                    dst[c] = src[c + np.uint64(j)]
        for k in range(network.shape[0]):
            ra = taps[network[k, 0]]
            rb = taps[network[k, 1]]
            for c in range(n):
                x = ra[c]
                y = rb[c]
                ra[c] = min(x, y)
                rb[c] = max(x, y)
        mid = taps[12]
        dst = out[r]
        for c in range(n):
            dst[c + np.uint64(2)] = mid[c]
        for c in (0, 1, w - 2, w - 1):
            out[r, c] = _median_px(u, r, c, 2, sbuf)


# -- AEI: exact data term of s on a grid (the s search) -------------------------

@njit(cache=True, inline="always")
def _path_cum(img, c, r, vx, vy, tau, nk, spacing, f, e):
    """Along the path (c, r) + t (vx, vy), t in [tau, tau + 1]: f[j] = the
    integral over [tau, tau + j / nk] (trapezoid rule on sub-intervals of at
    most ``spacing`` px) and e[j] = the image at tau + j / nk, j = 0..nk."""
    m = max(1, int(math.ceil(math.sqrt(vx * vx + vy * vy) / (nk * spacing))))
    dt = 1.0 / (nk * m)
    t = tau
    prev = _sample1(img, c + t * vx, r + t * vy)
    e[0] = prev
    f[0] = 0.0
    acc = 0.0
    for j in range(1, nk + 1):
        for q in range(m):
            t = tau + ((j - 1) * m + q + 1) * dt
            cur = _sample1(img, c + t * vx, r + t * vy)
            acc += 0.5 * (prev + cur) * dt
            prev = cur
        f[j] = acc
        e[j] = prev


@njit(cache=True, parallel=True, fastmath=FAST)
def aei_s_table(img1, img2, blur, w1x, w1y, w2x, w2y, tau1, tau2, spacing, lam, eps, active, table):
    """``table[r, c, k]`` = |B_pred(s_k) - B|_eps + lam |I1(p1(s_k)) - I2(p2(s_k))|_eps
    for s_k = k / K (K = table.shape[2] - 1), the flows fixed: the exact
    (not linearised) data term of Eq. 10 + Eq. 11 as a function of s. The
    path integrals by the trapezoid rule on sub-intervals of at most
    ``spacing`` px, accumulated once along each whole path."""
    h, w = blur.shape
    nk = table.shape[2] - 1
    eps2 = eps * eps
    spans, count = _spans(active, w)
    for r in prange(h):
        tr = r // TILE
        f1 = np.empty(nk + 1)
        e1 = np.empty(nk + 1)
        f2 = np.empty(nk + 1)
        e2 = np.empty(nk + 1)
        for k in range(count[tr]):
            for c in range(spans[tr, k, 0], spans[tr, k, 1]):
                _path_cum(img1, c, r, -w1x[r, c], -w1y[r, c], tau1, nk, spacing, f1, e1)
                _path_cum(img2, c, r, w2x[r, c], w2y[r, c], tau2, nk, spacing, f2, e2)
                b = blur[r, c]
                for j in range(nk + 1):
                    z1 = f1[j] + f2[nk - j] - b
                    z2 = e1[j] - e2[nk - j]
                    table[r, c, j] = math.sqrt(z1 * z1 + eps2) + lam * math.sqrt(z2 * z2 + eps2)


@njit(cache=True, inline="always")
def _best_s(img1, img2, b, r, c, ax, ay, bx, by, tau1, tau2, spacing, lam, eps2, nk, cap, f1, e1, f2, e2):
    """(min over k, argmin k) of the exact data term at s_k = k / nk (one
    column of :func:`aei_s_table`, with Eq. 11's term capped at ``cap``) for
    the paths w1 = (ax, ay), w2 = (bx, by)."""
    _path_cum(img1, c, r, -ax, -ay, tau1, nk, spacing, f1, e1)
    _path_cum(img2, c, r, bx, by, tau2, nk, spacing, f2, e2)
    best = 1e300
    kbest = 0
    for j in range(nk + 1):
        z1 = f1[j] + f2[nk - j] - b
        z2 = e1[j] - e2[nk - j]
        v = math.sqrt(z1 * z1 + eps2) + lam * min(math.sqrt(z2 * z2 + eps2), cap)
        if v < best:
            best = v
            kbest = j
    return best, kbest


@njit(cache=True, parallel=True)
def aei_fuse(img1, img2, blur, w1x, w1y, w2x, w2y, s, rows, cols, radii, tau1, tau2, spacing, lam, eps, nk,
             ratio, floor, cap, out):
    """Neighbour fusion of the paths at the listed pixels (rows[i], cols[i]):
    for each offset d = (+-R, 0), (0, +-R), R in ``radii`` (clamped to the
    image), the candidates (w1(x + d), w2(x)), (w1(x), w2(x + d)) and
    (w1(x + d), w2(x + d)) are scored by the exact data term at their best
    s_k = k / nk (Eq. 10 + lam Eq. 11, as :func:`aei_s_table`); the best one
    replaces the pixel's (w1, w2, s) if it is below ``ratio`` times the
    pixel's own best score and that is above ``floor``. Reads the input fields only; ``out`` (5, n) gets
    w1x, w1y, w2x, w2y, s per listed pixel (unchanged ones copied). Moves
    an occlusion boundary of w1 or w2 onto the place the long exposure
    shows it, a move the descent cannot make (the data term is not convex
    across a layer boundary)."""
    h, w = blur.shape
    n = rows.shape[0]
    eps2 = eps * eps
    for i in prange(n):
        r = rows[i]
        c = cols[i]
        f1 = np.empty(nk + 1)
        e1 = np.empty(nk + 1)
        f2 = np.empty(nk + 1)
        e2 = np.empty(nk + 1)
        ax = w1x[r, c]
        ay = w1y[r, c]
        bx = w2x[r, c]
        by = w2y[r, c]
        b = blur[r, c]
        own, _ = _best_s(img1, img2, b, r, c, ax, ay, bx, by, tau1, tau2, spacing, lam, eps2, nk, cap, f1, e1, f2, e2)
        best = ratio * own if own > floor else -1.0
        nax, nay, nbx, nby, ns = ax, ay, bx, by, s[r, c]
        for ri in range(radii.shape[0]):
            rad = radii[ri]
            for dirn in range(4):
                rr = r
                cc = c
                if dirn == 0:
                    cc = min(c + rad, w - 1)
                elif dirn == 1:
                    cc = max(c - rad, 0)
                elif dirn == 2:
                    rr = min(r + rad, h - 1)
                else:
                    rr = max(r - rad, 0)
                qax = w1x[rr, cc]
                qay = w1y[rr, cc]
                qbx = w2x[rr, cc]
                qby = w2y[rr, cc]
                d1 = abs(qax - ax) + abs(qay - ay) > 0.25
                d2 = abs(qbx - bx) + abs(qby - by) > 0.25
                for kind in range(3):
                    if kind == 0:
                        if not d1:
                            continue
                        cax, cay, cbx, cby = qax, qay, bx, by
                    elif kind == 1:
                        if not d2:
                            continue
                        cax, cay, cbx, cby = ax, ay, qbx, qby
                    else:
                        if not (d1 and d2):
                            continue
                        cax, cay, cbx, cby = qax, qay, qbx, qby
                    v, kb = _best_s(img1, img2, b, r, c, cax, cay, cbx, cby, tau1, tau2, spacing, lam, eps2, nk,
                                    cap, f1, e1, f2, e2)
                    if v < best:
                        best = v
                        nax, nay, nbx, nby, ns = cax, cay, cbx, cby, kb / nk
        out[0, i] = nax
        out[1, i] = nay
        out[2, i] = nbx
        out[3, i] = nby
        out[4, i] = ns


@njit(cache=True, inline="always")
def _s_search(tab, u, inv_c):
    """argmin over s in [0, 1] of D(s) + (s - u)^2 inv_c / 2, D piecewise linear
    through the table's values at s_k = k / K: the exact minimiser of each
    segment (a quadratic plus a line), best segment wins (the first on a tie).
    Branch-free inner loop (min/max and selects), the division by ``inv_c``
    hoisted: the hot loop of the s step."""
    nk = tab.shape[0] - 1
    c_inv = 1.0 / inv_c
    half = 0.5 * inv_c
    dk = 1.0 / nk
    best = 0.0
    bestv = 1e300
    t0 = np.float64(tab[0])
    for j in range(nk):
        a = j * dk
        bnd = (j + 1) * dk
        t1 = np.float64(tab[j + 1])
        slope = (t1 - t0) * nk
        # minimiser of tab[j] + slope (s - a) + inv_c/2 (s - u)^2 on [a, b]
        s = min(max(u - slope * c_inv, a), bnd)
        d = s - u
        v = t0 + slope * (s - a) + half * d * d
        take = v < bestv
        bestv = v if take else bestv
        best = s if take else best
        t0 = t1
    return best


# -- AEI: the s step with the exact tabulated data term, one parallel region per inner iteration --
# As the w step above: bands of rows with a halo row, unsigned column indices; the search
# runs over the grid segments in the outer loop and over a row's pixels in the inner one
# (vectorised), on the table transposed into (K + 1) planes.

@njit(cache=True, parallel=True)
def _table_planes(table, planes):
    """planes[k, r, c] = table[r, c, k]."""
    h, w, nk1 = table.shape
    for r in prange(h):
        for c in range(w):
            for k in range(nk1):
                planes[k, r, c] = table[r, c, k]


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _s_segment(c, t0, t1, us, best, bestv, a, bnd, nk, c_inv, half):
    """One segment [a, bnd] of :func:`_s_search` at column c (t0, t1: the planes' rows of its ends)."""
    u = us[c]
    lo = t0[c]
    slope = (t1[c] - lo) * nk
    s = min(max(u - slope * c_inv, a), bnd)
    d = s - u
    v = lo + slope * (s - a) + half * d * d
    take = v < bestv[c]
    bestv[c] = v if take else bestv[c]
    best[c] = s if take else best[c]


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _s_tv(c, cl, lf, rt, up, dn, us, vs, best, p1, p2, p2u, theta, buf):
    """v = the search's minimiser; TV step u = clip(v + theta div p, 0, 1) at column c (as :func:`_w_tv`)."""
    x0 = us[c]
    v = best[c]
    d = rt * p1[c] - lf * p1[cl] + dn * p2[c] - up * p2u[c]
    n = min(F1, max(F0, v + theta * d))
    vs[c] = v
    us[c] = n
    buf[c] = (n - x0) * (n - x0)


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _s_plain(c, us, vs, best, buf):
    """theta = 0 (no TV on s): u = v."""
    x0 = us[c]
    v = best[c]
    vs[c] = v
    us[c] = v
    buf[c] = (v - x0) * (v - x0)


@njit(cache=True, inline="always", error_model="numpy")
def _s_row(r, h, w, spans, count, planes, us, vs, p1, p2, p2u, inv_c, theta, buf, best, bestv):
    tr = r // TILE
    up = F1 if r > 0 else F0
    dn = F1 if r < h - 1 else F0
    nk = planes.shape[0] - 1
    nkf = np.float32(nk)
    c_inv = np.float32(1.0 / inv_c)
    half = np.float32(0.5 * inv_c)
    theta = np.float32(theta)
    dk = 1.0 / nk
    one = np.uint64(1)
    for k in range(count[tr]):
        lo = spans[tr, k, 0]
        hi = spans[tr, k, 1]
        for c in range(np.uint64(lo), np.uint64(hi)):
            best[c] = F0
            bestv[c] = SBIG
        for j in range(nk):
            t0 = planes[j, r]
            t1 = planes[j + 1, r]
            a = np.float32(j * dk)
            bnd = np.float32((j + 1) * dk)
            for c in range(np.uint64(lo), np.uint64(hi)):
                _s_segment(c, t0, t1, us, best, bestv, a, bnd, nkf, c_inv, half)
        if theta > 0:
            if lo == 0:
                _s_tv(np.uint64(0), np.uint64(0), F0, F1 if w > 1 else F0, up, dn, us, vs, best, p1, p2, p2u, theta,
                      buf)
                lo = 1
            if hi == w and hi > lo:
                _s_tv(np.uint64(w - 1), np.uint64(w - 2), F1, F0, up, dn, us, vs, best, p1, p2, p2u, theta, buf)
                hi = w - 1
            for c in range(np.uint64(lo), np.uint64(hi)):
                _s_tv(c, c - one, F1, F1, up, dn, us, vs, best, p1, p2, p2u, theta, buf)
        else:
            for c in range(np.uint64(lo), np.uint64(hi)):
                _s_plain(c, us, vs, best, buf)


@njit(cache=True, inline="always", fastmath=FAST, error_model="numpy")
def _dual1_px(c, cr, rt, dn, u, un, p1, p2, step, g):
    """Chambolle's dual step (:func:`_dual_update`) at column c (as :func:`_dual2_px`)."""
    gx = rt * (u[cr] - u[c])
    gy = dn * (un[c] - u[c])
    ng = F1 + step / g[c] * math.sqrt(gx * gx + gy * gy)
    p1[c] = (p1[c] + step * gx) / ng
    p2[c] = (p2[c] + step * gy) / ng


@njit(cache=True, inline="always", error_model="numpy")
def _dual1_row(r, h, w, spans, count, u, un, p1, p2, step, g):
    tr = r // TILE
    dn = F1 if r < h - 1 else F0
    step = np.float32(step)
    one = np.uint64(1)
    for k in range(count[tr]):
        lo = spans[tr, k, 0]
        hi = spans[tr, k, 1]
        if hi == w:
            _dual1_px(np.uint64(w - 1), np.uint64(w - 1), F0, dn, u, un, p1, p2, step, g)
            hi = w - 1
        for c in range(np.uint64(lo), np.uint64(hi)):
            _dual1_px(c, c + one, F1, dn, u, un, p1, p2, step, g)


@njit(cache=True, parallel=True, error_model="numpy")
def _s_bands(bands, spans, count, planes, us, vs, p1, p2, halo, upsnap, inv_c, theta, step, g, row_change, row_total):
    """One inner iteration of the s search step in one parallel region (as :func:`_w_bands`;
    ``halo[b]``: us, vs, p1, p2 of the row below band b, ``upsnap[b, 0]``: p2 of the row above)."""
    h, w = us.shape
    nb = bands.shape[0] - 1
    for b in prange(nb):
        r0 = bands[b]
        r1 = bands[b + 1]
        buf = np.empty(w)
        best = np.empty(w, np.float32)
        bestv = np.empty(w, np.float32)
        last = r1 + 1 if r1 < h and theta > 0 else r1
        for r in range(r0, last):
            if r == r1:
                hx = halo[b]
                _s_row(r, h, w, spans, count, planes, hx[0], hx[1], hx[2], hx[3], p2[r - 1], inv_c, theta, buf, best,
                       bestv)
                continue
            q2u = upsnap[b, 0] if r == r0 and r0 > 0 else p2[max(r - 1, 0)]
            _s_row(r, h, w, spans, count, planes, us[r], vs[r], p1[r], p2[r], q2u, inv_c, theta, buf, best, bestv)
            row_total[r] = _row_stats(buf, r, spans, count, row_change)
        if theta > 0:
            for r in range(r0, r1):
                if r + 1 < r1:
                    un = us[r + 1]
                elif r1 < h:
                    un = halo[b, 0]
                else:
                    un = us[r]
                _dual1_row(r, h, w, spans, count, us[r], un, p1[r], p2[r], step, g[r])


@njit(cache=True)
def _aei_inner_s_search(table, us, vs, p1, p2, inv_c, theta, tau, n_iter, tol, tile_tol, active, g, nthreads):
    h, w = us.shape
    row_change = np.zeros((h, active.shape[1]))
    row_total = np.zeros(h)
    step = tau / theta if theta > 0 else 0.0
    planes = np.empty((table.shape[2], h, w), np.float32)
    _table_planes(table, planes)
    bands = _band_rows(h, nthreads)
    nb = bands.shape[0] - 1
    halo = np.zeros((nb, 4, w), np.float32)
    upsnap = np.zeros((nb, 1, w), np.float32)
    visited = 0
    it = 0
    while it < n_iter:
        if tile_tol < 0:
            active[:, :] = 1
        n = _count(active)
        if n == 0:
            break
        visited += n
        spans, count = _spans(active, w)
        _snapshot(bands, (us, vs, p1, p2), (p2,), halo, upsnap)
        _s_bands(bands, spans, count, planes, us, vs, p1, p2, halo, upsnap, inv_c, theta, step, g, row_change,
                 row_total)
        it += 1
        if _finish_iteration(row_change, row_total, active, tile_tol, h, w) < tol * tol:
            break
    return it, visited


def aei_inner_s_search(table, us, vs, p1, p2, inv_c, theta, tau, n_iter, tol, tile_tol, active, g):
    """Inner iterations for s with the exact tabulated data term (see
    :func:`aei_s_table`; the pointwise step is :func:`_s_search` at every
    pixel); otherwise as :func:`aei_inner_s`; one parallel region per
    iteration, as :func:`aei_inner_w`."""
    return _aei_inner_s_search(table, us, vs, p1, p2, inv_c, theta, tau, n_iter, tol, tile_tol, active, g,
                               get_num_threads())
