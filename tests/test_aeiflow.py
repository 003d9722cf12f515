"""tv-aeiflow's API: accuracy contracts against synthetic ground truth (exact
sub-pixel shifts, the scenes' flow and occlusion), Eq. 9 against direct
look-ups, the exposure-metadata helpers against the programs' numbers, the
colour wheel against Middlebury's formula, stability on degenerate input."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from tvtools.aeiflow import (
    AEIFlow,
    InputError,
    aei_flow,
    colour_wheel,
    flow_image,
    flow_to_colour,
    gaps_from_meta,
    interpolate,
    long_gain_from_meta,
    tvl1_flow,
)
from tvtools.aeiflow.metrics import angular_error, endpoint_error, summary


def spectrum(h, w, seed=0, sigma=0.1):
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.normal(size=(h, w)))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    return f * np.exp(-(fx ** 2 + fy ** 2) / (2 * sigma ** 2))


def shifted(spec, dx, dy):
    """The periodic texture moved by (dx, dy) px, exactly (Fourier shift)."""
    h, w = spec.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    return np.real(np.fft.ifft2(spec * np.exp(-2j * np.pi * (fx * dx + fy * dy))))


def translation_triple(h, w, d, tau1=0.0, tau2=0.0, seed=0):
    """I1 at t = 0, I2 displaced by d = (dx, dy), B the average over the
    long exposure, which spans [tau1, tau1 + 1] / (1 + tau1 + tau2) of the way."""
    spec = spectrum(h, w, seed)
    total = 1 + tau1 + tau2
    ts = (tau1 + (np.arange(400) + 0.5) / 400) / total
    b = np.mean([shifted(spec, d[0] * t, d[1] * t) for t in ts], axis=0)
    return shifted(spec, 0, 0), b, shifted(spec, *d)


# -- two frames ------------------------------------------------------------------------

def test_tvl1_recovers_a_subpixel_translation():
    spec = spectrum(72, 96, 1)
    flow = tvl1_flow(shifted(spec, 0, 0), shifted(spec, 2.3, -1.6))
    inner = flow[10:-10, 10:-10]
    assert abs(np.median(inner[..., 0]) - 2.3) < 0.03
    assert abs(np.median(inner[..., 1]) + 1.6) < 0.03
    assert np.mean(endpoint_error(inner, np.array([2.3, -1.6]))) < 0.08


def test_tvl1_numba_and_numpy_backends_agree():
    spec = spectrum(32, 40, 2)
    a, b = shifted(spec, 0, 0), shifted(spec, 1.2, 0.4)
    f1 = tvl1_flow(a, b, preset="fast", warps=2, iterations=8, levels=2, median=0, tol=0.0)
    f2 = tvl1_flow(a, b, preset="fast", warps=2, iterations=8, levels=2, median=0, tol=0.0, backend="numpy")
    np.testing.assert_allclose(f1, f2, atol=2e-3)


def test_tvl1_on_middlebury_rubberwhale(shared_data):
    import imageio.v3 as iio

    from tvtools.frames.flo import read_flo, unknown_mask

    d = shared_data("middlebury_flow/RubberWhale")
    a = iio.imread(d / "frame10.png")
    b = iio.imread(d / "frame11.png")
    gt = read_flo(d / "flow10.flo")
    flow = tvl1_flow(a, b)
    ee = endpoint_error(flow, gt)[~unknown_mask(gt)].mean()
    # OpenCV DualTVL1 reaches about 0.20 px here, scikit-image's TV-L1 about 0.3
    assert ee < 0.15, ee


# -- AEI ---------------------------------------------------------------------------------

@pytest.mark.parametrize("tau", [(0.0, 0.0), (0.4, 0.1)])
def test_aei_recovers_a_translation_with_gaps(tau):
    d = (6.0, -3.5)
    i1, b, i2 = translation_triple(64, 80, d, *tau)
    res = aei_flow(i1, b, i2, tau1=tau[0], tau2=tau[1])
    total = 1 + sum(tau)
    inner = (slice(12, -12), slice(12, -12))
    want = np.array(d) / total  # px per long exposure
    # with gaps, brightness constancy only fixes s w1 + (1 - s) w2: the
    # blur term has to tell w1 from w2, and does so to about 2 %
    bound = 0.1 if total == 1 else 0.2
    assert np.mean(endpoint_error(res.w1[inner], want)) < bound
    assert np.mean(endpoint_error(res.w2[inner], want)) < bound
    assert np.mean(endpoint_error(res.forward[inner], np.array(d))) < 1.5 * bound
    assert np.mean(endpoint_error(res.backward[inner], -np.array(d))) < 1.5 * bound
    assert res.s.min() >= 0 and res.s.max() <= 1


def test_aei_square_scene_beats_two_frame_tvl1():
    """The square scene (001) at its native size: the long exposure records
    what two frames cannot see; a reduced texture draw keeps this quick."""
    from tvtools.scenes import get_scene

    sc = get_scene("square", seed=1)
    unit = 1 / 30
    i1, i2, b = sc.render(0.0), sc.render(unit), sc.exposure(0.0, unit)
    gt = sc.flow(0.0, unit)
    occ = sc.occlusion(0.0, unit).mask
    res = aei_flow(i1, b, i2)
    two = tvl1_flow(i1, i2)
    ours_all = summary(res.forward, gt)[1]
    ours_occ = summary(res.forward, gt, occ)[1]
    assert ours_all < 0.5, ours_all
    assert ours_occ < summary(two, gt, occ)[1] / 2
    assert ours_all < summary(two, gt)[1]


def test_interpolation_is_eq9():
    rng = np.random.default_rng(3)
    h, w = 30, 40
    i1, i2 = rng.random((h, w)), rng.random((h, w))
    w1 = rng.normal(0, 2, (h, w, 2)).astype(np.float32)
    w2 = rng.normal(0, 2, (h, w, 2)).astype(np.float32)
    s = rng.random((h, w)).astype(np.float32)
    tau1, tau2 = 0.3, 0.2
    yy, xx = np.mgrid[0:h, 0:w].astype(float)

    def look(img, x, y):
        return map_coordinates(img, [np.clip(y, 0, h - 1), np.clip(x, 0, w - 1)], order=1, mode="nearest")

    for t in (-0.3, 0.0, 0.25, 0.6, 1.2):
        a = look(i1, xx - (t + tau1) * w1[..., 0], yy - (t + tau1) * w1[..., 1])
        b = look(i2, xx + (1 - t + tau2) * w2[..., 0], yy + (1 - t + tau2) * w2[..., 1])
        want = np.where(t <= s, a, b)
        got = interpolate(i1, i2, w1, w2, s, t, tau1, tau2)
        np.testing.assert_allclose(got, want, atol=1e-5)
        frac = (t + tau1) / (1 + tau1 + tau2)
        got = interpolate(i1, i2, w1, w2, s, t, tau1, tau2, occlusion=False)
        np.testing.assert_allclose(got, (1 - frac) * a + frac * b, atol=1e-5)
    # the ends are the short images themselves
    np.testing.assert_allclose(interpolate(i1, i2, w1, w2, s, -tau1, tau1, tau2), i1, atol=1e-6)
    np.testing.assert_allclose(interpolate(i1, i2, w1, w2, s, 1 + tau2, tau1, tau2), i2, atol=1e-6)
    rgb = np.stack([i1, i1 * 0.5, 1 - i1], -1)
    out = interpolate(rgb, rgb, w1, w2, s, 0.4)
    assert out.shape == rgb.shape


def test_interpolated_frames_track_the_scene():
    """Eq. 9 with the estimated paths lands closer to the true middle frame
    than either short image does."""
    from tvtools.scenes import get_scene

    sc = get_scene("translate", width=128, height=96, object_width=48, object_height=36, speed=10, seed=2)
    unit = 1 / 30
    i1, i2, b = sc.render(0.0), sc.render(unit), sc.exposure(0.0, unit)
    res = aei_flow(i1, b, i2)
    mid = sc.render(unit / 2)
    ssd = float(np.sum((res.interpolate(i1, i2, 0.5) - mid) ** 2))
    assert ssd < 0.25 * min(np.sum((i1 - mid) ** 2), np.sum((i2 - mid) ** 2))


# -- metadata ---------------------------------------------------------------------------

def test_gaps_and_gain_from_the_alternate_program():
    from tvtools.drivers import Alternate

    prog = Alternate(short=6.02e-3, long=39.65e-3, gaps=(27.31e-3, 0.48e-3))
    s1, lg = prog.exposures(0)
    s2 = prog.exposures(1)[0]

    class M:  # FrameMeta-like
        def __init__(self, e):
            self.t_start, self.t_end, self.gain = e.t_start, e.t_end, e.gain

    tau1, tau2 = gaps_from_meta(M(s1), M(lg), M(s2))
    assert tau1 == pytest.approx((27.31e-3 + 6.02e-3 / 2) / 39.65e-3, rel=1e-9)
    assert tau2 == pytest.approx((0.48e-3 + 6.02e-3 / 2) / 39.65e-3, rel=1e-9)
    assert long_gain_from_meta(M(s1), M(lg), M(s2)) == pytest.approx(1.0, rel=1e-12)
    plain = Alternate(compensate_gain=False)
    a, b = plain.exposures(0)
    c = plain.exposures(1)[0]
    assert long_gain_from_meta(M(a), M(b), M(c)) == pytest.approx(6.02 / 39.65, rel=1e-9)
    with pytest.raises(InputError):
        gaps_from_meta(M(lg), M(s1), M(s2))


# -- colour coding ---------------------------------------------------------------------------

def test_colour_wheel_is_middleburys():
    wheel = colour_wheel()
    assert wheel.shape == (55, 3)
    # hand-evaluated from Middlebury's colorcode.cpp ramps (RY 15, YG 6, GC 4, CB 11, BM 13, MR 6)
    np.testing.assert_array_equal(wheel[0], [255, 0, 0])
    np.testing.assert_array_equal(wheel[15], [255, 255, 0])
    np.testing.assert_array_equal(wheel[21], [0, 255, 0])
    np.testing.assert_array_equal(wheel[27], [0, 209, 255])
    np.testing.assert_array_equal(wheel[49], [255, 0, 255])
    f = np.array([[[0, 0], [4, 0], [-4, 0], [0, -4], [np.nan, 0], [2, 0]]], float)
    img = flow_to_colour(f, max_flow=4)
    np.testing.assert_array_equal(img[0, 0], [255, 255, 255])  # no motion: white
    np.testing.assert_array_equal(img[0, 1], [255, 0, 0])  # right, saturated: red
    np.testing.assert_array_equal(img[0, 2], [0, 209, 255])  # left: wheel index 27
    np.testing.assert_array_equal(img[0, 3], [88, 0, 255])  # up: between 40 and 41
    np.testing.assert_array_equal(img[0, 4], [0, 0, 0])  # unknown: black
    np.testing.assert_array_equal(img[0, 5], [255, 127, 127])  # half magnitude: half-way to white


def test_flow_image_draws_arrows_along_the_flow():
    f = np.zeros((48, 64, 2))
    f[..., 0] = 3.0
    plain = flow_to_colour(f)
    img = flow_image(f, arrows=16)
    changed = np.any(img != plain, axis=-1)
    rows = np.flatnonzero(changed.any(axis=1))
    assert set(rows) >= {8, 24, 40}  # every arrow row
    # shafts are horizontal: long runs along rows 8 and 24
    assert changed[8].sum() >= 3 * 10 and changed[24].sum() >= 3 * 10


# -- stability -----------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["constant", "untextured", "saturated", "noise", "tiny"])
def test_degenerate_inputs_give_finite_fields_quickly(kind):
    rng = np.random.default_rng(4)
    h, w = (5, 3) if kind == "tiny" else (48, 64)
    if kind == "constant":
        imgs = [np.full((h, w), 0.5)] * 3
    elif kind == "untextured":
        yy, xx = np.mgrid[0:h, 0:w]
        imgs = [0.2 + 0.005 * xx, 0.2 + 0.005 * (xx - 1), 0.2 + 0.005 * (xx - 2)]
    elif kind == "saturated":
        base = np.ones((h, w))
        base[10:20, 10:30] = 0.3
        imgs = [base, np.minimum(base * 3, 1), np.roll(base, 2, 1)]
    elif kind == "noise":
        imgs = [rng.random((h, w)) for _ in range(3)]
    else:
        imgs = [rng.random((h, w)) for _ in range(3)]
    t = time.perf_counter()
    res = aei_flow(*imgs, preset="fast")
    f2 = tvl1_flow(imgs[0], imgs[2], preset="fast")
    assert time.perf_counter() - t < 20
    for a in (res.w1, res.w2, res.s, res.forward, res.backward, f2):
        assert np.isfinite(a).all()
    if kind == "constant":
        assert np.abs(res.forward).max() == 0 and np.abs(f2).max() == 0


def test_large_motion_is_found_by_the_long_exposure():
    """30 px per long exposure: depth from --max-motion, the blur records the path."""
    d = (30.0, 0.0)
    i1, b, i2 = translation_triple(128, 160, d, seed=5)
    res = aei_flow(i1, b, i2, max_motion=30)
    inner = (slice(16, -16), slice(36, -36))
    assert np.median(endpoint_error(res.forward[inner], np.array(d))) < 0.3


def test_bad_input_is_a_clear_error():
    a = np.zeros((20, 30))
    bad = a.copy()
    bad[3, 4] = np.nan
    with pytest.raises(InputError, match="NaN/Inf"):
        aei_flow(a, bad, a)
    inf = a.copy()
    inf[0, 0] = np.inf
    with pytest.raises(InputError, match="NaN/Inf"):
        tvl1_flow(inf, a)
    with pytest.raises(InputError, match="differ in size"):
        tvl1_flow(a, np.zeros((20, 31)))
    with pytest.raises(InputError, match="image"):
        tvl1_flow(np.zeros((4, 5, 2)), np.zeros((4, 5, 2)))
    with pytest.raises(InputError, match="preset"):
        tvl1_flow(a, a, preset="slow")
    with pytest.raises(InputError, match="alpha"):
        aei_flow(a, a, a, alpha=-1)
    with pytest.raises(InputError, match="tau1"):
        aei_flow(a, a, a, tau1=-0.5)
    assert issubclass(InputError, ValueError)


def test_metrics_closed_forms():
    f = np.array([[[1.0, 0.0]]])
    g = np.array([[[0.0, 1.0]]])
    assert endpoint_error(f, g)[0, 0] == pytest.approx(np.sqrt(2))
    # (1, 0, 1) vs (0, 1, 1): cos = 1 / 2 -> 60 degrees
    assert angular_error(f, g)[0, 0] == pytest.approx(60.0)
    assert isinstance(AEIFlow, type)


# -- goals (make stress) ------------------------------------------------------------------

@pytest.mark.stress
def test_goal_square_five_draws_beats_the_two_frame_bound():
    """Issue 7's square goal over 5 texture draws: <= 1.35 deg / 0.37 px over
    all pixels (what the best peer reaches with the midpoint frame), accurate preset."""
    from tvtools.scenes import get_scene

    maes, mees = [], []
    for seed in range(5):
        sc = get_scene("square", seed=seed)
        unit = 1 / 30
        res = aei_flow(sc.render(0.0), sc.exposure(0.0, unit), sc.render(unit), preset="accurate")
        a, e = summary(res.forward, sc.flow(0.0, unit))
        maes.append(a)
        mees.append(e)
    assert np.mean(mees) <= 0.37, mees
    assert np.mean(maes) <= 1.35, maes


@pytest.mark.stress
def test_square_occluded_pixels_with_fusion():
    """Occluded pixels of square over 5 draws, accurate preset (neighbour
    fusion, plain TV, then the occlusion post-pass): issue 7's goal, 1.0 px
    on the occluded pixels (the two-frame peers 5.7-8.6 px; the solve alone
    1.5-1.6 px: on some draws it ends in a local minimum with the layers
    swapped in the unseen parts of the paths, docs/AEIFLOW.md), and the
    all-pixel goal 0.37 px."""
    from tvtools.scenes import get_scene

    occ_ee, all_ee = [], []
    for seed in range(5):
        sc = get_scene("square", seed=seed)
        unit = 1 / 30
        res = aei_flow(sc.render(0.0), sc.exposure(0.0, unit), sc.render(unit), preset="accurate")
        occ_ee.append(summary(res.forward, sc.flow(0.0, unit), sc.occlusion(0.0, unit).mask)[1])
        all_ee.append(summary(res.forward, sc.flow(0.0, unit))[1])
    assert np.mean(occ_ee) <= 1.0, occ_ee
    assert np.mean(all_ee) <= 0.37, all_ee


@pytest.mark.stress
def test_goal_large_motion_translate():
    """translate (30 px per long exposure, occlusion): the two-frame peers
    miss the object (about 3.6 px); the long exposure records the path:
    issue 7's goal, 0.8 px (accurate with the occlusion post-pass)."""
    from tvtools.scenes import get_scene

    mees = []
    for seed in range(5):
        sc = get_scene("translate", seed=seed)
        unit = 1 / 30
        res = aei_flow(sc.render(0.0), sc.exposure(0.0, unit), sc.render(unit), preset="accurate")
        mees.append(summary(res.forward, sc.flow(0.0, unit))[1])
    assert np.mean(mees) <= 0.8, mees


@pytest.mark.stress
def test_goal_middlebury_mean_below_020(shared_data):
    import imageio.v3 as iio

    from tvtools.frames.flo import read_flo, unknown_mask

    ees = []
    for seq in ("Grove2", "Hydrangea", "RubberWhale", "Venus"):
        d = shared_data(f"middlebury_flow/{seq}")
        gt = read_flo(d / "flow10.flo")
        flow = tvl1_flow(iio.imread(d / "frame10.png"), iio.imread(d / "frame11.png"))
        ees.append(endpoint_error(flow, gt)[~unknown_mask(gt)].mean())
    assert np.mean(ees) <= 0.20, ees
