"""tv-aeiflow's Numba kernels against their numpy references and against
independent references (scipy look-ups and quadrature, closed-form
minimisers, brute-force searches, the adjoint identity)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import map_coordinates
from scipy.ndimage import median_filter as scipy_median

from tvtools.aeiflow import _kernels as K
from tvtools.aeiflow import pyramid as pyr
from tvtools.aeiflow import reference as R

H, W = 40, 52


def texture(h=H, w=W, seed=0, sigma=0.12):
    """Smooth random texture in [0, 1] (band-limited noise)."""
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.normal(size=(h, w)))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    img = np.real(np.fft.ifft2(f * np.exp(-(fx ** 2 + fy ** 2) / (2 * sigma ** 2))))
    return ((img - img.min()) / (img.max() - img.min())).astype(np.float32)


def tiles(h=H, w=W):
    return np.ones(((h + 15) // 16, (w + 15) // 16), np.uint8)


def fields(seed=1):
    rng = np.random.default_rng(seed)
    def smooth(k, m):
        return (m + 2.0 * texture(seed=seed + 7 + k) - 1.0).astype(np.float32)

    return (smooth(0, 3.0), smooth(1, -1.5), smooth(2, 2.0), smooth(3, 1.0),
            rng.uniform(0.05, 0.95, (H, W)).astype(np.float32))


def scipy_sample(img, x, y, order=1):
    return map_coordinates(img.astype(np.float64), [np.clip(y, 0, img.shape[0] - 1),
                                                    np.clip(x, 0, img.shape[1] - 1)], order=order, mode="nearest")


def test_warp_matches_scipy_and_reference():
    img = texture()
    img3 = pyr.with_gradient(img)
    rng = np.random.default_rng(2)
    fx = rng.uniform(-6, 6, (H, W)).astype(np.float32)
    fy = rng.uniform(-6, 6, (H, W)).astype(np.float32)
    out = np.empty_like(img3)
    K.warp3(img3, fx, fy, out)
    ref = np.empty_like(img3)
    R.warp3(img3, fx, fy, ref)
    np.testing.assert_allclose(out, ref, atol=1e-6)
    yy, xx = np.mgrid[0:H, 0:W]
    np.testing.assert_allclose(out[..., 0], scipy_sample(img, xx + fx, yy + fy), atol=1e-5)
    col = np.stack([img, 1 - img, img * 0.5], -1).astype(np.float32)
    o2 = np.empty_like(col)
    K.warp_channels(col, fx, fy, o2)
    np.testing.assert_allclose(o2[..., 1], scipy_sample(1 - img, xx + fx, yy + fy), atol=1e-5)


def test_cubic_warp_matches_scipy_splines_and_reference():
    img = texture(seed=15)
    img3 = pyr.with_gradient(img)
    coef = pyr.spline_coefficients(img3)
    rng = np.random.default_rng(16)
    fx = rng.uniform(-3, 3, (H, W)).astype(np.float32)
    fy = rng.uniform(-3, 3, (H, W)).astype(np.float32)
    out = np.empty_like(img3)
    K.warp3_cubic(coef, fx, fy, out)
    ref = np.empty_like(img3)
    R.warp3_cubic(coef, fx, fy, ref)
    np.testing.assert_allclose(out, ref, atol=1e-5)
    yy, xx = np.mgrid[0:H, 0:W]
    want = map_coordinates(img.astype(np.float64), [yy + fy, xx + fx], order=3, mode="mirror")
    inner = (slice(8, -8), slice(8, -8))  # away from the border (boundary handling differs there)
    np.testing.assert_allclose(out[..., 0][inner], want[inner], atol=1e-4)


def test_gradient_stencil_is_exact_on_cubics():
    yy, xx = np.mgrid[0:20, 0:30].astype(np.float64)
    f = 0.001 * xx ** 3 - 0.02 * xx * yy + 0.003 * yy ** 3
    gx, gy = pyr.gradient(f.astype(np.float32))
    inner = (slice(2, -2), slice(2, -2))
    np.testing.assert_allclose(gx[inner], (0.003 * xx ** 2 - 0.02 * yy)[inner], atol=2e-4)
    np.testing.assert_allclose(gy[inner], (-0.02 * xx + 0.009 * yy ** 2)[inner], atol=2e-4)


def b_pred_quadrature(i1, i2, w1x, w1y, w2x, w2y, s, tau1, tau2, n=4000, order=1):
    """Eq. 7 along Eq. 8 by a fine midpoint rule with scipy look-ups (independent)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    out = np.zeros((H, W))
    for q in range(n):
        u = (q + 0.5) / n
        a = tau1 + u * s
        out += scipy_sample(i1, xx - a * w1x, yy - a * w1y, order) * s / n
        b = tau2 + u * (1 - s)
        out += scipy_sample(i2, xx + b * w2x, yy + b * w2y, order) * (1 - s) / n
    return out


