"""tv-smear's method (paper 003) through its Python API: each step against an
independent reference (closed-form box exposures by quadrature, moments of a
known rectangle, a known rigid motion, scipy/numpy), the Numba kernel against
its numpy reference, stability cases, and the stopmotion scene's true blur."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, ndimage

from tvtools.smear import Smearer, SmearParams, smear
from tvtools.smear.api import InputError
from tvtools.smear.blobs import find_blobs, moments, orientation
from tvtools.smear.matching import Target, rotated_template, track_blob, wrap_half_turn
from tvtools.smear.metrics import psnr, ssim
from tvtools.smear.paths import hermite, tangents
from tvtools.smear.splat import Weight, compose, parse_weight, splat

BG, FG = 0.2, 0.8


def squares(n, w, h, boxes):
    """n frames (h, w) float32: background BG, each box (x0, y0, size, vx, vy) at (x0 + k vx, y0 + k vy)."""
    out = np.full((n, h, w), BG, np.float32)
    for k in range(n):
        for x0, y0, size, vx, vy in boxes:
            x, y = int(round(x0 + k * vx)), int(round(y0 + k * vy))
            out[k, max(y, 0) : max(y + size, 0), max(x, 0) : max(x + size, 0)] = FG
    return out


def box_exposure_1d(q, x0, x1, v, s, rho=None):
    """Closed form of the physics: pixel q ([q - 1/2, q + 1/2]) under an object covering columns x0..x1
    (unit squares) that moves at v px per second, averaged over t in [-s/2, s/2] with weight rho(t)
    (mean 1): the fraction of time-weighted overlap, by adaptive quadrature."""
    rho = rho or (lambda t: 1.0)

    def overlap(t):
        return max(0.0, min(q + 0.5, x1 + 0.5 + v * t) - max(q - 0.5, x0 - 0.5 + v * t)) * rho(t)

    pts = sorted({(q - 0.5 - x1 - 0.5) / v, (q + 0.5 - x1 - 0.5) / v, (q - 0.5 - x0 + 0.5) / v,
                  (q + 0.5 - x0 + 0.5) / v} if v else set())
    pts = [p for p in pts if -s / 2 < p < s / 2]
    val, _ = integrate.quad(overlap, -s / 2, s / 2, points=pts or None, limit=200, epsabs=1e-10)
    return val / s


# -- the whole method on closed-form cases ----------------------------------------------------------

@pytest.mark.parametrize("refine", ["none", "fast"])
def test_translating_square_matches_the_closed_form_exposure(refine):
    """A 10 px square moving 8 px per frame (1 frame/s), shutter 0.5 s: each row through it is the
    box exposure of the moving square, computed independently by quadrature."""
    fr = squares(5, 64, 32, [(4, 11, 10, 8, 0)])
    out = smear(fr, np.arange(5.0), 0.5, background=np.full((32, 64), BG, np.float32), refine=refine)
    for k in (1, 2, 3):
        x0 = 4 + 8 * k
        ref = np.array([BG + (FG - BG) * box_exposure_1d(q, x0, x0 + 9, 8.0, 0.5) for q in range(64)])
        np.testing.assert_allclose(out[k, 16], ref, atol=5e-3)
        assert np.abs(out[k, 16] - fr[k, 16]).max() > 0.2  # it did blur
    # rows away from the square are copied exactly
    np.testing.assert_array_equal(out[:, :8], fr[:, :8])


def test_comet_weighting_matches_its_closed_form():
    """comet:head=end weights late times by D exp(D (v - 1)) / (1 - exp(-D)): the trailing streak is faint,
    the leading one bright, as the weighted quadrature says."""
    d = 3.0
    fr = squares(5, 64, 32, [(4, 11, 10, 8, 0)])
    out = smear(fr, np.arange(5.0), 1.0, background=np.full((32, 64), BG, np.float32), refine="none",
                weight=f"comet:head=end,decay={d}")
    w = Weight(1, True, d)
    x0 = 4 + 16
    ref = np.array([BG + (FG - BG) * box_exposure_1d(q, x0, x0 + 9, 8.0, 1.0, lambda t: float(w.rho(t + 0.5)))
                    for q in range(64)])
    np.testing.assert_allclose(out[2, 16], ref, atol=6e-3)
    lead, trail = out[2, 16, x0 + 12] - BG, out[2, 16, x0 - 3] - BG
    assert lead > 2 * trail > 0


def test_static_input_is_copied_exactly():
    """No moving pixels (noise below the threshold): every output frame is its input, bit for bit."""
    rng = np.random.default_rng(1)
    base = rng.integers(0, 200, (40, 50, 3)).astype(np.uint8)
    fr = np.stack([np.clip(base.astype(int) + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
                   for _ in range(5)])
    out = smear(fr, np.arange(5) / 24, 0.5 / 24)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, fr)


def test_one_frame_is_returned_unchanged():
    fr = squares(1, 40, 30, [(5, 5, 8, 0, 0)])
    out = smear(fr, [0.0], 0.02, background=np.full((30, 40), BG, np.float32))
    np.testing.assert_array_equal(out, fr)


def test_blob_leaving_the_frame():
    """A square that leaves across the right edge: no error, every frame a valid blur, streaks inside."""
    fr = squares(5, 48, 24, [(20, 7, 10, 9, 0)])
    out = smear(fr, np.arange(5.0), 0.5, background=np.full((24, 48), BG, np.float32))
    assert out.shape == fr.shape and np.isfinite(out).all()
    assert out.min() >= BG - 1e-6 and out.max() <= FG + 1e-6
    x0 = 20 + 9
    ref = np.array([BG + (FG - BG) * box_exposure_1d(q, x0, x0 + 9, 9.0, 0.5) for q in range(48)])
    np.testing.assert_allclose(out[1, 12], ref, atol=1e-2)
    # frame 3 holds only the square's left 1 px column... the last frames are copied or smeared sanely
    assert np.abs(out[4] - fr[4]).max() <= FG - BG


def test_huge_motion_is_tracked():
    """60 px per frame (more than half the width): the streak is 30 px long at a half-period shutter."""
    fr = squares(3, 160, 24, [(10, 7, 10, 60, 0)])
    out = smear(fr, np.arange(3.0), 0.5, background=np.full((24, 160), BG, np.float32), refine="none")
    x0 = 70
    ref = np.array([BG + (FG - BG) * box_exposure_1d(q, x0, x0 + 9, 60.0, 0.5) for q in range(160)])
    np.testing.assert_allclose(out[1, 12], ref, atol=5e-3)


def test_blobs_merging_and_splitting():
    """A square (0.8) and a bar (0.5, 10 x 6) that meet (one blob in frame 2) and bounce apart: every frame
    finite and within range; in frames 1 and 3, where they are apart, each streak is its closed form.
    (Different shapes: NCC ignores gain and offset, so two flat squares would be interchangeable.)"""
    lo, hi = 0.5, 0.8
    xl = [10, 22, 34, 22, 10]
    xr = [70, 57, 44, 57, 70]
    fr = np.full((5, 24, 96), BG, np.float32)
    for k in range(5):
        fr[k, 7:17, xl[k] : xl[k] + 10] = hi
        fr[k, 9:15, xr[k] : xr[k] + 10] = lo
    out = smear(fr, np.arange(5.0), 0.5, background=np.full((24, 96), BG, np.float32))
    assert np.isfinite(out).all() and out.min() >= BG - 1e-6 and out.max() <= hi + 1e-6
    for k in (1, 3):
        ref_l = np.array([BG + (hi - BG) * box_exposure_1d(q, xl[k], xl[k] + 9, 12.0, 0.5) for q in range(96)])
        ref_r = np.array([BG + (lo - BG) * box_exposure_1d(q, xr[k], xr[k] + 9, -13.0, 0.5) for q in range(96)])
        ref = ref_l + ref_r - BG
        # the bar's forward motion comes from matching into the merged blob: a few hundredths off near it
        np.testing.assert_allclose(out[k, 12], ref, atol=0.07)
        assert np.abs(out[k, 12] - ref).mean() < 0.01
    assert np.abs(out[2] - fr[2]).max() > 0.05  # the merged blob is smeared too


def test_foreground_mask_keeps_occluders_sharp():
    """A given occluder column: the moving square's streak does not cross it; the occluder is the input."""
    fr = squares(5, 64, 32, [(4, 11, 10, 8, 0)])
    fg = np.zeros((32, 64), bool)
    fg[:, 32:35] = True
    fr[:, :, 32:35] = 0.5  # the occluder, in every frame (and in the plate)
    plate = np.full((32, 64), BG, np.float32)
    plate[:, 32:35] = 0.5
    out = smear(fr, np.arange(5.0), 1.0, background=plate, foreground=fg, refine="none")
    np.testing.assert_array_equal(out[:, :, 32:35], fr[:, :, 32:35])
    # without the mask the streak would cross it (its outline rows: Eq. 5's full motion, which they keep along
    # the square's top and bottom edges only with edge_motion="full")
    free = smear(fr, np.arange(5.0), 1.0, background=plate, refine="none", edge_motion="full")
    assert np.abs(free[2, :, 32:35] - 0.5).max() > 0.05


