"""Plain numpy references of the Numba kernels in ``_kernels.py``.

Same names, same arguments, same results (to float rounding) when every
tile is active (``tile_tol < 0``): the tests run both and compare. These
are also the readable statement of what each kernel computes; they are
slow (the path integrals loop over sample indices in Python) and meant for
small images.
"""

from __future__ import annotations

import numpy as np

TILE = 16


def _cell(x, n):
    x = np.asarray(x, np.float64)
    inside = (x > 0) & (x < n - 1)
    xc = np.clip(x, 0, n - 1)
    i0 = np.where(inside, np.floor(xc), np.where(x <= 0, 0, n - 1)).astype(np.int64)
    i1 = np.where(inside, i0 + 1, i0)
    f = np.where(inside, xc - i0, 0.0)
    return i0, i1, f


def sample3(img3, x, y):
    """Bilinear look-up (clamped) of the (H, W, 3) ``img3`` at (x, y) arrays."""
    h, w = img3.shape[:2]
    c0, c1, fx = _cell(x, w)
    r0, r1, fy = _cell(y, h)
    im = img3.astype(np.float64)
    out = ((1 - fx) * (1 - fy))[..., None] * im[r0, c0] + (fx * (1 - fy))[..., None] * im[r0, c1] \
        + ((1 - fx) * fy)[..., None] * im[r1, c0] + (fx * fy)[..., None] * im[r1, c1]
    return out[..., 0], out[..., 1], out[..., 2]


def warp3(img3, fx, fy, out):
    h, w = fx.shape
    rr, cc = np.mgrid[0:h, 0:w]
    a, b, c = sample3(img3, cc + fx.astype(np.float64), rr + fy.astype(np.float64))
    out[..., 0], out[..., 1], out[..., 2] = a, b, c


def warp_channels(img, fx, fy, out):
    h, w = fx.shape
    rr, cc = np.mgrid[0:h, 0:w]
    c0, c1, ax = _cell(cc + fx.astype(np.float64), w)
    r0, r1, ay = _cell(rr + fy.astype(np.float64), h)
    im = img.astype(np.float64)
    out[...] = (((1 - ax) * (1 - ay))[..., None] * im[r0, c0] + (ax * (1 - ay))[..., None] * im[r0, c1]
                + ((1 - ax) * ay)[..., None] * im[r1, c0] + (ax * ay)[..., None] * im[r1, c1])


def warp3_cubic(coef3, fx, fy, out):
    """Reference of the cubic B-spline warp (``coef3``: spline coefficients)."""
    h, w = fx.shape
    rr, cc = np.mgrid[0:h, 0:w].astype(np.float64)
    x = np.clip(cc + fx, 0, w - 1)
    y = np.clip(rr + fy, 0, h - 1)
    ix = np.floor(x).astype(np.int64)
    iy = np.floor(y).astype(np.int64)
    tx, ty = x - ix, y - iy

    def weights(t):
        return [(1 - t) ** 3 / 6, (3 * t ** 3 - 6 * t ** 2 + 4) / 6, (-3 * t ** 3 + 3 * t ** 2 + 3 * t + 1) / 6, t ** 3 / 6]

    wx, wy = weights(tx), weights(ty)
    acc = np.zeros((h, w, 3))
    for j in range(4):
        r = np.clip(iy - 1 + j, 0, h - 1)
        for i in range(4):
            c = np.clip(ix - 1 + i, 0, w - 1)
            acc += (wy[j] * wx[i])[..., None] * coef3[r, c].astype(np.float64)
    out[...] = acc


def grad_forward(u):
    gx = np.zeros_like(u, dtype=np.float64)
    gy = np.zeros_like(u, dtype=np.float64)
    gx[:, :-1] = u[:, 1:] - u[:, :-1]
    gy[:-1, :] = u[1:, :] - u[:-1, :]
    return gx, gy


def divergence(p1, p2):
    """Negative adjoint of :func:`grad_forward` (Chambolle's discrete divergence)."""
    d = np.zeros(p1.shape, np.float64)
    d[:, :-1] += p1[:, :-1]
    d[:, 1:] -= p1[:, :-1]
    d[:-1, :] += p2[:-1, :]
    d[1:, :] -= p2[:-1, :]
    return d