def test_linearisation_against_quadrature_and_reference():
    i1, i2, blur = texture(seed=3), texture(seed=4), texture(seed=5)
    img1, img2 = pyr.with_gradient(i1), pyr.with_gradient(i2)
    w1x, w1y, w2x, w2y, s = fields()
    tau1, tau2 = 0.2, 0.1
    coef = np.zeros((H, W, 12), np.float32)
    K.aei_linearise(img1, img2, blur, w1x, w1y, w2x, w2y, s, tau1, tau2, 0.25, tiles(), coef)
    ref = np.zeros_like(coef)
    R.aei_linearise(img1, img2, blur, w1x, w1y, w2x, w2y, s, tau1, tau2, 0.25, tiles(), ref)
    np.testing.assert_allclose(coef, ref, atol=2e-5, rtol=1e-4)
    # value at the linearisation point: B_pred - B (Eq. 10) against quadrature
    c = coef.astype(np.float64)
    r1 = c[..., 0] + c[..., 1] * w1x + c[..., 2] * w1y + c[..., 3] * w2x + c[..., 4] * w2y + c[..., 5] * s
    q = b_pred_quadrature(i1, i2, w1x, w1y, w2x, w2y, s, tau1, tau2, n=2000) - blur
    inner = (slice(6, -6), slice(6, -6))
    assert np.abs(r1 - q)[inner].max() < 2e-3
    # Eq. 11 at the moment s and dB/ds = r2 (the paper's remark)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    r2_true = (scipy_sample(i1, xx - (tau1 + s) * w1x, yy - (tau1 + s) * w1y)
               - scipy_sample(i2, xx + (tau2 + 1 - s) * w2x, yy + (tau2 + 1 - s) * w2y))
    r2 = c[..., 6] + c[..., 7] * w1x + c[..., 8] * w1y + c[..., 9] * w2x + c[..., 10] * w2y + c[..., 11] * s
    np.testing.assert_allclose(r2, r2_true, atol=1e-5)
    np.testing.assert_allclose(c[..., 5], r2_true, atol=1e-5)


def test_linearisation_derivatives_match_finite_differences():
    """Against central differences of Eq. 7 on the cubic-spline image (the
    smooth image the 5-point gradients approximate)."""
    i1, i2, blur = texture(seed=3, sigma=0.07), texture(seed=4, sigma=0.07), texture(seed=5)
    img1, img2 = pyr.with_gradient(i1), pyr.with_gradient(i2)
    base = fields()
    coef = np.zeros((H, W, 12), np.float32)
    K.aei_linearise(img1, img2, blur, *base, 0.1, 0.05, 0.1, tiles(), coef)
    h = 0.02
    inner = (slice(8, -8), slice(8, -8))
    for k in range(5):
        plus = [a.copy() for a in base]
        minus = [a.copy() for a in base]
        plus[k] += h
        minus[k] -= h
        fd = (b_pred_quadrature(i1, i2, *plus, 0.1, 0.05, n=600, order=3)
              - b_pred_quadrature(i1, i2, *minus, 0.1, 0.05, n=600, order=3)) / (2 * h)
        err = np.abs(fd - coef[..., 1 + k])[inner]
        scale = np.abs(fd[inner]).mean()
        assert np.median(err) < 0.05 * scale + 2e-4, (k, np.median(err), scale)


