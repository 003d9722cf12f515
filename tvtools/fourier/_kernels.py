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

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import njit, prange, types  # noqa: E402
from numba.extending import overload  # noqa: E402

# -- the sliding DFT over one chunk --------------------------------------------


@njit(cache=True)
def _sample(ring, t, L, p):
    """Sample ``p`` of absolute frame ``t`` (zero before the stream)."""
    if t < 0:
        return 0.0
    return np.float64(ring[t % L, p])


# Index conventions for the compiler: inner loops index slices with the loop variable itself (``dst[c]``, not
# ``du[off + c]``): an index that might be negative gets numpy's wraparound, which turns contiguous stores into
# scatters (3-5x slower); and 2-D rows are sliced (``ring[row, a:b]``) rather than indexed per sample.


@njit(cache=True)
def _load_rows(ring, row, r0, r1, c0, c1, row_len, du):
    """``du`` (the tile's samples, rows after rows) = frame ``row`` of the
    ring over the tile, converted to ``du``'s type."""
    w_ = c1 - c0
    for r in range(r0, r1):
        src = ring[row, r * row_len + c0 : r * row_len + c1]
        dst = du[(r - r0) * w_ : (r - r0 + 1) * w_]
        for c in range(w_):
            dst[c] = src[c]


@njit(cache=True)
def _diff_rows(ring, rn, ro, r0, r1, c0, c1, row_len, du):
    """``du`` = frame ``rn`` minus frame ``ro`` over the tile, each converted
    to ``du``'s type first (exact for integer samples up to 2^24 in float32):
    :func:`_diff_span` row by row."""
    w_ = c1 - c0
    for r in range(r0, r1):
        _diff_span(ring, rn, ro, r * row_len + c0, r * row_len + c1, du[(r - r0) * w_ : (r - r0 + 1) * w_])


def _as(like, x):
    """``x`` converted to the element type of the array ``like`` (inside kernels only)."""
    return like.dtype.type(x)


@overload(_as)
def _as_ov(like, x):
    dt = like.dtype
    return lambda like, x: dt(x)


@njit(cache=True)
def _diff_span(ring, rn, ro, a0, a1, du):
    """``du[: a1 - a0]`` = samples ``a0 .. a1-1`` of frame ``rn`` minus those of frame ``ro`` (a tile of whole
    rows is one contiguous span), each converted to ``du``'s type first, as :func:`_diff_rows`: one
    vectorised pass (for 16-bit samples and a float32 state: two exact conversions and a float32
    subtraction, exact)."""
    a = ring[rn, a0:a1]
    b = ring[ro, a0:a1]
    dst = du[: a1 - a0]
    for c in range(a1 - a0):
        dst[c] = _as(dst, a[c]) - _as(dst, b[c])


@njit(cache=True, fastmath={"contract"})
def _pass8(D, u, a, b, real, ct, st, p, W, m):
    """``a + i b += sum_{j<8} D[u + j] (ct + i st)[(p + j) % W]``: eight
    frames in one pass over the state, as a pairwise tree (one rounding of
    the state per eight frames)."""
    c0 = ct[p % W]
    c1 = ct[(p + 1) % W]
    c2 = ct[(p + 2) % W]
    c3 = ct[(p + 3) % W]
    c4 = ct[(p + 4) % W]
    c5 = ct[(p + 5) % W]
    c6 = ct[(p + 6) % W]
    c7 = ct[(p + 7) % W]
    d0 = D[u]
    d1 = D[u + 1]
    d2 = D[u + 2]
    d3 = D[u + 3]
    d4 = D[u + 4]
    d5 = D[u + 5]
    d6 = D[u + 6]
    d7 = D[u + 7]
    if real:
        for q in range(m):
            a[q] += ((d0[q] * c0 + d1[q] * c1) + (d2[q] * c2 + d3[q] * c3)) + \
                ((d4[q] * c4 + d5[q] * c5) + (d6[q] * c6 + d7[q] * c7))
        return
    s0 = st[p % W]
    s1 = st[(p + 1) % W]
    s2 = st[(p + 2) % W]
    s3 = st[(p + 3) % W]
    s4 = st[(p + 4) % W]
    s5 = st[(p + 5) % W]
    s6 = st[(p + 6) % W]
    s7 = st[(p + 7) % W]
    for q in range(m):  # real and imaginary parts in one pass: the samples loaded once
        e0 = d0[q]
        e1 = d1[q]
        e2 = d2[q]
        e3 = d3[q]
        e4 = d4[q]
        e5 = d5[q]
        e6 = d6[q]
        e7 = d7[q]
        a[q] += ((e0 * c0 + e1 * c1) + (e2 * c2 + e3 * c3)) + ((e4 * c4 + e5 * c5) + (e6 * c6 + e7 * c7))
        b[q] += ((e0 * s0 + e1 * s1) + (e2 * s2 + e3 * s3)) + ((e4 * s4 + e5 * s5) + (e6 * s6 + e7 * s7))