def dual_update(u, p1, p2, step, g=1.0):
    """Chambolle's step with TV weight g: p <- (p + step grad u) / (1 + step |grad u| / g)."""
    gx, gy = grad_forward(u)
    ng = 1.0 + step * np.sqrt(gx * gx + gy * gy) / g
    p1[...] = (p1 + step * gx) / ng
    p2[...] = (p2 + step * gy) / ng


def threshold_step(rho_c, gx, gy, u1, u2, lt):
    """Zach et al.'s closed-form minimiser of |rho_c + g.v| + |v - u|^2 / (2 lt)."""
    a = gx.astype(np.float64)
    b = gy.astype(np.float64)
    rho = rho_c + a * u1 + b * u2
    g2 = a * a + b * b
    safe = np.where(g2 > 1e-10, g2, 1.0)
    d1 = np.where(rho < -lt * g2, lt * a, np.where(rho > lt * g2, -lt * a, np.where(g2 > 1e-10, -rho * a / safe, 0)))
    d2 = np.where(rho < -lt * g2, lt * b, np.where(rho > lt * g2, -lt * b, np.where(g2 > 1e-10, -rho * b / safe, 0)))
    return u1 + d1, u2 + d2


def tvl1_inner(rho_c, gx, gy, u1, u2, p11, p12, p21, p22, lt, theta, tau, n_iter, tol, tile_tol, active, g):
    """Reference of ``_kernels.tvl1_inner`` (every tile active)."""
    h, w = u1.shape
    step = tau / theta
    it = 0
    while it < n_iter:
        x1, x2 = u1.astype(np.float64), u2.astype(np.float64)
        v1, v2 = threshold_step(rho_c, gx, gy, x1, x2, lt)
        n1 = v1 + theta * divergence(p11, p12)
        n2 = v2 + theta * divergence(p21, p22)
        total = np.sum((n1 - x1) ** 2 + (n2 - x2) ** 2)
        u1[...] = n1
        u2[...] = n2
        dual_update(u1, p11, p12, step, g)
        dual_update(u2, p21, p22, step, g)
        it += 1
        if total / (h * w) < tol * tol:
            break
    active[...] = 1
    return it, it * active.size


def aei_linearise(img1, img2, blur, w1x, w1y, w2x, w2y, s, tau1, tau2, spacing, active, coef):
    """Reference of ``_kernels.aei_linearise`` (all pixels)."""
    h, w = blur.shape
    rr, cc = np.mgrid[0:h, 0:w].astype(np.float64)
    ax, ay, bx, by = (a.astype(np.float64) for a in (w1x, w1y, w2x, w2y))
    sv = s.astype(np.float64)
    out = {}
    for part in (1, 2):
        frac = sv if part == 1 else 1.0 - sv
        vx, vy = (ax, ay) if part == 1 else (bx, by)
        n = np.maximum(1, np.ceil(frac * np.hypot(vx, vy) / spacing)).astype(np.int64)
        dt = frac / n
        tau = tau1 if part == 1 else tau2
        sign = -1.0 if part == 1 else 1.0
        img = img1 if part == 1 else img2
        b = np.zeros((h, w))
        dx = np.zeros((h, w))
        dy = np.zeros((h, w))
        for q in range(int(n.max())):
            use = q < n
            t = tau + (q + 0.5) * dt
            v, gx, gy = sample3(img, cc + sign * t * vx, rr + sign * t * vy)
            b += np.where(use, v, 0)
            dx += np.where(use, sign * t * gx, 0)
            dy += np.where(use, sign * t * gy, 0)
        out[part] = (b * dt, dx * dt, dy * dt)
    (b1, d1x, d1y), (b2, d2x, d2y) = out[1], out[2]
    t1 = tau1 + sv
    t2 = tau2 + 1.0 - sv
    e1, g1x, g1y = sample3(img1, cc - t1 * ax, rr - t1 * ay)
    e2, g2x, g2y = sample3(img2, cc + t2 * bx, rr + t2 * by)
    rb = e1 - e2
    r1 = b1 + b2 - blur
    q1x, q1y, q2x, q2y = -t1 * g1x, -t1 * g1y, -t2 * g2x, -t2 * g2y
    qs = -(ax * g1x + ay * g1y) + (bx * g2x + by * g2y)
    coef[..., 0] = r1 - d1x * ax - d1y * ay - d2x * bx - d2y * by - rb * sv
    coef[..., 1:6] = np.stack([d1x, d1y, d2x, d2y, rb], -1)
    coef[..., 6] = rb - q1x * ax - q1y * ay - q2x * bx - q2y * by - qs * sv
    coef[..., 7:12] = np.stack([q1x, q1y, q2x, q2y, qs], -1)