def exact_l1_minimiser(k1, a, k2, b, lam, c, u):
    """Closed-form minimiser of |k1 + a.v| + lam |k2 + b.v| + |v - u|^2 / (2c)
    (convex, piecewise quadratic): the best of the stationary points of the
    four sign regions, of the two lines' restrictions and their crossing."""
    def f(v):
        return abs(k1 + a @ v) + lam * abs(k2 + b @ v) + (v - u) @ (v - u) / (2 * c)

    cands = []
    for s1 in (-1, 1):
        for s2 in (-1, 1):
            cands.append(u - c * (s1 * a + lam * s2 * b))
    for (kk, g), (go, wo) in (((k1, a), (b, lam)), ((k2, b), (a, 1.0))):
        if g @ g > 0:
            for so in (-1, 1):
                v = u - c * wo * so * go
                v = v - (kk + g @ v) / (g @ g) * g
                cands.append(v)
    m = np.array([a, b])
    if abs(np.linalg.det(m)) > 1e-12:
        cands.append(np.linalg.solve(m, [-k1, -k2]))
    return min(cands, key=f), f


def test_pointwise_descent_reaches_the_exact_minimum():
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(300):
        k1, k2 = rng.normal(0, 0.05, 2)
        a = rng.normal(0, 0.05, 2)
        b = rng.normal(0, 0.05, 2)
        u = rng.normal(0, 2, 2)
        lam, c, eps = 0.2, 10.0, 0.001
        v = u.copy()
        vx, vy = v
        for _ in range(30):  # warm-started steps, as across inner iterations
            vx, vy = R.irls2(k1, a[0], a[1], k2, b[0], b[1], lam, 1 / c, u[0], u[1], vx, vy, eps * eps, 1)
        vstar, f = exact_l1_minimiser(k1, a, k2, b, lam, c, u)
        gap = f(np.array([vx, vy])) - f(vstar)
        worst = max(worst, gap)
        assert gap >= -1e-9
    # the regularised L1 moves the optimum by O(eps)
    assert worst < 3e-3


def test_descent_steps_never_increase_the_regularised_objective():
    rng = np.random.default_rng(8)
    eps2 = 1e-6
    for _ in range(200):
        k1, k2 = rng.normal(0, 0.05, 2)
        a, b, u = rng.normal(0, 0.05, 2), rng.normal(0, 0.05, 2), rng.normal(0, 2, 2)
        def obj(x, y, k1=k1, k2=k2, a=a, b=b, u=u):
            return (np.sqrt((k1 + a[0] * x + a[1] * y) ** 2 + eps2) + 0.3 * np.sqrt((k2 + b[0] * x + b[1] * y) ** 2
                    + eps2) + ((x - u[0]) ** 2 + (y - u[1]) ** 2) / 20)

        x, y = u + rng.normal(0, 3, 2)
        prev = obj(x, y)
        for _ in range(10):
            x, y = R.irls2(k1, a[0], a[1], k2, b[0], b[1], 0.3, 0.1, u[0], u[1], x, y, eps2, 1)
            cur = obj(x, y)
            assert cur <= prev + 1e-12
            prev = cur


def test_divergence_is_minus_the_adjoint_of_the_gradient():
    rng = np.random.default_rng(9)
    u = rng.normal(size=(H, W))
    p1, p2 = rng.normal(size=(H, W)), rng.normal(size=(H, W))
    gx, gy = R.grad_forward(u)
    lhs = np.sum(gx * p1 + gy * p2)
    rhs = -np.sum(u * R.divergence(p1, p2))
    assert abs(lhs - rhs) < 1e-9 * (1 + abs(lhs))
    div = np.array([[K._div(p1, p2, r, c, H, W) for c in range(W)] for r in range(H)])
    np.testing.assert_allclose(div, R.divergence(p1, p2), atol=1e-12)


