"""Numba kernels of the pre-filter (imported lazily: numba loads only when a
stream is filtered, never for ``--help``).

Each kernel has a plain numpy reference in :mod:`tvtools.prefilter.reference`
with the same name, which the tests compare it against.

Layout: frames are flattened to ``(H, Wc)`` sample rows (``Wc = W *
channels``) and a frame to one vector of ``H * Wc`` samples; the ring of
input frames is ``(slots, H * Wc)``. Work is split into tiles of ``th`` rows
by ``tw`` samples (``tw >= Wc``: full-width bands, one contiguous segment);
tiles run in parallel (``prange``). Inside a tile the work goes in chunks of
``_BCHUNK`` samples: for each chunk the input frames are the outer loop, eight
at a time (a *group*: frames 8g..8g+7 of the stream, fixed by their sequence
numbers), each group's samples converted once and multiplied into every
output being computed that it belongs to, so one accumulator load and store
takes eight frames; the chunk is rounded and stored as soon as its last group
is in (no second pass over a frame-sized accumulator). Inner loops index
slices with the loop variable itself (no ``a[off + i]``, which Numba's
negative-index wraparound would turn into gathers/scatters). The accumulation
order is fixed and the same for an output computed alone (:func:`gather`) or
with others (:func:`gather_batch`); the only ``fastmath`` flag of the sums is
``contract`` (FMA, one rounding fewer), so the float32 error bound in
``docs/PREFILTER.md`` holds.
"""

from __future__ import annotations

import numpy as np

from tvtools.openmp import quiet_spin

quiet_spin()  # before numba starts its OpenMP threads (tvtools/openmp.py)

from numba import njit, prange  # noqa: E402

# -- groups of eight frames -------------------------------------------------------------------------------------
# A 500 -> 60 Hz Mitchell output reads 33 input frames and each input frame is read again by the next three
# outputs, each read converting its samples to float once more. Computing K consecutive outputs in one pass reads
# every frame of their union once per chunk, converts it once, and multiplies it into each output it belongs to:
# frames go in groups of eight (their samples held in registers), outputs in blocks of up to five accumulators
# (a group of eight frames, about one output period at 500 -> 60 Hz, belongs to four or five outputs), so one
# conversion feeds up to five FMAs and one accumulator load and store takes eight frames. Measured against
# groups of four frames with blocks of up to four outputs (pairs summed as before), same run, 8 outputs per
# batch, 1 MPixel uint8: 1.16-1.18x the throughput, on one thread and on two; blocks of at most four outputs
# (a five-output group as four plus one) gave only 1.06-1.09x.
#
# The groups are fixed by the frames' sequence numbers (frames 8g..8g+7 of the stream form group g, whichever
# outputs are computed together), a frame outside an output weighs exactly 0 in it, and every group's sum is
# the same chain of FMAs: so an output's value is bit for bit the same alone and in any batch, and a run does
# not depend on how the worker's timing happened to batch its outputs (for finite samples: 0 * x = 0).

_BCHUNK = 8192  # samples per chunk: K <= 8 accumulators of 32 KiB (L2) while each frame group streams past
_GROUP = 8  # frames per group (registers: 8 samples + up to 5 accumulators; the 40 weights come from memory)


@njit(cache=True, nogil=True, inline="always")
def _col8(w, j):
    """The eight frames' weights in output column j of a group's (8, K) weight block."""
    return (w[0, j], w[1, j], w[2, j], w[3, j], w[4, j], w[5, j], w[6, j], w[7, j])


@njit(cache=True, nogil=True, inline="always")
def _segments8(ring, s, off, m):
    """The segments [off, off + m) of a group's eight ring rows ``s``."""
    return (ring[s[0], off:off + m], ring[s[1], off:off + m], ring[s[2], off:off + m], ring[s[3], off:off + m],
            ring[s[4], off:off + m], ring[s[5], off:off + m], ring[s[6], off:off + m], ring[s[7], off:off + m])


@njit(cache=True, nogil=True, inline="always")
def _x8(a, i, t):
    """Sample i of the group's eight frame segments, converted to the accumulator type t."""
    return (t(a[0][i]), t(a[1][i]), t(a[2][i]), t(a[3][i]), t(a[4][i]), t(a[5][i]), t(a[6][i]), t(a[7][i]))


