"""Numba kernels of the pre-filter (imported lazily: numba loads only when a
stream is filtered, never for ``--help``).

Each kernel has a plain numpy reference in :mod:`tvtools.prefilter.reference`
with the same name, which the tests compare it against.

Layout: frames are flattened to ``(H, Wc)`` sample rows (``Wc = W *
channels``) and a frame to one vector of ``H * Wc`` samples; the ring of
input frames is ``(slots, H * Wc)``. Work is split into tiles of ``th`` rows
by ``tw`` samples (``tw >= Wc``: full-width bands, one contiguous segment);
tiles run in parallel (``prange``). Inside a tile the work goes in chunks of
``_CHUNK`` samples: for each chunk the taps are the outer loop, four taps per
accumulator update, so each pass streams four input segments past one 8 KiB
accumulator that stays in L1, and the chunk is rounded and stored as soon as
its last tap is in (no second pass over a frame-sized accumulator). Inner
loops index slices with the loop variable itself (no ``a[off + i]``, which
Numba's negative-index wraparound would turn into gathers/scatters). The
accumulation order is fixed; the only ``fastmath`` flag is ``contract`` (FMA,
one rounding fewer), so the float32 error bound in ``docs/PREFILTER.md`` holds.
"""

from __future__ import annotations

import numpy as np

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import njit, prange  # noqa: E402

_CHUNK = 2048  # samples per accumulator chunk: 8 KiB of float32 that stays in L1 while every tap streams past


@njit(cache=True, nogil=True, fastmath={"contract"})
def _segment_sum(ring, slots, w, off, n, ac):
    """ac[0:n] = sum_k w[k] * x_k[off:off+n]: taps in groups of four, the first group
    initialising the accumulator (no zeroing pass), a remainder of 1-3 taps handled one by one.
    ``contract`` only lets each multiply fuse with the add after it (FMA: one rounding fewer, so the
    float32 bound of docs/PREFILTER.md still holds; the test of the bound covers it)."""
    nt = slots.shape[0]
    k = 0
    if nt >= 4:
        a0 = ring[slots[0], off:off + n]
        a1 = ring[slots[1], off:off + n]
        a2 = ring[slots[2], off:off + n]
        a3 = ring[slots[3], off:off + n]
        w0, w1, w2, w3 = w[0], w[1], w[2], w[3]
        for i in range(n):
            ac[i] = (w0 * a0[i] + w1 * a1[i]) + (w2 * a2[i] + w3 * a3[i])
        k = 4
    else:
        for i in range(n):
            ac[i] = 0.0
    while k + 4 <= nt:
        a0 = ring[slots[k], off:off + n]
        a1 = ring[slots[k + 1], off:off + n]
        a2 = ring[slots[k + 2], off:off + n]
        a3 = ring[slots[k + 3], off:off + n]
        w0, w1, w2, w3 = w[k], w[k + 1], w[k + 2], w[k + 3]
        for i in range(n):
            ac[i] += (w0 * a0[i] + w1 * a1[i]) + (w2 * a2[i] + w3 * a3[i])
        k += 4
    while k < nt:
        a0 = ring[slots[k], off:off + n]
        w0 = w[k]
        for i in range(n):
            ac[i] += w0 * a0[i]
        k += 1


@njit(cache=True, nogil=True, fastmath={"contract"})
def _segment_sum_lut(ring, slots, w, off, n, ac, lut):
    """ac[0:n] = sum_k w[k] * lut[x_k[off:off+n]] (integer samples decoded to linear light)."""
    for i in range(n):
        ac[i] = 0.0
    nt = slots.shape[0]
    k = 0
    while k + 4 <= nt:
        a0 = ring[slots[k], off:off + n]
        a1 = ring[slots[k + 1], off:off + n]
        a2 = ring[slots[k + 2], off:off + n]
        a3 = ring[slots[k + 3], off:off + n]
        w0, w1, w2, w3 = w[k], w[k + 1], w[k + 2], w[k + 3]
        for i in range(n):
            ac[i] += (w0 * lut[a0[i]] + w1 * lut[a1[i]]) + (w2 * lut[a2[i]] + w3 * lut[a3[i]])
        k += 4
    while k < nt:
        a0 = ring[slots[k], off:off + n]
        w0 = w[k]
        for i in range(n):
            ac[i] += w0 * lut[a0[i]]
        k += 1


