"""Numba kernels of tv-smear (imported on first use only: this module imports numba at the top).

Each has a plain numpy reference beside its caller: :func:`tvtools.smear.splat.splat_reference` for
:func:`splat_half`; the tests compare them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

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
