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



@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def ncc_local(win, t, m, use_mask, plain, out):
    """Direct NCC of template ``t`` (h, w) at every placement wholly inside ``win`` (H, W) into ``out``
    (H - h + 1, W - w + 1), float64: Eq. 4, zero-mean unless ``plain``; with ``use_mask`` only the pixels
    where ``m`` (h, w) is nonzero count (masked NCC). The template is walked as runs of counted pixels along
    its rows, each run's sums vectorised (``fastmath`` reassociation: the sums' rounding differs from the
    numpy reference :func:`tvtools.smear.matching.ncc_direct` by ~1e-15 relative; the tests bound it)."""
    h, w = t.shape
    oh, ow = out.shape
    # runs (row, first column, end column) of the counted pixels
    runs = np.empty((h * (w // 2 + 1), 3), np.int64)
    nr = 0
    for y in range(h):
        x = 0
        while x < w:
            if (not use_mask) or m[y, x] != 0:
                x1 = x
                while x1 < w and ((not use_mask) or m[y, x1] != 0):
                    x1 += 1
                runs[nr, 0] = y
                runs[nr, 1] = x
                runs[nr, 2] = x1
                nr += 1
                x = x1
            else:
                x += 1
    tt = np.empty((h, w), np.float64)
    n = 0.0
    st = 0.0
    stt = 0.0
    for k in range(nr):
        y = runs[k, 0]
        for x in range(runs[k, 1], runs[k, 2]):
            tv = float(t[y, x])
            tt[y, x] = tv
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
            for k in range(nr):
                y, x0, x1 = runs[k, 0], runs[k, 1], runs[k, 2]
                wr = win[i + y, j + x0 : j + x1]
                tr = tt[y, x0:x1]
                for q in range(x1 - x0):
                    v = float(wr[q])
                    s1 += v
                    s2 += v * v
                    sn += v * tr[q]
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


@njit(cache=True, nogil=True)
def ncc_finish(num, s1, s2, st, stt, n, plain, rel, out):
    """The scores of a masked NCC map (:func:`tvtools.smear.matching.ncc_map`) from its three correlations:
    ``num`` (image x template), ``s1`` (image x mask) and ``s2`` (image^2 x mask), each (H, W) float64, and the
    template's sums ``st``, ``stt`` over its ``n`` pixels: out = (num - s1 st / n) / sqrt((s2 - s1^2 / n)
    (stt - st^2 / n)) (``plain``: num / sqrt(s2 stt)), 0 where the denominator is below ``rel`` times its
    maximum, clipped to [-1, 1]. The numpy reference is :func:`tvtools.smear.matching.ncc_finish_reference`."""
    H, W = num.shape
    tden = stt if plain else max(stt - st * st / n, 0.0)
    rmax = np.zeros(H)
    for i in range(H):
        m = 0.0
        for j in range(W):
            if plain:
                d = math.sqrt(max(s2[i, j], 0.0) * tden)
                out[i, j] = num[i, j]
            else:
                a = s1[i, j]
                d = math.sqrt(max(s2[i, j] - a * a / n, 0.0) * tden)
                out[i, j] = num[i, j] - a * st / n
            s2[i, j] = d  # the denominator, in place of s2
            if d > m:
                m = d
        rmax[i] = m
    tiny = rel * max(rmax.max(), 1e-30)
    for i in range(H):
        for j in range(W):
            d = s2[i, j]
            out[i, j] = min(1.0, max(-1.0, out[i, j] / d)) if d > tiny else 0.0


@njit(cache=True, nogil=True)
def rotate_bilinear(src, y0, x0, cx, cy, c, s, oy, ox, out):
    """``out[i, j]`` = ``src`` sampled bilinearly at the grid point (x0 + j, y0 + i) rotated by -phi (cos c,
    sin s) about (cx, cy), in the coordinates of ``src`` whose pixel [0, 0] is the image's (oy, ox); 0 outside
    [0, H - 1] x [0, W - 1] (scipy.ndimage.map_coordinates, order 1, mode "constant", cval 0: the numpy
    reference, :func:`tvtools.smear.matching.rotated_template` with ``engine="numpy"``)."""
    h, w = out.shape
    H, W = src.shape
    for i in range(h):
        gy = y0 + i - cy
        for j in range(w):
            gx = x0 + j - cx
            sx = c * gx + s * gy + cx - ox
            sy = -s * gx + c * gy + cy - oy
            if not (sx >= 0.0 and sy >= 0.0 and sx <= W - 1 and sy <= H - 1):
                out[i, j] = 0.0
                continue
            ix = min(int(math.floor(sx)), W - 1)
            iy = min(int(math.floor(sy)), H - 1)
            fx = sx - ix
            fy = sy - iy
            ix1 = min(ix + 1, W - 1)
            iy1 = min(iy + 1, H - 1)
            top = (1.0 - fx) * src[iy, ix] + fx * src[iy, ix1]
            bot = (1.0 - fx) * src[iy1, ix] + fx * src[iy1, ix1]
            out[i, j] = (1.0 - fy) * top + fy * bot