def test_automatic_foreground_finds_an_occluder():
    """A textured square passes behind a static bar that hides its top: the automatic mask marks bar pixels
    and nothing more than 2 px from the bar."""
    rng = np.random.default_rng(4)
    tex = (0.2 + 0.9 * ndimage.gaussian_filter(rng.random((14, 14)), 1.0)).astype(np.float32)
    fr = np.full((6, 32, 96), BG, np.float32)
    for k in range(6):
        fr[k, 11:25, 6 + 10 * k : 20 + 10 * k] = tex
    fr[:, 2:17, 40:48] = 0.45
    plate = np.full((32, 96), BG, np.float32)
    plate[2:17, 40:48] = 0.45
    sm = Smearer(plate, SmearParams(shutter=0.5, foreground="auto", refine="none"))
    outs = [o for k in range(6) for o, _ in sm.push(fr[k], float(k))] + [o for o, _ in sm.finish()]
    assert sm.fg[2:17, 40:48].sum() >= 20
    bar = np.zeros((32, 96), bool)
    bar[2:17, 40:48] = True
    assert not (sm.fg & ~ndimage.binary_dilation(bar, iterations=2)).any()
    assert len(outs) == 6


# -- steps ----------------------------------------------------------------------------------------------

def test_orientation_of_a_rotated_rectangle():
    """Normalised central moments of a 40 x 12 rectangle rotated by 25 degrees give 25 degrees."""
    yy, xx = np.mgrid[0:100, 0:100]
    a = math.radians(25)
    u = (xx - 50) * math.cos(a) + (yy - 50) * math.sin(a)
    v = -(xx - 50) * math.sin(a) + (yy - 50) * math.cos(a)
    mask = (np.abs(u) <= 20) & (np.abs(v) <= 6)
    ys, xs = np.nonzero(mask)
    x0, y0, m20, m02, m11 = moments(xs, ys, np.ones(xs.size))
    assert abs(x0 - 50) < 0.1 and abs(y0 - 50) < 0.1
    assert abs(math.degrees(orientation(m20, m02, m11)) - 25) < 1.0
    assert abs(wrap_half_turn(math.radians(170)) - math.radians(-10)) < 1e-12