@njit(cache=True, nogil=True, fastmath={"contract"}, inline="always")
def _dot8(v, x, zero):
    """sum_f v[f] * x[f] as a chain in frame order from ``zero`` (+0.0), so that with FMA every step is
    fma(v[f], x[f], s) and no choice is left of which product to fuse (the same code alone or in a batch; +0.0
    + p cannot fold to p without ``nsz``, so the zero stays): each term passes at most eight roundings."""
    return (((((((zero + v[0] * x[0]) + v[1] * x[1]) + v[2] * x[2]) + v[3] * x[3]) + v[4] * x[4])
             + v[5] * x[5]) + v[6] * x[6]) + v[7] * x[7]


# One function per block size, written out: each keeps its accumulators' weights in locals hoisted out of the
# sample loop (indexing w[f, q + j] inside the loop instead measured 3.6x slower: the loop did not vectorise),
# and Numba has no way to unroll a loop over a variable number of accumulators.
@njit(cache=True, nogil=True, fastmath={"contract"})
def _group5(a, w, q, n, c0, c1, c2, c3, c4):
    """c{j}[0:n] += sum_f w[f, q + j] * a[f][0:n] over the group's eight frames f, for outputs q..q+4."""
    v0, v1, v2, v3, v4 = _col8(w, q), _col8(w, q + 1), _col8(w, q + 2), _col8(w, q + 3), _col8(w, q + 4)
    t = c0.dtype.type
    z = t(0.0)
    for i in range(n):
        x = _x8(a, i, t)
        c0[i] += _dot8(v0, x, z)
        c1[i] += _dot8(v1, x, z)
        c2[i] += _dot8(v2, x, z)
        c3[i] += _dot8(v3, x, z)
        c4[i] += _dot8(v4, x, z)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _group4(a, w, q, n, c0, c1, c2, c3):
    """:func:`_group5` for the four outputs q..q+3."""
    v0, v1, v2, v3 = _col8(w, q), _col8(w, q + 1), _col8(w, q + 2), _col8(w, q + 3)
    t = c0.dtype.type
    z = t(0.0)
    for i in range(n):
        x = _x8(a, i, t)
        c0[i] += _dot8(v0, x, z)
        c1[i] += _dot8(v1, x, z)
        c2[i] += _dot8(v2, x, z)
        c3[i] += _dot8(v3, x, z)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _group3(a, w, q, n, c0, c1, c2):
    """:func:`_group5` for the three outputs q..q+2."""
    v0, v1, v2 = _col8(w, q), _col8(w, q + 1), _col8(w, q + 2)
    t = c0.dtype.type
    z = t(0.0)
    for i in range(n):
        x = _x8(a, i, t)
        c0[i] += _dot8(v0, x, z)
        c1[i] += _dot8(v1, x, z)
        c2[i] += _dot8(v2, x, z)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _group2(a, w, q, n, c0, c1):
    """:func:`_group5` for the two outputs q, q+1."""
    v0, v1 = _col8(w, q), _col8(w, q + 1)
    t = c0.dtype.type
    z = t(0.0)
    for i in range(n):
        x = _x8(a, i, t)
        c0[i] += _dot8(v0, x, z)
        c1[i] += _dot8(v1, x, z)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _group1(a, w, q, n, c0):
    """:func:`_group5` for the one output q."""
    v0 = _col8(w, q)
    t = c0.dtype.type
    z = t(0.0)
    for i in range(n):
        c0[i] += _dot8(v0, _x8(a, i, t), z)


@njit(cache=True, nogil=True, fastmath={"reassoc"})
def _store(ac, o, n, quantise, top):
    """o[0:n] = ac[0:n], rounded half up and clipped to 0..top when quantising; returns the clipped count.
    Rounding stays in the accumulator's type (``np.floor``: ``math.floor`` would go through int64). The count
    is summed in float32 (exact: n <= 2^24) so the loop vectorises in float lanes; Numba widens integer sums to
    int64, which halved the vector width and made this loop 2.6x slower. ``reassoc`` only lets that sum of
    zeros and ones be reordered (exact in any order); the rounding and clipping are not reassociable."""
    clipped = np.float32(0.0)
    if quantise:
        half = ac.dtype.type(0.5)
        zero = ac.dtype.type(0.0)
        one = np.float32(1.0)
        nil = np.float32(0.0)
        for i in range(n):
            v = np.floor(ac[i] + half)
            c = min(max(v, zero), top)
            clipped += one if c != v else nil
            o[i] = np.int32(c)  # exact (an integer in 0..top); through int32 the conversion vectorises
    else:
        for i in range(n):
            o[i] = ac[i]
    return int(clipped)