def test_tvl1_inner_matches_reference():
    rng = np.random.default_rng(10)
    rho_c = rng.normal(0, 0.05, (H, W)).astype(np.float32)
    gx, gy = (rng.normal(0, 0.1, (H, W)).astype(np.float32) for _ in range(2))
    g = np.ones((H, W), np.float32)
    outs = []
    for impl in (K, R):
        u1, u2 = np.zeros((H, W), np.float32), np.zeros((H, W), np.float32)
        duals = [np.zeros((H, W), np.float32) for _ in range(4)]
        impl.tvl1_inner(rho_c, gx, gy, u1, u2, *duals, 12.0, 0.3, 0.25, 25, 0.0, -1.0, tiles(), g)
        outs.append((u1, u2))
    np.testing.assert_allclose(outs[0][0], outs[1][0], atol=2e-5)
    np.testing.assert_allclose(outs[0][1], outs[1][1], atol=2e-5)


def test_aei_inner_steps_match_reference():
    rng = np.random.default_rng(11)
    coef = rng.normal(0, 0.05, (H, W, 12)).astype(np.float32)
    w1x, w1y, w2x, w2y, s = fields()
    g = np.ones((H, W), np.float32)
    res = []
    for impl in (K, R):
        ux, uy, vx, vy = (a.copy() for a in (w1x, w1y, w1x, w1y))
        duals = [np.zeros((H, W), np.float32) for _ in range(4)]
        impl.aei_inner_w(coef, 1, ux, uy, vx, vy, w2x, w2y, s, *duals, 0.2, 0.03, 0.3, 0.125, 0.001, 3, 10,
                         0.0, -1.0, tiles(), g)
        us, vs = s.copy(), s.copy()
        ds = [np.zeros((H, W), np.float32) for _ in range(2)]
        impl.aei_inner_s(coef, w1x, w1y, w2x, w2y, us, vs, *ds, 0.2, 0.3, 0.3, 0.125, 0.001, 3, 10, 0.0, -1.0,
                         tiles(), g)
        res.append((ux, uy, us))
    for a, b in zip(*res, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-4)
    assert (res[0][2] >= 0).all() and (res[0][2] <= 1).all()


def test_s_table_is_the_exact_data_term():
    i1, i2, blur = texture(seed=3), texture(seed=4), texture(seed=5)
    img1, img2 = pyr.with_gradient(i1), pyr.with_gradient(i2)
    w1x, w1y, w2x, w2y, _ = fields()
    nk = 8
    table = np.zeros((H, W, nk + 1), np.float32)
    K.aei_s_table(img1, img2, blur, w1x, w1y, w2x, w2y, 0.1, 0.2, 0.1, 0.5, 1e-3, tiles(), table)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    inner = (slice(8, -8), slice(8, -8))
    for k in (0, 3, 8):
        s = np.full((H, W), k / nk)
        r1 = b_pred_quadrature(i1, i2, w1x, w1y, w2x, w2y, s, 0.1, 0.2, n=800) - blur
        r2 = (scipy_sample(i1, xx - (0.1 + s) * w1x, yy - (0.1 + s) * w1y)
              - scipy_sample(i2, xx + (1.2 - s) * w2x, yy + (1.2 - s) * w2y))
        want = np.sqrt(r1 ** 2 + 1e-6) + 0.5 * np.sqrt(r2 ** 2 + 1e-6)
        assert np.abs(table[..., k] - want)[inner].max() < 2e-3