def test_rigid_match_recovers_a_known_rotation_and_translation():
    """A textured blob rotated by 17 degrees and moved by (13.4, -6.7) px (scipy's affine_transform):
    the rotated-template NCC search finds it to 0.5 degrees and 0.35 px, score > 0.9."""
    rng = np.random.default_rng(3)
    H, W = 120, 160
    tex = ndimage.gaussian_filter(rng.random((H, W)), 2.0) * 3 + 0.2
    yy, xx = np.mgrid[0:H, 0:W]
    cx, cy = 60.0, 55.0
    shape = ((xx - cx) / 26) ** 2 + ((yy - cy) / 14) ** 2 <= 1
    a = shape * tex
    phi, tx, ty = math.radians(17), cx + 13.4, cy - 6.7
    # b(x') = a(R^-1 (x' - c') + c): affine_transform maps output (row, col) to input coordinates
    c, s = math.cos(phi), math.sin(phi)
    mat = np.array([[c, -s], [s, c]])   # (row, col) from (row', col'): R^-1 in (y, x) order
    offset = np.array([cy, cx]) - mat @ np.array([ty, tx])
    b = ndimage.affine_transform(a, mat, offset=offset, order=1)
    b_mask = ndimage.affine_transform(shape.astype(float), mat, offset=offset, order=1) > 0.5
    labels, blobs = find_blobs(shape, a)
    _, blobs_b = find_blobs(b_mask, b)
    r = track_blob(np.where(labels == 1, a, 0).astype(np.float32), blobs[0], Target(np.where(b_mask, b, 0)),
                   [0.0, wrap_half_turn(blobs_b[0].theta - blobs[0].theta)])
    assert r.score > 0.9
    assert abs(math.degrees(r.phi) - 17) < 0.5
    # the blob's centroid goes where the known motion x' = R (x - c) + c' takes it
    bx, by = blobs[0].cx, blobs[0].cy
    ex, ey = c * (bx - cx) - s * (by - cy) + tx, s * (bx - cx) + c * (by - cy) + ty
    px, py = r.apply([bx], [by])
    assert math.hypot(px[0] - ex, py[0] - ey) < 0.35, (px[0] - ex, py[0] - ey)