@njit(cache=True, fastmath={"contract"})
def _pass4(D, u, a, b, real, ct, st, p, W, m):
    """:func:`_pass8` for four frames."""
    c0 = ct[p % W]
    c1 = ct[(p + 1) % W]
    c2 = ct[(p + 2) % W]
    c3 = ct[(p + 3) % W]
    d0 = D[u]
    d1 = D[u + 1]
    d2 = D[u + 2]
    d3 = D[u + 3]
    if real:
        for q in range(m):
            a[q] += (d0[q] * c0 + d1[q] * c1) + (d2[q] * c2 + d3[q] * c3)
        return
    s0 = st[p % W]
    s1 = st[(p + 1) % W]
    s2 = st[(p + 2) % W]
    s3 = st[(p + 3) % W]
    for q in range(m):
        e0 = d0[q]
        e1 = d1[q]
        e2 = d2[q]
        e3 = d3[q]
        a[q] += (e0 * c0 + e1 * c1) + (e2 * c2 + e3 * c3)
        b[q] += (e0 * s0 + e1 * s1) + (e2 * s2 + e3 * s3)


@njit(cache=True, fastmath={"contract"})
def _pass2(D, u, a, b, real, ct, st, p, W, m):
    """:func:`_pass8` for two frames."""
    c0 = ct[p % W]
    c1 = ct[(p + 1) % W]
    d0 = D[u]
    d1 = D[u + 1]
    if real:
        for q in range(m):
            a[q] += d0[q] * c0 + d1[q] * c1
        return
    s0 = st[p % W]
    s1 = st[(p + 1) % W]
    for q in range(m):
        e0 = d0[q]
        e1 = d1[q]
        a[q] += e0 * c0 + e1 * c1
        b[q] += e0 * s0 + e1 * s1


@njit(cache=True, fastmath={"contract"})
def _pass1(D, u, a, b, real, ct, st, p, W, m):
    """:func:`_pass8` for one frame."""
    c0 = ct[p % W]
    d0 = D[u]
    if real:
        for q in range(m):
            a[q] += d0[q] * c0
        return
    s0 = st[p % W]
    for q in range(m):
        e0 = d0[q]
        a[q] += e0 * c0
        b[q] += e0 * s0


