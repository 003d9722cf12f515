"""Synthetic scenes: closed forms, quadrature bounds, ground-truth flow and occlusion, registry.

Every reference here is computed independently of the code under test
(scipy.integrate.quad, composite Gauss-Legendre, brute-force grids,
geometry written out in the test).
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy.integrate import quad
from scipy.ndimage import binary_dilation, map_coordinates

from tvtools.scenes import (
    HALF_LSB16,
    SceneError,
    code_windows,
    get_scene,
    list_scenes,
    parse_assignments,
    parse_duration,
    scene_info,
)

# --------------------------------------------------------------------------- grating closed form


def _grating_quad(x, t0, t1, lam=16.0, v=100.0):
    """Time average of 0.5 + 0.4 sin(2 pi (x - v t) / lam) over [t0, t1] by adaptive quadrature."""
    val, _ = quad(lambda t: 0.5 + 0.4 * np.sin(2 * np.pi * (x - v * t) / lam), t0, t1, epsabs=1e-13, epsrel=1e-13,
                  limit=200)
    return val / (t1 - t0)


@pytest.mark.parametrize("t0,t1", [(0.0, 1.9e-3), (0.0137, 0.0137 + 1 / 60), (1.0, 1.16), (123.456, 123.4567), (-0.3, 0.9)])
def test_grating_exposure_is_its_closed_form(t0, t1):
    scene = get_scene("grating", width=64, height=4)
    img = scene.exposure(t0, t1).astype(np.float32)  # float32 output, as a driver writes it
    assert img.shape == (4, 64)
    for col in (0, 5, 17, 40, 63):
        ref = _grating_quad(col + 0.5, t0, t1)
        assert abs(float(img[2, col]) - ref) < 1e-6
    assert np.all(img == img[0])  # vertical bars


def test_grating_point_sample_and_integral():
    scene = get_scene("grating", width=32, height=2)
    x = np.arange(32) + 0.5
    t = 0.0123
    np.testing.assert_allclose(scene.render(t)[0], 0.5 + 0.4 * np.sin(2 * np.pi * (x - 100 * t) / 16), atol=1e-15)
    integ = scene.exposure(0.01, 0.03, integral=True)
    ref = np.array([quad(lambda s, xx=xx: 0.5 + 0.4 * np.sin(2 * np.pi * (xx - 100 * s) / 16), 0.01, 0.03)[0] for xx in x[:6]])
    np.testing.assert_allclose(integ[0, :6], ref, atol=1e-9)


def test_grating_alternate_program_with_gaps():
    """001's timing: short 6.02 ms, gap 27.31 ms, long 39.65 ms, gap 0.48 ms, repeated."""
    scene = get_scene("grating", width=48, height=2)
    t = 0.05
    for _ in range(3):
        for length, gap in ((6.02e-3, 27.31e-3), (39.65e-3, 0.48e-3)):
            img = scene.exposure(t, t + length).astype(np.float32)
            for col in (3, 20, 47):
                assert abs(float(img[1, col]) - _grating_quad(col + 0.5, t, t + length)) < 1e-6
            t += length + gap


@pytest.mark.parametrize("code", ["0011", "0101", "1001", "1110", "1", "10000001"])
def test_grating_coded_exposure(code):
    scene = get_scene("grating", width=40, height=2, speed=230.0)
    t0, frame = 0.2, 16.7e-3
    n = len(code)
    img = scene.exposure_coded(t0, frame, code).astype(np.float32)
    integ = scene.exposure_coded(t0, frame, code, integral=True)
    for col in (0, 11, 39):
        x = col + 0.5
        slots = [(t0 + i * frame / n, t0 + (i + 1) * frame / n) for i, b in enumerate(code) if b == "1"]
        parts = [_grating_quad(x, a, b, v=230.0) * (b - a) for a, b in slots]
        total = sum(b - a for a, b in slots)
        assert abs(float(img[0, col]) - sum(parts) / total) < 1e-6
        assert abs(float(integ[0, col]) - sum(parts)) < 1e-9


