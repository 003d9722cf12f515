"""Numba kernels of tv-fourier (imported on first use only: this module
imports numba at the top, so nothing imports it at start-up).

Each kernel has a plain numpy twin in :mod:`tvtools.fourier.reference`
(same name, same arguments) that the tests compare it with:

* :func:`sdft_chunk` (and :func:`sdft_chunk_serial`) — the sliding temporal
  DFT over one chunk of frames, with static-tile skipping, non-finite tiles
  and exact re-anchoring;
* :func:`synthesis` — an edit's correction ``A @ X`` (numpy's matmul);
* :func:`drift_f32_recurrence`, :func:`drift_f32_modulated`,
  :func:`drift_f32_neumaier`, :func:`drift_f64_modulated` — the alternative
  sliding-DFT recurrences measured in ``docs/FOURIER.md`` (stability), kept so
  the measurement can be re-run (``bench/fourier.py --stability``).

Conventions (see ``docs/FOURIER.md``). Frames are flattened to rows of
``npix`` samples (mono, Bayer: one sample per pixel; RGB: three). Absolute
frame ``t >= 0`` lives in row ``t % L`` of the ring (``L`` its length);
frames ``t < 0`` are zero. The state of rect bin ``k`` after frame ``n`` is
the *absolute-phase* window sum

    Y_k(n) = sum_{t = n-W+1}^{n} x[t] w^(-k t),      w = exp(2 pi i / W)

updated per frame by ``Y += (x[t] - x[t-W]) w^(-k t)`` (no multiplication of
the state, so rounding errors add but are never amplified), and the
window-relative coefficient is ``X_k(n) = w^(k (n-W+1)) Y_k(n)``.

``fastmath={"contract"}`` (fused multiply-add, one rounding instead of two)
only: ``tests/test_fourier_stability.py`` bounds the transform's error
against an exact DFT, ``tests/test_fourier.py`` the edits' against an
independent inverse.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# -- the sliding DFT over one chunk --------------------------------------------


@njit(cache=True)
def _sample(ring, t, L, p):
    """Sample ``p`` of absolute frame ``t`` (zero before the stream)."""
    if t < 0:
        return 0.0
    return np.float64(ring[t % L, p])


@njit(cache=True, fastmath={"contract"})
def _emit_band(ob, a, b, c, s, a_off, r0, r1, c0, c1, row_len):
    """One band of one tile: ``(c - i s)(a - a_off + i b)`` into the float32 pairs ``ob``."""
    w_ = c1 - c0
    for r in range(r0, r1):
        base = 2 * (r * row_len + c0)
        off = (r - r0) * w_
        for cc in range(w_):
            yr = a[off + cc] - a_off
            yi = b[off + cc]
            ob[base + 2 * cc] = c * yr + s * yi
            ob[base + 2 * cc + 1] = c * yi - s * yr


@njit(cache=True, fastmath={"contract"})
def _emit_band_power(ob, a, b, a_off, r0, r1, c0, c1, row_len):
    """One band of one tile as power ``(a - a_off)^2 + b^2`` (no rotation: it is unitary)."""
    w_ = c1 - c0
    for r in range(r0, r1):
        base = r * row_len + c0
        off = (r - r0) * w_
        for cc in range(w_):
            yr = a[off + cc] - a_off
            yi = b[off + cc]
            ob[base + cc] = yr * yr + yi * yi


@njit(cache=True, fastmath={"contract"})
def _emit_plain(o, e, W, ar, ai, kbin, ctab, stab, combo_idx, outf, r0, r1, c0, c1, row_len, rotate, power,
                dcoff):
    """:func:`_emit` when every band is one rect bin (a rect taper): kept
    apart, the compiler vectorises it (twice as fast as inside the general
    function)."""
    K = combo_idx.shape[0]
    ph = (e - W + 1) % W
    for bnd in range(K):
        i = combo_idx[bnd, 0]
        a_off = dcoff if kbin[i] == 0 else 0.0
        if power:
            _emit_band_power(outf[o, bnd], ar[i], ai[i], a_off, r0, r1, c0, c1, row_len)
            continue
        c = 1.0
        s = 0.0
        if rotate:
            c = ctab[i, ph]
            s = stab[i, ph]  # w^(k ph) = c - i s
        _emit_band(outf[o, bnd], ar[i], ai[i], c, s, a_off, r0, r1, c0, c1, row_len)


@njit(cache=True, fastmath={"contract"})
def _emit(o, e, W, ar, ai, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, outf, r0, r1, c0, c1,
          row_len, rotate, power, dcoff):
    """Write output ``o`` (window ending at frame ``e``) of one tile into
    ``outf`` (the complex64 output viewed as float32 pairs; with ``power``
    float32 |X|^2): rotate the state to window phase (``rotate``; else
    ``ar, ai`` already hold window-relative coefficients), combine rect bins
    into tapered bands (``plain`` bands are one rect bin as it is).
    ``xr, xi``: scratch."""
    nb = ar.shape[0]
    K = combo_idx.shape[0]
    J = combo_idx.shape[1]
    if np.all(plain):
        _emit_plain(o, e, W, ar, ai, kbin, ctab, stab, combo_idx, outf, r0, r1, c0, c1, row_len, rotate, power,
                    dcoff)
        return
    w_ = c1 - c0
    m = (r1 - r0) * w_
    ph = (e - W + 1) % W
    rotated = False
    for bnd in range(K):
        ob = outf[o, bnd]
        if plain[bnd]:
            i = combo_idx[bnd, 0]
            a_off = dcoff if kbin[i] == 0 else 0.0
            if power:
                _emit_band_power(ob, ar[i], ai[i], a_off, r0, r1, c0, c1, row_len)
                continue
            c = 1.0
            s = 0.0
            if rotate:
                c = ctab[i, ph]
                s = stab[i, ph]  # w^(k ph) = c - i s
            _emit_band(ob, ar[i], ai[i], c, s, a_off, r0, r1, c0, c1, row_len)
            continue
        if not rotated:
            for i in range(nb):
                a = ar[i]
                b = ai[i]
                u = xr[i]
                v = xi[i]
                c = 1.0
                s = 0.0
                if rotate:
                    c = ctab[i, ph]
                    s = stab[i, ph]
                a_off = dcoff if kbin[i] == 0 else 0.0
                for q in range(m):
                    u[q] = c * (a[q] - a_off) + s * b[q]
                    v[q] = c * b[q] - s * (a[q] - a_off)
            rotated = True
        tr = np.empty(w_)
        ti = np.empty(w_)
        for r in range(r0, r1):
            off = (r - r0) * w_
            tr[:] = 0.0
            ti[:] = 0.0
            for j in range(J):
                idx = combo_idx[bnd, j]
                if idx < 0:
                    continue
                wt = combo_w[bnd, j]
                wi = -wt if combo_conj[bnd, j] else wt
                u = xr[idx]
                v = xi[idx]
                for cc in range(w_):
                    tr[cc] += wt * u[off + cc]
                    ti[cc] += wi * v[off + cc]
            if power:
                base = r * row_len + c0
                for cc in range(w_):
                    ob[base + cc] = tr[cc] * tr[cc] + ti[cc] * ti[cc]
            else:
                base = 2 * (r * row_len + c0)
                for cc in range(w_):
                    ob[base + 2 * cc] = tr[cc]
                    ob[base + 2 * cc + 1] = ti[cc]


@njit(cache=True, fastmath={"contract"})
def _tile(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im, stale,
          tile, tau, check_finite, r0, r1, c0, c1, row_len, dcoff, out, mode, power):
    L = ring.shape[0]
    nb = kbin.shape[0]
    w_ = c1 - c0
    m = (r1 - r0) * w_
    n_out = ends.shape[0]
    # 1. classify: finiteness (float input), and whether every sample stays within tau of its value in the
    #    first frame any window of this chunk sees (a scan that stops at the first sample that moves)
    finite = True
    if check_finite:
        bad = 0
        for t in range(max(t0 - W, 0), t0 + n):
            row = t % L
            for r in range(r0, r1):
                base = r * row_len
                for c in range(c0, c1):
                    v = np.float64(ring[row, base + c])
                    bad += 0 if v - v == 0.0 else 1  # NaN and +-Inf give NaN
        finite = bad == 0
    static = False
    zero_ref = False
    ta = max(t0 - W, 0)
    if tau >= 0.0 and finite:
        static = True
        zero_ref = t0 - W < 0 and n_out > 0 and ends[0] < W - 1  # a window reaching before the stream: zeros
        rref = ta % L
        for t in range(ta, t0 + n):
            row = t % L
            moved = 0  # an integer count, not a float max: the compiler vectorises it without fastmath
            for r in range(r0, r1):
                base = r * row_len
                if tau == 0.0 and zero_ref:
                    for c in range(c0, c1):
                        moved += ring[row, base + c] != 0  # in the samples' own type: 4x faster than in float
                elif tau == 0.0:
                    for c in range(c0, c1):
                        moved += ring[row, base + c] != ring[rref, base + c]
                elif zero_ref:
                    for c in range(c0, c1):
                        moved += abs(np.float64(ring[row, base + c])) > tau
                else:
                    for c in range(c0, c1):
                        moved += abs(np.float64(ring[row, base + c]) - np.float64(ring[rref, base + c])) > tau
            if moved:
                static = False
                break
    ar = np.empty((nb, m))
    ai = np.empty((nb, m))
    xr = np.empty((nb, m))
    xi = np.empty((nb, m))
    if not finite:
        # 2a. non-finite samples: every window straight from its samples (NaN stays in the windows holding it)
        mode[tile] = 2
        for o in range(n_out):
            e = ends[o]
            for i in range(nb):
                for q in range(m):
                    ar[i, q] = 0.0
                    ai[i, q] = 0.0
            for mm in range(W):
                t = e - W + 1 + mm
                if t < 0:
                    continue
                row = t % L
                for r in range(r0, r1):
                    base = r * row_len
                    off = (r - r0) * w_ - c0
                    for c in range(c0, c1):
                        v = np.float64(ring[row, base + c])
                        for i in range(nb):
                            ar[i, off + c] += v * ctab[i, mm]
                            ai[i, off + c] += v * stab[i, mm]
            _emit(o, e, W, ar, ai, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out, r0, r1, c0, c1,
                  row_len, False, power, dcoff)
        stale[tile] = True
        return
    if static:
        # 2b. static tile: every rect bin but DC is zero; the DC is a running window sum (exact for
        # integer samples; for float ones re-summed from the window at every chunk)
        mode[tile] = 1
        for i in range(nb):
            for q in range(m):
                ar[i, q] = 0.0
                ai[i, q] = 0.0
        i0 = -1
        for i in range(nb):
            if kbin[i] == 0:
                i0 = i
        if i0 < 0:  # no DC requested: every output of this tile is zero
            for o in range(n_out):
                _emit(o, ends[o], W, ar, ai, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out,
                      r0, r1, c0, c1, row_len, False, power, dcoff)
            stale[tile] = True
            return
        dc = ar[i0]
        if tau == 0.0 and not zero_ref:
            # nothing changes: every window's DC is W times the samples
            row = ta % L
            for r in range(r0, r1):
                base = r * row_len
                off = (r - r0) * w_ - c0
                for c in range(c0, c1):
                    dc[off + c] = W * np.float64(ring[row, base + c])
            for o in range(n_out):
                _emit(o, ends[o], W, ar, ai, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out,
                      r0, r1, c0, c1, row_len, False, power, dcoff)
            stale[tile] = True
            return
        for t in range(max(t0 - W, 0), t0):  # the window before the chunk
            row = t % L
            for r in range(r0, r1):
                base = r * row_len
                off = (r - r0) * w_ - c0
                for c in range(c0, c1):
                    dc[off + c] += np.float64(ring[row, base + c])
        oi = 0
        for j in range(n):
            t = t0 + j
            rn = t % L
            if t >= W:
                ro = (t - W) % L
                for r in range(r0, r1):
                    base = r * row_len
                    off = (r - r0) * w_ - c0
                    for c in range(c0, c1):
                        dc[off + c] += np.float64(ring[rn, base + c]) - np.float64(ring[ro, base + c])
            else:
                for r in range(r0, r1):
                    base = r * row_len
                    off = (r - r0) * w_ - c0
                    for c in range(c0, c1):
                        dc[off + c] += np.float64(ring[rn, base + c])
            while oi < n_out and ends[oi] == t:
                _emit(oi, t, W, ar, ai, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out, r0,
                      r1, c0, c1, row_len, False, power, dcoff)
                oi += 1
        stale[tile] = True
        return
    # 2c. active tile: the sliding update
    mode[tile] = 0
    if stale[tile]:
        # exact re-anchoring from the W frames before the chunk
        for i in range(nb):
            for q in range(m):
                ar[i, q] = 0.0
                ai[i, q] = 0.0
        for t in range(max(t0 - W, 0), t0):
            row = t % L
            ph = t % W
            for r in range(r0, r1):
                base = r * row_len
                off = (r - r0) * w_ - c0
                for c in range(c0, c1):
                    v = np.float64(ring[row, base + c])
                    for i in range(nb):
                        ar[i, off + c] += v * ctab[i, ph]
                        ai[i, off + c] += v * stab[i, ph]
        stale[tile] = False
    else:
        for i in range(nb):
            for r in range(r0, r1):
                base = r * row_len
                off = (r - r0) * w_ - c0
                for c in range(c0, c1):
                    ar[i, off + c] = re[i, base + c]
                    ai[i, off + c] = im[i, base + c]
    D = np.empty((4, m))
    oi = 0
    while oi < n_out and ends[oi] < t0:
        oi += 1
    j = 0
    while j < n:
        t = t0 + j
        g = min(4, n - j)
        if oi < n_out:
            g = min(g, ends[oi] - t + 1)
        for u in range(g):
            tt = t + u
            rn = tt % L
            du = D[u]
            if tt >= W:
                ro = (tt - W) % L
                for r in range(r0, r1):
                    base = r * row_len
                    off = (r - r0) * w_ - c0
                    for c in range(c0, c1):
                        du[off + c] = np.float64(ring[rn, base + c]) - np.float64(ring[ro, base + c])
            else:
                for r in range(r0, r1):
                    base = r * row_len
                    off = (r - r0) * w_ - c0
                    for c in range(c0, c1):
                        du[off + c] = np.float64(ring[rn, base + c])
        if g == 4:
            p0 = t % W
            p1 = (t + 1) % W
            p2 = (t + 2) % W
            p3 = (t + 3) % W
            d0 = D[0]
            d1 = D[1]
            d2 = D[2]
            d3 = D[3]
            for i in range(nb):
                a = ar[i]
                c0_ = ctab[i, p0]
                c1_ = ctab[i, p1]
                c2_ = ctab[i, p2]
                c3_ = ctab[i, p3]
                if kbin[i] == 0:
                    for q in range(m):
                        a[q] += (d0[q] + d1[q]) + (d2[q] + d3[q])
                elif realbin[i]:
                    for q in range(m):
                        a[q] += (d0[q] * c0_ + d1[q] * c1_) + (d2[q] * c2_ + d3[q] * c3_)
                else:
                    bb = ai[i]
                    s0 = stab[i, p0]
                    s1 = stab[i, p1]
                    s2 = stab[i, p2]
                    s3 = stab[i, p3]
                    for q in range(m):  # real and imaginary parts in one pass: the differences loaded once
                        e0 = d0[q]
                        e1 = d1[q]
                        e2 = d2[q]
                        e3 = d3[q]
                        a[q] += (e0 * c0_ + e1 * c1_) + (e2 * c2_ + e3 * c3_)
                        bb[q] += (e0 * s0 + e1 * s1) + (e2 * s2 + e3 * s3)
        else:
            for u in range(g):
                ph = (t + u) % W
                du = D[u]
                for i in range(nb):
                    a = ar[i]
                    ck = ctab[i, ph]
                    for q in range(m):
                        a[q] += du[q] * ck
                    if realbin[i]:
                        continue
                    bb = ai[i]
                    sk = stab[i, ph]
                    for q in range(m):
                        bb[q] += du[q] * sk
        j += g
        if oi < n_out and ends[oi] == t + g - 1:
            _emit(oi, ends[oi], W, ar, ai, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out, r0, r1,
                  c0, c1, row_len, True, power, dcoff)
            oi += 1
    for i in range(nb):
        for r in range(r0, r1):
            base = r * row_len
            off = (r - r0) * w_ - c0
            for c in range(c0, c1):
                re[i, base + c] = ar[i, off + c]
                im[i, base + c] = ai[i, off + c]


@njit(cache=True, parallel=True)
def sdft_chunk(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im,
               stale, tau, check_finite, th, tw, row_len, dcoff, out, mode):
    """Advance the sliding DFT over frames ``t0 .. t0+n-1`` and write the
    outputs whose windows end there.

    Parameters
    ----------
    ring : ndarray (L, npix), uint8 | uint16 | float32 | float64
        Frame ``t`` in row ``t % L``; must hold frames ``t0 - W .. t0+n-1``.
    t0, n : int
        The new frames.
    W : int
        Window length (frames).
    kbin : ndarray (nb,) int64
        The rect bins computed, each in ``0 .. W//2``.
    realbin : ndarray (nb,) bool
        Bins whose twiddles are real (k = 0 and k = W/2): no imaginary state.
    ctab, stab : ndarray (nb, W) float64
        ``cos(2 pi k m / W)`` and ``-sin(2 pi k m / W)``: ``w^(-k m) = ctab + i stab``.
    combo_idx, combo_conj, combo_w : ndarray (K, J)
        Output band ``b`` is ``sum_j combo_w[b, j] * X[combo_idx[b, j]]``,
        conjugated where ``combo_conj``; ``idx < 0`` pads (tapers, Sec. "Tapers").
    plain : ndarray (K,) bool
        Bands that are one rect bin as it is (every band of a rect taper).
    ends : ndarray (n_out,) int64
        Absolute last frames of the windows to output, ascending, in ``[t0, t0+n)``.
    re, im : ndarray (nb, npix) float64
        The state ``Y_k(t0 - 1)``, updated in place to ``Y_k(t0 + n - 1)``.
    stale : ndarray (ntiles,) bool
        Tiles whose state is not valid: re-anchored exactly from the window
        before use (after a skip, a non-finite chunk, or periodically).
    tau : float
        A tile none of whose samples moves more than ``tau`` from its value
        in the first frame of the chunk's windows (``t0 - W``, or the zeros
        before the stream if a window reaches back there) is static: its DC
        band is a running window sum (``W x`` when ``tau`` is 0) and every
        other rect bin is zero. ``tau < 0``: never skip.
    check_finite : bool
        Look for NaN/Inf (float input): such tiles are computed window by
        window, so only the windows holding a non-finite sample are affected.
    th, tw : int
        Tile size: rows and samples per row.
    row_len : int
        Samples per frame row (``npix = rows * row_len``).
    dcoff : float
        Subtracted from rect bin 0 of every output (the black level times W:
        the transform of ``x - black``); the state itself holds raw samples.
    out : ndarray (n_out, K, 2 * npix) or (n_out, K, npix) float32
        The tapered band coefficients of each output window: a complex64
        array (n_out, K, npix) viewed as float32 (real, imaginary) pairs;
        or, when its last axis has ``npix`` entries, their power |X|^2.
    mode : ndarray (ntiles,) int8
        Set per tile: 0 slid, 1 static (skipped), 2 non-finite (direct).
    """
    npix = ring.shape[1]
    power = out.shape[2] == npix
    rows = npix // row_len
    nty = (rows + th - 1) // th
    ntx = (row_len + tw - 1) // tw
    for tile in prange(nty * ntx):
        ty = tile // ntx
        tx = tile - ty * ntx
        r0 = ty * th
        r1 = min(r0 + th, rows)
        c0 = tx * tw
        c1 = min(c0 + tw, row_len)
        _tile(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im, stale,
              tile, tau, check_finite, r0, r1, c0, c1, row_len, dcoff, out, mode, power)


@njit(cache=True)
def sdft_chunk_serial(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re,
                      im, stale, tau, check_finite, th, tw, row_len, dcoff, out, mode):
    """:func:`sdft_chunk` on one thread (small work: a parallel launch costs
    more than it saves)."""
    npix = ring.shape[1]
    power = out.shape[2] == npix
    rows = npix // row_len
    nty = (rows + th - 1) // th
    ntx = (row_len + tw - 1) // tw
    for tile in range(nty * ntx):
        ty = tile // ntx
        tx = tile - ty * ntx
        r0 = ty * th
        r1 = min(r0 + th, rows)
        c0 = tx * tw
        c1 = min(c0 + tw, row_len)
        _tile(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im, stale,
              tile, tau, check_finite, r0, r1, c0, c1, row_len, dcoff, out, mode, power)



# -- the inverse of an edit -------------------------------------------------------


@njit(cache=True, fastmath={"contract"})
def _synthesis_block(A, X, out, p0, p1):
    W, J = A.shape
    for m in range(W):
        o = out[m]
        for p in range(p0, p1):
            o[p] = 0.0
        for j in range(J):
            a = A[m, j]
            if a == 0.0:
                continue
            x = X[j]
            for p in range(p0, p1):
                o[p] += a * x[p]


@njit(cache=True, parallel=True)
def synthesis(A, X, out):
    """``out = A @ X`` for a small ``A`` (W, 2 Ke) and a wide ``X`` (2 Ke,
    npix), float64: an edit's correction at every window position. Our own
    loop rather than BLAS, whose threads stall on a busy machine (32 ms vs
    2.5 ms for 32 x 34 x 15360 here)."""
    npix = X.shape[1]
    nblk = (npix + 1023) // 1024
    for blk in prange(nblk):
        _synthesis_block(A, X, out, blk * 1024, min(blk * 1024 + 1024, npix))


@njit(cache=True)
def synthesis_serial(A, X, out):
    """:func:`synthesis` on one thread (small work)."""
    _synthesis_block(A, X, out, 0, X.shape[1])


# -- alternative recurrences, for the stability measurement --------------------


@njit(cache=True)
def drift_f32_recurrence(x, W, k, checkpoints):
    """The textbook sliding DFT in float32: ``X = w^k (X + x[t] - x[t-W])``
    for one bin ``k`` of every pixel of ``x`` (T, npix). Returns the window-
    relative coefficients (complex128) after each checkpoint frame."""
    T, npix = x.shape
    ang = 2.0 * np.pi * k / W
    cr = np.float32(np.cos(ang))
    ci = np.float32(np.sin(ang))
    sr = np.zeros(npix, np.float32)
    si = np.zeros(npix, np.float32)
    res = np.empty((checkpoints.shape[0], npix), np.complex128)
    ci_ = 0
    for t in range(T):
        for p in range(npix):
            d = x[t, p]
            if t >= W:
                d = d - x[t - W, p]
            a = sr[p] + d
            b = si[p]
            sr[p] = a * cr - b * ci
            si[p] = a * ci + b * cr
        if ci_ < checkpoints.shape[0] and checkpoints[ci_] == t:
            for p in range(npix):
                res[ci_, p] = complex(np.float64(sr[p]), np.float64(si[p]))
            ci_ += 1
    return res


@njit(cache=True)
def _twiddles(W, k, dtype):
    c = np.empty(W, dtype)
    s = np.empty(W, dtype)
    for m in range(W):
        a = 2.0 * np.pi * ((k * m) % W) / W
        c[m] = np.cos(a)
        s[m] = -np.sin(a)
    return c, s


@njit(cache=True)
def drift_f32_modulated(x, W, k, checkpoints):
    """The absolute-phase update of :func:`sdft_chunk` in float32 (state
    and arithmetic): ``Y += (x[t] - x[t-W]) w^(-k t)``."""
    T, npix = x.shape
    c, s = _twiddles(W, k, np.float32)
    yr = np.zeros(npix, np.float32)
    yi = np.zeros(npix, np.float32)
    res = np.empty((checkpoints.shape[0], npix), np.complex128)
    ci_ = 0
    for t in range(T):
        ph = t % W
        for p in range(npix):
            d = x[t, p]
            if t >= W:
                d = d - x[t - W, p]
            yr[p] += d * c[ph]
            yi[p] += d * s[ph]
        if ci_ < checkpoints.shape[0] and checkpoints[ci_] == t:
            r = (t - W + 1) % W
            for p in range(npix):
                y = complex(np.float64(yr[p]), np.float64(yi[p]))
                res[ci_, p] = y * complex(np.float64(c[r]), -np.float64(s[r]))
            ci_ += 1
    return res


@njit(cache=True)
def drift_f32_neumaier(x, W, k, checkpoints):
    """As :func:`drift_f32_modulated` with Neumaier-compensated float32
    accumulation of the real and imaginary parts (the product ``d * c`` is
    rounded as in plain float32)."""
    T, npix = x.shape
    c, s = _twiddles(W, k, np.float32)
    yr = np.zeros(npix, np.float32)
    yi = np.zeros(npix, np.float32)
    er = np.zeros(npix, np.float32)
    ei = np.zeros(npix, np.float32)
    res = np.empty((checkpoints.shape[0], npix), np.complex128)
    ci_ = 0
    for t in range(T):
        ph = t % W
        for p in range(npix):
            d = x[t, p]
            if t >= W:
                d = d - x[t - W, p]
            v = d * c[ph]
            s1 = yr[p] + v
            if abs(yr[p]) >= abs(v):
                er[p] += (yr[p] - s1) + v
            else:
                er[p] += (v - s1) + yr[p]
            yr[p] = s1
            v = d * s[ph]
            s1 = yi[p] + v
            if abs(yi[p]) >= abs(v):
                ei[p] += (yi[p] - s1) + v
            else:
                ei[p] += (v - s1) + yi[p]
            yi[p] = s1
        if ci_ < checkpoints.shape[0] and checkpoints[ci_] == t:
            r = (t - W + 1) % W
            for p in range(npix):
                y = complex(np.float64(yr[p]) + np.float64(er[p]), np.float64(yi[p]) + np.float64(ei[p]))
                res[ci_, p] = y * complex(np.float64(c[r]), -np.float64(s[r]))
            ci_ += 1
    return res


@njit(cache=True)
def drift_f64_modulated(x, W, k, checkpoints):
    """The absolute-phase update in float64 with no re-anchoring (what
    :func:`sdft_chunk` does between re-anchorings)."""
    T, npix = x.shape
    c, s = _twiddles(W, k, np.float64)
    yr = np.zeros(npix)
    yi = np.zeros(npix)
    res = np.empty((checkpoints.shape[0], npix), np.complex128)
    ci_ = 0
    for t in range(T):
        ph = t % W
        for p in range(npix):
            d = np.float64(x[t, p])
            if t >= W:
                d = d - np.float64(x[t - W, p])
            yr[p] += d * c[ph]
            yi[p] += d * s[ph]
        if ci_ < checkpoints.shape[0] and checkpoints[ci_] == t:
            r = (t - W + 1) % W
            for p in range(npix):
                res[ci_, p] = complex(yr[p], yi[p]) * complex(c[r], -s[r])
            ci_ += 1
    return res
