"""Numba kernels of tv-codedsr (imported on first use only: this module
imports numba at the top, so nothing imports it at start-up).

Each kernel has a plain numpy counterpart that the tests compare it with:

* :func:`dfs` (exhaustive code search) — :func:`tvtools.codedsr.search.exhaustive_numpy`
  (every matrix, batched numpy inverses);
* :func:`mix` (per-pixel ``out = M @ u + offset`` over N frames) —
  :func:`tvtools.codedsr.reconstruct.mix_numpy` (``np.einsum``);
* :func:`warp_bilinear` (sampling a frame at given positions) —
  :func:`tvtools.codedsr.align.warp_numpy` (and scipy's ``map_coordinates``
  in the tests).

No ``fastmath``: every result is IEEE arithmetic in the stated precision.
"""

from __future__ import annotations

import numpy as np

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import njit, prange  # noqa: E402

# -- exhaustive search -----------------------------------------------------------


@njit(cache=True)
def trace_inv(g, n, work, col):
    """trace(G^-1) for a symmetric positive definite n x n G via Cholesky,
    as ||L^-1||_F^2; inf when G is singular (a pivot <= 1e-9)."""
    for i in range(n):
        for j in range(n):
            work[i, j] = g[i, j]
    for j in range(n):
        s = work[j, j]
        for k in range(j):
            s -= work[j, k] * work[j, k]
        if s <= 1e-9:
            return np.inf
        d = np.sqrt(s)
        work[j, j] = d
        for i in range(j + 1, n):
            t = work[i, j]
            for k in range(j):
                t -= work[i, k] * work[j, k]
            work[i, j] = t / d
    total = 0.0
    for c in range(n):  # column c of L^-1 by forward substitution
        for i in range(c):
            col[i] = 0.0
        for i in range(c, n):
            t = 1.0 if i == c else 0.0
            for k in range(c, i):
                t -= work[i, k] * col[k]
            col[i] = t / work[i, i]
            total += col[i] * col[i]
    return total


@njit(cache=True)
def dfs(bits, cands, n, idx, depth, rows_sorted, col_sorted, stop_trace, best_in, budget):
    """Resumable depth-first enumeration of n-row matrices whose rows are
    candidates (``cands`` integers, slot 0 the most significant bit, in
    decreasing order; ``bits`` their 0/1 rows).

    ``idx`` (n,) int64, in and out, is the position: rows ``idx[:depth]``
    are fixed and ``idx[depth]`` is the last candidate tried at ``depth``
    (start: ``idx[0] = -1, depth = 0``). ``rows_sorted``: rows strictly
    decreasing (indices strictly increasing). ``col_sorted``: columns
    strictly decreasing as binary numbers read top to bottom, enforced on
    partial matrices through the adjacent column pairs whose prefixes are
    still equal (``tied``, bit n - 2 - j for columns j, j + 1): a row may not
    put 0 over 1 in a tied pair, and a finished matrix may have no tied pair.

    Returns (least trace((C^T C)^-1) below ``best_in``, its indices or -1s,
    leaves evaluated, state): state -1 finished, -2 reached ``stop_trace``,
    else the depth to resume at after ``budget`` leaves."""
    m = cands.shape[0]
    tied = np.zeros(n + 1, dtype=np.int64)
    gram = np.zeros((n + 1, n, n))
    work = np.empty((n, n))
    col = np.empty(n)
    best = best_in
    best_idx = np.full(n, -1, dtype=np.int64)
    leaves = 0
    pair_mask = (1 << (n - 1)) - 1
    tied[0] = pair_mask
    for d in range(depth):  # replay the fixed rows
        j = idx[d]
        r = cands[j]
        tied[d + 1] = tied[d] & ~((r >> 1) ^ r)
        for a in range(n):
            for b in range(n):
                gram[d + 1, a, b] = gram[d, a, b] + bits[j, a] * bits[j, b]
    d = depth
    while d >= 0:
        idx[d] += 1
        j = idx[d]
        if j >= m or (rows_sorted and m - j < n - d):
            d -= 1
            continue
        r = cands[j]
        hi = r >> 1
        if col_sorted and (tied[d] & ~hi & r & pair_mask) != 0:
            continue
        tnew = tied[d] & ~(hi ^ r)
        for a in range(n):
            ba = bits[j, a]
            for b in range(n):
                gram[d + 1, a, b] = gram[d, a, b] + ba * bits[j, b]
        if d + 1 == n:
            if col_sorted and tnew != 0:
                continue
            leaves += 1
            tr = trace_inv(gram[n], n, work, col)
            if tr < best - 1e-12:
                best = tr
                for a in range(n):
                    best_idx[a] = idx[a]
                if best <= stop_trace:
                    return best, best_idx, leaves, -2
            if leaves >= budget:
                return best, best_idx, leaves, d
            continue
        tied[d + 1] = tnew
        d += 1
        idx[d] = j if rows_sorted else -1
    return best, best_idx, leaves, -1