@njit(cache=True)
def _update(D, g, ar, ai, so, realbin, ctab, stab, t, W, m):
    """Add frames ``t .. t+g-1`` (their samples or differences in ``D[0 ..
    g-1]``, g <= 8) into the state of every bin: ``Y_k += D[u] w^(-k (t+u))``,
    in passes of 8, 4, 2 and 1 frames. The tile's state is ``ar[i, so : so + m]``
    (``ai`` likewise): the state arrays themselves (``so`` the tile's first
    sample) or a tile-sized copy (``so`` 0)."""
    nb = ar.shape[0]
    u = 0
    while u < g:
        left = g - u
        k = 8 if left >= 8 else (4 if left >= 4 else (2 if left >= 2 else 1))
        p = (t + u) % W
        for i in range(nb):
            if k == 8:
                _pass8(D, u, ar[i, so : so + m], ai[i, so : so + m], realbin[i], ctab[i], stab[i], p, W, m)
            elif k == 4:
                _pass4(D, u, ar[i, so : so + m], ai[i, so : so + m], realbin[i], ctab[i], stab[i], p, W, m)
            elif k == 2:
                _pass2(D, u, ar[i, so : so + m], ai[i, so : so + m], realbin[i], ctab[i], stab[i], p, W, m)
            else:
                _pass1(D, u, ar[i, so : so + m], ai[i, so : so + m], realbin[i], ctab[i], stab[i], p, W, m)
        u += k


@njit(cache=True, fastmath={"contract"})
def _emit_band(ob, a, b, c, s, a_off, r0, r1, c0, c1, row_len):
    """One band of one tile: ``(c - i s)(a - a_off + i b)`` into the float32 pairs ``ob``."""
    w_ = c1 - c0
    for r in range(r0, r1):
        dst = ob[2 * (r * row_len + c0) : 2 * (r * row_len + c1)]
        sa = a[(r - r0) * w_ : (r - r0 + 1) * w_]
        sb = b[(r - r0) * w_ : (r - r0 + 1) * w_]
        for cc in range(w_):
            yr = sa[cc] - a_off
            yi = sb[cc]
            dst[2 * cc] = c * yr + s * yi
            dst[2 * cc + 1] = c * yi - s * yr


@njit(cache=True, fastmath={"contract"})
def _emit_band_power(ob, a, b, a_off, r0, r1, c0, c1, row_len):
    """One band of one tile as power ``(a - a_off)^2 + b^2`` (no rotation: it is unitary)."""
    w_ = c1 - c0
    for r in range(r0, r1):
        dst = ob[r * row_len + c0 : r * row_len + c1]
        sa = a[(r - r0) * w_ : (r - r0 + 1) * w_]
        sb = b[(r - r0) * w_ : (r - r0 + 1) * w_]
        for cc in range(w_):
            yr = sa[cc] - a_off
            yi = sb[cc]
            dst[cc] = yr * yr + yi * yi


@njit(cache=True, fastmath={"contract"})
def _emit_plain(o, e, W, ar, ai, so, m, kbin, ctab, stab, combo_idx, outf, r0, r1, c0, c1, row_len, rotate, power,
                dcoff):
    """:func:`_emit` when every band is one rect bin (a rect taper): kept
    apart, the compiler vectorises it (twice as fast as inside the general
    function). Arithmetic in the state's type (``ctab[:, 0]`` is exactly 1
    and ``stab[:, 0]`` 0: phase 0 is no rotation)."""
    K = combo_idx.shape[0]
    ph = (e - W + 1) % W if rotate else 0
    off = np.empty(2, ar.dtype)  # the black level's DC in the state's type, and a zero
    off[0] = dcoff
    off[1] = 0.0
    for bnd in range(K):
        i = combo_idx[bnd, 0]
        a_off = off[0] if kbin[i] == 0 else off[1]
        if power:
            _emit_band_power(outf[o, bnd], ar[i, so : so + m], ai[i, so : so + m], a_off, r0, r1, c0, c1, row_len)
            continue
        _emit_band(outf[o, bnd], ar[i, so : so + m], ai[i, so : so + m], ctab[i, ph], stab[i, ph], a_off, r0, r1, c0, c1, row_len)


