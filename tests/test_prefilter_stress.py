"""Long runs of tv-prefilter (``make stress``): the float32 error bound on a
16-bit stream through a Gaussian kernel 2 400 input frames long, and memory
on a long stream."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtr

from tvtools.frames import FrameMeta, StreamHeader
from tvtools.prefilter import Prefilter

pytestmark = pytest.mark.stress


def gaussian_weights(metas, tau, T, sigma, truncate):
    """Closed form: the truncated Gaussian's integral over each window, normalised."""
    lo, hi = -truncate * sigma, truncate * sigma
    w = []
    for m in metas:
        a = min(max((m.t_start - tau) / T, lo), hi)
        b = min(max((m.t_end - tau) / T, lo), hi)
        w.append(ndtr(b / sigma) - ndtr(a / sigma))
    w = np.array(w)
    return w / w.sum()


def test_float32_bound_with_a_kernel_thousands_of_frames_long():
    rng = np.random.default_rng(21)
    fps, rate, sigma, trunc = 1000.0, 10.0, 3.0, 4.0
    n = 6000
    data = rng.integers(50000, 65536, (n, 12, 16)).astype(np.uint16)
    metas = [FrameMeta.regular(i, fps) for i in range(n)]
    header = StreamHeader.for_array(data[0], fps=fps)
    spec = f"gaussian:sigma={sigma},truncate={trunc}"
    pf32 = Prefilter(header, rate, spec, dtype="float32", drop_taps=0)
    pf64 = Prefilter(header, rate, spec, dtype="float32", drop_taps=0, accumulate="float64")
    o32 = pf32.run(zip(data, metas, strict=True))
    o64 = pf64.run(zip(data, metas, strict=True))
    assert pf32.stats.taps_max >= 2399 and len(o32) >= 30
    worst = 0.0
    for a, b in zip(o32, o64, strict=True):
        lo, hi = a.meta.tags["inputs"]
        w = gaussian_weights(metas[lo:hi + 1], a.meta.tags["t_center"], 1 / rate, sigma, trunc)
        x = data[lo:hi + 1].astype(np.float64)
        exact = np.tensordot(w, x, axes=1)
        g = (math.ceil(len(w) / 8) + 9) * 2.0 ** -24  # gamma_(ceil(n/8)+9): docs/PREFILTER.md, section 4
        bound = g / (1 - g) * np.tensordot(np.abs(w), x, axes=1) + exact * 2.0 ** -24
        err = np.abs(a.data - exact)
        assert np.all(err <= bound)
        worst = max(worst, float((err / bound).max()))
        assert np.abs(b.data.astype(np.float64) - exact).max() <= exact.max() * 2.0 ** -23  # float32 output only
    assert worst > 0  # the float32 path really rounds


def test_memory_stays_bounded_on_a_long_stream():
    header = StreamHeader(width=8, height=8, dtype="uint8", fps=500.0)
    pf = Prefilter(header, 60.0, "npr")
    frame = np.zeros((8, 8), np.uint8)
    n_out = 0
    for i in range(100_000):
        n_out += len(pf.push(frame, FrameMeta.regular(i, 500.0)))
    support = (pf.hi - pf.lo) * 500 / 60
    assert pf.stats.held_max <= support + 3
    assert pf.stats.ring_slots <= support + 8
    assert n_out == pytest.approx(100_000 / 500 * 60, abs=40)