# -- reconstruction ------------------------------------------------------------------


@njit(cache=True, parallel=True)
def mix(frames, m, offset, out):
    """``out[j, p] = sum_i m[j, i] * frames[i][p] + offset[j]``.

    ``frames``: a 2-D array (N, P) or a tuple of N 1-D arrays of P pixels
    (the camera frames flattened, any sample type: uint16 frames are read
    as they are, no conversion pass); m (J, N) float64; offset (J,); out
    (J, P) float32. Per chunk of 1024 pixels (chunks in parallel), four
    outputs at a time accumulate in float64 while each input row is read
    once per four outputs."""
    nj, ni = m.shape
    p_total = out.shape[1]
    chunk = 1024
    nchunks = (p_total + chunk - 1) // chunk
    for c in prange(nchunks):
        p0 = c * chunk
        n_p = min(p0 + chunk, p_total) - p0
        b0 = np.empty(chunk)
        b1 = np.empty(chunk)
        b2 = np.empty(chunk)
        b3 = np.empty(chunk)
        for jb in range(0, nj, 4):
            j1 = min(jb + 1, nj - 1)
            j2 = min(jb + 2, nj - 1)
            j3 = min(jb + 3, nj - 1)
            o0, o1, o2, o3 = offset[jb], offset[j1], offset[j2], offset[j3]
            for p in range(n_p):
                b0[p] = o0
                b1[p] = o1
                b2[p] = o2
                b3[p] = o3
            for i in range(ni):
                f = frames[i]
                m0, m1, m2, m3 = m[jb, i], m[j1, i], m[j2, i], m[j3, i]
                for p in range(n_p):
                    v = np.float64(f[p0 + p])
                    b0[p] += m0 * v
                    b1[p] += m1 * v
                    b2[p] += m2 * v
                    b3[p] += m3 * v
            for p in range(n_p):
                out[jb, p0 + p] = b0[p]
            if jb + 1 < nj:
                for p in range(n_p):
                    out[j1, p0 + p] = b1[p]
            if jb + 2 < nj:
                for p in range(n_p):
                    out[j2, p0 + p] = b2[p]
            if jb + 3 < nj:
                for p in range(n_p):
                    out[j3, p0 + p] = b3[p]


# -- alignment -----------------------------------------------------------------------


@njit(cache=True, parallel=True)
def warp_bilinear(src, xs, ys, fill, out):
    """``out[r, c, ch] = src`` bilinearly sampled at (x = xs[r, c], y =
    ys[r, c]) in array index units (pixel centres at integers); positions
    outside [0, W - 1] x [0, H - 1] get ``fill``. src (H, W, C) float32."""
    h, w, nc = src.shape
    oh, ow = xs.shape
    for r in prange(oh):
        for c in range(ow):
            x = xs[r, c]
            y = ys[r, c]
            if not (x >= 0.0 and y >= 0.0 and x <= w - 1 and y <= h - 1):
                for ch in range(nc):
                    out[r, c, ch] = fill
                continue
            x0 = min(int(np.floor(x)), w - 2) if w > 1 else 0
            y0 = min(int(np.floor(y)), h - 2) if h > 1 else 0
            fx = x - x0
            fy = y - y0
            x1 = min(x0 + 1, w - 1)
            y1 = min(y0 + 1, h - 1)
            for ch in range(nc):
                a = src[y0, x0, ch] * (1.0 - fx) + src[y0, x1, ch] * fx
                b = src[y1, x0, ch] * (1.0 - fx) + src[y1, x1, ch] * fx
                out[r, c, ch] = a * (1.0 - fy) + b * fy