@njit(cache=True, fastmath={"contract"})
def _emit(o, e, W, ar, ai, so, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, outf, r0, r1, c0, c1,
          row_len, rotate, power, dcoff):
    """Write output ``o`` (window ending at frame ``e``) of one tile into
    ``outf`` (the complex64 output viewed as float32 pairs; with ``power``
    float32 |X|^2): rotate the state to window phase (``rotate``; else
    ``ar, ai`` already hold window-relative coefficients), combine rect bins
    into tapered bands (``plain`` bands are one rect bin as it is).
    ``xr, xi``: scratch of the state's shape and type."""
    nb = ar.shape[0]
    K = combo_idx.shape[0]
    J = combo_idx.shape[1]
    w_ = c1 - c0
    m = (r1 - r0) * w_
    if np.all(plain):
        _emit_plain(o, e, W, ar, ai, so, m, kbin, ctab, stab, combo_idx, outf, r0, r1, c0, c1, row_len, rotate, power,
                    dcoff)
        return
    ph = (e - W + 1) % W if rotate else 0
    off = np.empty(2, ar.dtype)
    off[0] = dcoff
    off[1] = 0.0
    rotated = False
    for bnd in range(K):
        ob = outf[o, bnd]
        if plain[bnd]:
            i = combo_idx[bnd, 0]
            a_off = off[0] if kbin[i] == 0 else off[1]
            if power:
                _emit_band_power(ob, ar[i, so : so + m], ai[i, so : so + m], a_off, r0, r1, c0, c1, row_len)
                continue
            _emit_band(ob, ar[i, so : so + m], ai[i, so : so + m], ctab[i, ph], stab[i, ph], a_off, r0, r1, c0, c1, row_len)
            continue
        if not rotated:
            for i in range(nb):
                a = ar[i, so : so + m]
                b = ai[i, so : so + m]
                u = xr[i]
                v = xi[i]
                c = ctab[i, ph]
                s = stab[i, ph]
                a_off = off[0] if kbin[i] == 0 else off[1]
                for q in range(m):
                    u[q] = c * (a[q] - a_off) + s * b[q]
                    v[q] = c * b[q] - s * (a[q] - a_off)
            rotated = True
        tr = np.empty(w_, ar.dtype)
        ti = np.empty(w_, ar.dtype)
        for r in range(r0, r1):
            off_ = (r - r0) * w_
            tr[:] = 0.0
            ti[:] = 0.0
            for j in range(J):
                idx = combo_idx[bnd, j]
                if idx < 0:
                    continue
                wt = combo_w[bnd, j]
                wi = -wt if combo_conj[bnd, j] else wt
                u = xr[idx, off_ : off_ + w_]
                v = xi[idx, off_ : off_ + w_]
                for cc in range(w_):
                    tr[cc] += wt * u[cc]
                    ti[cc] += wi * v[cc]
            if power:
                dst = ob[r * row_len + c0 : r * row_len + c1]
                for cc in range(w_):
                    dst[cc] = tr[cc] * tr[cc] + ti[cc] * ti[cc]
            else:
                dst = ob[2 * (r * row_len + c0) : 2 * (r * row_len + c1)]
                for cc in range(w_):
                    dst[2 * cc] = tr[cc]
                    dst[2 * cc + 1] = ti[cc]


@njit(cache=True)
def _zero_unless_zero(span):
    """Set ``span`` to zeros unless it holds zeros already: reading a reused
    output buffer needs no read for ownership and no write-back, and a static
    tile's bands stay zero from one output to the next (docs/FOURIER.md has
    what it gains). Any non-zero bit pattern (-0.0, NaN included) is rewritten."""
    nz = np.uint32(0)
    for c in range(span.shape[0]):
        nz |= span[c]
    if nz != 0:
        for c in range(span.shape[0]):
            span[c] = 0


