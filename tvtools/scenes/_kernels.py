"""Numba kernels of the fast exposure paths (:mod:`tvtools.scenes.rigid`, :mod:`tvtools.scenes.droplets`).

Imported lazily (``import numba`` costs about 0.3 s): only the first
exposure that takes a fast path imports this module. Every kernel has a
plain numpy/scipy counterpart that the tests compare it with:

* :func:`ndtr`, :func:`owens_t` -- ``scipy.special.ndtr`` / ``owens_t``
  (Owen's T by a 10-node Gauss-Legendre rule on [0, min(a, 1/a)] and the
  reflection T(h, a) = (Phi(h) Q(ah) + Phi(ah) Q(h)) / 2 - T(ah, 1/a) for
  a > 1: within 2e-14 of scipy);
* :func:`coverage_points` -- ``Shape.coverage`` of :mod:`tvtools.scenes.shapes`
  (same formulas, same cut-offs);
* :func:`texture_tables` -- ``SinTexture.grid``;
* :func:`rigid_exposure` -- the whole exposure, against the Romberg path and an
  independent Gauss-Legendre reference (tests/test_scenes_kernels.py).

Conventions as everywhere in :mod:`tvtools.scenes`: pixels (x, y) with y
down, times in seconds, object coordinates u = R(-theta) (x - centre).
"""

from __future__ import annotations

import math

import numpy as np

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import config, njit  # noqa: E402

#: As :data:`tvtools.scenes.shapes.CUTOFF` and :attr:`tvtools.scenes.shapes.Polygon.TAIL`.
CUTOFF = 6.0
TAIL = 8.5
_SQRT1_2 = 0.7071067811865476
_INV_2PI = 1.0 / (2.0 * math.pi)
_GLX, _GLW = np.polynomial.legendre.leggauss(10)  # Owen's T to 1.2e-14 of scipy
#: Bernoulli numbers B_2, B_4, ..., B_16 divided by (2m)! (Euler-Maclaurin end corrections).
_EM = np.array([1 / 6 / 2, -1 / 30 / 24, 1 / 42 / 720, -1 / 30 / 40320, 5 / 66 / 3628800,
                -691 / 2730 / 479001600, 7 / 6 / 87178291200, -3617 / 510 / 20922789888000])

#: Fewest panels of the first quadrature level of a run (with fewer, two levels can agree by chance: a
#: smooth S-shaped deviation from a straight line that vanishes at 0, 1/2 and 1 fools 1 vs 2 panels).
MIN_PANELS = 4

#: Droplets passing the pixel centre closer than this (px) split the quadrature at the closest approach,
#: where the distance has a (near-)kink sharper than the first level's spacing.
SPLIT_PASS = 0.25
#: Pixels per work unit of the exposure kernels.
CHUNK = 32
#: Path-table codes: 0 outside, 1 inside, 2 transition, KINK transition across a kink of the coverage
#: (a Radial sector boundary where a blade still covers), LINE0 + i transition near straight line i only.
KINK = 3
LINE0 = 4

# shape term kinds (see tvtools.scenes.rigid.encode_shape)
POLY, RECT, DISC, ROUNDRECT, BARS = 0, 1, 2, 3, 4


@njit(cache=True)
def ndtr(x):
    """Standard normal CDF Phi(x) (as scipy.special.ndtr)."""
    return 0.5 * math.erfc(-x * _SQRT1_2)


@njit(cache=True)
def _owens_small(h, a):
    """Owen's T(h, a) for h >= 0, 0 <= a <= 1: (1/2pi) int_0^a exp(-h^2 (1 + x^2) / 2) / (1 + x^2) dx."""
    if a == 0.0:
        return 0.0
    hh = -0.5 * h * h
    s = 0.0
    for j in range(_GLX.size):
        x = 0.5 * a * (_GLX[j] + 1.0)
        q = 1.0 + x * x
        s += _GLW[j] * math.exp(hh * q) / q
    return s * 0.5 * a * _INV_2PI


@njit(cache=True)
def owens_t(h, a):
    """Owen's T function T(h, a) (as scipy.special.owens_t)."""
    h = abs(h)
    sign = 1.0
    if a < 0.0:
        a = -a
        sign = -1.0
    if a <= 1.0:
        return sign * _owens_small(h, a)
    ah = a * h
    qh = 0.5 * math.erfc(h * _SQRT1_2)
    qah = 0.5 * math.erfc(ah * _SQRT1_2)
    return sign * (0.5 * ((1.0 - qh) * qah + (1.0 - qah) * qh) - _owens_small(ah, 1.0 / a))


@njit(cache=True)
def _owens_edge(h, s):
    """T(h, s / h) for h > 0 (the polygon edge correction), cheap when the end point is far (|s| >= 9).

    Then T(|s|, h / |s|) < 1e-18 and Q(|s|) < 1e-19, so T(h, s/h) = sign(s) Phi(|s|) Q(h) / 2 to 1e-18.
    """
    if s >= 9.0:
        return 0.5 * ndtr(s) * (0.5 * math.erfc(h * _SQRT1_2))
    if s <= -9.0:
        return -0.5 * ndtr(-s) * (0.5 * math.erfc(h * _SQRT1_2))
    return owens_t(h, s / h)


@njit(cache=True)
def _edge(d, sigma):
    """Coverage of the half-plane at signed distance d (as shapes.edge, cut at CUTOFF sigma)."""
    z = -d / sigma
    if z >= CUTOFF:
        return 1.0
    if z <= -CUTOFF:
        return 0.0
    return ndtr(z)


@njit(cache=True)
def _band(u, a, sigma):
    c = _edge(u - a, sigma) + _edge(-u - a, sigma) - 1.0
    return min(max(c, 0.0), 1.0)