def irls2(k1, a1, a2, k2, b1, b2, lam, inv_c, ux, uy, vx, vy, eps2, n_irls):
    """Reference of the pointwise descent (arrays or scalars)."""
    for _ in range(n_irls):
        z1 = k1 + a1 * vx + a2 * vy
        z2 = k2 + b1 * vx + b2 * vy
        o1 = 1.0 / np.sqrt(z1 * z1 + eps2)
        o2 = lam / np.sqrt(z2 * z2 + eps2)
        m11 = o1 * a1 * a1 + o2 * b1 * b1 + inv_c
        m12 = o1 * a1 * a2 + o2 * b1 * b2
        m22 = o1 * a2 * a2 + o2 * b2 * b2 + inv_c
        f1 = -o1 * k1 * a1 - o2 * k2 * b1 + inv_c * ux
        f2 = -o1 * k1 * a2 - o2 * k2 * b2 + inv_c * uy
        det = m11 * m22 - m12 * m12
        vx, vy = (m22 * f1 - m12 * f2) / det, (m11 * f2 - m12 * f1) / det
    return vx, vy


def irls1(k1, a, k2, b, lam, inv_c, u, v, eps2, n_irls):
    for _ in range(n_irls):
        z1 = k1 + a * v
        z2 = k2 + b * v
        o1 = 1.0 / np.sqrt(z1 * z1 + eps2)
        o2 = lam / np.sqrt(z2 * z2 + eps2)
        v = (-o1 * k1 * a - o2 * k2 * b + inv_c * u) / (o1 * a * a + o2 * b * b + inv_c)
    return v


def aei_inner_w(coef, which, ux, uy, vx, vy, ox, oy, s, p1, p2, p3, p4, lam, inv_c, theta, tau, eps, n_irls,
                n_iter, tol, tile_tol, active, g):
    h, w = ux.shape
    cf = coef.astype(np.float64)
    ia, ib, io = (1, 7, 3) if which == 1 else (3, 9, 1)
    k1 = cf[..., 0] + cf[..., io] * ox + cf[..., io + 1] * oy + cf[..., 5] * s
    k2 = cf[..., 6] + cf[..., io + 6] * ox + cf[..., io + 7] * oy + cf[..., 11] * s
    step = tau / theta
    it = 0
    while it < n_iter:
        x0, y0 = ux.astype(np.float64), uy.astype(np.float64)
        nx, ny = irls2(k1, cf[..., ia], cf[..., ia + 1], k2, cf[..., ib], cf[..., ib + 1], lam, inv_c, x0, y0,
                       vx.astype(np.float64), vy.astype(np.float64), eps * eps, n_irls)
        vx[...] = nx
        vy[...] = ny
        n1 = nx + theta * divergence(p1, p2)
        n2 = ny + theta * divergence(p3, p4)
        total = np.sum((n1 - x0) ** 2 + (n2 - y0) ** 2)
        ux[...] = n1
        uy[...] = n2
        dual_update(ux, p1, p2, step, g)
        dual_update(uy, p3, p4, step, g)
        it += 1
        if total / (h * w) < tol * tol:
            break
    active[...] = 1
    return it, it * active.size