@njit(cache=True, fastmath={"contract"})
def _emit_static(o, dc, i0, combo_idx, combo_w, dcoff, outf, r0, r1, c0, c1, row_len, power):
    """Output ``o`` of a static tile, whose only non-zero rect bin is the DC
    (index ``i0`` in the bins, -1 when not computed) with window sums ``dc``
    (float64, the tile's samples rows after rows): band ``b`` is the real
    ``sum_j combo_w[b, j] (dc - dcoff)`` over its entries on the DC bin (a
    taper's neighbouring bins are zero; conjugation leaves a real value as it
    is), or zero. ``outf`` as in :func:`_emit` (float32 pairs or power)."""
    K = combo_idx.shape[0]
    J = combo_idx.shape[1]
    w_ = c1 - c0
    per = 1 if power else 2
    for bnd in range(K):
        wdc = 0.0
        for j in range(J):
            if i0 >= 0 and combo_idx[bnd, j] == i0:
                wdc += combo_w[bnd, j]
        ob = outf[o, bnd]
        if wdc == 0.0:
            obu = ob.view(np.uint32)
            for r in range(r0, r1):
                _zero_unless_zero(obu[per * (r * row_len + c0) : per * (r * row_len + c1)])
            continue
        for r in range(r0, r1):
            dst = ob[per * (r * row_len + c0) : per * (r * row_len + c1)]
            src = dc[(r - r0) * w_ : (r - r0 + 1) * w_]
            for cc in range(w_):
                v = wdc * (src[cc] - dcoff)
                if power:
                    dst[cc] = v * v
                else:
                    dst[2 * cc] = v
                    dst[2 * cc + 1] = 0.0


def _differ(a, b):
    """Whether the samples ``a`` and ``b`` (1-D, one type) differ anywhere: 1 or 0 (inside kernels only)."""
    return int(np.any(a != b))


@overload(_differ)
def _differ_ov(a, b):
    if isinstance(a.dtype, types.Integer):
        def impl(a, b):  # OR of XORs in the samples' own width: fully vectorised, no per-lane count
            acc = a.dtype.type(0)
            for c in range(a.shape[0]):
                acc |= a[c] ^ b[c]
            return 1 if acc != 0 else 0
        return impl

    def impl_float(a, b):  # -0.0 equals 0.0 and NaN differs from itself, as numpy's != has it
        n = 0
        for c in range(a.shape[0]):
            n += a[c] != b[c]
        return 1 if n else 0
    return impl_float


@njit(cache=True)
def _moved(ring, row, rref, r0, r1, c0, c1, row_len, tau, zero_ref):
    """Samples of the tile in frame ``row`` that differ by more than ``tau``
    from frame ``rref`` (or from zero): an integer count, in the samples' own
    type when ``tau`` is 0 (the compiler vectorises it without fastmath)."""
    moved = 0
    for r in range(r0, r1):
        a = ring[row, r * row_len + c0 : r * row_len + c1]
        b = ring[rref, r * row_len + c0 : r * row_len + c1]
        if tau == 0.0 and zero_ref:
            for c in range(c1 - c0):
                moved += a[c] != 0
        elif tau == 0.0:
            moved += _differ(a, b)
        elif zero_ref:
            for c in range(c1 - c0):
                moved += abs(np.float64(a[c])) > tau
        else:
            for c in range(c1 - c0):
                moved += abs(np.float64(a[c]) - np.float64(b[c])) > tau
    return moved