@njit(cache=True, nogil=True)
def _store(ac, o, n, quantise, top):
    """o[0:n] = ac[0:n], rounded half up and clipped to 0..top when quantising; returns the clipped count.
    Rounding stays in the accumulator's type (``np.floor``: ``math.floor`` would go through int64)."""
    clipped = 0
    if quantise:
        half = np.float32(0.5)
        zero = np.float32(0.0)
        for i in range(n):
            v = np.floor(ac[i] + half)
            lo = v < zero
            hi = v > top
            clipped += lo + hi
            o[i] = min(max(v, zero), top)
    else:
        for i in range(n):
            o[i] = ac[i]
    return clipped


@njit(cache=True, nogil=True)
def _segment_plain(ring, slots, w, off, n, o, ac, lut, quantise, top):
    """o[0:n] = the output samples [off, off + n), computed _CHUNK samples at a time in ``ac`` (the
    accumulator stays in L1 across all taps, then goes straight to the store); returns the clipped count."""
    clipped = 0
    for c0 in range(0, n, _CHUNK):
        m = min(_CHUNK, n - c0)
        _segment_sum(ring, slots, w, off + c0, m, ac)
        clipped += _store(ac, o[c0:c0 + m], m, quantise, top)
    return clipped


@njit(cache=True, nogil=True)
def _segment_lut(ring, slots, w, off, n, o, ac, lut, quantise, top):
    """:func:`_segment_plain` through a LUT."""
    clipped = 0
    for c0 in range(0, n, _CHUNK):
        m = min(_CHUNK, n - c0)
        _segment_sum_lut(ring, slots, w, off + c0, m, ac, lut)
        clipped += _store(ac, o[c0:c0 + m], m, quantise, top)
    return clipped


@njit(cache=True, nogil=True)
def _tile_span(t, N, wc, th, tw):
    """Tile ``t`` (row-major) of ``th`` rows x ``tw`` samples over frames of ``N`` samples in rows of ``wc``:
    (r0, c0, segs, n), its first row and sample and its ``segs`` contiguous segments of ``n`` samples, the
    r-th at ``(r0 + r) * wc + c0`` (a full-width band, ``tw >= wc``, is one segment)."""
    H = N // wc
    ntc = (wc + tw - 1) // tw
    tr = t // ntc
    r0 = tr * th
    c0 = (t - tr * ntc) * tw
    r1 = min(H, r0 + th)
    if tw >= wc:
        return r0, c0, 1, (r1 - r0) * wc
    return r0, c0, r1 - r0, min(wc, c0 + tw) - c0


@njit(cache=True, nogil=True)
def _gather_tile(t, ring, slots, w, out, acc, wc, th, tw, dyn, prev, lut, quantise, top):
    """Tile ``t`` of :func:`gather` (its own scratch in ``acc``: tiles never overlap); returns the number of
    clipped samples. ``lut`` None: samples as they are (Numba compiles that variant without the LUT branch,
    which would not type for float samples); else integer samples decoded through it."""
    r0, c0, segs, seglen = _tile_span(t, out.shape[0], wc, th, tw)
    first = r0 * wc + c0
    ac = acc[first:first + min(_CHUNK, seglen)]
    n = 0
    for s in range(segs):
        off = (r0 + s) * wc + c0
        o = out[off:off + seglen]
        if not dyn[t]:
            p = prev[off:off + seglen]
            for i in range(seglen):
                o[i] = p[i]
        elif lut is None:
            n += _segment_plain(ring, slots, w, off, seglen, o, ac, lut, quantise, top)
        else:
            n += _segment_lut(ring, slots, w, off, seglen, o, ac, lut, quantise, top)
    return n