def test_s_table_and_search_match_reference():
    i1, i2, blur = texture(seed=3), texture(seed=4), texture(seed=5)
    img1, img2 = pyr.with_gradient(i1), pyr.with_gradient(i2)
    w1x, w1y, w2x, w2y, s = fields()
    tabs = []
    for impl in (K, R):
        t = np.zeros((H, W, 9), np.float32)
        impl.aei_s_table(img1, img2, blur, w1x, w1y, w2x, w2y, 0.1, 0.2, 0.3, 0.5, 1e-3, tiles(), t)
        tabs.append(t)
    np.testing.assert_allclose(tabs[0], tabs[1], atol=2e-5)
    g = np.ones((H, W), np.float32)
    res = []
    for impl in (K, R):
        us, vs = s.copy(), s.copy()
        ds = [np.zeros((H, W), np.float32) for _ in range(2)]
        impl.aei_inner_s_search(tabs[0], us, vs, *ds, 0.3, 0.3, 0.125, 10, 0.0, -1.0, tiles(), g)
        res.append(us)
    # the kernel's search, TV and dual steps run in float32 (vectorised), the reference in float64:
    # rounding, amplified over the 10 coupled iterations, stays far below the s grid (1/8)
    np.testing.assert_allclose(res[0], res[1], atol=1e-4)
    assert np.median(np.abs(res[0] - res[1])) < 2e-6


def test_s_search_finds_the_global_minimum():
    rng = np.random.default_rng(12)
    for _ in range(200):
        tab = rng.uniform(0, 0.1, 17)
        u = rng.uniform(-0.2, 1.2)
        inv_c = rng.uniform(0.01, 2.0)
        got = K._s_search(tab, u, inv_c)
        grid = np.linspace(0, 1, 20001)
        obj = np.interp(grid, np.linspace(0, 1, 17), tab) + 0.5 * inv_c * (grid - u) ** 2
        best = grid[np.argmin(obj)]
        def f(s, tab=tab, inv_c=inv_c, u=u):
            return np.interp(s, np.linspace(0, 1, 17), tab) + 0.5 * inv_c * (s - u) ** 2

        assert f(got) <= f(best) + 1e-9
        assert 0 <= got <= 1


def test_fusion_moves_a_wrong_band_back_to_the_generating_paths():
    """Independent: B generated by the quadrature of Eq. 7 from known paths
    and s; a band of pixels given a wrong w1 (the way a layer boundary ends
    up in the wrong place) gets the true w1 back from a neighbour 2 or 6 px
    away, with the true s; the pixels outside the band are unchanged."""
    i1, i2 = texture(seed=3), texture(seed=4)
    img1, img2 = pyr.with_gradient(i1), pyr.with_gradient(i2)
    w1 = np.array([3.0, 1.0])
    w2 = np.array([-2.0, 2.0])
    ones = np.ones((H, W))
    blur = b_pred_quadrature(i1, i2, w1[0] * ones, w1[1] * ones, w2[0] * ones, w2[1] * ones, 0.4 * ones, 0.1, 0.2,
                             n=800).astype(np.float32)
    w1x = np.full((H, W), 3.0, np.float32)
    w1y = np.full((H, W), 1.0, np.float32)
    w1x[:, 20:25] = -4.0
    w1y[:, 20:25] = 0.0
    w2x = np.full((H, W), -2.0, np.float32)
    w2y = np.full((H, W), 2.0, np.float32)
    s = np.full((H, W), 0.5, np.float32)
    rows, cols = np.nonzero(np.ones((H, W), bool)[:, 14:31])
    cols = cols + 14
    rows, cols = rows[(rows > 8) & (rows < H - 8)], cols[(rows > 8) & (rows < H - 8)]
    out = np.zeros((5, rows.size), np.float32)
    K.aei_fuse(img1, img2, blur, w1x, w1y, w2x, w2y, s, rows.astype(np.int64), cols.astype(np.int64),
               np.array([2, 6], np.int64), 0.1, 0.2, 0.5, 0.0, 1e-3, 10, 0.8, 0.002, 1e9, out)
    # the wrong path's data term at its best s, by the quadrature: one pixel's
    # B cannot rule out every wrong path, so only the band pixels where it
    # is clearly above the floor (0.002) must move
    wrong = np.min([np.abs(b_pred_quadrature(i1, i2, -4.0 * ones, 0 * ones, w2[0] * ones, w2[1] * ones,
                                             k / 10 * ones, 0.1, 0.2, n=200) - blur) for k in range(11)], axis=0)
    band = (cols >= 20) & (cols < 25)
    fixable = band & (wrong[rows, cols] > 0.004)
    assert fixable.sum() > 0.5 * band.sum()
    band = fixable
    np.testing.assert_allclose(out[0, band], 3.0)
    np.testing.assert_allclose(out[1, band], 1.0)
    np.testing.assert_allclose(out[2:4, band], np.array([[-2.0], [2.0]]) * np.ones(band.sum()))
    assert np.abs(out[4, band] - 0.4).max() <= 0.1 + 1e-6      # one grid step of s
    assert np.median(out[4, band]) == pytest.approx(0.4)
    # outside the band the paths are the generating ones already: nothing moves
    out_band = (cols < 20) | (cols >= 25)
    np.testing.assert_array_equal(out[0, out_band], 3.0)
    np.testing.assert_array_equal(out[4, out_band], 0.5)


