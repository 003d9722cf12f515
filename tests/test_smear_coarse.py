"""tv-smear's coarse-to-fine blob search against independent references: a known rigid motion, the known
translation of a template, and the fall-back for templates too small to coarsen."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from tvtools.smear.blobs import find_blobs
from tvtools.smear.matching import Target, track_blob, wrap_half_turn


def _moved_blob(phi_deg, dx, dy, H=160, W=240, seed=3):
    rng = np.random.default_rng(seed)
    tex = ndimage.gaussian_filter(rng.random((H, W)), 2.0) * 3 + 0.2
    yy, xx = np.mgrid[0:H, 0:W]
    cx, cy = 60.0, 90.0
    shape = ((xx - cx) / 26) ** 2 + ((yy - cy) / 14) ** 2 <= 1
    a = shape * tex
    phi, tx, ty = math.radians(phi_deg), cx + dx, cy + dy
    c, s = math.cos(phi), math.sin(phi)
    mat = np.array([[c, -s], [s, c]])
    offset = np.array([cy, cx]) - mat @ np.array([ty, tx])
    b = ndimage.affine_transform(a, mat, offset=offset, order=1)
    b_mask = ndimage.affine_transform(shape.astype(float), mat, offset=offset, order=1) > 0.5
    return a, shape, b, b_mask, (phi, cx, cy, tx, ty)


def test_coarse_to_fine_finds_a_large_known_motion():
    """A textured ellipse turned by 11 degrees and moved (+71.3, -37.6) px: the coarse-to-fine search (half
    resolution, then +-3 px at full resolution) recovers the motion as the full-resolution search does."""
    a, shape, b, b_mask, (phi, cx, cy, tx, ty) = _moved_blob(11, 71.3, -37.6)
    labels, blobs = find_blobs(shape, a)
    _, blobs_b = find_blobs(b_mask, b)
    src = np.where(labels == 1, a, 0).astype(np.float32)
    angles = [0.0, wrap_half_turn(blobs_b[0].theta - blobs[0].theta)]
    bx, by = blobs[0].cx, blobs[0].cy
    c, s = math.cos(phi), math.sin(phi)
    ex, ey = c * (bx - cx) - s * (by - cy) + tx, s * (bx - cx) + c * (by - cy) + ty
    for coarse in (2, 1):
        r = track_blob(src, blobs[0], Target(np.where(b_mask, b, 0)), angles, coarse=coarse)
        assert r.score > 0.9
        assert abs(math.degrees(r.phi) - 11) < 0.5, (coarse, math.degrees(r.phi))
        px, py = r.apply([bx], [by])
        assert math.hypot(px[0] - ex, py[0] - ey) < 0.35, (coarse, px[0] - ex, py[0] - ey)


def test_coarse_search_candidates_near_the_truth():
    """The coarse search's best candidate lies within 2 px (one coarse block and its rounding) of where the
    template's centre truly lands (a pure translation by (-23, +17) px)."""
    a, shape, b, b_mask, (_, cx, cy, tx, ty) = _moved_blob(0, -23.0, 17.0)
    labels, blobs = find_blobs(shape, a)
    y0, y1, x0, x1 = blobs[0].bbox
    t = a[y0:y1, x0:x1].astype(np.float32) * shape[y0:y1, x0:x1]
    oy, ox = blobs[0].cy - y0, blobs[0].cx - x0
    cands = Target(np.where(b_mask, b, 0)).coarse_search(t, oy, ox, factor=2)
    assert 1 <= len(cands) <= 3
    v, px, py = cands[0]
    assert v > 0.8
    assert math.hypot(px - (blobs[0].cx - 23.0), py - (blobs[0].cy + 17.0)) <= 2.0


def test_coarse_search_declines_tiny_templates():
    """A 3 x 3 template has fewer than 2 blocks a side at half resolution: None (search at full resolution)."""
    img = np.zeros((40, 40), np.float32)
    img[10:13, 10:13] = 1.0
    assert Target(img).coarse_search(np.ones((3, 3), np.float32), 1.0, 1.0, factor=2) is None