@njit(cache=True)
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
                src = ring[row, r * row_len + c0 : r * row_len + c1]
                for c in range(w_):
                    v = np.float64(src[c])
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
            if _moved(ring, t % L, rref, r0, r1, c0, c1, row_len, tau, zero_ref):
                static = False
                break
    if not finite:
        fr = np.empty((nb, m))
        fi = np.empty((nb, m))
        gr = np.empty((nb, m))
        gi = np.empty((nb, m))
        # 2a. non-finite samples: every window straight from its samples in float64 (NaN stays in the windows
        # holding it)
        mode[tile] = 2
        for o in range(n_out):
            e = ends[o]
            for i in range(nb):
                for q in range(m):
                    fr[i, q] = 0.0
                    fi[i, q] = 0.0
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
                            fr[i, off + c] += v * np.float64(ctab[i, mm])
                            fi[i, off + c] += v * np.float64(stab[i, mm])
            _emit(o, e, W, fr, fi, 0, gr, gi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out, r0, r1, c0, c1,
                  row_len, False, power, dcoff)
        stale[tile] = True
        return
    if static:
        # 2b. static tile: every rect bin but DC is zero; the DC is a running window sum in float64 (exact for
        # integer samples; for float ones re-summed from the window at every chunk). Only the DC is written;
        # the zero bands are written only where the output does not hold zeros already (a reused buffer).
        mode[tile] = 1
        i0 = -1
        for i in range(nb):
            if kbin[i] == 0:
                i0 = i
        dc = np.zeros(m)
        if i0 < 0:  # no DC requested: every output of this tile is zero
            for o in range(n_out):
                _emit_static(o, dc, i0, combo_idx, combo_w, dcoff, out, r0, r1, c0, c1, row_len, power)
            stale[tile] = True
            return
        if tau == 0.0 and not zero_ref:
            # nothing changes: every window's DC is W times the samples
            _load_rows(ring, ta % L, r0, r1, c0, c1, row_len, dc)
            for q in range(m):
                dc[q] *= W
            for o in range(n_out):
                _emit_static(o, dc, i0, combo_idx, combo_w, dcoff, out, r0, r1, c0, c1, row_len, power)
            stale[tile] = True
            return
        du = np.empty(m)
        for t in range(max(t0 - W, 0), t0):  # the window before the chunk
            _load_rows(ring, t % L, r0, r1, c0, c1, row_len, du)
            for q in range(m):
                dc[q] += du[q]
        oi = 0
        for j in range(n):
            t = t0 + j
            if t >= W:
                _diff_rows(ring, t % L, (t - W) % L, r0, r1, c0, c1, row_len, du)
            else:
                _load_rows(ring, t % L, r0, r1, c0, c1, row_len, du)
            for q in range(m):
                dc[q] += du[q]
            while oi < n_out and ends[oi] == t:
                _emit_static(oi, dc, i0, combo_idx, combo_w, dcoff, out, r0, r1, c0, c1, row_len, power)
                oi += 1
        stale[tile] = True
        return
    # 2c. active tile: the sliding update, in the state's type (float32 or float64). A tile of whole rows is
    #     contiguous in the state arrays and is updated there (no copy in and out per chunk); others on a copy.
    mode[tile] = 0
    inplace = c0 == 0 and c1 == row_len
    if inplace:
        ar = re
        ai = im
        so = r0 * row_len
    else:
        ar = np.empty((nb, m), re.dtype)
        ai = np.empty((nb, m), re.dtype)
        so = 0
    D = np.empty((8, m), re.dtype)
    if stale[tile]:
        # exact re-anchoring: the window before the chunk summed afresh, by the same grouped update from zero
        for i in range(nb):
            sa = ar[i, so : so + m]
            sb = ai[i, so : so + m]
            for q in range(m):
                sa[q] = 0.0
                sb[q] = 0.0
        t = max(t0 - W, 0)
        while t < t0:
            g = min(8, t0 - t)
            for u in range(g):
                _load_rows(ring, (t + u) % L, r0, r1, c0, c1, row_len, D[u])
            _update(D, g, ar, ai, so, realbin, ctab, stab, t, W, m)
            t += g
        stale[tile] = False
    elif not inplace:
        for i in range(nb):
            for r in range(r0, r1):
                a = re[i, r * row_len + c0 : r * row_len + c1]
                b = im[i, r * row_len + c0 : r * row_len + c1]
                da = ar[i, (r - r0) * w_ : (r - r0 + 1) * w_]
                db = ai[i, (r - r0) * w_ : (r - r0 + 1) * w_]
                for c in range(w_):
                    da[c] = a[c]
                    db[c] = b[c]
    xr = np.empty((nb, m), re.dtype) if not np.all(plain) else ar
    xi = np.empty((nb, m), re.dtype) if not np.all(plain) else ai
    oi = 0
    while oi < n_out and ends[oi] < t0:
        oi += 1
    j = 0
    while j < n:
        t = t0 + j
        g = min(8, n - j)
        if oi < n_out:
            g = min(g, ends[oi] - t + 1)
        for u in range(g):
            tt = t + u
            if tt >= W and inplace:
                _diff_span(ring, tt % L, (tt - W) % L, so, so + m, D[u])
            elif tt >= W:
                _diff_rows(ring, tt % L, (tt - W) % L, r0, r1, c0, c1, row_len, D[u])
            else:
                _load_rows(ring, tt % L, r0, r1, c0, c1, row_len, D[u])
        _update(D, g, ar, ai, so, realbin, ctab, stab, t, W, m)
        j += g
        if oi < n_out and ends[oi] == t + g - 1:
            _emit(oi, ends[oi], W, ar, ai, so, xr, xi, kbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, out,
                  r0, r1, c0, c1, row_len, True, power, dcoff)
            oi += 1
    if inplace:
        return
    for i in range(nb):
        for r in range(r0, r1):
            a = re[i, r * row_len + c0 : r * row_len + c1]
            b = im[i, r * row_len + c0 : r * row_len + c1]
            sa = ar[i, (r - r0) * w_ : (r - r0 + 1) * w_]
            sb = ai[i, (r - r0) * w_ : (r - r0 + 1) * w_]
            for c in range(w_):
                a[c] = sa[c]
                b[c] = sb[c]


