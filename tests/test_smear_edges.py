"""tv-smear's edge_motion (tvtools.smear.edges): the structure tensor's tangent and weight against the geometry
of known anti-aliased edges, and a bar sliding along itself against its exposure by quadrature."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tvtools.smear import smear
from tvtools.smear.edges import edge_frame, slide_off
from tvtools.smear.metrics import psnr

BG, FG = 0.4, 0.6


def render(inside, h, w, ss=8, value=None):
    """Pixel averages (h, w) of BG outside and FG (or ``value(x, y)``) inside the indicator ``inside(x, y)``
    (pixel (r, c) covers [c, c + 1] x [r, r + 1]), by ss x ss supersampling."""
    o = (np.arange(ss) + 0.5) / ss
    yy, xx = np.mgrid[0:h, 0:w]
    x = xx[..., None, None] + o[None, None, None, :]
    y = yy[..., None, None] + o[None, None, :, None]
    fg = FG if value is None else value(x, y)
    return np.where(inside(x, y), fg, BG).mean(axis=(-1, -2))


def test_tangent_and_weight_on_a_straight_edge_a_corner_and_a_flat_area():
    """A half-plane's edge at 20 degrees: the tangent is the edge's direction and the weight near 1 on it; at a
    square's corner the weight is low (both directions count), on a flat area 0."""
    a = math.radians(20)
    n = (-math.sin(a), math.cos(a))
    img = render(lambda x, y: (x - 32) * n[0] + (y - 24) * n[1] > 0, 48, 64)
    dist = np.abs((np.arange(64)[None, :] + 0.5 - 32) * n[0] + (np.arange(48)[:, None] + 0.5 - 24) * n[1])
    ys, xs = np.nonzero((dist < 0.8) & (np.abs(np.arange(64) - 32)[None, :] < 20))
    tx, ty, w = edge_frame(img, ys, xs, 1.0)
    assert ys.size > 20
    assert np.all(np.abs(tx * math.cos(a) + ty * math.sin(a)) > 0.999)
    assert np.all(w > 0.8)
    sq = render(lambda x, y: (x > 20) & (x < 44) & (y > 12) & (y < 36), 48, 64)
    _, _, wc = edge_frame(sq, np.array([12, 35, 24]), np.array([20, 43, 8]), 1.0)
    assert wc[0] < 0.5 and wc[1] < 0.5        # corners
    assert wc[2] == 0.0                         # flat: no gradient anywhere in the window


def test_slide_off_removes_the_weighted_tangential_component():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(50, 2))
    ang = rng.uniform(-np.pi, np.pi, 50)
    w = rng.uniform(0, 1, 50)
    tx, ty = np.cos(ang), np.sin(ang)
    out = slide_off(v, tx, ty, w)
    for i in range(50):
        t = np.array([tx[i], ty[i]])
        nrm = np.array([-ty[i], tx[i]])
        assert out[i] @ nrm == pytest.approx(v[i] @ nrm, abs=1e-12)
        assert out[i] @ t == pytest.approx((1 - w[i]) * (v[i] @ t), abs=1e-12)


def test_a_bar_sliding_along_itself_is_closer_to_its_quadrature_exposure():
    """An anti-aliased bar (60 x 10 px, at 20 degrees, faint stripes across it) sliding 3 px per frame along its
    long axis: its long sides look the same all through the shutter, its ends and stripes blur. The true exposure
    (a render every 1/32 of the shutter, averaged) is matched better with the motion along the sides removed than
    with Eq. 5's full motion (which ends below the still), and better than the still."""
    a = math.radians(20)
    u, n = (math.cos(a), math.sin(a)), (-math.sin(a), math.cos(a))
    h, w, v, s = 64, 112, 3.0, 0.5

    def bar(t):
        cx, cy = 40 + v * t * u[0], 32 + v * t * u[1]

        def inside(x, y):
            return (np.abs((x - cx) * u[0] + (y - cy) * u[1]) < 30) & (np.abs((x - cx) * n[0] + (y - cy) * n[1]) < 5)

        def value(x, y):
            return FG + 0.05 * np.sin(2 * np.pi * ((x - cx) * u[0] + (y - cy) * u[1]) / 9)

        return render(inside, h, w, value=value)

    frames = np.stack([bar(k) for k in range(5)]).astype(np.float32)
    true = np.mean([bar(2 + t) for t in np.linspace(-s / 2, s / 2, 33)], axis=0)
    plate = np.full((h, w), BG, np.float32)
    kw = dict(background=plate, refine="none")
    full = smear(frames, np.arange(5.0), s, edge_motion="full", **kw)[2]
    across = smear(frames, np.arange(5.0), s, edge_motion="across", **kw)[2]
    assert psnr(across, true) > psnr(full, true) + 4
    # measured: full 52.9 dB (below the still: the sides resampled), across 58.4, the still 55.6
    assert psnr(across, true) > psnr(frames[2], true) + 2


def test_edge_motion_choice_is_checked():
    from tvtools.smear.api import InputError

    with pytest.raises(InputError, match="edge_motion"):
        smear(np.zeros((2, 8, 8), np.float32), [0.0, 1.0], 0.5, edge_motion="along")
