"""The fast exposure paths of tvtools.scenes: each Numba kernel against its numpy/scipy counterpart, and the
exposures against an independent composite Gauss-Legendre time average (and the generic Romberg path).

References are independent of the code under test: scipy.special, the shapes' and textures' numpy
methods (the scene's own definition of its pixel response), ``render_many`` sampled by Gauss-Legendre.
Several cases are regressions found by randomised sweeps (named after what broke).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.special import ndtr, owens_t

from tvtools.scenes import HALF_LSB16, get_scene

K = pytest.importorskip("tvtools.scenes._kernels")  # numba


def _gl_average(scene, t0, t1, panels, roi=None, nodes=10):
    """Composite Gauss-Legendre time average of ``render_many`` (independent of the exposure code)."""
    x, w = leggauss(nodes)
    edges = np.linspace(t0, t1, panels + 1)
    acc = 0.0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        ts = 0.5 * (a + b) + 0.5 * (b - a) * x
        acc = acc + np.tensordot(w * 0.5 * (b - a), scene.render_many(ts, roi=roi), axes=(0, 0))
    return acc / (t1 - t0)


def _check(scene, t0, t1, panels=128, roi=None, romberg=False):
    """Fast exposure within tol of the reference, its estimate bounding the true error; returns the info."""
    img, info = scene.exposure(t0, t1, info=True, roi=roi)
    ref = _gl_average(scene, t0, t1, panels, roi=roi)
    err = float(np.abs(img - ref).max())
    assert info.converged and info.method in ("mixed", "analytic"), info
    assert err <= HALF_LSB16, (err, info)
    assert err <= info.error + 1e-8, (err, info)
    assert img.min() >= 0.0 and img.max() <= 1.0
    if romberg:  # the generic path agrees too (both within tol of the truth)
        scene._fast = False
        try:
            slow = scene.exposure(t0, t1, roi=roi)
        finally:
            scene._fast = True
        assert np.abs(img - slow).max() <= 2 * HALF_LSB16
    return info


# --------------------------------------------------------------------------- scalar kernels


def test_owens_t_and_ndtr_match_scipy():
    rng = np.random.default_rng(1)
    h = np.concatenate([rng.uniform(0, 12, 3000), rng.uniform(0, 1e-3, 300), [0.0, 1e-300, 40.0]])
    a = np.concatenate([np.tan(rng.uniform(-1.5707, 1.5707, 3000)), rng.uniform(-1e5, 1e5, 300), [3.0, 1e300, 0.5]])
    ours = np.array([K.owens_t(hh, aa) for hh, aa in zip(h, a, strict=True)])
    np.testing.assert_allclose(ours, owens_t(h, a), rtol=0, atol=2e-14)
    # the cheap far-end form used along polygon edges
    s = np.concatenate([rng.uniform(9, 60, 500), -rng.uniform(9, 60, 500)])
    hh = rng.uniform(1e-6, 9, 1000)
    far = np.array([K._owens_edge(x, y) for x, y in zip(hh, s, strict=True)])
    np.testing.assert_allclose(far, owens_t(hh, s / hh), rtol=1e-14, atol=1e-17)
    z = np.linspace(-40, 40, 2001)
    np.testing.assert_allclose([K.ndtr(v) for v in z], ndtr(z), rtol=1e-13, atol=1e-300)


SHAPES = ["fan", "star", "windmill", "stopmotion", "translate", "square", "fence", "static-mover"]


@pytest.mark.parametrize("name", SHAPES)
def test_coverage_kernel_matches_the_shape(name):
    """Compiled coverage of every encodable scene shape = ``Shape.coverage`` (random and near-outline points)."""
    from tvtools.scenes.rigid import encode_shape

    scene = get_scene(name, width=96, height=80)
    rng = np.random.default_rng(2)
    checked = 0
    for layer in scene.layers[1:]:
        terms = encode_shape(layer.shape)
        assert terms is not None
        u, v = rng.uniform(-60, 60, (2, 6000))
        near = np.abs(layer.shape.sdf(u, v)) < 4
        u = np.concatenate([u, u[near] + rng.normal(0, 0.3, near.sum())])
        v = np.concatenate([v, v[near] + rng.normal(0, 0.3, near.sum())])
        ref = layer.shape.coverage(u, v, scene.sigma)
        shp = terms.packed(np.ones(len(terms.leaves), bool), np.zeros(len(terms.leaves), bool))
        ours = K.coverage_points(u, v, 3, shp, terms.par, terms.E, scene.sigma)
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)
        assert ((ref > 0.01) & (ref < 0.99)).sum() > 50  # the outline was really sampled
        checked += 1
    assert checked >= 1


def test_texture_tables_match_the_texture():
    from tvtools.scenes.texture import SinTexture, psf_gain

    tex = SinTexture(9, channels=3, mean=(0.5, 0.4, 0.6), contrast=0.3)
    sigma = 0.5
    th = np.array([0.0, 0.7, -2.1])
    tx, ty = np.array([3.0, -10.5, 200.0]), np.array([0.5, 7.0, -40.0])
    x0, nx, y0, ny = 10.5, 37, -3.5, 29
    UW, VT = K.texture_tables(tex.freqs[:, 0].copy(), tex.freqs[:, 1].copy(),
                              np.ascontiguousarray(tex.coef * psf_gain(tex.freqs, sigma)[:, None]), th, tx, ty,
                              x0, nx, y0, ny)
    ours = tex.mean + np.einsum("jrck,jxk->jrxc", UW, VT).real
    ref = tex.grid(x0 + np.arange(nx), y0 + np.arange(ny), tx, ty, th, sigma)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)


def test_droplet_composite_matches_render():
    scene = get_scene("droplets", width=80, height=64, count=60, min_radius=2.0, max_radius=4.0, color=True)
    cands = np.arange(scene.r.size)
    val = np.zeros(3)
    hits = 0
    for t in (0.1, 0.37, 1.234):
        img = scene.render(t)
        bg = scene._background((0, 64, 0, 80))
        for r in range(0, 64, 3):
            for c in range(0, 80, 3):
                K._droplet_value(t, c + 0.5, r + 0.5, cands, 0, cands.size, scene.x0, scene.u, scene.ytop, scene.v0,
                                 scene.phase, scene.period, scene.r, np.ascontiguousarray(scene.col), scene.g,
                                 scene.sigma, bg[r, c].astype(float), val)
                np.testing.assert_allclose(bg[r, c] + val, img[r, c], rtol=0, atol=1e-12)
                hits += np.abs(val).max() > 1e-3
    assert hits > 20


@pytest.mark.parametrize("name", ["fan", "windmill", "star"])
def test_path_table_is_conservative(name):
    """Cells marked outside/inside have coverage 0/1 within the tail bound everywhere; single-line cells
    have exactly the edge function of their line (random points inside each cell, against Shape.coverage)."""
    from tvtools.scenes.rigid import CELL, CUT, LINE0, RigidExposure

    scene = get_scene(name)  # default size: the windmill's blades are wide enough for inside cells
    rig = RigidExposure.build(scene)
    tab, terms = rig.table, rig.terms
    layer = scene.layers[-1]
    rng = np.random.default_rng(3)
    b = rng.integers(0, tab.band_m.size, 4000)
    j = (rng.random(4000) * tab.band_m[b]).astype(int)
    code = tab.cell_state[tab.band_off[b] + j]
    rho = (b + rng.random(4000)) * CELL
    psi = (j + rng.random(4000)) * tab.band_cell[b]
    u, v = rho * np.cos(psi), rho * np.sin(psi)
    # coverage of the moving terms only (a hub on the axis is handled apart), from the shapes' own numpy code
    from tvtools.scenes.shapes import _fold

    keep = np.ones_like(u)
    for (prim, nfold, du, dv), inv in zip(terms.leaves, rig.use_inv, strict=True):
        if not inv:
            fu, fv = _fold(u, v, nfold) if nfold else (u, v)
            keep *= 1 - prim.coverage(fu - du, fv - dv, scene.sigma)
    cov = 1 - keep
    assert layer.shape is not None
    tail = 2 * math.exp(-CUT**2 / 2)
    assert np.all(cov[code == 0] <= tail) and np.all(cov[code == 1] >= 1 - tail)
    assert (code == 0).sum() > 100 and (code == 1).sum() > 50
    line = code >= LINE0
    assert line.sum() > 100
    lp = tab.lines[code[line] - LINE0]
    d = lp[:, 0] * u[line] + lp[:, 1] * v[line] - lp[:, 2]
    cut = 6 * scene.sigma  # rectangles: shapes.edge is exactly 0 / 1 beyond CUTOFF sigma
    edge = np.where(lp[:, 3] != 0, np.where(np.abs(d) < cut, ndtr(-d / scene.sigma), (d < 0) * 1.0),
                    ndtr(-d / scene.sigma))
    np.testing.assert_allclose(edge, cov[line], rtol=0, atol=1e-11)


# --------------------------------------------------------------------------- exposures


ROTATING = [
    ("fan hold", "fan", dict(width=56, height=48), 1.6, 1.6 + 1.9e-3, True),
    ("fan long", "fan", dict(width=48, height=40), 1.7, 1.72, False),
    ("fan rest to spin-up (tau standing still)", "fan", dict(width=48, height=40), 0.24, 0.255, False),
    ("fan reversed, colour", "fan", dict(width=32, height=32, rps=-12.0, up=0.3, color=True), 3.2956, 3.2960,
     False),
    ("windmill near-hub kink", "windmill", dict(width=40, height=54, rotation=120.0, blades=3), 1.09496,
     1.09496 + 0.02268, True),
    ("windmill colour", "windmill", dict(width=40, height=32, rotation=-30, color=True), 0.2, 0.212, False),
    ("star", "star", dict(width=48, height=48, rps=3.0, points=7), 0.1, 0.13, False),
    ("star at rest", "star", dict(width=32, height=32, rps=0.0), 0.1, 0.2, False),
    ("fence", "fence", dict(width=64, height=16, bar_width=4, spacing=16, color=True), 0.03, 0.03 + 1 / 60, False),
    ("fence backwards", "fence", dict(width=64, height=16, shift=-2.0), 0.03, 0.05, False),
]


@pytest.mark.parametrize("label,name,params,t0,t1,romberg", ROTATING, ids=[c[0] for c in ROTATING])
def test_rigid_fast_path_meets_the_bound(label, name, params, t0, t1, romberg):
    scene = get_scene(name, **params)
    from tvtools.scenes.rigid import RigidExposure

    assert RigidExposure.build(scene) is not None  # the fast path is what is tested
    _check(scene, t0, t1, panels=320 if t1 - t0 > 0.015 else 96, romberg=romberg)


DROPLETS = [
    ("short", dict(width=64, height=56, count=40), 0.4, 0.4 + 1.9e-3, None),
    ("long, colour", dict(width=48, height=48, count=30, color=True), 0.4, 0.42, None),
    # one pixel whose profile deviates from a line by an S-curve vanishing at 0, 1/2 and 1: 1 vs 2 panels agree
    ("S-shaped profile (MIN_PANELS)", dict(), 1.5, 1.5005, (154, 90, 1, 1)),
    # a droplet passing 0.01 px from the pixel centre: a near-kink, split at the exact closest approach
    ("closest approach", dict(), 1.5, 1.52, (98, 18, 1, 1)),
]


@pytest.mark.parametrize("label,params,t0,t1,roi", DROPLETS, ids=[c[0] for c in DROPLETS])
def test_droplet_fast_path_meets_the_bound(label, params, t0, t1, roi):
    scene = get_scene("droplets", **params)
    _check(scene, t0, t1, panels=2000 if roi else 160, roi=roi, romberg=label == "short")


def test_fast_path_roi_integral_windows_and_codes():
    scene = get_scene("fan", width=72, height=60, color=True)
    t0, t1 = 1.6, 1.6 + 4e-3
    full, info = scene.exposure(t0, t1, info=True)
    roi = (7, 11, 40, 30)
    part = scene.exposure(t0, t1, roi=roi)
    assert np.abs(part - full[11:41, 7:47]).max() <= 2 * info.error + 1e-12
    integ = scene.exposure(t0, t1, integral=True)
    np.testing.assert_allclose(integ, full * (t1 - t0), rtol=1e-12)
    # sub-exposures add up to the whole (what the replay driver relies on)
    edges = np.linspace(t0, t1, 4)
    parts = sum(scene.exposure(a, b, integral=True) for a, b in zip(edges[:-1], edges[1:], strict=True))
    assert np.abs(parts - integ).max() <= 2 * HALF_LSB16 * (t1 - t0)
    coded = scene.exposure_coded(t0, t1 - t0, "0110")
    a, b = t0 + (t1 - t0) / 4, t0 + 3 * (t1 - t0) / 4
    assert np.abs(coded - scene.exposure(a, b)).max() <= 1e-12


def test_fast_path_does_less_work():
    """Fewer time samples than the generic Romberg path (deterministic counts): far fewer for rotation (per-pixel
    resolution, exact constant runs), somewhat fewer for droplets (whose gain is mostly cheaper samples)."""
    for name, params, t0, t1, factor in (("fan", dict(width=64, height=56), 1.6, 1.62, 3.0),
                                         ("droplets", dict(width=64, height=64, count=80), 0.5, 0.52, 1.2)):
        scene = get_scene(name, **params)
        _, fast = scene.exposure(t0, t1, info=True)
        scene._fast = False
        _, slow = scene.exposure(t0, t1, info=True)
        assert fast.mean_samples * factor < slow.mean_samples, (name, fast, slow)


def test_kernels_import_lazily():
    """``import tvtools.scenes`` must not import numba (tv-capture --list-scenes and --help stay fast)."""
    import subprocess
    import sys

    code = "import sys, tvtools.scenes; from tvtools.scenes import get_scene; get_scene('fan').render(0.1); " \
           "print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