@njit(cache=True, nogil=True, fastmath={"contract"})
def _group1_lut(a, w, n, c0, lut):
    """:func:`_group1` for output 0, integer samples decoded to linear light through ``lut``."""
    v0 = _col8(w, 0)
    z = c0.dtype.type(0.0)
    for i in range(n):
        x = (lut[a[0][i]], lut[a[1][i]], lut[a[2][i]], lut[a[3][i]], lut[a[4][i]], lut[a[5][i]], lut[a[6][i]],
             lut[a[7][i]])
        c0[i] += _dot8(v0, x, z)


@njit(cache=True, nogil=True)
def _segment(ring, gslots, gw, off, n, o, ac, lut, quantise, top):
    """o[0:n] = one output's samples [off, off + n), _BCHUNK samples at a time in ``ac`` (the accumulator
    stays in cache while every group streams past, then goes straight to the store); returns the clipped
    count. ``lut`` None: samples as they are (that variant compiles without the LUT branch)."""
    clipped = 0
    for c0 in range(0, n, _BCHUNK):
        m = min(_BCHUNK, n - c0)
        p = off + c0
        c = ac[:m]
        for i in range(m):
            c[i] = 0.0
        for g in range(gslots.shape[0]):
            a = _segments8(ring, gslots[g], p, m)
            if lut is None:
                _group1(a, gw[g], 0, m, c)
            else:
                _group1_lut(a, gw[g], m, c, lut)
        clipped += _store(c, o[c0:c0 + m], m, quantise, top)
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
def _gather_tile(t, ring, gslots, gw, out, acc, wc, th, tw, dyn, prev, lut, quantise, top):
    """Tile ``t`` of :func:`gather` (its own scratch in ``acc``: tiles never overlap); returns the number of
    clipped samples."""
    r0, c0, segs, seglen = _tile_span(t, out.shape[0], wc, th, tw)
    first = r0 * wc + c0
    ac = acc[first:first + min(_BCHUNK, seglen)]
    n = 0
    for s in range(segs):
        off = (r0 + s) * wc + c0
        o = out[off:off + seglen]
        if not dyn[t]:
            p = prev[off:off + seglen]
            for i in range(seglen):
                o[i] = p[i]
        else:
            n += _segment(ring, gslots, gw, off, seglen, o, ac, lut, quantise, top)
    return n


