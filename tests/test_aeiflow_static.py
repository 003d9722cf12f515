"""tv-aeiflow's no-motion test (``Params.static_test``): the closed-form
score of w1 = w2 = 0 against the path-integral kernel, the test's decision
on a window, and the repeated-pattern scene it is for (001's ``fence``,
against the scene's ground truth)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from tvtools.aeiflow import aei_flow, solver
from tvtools.aeiflow.params import AEI_PRESETS, Params
from tvtools.aeiflow.pyramid import with_gradient
from tvtools.aeiflow.solver import AEIState, static_score


def images(h=40, w=48, seed=0):
    rng = np.random.default_rng(seed)
    return [gaussian_filter(rng.random((h, w)), 1.5).astype(np.float32) for _ in range(3)]


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
def test_static_score_is_the_zero_flow_column_of_the_s_table(kernels):
    i1, b, i2 = images()
    nk, lam, eps = 8, 0.2, 1e-3
    K = solver.backend(kernels)
    z = np.zeros_like(i1)
    table = np.zeros(i1.shape + (nk + 1,), np.float32)
    active = np.ones(((i1.shape[0] + 15) // 16, (i1.shape[1] + 15) // 16), np.uint8)
    K.aei_s_table(with_gradient(i1), with_gradient(i2), b, z, z, z, z, 0.3, 0.1, 1.0, lam, eps, active, table)
    np.testing.assert_allclose(static_score(i1, i2, b, nk, lam, eps), table.min(axis=2), atol=2e-6)


def test_static_score_closed_form_at_one_pixel():
    # I1 = 0.2, I2 = 0.6, B = 0.5: B_pred(s) = 0.6 - 0.4 s meets B at s = 0.25 (a grid point of nk = 4)
    one = np.ones((1, 1), np.float32)
    got = static_score(0.2 * one, 0.6 * one, 0.5 * one, 4, 0.5, 1e-3)
    assert got[0, 0] == pytest.approx(1e-3 + 0.5 * np.hypot(0.4, 1e-3), rel=1e-5)


def test_static_test_zeroes_where_no_motion_explains_the_window_better():
    h, w = 32, 32
    st = AEIState(*(np.full((h, w), 3.0, np.float32) for _ in range(4)), np.full((h, w), 0.5, np.float32))
    table = np.full((h, w, 5), 1.0, np.float32)
    table[:, :, 2] = 0.5                                 # current flows: best s scores 0.5 everywhere
    zero = np.full((h, w), 0.4, np.float32)              # no motion: 0.4 = 0.8x, not below 0.6x ...
    zero[:, 16:] = 0.2                                   # ... except on the right half (0.4x)
    active = np.ones((2, 2), np.uint8)
    p = Params(static_test=0.6, static_radius=2)
    n = solver._static_test(st, table, zero, active, p)
    # the 5x5 window mean crosses 0.3 (= 0.6 x 0.5) at column 16 (mean of 0.4 x 2 and 0.2 x 3 columns is 0.28)
    assert (st.w1x[:, 16:] == 0).all() and (st.w2y[:, 16:] == 0).all()
    assert (st.w1x[:, :15] == 3).all() and (st.w2x[:, :15] == 3).all()
    assert n == int((st.w1x == 0).sum()) and (st.s == 0.5).all()
    # inactive tiles are left alone
    st2 = AEIState(*(np.full((h, w), 3.0, np.float32) for _ in range(4)), np.full((h, w), 0.5, np.float32))
    solver._static_test(st2, table, zero, np.array([[1, 0], [1, 0]], np.uint8), p)
    assert (st2.w1x[:, 16:] == 3).all()


def test_presets_use_the_test_but_paper_does_not():
    for name in ("fast", "balanced", "accurate"):
        assert AEI_PRESETS[name].static_test > 0 and AEI_PRESETS[name].static_warps
    assert AEI_PRESETS["paper"].static_test == 0
    with pytest.raises(ValueError):
        Params(static_test=1.5).check()


def test_fence_background_stays_static():
    """001's fence (thin bars moving their own width over a static textured
    background): before the no-motion test every AEI preset gave the
    background the bars' motion (5.1 px MEE over all pixels, balanced, 5
    draws); the two-frame TV-L1 peers reach ~2.5 px."""
    from tvtools.scenes import get_scene

    sc = get_scene("fence", seed=0)
    unit = float(sc.describe()["params"]["unit"])
    i1, i2, b = sc.render(0.0), sc.render(unit), sc.exposure(0.0, unit)
    truth = sc.flow(0.0, unit)
    static = (np.hypot(*truth.transpose(2, 0, 1)) < 0.5) & ~sc.occlusion(0.0, unit).mask.astype(bool)
    AEI_PRESETS["_nostatic"] = AEI_PRESETS["balanced"].replace(static_test=0.0)
    try:
        errs = [np.hypot(*(aei_flow(i1, b, i2, preset=p).forward - truth).transpose(2, 0, 1))
                for p in ("balanced", "_nostatic")]
    finally:
        del AEI_PRESETS["_nostatic"]
    on, off = errs
    # measured (seed 0): 2.67 px over all pixels, median 0.65 px on the visible static background; 5.66 and 7.26 off
    assert on.mean() < 3.2, on.mean()
    assert np.median(on[static]) < 1.5, np.median(on[static])
    assert on.mean() < 0.6 * off.mean()