def aei_inner_s(coef, w1x, w1y, w2x, w2y, us, vs, p1, p2, lam, inv_c, theta, tau, eps, n_irls, n_iter, tol,
                tile_tol, active, g):
    h, w = us.shape
    cf = coef.astype(np.float64)
    k1 = cf[..., 0] + cf[..., 1] * w1x + cf[..., 2] * w1y + cf[..., 3] * w2x + cf[..., 4] * w2y
    k2 = cf[..., 6] + cf[..., 7] * w1x + cf[..., 8] * w1y + cf[..., 9] * w2x + cf[..., 10] * w2y
    it = 0
    while it < n_iter:
        x0 = us.astype(np.float64)
        v = np.clip(irls1(k1, cf[..., 5], k2, cf[..., 11], lam, inv_c, x0, vs.astype(np.float64), eps * eps,
                          n_irls), 0.0, 1.0)
        vs[...] = v
        n = np.clip(v + theta * divergence(p1, p2), 0.0, 1.0) if theta > 0 else v
        total = np.sum((n - x0) ** 2)
        us[...] = n
        if theta > 0:
            dual_update(us, p1, p2, tau / theta, g)
        it += 1
        if total / (h * w) < tol * tol:
            break
    active[...] = 1
    return it, it * active.size


def median_filter(u, radius, out):
    h, w = u.shape
    for r in range(h):
        for c in range(w):
            win = u[max(0, r - radius):r + radius + 1, max(0, c - radius):c + radius + 1]
            out[r, c] = np.median(win)


def path_table(img, vx, vy, tau, nk, spacing):
    """Along each pixel's path x + t (vx, vy), t in [tau, tau + 1]: the
    integral over [tau, tau + j / nk] (trapezoid rule on sub-intervals of at
    most ``spacing`` px) and the image at tau + j / nk, j = 0..nk: (H, W, nk + 1) each."""
    h, w = vx.shape
    rr, cc = np.mgrid[0:h, 0:w].astype(np.float64)
    m = np.maximum(1, np.ceil(np.hypot(vx, vy) / (nk * spacing))).astype(np.int64)
    f = np.zeros((h, w, nk + 1))
    e = np.zeros((h, w, nk + 1))
    for j in range(nk + 1):
        t = tau + j / nk
        e[..., j] = sample3(img, cc + t * vx, rr + t * vy)[0]
    # sub-samples: integrate each grid interval with m trapezoids
    for j in range(1, nk + 1):
        acc = np.zeros((h, w))
        for q in range(int(m.max())):
            use = q < m
            ta = tau + (j - 1) / nk + q / (nk * m)
            tb = tau + (j - 1) / nk + (q + 1) / (nk * m)
            va = sample3(img, cc + ta * vx, rr + ta * vy)[0]
            vb = sample3(img, cc + tb * vx, rr + tb * vy)[0]
            acc += np.where(use, 0.5 * (va + vb) / (nk * m), 0.0)
        f[..., j] = f[..., j - 1] + acc
    return f, e


def aei_s_table(img1, img2, blur, w1x, w1y, w2x, w2y, tau1, tau2, spacing, lam, eps, active, table):
    """Reference of ``_kernels.aei_s_table``."""
    nk = table.shape[2] - 1
    f1, e1 = path_table(img1, -w1x.astype(np.float64), -w1y.astype(np.float64), tau1, nk, spacing)
    f2, e2 = path_table(img2, w2x.astype(np.float64), w2y.astype(np.float64), tau2, nk, spacing)
    z1 = f1 + f2[..., ::-1] - blur[..., None]
    z2 = e1 - e2[..., ::-1]
    table[...] = np.sqrt(z1 * z1 + eps * eps) + lam * np.sqrt(z2 * z2 + eps * eps)


def s_search(tab, u, inv_c):
    """Reference of the s search: min over s in [0, 1] of the piecewise-linear
    interpolation of ``tab`` (..., K + 1) plus inv_c / 2 (s - u)^2."""
    nk = tab.shape[-1] - 1
    best = np.full(np.shape(u), np.inf)
    arg = np.zeros(np.shape(u))
    for j in range(nk):
        a, b = j / nk, (j + 1) / nk
        slope = (tab[..., j + 1] - tab[..., j]) * nk
        s = np.clip(u - slope / inv_c, a, b)
        v = tab[..., j] + slope * (s - a) + 0.5 * inv_c * (s - u) ** 2
        better = v < best
        best = np.where(better, v, best)
        arg = np.where(better, s, arg)
    return arg