@njit(cache=True, nogil=True, parallel=True)
def _gather_plain(ring, slots, w, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """:func:`gather` without a LUT (``top`` in the accumulator's type)."""
    ntiles = ((out.shape[0] // wc + th - 1) // th) * ((wc + tw - 1) // tw)
    for t in prange(ntiles):
        clipped[t] = _gather_tile(t, ring, slots, w, out, acc, wc, th, tw, dyn, prev, None, quantise, top)


@njit(cache=True, nogil=True, parallel=True)
def _gather_lut(ring, slots, w, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """:func:`gather` through a LUT."""
    ntiles = ((out.shape[0] // wc + th - 1) // th) * ((wc + tw - 1) // tw)
    for t in prange(ntiles):
        clipped[t] = _gather_tile(t, ring, slots, w, out, acc, wc, th, tw, dyn, prev, lut, quantise, top)


def gather(ring, slots, w, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """One output frame: ``out = sum_k w[k] * ring[slots[k]]`` per sample.

    ring (S, N) input samples; slots (K,) int64 ring rows of the taps; w (K,)
    their normalised weights (float32 or float64: the accumulator type);
    out (N,) the output (uint8/uint16/float32); acc (N,) scratch of w's type;
    wc samples per row; th x tw the tile; dyn (tiles,) bool: compute the tile
    (else copy it from ``prev``, the previous output); clipped (tiles,) int64
    receives each tile's count of clipped samples; lut: code -> linear value
    (empty: none); quantise: round half up and clip to [0, top].
    Reference: :func:`tvtools.prefilter.reference.gather`.
    """
    f = _gather_plain if lut.shape[0] == 0 else _gather_lut
    f(ring, slots, w, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, acc.dtype.type(top))


@njit(cache=True, nogil=True, fastmath=True)
def _row_maxdiff(a, b, n):
    """max_i |a[i] - b[i]| of float samples (fastmath only lets the max reduction vectorise: it is exact)."""
    m = np.float32(0.0)
    for i in range(n):
        d = abs(np.float32(a[i]) - np.float32(b[i]))
        m = max(m, d)
    return m


@njit(cache=True, nogil=True)
def _row_maxdiff_int(a, b, n):
    """max_i |a[i] - b[i]| of integer samples, exactly, in int32 (vectorises without fastmath)."""
    m = 0
    for i in range(n):
        d = abs(np.int32(a[i]) - np.int32(b[i]))
        if d > m:
            m = d
    return m


@njit(cache=True, nogil=True)
def _detect_float(frame, ref, wc, th, tw, tol, last_change, seq):
    """:func:`detect_static` for float samples."""
    N = frame.shape[0]
    ntiles = ((N // wc + th - 1) // th) * ((wc + tw - 1) // tw)
    for t in range(ntiles):
        r0, c0, segs, n = _tile_span(t, N, wc, th, tw)
        changed = False
        for r in range(segs):
            off = (r0 + r) * wc + c0
            if _row_maxdiff(frame[off:off + n], ref[off:off + n], n) > tol:
                changed = True
                break
        if changed:
            for r in range(segs):
                off = (r0 + r) * wc + c0
                a = frame[off:off + n]
                b = ref[off:off + n]
                for i in range(n):
                    b[i] = a[i]
            last_change[t] = seq


@njit(cache=True, nogil=True)
def _detect_int(frame, ref, wc, th, tw, tol, last_change, seq):
    """:func:`detect_static` for integer samples."""
    N = frame.shape[0]
    ntiles = ((N // wc + th - 1) // th) * ((wc + tw - 1) // tw)
    for t in range(ntiles):
        r0, c0, segs, n = _tile_span(t, N, wc, th, tw)
        changed = False
        for r in range(segs):
            off = (r0 + r) * wc + c0
            if _row_maxdiff_int(frame[off:off + n], ref[off:off + n], n) > tol:
                changed = True
                break
        if changed:
            for r in range(segs):
                off = (r0 + r) * wc + c0
                a = frame[off:off + n]
                b = ref[off:off + n]
                for i in range(n):
                    b[i] = a[i]
            last_change[t] = seq


def detect_static(frame, ref, wc, th, tw, tol, last_change, seq):
    """Static-tile bookkeeping for one new input frame (flattened like the
    ring): a tile whose samples all lie within ``tol`` of the reference copy
    ``ref`` stays static; otherwise the tile is copied into ``ref`` and
    ``last_change[tile] = seq``. Serial: it runs once per input frame, and a
    parallel launch per frame costs more than it saves on two busy cores.
    Reference: :func:`reference.detect_static`."""
    f = _detect_float if frame.dtype.kind == "f" else _detect_int
    f(frame, ref, wc, th, tw, tol, last_change, seq)


@njit(cache=True, nogil=True)
def _mirror(i, n):
    if i < 0:
        return -i
    if i >= n:
        return 2 * n - 2 - i
    return i


@njit(cache=True, nogil=True, parallel=True)
def demosaic(raw, colour, out):
    """Bilinear demosaic of a Bayer frame (H, W) float32 into out (H, W, 3):
    measured samples kept, each missing one the normalised 3x3 convolution of
    its same-colour neighbours (G: cross, R/B: box with weights 1-2-1),
    mirror boundaries. ``colour`` (2, 2) int: the channel (0 R, 1 G, 2 B) at
    each site of the top-left cell. Reference: ``tvtools.frames.ops.demosaic_bilinear``."""
    H, W = raw.shape
    kg = np.array([[0.0, 1.0, 0.0], [1.0, 4.0, 1.0], [0.0, 1.0, 0.0]])
    krb = np.array([[1.0, 2.0, 1.0], [2.0, 4.0, 2.0], [1.0, 2.0, 1.0]])
    for r in prange(H):
        for c in range(W):
            here = colour[r & 1, c & 1]
            for ch in range(3):
                if ch == here:
                    out[r, c, ch] = raw[r, c]
                    continue
                k = kg if ch == 1 else krb
                num = 0.0
                den = 0.0
                for dr in range(-1, 2):
                    rr = _mirror(r + dr, H)
                    for dc in range(-1, 2):
                        cc = _mirror(c + dc, W)
                        if colour[rr & 1, cc & 1] == ch:
                            kv = k[dr + 1, dc + 1]
                            num += kv * raw[rr, cc]
                            den += kv
                out[r, c, ch] = num / den


# -- several outputs at once ------------------------------------------------------------------------------------
# A 500 -> 60 Hz Mitchell output reads 33 input frames and each input frame is read again by the next three
# outputs, each read converting its samples to float once more. Computing K consecutive outputs in one pass reads
# every frame of their union once per chunk, converts it once, and multiplies it into each output it belongs to:
# frames go in groups of four (their samples held in registers), outputs in blocks of four accumulators (in L1),
# so one conversion feeds up to four FMAs and one accumulator update takes four frames.

_BCHUNK = 4096  # samples per chunk: K <= 4 accumulators of 16 KiB (L2) while each frame group streams past


@njit(cache=True, nogil=True, fastmath={"contract"})
def _block4(a0, a1, a2, a3, w, q, n, c0, c1, c2, c3):
    """c{j}[0:n] += sum_f w[f, q + j] * a_f[0:n] for four frames f and the four outputs q..q+3."""
    w00, w01, w02, w03 = w[0, q], w[0, q + 1], w[0, q + 2], w[0, q + 3]
    w10, w11, w12, w13 = w[1, q], w[1, q + 1], w[1, q + 2], w[1, q + 3]
    w20, w21, w22, w23 = w[2, q], w[2, q + 1], w[2, q + 2], w[2, q + 3]
    w30, w31, w32, w33 = w[3, q], w[3, q + 1], w[3, q + 2], w[3, q + 3]
    t = c0.dtype.type
    for i in range(n):
        x0, x1, x2, x3 = t(a0[i]), t(a1[i]), t(a2[i]), t(a3[i])
        c0[i] += (w00 * x0 + w10 * x1) + (w20 * x2 + w30 * x3)
        c1[i] += (w01 * x0 + w11 * x1) + (w21 * x2 + w31 * x3)
        c2[i] += (w02 * x0 + w12 * x1) + (w22 * x2 + w32 * x3)
        c3[i] += (w03 * x0 + w13 * x1) + (w23 * x2 + w33 * x3)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _block2(a0, a1, a2, a3, w, q, n, c0, c1):
    """:func:`_block4` for the two outputs q, q+1."""
    w00, w01 = w[0, q], w[0, q + 1]
    w10, w11 = w[1, q], w[1, q + 1]
    w20, w21 = w[2, q], w[2, q + 1]
    w30, w31 = w[3, q], w[3, q + 1]
    t = c0.dtype.type
    for i in range(n):
        x0, x1, x2, x3 = t(a0[i]), t(a1[i]), t(a2[i]), t(a3[i])
        c0[i] += (w00 * x0 + w10 * x1) + (w20 * x2 + w30 * x3)
        c1[i] += (w01 * x0 + w11 * x1) + (w21 * x2 + w31 * x3)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _block1(a0, a1, a2, a3, w, q, n, c0):
    """:func:`_block4` for the one output q."""
    w00, w10, w20, w30 = w[0, q], w[1, q], w[2, q], w[3, q]
    t = c0.dtype.type
    for i in range(n):
        c0[i] += (w00 * t(a0[i]) + w10 * t(a1[i])) + (w20 * t(a2[i]) + w30 * t(a3[i]))


@njit(cache=True, nogil=True, parallel=True)
def _gather_batch(ring, gslots, gw, glo, ghi, outs, scratch, wc, th, clipped, quantise, top):
    """:func:`gather_batch` on its plan (full-width bands of ``th`` rows, in parallel)."""
    K = outs.shape[0]
    N = outs.shape[1]
    H = N // wc
    G = gslots.shape[0]
    for t in prange((H + th - 1) // th):
        r0 = t * th
        seglen = (min(H, r0 + th) - r0) * wc
        acc = scratch[t]  # this band's own accumulators
        n_clip = 0
        for cs in range(0, seglen, _BCHUNK):
            m = min(_BCHUNK, seglen - cs)
            off = r0 * wc + cs
            for j in range(K):
                a = acc[j]
                for i in range(m):
                    a[i] = 0.0
            for g in range(G):
                a0 = ring[gslots[g, 0], off:off + m]
                a1 = ring[gslots[g, 1], off:off + m]
                a2 = ring[gslots[g, 2], off:off + m]
                a3 = ring[gslots[g, 3], off:off + m]
                w = gw[g]
                q = glo[g]
                left = ghi[g] - q + 1
                while left >= 4:
                    _block4(a0, a1, a2, a3, w, q, m, acc[q, :m], acc[q + 1, :m], acc[q + 2, :m], acc[q + 3, :m])
                    q += 4
                    left -= 4
                if left >= 2:
                    _block2(a0, a1, a2, a3, w, q, m, acc[q, :m], acc[q + 1, :m])
                    q += 2
                    left -= 2
                if left == 1:
                    _block1(a0, a1, a2, a3, w, q, m, acc[q, :m])
            for j in range(K):
                n_clip += _store(acc[j, :m], outs[j, off:off + m], m, quantise, top)
        clipped[t] = n_clip


def batch_plan(slots: list[np.ndarray], w: list[np.ndarray], dtype) -> tuple[np.ndarray, ...]:
    """The union of K outputs' taps as groups of four frames: ``gslots`` (G, 4) ring rows (in time order, the
    last group padded with zero-weight repeats), ``gw`` (G, 4, K + 3) each frame's weight in each output (three
    columns of zero padding so a block of four may start at any output), ``glo``/``ghi`` (G,) the first and last
    output a group's frames belong to. Each output's taps are a time-ordered run, and K consecutive outputs'
    runs overlap in order, so first appearance is time order."""
    K = len(slots)
    col: dict[int, int] = {}
    order: list[int] = []
    for s in slots:
        for x in s.tolist():
            if x not in col:
                col[x] = len(order)
                order.append(x)
    F = len(order)
    G = (F + 3) // 4
    W = np.zeros((4 * G, K + 3), dtype)
    for j, (s, wj) in enumerate(zip(slots, w, strict=True)):
        W[[col[x] for x in s.tolist()], j] = wj
    gslots = np.array(order + [order[0]] * (4 * G - F), np.int64).reshape(G, 4)
    gw = W.reshape(G, 4, K + 3)
    touched = gw.any(axis=1)  # (G, K + 3)
    glo = touched.argmax(axis=1).astype(np.int64)
    ghi = (K + 2 - touched[:, ::-1].argmax(axis=1)).astype(np.int64)
    return gslots, np.ascontiguousarray(gw), glo, ghi


def gather_batch(ring, slots, w, outs, scratch, wc, th, clipped, quantise, top):
    """K <= 4 output frames in one pass: ``outs[j] = sum_k w[j][k] * ring[slots[j][k]]`` per sample.

    ring (S, N) input samples; slots / w: per output, its taps' ring rows (int64, time order) and normalised
    weights (float32 or float64: the accumulator type); outs (K, N) the outputs (uint8/uint16/float32);
    scratch (bands, >= K, _BCHUNK) accumulators of w's type; wc samples per row; th rows per band (the bands run
    in parallel); clipped (bands,) int64 receives each band's count of clipped samples over all K outputs;
    quantise: round half up and clip to [0, top]. No LUT and no static tiles (those streams go through
    :func:`gather`). Each output's float32 error bound is :func:`gather`'s (docs/PREFILTER.md): a term passes two
    additions inside its group of four and one accumulator addition per later group, and an output's n taps
    span at most ceil(n/4) + 1 groups. Reference: :func:`tvtools.prefilter.reference.gather_batch`.
    """
    dtype = scratch.dtype
    gslots, gw, glo, ghi = batch_plan(slots, [np.asarray(x, dtype) for x in w], dtype)
    _gather_batch(ring, gslots, gw, glo, ghi, outs, scratch, wc, th, clipped, quantise, dtype.type(top))