def test_fusion_matches_reference():
    i1, i2, blur = texture(seed=3), texture(seed=4), texture(seed=5)
    img1, img2 = pyr.with_gradient(i1), pyr.with_gradient(i2)
    w1x, w1y, w2x, w2y, s = fields()
    w1x[:, 26:] += 4.0  # a jump, so that neighbours differ
    w2y[20:, :] -= 3.0
    rng = np.random.default_rng(5)
    rows = rng.integers(0, H, 60).astype(np.int64)
    cols = rng.integers(0, W, 60).astype(np.int64)
    outs = []
    for impl, cap in ((K, 1e9), (R, 1e9), (K, 0.01), (R, 0.01)):
        o = np.zeros((5, rows.size), np.float32)
        impl.aei_fuse(img1, img2, blur, w1x, w1y, w2x, w2y, s, rows, cols, np.array([2, 6], np.int64), 0.1, 0.2,
                      0.7, 0.5, 1e-3, 8, 0.8, 0.002, cap, o)
        outs.append(o)
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-5)
    np.testing.assert_allclose(outs[2], outs[3], atol=1e-5)
    assert (outs[0] != np.stack([w1x, w1y, w2x, w2y, s])[:, rows, cols]).any(axis=0).sum() > 5


def test_median_filter_matches_scipy_inside():
    rng = np.random.default_rng(13)
    u = rng.normal(size=(H, W)).astype(np.float32)
    out = np.empty_like(u)
    K.median_filter(u, 2, out)
    ref = scipy_median(u, size=5, mode="nearest")
    np.testing.assert_array_equal(out[2:-2, 2:-2], ref[2:-2, 2:-2])
    r = np.empty_like(u)
    R.median_filter(u, 2, r)
    np.testing.assert_allclose(out, r, atol=1e-7)


@pytest.mark.parametrize("tile_tol", [1e-3, -1.0])
def test_tiles_skip_a_static_region(tile_tol):
    """A tile whose data is satisfied by w = 0 converges at once; skipping it
    changes nothing measurable and visits fewer tiles."""
    h, w = 64, 96
    img = texture(h, w, seed=14)
    img3 = pyr.with_gradient(img)
    rho_c = np.zeros((h, w), np.float32)
    rho_c[:, 64:] = 0.05 * img[:, 64:]  # only the right part has a residual
    gx = np.ascontiguousarray(img3[..., 1])
    gy = np.ascontiguousarray(img3[..., 2])
    u1, u2 = np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)
    duals = [np.zeros((h, w), np.float32) for _ in range(4)]
    act = tiles(h, w)
    it, visited = K.tvl1_inner(rho_c, gx, gy, u1, u2, *duals, 12.0, 0.3, 0.25, 30, 0.0, tile_tol, act,
                               np.ones((h, w), np.float32))
    assert np.isfinite(u1).all()
    if tile_tol > 0:
        assert visited < 0.8 * it * act.size
        assert np.abs(u1[:, :40]).max() < 0.05
    else:
        assert visited == it * act.size
