"""tv-aeiflow two-frame mode, the vectorised kernels (issue 7, speed): the banded float32
TV-L1 inner iteration against the float64 numpy reference and bit-for-bit across band counts,
and the 5x5 median by a selection network against scipy, the quickselect filter and, for every
0-1 input, the closed form (the 0-1 principle)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.ndimage import median_filter as scipy_median

from tvtools.aeiflow import _kernels as K
from tvtools.aeiflow import reference as R
from tvtools.aeiflow import tvl1_flow


def texture(h, w, seed):
    rng = np.random.default_rng(seed)
    return gaussian_filter(rng.random((h, w)), 2.0).astype(np.float32)


def tiles(h, w):
    return np.ones(((h + 15) // 16, (w + 15) // 16), np.uint8)


def problem(h, w, seed):
    rng = np.random.default_rng(seed)
    rho_c = rng.normal(0, 0.05, (h, w)).astype(np.float32)
    gx, gy = (rng.normal(0, 0.1, (h, w)).astype(np.float32) for _ in range(2))
    g = rng.uniform(0.2, 1.0, (h, w)).astype(np.float32)
    u1, u2 = (rng.normal(0, 0.5, (h, w)).astype(np.float32) for _ in range(2))
    return rho_c, gx, gy, g, u1, u2


@pytest.mark.parametrize("shape", [(40, 52), (17, 33), (3, 70), (64, 1)])
def test_tvl1_inner_matches_the_float64_reference(shape):
    """Edge weights, a non-zero start, odd sizes (one column, fewer rows than threads): float32
    arithmetic stays within 1e-4 px of the float64 numpy reference after 25 iterations."""
    h, w = shape
    rho_c, gx, gy, g, u1, u2 = problem(h, w, 3)
    outs = []
    for impl in (K, R):
        a, b = u1.copy(), u2.copy()
        duals = [np.zeros((h, w), np.float32) for _ in range(4)]
        impl.tvl1_inner(rho_c, gx, gy, a, b, *duals, 12.0, 0.3, 0.25, 25, 0.0, -1.0, tiles(h, w), g)
        outs.append((a, b, duals))
    for k in range(2):
        np.testing.assert_allclose(outs[0][k], outs[1][k], atol=1e-4)
    for d0, d1 in zip(outs[0][2], outs[1][2], strict=True):
        np.testing.assert_allclose(d0, d1, atol=1e-4)
    p11, p12, p21, p22 = outs[0][2]
    assert np.all(np.hypot(p11, p12) <= g + 1e-5) and np.all(np.hypot(p21, p22) <= g + 1e-5)  # |p| <= g


@pytest.mark.parametrize("tile_tol", [-1.0, 0.004])
def test_tvl1_inner_does_not_depend_on_the_band_count(tile_tol):
    """One band per thread with a halo row: 1, 2, 3 and 7 bands give the same bits (also with
    tiles going inactive), and the same iterations and visits."""
    h, w = 70, 90
    rho_c, gx, gy, g, u1, u2 = problem(h, w, 4)
    rho_c[:, :40] = 0.0  # a satisfied region whose tiles stop early
    res = []
    for nb in (1, 2, 3, 7):
        a, b = u1.copy(), u2.copy()
        duals = [np.zeros((h, w), np.float32) for _ in range(4)]
        act = tiles(h, w)
        it = K._tvl1_inner(rho_c, gx, gy, a, b, *duals, 12.0, 0.3, 0.25, 30, 0.0, tile_tol, act, g, nb)
        res.append((it, a, b, *duals, act))
    for other in res[1:]:
        assert other[0] == res[0][0]
        for x, y in zip(res[0][1:], other[1:], strict=True):
            assert np.array_equal(x, y)


def test_tvl1_flow_does_not_depend_on_the_threads():
    a = texture(96, 120, 5)
    b = np.roll(a, (1, 2), axis=(0, 1))
    f1 = tvl1_flow(a, b, threads=1)
    f2 = tvl1_flow(a, b, threads=2)
    assert np.array_equal(f1, f2)
    # content moves (2, 1) px: the interior recovers it
    inner = f1[16:-16, 16:-16]
    assert np.abs(inner[..., 0] - 2).mean() < 0.05 and np.abs(inner[..., 1] - 1).mean() < 0.05


def test_median_network_selects_the_median_of_every_0_1_input():
    """0-1 principle: a comparator network selects the k-th value of every input iff it does of
    every 0-1 input; all 2^25 of them, min = and, max = or, median = at least 13 ones."""
    net = K.MEDIAN25
    assert net.shape == (113, 2) and (net[:, 0] < net[:, 1]).all() and net.max() < 25
    chunk = 1 << 21
    for start in range(0, 1 << 25, chunk):
        idx = np.arange(start, start + chunk, dtype=np.uint32)
        wires = [((idx >> np.uint32(i)) & np.uint32(1)).astype(bool) for i in range(25)]
        for a, b in net:
            wires[a], wires[b] = wires[a] & wires[b], wires[a] | wires[b]
        ones = np.zeros(chunk, np.uint8)
        for i in range(25):
            ones += ((idx >> np.uint32(i)) & np.uint32(1)).astype(np.uint8)
        assert np.array_equal(wires[12], ones >= 13)


@pytest.mark.parametrize("shape", [(48, 61), (5, 5), (6, 9), (4, 30), (30, 3), (1, 8)])
def test_median5_equals_the_window_median(shape):
    """Same values as the quickselect filter everywhere (clipped windows at the border, the mean of
    the two middle values for an even count) and as scipy's median inside; ties included."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=shape).astype(np.float32)
    u[::3, ::2] = 0.25  # ties
    out = np.full(shape, np.nan, np.float32)
    K.median5(u, K.MEDIAN25, out)
    ref = np.empty_like(u)
    R.median_filter(u, 2, ref)
    np.testing.assert_array_equal(out, ref)
    if min(shape) >= 5:
        np.testing.assert_array_equal(out[2:-2, 2:-2], scipy_median(u, size=5)[2:-2, 2:-2])
