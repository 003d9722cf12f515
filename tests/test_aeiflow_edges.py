"""tv-aeiflow's edge-weighted TV in AEI mode: w1 on I1's edges, w2 on I2's,
looked up along the paths across the gaps, only where the gaps are short.
References: scipy's bilinear shift, plain TV, the scene's ground truth."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import shift as nd_shift

from tvtools.aeiflow import aei_flow
from tvtools.aeiflow.metrics import endpoint_error
from tvtools.aeiflow.solver import AEIState, _gap_weights


def test_gap_weights_follow_the_paths():
    """With uniform paths the weights are I1's moved by tau1 w1 (and I2's by
    -tau2 w2): a bilinear shift, as scipy.ndimage.shift (order 1) does it."""
    rng = np.random.default_rng(2)
    g1 = rng.random((30, 40)).astype(np.float32)
    g2 = rng.random((30, 40)).astype(np.float32)
    ones = np.ones((30, 40), np.float32)
    st = AEIState(3.0 * ones, -1.0 * ones, -2.0 * ones, 4.0 * ones, 0.5 * ones)
    a, b = _gap_weights(g1, g2, st, 0.5, 0.25)
    # a(x) = g1(x - 0.5 (3, -1)), b(x) = g2(x + 0.25 (-2, 4)); shift() moves content by +shift
    want_a = nd_shift(g1, (-0.5, 1.5), order=1, mode="nearest")
    want_b = nd_shift(g2, (-1.0, 0.5), order=1, mode="nearest")
    inner = (slice(3, -3), slice(3, -3))
    np.testing.assert_allclose(a[inner], want_a[inner], atol=1e-5)
    np.testing.assert_allclose(b[inner], want_b[inner], atol=1e-5)
    # no gap: the weights themselves
    a0, b0 = _gap_weights(g1, g2, st, 0.0, 0.0)
    np.testing.assert_array_equal(a0, g1)
    np.testing.assert_array_equal(b0, g2)


def _translate(seed=0):
    from tvtools.scenes import get_scene

    sc = get_scene("translate", seed=seed, width=128, height=96, object_width=56, object_height=40, speed=12)
    unit = 1 / 30
    return sc.render(0.0), sc.exposure(0.0, unit), sc.render(unit), sc.flow(0.0, unit)


def test_edge_weights_off_with_long_gaps():
    """Beyond edge_gap (0.05 long exposures) the edge weights are not used:
    the result is exactly that of plain TV."""
    i1, b, i2, _ = _translate()
    r_edge = aei_flow(i1, b, i2, tau1=0.3, tau2=0.2, preset="fast", edge=3.0)
    r_plain = aei_flow(i1, b, i2, tau1=0.3, tau2=0.2, preset="fast", edge=0.0)
    np.testing.assert_array_equal(r_edge.w1, r_plain.w1)
    np.testing.assert_array_equal(r_edge.w2, r_plain.w2)
    # and they are used without gaps
    r_edge0 = aei_flow(i1, b, i2, preset="fast", edge=3.0)
    r_plain0 = aei_flow(i1, b, i2, preset="fast", edge=0.0)
    assert np.abs(r_edge0.w1 - r_plain0.w1).max() > 0.1


def test_edge_weights_place_the_layer_boundary():
    """An object moving 12 px over a static background (the translate scene,
    scaled down), three texture draws: with the TV of w1 and w2 weighted by
    the short images' edges the forward field's mean error over all pixels,
    against the scene's flow, is below plain TV's (a draw can go the other
    way: here about 0.46 -> 0.39 px; at 225x320 over 5 draws balanced went
    1.31 -> 1.11 px)."""
    err = {0.0: [], 3.0: []}
    for seed in range(3):
        i1, b, i2, truth = _translate(seed)
        for e in err:
            err[e].append(float(np.mean(endpoint_error(aei_flow(i1, b, i2, edge=e).forward, truth))))
    assert np.mean(err[3.0]) < 0.9 * np.mean(err[0.0]), err
