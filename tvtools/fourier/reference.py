"""Plain numpy twins of the kernels in :mod:`tvtools.fourier._kernels`
(same names, same arguments, same results up to rounding), for the tests.

They compute every window straight from its samples (``np.einsum`` with
the twiddle table), so they share no arithmetic with the sliding update
they check.
"""

from __future__ import annotations

import numpy as np


def _frames(ring, ts):
    """Samples of absolute frames ``ts`` (zeros before the stream), float64."""
    L = ring.shape[0]
    out = np.zeros((len(ts), ring.shape[1]))
    for j, t in enumerate(ts):
        if t >= 0:
            out[j] = ring[t % L]
    return out


def sdft_chunk(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im,
               stale, tau, check_finite, th, tw, row_len, dcoff, out, mode):
    """numpy twin of :func:`tvtools.fourier._kernels.sdft_chunk` (``out``
    the float32 view of a complex64 array, or float32 power, as there)."""
    power = out.shape[2] == ring.shape[1]
    res = np.zeros(out.shape[:2] + (ring.shape[1],), complex)
    npix = ring.shape[1]
    rows = npix // row_len
    tiles = np.zeros((rows, row_len), np.int64)
    ntx = (row_len + tw - 1) // tw
    for r in range(rows):
        for c in range(row_len):
            tiles[r, c] = (r // th) * ntx + c // tw
    tiles = tiles.ravel()
    ntiles = int(tiles.max()) + 1
    tw_ = ctab + 1j * stab  # (nb, W): w^(-k m)
    partial = len(ends) > 0 and ends[0] < W - 1  # a window reaching back before the stream sees zeros there
    ext = _frames(ring, range(t0 - W if partial else max(t0 - W, 0), t0 + n))
    for tile in range(ntiles):
        sel = tiles == tile
        seg = ext[:, sel]
        finite = bool(np.isfinite(seg).all()) if check_finite else True
        static = finite and tau >= 0 and float(np.abs(seg - seg[0]).max()) <= tau
        mode[tile] = 0 if finite and not static else (1 if finite else 2)
        for o, e in enumerate(ends):
            win = _frames(ring, range(e - W + 1, e + 1))[:, sel]  # (W, m)
            if static:
                X = np.zeros((len(kbin), win.shape[1]), complex)
                X[kbin == 0] = win.sum(axis=0)
            else:
                X = tw_ @ win
            X[kbin == 0] -= dcoff
            Xc = np.where(combo_conj[..., None], np.conj(X[combo_idx]), X[combo_idx])
            Xc = np.where((combo_idx >= 0)[..., None], Xc, 0)
            res[o][:, sel] = np.einsum("bj,bjq->bq", combo_w, Xc)
        stale[tile] = not (finite and not static)
    if power:
        out[:] = np.abs(res) ** 2
    else:
        out.view(np.complex64)[:] = res
    # the exact state after the chunk (absolute phase), for the slid tiles
    tn = t0 + n - 1
    ts = np.arange(tn - W + 1, tn + 1)
    win = _frames(ring, ts)
    ph = ts % W
    Y = (ctab[:, ph] + 1j * stab[:, ph]) @ win
    re[:] = Y.real
    im[:] = Y.imag


def drift_exact(x, W, k, checkpoints):
    """Exact window coefficients of bin ``k`` at each checkpoint frame
    (numpy ``rfft`` in float64, a window ending there, zeros before the
    stream): the reference of the ``drift_*`` kernels."""
    x = np.asarray(x, np.float64)
    res = np.empty((len(checkpoints), x.shape[1]), complex)
    for i, e in enumerate(checkpoints):
        a = max(e - W + 1, 0)
        win = np.zeros((W, x.shape[1]))
        win[W - (e + 1 - a):] = x[a : e + 1]
        res[i] = np.fft.rfft(win, axis=0)[k]
    return res


def _drift_modulated(x, W, k, checkpoints, dtype):
    x = np.asarray(x)
    m = np.arange(W)
    a = 2 * np.pi * ((k * m) % W) / W
    c, s = np.cos(a).astype(dtype), (-np.sin(a)).astype(dtype)
    yr = np.zeros(x.shape[1], dtype)
    yi = np.zeros(x.shape[1], dtype)
    res = np.empty((len(checkpoints), x.shape[1]), complex)
    cp = list(checkpoints)
    for t in range(x.shape[0]):
        d = x[t].astype(dtype) - (x[t - W].astype(dtype) if t >= W else 0)
        yr += d * c[t % W]
        yi += d * s[t % W]
        if cp and cp[0] == t:
            r = (t - W + 1) % W
            res[len(checkpoints) - len(cp)] = (yr.astype(float) + 1j * yi.astype(float)) * (float(c[r]) - 1j * float(s[r]))
            cp.pop(0)
    return res


def drift_f64_modulated(x, W, k, checkpoints):
    """numpy twin of :func:`tvtools.fourier._kernels.drift_f64_modulated`."""
    return _drift_modulated(x, W, k, checkpoints, np.float64)


def drift_f32_modulated(x, W, k, checkpoints):
    """numpy twin of :func:`tvtools.fourier._kernels.drift_f32_modulated`."""
    return _drift_modulated(x, W, k, checkpoints, np.float32)


def drift_f32_recurrence(x, W, k, checkpoints):
    """numpy twin of :func:`tvtools.fourier._kernels.drift_f32_recurrence`."""
    x = np.asarray(x, np.float32)
    ang = 2 * np.pi * k / W
    cr, ci = np.float32(np.cos(ang)), np.float32(np.sin(ang))
    sr = np.zeros(x.shape[1], np.float32)
    si = np.zeros(x.shape[1], np.float32)
    res = np.empty((len(checkpoints), x.shape[1]), complex)
    cp = list(checkpoints)
    for t in range(x.shape[0]):
        d = x[t] - x[t - W] if t >= W else x[t].copy()
        a = sr + d
        sr, si = a * cr - si * ci, a * ci + si * cr
        if cp and cp[0] == t:
            res[len(checkpoints) - len(cp)] = sr.astype(float) + 1j * si.astype(float)
            cp.pop(0)
    return res


def drift_f32_neumaier(x, W, k, checkpoints):
    """numpy twin of :func:`tvtools.fourier._kernels.drift_f32_neumaier`."""
    x = np.asarray(x, np.float32)
    m = np.arange(W)
    a = 2 * np.pi * ((k * m) % W) / W
    c, s = np.cos(a).astype(np.float32), (-np.sin(a)).astype(np.float32)
    acc = [np.zeros(x.shape[1], np.float32) for _ in range(4)]  # yr, er, yi, ei
    res = np.empty((len(checkpoints), x.shape[1]), complex)
    cp = list(checkpoints)

    def add(y, e, v):
        s1 = y + v
        e += np.where(np.abs(y) >= np.abs(v), (y - s1) + v, (v - s1) + y)
        return s1, e

    for t in range(x.shape[0]):
        d = x[t] - x[t - W] if t >= W else x[t].copy()
        acc[0], acc[1] = add(acc[0], acc[1], d * c[t % W])
        acc[2], acc[3] = add(acc[2], acc[3], d * s[t % W])
        if cp and cp[0] == t:
            r = (t - W + 1) % W
            y = (acc[0].astype(float) + acc[1]) + 1j * (acc[2].astype(float) + acc[3])
            res[len(checkpoints) - len(cp)] = y * (float(c[r]) - 1j * float(s[r]))
            cp.pop(0)
    return res


def synthesis(A, X, out):
    """numpy twin of :func:`tvtools.fourier._kernels.synthesis`."""
    out[:] = A @ X


def synthesis_serial(A, X, out):
    """numpy twin of :func:`tvtools.fourier._kernels.synthesis_serial`."""
    out[:] = A @ X