def aei_inner_s_search(table, us, vs, p1, p2, inv_c, theta, tau, n_iter, tol, tile_tol, active, g):
    h, w = us.shape
    tab = table.astype(np.float64)
    it = 0
    while it < n_iter:
        x0 = us.astype(np.float64)
        v = s_search(tab, x0, inv_c)
        vs[...] = v
        n = np.clip(v + theta * divergence(p1, p2), 0.0, 1.0) if theta > 0 else v
        total = np.sum((n - x0) ** 2)
        us[...] = n
        if theta > 0:
            dual_update(us, p1, p2, tau / theta, g)
        it += 1
        if total / (h * w) < tol * tol:
            break
    active[...] = 1
    return it, it * active.size


def _path_cum(img, c, r, vx, vy, tau, nk, spacing):
    """One pixel's ``path_table``: (f, e), each (nk + 1,)."""
    m = max(1, int(np.ceil(np.hypot(vx, vy) / (nk * spacing))))
    t = tau + np.arange(nk * m + 1) / (nk * m)
    v = sample3(img, c + t * vx, r + t * vy)[0].astype(np.float64)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / (nk * m))])
    return cum[::m], v[::m]


def best_s(img1, img2, b, r, c, w1, w2, tau1, tau2, spacing, lam, eps, nk, cap):
    """Reference of ``_kernels._best_s``: (min, argmin k) of the exact data term
    (Eq. 11's term capped at ``cap``) over s_k = k / nk."""
    f1, e1 = _path_cum(img1, c, r, -w1[0], -w1[1], tau1, nk, spacing)
    f2, e2 = _path_cum(img2, c, r, w2[0], w2[1], tau2, nk, spacing)
    z1 = f1 + f2[::-1] - b
    z2 = e1 - e2[::-1]
    v = np.sqrt(z1 * z1 + eps * eps) + lam * np.minimum(np.sqrt(z2 * z2 + eps * eps), cap)
    k = int(np.argmin(v))
    return float(v[k]), k


def aei_fuse(img1, img2, blur, w1x, w1y, w2x, w2y, s, rows, cols, radii, tau1, tau2, spacing, lam, eps, nk,
             ratio, floor, cap, out):
    """Reference of ``_kernels.aei_fuse``."""
    h, w = blur.shape
    for i, (r, c) in enumerate(zip(rows, cols, strict=True)):
        own1 = (float(w1x[r, c]), float(w1y[r, c]))
        own2 = (float(w2x[r, c]), float(w2y[r, c]))
        args = (tau1, tau2, spacing, lam, eps, nk, cap)
        own, _ = best_s(img1, img2, float(blur[r, c]), r, c, own1, own2, *args)
        best = ratio * own if own > floor else -1.0
        res = (*own1, *own2, float(s[r, c]))
        for rad in radii:
            for rr, cc in ((r, min(c + rad, w - 1)), (r, max(c - rad, 0)), (min(r + rad, h - 1), c),
                           (max(r - rad, 0), c)):
                q1 = (float(w1x[rr, cc]), float(w1y[rr, cc]))
                q2 = (float(w2x[rr, cc]), float(w2y[rr, cc]))
                d1 = abs(q1[0] - own1[0]) + abs(q1[1] - own1[1]) > 0.25
                d2 = abs(q2[0] - own2[0]) + abs(q2[1] - own2[1]) > 0.25
                for ok, a, b in ((d1, q1, own2), (d2, own1, q2), (d1 and d2, q1, q2)):
                    if not ok:
                        continue
                    v, k = best_s(img1, img2, float(blur[r, c]), r, c, a, b, *args)
                    if v < best:
                        best = v
                        res = (*a, *b, k / nk)
        out[:, i] = res
