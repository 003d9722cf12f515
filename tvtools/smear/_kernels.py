"""Numba kernels of tv-smear (imported on first use only: this module imports numba at the top).

Each has a plain numpy reference beside its caller: :func:`tvtools.smear.splat.splat_reference` for
:func:`splat_half`; the tests compare them.
"""

from __future__ import annotations

import math

import numpy as np

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import njit, prange  # noqa: E402

#: least sub-steps of a comet-weighted half (the midpoint rule of the exponential)
COMET_MIN = 16


@njit(cache=True, inline="always")
def n_sub(p0x, p0y, p1x, p1y, m0x, m0y, m1x, m1y, h, step):
    """Number of sub-steps: the polyline length over u in [0, h] at 8 points, / step."""
    length = 0.0
    px, py = p0x, p0y
    for k in range(1, 9):
        u = h * k / 8.0
        u2 = u * u
        u3 = u2 * u
        a, b, c, d = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
        x = a * p0x + b * m0x + c * p1x + d * m1x
        y = a * p0y + b * m0y + c * p1y + d * m1y
        length += math.sqrt((x - px) ** 2 + (y - py) ** 2)
        px, py = x, y
    return max(1, int(math.ceil(length / step)))


@njit(cache=True)
def splat_half(xs, ys, colours, seg, h, dt, kind, head_end, decay, forward, fg, acc, occ, step):
    """One half of the shutter for every moving pixel (see module doc).

    xs, ys (n,) int: the pixels; colours (n, C); seg (n, 6): P1 (x, y), m0, m1 of each pixel's segment
    (P0 = the pixel); h: the half-shutter in segment units; dt: its length in seconds; forward: the
    half after t_i. acc (H, W, C), occ (H, W) float64, accumulated in place; fg (H, W) bool.
    """
    H, W = occ.shape
    C = colours.shape[1]
    norm = decay / (1.0 - math.exp(-decay)) if kind == 1 else 1.0
    for i in range(xs.shape[0]):
        p0x = float(xs[i])
        p0y = float(ys[i])
        p1x, p1y, m0x, m0y, m1x, m1y = seg[i, 0], seg[i, 1], seg[i, 2], seg[i, 3], seg[i, 4], seg[i, 5]
        n = n_sub(p0x, p0y, p1x, p1y, m0x, m0y, m1x, m1y, h, step)
        if kind == 1 and n < COMET_MIN:
            n = COMET_MIN
        for k in range(n):
            f = (k + 0.5) / n
            u = h * f
            v = 0.5 + 0.5 * f if forward else 0.5 - 0.5 * f
            if kind == 1:
                if not head_end:
                    v = 1.0 - v
                wt = dt / n * norm * math.exp(decay * (v - 1.0))
            else:
                wt = dt / n
            u2 = u * u
            u3 = u2 * u
            a, b, c, d = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
            x = a * p0x + b * m0x + c * p1x + d * m1x
            y = a * p0y + b * m0y + c * p1y + d * m1y
            ix = int(math.floor(x))
            iy = int(math.floor(y))
            fx = x - ix
            fy = y - iy
            for dy in range(2):
                qy = iy + dy
                if qy < 0 or qy >= H:
                    continue
                wy = fy if dy == 1 else 1.0 - fy
                for dx in range(2):
                    qx = ix + dx
                    if qx < 0 or qx >= W:
                        continue
                    if fg[qy, qx]:
                        continue
                    w = wt * wy * (fx if dx == 1 else 1.0 - fx)
                    if w <= 0.0:
                        continue
                    occ[qy, qx] += w
                    for ch in range(C):
                        acc[qy, qx, ch] += w * colours[i, ch]


@njit(cache=True, parallel=True)
def mode_plate(gray, data, tol, out):
    """Per-pixel mode of a stack (see :func:`tvtools.smear.background.mode_plate_reference`).

    gray (N, P) float32, data (N, P, C) float32, tol >= 0, out (P, C) float32 (written)."""

    n, npx = gray.shape
    nc = data.shape[2]
    for p in prange(npx):  # noqa: B007
        v = gray[:, p].copy()
        order = np.argsort(v, kind="mergesort")
        sv = v[order]
        best = 0
        bk = 0
        j = 0
        for k in range(n):
            if j < k:
                j = k
            while j < n and sv[j] - sv[k] <= tol:
                j += 1
            if j - k > best:
                best = j - k
                bk = k
        for c in range(nc):
            acc = 0.0
            for r in range(bk, bk + best):
                acc += data[order[r], p, c]
            out[p, c] = acc / best



@njit(cache=True, nogil=True)
def ncc_local(win, t, m, use_mask, plain, out):
    """Direct NCC of template ``t`` (h, w) at every placement wholly inside ``win`` (H, W) into ``out``
    (H - h + 1, W - w + 1), float64: Eq. 4, zero-mean unless ``plain``; with ``use_mask`` only the pixels
    where ``m`` (h, w) is nonzero count (masked NCC). The numpy reference is
    :func:`tvtools.smear.matching.ncc_direct`."""
    h, w = t.shape
    oh, ow = out.shape
    n = 0.0
    st = 0.0
    stt = 0.0
    for y in range(h):
        for x in range(w):
            if (not use_mask) or m[y, x] != 0:
                tv = float(t[y, x])
                n += 1.0
                st += tv
                stt += tv * tv
    if n < 1:
        out[:] = 0.0
        return
    tden = stt if plain else max(stt - st * st / n, 0.0)
    den = np.empty((oh, ow), np.float64)
    dmax = 0.0
    for i in range(oh):
        for j in range(ow):
            s1 = 0.0
            s2 = 0.0
            sn = 0.0
            for y in range(h):
                for x in range(w):
                    if (not use_mask) or m[y, x] != 0:
                        v = float(win[i + y, j + x])
                        s1 += v
                        s2 += v * v
                        sn += v * float(t[y, x])
            if plain:
                out[i, j] = sn
                d = math.sqrt(max(s2, 0.0) * tden)
            else:
                out[i, j] = sn - s1 * st / n
                d = math.sqrt(max(s2 - s1 * s1 / n, 0.0) * tden)
            den[i, j] = d
            if d > dmax:
                dmax = d
    tiny = (1e-6 if use_mask else 1e-9) * max(dmax, 1e-30)
    for i in range(oh):
        for j in range(ow):
            if den[i, j] > tiny:
                out[i, j] = min(1.0, max(-1.0, out[i, j] / den[i, j]))
            else:
                out[i, j] = 0.0