def test_windows_with_gaps_average_and_errors():
    scene = get_scene("grating", width=16, height=1)
    wins = [(0.0, 0.004), (0.01, 0.013), (0.02, 0.02)]  # a zero-length window is ignored
    img = scene.exposure_windows(wins)
    for col in (0, 7):
        num = sum(_grating_quad(col + 0.5, a, b) * (b - a) for a, b in wins if b > a)
        assert abs(img[0, col] - num / 0.007) < 1e-12
    with pytest.raises(SceneError):
        scene.exposure_windows([(0.0, 0.0)])
    with pytest.raises(SceneError):
        scene.exposure(0.2, 0.1)
    assert code_windows(0.0, 4.0, "0110") == [(1.0, 3.0)]
    assert code_windows(1.0, 4.0, [1, 0, 0, 1]) == [(1.0, 2.0), (4.0, 5.0)]
    with pytest.raises(SceneError):
        code_windows(0.0, 1.0, "01x")


# --------------------------------------------------------------------------- flicker closed form


@pytest.mark.parametrize("waveform", ["sine", "mains", "square"])
def test_flicker_exposure_is_exact(waveform):
    scene = get_scene("flicker", width=24, height=16, waveform=waveform, freq=100.0, depth=0.7, duty=0.3)
    tex = scene.render(0.0) / scene.illumination(0.0)  # the static texture

    def lamp(t):
        f, d = 100.0, 0.7
        if waveform == "sine":
            w = 0.5 * (1 + np.cos(2 * np.pi * f * t))
        elif waveform == "mains":
            w = abs(np.sin(np.pi * f * t))
        else:
            w = 1.0 if (f * t) % 1.0 < 0.3 else 0.0
        return 1 - d + d * w

    for t0, t1 in [(0.0, 0.0019), (0.0123, 0.0123 + 1 / 60), (0.5, 0.5371)]:
        pts = np.linspace(t0, t1, 200) if waveform == "square" else None
        ref = quad(lamp, t0, t1, points=pts, limit=500, epsabs=1e-13)[0] / (t1 - t0)
        np.testing.assert_allclose(scene.exposure(t0, t1), tex * ref, atol=1e-9)


# --------------------------------------------------------------------------- supersampling bounds


def _gauss_reference(scene, t0, t1, panels=96, nodes=10):
    """Composite Gauss-Legendre time average: an independent, much finer rule."""
    x, w = leggauss(nodes)
    edges = np.linspace(t0, t1, panels + 1)
    acc = 0.0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        ts = 0.5 * (a + b) + 0.5 * (b - a) * x
        acc = acc + np.tensordot(w * 0.5 * (b - a), scene.render_many(ts), axes=(0, 0))
    return acc / (t1 - t0)


CONVERGENCE = [
    ("square", dict(width=72, height=56, side=24, unit=0.01), 0.31, 0.31 + 0.004),
    ("translate", dict(width=72, height=56, object_width=30, object_height=22, unit=0.02), 0.1, 0.112),
    ("star", dict(width=56, height=56), 0.05, 0.05 + 1 / 150),
    ("windmill", dict(width=64, height=56, rotation=20), 0.2, 0.2 + 1 / 30),
    ("fan", dict(width=48, height=48, rps=6.0), 0.9, 0.9 + 1 / 500),
    ("fence", dict(width=64, height=24, bar_width=4, spacing=16), 0.03, 0.03 + 1 / 60),
    ("droplets", dict(width=48, height=48, count=30), 0.4, 0.4 + 1 / 400),
    ("stopmotion", dict(width=80, height=56, color=True), 0.29, 0.29 + 1 / 24),
    ("static-mover", dict(width=64, height=48, speed=400), 0.0, 0.01),
]


@pytest.mark.parametrize("name,params,t0,t1", CONVERGENCE, ids=[c[0] for c in CONVERGENCE])
def test_supersampled_exposure_converges_to_the_bound(name, params, t0, t1):
    scene = get_scene(name, **params)
    ref = _gauss_reference(scene, t0, t1)
    errs = []
    for n in (4, 16, 64):
        img = scene.exposure(t0, t1, samples=n)
        errs.append(np.abs(img - ref).max())
    # more samples, smaller error (the coarse rules must be visibly worse than the bound)
    assert errs[0] > errs[-1]
    assert errs[-1] <= max(errs[1], 1e-12)
    img, info = scene.exposure(t0, t1, info=True)
    actual = np.abs(img - ref).max()
    assert info.converged and info.method in ("romberg", "mixed")
    assert actual <= HALF_LSB16, (actual, info)
    assert info.error <= HALF_LSB16
    # the recorded estimate bounds the true error (for the fine fixed rule too; 1e-8: the reference's accuracy)
    assert actual <= info.error + 1e-8
    fine, finfo = scene.exposure(t0, t1, samples=64, info=True)
    assert np.abs(fine - ref).max() <= finfo.error + 1e-8
    assert img.min() >= 0 and img.max() <= 1


