"""tv-smear's speed-ups against independent references: the TV-L1 correction on one box per part of the
blobs (disjoint boxes covering the region; the known sub-pixel motion, and tv-aeiflow's TV-L1 on the one box
around all of them), the NCC map's Numba kernel (its numpy reference and the direct definition), and the
rotated templates' Numba kernel (scipy.ndimage.map_coordinates)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from tvtools.aeiflow.api import tvl1_flow
from tvtools.smear.blobs import find_blobs
from tvtools.smear.correction import _boxes, corrected, correction_flow
from tvtools.smear.matching import Target, ncc_direct, ncc_map, rotated_mask, rotated_template


def _two_patches(shift=(0.6, -0.4), contrast=(1.0, 0.25), H=150, W=260, seed=5):
    """A flat set with two textured discs far apart (the second of lower contrast), and the same image with
    both discs moved by ``shift`` (dx, dy) px (cubic-spline resampling): (pred, actual, region)."""
    rng = np.random.default_rng(seed)
    tex = ndimage.gaussian_filter(rng.random((H, W)), 1.5)
    tex = (tex - tex.mean()) / tex.std()
    yy, xx = np.mgrid[0:H, 0:W]
    a = np.full((H, W), 0.3)
    region = np.zeros((H, W), bool)
    for (cx, cy), c in zip(((55, 60), (200, 95)), contrast, strict=True):
        disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= 24 ** 2
        a = np.where(disc, 0.5 + 0.1 * c * tex, a)
        region |= (xx - cx) ** 2 + (yy - cy) ** 2 <= 27 ** 2
    dx, dy = shift
    b = ndimage.shift(a, (dy, dx), order=3, mode="nearest")
    return a.astype(np.float32), b.astype(np.float32), region


def test_boxes_are_disjoint_and_cover_the_region_with_the_margin():
    region = np.zeros((100, 120), bool)
    region[10:20, 10:20] = True     # alone
    region[60:70, 30:40] = True     # these two are 6 px apart: their grown boxes overlap, merged
    region[60:70, 46:56] = True
    region[95:100, 110:120] = True  # at the corner: clipped to the image
    boxes = _boxes(region, 8)
    assert len(boxes) == 3
    cover = np.zeros(region.shape, np.int32)
    for y0, y1, x0, x1 in boxes:
        cover[y0:y1, x0:x1] += 1
    assert cover.max() == 1                                   # disjoint
    assert (cover[ndimage.binary_dilation(region, np.ones((17, 17)))] == 1).all()  # region + 8 px, all inside
    assert (2, 28, 2, 28) in boxes and (52, 78, 22, 64) in boxes and (87, 100, 102, 120) in boxes


def test_split_correction_recovers_the_motion_as_the_one_box_does():
    """Two discs, 0.6 px right and 0.4 px up, one at a quarter of the other's contrast (each box normalised on
    its own, compensated by its TV weight): the split correction (one box per disc) finds the shift at the
    discs' inner pixels within 0.1 px, and agrees with tv-aeiflow's TV-L1 on the one box around both within
    0.1 px on average over the whole region (edges included)."""
    pred, actual, region = _two_patches()
    flows = correction_flow(pred, actual, region, preset="fast", max_motion=8.0)
    assert len(flows) == 2
    inner = ndimage.binary_erosion(region, iterations=8)
    for disc in (slice(0, 130), slice(130, None)):
        ys, xs = np.nonzero(inner[:, disc])
        xs = xs + (disc.start or 0)
        cx, cy = corrected(xs.astype(float), ys.astype(float), flows, limit=8.0)
        assert abs(np.median(cx - xs) - 0.6) < 0.1 and abs(np.median(cy - ys) + 0.4) < 0.1
    # the reference: tv-aeiflow on the bounding box of the whole region grown by the same 12 px
    ys, xs = np.nonzero(region)
    y0, y1, x0, x1 = ys.min() - 12, ys.max() + 13, xs.min() - 12, xs.max() + 13
    one = tvl1_flow(pred[y0:y1, x0:x1], actual[y0:y1, x0:x1], preset="fast", max_motion=8.0)
    ox, oy = corrected(xs.astype(float), ys.astype(float), [(one, (y0, x0))], limit=8.0)
    cx, cy = corrected(xs.astype(float), ys.astype(float), flows, limit=8.0)
    assert np.mean(np.hypot(cx - ox, cy - oy)) < 0.1
    assert correction_flow(pred, actual, np.zeros_like(region)) == []


@pytest.mark.parametrize("plain", [False, True])
@pytest.mark.parametrize("masked", [False, True])
def test_ncc_map_kernel_equals_the_reference_and_the_direct_definition(plain, masked):
    """The FFT NCC map's scores by the Numba kernel equal the numpy reference (to rounding), and both equal the
    direct definition (ncc_direct: sums over the template's pixels) at every placement wholly inside; a flat
    part of the image (zero variance) scores 0."""
    rng = np.random.default_rng(11)
    img = rng.random((70, 90)).astype(np.float32)
    img[:, :25] = 0.5
    t = rng.random((13, 17)).astype(np.float32)
    m = rng.random((13, 17)) > 0.3 if masked else None
    a = ncc_map(img, t, plain=plain, mask=m)
    b = ncc_map(img, t, plain=plain, mask=m, engine="numpy")
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    d = ncc_direct(img, t, plain=plain, mask=m)
    np.testing.assert_allclose(a[12 : 12 + d.shape[0], 16 : 16 + d.shape[1]], d, rtol=0, atol=1e-9)
    if not plain:
        assert np.all(a[12:40, 16:22] == 0.0)   # windows wholly on the flat part
    assert a.max() <= 1.0 and a.min() >= -1.0


def test_rotated_template_kernel_equals_map_coordinates():
    """The Numba bilinear rotation of a blob (template and mask) equals scipy.ndimage.map_coordinates (order 1,
    zero outside), also for a blob at the image's corner, over angles from -86 to +86 degrees."""
    rng = np.random.default_rng(2)
    img = np.zeros((90, 120), np.float32)
    yy, xx = np.mgrid[0:90, 0:120]
    sh = (((xx - 60) / 21) ** 2 + ((yy - 40) / 9) ** 2 <= 1) | ((xx < 7) & (yy < 5))
    img[sh] = rng.random(int(sh.sum())) + 0.5
    labels, blobs = find_blobs(sh, img, min_area=4)
    assert len(blobs) == 2
    for bl in blobs:
        src = np.where(labels == bl.label, img, 0).astype(np.float32)
        for phi in np.radians(np.linspace(-86, 86, 23)):
            t, oy, ox = rotated_template(src, bl, phi)
            r, ry, rx = rotated_template(src, bl, phi, engine="numpy")
            assert (oy, ox) == (ry, rx)
            np.testing.assert_allclose(t, r, rtol=0, atol=1e-6)
            assert t.max() > 0.5
            np.testing.assert_array_equal(rotated_mask(bl, phi, t.shape), rotated_mask(bl, phi, t.shape, engine="numpy"))


@pytest.mark.parametrize("plain", [False, True])
def test_valid_ncc_map_equals_the_direct_definition(plain):
    """The masked NCC on the placements wholly inside (``valid``: circular correlations of the image's size, no
    padding for the template) equals the direct definition (ncc_direct) and the full correlation's inner part."""
    rng = np.random.default_rng(12)
    img = rng.random((61, 83)).astype(np.float32)
    img[:, :20] = 0.4
    t = rng.random((15, 11)).astype(np.float32)
    m = rng.random((15, 11)) > 0.3
    v = ncc_map(img, t, plain=plain, mask=m, valid=True)
    d = ncc_direct(img, t, plain=plain, mask=m)
    assert v.shape == d.shape == (47, 73)
    np.testing.assert_allclose(v, d, rtol=0, atol=1e-9)
    f = ncc_map(img, t, plain=plain, mask=m)
    np.testing.assert_allclose(v, f[14 : 14 + 47, 10 : 10 + 73], rtol=0, atol=1e-9)


@pytest.mark.parametrize("where", ["inside", "left", "bottom-right"])
def test_masked_search_finds_a_known_placement_and_agrees_with_the_full_correlation(where):
    """A patch of a textured frame (a disc-shaped mask; outside the image the patch is zero, as the frame's zero
    padding) is found by the masked search where it was cut, score 1, inside the frame and partly beyond its
    left or bottom-right border; the full correlation of the whole frame (Target.search) finds the same."""
    rng = np.random.default_rng(4)
    H, W, h, w = 90, 130, 21, 25
    img = (ndimage.gaussian_filter(rng.random((H, W)), 1.5) * 4 + 0.1).astype(np.float32)
    ty, tx = {"inside": (37, 61), "left": (30, -7), "bottom-right": (H - 15, W - 18)}[where]
    pad = np.pad(img, ((h, h), (w, w)))
    t = pad[ty + h : ty + 2 * h, tx + w : tx + 2 * w].copy()
    yy, xx = np.mgrid[0:h, 0:w]
    m = ((yy - 10) / 10.5) ** 2 + ((xx - 12) / 12.5) ** 2 <= 1
    moving = np.zeros((H, W), bool)
    moving[max(ty, 0) : ty + h, max(tx, 0) : tx + w] = True
    target = Target(img, moving=moving)
    oy, ox = 10.0, 12.0
    v, cx, cy = target.masked_search(t, oy, ox, m, (h + 4, w + 6))
    assert v == pytest.approx(1.0, abs=1e-9)
    assert abs(cx - (tx + ox)) < 0.05 and abs(cy - (ty + oy)) < 0.05   # the parabola's sub-pixel offset only
    # a window narrower than the template (a search range of a few px): the full correlation of its crop
    narrow = (max(ty, 0) + 3, max(ty, 0) + 9, max(tx, 0) - 2, max(tx, 0) + w + 2)
    got = target.masked_search(t, oy, ox, m, (h, w), window=narrow)
    assert np.isfinite(got).all() and got == target.search(t, oy, ox, mask=m, window=narrow)
    target.y0, target.y1, target.x0, target.x1 = 0, H, 0, W  # the full correlation over the whole frame
    vf, fx, fy = target.search(t, oy, ox, mask=m)
    assert vf == pytest.approx(v, abs=1e-9) and fx == pytest.approx(cx, abs=1e-6) and fy == pytest.approx(cy, abs=1e-6)


def test_both_directions_tracked_at_once_give_what_one_thread_gives(monkeypatch):
    """Both directions of every pair are tracked at once with threads > 1 (each with its share of the threads),
    their TV-L1 corrections (3 boxes per pair at first) at once too (tv-aeiflow's kernels release the GIL): the
    output, the counts and the automatic foreground equal those of one thread doing everything in turn; and
    the smear is there (a textured square moving 6 px per frame leaves a trail to each side)."""
    from tvtools.smear import Smearer, SmearParams

    rng = np.random.default_rng(8)
    H, W, n = 72, 120, 5
    tex = ndimage.gaussian_filter(rng.random((H + 40, W + 40)), 1.0) * 0.6 + 0.3
    frames = np.full((n, H, W), 0.1, np.float32)
    for k in range(n):
        for x0, y0, vx, vy in ((10, 8, 6, 1), (70, 40, -5, -2), (15, 52, 4, -1)):
            x, y = x0 + k * vx, y0 + k * vy
            frames[k, y : y + 14, x : x + 14] = tex[y0 : y0 + 14, x0 : x0 + 14]
    plate = np.full((H, W), 0.1, np.float32)
    import tvtools.smear.correction as corr

    boxes, real = [], corr._boxes
    monkeypatch.setattr(corr, "_boxes", lambda *a: boxes.append(len(real(*a))) or real(*a))
    outs, stats, fgs = [], [], []
    for threads in (1, 2):
        sm = Smearer(plate, SmearParams(shutter=0.5, threads=threads, foreground="auto", refine="fast"))
        o = [x for k in range(n) for x, _ in sm.push(frames[k], float(k))] + [x for x, _ in sm.finish()]
        outs.append(np.stack(o))
        st = sm.stats
        stats.append((st.blobs, st.matched, st.verified, st.masked_searches, st.static_blobs, st.rejected,
                      st.inconsistent, st.scores))
        fgs.append(sm.fg.copy())
    np.testing.assert_array_equal(outs[0], outs[1])
    assert stats[0] == stats[1] and stats[0][0] == 3 * 2 * (n - 1)
    np.testing.assert_array_equal(fgs[0], fgs[1])
    assert max(boxes) >= 3  # the corrections had several boxes to solve at once
    # frame 2's first square covers columns 22..35 of rows 10..23; a quarter period each way, its trail 1.5 px
    assert frames[2, 15, 21] == frames[2, 15, 36] == np.float32(0.1)
    assert outs[0][2, 15, 21] > 0.15 and outs[0][2, 15, 36] > 0.15


def test_partial_transforms_equal_scipy_fft():
    """The template's transform along its own rows only equals scipy.fft.rfft2 of the zero-padded template, and
    the inverse transform of only the rows and columns wanted equals that part of scipy.fft.irfft2."""
    from scipy import fft as sfft

    from tvtools.smear.matching import _irfft2_part, _rfft2_small

    rng = np.random.default_rng(6)
    fs = [sfft.next_fast_len(150, True), sfft.next_fast_len(171, True)]
    t = rng.random((37, 52))
    np.testing.assert_allclose(_rfft2_small(t, fs), sfft.rfft2(t, fs), rtol=0, atol=1e-12)
    spec = sfft.rfft2(rng.random((150, 171)), fs) * sfft.rfft2(t, fs)
    want = sfft.irfft2(spec, fs)
    got = _irfft2_part(spec, fs, slice(36, 150), slice(51, 171))
    assert got.shape == (114, 120)
    np.testing.assert_allclose(got, want[36:150, 51:171], rtol=0, atol=1e-9 * np.abs(want).max())


def test_correction_boxes_in_turn_equal_boxes_in_threads():
    """The split correction's boxes solved one after the other with all the threads give the flows that boxes in
    parallel threads (one Numba thread each, at once: tv-aeiflow's two-frame kernels release the GIL) give, and
    both recover the known shift."""
    pred, actual, region = _two_patches(shift=(-0.5, 0.7))
    par = correction_flow(pred, actual, region, preset="fast", max_motion=8.0, threads=2)
    seq = correction_flow(pred, actual, region, preset="fast", max_motion=8.0, threads=2, box_threads=False)
    assert len(par) == len(seq) == 2
    for (fa, oa), (fb, ob) in zip(par, seq, strict=True):
        assert oa == ob
        np.testing.assert_array_equal(fa, fb)
    ys, xs = np.nonzero(ndimage.binary_erosion(region, iterations=8))
    cx, cy = corrected(xs.astype(float), ys.astype(float), seq, limit=8.0)
    assert abs(np.median(cx - xs) + 0.5) < 0.1 and abs(np.median(cy - ys) - 0.7) < 0.1


TWO_FRAME_KERNELS = ("warp3", "warp3_cubic", "_tvl1_inner", "median5", "median_filter")


def test_two_frame_kernels_release_the_gil_and_the_layer_takes_concurrent_calls():
    """The kernels of tv-aeiflow's two-frame TV-L1 (what the correction calls) are compiled without the GIL, and
    after a parallel launch the threading layer is one that takes parallel regions from several threads at once
    (omp here; workqueue would not, and concurrent_safe says so)."""
    import numba

    from tvtools.aeiflow import _kernels as K

    for name in TWO_FRAME_KERNELS:
        opts = getattr(K, name).targetoptions
        assert opts.get("nogil") is True and opts.get("cache", True), name
    u = np.random.default_rng(1).random((20, 20)).astype(np.float32)
    out = np.empty_like(u)
    K.median5(u, K.MEDIAN25, out)
    np.testing.assert_array_equal(out[2:-2, 2:-2], ndimage.median_filter(u, 5)[2:-2, 2:-2])
    layer = numba.threading_layer()
    assert K.concurrent_safe() is (layer in ("omp", "tbb"))
    assert layer in ("omp", "tbb", "workqueue")
    # in a fresh process, before any parallel launch, concurrent_safe makes one to learn the layer
    import subprocess
    import sys

    code = ("import numba\nfrom tvtools.aeiflow import _kernels as K\nok = K.concurrent_safe()\n"
            "print(ok, numba.threading_layer())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(layer in ("omp", "tbb")), layer]


def test_tvl1_solves_in_threads_at_once_equal_solves_in_turn():
    """Four different pairs solved at once in four Python threads (1 and 2 Numba threads each) give bit for bit
    the flows of the same solves one after the other, and each recovers its known shift."""
    from concurrent.futures import ThreadPoolExecutor

    shifts = [(0.6, -0.4), (-0.5, 0.7), (1.2, 0.3), (-0.8, -1.1)]
    pairs = [_two_patches(shift=sh, seed=10 + k)[:2] for k, sh in enumerate(shifts)]
    seq = [tvl1_flow(a, b, preset="fast", max_motion=8.0, threads=1) for a, b in pairs]
    for nthreads in (1, 2):
        with ThreadPoolExecutor(4) as pool:
            par = list(pool.map(lambda ab, n=nthreads: tvl1_flow(*ab, preset="fast", max_motion=8.0, threads=n),
                                pairs))
        for f, g in zip(par, seq, strict=True):
            np.testing.assert_array_equal(f, g)
    _, _, region = _two_patches()
    inner = ndimage.binary_erosion(region, iterations=8)
    for f, (dx, dy) in zip(seq, shifts, strict=True):
        assert abs(np.median(f[..., 0][inner]) - dx) < 0.1 and abs(np.median(f[..., 1][inner]) - dy) < 0.1


def test_correction_without_a_thread_safe_layer_solves_in_turn(monkeypatch):
    """Where the threading layer cannot take concurrent parallel regions (workqueue), the boxes are solved one
    after the other in the calling thread and tv-aeiflow runs one solve at a time (its lock), with the same
    flows as the boxes in threads."""
    import threading

    import tvtools.aeiflow.api as aei
    from tvtools.aeiflow import _kernels as K
    from tvtools.aeiflow import solver

    pred, actual, region = _two_patches(shift=(0.4, 0.5))
    par = correction_flow(pred, actual, region, preset="fast", max_motion=8.0, threads=2)
    callers, held = [], []
    real = solver.solve_tvl1

    def spy(*a, **kw):
        callers.append(threading.get_ident())
        held.append(aei._SOLVE_LOCK.locked())
        return real(*a, **kw)

    monkeypatch.setattr(K, "concurrent_safe", lambda: False)
    monkeypatch.setattr(solver, "solve_tvl1", spy)
    seq = correction_flow(pred, actual, region, preset="fast", max_motion=8.0, threads=2)
    assert len(callers) == 2 and set(callers) == {threading.get_ident()} and all(held)
    assert not aei._SOLVE_LOCK.locked()
    for (fa, oa), (fb, ob) in zip(par, seq, strict=True):
        assert oa == ob
        np.testing.assert_array_equal(fa, fb)