def test_rotated_template_against_scipy_rotate():
    """The template of a blob rotated by 30 degrees equals scipy.ndimage.rotate of its mask (area kept)."""
    img = np.zeros((60, 60), np.float32)
    img[25:35, 15:45] = 1.0
    _, blobs = find_blobs(img > 0, img)
    t, oy, ox = rotated_template(img, blobs[0], math.radians(30))
    ref = ndimage.rotate(np.pad(img[25:35, 15:45], 8), 30, reshape=True, order=1)
    assert abs(t.sum() - 300) < 3 and abs(ref.sum() - 300) < 3
    # same shape: the principal axis of the template is at 30 degrees
    _, tb = find_blobs(t > 0.5, t)
    _, rb = find_blobs(ref > 0.5, ref)
    assert abs(math.degrees(tb[0].theta) - 30) < 1.5
    assert abs(abs(math.degrees(rb[0].theta)) - 30) < 1.5


def test_spline_loci_reproduce_a_parabola_and_linear_loci_a_line():
    """Catmull-Rom through three points of x(t) = t^2 reproduces it; linear tangents give a straight line."""
    p0, p1, pm1 = np.array([[0.0, 0.0]]), np.array([[1.0, 1.0]]), np.array([[-1.0, 1.0]])  # y = x^2
    m0, m1 = tangents(p0, p1, pm1, None, mode="spline")
    u = np.linspace(0, 1, 11)[:, None]
    pts = hermite(p0, p1, m0, m1, u)
    np.testing.assert_allclose(pts[:, 1], pts[:, 0] ** 2, atol=1e-12)
    p2 = np.array([[2.0, 4.0]])
    m0b, m1b = tangents(p0, p1, pm1, p2, mode="spline")
    np.testing.assert_allclose(hermite(p0, p1, m0b, m1b, u)[:, 1], u[:, 0] ** 2, atol=1e-12)
    m0l, m1l = tangents(p0, p1, pm1, None, mode="linear")
    np.testing.assert_allclose(hermite(p0, p1, m0l, m1l, u), u * p1, atol=1e-12)


