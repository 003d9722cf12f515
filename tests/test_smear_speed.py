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
from tvtools.smear.matching import ncc_direct, ncc_map, rotated_mask, rotated_template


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