@njit(cache=True)
def _ntiles(ring, th, tw, row_len):
    """Tiles of ``th`` rows x ``tw`` samples over a frame of ``ring.shape[1] // row_len`` rows."""
    rows = ring.shape[1] // row_len
    return ((rows + th - 1) // th) * ((row_len + tw - 1) // tw)


@njit(cache=True)
def _tile_at(tile, ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im,
             stale, tau, check_finite, th, tw, row_len, dcoff, out, mode):
    """Tile number ``tile`` (row-major) of :func:`sdft_chunk`: its bounds, then :func:`_tile`."""
    npix = ring.shape[1]
    rows = npix // row_len
    ntx = (row_len + tw - 1) // tw
    ty = tile // ntx
    tx = tile - ty * ntx
    r0 = ty * th
    c0 = tx * tw
    _tile(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im, stale,
          tile, tau, check_finite, r0, min(r0 + th, rows), c0, min(c0 + tw, row_len), row_len, dcoff, out, mode,
          out.shape[2] == npix)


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
    ctab, stab : ndarray (nb, W), the state's type
        ``cos(2 pi k m / W)`` and ``-sin(2 pi k m / W)``: ``w^(-k m) = ctab + i stab``.
    combo_idx, combo_conj, combo_w : ndarray (K, J)
        Output band ``b`` is ``sum_j combo_w[b, j] * X[combo_idx[b, j]]``,
        conjugated where ``combo_conj``; ``idx < 0`` pads (tapers, Sec. "Tapers").
    plain : ndarray (K,) bool
        Bands that are one rect bin as it is (every band of a rect taper).
    ends : ndarray (n_out,) int64
        Absolute last frames of the windows to output, ascending, in ``[t0, t0+n)``.
    re, im : ndarray (nb, npix) float32 or float64
        The state ``Y_k(t0 - 1)``, updated in place to ``Y_k(t0 + n - 1)``;
        its type is the type of the sliding arithmetic.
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
    for tile in prange(_ntiles(ring, th, tw, row_len)):
        _tile_at(tile, ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im,
                 stale, tau, check_finite, th, tw, row_len, dcoff, out, mode)


@njit(cache=True)
def sdft_chunk_serial(ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re,
                      im, stale, tau, check_finite, th, tw, row_len, dcoff, out, mode):
    """:func:`sdft_chunk` on one thread (small work: a parallel launch costs
    more than it saves)."""
    for tile in range(_ntiles(ring, th, tw, row_len)):
        _tile_at(tile, ring, t0, n, W, kbin, realbin, ctab, stab, combo_idx, combo_conj, combo_w, plain, ends, re, im,
                 stale, tau, check_finite, th, tw, row_len, dcoff, out, mode)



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