def test_coarse_rule_error_is_detected():
    """A fixed 4-panel rule on a fast edge misses the bound, and its error estimate says so."""
    scene = get_scene("square", width=64, height=48, side=20, unit=0.002)
    ref = _gauss_reference(scene, 0.1, 0.104)
    img, info = scene.exposure(0.1, 0.104, samples=4, info=True)
    assert np.abs(img - ref).max() > 10 * HALF_LSB16
    assert not info.converged and info.error > HALF_LSB16


def test_sub_exposures_sum_to_the_long_exposure():
    """What the replay driver will rely on: integrals are additive over adjacent windows."""
    scene = get_scene("windmill", width=64, height=48, rotation=30)
    edges = np.linspace(0.1, 0.1 + 1 / 30, 5)
    parts = sum(scene.exposure(a, b, integral=True) for a, b in zip(edges[:-1], edges[1:], strict=True))
    whole = scene.exposure(edges[0], edges[-1], integral=True)
    assert np.abs(parts - whole).max() <= 2 * HALF_LSB16 * (edges[-1] - edges[0])


def test_roi_matches_the_full_frame():
    scene = get_scene("translate", width=96, height=64, unit=0.01)
    roi = (10, 5, 50, 40)
    np.testing.assert_allclose(scene.render(0.13, roi=roi), scene.render(0.13)[5:45, 10:60], atol=1e-12)
    full = scene.exposure(0.1, 0.11)
    np.testing.assert_allclose(scene.exposure(0.1, 0.11, roi=roi), full[5:45, 10:60], atol=2 * HALF_LSB16)
    np.testing.assert_allclose(scene.flow(0.1, 0.11, roi=roi), scene.flow(0.1, 0.11)[5:45, 10:60])
    with pytest.raises(SceneError):
        scene.render(0.0, roi=(90, 0, 10, 10))


# --------------------------------------------------------------------------- ground-truth flow


FLOW = [
    ("square", dict(), 0.3, 0.3 + 0.7 / 30),
    ("translate", dict(), 0.01, 0.01 + 0.83 / 30),
    ("windmill", dict(rotation=40), 0.1, 0.1 + 1 / 30),
    ("fan", dict(), 1.5, 1.5007),
    ("stopmotion", dict(color=True), 0.5, 0.537),
    ("droplets", dict(min_radius=4.0, max_radius=6.0), 0.3, 0.304),
]


@pytest.mark.parametrize("name,params,t0,t1", FLOW, ids=[f[0] for f in FLOW])
def test_warping_by_the_flow_reproduces_the_next_frame(name, params, t0, t1):
    """Backward-warp the t0 frame by flow(t1 -> t0): equals the t1 frame where nothing was disoccluded.

    Tolerance: the textures are band-limited below 0.2 cycles/px, so cubic-spline interpolation of
    the t0 frame is accurate to about 2e-3; boundary pixels (which blend two surfaces) and two pixels
    around them (where the spline rings on the steep outline) are excluded.
    """
    scene = get_scene(name, **params)
    f0, f1 = scene.render(t0), scene.render(t1)
    back = scene.flow(t1, t0)
    occ = scene.occlusion(t1, t0)
    h, w = scene.height, scene.width
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    coords = [yy + back[..., 1], xx + back[..., 0]]
    if f0.ndim == 3:
        warped = np.stack([map_coordinates(f0[..., c], coords, order=3, mode="nearest") for c in range(3)], -1)
    else:
        warped = map_coordinates(f0, coords, order=3, mode="nearest")
    src_mixed = map_coordinates(scene.mixed(t0).astype(float), coords, order=0, mode="nearest") > 0
    bad = binary_dilation(occ.mask | occ.outside | scene.mixed(t1) | src_mixed, iterations=2)
    ok = ~bad
    assert ok.mean() > 0.5
    err = np.abs(warped - f1)[ok]
    assert err.max() < 5e-3
    assert err.mean() < 1e-4
    # the moving part is really tested: the flow is not zero on many valid pixels
    assert (np.hypot(back[..., 0], back[..., 1])[ok] > 0.5).mean() > 0.01
    # and the test can fail: ignoring the flow breaks it
    if name != "droplets":
        assert np.abs(f0 - f1)[ok].max() > 0.05