@njit(cache=True, nogil=True, parallel=True)
def _gather_plain(ring, gslots, gw, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """:func:`gather` without a LUT (``top`` in the accumulator's type)."""
    ntiles = ((out.shape[0] // wc + th - 1) // th) * ((wc + tw - 1) // tw)
    for t in prange(ntiles):
        clipped[t] = _gather_tile(t, ring, gslots, gw, out, acc, wc, th, tw, dyn, prev, None, quantise, top)


@njit(cache=True, nogil=True, parallel=True)
def _gather_lut(ring, gslots, gw, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """:func:`gather` through a LUT."""
    ntiles = ((out.shape[0] // wc + th - 1) // th) * ((wc + tw - 1) // tw)
    for t in prange(ntiles):
        clipped[t] = _gather_tile(t, ring, gslots, gw, out, acc, wc, th, tw, dyn, prev, lut, quantise, top)


def gather(ring, slots, seqs, w, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """One output frame: ``out = sum_k w[k] * ring[slots[k]]`` per sample, tile by tile.

    ring (S, N) input samples; slots (K,) int64 ring rows of the taps; seqs (K,) int64 their frames' sequence
    numbers in the stream (they fix the groups of eight); w (K,) their normalised weights (float32 or float64:
    the accumulator type); out (N,) the output (uint8/uint16/float32); acc (N,) scratch of w's type; wc samples
    per row; th x tw the tile; dyn (tiles,) bool: compute the tile (else copy it from ``prev``, the previous
    output); clipped (tiles,) int64 receives each tile's count of clipped samples; lut: code -> linear value
    (empty: none); quantise: round half up and clip to [0, top]. The sums are :func:`gather_batch`'s, bit for
    bit (the same groups and chains). Reference: :func:`tvtools.prefilter.reference.gather`.
    """
    gslots, gw, _, _ = batch_plan([slots], [seqs], [w], acc.dtype)
    f = _gather_plain if lut.shape[0] == 0 else _gather_lut
    f(ring, gslots, gw, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, acc.dtype.type(top))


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

@njit(cache=True, nogil=True)
def _batch_band(t, ring, gslots, gw, glo, ghi, outs, acc, wc, th, quantise, top):
    """Band ``t`` (``th`` full rows) of every output of the plan, in ``acc``'s accumulators; returns the
    number of clipped samples."""
    K = outs.shape[0]
    H = outs.shape[1] // wc
    G = gslots.shape[0]
    r0 = t * th
    seglen = (min(H, r0 + th) - r0) * wc
    n_clip = 0
    for cs in range(0, seglen, _BCHUNK):
        m = min(_BCHUNK, seglen - cs)
        off = r0 * wc + cs
        for j in range(K):
            c = acc[j]
            for i in range(m):
                c[i] = 0.0
        for g in range(G):
            a = _segments8(ring, gslots[g], off, m)
            w = gw[g]
            q = glo[g]
            left = ghi[g] - q + 1
            while left >= 5:
                _group5(a, w, q, m, acc[q, :m], acc[q + 1, :m], acc[q + 2, :m], acc[q + 3, :m], acc[q + 4, :m])
                q += 5
                left -= 5
            if left == 4:
                _group4(a, w, q, m, acc[q, :m], acc[q + 1, :m], acc[q + 2, :m], acc[q + 3, :m])
            elif left == 3:
                _group3(a, w, q, m, acc[q, :m], acc[q + 1, :m], acc[q + 2, :m])
            elif left == 2:
                _group2(a, w, q, m, acc[q, :m], acc[q + 1, :m])
            elif left == 1:
                _group1(a, w, q, m, acc[q, :m])
        for j in range(K):
            n_clip += _store(acc[j, :m], outs[j, off:off + m], m, quantise, top)
    return n_clip


@njit(cache=True, nogil=True, parallel=True)
def _gather_batch(ring, gslots, gw, glo, ghi, outs, scratch, wc, th, clipped, claimed, quantise, top):
    """:func:`gather_batch` on its plan: ``scratch.shape[0]`` workers (one per thread) share the bands
    dynamically. Numba's OpenMP loops split the iterations statically, so when the reading thread took a
    core for a moment (its bookkeeping, ~1 ms per batch of eight outputs at 1 MPixel), that core's half of
    the bands waited and the other thread idled: the batch took as long as the kernel plus all of the
    reader's CPU. Here worker i starts at band i * bands / workers and goes on round the ring of bands,
    skipping those already ``claimed``, so a worker that finishes its share takes over what a delayed one has
    not reached. Two workers may claim the same band at the same moment (no atomics in Numba): both then
    compute it, each in its own accumulators, and write the same values, so that costs time, never
    correctness (claims are plain byte stores, seen by the other core within nanoseconds)."""
    nb = claimed.shape[0]
    W = scratch.shape[0]
    for i in prange(W):
        acc = scratch[i]
        first = i * nb // W
        for k in range(nb):
            t = first + k
            if t >= nb:
                t -= nb
            if claimed[t]:
                continue
            claimed[t] = 1
            clipped[t] = _batch_band(t, ring, gslots, gw, glo, ghi, outs, acc, wc, th, quantise, top)


@njit(cache=True, nogil=True)
def _plan(sl, sq, wt, oj, K):
    """:func:`batch_plan` on the concatenated taps (ring rows ``sl``, sequence numbers ``sq``, weights ``wt``,
    output ``oj`` of each): in Numba and without the GIL, because the worker thread computes it while the
    reading thread runs Python (the numpy version took 0.35-0.9 ms a batch, waiting for the GIL)."""
    n = sq.shape[0]
    g0 = sq.min() // _GROUP
    span = sq.max() // _GROUP - g0 + 1
    idx = np.full(span, -1, np.int64)
    for k in range(n):
        idx[sq[k] // _GROUP - g0] = 0
    G = 0
    for g in range(span):
        if idx[g] == 0:
            idx[g] = G
            G += 1
    gslots = np.empty((G, _GROUP), np.int64)
    gw = np.zeros((G, _GROUP, K), wt.dtype)
    for k in range(n):  # every position first holds some frame of its group...
        g = idx[sq[k] // _GROUP - g0]
        for f in range(_GROUP):
            gslots[g, f] = sl[k]
    for k in range(n):  # ...then each present frame its own
        g = idx[sq[k] // _GROUP - g0]
        f = sq[k] % _GROUP
        gslots[g, f] = sl[k]
        gw[g, f, oj[k]] = wt[k]
    glo = np.zeros(G, np.int64)
    ghi = np.full(G, -1, np.int64)
    for g in range(G):
        lo, hi = K, -1
        for f in range(_GROUP):
            for j in range(K):
                if gw[g, f, j] != 0:
                    lo = min(lo, j)
                    hi = max(hi, j)
        if hi >= 0:
            glo[g], ghi[g] = lo, hi
    return gslots, gw, glo, ghi


def batch_plan(slots: list[np.ndarray], seqs: list[np.ndarray], w: list[np.ndarray], dtype) -> tuple[np.ndarray, ...]:
    """The union of K outputs' taps as groups of eight frames fixed by sequence number (frames 8g..8g+7 of the
    stream: group g), in time order: ``gslots`` (G, 8) the ring rows of each group's frames (a frame of the
    group that no output here reads stands in for each one missing, with weight 0), ``gw`` (G, 8, K) each
    frame's weight in each output, ``glo``/``ghi`` (G,) the first and last output a group's frames belong to
    (``ghi < glo``: none). ``slots``/``seqs``/``w``: per output, its taps' ring rows, sequence numbers
    (non-negative) and weights."""
    K = len(slots)
    sl = np.concatenate([np.asarray(x, np.int64) for x in slots])
    sq = np.concatenate([np.asarray(x, np.int64) for x in seqs])
    wt = np.concatenate([np.asarray(x, dtype) for x in w])
    oj = np.repeat(np.arange(K, dtype=np.int64), [len(x) for x in seqs])
    return _plan(sl, sq, wt, oj, K)


def gather_batch(ring, slots, seqs, w, outs, scratch, wc, th, clipped, quantise, top):
    """K output frames in one pass (K <= 8 in the stream): ``outs[j] = sum_k w[j][k] * ring[slots[j][k]]`` per
    sample, each output bit for bit the same whatever others are computed with it (groups fixed by ``seqs``).

    ring (S, N) input samples; slots / seqs / w: per output, its taps' ring rows (int64), the frames' sequence
    numbers in the stream (int64, consecutive frames consecutive numbers) and normalised weights (float32 or
    float64: the accumulator type); outs (K, N) the outputs (uint8/uint16/float32); scratch (workers, >= K,
    _BCHUNK) accumulators of w's type, one set per worker (give it the Numba thread count); wc samples per
    row; th rows per band (the workers share the bands); clipped (bands,) int64 receives each band's count of
    clipped samples over all K outputs; quantise: round half up
    and clip to [0, top]. No LUT and no static tiles (those streams go through :func:`gather`). Float32 error
    bound (docs/PREFILTER.md, section 4): a term passes its weight's rounding, at most eight roundings in its
    group's chain and one accumulator addition per later group, and an output's n taps (contiguous in time)
    span at most ceil(n/8) + 1 groups, so |error| <= gamma_(ceil(n/8) + 9) * sum_k |w_k x_k| (taps with gaps
    between them: gamma_(groups + 8)). Reference: :func:`tvtools.prefilter.reference.gather_batch`.
    """
    dtype = scratch.dtype
    gslots, gw, glo, ghi = batch_plan(slots, seqs, w, dtype)
    claimed = np.zeros(clipped.shape[0], np.uint8)
    _gather_batch(ring, gslots, gw, glo, ghi, outs, scratch, wc, th, clipped, claimed, quantise, dtype.type(top))