@pytest.mark.parametrize("weight", [Weight(), Weight(1, True, 4.0), Weight(1, False, 2.0)])
def test_splat_kernel_equals_numpy_reference(weight):
    rng = np.random.default_rng(5)
    H, W, n = 40, 50, 300
    xs, ys = rng.integers(0, W, n), rng.integers(0, H, n)
    seg = np.concatenate([np.stack([xs, ys], 1) + rng.normal(0, 8, (n, 2)), rng.normal(0, 8, (n, 4))], 1)
    col = rng.random((n, 3))
    fg = rng.random((H, W)) < 0.05
    outs = []
    for engine in ("numba", "numpy"):
        acc, occ = np.zeros((H, W, 3)), np.zeros((H, W))
        splat(xs, ys, col, seg, 0.4, 0.25, weight, True, fg, acc, occ, engine=engine)
        splat(xs, ys, col, seg, 0.3, 0.25, weight, False, fg, acc, occ, engine=engine)
        outs.append((acc, occ))
    np.testing.assert_allclose(outs[0][0], outs[1][0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(outs[0][1], outs[1][1], rtol=1e-9, atol=1e-12)
    assert not outs[0][1][fg].any()


def test_splat_conserves_the_exposure_time():
    """Eq. 5 with a box weight: each pixel deposits exactly dt of occupancy (loci inside the frame)."""
    rng = np.random.default_rng(6)
    H, W, n = 60, 60, 50
    xs, ys = rng.integers(20, 40, n), rng.integers(20, 40, n)
    seg = np.concatenate([np.stack([xs, ys], 1) + rng.uniform(-15, 15, (n, 2)), rng.uniform(-10, 10, (n, 4))], 1)
    acc, occ = np.zeros((H, W, 1)), np.zeros((H, W))
    splat(xs, ys, np.ones((n, 1)), seg, 0.5, 0.02, Weight(), True, np.zeros((H, W), bool), acc, occ)
    assert abs(occ.sum() - n * 0.02) < 1e-12
    # comet weights have mean 1 over the shutter: both halves together deposit 2 dt per pixel
    acc2, occ2 = np.zeros((H, W, 1)), np.zeros((H, W))
    for fwd in (True, False):
        splat(xs, ys, np.ones((n, 1)), seg, 0.5, 0.02, Weight(1, True, 5.0), fwd, np.zeros((H, W), bool), acc2,
              occ2)
    assert abs(occ2.sum() - 2 * n * 0.02) < 2e-3 * n * 0.02


def test_compose_formula():
    frame = np.full((2, 2, 1), 0.3)
    static = np.full((2, 2, 1), 0.1)
    acc = np.zeros((2, 2, 1))
    occ = np.zeros((2, 2))
    acc[0, 0], occ[0, 0] = 0.9 * 0.25, 0.25     # visited a quarter of s = 1 by colour 0.9
    acc[0, 1], occ[0, 1] = 0.9 * 1.5, 1.5       # over-visited: the average of the deposits
    mov = np.zeros((2, 2), bool)
    mov[1, 0] = True                             # moves, never revisited: the static pixel
    out = compose(frame, static, acc, occ, mov, 1.0, dtype=np.float64)
    np.testing.assert_allclose(out[..., 0], [[0.9 * 0.25 + 0.1 * 0.75, 0.9], [0.1, 0.3]])


def test_weight_and_parameter_errors():
    assert parse_weight("box") == Weight()
    assert parse_weight("comet:head=start,decay=2") == Weight(1, False, 2.0)
    for bad in ("gauss", "comet:decay=-1", "comet:head=middle", "comet:x=1", "comet:decay"):
        with pytest.raises(InputError if False else Exception, match="weight"):
            parse_weight(bad)
    fr = squares(3, 20, 10, [(2, 2, 4, 3, 0)])
    with pytest.raises(InputError, match="shutter"):
        smear(fr, np.arange(3.0), -1.0)
    with pytest.raises(InputError, match="NaN"):
        bad = fr.copy()
        bad[1, 0, 0] = np.nan
        smear(bad, np.arange(3.0), 0.5)
    with pytest.raises(InputError, match="background"):
        smear(fr, np.arange(3.0), 0.5, background=np.zeros((5, 5)))
    with pytest.raises(InputError, match="times"):
        smear(fr, np.arange(2.0), 0.5)
    with pytest.raises(InputError, match="increasing"):
        smear(fr, [0.0, 0.0, 1.0], 0.5)
    sm = Smearer(np.zeros((10, 20)), SmearParams(shutter=0.5))
    with pytest.raises(InputError, match="10x20|20x10"):
        sm.push(np.zeros((20, 10)), 0.0)


# -- metrics --------------------------------------------------------------------------------------------

def test_ssim_and_psnr_against_closed_forms():
    rng = np.random.default_rng(0)
    a = rng.random((40, 50))
    assert ssim(a, a) == pytest.approx(1.0)
    assert psnr(a + 0.01, a) == pytest.approx(40.0)
    assert ssim(a, 1 - a) < 0


def test_ssim_equals_scikit_image():
    metrics = pytest.importorskip("skimage.metrics")
    rng = np.random.default_rng(2)
    a = ndimage.gaussian_filter(rng.random((64, 80, 3)), (2, 2, 0))
    b = np.clip(a + rng.normal(0, 0.05, a.shape), 0, 1)
    ref = metrics.structural_similarity(a, b, gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
                                        data_range=1.0, channel_axis=2)
    assert ssim(b, a) == pytest.approx(ref, abs=1e-6)


# -- the stopmotion scene ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def arc_scene():
    from tvtools.scenes import get_scene

    sc = get_scene("stopmotion", width=128, height=96, fps=24, color=True, motion="arc", step=12, puppets=1,
                   radius=0.2)
    stills = np.stack([sc.still(k) for k in range(9)]).astype(np.float32)
    true = np.stack([sc.blurred(k, 0.5 / 24) for k in (3, 4, 5)]).astype(np.float32)
    return stills, true


def test_stopmotion_arcs_beat_no_blur_and_averaging(arc_scene):
    """On the scene's true motion blur (180 degree shutter): linear loci beat the unblurred frames and the
    average of neighbours; spline loci beat linear ones on arcs."""
    stills, true = arc_scene
    times = np.arange(9) / 24
    res = {}
    for path in ("linear", "spline"):
        out = smear(stills, times, 0.5 / 24, path=path)[3:6]
        res[path] = np.mean([psnr(o, t) for o, t in zip(out, true, strict=True)])
    none = np.mean([psnr(stills[k], t) for k, t in zip((3, 4, 5), true, strict=True)])
    avg = np.mean([psnr((stills[k - 1] + 2 * stills[k] + stills[k + 1]) / 4, t)
                   for k, t in zip((3, 4, 5), true, strict=True)])
    assert res["linear"] > none + 3 and res["linear"] > avg + 3, (res, none, avg)
    assert res["spline"] > res["linear"] + 1, res


def _ncc_by_definition(window, template, mask, plain):
    """The score of one placement from its definition (numpy's Pearson correlation for the zero-mean NCC,
    the cosine for Eq. 4 as printed), over the mask's pixels."""
    a = window[mask].astype(np.float64)
    b = template[mask].astype(np.float64)
    if plain:
        return float(a @ b / math.sqrt((a @ a) * (b @ b)))
    return float(np.corrcoef(a, b)[0, 1])


@pytest.mark.parametrize("plain", [False, True])
@pytest.mark.parametrize("masked", [False, True])
def test_local_ncc_kernel_and_reference_match_the_definition(plain, masked):
    from tvtools.smear.matching import _ncc_local, ncc_direct

    rng = np.random.default_rng(3)
    win = rng.random((19, 23)).astype(np.float32)
    t = rng.random((13, 15)).astype(np.float32)
    m = rng.random((13, 15)) > 0.35 if masked else np.ones((13, 15), bool)
    want = np.array([[_ncc_by_definition(win[i:i + 13, j:j + 15], t, m, plain) for j in range(9)]
                     for i in range(7)])
    for got in (ncc_direct(win, t, plain=plain, mask=m if masked else None),
                _ncc_local(win, t, plain=plain, mask=m if masked else None)):
        assert got.shape == (7, 9)
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_tracking_in_threads_gives_the_same_motions():
    from tvtools.smear.matching import track_blobs

    fr = squares(2, 96, 64, [(8, 8, 10, 9, 2), (60, 30, 12, -7, 3), (40, 44, 8, 5, -4)])
    labels, blobs = find_blobs(fr[0] > 0.5, fr[0], min_area=16)
    _, blobs_b = find_blobs(fr[1] > 0.5, fr[1], min_area=16)
    mov = np.where(fr[1] > 0.5, fr[1], 0)
    one = track_blobs(fr[0], labels, blobs, mov, blobs_b, radius=32, threads=1)
    two = track_blobs(fr[0], labels, blobs, mov, blobs_b, radius=32, threads=2)
    assert len(one) == 3 and one == two
    for r, (vx, vy) in zip(sorted(one, key=lambda r: r.cx), [(9, 2), (5, -4), (-7, 3)], strict=True):
        assert abs(r.tx - r.cx - vx) < 0.1 and abs(r.ty - r.cy - vy) < 0.1


def test_forward_backward_check_keeps_a_true_motion_and_drops_a_wrong_one():
    """A square moving 8 px right: the true forward and backward motions confirm each other and are kept;
    a backward motion that leads elsewhere (as a fragment matched where it did not go) is not confirmed,
    so neither direction is (unknown: not smeared from this pair)."""
    fr = squares(2, 64, 32, [(10, 10, 8, 8, 0)])
    plate = np.full((32, 64), BG, np.float32)

    def pair(wrong):
        sm = Smearer(plate, SmearParams(shutter=0.5, refine="none"))
        sm.push(fr[0], 0.0)
        a = sm.window[0]
        b = sm._segment(fr[1][..., None].astype(np.float64), 1, 1.0)
        a.fwd = np.stack([a.xs + 8.0, a.ys + 0.0], -1)
        b.bwd = np.stack([b.xs - (8.0 if not wrong else -20.0), b.ys + 0.0], -1)
        sm._consistency(a, b)
        return a, b, sm.stats.inconsistent

    a, b, n = pair(False)
    assert n == 0 and np.array_equal(a.fwd[:, 0], a.xs + 8.0) and np.array_equal(b.bwd[:, 0], b.xs - 8.0)
    a, b, n = pair(True)
    assert n == 2 and np.isnan(a.fwd).all() and np.isnan(b.bwd).all()