@njit(cache=True)
def _shape_cov(u0, v0, ang, which, shp, par, E, sigma):
    """Coverage at object point (u0, v0) of the union of the terms with use[t] (as ``Shape.coverage``).

    ``shp`` rows: kind, fold, edge offsets, then 0/1 rows of terms to use (``which`` picks one); one column
    per term plus one (the last edge offset). Term t: optional fold into the sector of ``fold[t]`` copies centred on angle 0 (``Radial``; ``ang``
    is the point's angle atan2(v0, u0), any multiple of 2 pi off, or NaN to compute it), shift by
    (par[t, 0], par[t, 1]) (``Shifted``), then the primitive: polygon (edges E[eoff[t]:eoff[t + 1]],
    exact Gaussian measure by Owen's T), rectangle, disc, rounded rectangle, or bars. Union: 1 - prod(1 - c).
    One flat function on purpose: calls passing arrays cost reference counting in hot loops.
    """
    kind = shp[0]
    fold = shp[1]
    eoff = shp[2]
    use = shp[which]
    keep = 1.0
    reach = TAIL * sigma
    for t in range(kind.size - 1):
        if use[t] == 0:
            continue
        u = u0
        v = v0
        n = fold[t]
        if n > 0:
            sector = 2.0 * math.pi / n
            a = ang if ang == ang else math.atan2(v, u)
            k = int(np.rint(a / sector)) % n
            if k != 0:
                cs = math.cos(k * sector)
                sn = math.sin(k * sector)
                u, v = cs * u + sn * v, cs * v - sn * u
        u = u - par[t, 0]
        v = v - par[t, 1]
        kd = kind[t]
        if kd == POLY:
            e0 = eoff[t]
            e1 = eoff[t + 1]
            odd = False
            for e in range(e0, e1):
                y1 = E[e, 1]
                y2 = E[e, 3]
                if y1 != y2 and ((y1 > v) != (y2 > v)):
                    x1 = E[e, 0]
                    if u < x1 + (v - y1) * ((E[e, 2] - x1) / (y2 - y1)):
                        odd = not odd
            cov = 1.0 if odd else 0.0
            orient = par[t, 5]
            for e in range(e0, e1):
                length = E[e, 6]
                if length == 0.0:
                    continue
                x1 = E[e, 0]
                y1 = E[e, 1]
                dx = E[e, 4]
                dy = E[e, 5]
                along = (u - x1) * dx + (v - y1) * dy
                across = (v - y1) * dx - (u - x1) * dy
                if abs(across) < reach and along > -reach and along < length + reach:
                    qx = x1 - u
                    qy = y1 - v
                    s1 = (qx * dx + qy * dy) / sigma
                    s2 = s1 + length / sigma
                    hs = (dx * qy - dy * qx) / sigma
                    h = max(abs(hs), 1e-300)
                    if hs != 0.0:
                        corr = _owens_edge(h, s2) - _owens_edge(h, s1)
                        cov += orient * corr if hs > 0.0 else -orient * corr
            c = min(max(cov, 0.0), 1.0)
        elif kd == RECT:
            c = _band(u, par[t, 2], sigma) * _band(v, par[t, 3], sigma)
        elif kd == DISC:
            c = _edge(math.hypot(u, v) - par[t, 4], sigma)
        elif kd == ROUNDRECT:
            r = par[t, 4]
            qx = abs(u) - par[t, 2] + r
            qy = abs(v) - par[t, 3] + r
            c = _edge(math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0) - r, sigma)
        else:  # BARS
            p = par[t, 2]
            w = u + 0.5 * p
            c = _band(w - p * math.floor(w / p) - 0.5 * p, par[t, 3], sigma)
        keep *= 1.0 - c
    return 1.0 - keep


@njit(cache=True)
def coverage_points(u, v, which, shp, par, E, sigma):
    """Coverage of an encoded shape (terms of row ``which`` of ``shp``) at object points u, v (1-D arrays)."""
    out = np.empty(u.size)
    for i in range(u.size):
        out[i] = _shape_cov(u[i], v[i], math.nan, which, shp, par, E, sigma)
    return out


# --------------------------------------------------------------------------- textures


@njit(cache=True)
def _expi_row(g, x0, n, out):
    """out[i] = exp(2 pi i g (x0 + i)), by a recurrence re-anchored every 32 steps."""
    step = complex(math.cos(2.0 * math.pi * g), math.sin(2.0 * math.pi * g))
    z = 0j
    for i in range(n):
        if i % 32 == 0:
            ph = 2.0 * math.pi * g * (x0 + i)
            z = complex(math.cos(ph), math.sin(ph))
        out[i] = z
        z *= step


@njit(cache=True, nogil=True)
def texture_tables(fx, fy, wgain, theta, tx, ty, x0, nx, y0, ny):
    """Separable tables of a rotated, translated sinusoid texture at J poses.

    The texture (``SinTexture``) at pose j (angle theta[j], translation (tx[j], ty[j])) seen at pixel
    centre (x0 + c, y0 + r) is ``mean + Re sum_k UW[j, r, ch, k] * VT[j, c, k]``.
    ``wgain`` (K, C) holds coef * PSF gain.
    """
    J = theta.size
    K = fx.size
    C = wgain.shape[1]
    UW = np.empty((J, ny, C, K), np.complex128)
    VT = np.empty((J, nx, K), np.complex128)
    for j in range(J):
        c = math.cos(theta[j])
        s = math.sin(theta[j])
        col = np.empty(nx, np.complex128)
        row = np.empty(ny, np.complex128)
        for k in range(K):
            gx = c * fx[k] - s * fy[k]
            gy = s * fx[k] + c * fy[k]
            ph = -2.0 * math.pi * (gx * tx[j] + gy * ty[j])
            pz = complex(math.cos(ph), math.sin(ph))
            _expi_row(gx, x0, nx, col)
            _expi_row(gy, y0, ny, row)
            for i in range(nx):
                VT[j, i, k] = col[i]
            for ch in range(C):
                w = wgain[k, ch] * pz
                for r in range(ny):
                    UW[j, r, ch, k] = w * row[r]
    return UW, VT


# --------------------------------------------------------------------------- Legendre helpers


@njit(cache=True)
def _leg_eval(a, x):
    """sum_k a[k] P_k(x) by the three-term recurrence."""
    n = a.size
    p0 = 1.0
    s = a[0]
    if n == 1:
        return s
    p1 = x
    s += a[1] * x
    for k in range(1, n - 1):
        p2 = ((2 * k + 1) * x * p1 - k * p0) / (k + 1)
        s += a[k + 1] * p2
        p0 = p1
        p1 = p2
    return s


