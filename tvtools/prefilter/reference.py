"""Plain numpy references of the Numba kernels in
:mod:`tvtools.prefilter.numba_kernels` (same names, same arguments), used by
``engine="numpy"`` and by the tests. Accumulation is in float64 here, so the
reference is also the accuracy yardstick for the float32 kernel."""

from __future__ import annotations

import numpy as np


def tiles(n_samples: int, wc: int, th: int, tw: int):
    """(tile index, r0, r1, c0, c1) over an (H, wc) frame, in kernel order."""
    H = n_samples // wc
    ntc = (wc + tw - 1) // tw
    for tr in range((H + th - 1) // th):
        for tc in range(ntc):
            yield tr * ntc + tc, tr * th, min(H, (tr + 1) * th), tc * tw, min(wc, (tc + 1) * tw)


def store(acc: np.ndarray, out: np.ndarray, quantise: bool, top: float) -> int:
    """Round half up and clip (integer output) or cast; returns the clipped count."""
    if not quantise:
        out[...] = acc
        return 0
    v = np.floor(acc + 0.5)
    clipped = int(np.count_nonzero((v < 0) | (v > top)))
    out[...] = np.clip(v, 0, top)
    return clipped


def gather(ring, slots, seqs, w, out, acc, wc, th, tw, dyn, prev, clipped, lut, quantise, top):
    """numpy twin of :func:`numba_kernels.gather` (float64 accumulation; ``seqs`` and ``acc`` unused)."""
    H = out.shape[0] // wc
    tot = np.zeros(out.shape[0], np.float64)
    w64 = np.asarray(w, np.float64)
    for k, s in enumerate(slots):
        x = ring[s].astype(np.float64) if lut.shape[0] == 0 else lut[ring[s]].astype(np.float64)
        tot += w64[k] * x
    o2, t2 = out.reshape(H, wc), tot.reshape(H, wc)
    for t, r0, r1, c0, c1 in tiles(out.shape[0], wc, th, tw):
        if dyn[t]:
            clipped[t] = store(t2[r0:r1, c0:c1], o2[r0:r1, c0:c1], quantise, top)
        else:
            o2[r0:r1, c0:c1] = prev.reshape(H, wc)[r0:r1, c0:c1]
            clipped[t] = 0


def detect_static(frame, ref, wc, th, tw, tol, last_change, seq):
    """numpy twin of :func:`numba_kernels.detect_static`."""
    H = frame.shape[0] // wc
    f2, r2 = frame.reshape(H, wc), ref.reshape(H, wc)
    for t, r0, r1, c0, c1 in tiles(frame.shape[0], wc, th, tw):
        d = np.abs(f2[r0:r1, c0:c1].astype(np.float64) - r2[r0:r1, c0:c1].astype(np.float64))
        if d.size and d.max() > tol:
            r2[r0:r1, c0:c1] = f2[r0:r1, c0:c1]
            last_change[t] = seq


def demosaic(raw, colour, out):
    """numpy twin of :func:`numba_kernels.demosaic`: ``tvtools.frames.ops.demosaic_bilinear``."""
    from tvtools.frames.ops import demosaic_bilinear

    names = "RGB"
    pattern = "".join(names[colour[i // 2, i % 2]] for i in range(4))
    out[...] = demosaic_bilinear(raw, pattern)


def gather_batch(ring, slots, seqs, w, outs, scratch, wc, th, clipped, quantise, top):
    """numpy twin of :func:`numba_kernels.gather_batch`: each output on its own, in float64 (``seqs`` only
    fixes the kernel's grouping, not the value)."""
    clipped[...] = 0
    for j, (s, wj) in enumerate(zip(slots, w, strict=True)):
        tot = np.zeros(outs.shape[1], np.float64)
        for k, x in enumerate(s):
            tot += float(wj[k]) * ring[x].astype(np.float64)
        clipped[0] += store(tot, outs[j], quantise, top)