def test_flow_values_match_the_motion():
    sq = get_scene("square", unit=0.05, fg_speed=7.0, bg_speed=-4.0)
    fl = sq.flow(0.0, 0.1)  # two time units
    centre = fl[112, 160]  # the square is centred at t = 0
    corner = fl[3, 3]
    np.testing.assert_allclose(centre, [14.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(corner, [0.0, -8.0], atol=1e-9)
    g = get_scene("grating", speed=-40.0)
    np.testing.assert_allclose(g.flow(0.5, 0.75), np.broadcast_to([-10.0, 0.0], (240, 256, 2)), atol=1e-12)
    # rotation: a windmill point at radius r moves by the chord of the turned angle
    wm = get_scene("windmill", rotation=90, unit=1.0)  # 90 degrees per second
    f = wm.flow(0.0, 1.0)
    cy, cx = 120, 128 + 60  # on the first blade (along +x at t = 0)
    r = cx + 0.5 - 128
    dy = 120.5 - 120
    np.testing.assert_allclose(f[cy, cx], [-r - dy, r - dy], atol=1e-9)


def test_flow_round_trip():
    scene = get_scene("translate", unit=0.01, direction=30)
    fwd = scene.flow(0.1, 0.12)
    back = scene.flow(0.12, 0.1)
    occ = scene.occlusion(0.1, 0.12)
    yy, xx = np.mgrid[0:240, 0:256].astype(float)
    bx = map_coordinates(back[..., 0], [yy + fwd[..., 1], xx + fwd[..., 0]], order=0)
    by = map_coordinates(back[..., 1], [yy + fwd[..., 1], xx + fwd[..., 0]], order=0)
    ok = occ.valid & ~binary_dilation(scene.mixed(0.1) | scene.mixed(0.12), iterations=2)
    assert np.abs(fwd[..., 0] + bx)[ok].max() < 1e-9 and np.abs(fwd[..., 1] + by)[ok].max() < 1e-9


# --------------------------------------------------------------------------- occlusion


def test_square_occlusion_band_and_moment():
    """The background band the square moves onto is occluded, at the moment its leading edge arrives."""
    unit = 0.04
    scene = get_scene("square", unit=unit)  # 320 x 225, side 80, +10 px/unit right, background +15 px/unit down
    t0, t1 = 0.0, 1.5 * unit
    occ = scene.occlusion(t0, t1)
    h, w = 225, 320
    a = 40.0
    vx, vy = 10.0 / unit, 15.0 / unit
    yy, xx = np.mgrid[0:h, 0:w]
    x, y = xx + 0.5, yy + 0.5
    cx0, cy = w / 2, h / 2

    def in_square(px, py, t):
        return (np.abs(px - (cx0 + vx * t)) <= a) & (np.abs(py - cy) <= a)

    background = ~in_square(x, y, t0)
    expect = background & in_square(x, y + vy * (t1 - t0), t1)
    # pixels within a pixel of either outline are ambiguous (the outline passes through them)
    near = np.zeros((h, w), bool)
    for px, py, t in ((x, y, t0), (x, y + vy * (t1 - t0), t1)):
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                near |= in_square(px + dx, py + dy, t) != in_square(px, py, t)
    assert expect[~near].sum() > 1000
    np.testing.assert_array_equal(occ.mask[~near], expect[~near])
    assert not occ.mask[~background].any()  # the square is on top
    # moment: the point (x, y + vy s) enters the square when both |dx| <= a and |dy| <= a first hold
    sel = expect & ~near
    px, py = x[sel], y[sel]
    rel_v = -vx  # x - cx(t) decreases at vx
    tx = np.where(px - cx0 > a, (px - cx0 - a) / -rel_v, 0.0)  # time for the right... left edge to arrive
    ty_enter = np.where(py < cy - a, (cy - a - py) / vy, 0.0)
    t_enter = np.maximum(tx, ty_enter)
    np.testing.assert_allclose(occ.time[sel], t0 + t_enter, atol=1e-6 * unit)
    assert np.isnan(occ.time[~occ.mask]).all()
    assert occ.outside.any()  # the background leaves through the bottom edge
    np.testing.assert_array_equal(occ.outside[: h - 23], False)


def test_translate_disocclusion_trails_the_object():
    scene = get_scene("translate", unit=1.0, speed=30.0)  # 30 px/s to the right, object 120 x 90 at the centre
    occ = scene.occlusion(0.5, 0.0)  # backwards: background uncovered during [0, 0.5] is "hidden" at t = 0
    cols = np.flatnonzero(occ.mask[120])
    # the object covered x in [128 - 60 + 15 * ..]: at 0.5 s its left edge is at 128 - 60 + 15 = 83;
    # background just right of the left edge at t = 0 (x in [68, 83]) was under the object at 0 ... 0.5 s
    assert cols.min() >= 66 and cols.max() <= 85 and cols.size >= 12


# --------------------------------------------------------------------------- registry and parameters


def test_every_scene_renders_at_its_default_size():
    names = [i.name for i in list_scenes()]
    for must in ("grating", "star", "fan", "square", "translate", "windmill", "fence", "flicker", "droplets",
                 "stopmotion", "static-mover"):
        assert must in names
    for info in list_scenes():
        kinds = [False, True] if any(p.name == "color" for p in info.params) else [False]
        for color in kinds:
            scene = get_scene(info.name, **({"color": color} if color else {}))
            for t in (0.0, 0.37, 1.234):
                img = scene.render(t)
                assert img.shape == scene.shape == ((scene.height, scene.width, 3) if color else
                                                    (scene.height, scene.width))
                assert np.isfinite(img).all() and img.min() >= 0.0 and img.max() <= 1.0
            fl = scene.flow(0.0, 0.01)
            assert fl.shape == (scene.height, scene.width, 2) and np.isfinite(fl).all()
    assert get_scene("square").size == (320, 225)
    assert get_scene("fan").size == (256, 240)


def test_determinism_and_seeds():
    for name in ("square", "droplets", "stopmotion", "fan", "flicker"):
        a = get_scene(name, seed=3).render(0.123)
        b = get_scene(name, seed="3").render(0.123)
        c = get_scene(name, seed=4).render(0.123)
        np.testing.assert_array_equal(a, b)
        assert np.abs(a - c).max() > 1e-3


def test_parameters_parse_from_strings():
    scene = get_scene("fan", rps="12.5", blades="4", rest="250ms", up="1/2", color="yes", size="64x48")
    assert scene.params["rps"] == 12.5 and scene.params["blades"] == 4
    assert scene.params["rest"] == pytest.approx(0.25) and scene.params["up"] == pytest.approx(0.5)
    assert scene.params["color"] is True and scene.size == (64, 48)
    assert get_scene("square", unit="40ms").params["unit"] == pytest.approx(0.04)
    assert get_scene("flicker", waveform="mains").params["waveform"] == "mains"
    assert parse_duration("250us") == pytest.approx(2.5e-4) and parse_duration("1/30 s") == pytest.approx(1 / 30)
    assert parse_assignments(["speed=3", " seed = 2"]) == {"speed": "3", "seed": "2"}
    assert parse_assignments("a=1,b=x") == {"a": "1", "b": "x"}
    info = scene_info("grating")
    assert info.param("wavelength").default == 16.0 and info.param("speed").default == 100.0
    for bad in (dict(rps="fast"), dict(blades="2.5"), dict(nosuch=1), dict(color="maybe"), dict(width=0),
                dict(rest="5 parsecs"), dict(size="64")):
        with pytest.raises(SceneError):
            get_scene("fan", **bad)
    with pytest.raises(SceneError):
        get_scene("flicker", waveform="triangle")
    with pytest.raises(SceneError, match="known"):
        get_scene("nosuch")
    with pytest.raises(SceneError):
        get_scene("grating", mean=0.9)  # 0.9 + 0.4 leaves [0, 1]
    assert scene.describe()["params"]["rps"] == 12.5


# --------------------------------------------------------------------------- building blocks


def test_polygon_coverage_is_the_gaussian_measure():
    """Owen's-T polygon coverage against a brute-force Gaussian-weighted grid, and against the rectangle product."""
    from tvtools.scenes.shapes import Polygon, Rect, Star

    sigma = 0.5
    star = Star(5, 12.0, 5.0)
    rng = np.random.default_rng(0)
    pts = np.vstack([rng.uniform(-14, 14, (40, 2)), star.vertices + rng.normal(0, 0.6, (10, 2))])
    step = 0.008
    g = np.arange(-5 * sigma, 5 * sigma + step / 2, step)
    gu, gv = np.meshgrid(g, g)
    kern = np.exp(-(gu**2 + gv**2) / (2 * sigma**2))
    kern /= kern.sum()
    ref = np.array([(kern * star.inside(px + gu, py + gv)).sum() for px, py in pts])
    np.testing.assert_allclose(star.coverage(pts[:, 0], pts[:, 1], sigma), ref, atol=3e-4)
    u, v = rng.uniform(-9, 9, (2, 500))
    rect = Rect(6.0, 3.0)
    for verts in ([(-6, -3), (6, -3), (6, 3), (-6, 3)], [(-6, -3), (-6, 3), (6, 3), (6, -3)]):
        np.testing.assert_allclose(Polygon(verts).coverage(u, v, sigma), rect.coverage(u, v, sigma), atol=2e-9)


def test_texture_grid_is_the_moved_texture():
    from tvtools.scenes.texture import SinTexture

    tex = SinTexture(5, channels=3, mean=(0.5, 0.4, 0.6), contrast=0.3)
    x = np.arange(20) + 0.5
    y = np.arange(12) + 0.5
    tx, ty, th = np.array([3.2, -7.0]), np.array([1.5, 40.0]), np.array([0.3, -2.0])
    grid = tex.grid(x, y, tx, ty, th, 0.0)
    for i in range(2):
        c, s = np.cos(th[i]), np.sin(th[i])
        dx, dy = x[None, :] - tx[i], y[:, None] - ty[i]
        np.testing.assert_allclose(grid[i], tex.at(c * dx + s * dy, c * dy - s * dx), atol=1e-12)
    # exact linear-motion average against a fine Gauss-Legendre time average
    vel, dur, pm = np.array([300.0, -120.0]), 0.02, np.array([4.0, 2.0])
    nodes, wts = leggauss(60)
    ts = 0.5 * dur * nodes
    frames = tex.grid(x, y, pm[0] + vel[0] * ts, pm[1] + vel[1] * ts, np.full(60, 0.7), 0.5)
    avg = np.tensordot(wts / 2, frames, axes=(0, 0))
    np.testing.assert_allclose(tex.grid_average_linear(x, y, pm, vel, dur, 0.7, 0.5), avg, atol=1e-12)


def test_stopmotion_poses_stills_and_rigid_motion():
    scene = get_scene("stopmotion", fps=10.0)
    k = 7
    np.testing.assert_array_equal(scene.still(k), scene.render(0.7))
    p0, p1 = scene.poses(k), scene.poses(k + 1)
    assert p0.shape == (2, 3) and np.abs(p1 - p0).max() > 0.5
    # the continuous motion passes through the poses
    for i, layer in enumerate(scene.layers[1:]):
        np.testing.assert_allclose(np.array(layer.motion.pose(np.float64(0.8)), float), p1[i], atol=1e-9)
    # flow from frame k to k + 1 on a puppet is the rigid map between the two poses
    fl = scene.flow(0.7, 0.8)
    tx, ty, th = p0[0]
    r, c = int(ty), int(tx)  # the first puppet's origin pixel
    x0, y0 = c + 0.5, r + 0.5
    cu, su = np.cos(th), np.sin(th)
    u, v = cu * (x0 - tx) + su * (y0 - ty), -su * (x0 - tx) + cu * (y0 - ty)
    tx1, ty1, th1 = p1[0]
    x1 = np.cos(th1) * u - np.sin(th1) * v + tx1
    y1 = np.sin(th1) * u + np.cos(th1) * v + ty1
    np.testing.assert_allclose(fl[r, c], [x1 - x0, y1 - y0], atol=1e-9)
    blur = scene.blurred(k, 1 / 20, tol=1e-4)
    assert blur.shape == (240, 256) and np.abs(blur - scene.still(k)).max() > 0.01


def test_stopmotion_without_puppets_is_the_static_set():
    """puppets=0 (the clean plate) renders exactly the set layer of the scene with puppets, at any time and
    over any exposure (no motion: the exposure is the still)."""
    full = get_scene("stopmotion", width=96, height=72, fps=24.0, motion="mixed", color=True)
    empty = get_scene("stopmotion", width=96, height=72, fps=24.0, motion="mixed", color=True, puppets=0)
    assert len(empty.layers) == 1 and empty.poses(3).shape == (0, 3)
    ref = get_scene("stopmotion", width=96, height=72, fps=24.0, motion="mixed", color=True)
    ref.layers = ref.layers[:1]  # the scene with its puppets removed
    for t in (0.0, 0.3):
        np.testing.assert_array_equal(empty.render(t), ref.render(t))
    assert np.abs(full.render(0.3) - empty.render(0.3)).max() > 0.05  # the puppets are there otherwise
    np.testing.assert_allclose(empty.blurred(5, 0.02), ref.render(0.0), atol=1e-6)


def test_fan_speed_profile():
    scene = get_scene("fan", rps=20, rest=0.25, up=1.0, hold=1.0, down=1.0)
    t = np.linspace(0.0, 6.5, 6501)
    om = scene.omega(t)
    assert om[t < 0.25].max() == 0 and np.all(np.diff(om[(t > 0.25) & (t < 1.25)]) >= 0)
    np.testing.assert_allclose(om[(t > 1.26) & (t < 2.24)], 40 * np.pi)
    assert om[(t > 3.25) & (t < 3.5)].max() == 0  # the next cycle's rest
    # the angle is the integral of the speed (across a cycle boundary too)
    prof = scene.profile
    for a, b in ((0.1, 0.9), (1.0, 2.6), (3.0, 4.4)):
        ref = quad(lambda s: float(prof.omega(np.float64(s))), a, b, points=[0.25, 1.25, 2.25, 3.25, 3.5], limit=200)[0]
        d = float(prof.angle(np.float64(b)) - prof.angle(np.float64(a)))
        assert abs(np.mod(d - ref + np.pi, 2 * np.pi) - np.pi) < 1e-8
    # wagon-wheel range: at the peak the 3-blade pattern repeats 60 times per second
    assert 20 * 3 == 60
    edge0 = scene.mixed(1.5)
    np.testing.assert_array_equal(edge0, scene.mixed(1.5 + 1 / 60))
    assert not np.array_equal(edge0, scene.mixed(1.5 + 1 / 120))


def test_droplet_flow_follows_the_blobs():
    """Flat droplets defeat the warping test, so check their flow against blob centroids in the frames."""
    from scipy.ndimage import center_of_mass, label

    params = dict(count=25, min_radius=3.0, max_radius=4.0, seed=2)
    scene = get_scene("droplets", **params)
    background = get_scene("droplets", **{**params, "count": 0}).render(0.0)
    t0, t1 = 0.41, 0.416
    fl = scene.flow(t0, t1)
    blobs = []
    for t in (t0, t1):
        lab, n = label(scene.render(t) - background > 0.02)
        sizes = np.bincount(lab.ravel())
        blobs.append([(np.array(center_of_mass(scene.render(t) - background, lab, i)), sizes[i]) for i in range(1, n + 1)])
    checked = 0
    for c0, s0 in blobs[0]:
        if not 20 < s0 < 80 or c0.min() < 8 or c0[0] > 240 - 20:
            continue
        r, c = int(c0[0]), int(c0[1])
        dy, dx = fl[r, c, 1], fl[r, c, 0]
        target = c0 + [dy, dx]
        match = [c1 for c1, s1 in blobs[1] if np.hypot(*(c1 - target)) < 1.0 and abs(s1 - s0) < 0.2 * s0]
        if len(match) == 1 and np.hypot(dx, dy) > 1.0:
            np.testing.assert_allclose(match[0], target, atol=0.05)
            checked += 1
    assert checked >= 3