@njit(cache=True)
def _leg_antider(a, x):
    """int_{-1}^{x} sum_k a[k] P_k: Q_0 = x + 1, Q_k = (P_{k+1} - P_{k-1}) / (2k + 1)."""
    n = a.size
    s = a[0] * (x + 1.0)
    if n == 1:
        return s
    pm = 1.0  # P_{k-1}
    pk = x  # P_k
    for k in range(1, n):
        pn = ((2 * k + 1) * x * pk - k * pm) / (k + 1)  # P_{k+1}
        s += a[k] * (pn - pm) / (2 * k + 1)
        pm = pk
        pk = pn
    return s


@njit(cache=True)
def _leg_odd_derivs(a, x, scale, out, prev, cur):
    """out[m] = d^(2m+1)/dt^(2m+1) of sum_k a[k] P_k(x(t)) with dx/dt = scale, m = 0, 1, ...

    P_k^(j) by the recurrence P_{k+1}^(j) = ((2k + 1) (x P_k^(j) + j P_k^(j-1)) - k P_{k-1}^(j)) / (k + 1);
    ``prev``, ``cur``: scratch of size >= a.size.
    """
    n = a.size
    for m in range(out.size):
        out[m] = 0.0
    if n < 2:
        return
    cur[0] = 1.0
    cur[1] = x
    for k in range(1, n - 1):
        cur[k + 1] = ((2 * k + 1) * x * cur[k] - k * cur[k - 1]) / (k + 1)
    fac = 1.0
    for j in range(1, n):
        for k in range(n):
            prev[k] = cur[k]
        cur[0] = 0.0
        cur[1] = 1.0 if j == 1 else 0.0
        for k in range(1, n - 1):
            cur[k + 1] = ((2 * k + 1) * (x * cur[k] + j * prev[k]) - k * cur[k - 1]) / (k + 1)
        fac *= scale
        if j % 2 == 1 and (j - 1) // 2 < out.size:
            s = 0.0
            for k in range(n):
                s += a[k] * cur[k]
            out[(j - 1) // 2] = s * fac


# --------------------------------------------------------------------------- the rigid-layer exposure


@njit(cache=True)
def _search_le(arr, value):
    """Largest i with arr[i] <= value (arr non-decreasing; -1 if none)."""
    if value < arr[0]:
        return -1
    lo = 0
    hi = arr.size - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if arr[mid] <= value:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def _search_lt(arr, value):
    """Largest i with arr[i] < value (arr non-decreasing; -1 if none)."""
    if value <= arr[0]:
        return -1
    lo = 0
    hi = arr.size - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if arr[mid] < value:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def _pixel_coefs(p, r, c, bv, n, flat, tmean, UW, VT, Mleg, coefs, have, g):
    """Legendre coefficients (per channel) on panel p of the layer texture minus the background ``bv``."""
    if have[p]:
        return
    C = bv.size
    K = VT.shape[2]
    for ch in range(C):
        if flat:
            coefs[p, ch, 0] = tmean[ch] - bv[ch]
            for k in range(1, n):
                coefs[p, ch, k] = 0.0
            continue
        for j in range(n):
            jj = p * n + j
            s = 0.0
            for k in range(K):
                s += (UW[jj, r, ch, k] * VT[jj, c, k]).real
            g[j] = tmean[ch] + s - bv[ch]
        for k in range(n):
            acc = 0.0
            for j in range(n):
                acc += Mleg[k, j] * g[j]
            coefs[p, ch, k] = acc
    have[p] = True


@njit(cache=True)
def _state_at(value, nr, runs_st, runs_a, runs_b, skip_transition):
    for j in range(nr):
        if skip_transition and runs_st[j] >= 2:
            continue
        if runs_a[j] <= value <= runs_b[j]:
            return runs_st[j]
    return 0


@njit(cache=True)
def _chunk(kc, chunk, pix_f, pix_i, bvals, shp, par, E, bands_i, bands_f, cells, lines, grid, pan_of, pan, Mleg,
           tmean, UW, VT, texb, sc, out, res):
    """Pixels kc * chunk ... (kc + 1) * chunk of :func:`rigid_exposure`, with one set of scratch buffers."""
    px = pix_f[0]
    py = pix_f[1]
    ridx = pix_i[0]
    cidx = pix_i[1]
    band_off = bands_i[0]
    band_m = bands_i[1]
    band_cell = bands_f[0]
    band_period = bands_f[1]
    cell_state = cells[0]
    dist_up = cells[1]
    dist_dn = cells[2]
    tf = grid[0]
    tau = grid[1]
    ptx = grid[2]
    pty = grid[3]
    cth = grid[4]
    sth = grid[5]
    xloc = grid[6]
    pa = pan[0]
    pb = pan[1]
    tex_int = texb[0]
    tex_gl = texb[1]
    err = res[0]
    nsamp = res[1]
    conv = res[2]
    ax, ay, sigma = sc[0], sc[1], sc[2]
    rotating = sc[3] != 0.0
    d_band, band_lo = sc[4], sc[5]
    dirn = int(sc[6])
    s0, mx, my = sc[7], sc[8], sc[9]
    n = int(sc[10])
    flat = sc[11] != 0.0
    hf, speed_w, speed_v, step, tol_cov, d_tex, tail = sc[12], sc[13], sc[14], sc[15], sc[16], sc[17], sc[18]
    max_runs = int(sc[19])
    has_inv = sc[20] != 0.0
    N = px.size
    C = bvals.shape[1]
    Q = pa.size
    coefs = np.zeros((Q, C, max(n, 1)))
    have = np.zeros(Q, np.bool_)
    runs_st = np.empty(max_runs, np.int64)
    runs_a = np.empty(max_runs)
    runs_b = np.empty(max_runs)
    tr_a = np.empty(max_runs, np.int64)
    tr_b = np.empty(max_runs, np.int64)
    tr_code = np.empty(max_runs, np.int64)
    emd = np.zeros(8)
    prev = np.zeros(max(n, 2))
    cur = np.zeros(max(n, 2))
    g = np.zeros(max(n, 1))
    acc = np.zeros(C)
    corr_a = np.zeros((C, 8))
    corr_b = np.zeros((C, 8))
    sums = np.zeros(C)
    ends = np.zeros(C)
    row = np.zeros((5, C))
    new = np.zeros((5, C))
    for q in range(kc * chunk, min(N, (kc + 1) * chunk)):
        C = bvals.shape[1]
        Q = pa.size
        Nf = tf.size - 1
        T = tf[Nf] - tf[0]
        nb = band_m.size
        max_runs = runs_st.size
        bv = bvals[q]
        x = px[q]
        y = py[q]
        r = ridx[q]
        c = cidx[q]
        dx = x - ax
        dy = y - ay
        for ch in range(C):
            out[q, ch] = bv[ch]
        err[q] = 0.0
        nsamp[q] = 0
        conv[q] = 1.0
        for p in range(Q):
            have[p] = False
        # ---- band (radius, or offset across the motion) and starting position along the path
        if rotating:
            rho = math.hypot(dx, dy)
            b = int(rho / d_band)
            pos0 = math.atan2(dy, dx) - s0  # object angle at t0
            ang0 = pos0
        else:
            rho = 0.0
            b = int(math.floor(((mx * dy - my * dx) - band_lo) / d_band))  # across the motion
            pos0 = mx * dx + my * dy - s0  # along it
            ang0 = math.nan
        if b < 0 or b >= nb:
            continue
        m = band_m[b]
        off = band_off[b]
        period = band_period[b]
        cell = band_cell[b]
        if period > 0.0:
            pos0 -= period * math.floor(pos0 / period)
        total = tau[Nf]
        dirw = -dirn  # the object coordinate seen at the pixel moves against the pose
        cD = 0.0
        if has_inv:
            u0 = cth[0] * (x - ptx[0]) + sth[0] * (y - pty[0])
            v0 = cth[0] * (y - pty[0]) - sth[0] * (x - ptx[0])
            cD = _shape_cov(u0, v0, math.nan, 4, shp, par, E, sigma)
        # ---- walk the runs of the path table
        nr = 0
        ncell = int(math.floor(pos0 / cell))
        if period > 0.0:
            ncell = min(max(ncell, 0), m - 1)
        done = 0.0
        overflow = False
        while True:  # at least one run, even when the layer does not move (total == 0)
            if period > 0.0:
                ci = ncell % m
            elif ncell < 0 or ncell >= m:
                ci = -1
            else:
                ci = ncell
            st = 0 if ci < 0 else cell_state[off + ci]
            if dirw > 0:
                if ci < 0:
                    d = -ncell if ncell < 0 else 0
                else:
                    d = dist_up[off + ci]
                bound = math.inf if d == 0 else (ncell + d) * cell - pos0
                nxt = ncell + d
            else:
                if ci < 0:
                    d = ncell - m + 1 if ncell >= m else 0
                else:
                    d = dist_dn[off + ci]
                bound = math.inf if d == 0 else pos0 - (ncell - d + 1) * cell
                nxt = ncell - d
            if nr >= max_runs:
                overflow = True
                break
            runs_st[nr] = st
            runs_a[nr] = done
            runs_b[nr] = min(bound, total)
            nr += 1
            done = bound
            ncell = nxt
            if done >= total:
                break
        if overflow:
            conv[q] = 0.0
            err[q] = math.inf
            continue
        # ---- pixel stride on the fine grid: at most `step` px of motion per sample
        vp = speed_w * rho + speed_v
        s = Nf
        while s > 1 and s * hf * vp > step:
            s //= 2
        # ---- transition intervals in grid indices, snapped outward to the stride, merged
        nt = 0
        for k in range(nr):
            if runs_st[k] < 2:
                continue
                # grid indices bracketing the times with tau in [a, b] (tau may stand still: omega = 0)
            ia = max(0, _search_lt(tau, runs_a[k]))
            ib = _search_le(tau, runs_b[k])
            if ib < Nf:
                ib += 1
            ia = (ia // s) * s
            ib = min(Nf, ((ib + s - 1) // s) * s)
            if ib <= ia:
                ib = min(Nf, ia + s)
                if ib <= ia:
                    ia = ib - s
            if nt > 0 and ia <= tr_b[nt - 1]:
                tr_b[nt - 1] = max(tr_b[nt - 1], ib)
                if tr_code[nt - 1] == KINK or runs_st[k] == KINK:
                    tr_code[nt - 1] = KINK
                elif tr_code[nt - 1] != runs_st[k]:
                    tr_code[nt - 1] = 2  # different lines (or none): the general coverage
            else:
                tr_a[nt] = ia
                tr_b[nt] = ib
                tr_code[nt] = runs_st[k]
                nt += 1
        for ch in range(C):
            acc[ch] = 0.0
        est_sum = 0.0
        evals = 0
        used_const = False
        # ---- constant gaps: kappa times the exact integral of the texture interpolant
        g0 = 0
        for k in range(nt + 1):
            ga = g0
            gb = tr_a[k] if k < nt else Nf
            if k < nt:
                g0 = tr_b[k]
            if gb <= ga:
                continue
            used_const = True
            st = _state_at(0.5 * (tau[ga] + tau[gb]), nr, runs_st, runs_a, runs_b, True)
            kap = 1.0 if st == 1 else cD
            if kap == 0.0:
                continue
            ta = tf[ga]
            tb = tf[gb]
            for p in range(pan_of[ga], pan_of[gb] + 1):
                lo = max(ta, pa[p])
                hi = min(tb, pb[p])
                if hi <= lo:
                    continue
                if not have[p]:
                    _pixel_coefs(p, r, c, bv, n, flat, tmean, UW, VT, Mleg, coefs, have, g)
                half = 0.5 * (pb[p] - pa[p])
                if lo == pa[p] and hi == pb[p]:
                    for ch in range(C):
                        acc[ch] += kap * 2.0 * half * coefs[p, ch, 0]
                else:
                    xa = (2.0 * lo - pa[p] - pb[p]) / (pb[p] - pa[p])
                    xb = (2.0 * hi - pa[p] - pb[p]) / (pb[p] - pa[p])
                    for ch in range(C):
                        acc[ch] += kap * half * (_leg_antider(coefs[p, ch], xb) - _leg_antider(coefs[p, ch], xa))
        # ---- transition intervals: trapezoid sums with exact end corrections, refined on the fine grid
        for k in range(nt):
            ia = tr_a[k]
            ib = tr_b[k]
            code = tr_code[k]
            flat_a = ia > 0
            flat_b = ib < Nf
            both = flat_a and flat_b
            for ch in range(C):
                for mm in range(8):
                    corr_a[ch, mm] = 0.0
                    corr_b[ch, mm] = 0.0
            kink = code == KINK
            if not (flat and n == 1) and not kink:
                for side in range(2):
                    if (side == 0 and not flat_a) or (side == 1 and not flat_b):
                        continue
                    ie = ia if side == 0 else ib
                    st = _state_at(tau[ie], nr, runs_st, runs_a, runs_b, True)
                    kap = 1.0 if st == 1 else cD
                    if kap == 0.0:
                        continue
                    # the panel on the inner side of the end
                    p = pan_of[ie]
                    if side == 1 and p > 0 and tf[ie] <= pa[p]:
                        p -= 1
                    if not have[p]:
                        _pixel_coefs(p, r, c, bv, n, flat, tmean, UW, VT, Mleg, coefs, have, g)
                    xe = (2.0 * tf[ie] - pa[p] - pb[p]) / (pb[p] - pa[p])
                    for ch in range(C):
                        _leg_odd_derivs(coefs[p, ch], xe, 2.0 / (pb[p] - pa[p]), emd, prev, cur)
                        for mm in range(8):
                            if side == 0:
                                corr_a[ch, mm] = kap * emd[mm]
                            else:
                                corr_b[ch, mm] = kap * emd[mm]
            for ch in range(C):
                sums[ch] = 0.0
                ends[ch] = 0.0
            stride = s
            while stride > 1 and (ib - ia) < MIN_PANELS * stride:
                stride //= 2  # at least MIN_PANELS panels on the first level
            level = 0
            nrow = 0
            ok = False
            est = math.inf
            e_prev = math.inf
            while True:
                if level == 0:
                    i0 = ia
                    i1 = ib + 1
                    di = stride
                else:
                    i0 = ia + stride
                    i1 = ib
                    di = 2 * stride
                jr = 0
                for i in range(i0, i1, di):
                    # the rule at time i: the run of the path table holding tau[i] (the interval may span
                    # several runs: widened ends in constant cells, adjacent lines); its code, or the full
                    # coverage exactly on a run boundary
                    ti = tau[i]
                    while jr < nr - 1 and runs_b[jr] < ti:
                        jr += 1
                    rc = runs_st[jr]
                    if ti == runs_a[jr] or ti == runs_b[jr]:
                        rc = 2
                    if rc < 2:
                        cv = 1.0 if rc == 1 else cD  # constant coverage: no evaluation
                    else:
                        # the coverage at time i (inline: calls passing arrays are slow in this loop)
                        ddx = x - ptx[i]
                        ddy = y - pty[i]
                        uu = cth[i] * ddx + sth[i] * ddy
                        vv = cth[i] * ddy - sth[i] * ddx
                        if rc >= LINE0:
                            li = rc - LINE0
                            dd = lines[li, 0] * uu + lines[li, 1] * vv - lines[li, 2]
                            if lines[li, 3] != 0.0:
                                cvar = _edge(dd, sigma)
                            else:
                                cvar = 0.5 * math.erfc(dd * (_SQRT1_2 / sigma))
                        else:
                            ang = ang0 - dirn * ti if ang0 == ang0 else math.nan
                            cvar = _shape_cov(uu, vv, ang, 3, shp, par, E, sigma)
                        cv = 1.0 - (1.0 - cvar) * (1.0 - cD)
                        evals += 1
                    if cv == 0.0:
                        continue
                    p = pan_of[i]
                    if not have[p]:
                        _pixel_coefs(p, r, c, bv, n, flat, tmean, UW, VT, Mleg, coefs, have, g)
                    xl = xloc[i]
                    wgt = 0.5 if (level == 0 and (i == ia or i == ib)) else 1.0
                    for ch in range(C):
                        # Legendre series of the texture at xl (inline)
                        val = coefs[p, ch, 0]
                        if n > 1:
                            q0 = 1.0
                            q1 = xl
                            val += coefs[p, ch, 1] * xl
                            for kk in range(1, n - 1):
                                q2 = ((2 * kk + 1) * xl * q1 - kk * q0) / (kk + 1)
                                val += coefs[p, ch, kk + 1] * q2
                                q0 = q1
                                q1 = q2
                        if wgt == 1.0:
                            sums[ch] += cv * val
                        else:
                            ends[ch] += wgt * cv * val
                h = stride * hf
                nnew = 1 if (both or kink or level == 0) else min(nrow, 4) + 1
                e_lev = 0.0
                for ch in range(C):
                    em = 0.0
                    h2 = h * h
                    hp = h2
                    for mm in range(8):
                        em += _EM[mm] * hp * (corr_b[ch, mm] - corr_a[ch, mm])
                        hp *= h2
                    new[0, ch] = h * (sums[ch] + ends[ch]) - em
                    for j in range(1, nnew):
                        new[j, ch] = new[j - 1, ch] + (new[j - 1, ch] - row[j - 1, ch]) / (4.0**j - 1.0)
                    if level > 0:
                        e = abs(new[nnew - 1, ch] - row[nrow - 1, ch])
                        if e > e_lev:
                            e_lev = e
                for j in range(nnew):
                    for ch in range(C):
                        row[j, ch] = new[j, ch]
                nrow = nnew
                if level > 0:
                    if kink:
                        # a kink (Radial sector boundary) between samples: plain trapezoid sums, whose error
                        # coefficient depends on where the kink falls; require two consecutive small changes
                        est = max(e_lev, 0.25 * e_prev) if level > 1 else math.inf
                        e_prev = e_lev
                    else:
                        est = e_lev
                    if est <= tol_cov * (tf[ib] - tf[ia]):
                        ok = True
                        break
                    if kink and level == 1:
                        est = e_lev
                if stride == 1:
                    break
                stride //= 2
                level += 1
            if not ok:
                conv[q] = 0.0
            est_sum += est
            for ch in range(C):
                acc[ch] += row[nrow - 1, ch]
        # ---- bounds and result
        ntex = 0
        for p in range(Q):
            if have[p]:
                ntex += n
        if not flat and ntex > 0:
            it = 0
            if rotating:
                it = min(tex_int.size - 1, int(math.ceil(rho / d_tex)))
            err[q] += tex_gl[it] if nt == 0 else tex_int[it]
        if used_const:
            err[q] += tail
        err[q] += est_sum / T
        nsamp[q] = evals + (0 if flat else ntex)
        for ch in range(C):
            out[q, ch] = bv[ch] + acc[ch] / T


@njit(cache=True, nogil=True)
def rigid_exposure(lo, hi, pix_f, pix_i, bvals, shp, par, E, bands_i, bands_f, cells, lines, grid, pan_of, pan,
                   Mleg, tmean, UW, VT, texb, sc, out, res):
    """Exposure of pixels under one moving rigid layer composited over a static background.

    For each pixel (centre pix_f[:, q], texture-table row/column pix_i[:, q], background bvals[q]) the
    layer's coverage along the pixel's path in object coordinates is split into runs from a precomputed
    path table (codes 0 outside, 1 inside, 2 transition, KINK transition over a kink of the coverage, LINE0 + i
    transition near line i only). Constant runs
    add kappa (1, or the coverage of the terms the motion leaves unchanged) times the exact integral of the
    layer texture's Legendre interpolant on each time panel (n Gauss-Legendre nodes per panel, tables UW,
    VT); transition runs are integrated by trapezoid sums on the fine time grid with exact Euler-Maclaurin
    corrections at ends where the coverage is constant (Romberg at the window's ends), halving the spacing
    until two levels agree to ``tol_cov`` per second of the run.

    The kernel also walks tables across / along a translation (``rotating`` false: bands across the motion
    direction (mx, my), cells along it); the scenes use it for rotations only at present (translating bars
    have an exact per-column method, :meth:`tvtools.scenes.rigid.RigidExposure._bars_exposure`).

    Packed arguments (few arguments compile and call much faster):

    * ``shp`` (5, terms + 1) int: kind, fold, edge offsets, terms that move, terms the motion leaves
      unchanged; ``par`` (terms, 6), ``E`` (edges, 7): see :func:`_shape_cov`;
    * ``bands_i`` (2, bands): first cell, cells; ``bands_f`` (2, bands): cell length, period (0: none);
      ``cells`` (3, cells): code, cells to the next change going up / down (0: uniform band);
      ``lines`` (L, 4): outward normal, offset, truncated edge?;
    * ``grid`` (7, nf + 1): fine-grid times, distance travelled along the path (rad or px), pose
      (tx, ty, cos theta, sin theta), local coordinate in its panel; ``pan_of`` (nf + 1,): its panel;
      ``pan`` (2, Q): panel starts and ends; ``Mleg`` (n, n): node values -> Legendre coefficients;
    * ``tmean`` (C,), ``UW`` (J, rows, C, K), ``VT`` (J, cols, K): the texture at the J = Q n nodes;
      ``texb`` (2, m): a-priori texture error (interpolant, Gauss-Legendre) on a radius grid;
    * ``sc``: ax, ay, sigma, rotating, d_band, band_lo, dirn, s0, mx, my, n, flat, hf, speed_w, speed_v,
      step, tol_cov, d_tex, tail, max_runs, has_inv (see :mod:`tvtools.scenes.rigid`).

    Writes ``out`` (N, C) averages and ``res`` (3, N): error estimate, time samples, converged (1/0),
    for the pixels of chunks lo ... hi - 1 (CHUNK pixels each); releases the GIL, so that threads can
    run disjoint chunk ranges at once (:func:`run_chunks`).
    """
    for k in range(lo, hi):
        _chunk(k, CHUNK, pix_f, pix_i, bvals, shp, par, E, bands_i, bands_f, cells, lines, grid, pan_of, pan, Mleg,
               tmean, UW, VT, texb, sc, out, res)


# --------------------------------------------------------------------------- droplets


@njit(cache=True)
def _droplet_value(t, x, y, cands, c0, c1, x0, vx, ytop, v0, phase, period, rad, col, g, sigma, bv, outv):
    """Composite seen at pixel centre (x, y) at time t (as Droplets._render_block) minus the background bv.

    I = B prod(1 - a_i) + (1 - prod(1 - a_i)) sum a_i c_i / sum a_i over the candidate droplets
    cands[c0:c1], a_i = min(edge(|x - p_i| - r_i), 1 - 1e-12). Writes outv (C,).
    """
    C = bv.size
    keep = 1.0
    sa = 0.0
    for ch in range(C):
        outv[ch] = 0.0
    for j in range(c0, c1):
        i = cands[j]
        age = t - phase[i]
        age -= period[i] * math.floor(age / period[i])
        px = x0[i] + vx[i] * age
        py = ytop[i] + v0[i] * age + 0.5 * g * age * age
        sd = math.hypot(x - px, y - py) - rad[i]
        a = _edge(sd, sigma)
        if a == 0.0:
            continue
        a = min(a, 1.0 - 1e-12)
        keep *= 1.0 - a
        sa += a
        for ch in range(C):
            outv[ch] += a * col[i, ch]
    if sa == 0.0:
        return
    for ch in range(C):
        outv[ch] = bv[ch] * keep + (1.0 - keep) * outv[ch] / sa - bv[ch]


@njit(cache=True, nogil=True)
def droplet_exposure(lo, hi, px, py, tile, bvals, cand_off, cands, dro, col, g, sigma, t0, t1, step, tol_cov,
                     max_panels, out, res):
    """Exposure over [t0, t1] of pixels near droplets (``tvtools.scenes.droplets``).

    Pixel q (centre px, py; background bvals[q]) considers the droplets cands[cand_off[tile[q]] :
    cand_off[tile[q] + 1]]. For each, the times it can reach the pixel (within r + CUTOFF sigma) are bounded
    analytically per segment of its path between cycle restarts: the linearised path |P + V s - x| <= R + dev,
    dev = g (L / 2)^2 / 2 the parabola's largest departure from it. Outside the union of these intervals the
    pixel sees the background exactly; inside, trapezoid sums of the composite on a grid of at most ``step``
    px of motion of the fastest candidate (speed[i]), halved until two levels agree to ``tol_cov`` per second
    (Richardson extrapolation only where an interval meets the window's ends; elsewhere the integrand is
    flat at the interval's ends and the sums converge spectrally).

    ``dro`` (8, droplets): x0, vx, ytop, v0, phase, period, radius, speed bound; ``res`` (3, N): error
    estimate, time samples, converged (1/0); chunks lo ... hi - 1 as in :func:`rigid_exposure`.
    """
    x0, vx, ytop, v0, phase, period, rad, speed = dro[0], dro[1], dro[2], dro[3], dro[4], dro[5], dro[6], dro[7]
    err = res[0]
    nsamp = res[1]
    conv = res[2]
    N = px.size
    C = bvals.shape[1]
    T = t1 - t0
    chunk = CHUNK
    for kc in range(lo, hi):
        ivs = np.empty((64, 2))
        splits = np.empty(64)
        pieces = np.empty(66)
        val = np.zeros(C)
        sums = np.zeros(C)
        ends = np.zeros(C)
        row = np.zeros((5, C))
        new = np.zeros((5, C))
        acc = np.zeros(C)
        for q in range(kc * chunk, min(N, (kc + 1) * chunk)):
            x = px[q]
            y = py[q]
            bv = bvals[q]
            c0 = cand_off[tile[q]]
            c1 = cand_off[tile[q] + 1]
            err[q] = 0.0
            nsamp[q] = 0
            conv[q] = 1.0
            for ch in range(C):
                out[q, ch] = bv[ch]
                acc[ch] = 0.0
            # ---- intervals where some candidate can touch the pixel
            ni = 0
            ns_ = 0
            vmax = 0.0
            for j in range(c0, c1):
                i = cands[j]
                reach = rad[i] + CUTOFF * sigma
                a0 = t0 - phase[i]
                a0 -= period[i] * math.floor(a0 / period[i])
                tw = t0 + (period[i] - a0)  # restart inside the window?
                for seg in range(2):
                    if seg == 0:
                        sa_ = t0
                        sb_ = min(t1, tw)
                        agea = a0
                    else:
                        if tw >= t1:
                            break
                        sa_ = tw
                        sb_ = t1
                        agea = 0.0
                    if sb_ <= sa_:
                        continue
                    half = 0.5 * (sb_ - sa_)
                    agem = agea + half
                    Px = x0[i] + vx[i] * agem - x
                    Py = ytop[i] + v0[i] * agem + 0.5 * g * agem * agem - y
                    Vx = vx[i]
                    Vy = v0[i] + g * agem
                    R = reach + 0.5 * g * half * half + 1e-9
                    vv = Vx * Vx + Vy * Vy
                    pv = Px * Vx + Py * Vy
                    cc = Px * Px + Py * Py - R * R
                    if vv == 0.0:
                        if cc > 0.0:
                            continue
                        s1 = -half
                        s2 = half
                    else:
                        disc = pv * pv - vv * cc
                        if disc <= 0.0:
                            continue
                        sq = math.sqrt(disc)
                        s1 = max(-half, (-pv - sq) / vv)
                        s2 = min(half, (-pv + sq) / vv)
                        if s2 <= s1:
                            continue
                    if vv > 0.0 and ns_ < splits.size:
                        # closest approach of the (linearised) path: the distance has a kink (or a sharp
                        # minimum) there when the path passes the pixel centre within the radius; split
                        sc_ = -pv / vv
                        dmin2 = cc + R * R - pv * pv / vv
                        if -half < sc_ < half and dmin2 <= min(rad[i], SPLIT_PASS) ** 2 + g * half * half:
                            # Newton on d/dt |p(t) - x|^2 = 0 along the parabola itself
                            for _ in range(4):
                                ag = agem + sc_
                                ex = x0[i] + vx[i] * ag - x
                                ey = ytop[i] + v0[i] * ag + 0.5 * g * ag * ag - y
                                vy_ = v0[i] + g * ag
                                f1 = ex * vx[i] + ey * vy_
                                f2 = vx[i] * vx[i] + vy_ * vy_ + ey * g
                                if f2 <= 0.0:
                                    break
                                sc_ -= f1 / f2
                            if -half < sc_ < half:
                                splits[ns_] = sa_ + half + sc_
                                ns_ += 1
                    if ni < ivs.shape[0]:
                        ivs[ni, 0] = sa_ + half + s1
                        ivs[ni, 1] = sa_ + half + s2
                        ni += 1
                    else:  # too many: the whole window
                        ivs[0, 0] = t0
                        ivs[0, 1] = t1
                        ni = 1
                    vmax = max(vmax, speed[i])
            if ni == 0:
                continue
            # sort (insertion) and merge
            for a in range(1, ni):
                lo = ivs[a, 0]
                hi = ivs[a, 1]
                b = a - 1
                while b >= 0 and ivs[b, 0] > lo:
                    ivs[b + 1, 0] = ivs[b, 0]
                    ivs[b + 1, 1] = ivs[b, 1]
                    b -= 1
                ivs[b + 1, 0] = lo
                ivs[b + 1, 1] = hi
            m = 0
            for a in range(1, ni):
                if ivs[a, 0] <= ivs[m, 1]:
                    ivs[m, 1] = max(ivs[m, 1], ivs[a, 1])
                else:
                    m += 1
                    ivs[m, 0] = ivs[a, 0]
                    ivs[m, 1] = ivs[a, 1]
            ni = m + 1
            est_sum = 0.0
            evals = 0
            # sort the split times
            for a in range(1, ns_):
                v_ = splits[a]
                b = a - 1
                while b >= 0 and splits[b] > v_:
                    splits[b + 1] = splits[b]
                    b -= 1
                splits[b + 1] = v_
            for a in range(ni):
                lo_ = max(t0, ivs[a, 0])
                hi_ = min(t1, ivs[a, 1])
                if hi_ <= lo_:
                    continue
                npc = 0
                pieces[npc] = lo_
                npc += 1
                for b in range(ns_):
                    if lo_ < splits[b] < hi_:
                        pieces[npc] = splits[b]
                        npc += 1
                pieces[npc] = hi_
                for pc in range(npc):
                    ta = pieces[pc]
                    tb = pieces[pc + 1]
                    if tb <= ta:
                        continue
                    # flat (background only) at the interval's own ends, not at the window's or a split
                    both = (pc == 0 and ta > t0) and (pc == npc - 1 and tb < t1)
                    n0 = MIN_PANELS
                    while n0 * step < (tb - ta) * vmax and n0 < max_panels:
                        n0 *= 2
                    npan = n0
                    h = (tb - ta) / npan
                    for ch in range(C):
                        sums[ch] = 0.0
                        ends[ch] = 0.0
                    for k in range(npan + 1):
                        tt = ta + k * h
                        # the composite minus the background at time tt (inline: as _droplet_value)
                        keep = 1.0
                        sa = 0.0
                        for ch in range(C):
                            val[ch] = 0.0
                        for jj in range(c0, c1):
                            i = cands[jj]
                            age = tt - phase[i]
                            age -= period[i] * math.floor(age / period[i])
                            dpx = x0[i] + vx[i] * age - x
                            dpy = ytop[i] + v0[i] * age + 0.5 * g * age * age - y
                            adr = _edge(math.sqrt(dpx * dpx + dpy * dpy) - rad[i], sigma)
                            if adr == 0.0:
                                continue
                            adr = min(adr, 1.0 - 1e-12)
                            keep *= 1.0 - adr
                            sa += adr
                            for ch in range(C):
                                val[ch] += adr * col[i, ch]
                        if sa > 0.0:
                            for ch in range(C):
                                val[ch] = bv[ch] * keep + (1.0 - keep) * val[ch] / sa - bv[ch]
                        evals += 1
                        for ch in range(C):
                            if k == 0 or k == npan:
                                ends[ch] += 0.5 * val[ch]
                            else:
                                sums[ch] += val[ch]
                    for ch in range(C):
                        row[0, ch] = h * (sums[ch] + ends[ch])
                    nrow = 1
                    ok = False
                    est = math.inf
                    e_prev = math.inf
                    while npan < max_panels:
                        npan *= 2
                        h = (tb - ta) / npan
                        for k in range(1, npan, 2):
                            tt = ta + k * h
                            # the composite minus the background at time tt (inline: as _droplet_value)
                            keep = 1.0
                            sa = 0.0
                            for ch in range(C):
                                val[ch] = 0.0
                            for jj in range(c0, c1):
                                i = cands[jj]
                                age = tt - phase[i]
                                age -= period[i] * math.floor(age / period[i])
                                dpx = x0[i] + vx[i] * age - x
                                dpy = ytop[i] + v0[i] * age + 0.5 * g * age * age - y
                                adr = _edge(math.sqrt(dpx * dpx + dpy * dpy) - rad[i], sigma)
                                if adr == 0.0:
                                    continue
                                adr = min(adr, 1.0 - 1e-12)
                                keep *= 1.0 - adr
                                sa += adr
                                for ch in range(C):
                                    val[ch] += adr * col[i, ch]
                            if sa > 0.0:
                                for ch in range(C):
                                    val[ch] = bv[ch] * keep + (1.0 - keep) * val[ch] / sa - bv[ch]
                            evals += 1
                            for ch in range(C):
                                sums[ch] += val[ch]
                        nnew = 1 if both else min(nrow, 4) + 1
                        e_lev = 0.0
                        for ch in range(C):
                            new[0, ch] = h * (sums[ch] + ends[ch])
                            for j in range(1, nnew):
                                new[j, ch] = new[j - 1, ch] + (new[j - 1, ch] - row[j - 1, ch]) / (4.0**j - 1.0)
                            e = abs(new[nnew - 1, ch] - row[nrow - 1, ch])
                            if e > e_lev:
                                e_lev = e
                        for j in range(nnew):
                            for ch in range(C):
                                row[j, ch] = new[j, ch]
                        nrow = nnew
                        # two consecutive small changes (droplets bring kinks and near-kinks of the distance)
                        est = max(e_lev, 0.25 * e_prev)
                        e_prev = e_lev
                        if est <= tol_cov * (tb - ta):
                            ok = True
                            break
                    if not ok:
                        conv[q] = 0.0
                    est_sum += est
                    for ch in range(C):
                        acc[ch] += row[nrow - 1, ch]
            err[q] = est_sum / T
            nsamp[q] = evals
            for ch in range(C):
                out[q, ch] = bv[ch] + acc[ch] / T


# --------------------------------------------------------------------------- threads

_POOL = None


def run_chunks(kernel, n_items, *args):
    """Run ``kernel(lo, hi, *args)`` over the CHUNK-pixel chunks of n_items pixels on NUMBA_NUM_THREADS threads.

    The kernels release the GIL; a few work units per thread balance uneven chunks. (Plain threads rather
    than ``parallel=True``: a parallel loop compiles the per-chunk function twice and several times slower.)
    """
    global _POOL
    import os

    nchunks = (n_items + CHUNK - 1) // CHUNK
    threads = max(1, int(config.NUMBA_NUM_THREADS))
    if threads == 1 or nchunks < 4:
        kernel(0, nchunks, *args)
        return
    if _POOL is None or _POOL[0] != os.getpid():  # (a forked child inherits the pool without its threads)
        from concurrent.futures import ThreadPoolExecutor

        _POOL = (os.getpid(), ThreadPoolExecutor(threads, thread_name_prefix="tvtools-scenes"))
    units = min(nchunks, 4 * threads)
    cuts = [nchunks * i // units for i in range(units + 1)]
    for f in [_POOL[1].submit(kernel, a, b, *args) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]:
        f.result()
