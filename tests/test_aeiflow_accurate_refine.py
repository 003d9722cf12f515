"""The occlusion post-pass of the accurate preset (tvtools/aeiflow/occlusion_refine.py)
against closed forms, a brute-force Dijkstra, a layered scene rendered here by
supersampling, and the ``square`` scene's ground truth."""

from __future__ import annotations

import heapq

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from tvtools.aeiflow import occlusion_refine as OR
from tvtools.aeiflow.morph import morph_fields
from tvtools.aeiflow.params import preset


def texture(h, w, seed=0, sigma=0.12):
    """Smooth random texture in [0, 1] (band-limited noise, periodic)."""
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.normal(size=(h, w)))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    img = np.real(np.fft.ifft2(f * np.exp(-(fx ** 2 + fy ** 2) / (2 * sigma ** 2))))
    return ((img - img.min()) / (img.max() - img.min())).astype(np.float32)


def shifted(tex, dx, dy):
    """tex(x - dx, y - dy): the texture moved by (dx, dy) px (periodic, cubic)."""
    h, w = tex.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    return map_coordinates(tex.astype(np.float64), [yy - dy, xx - dx], order=3, mode="grid-wrap").astype(np.float32)


def test_fill_unseen_closed_form():
    w1 = np.zeros((2, 3, 2), np.float32)
    w1[..., 0] = 1.0
    w2 = np.zeros((2, 3, 2), np.float32)
    w2[..., 1] = 2.0
    s = np.array([[0.0, 0.1, 0.5], [0.85, 1.0, 0.2]], np.float32)
    a, b = OR.fill_unseen(w1, w2, s, hi=0.8)
    late = s > 0.8
    early = s < 0.2  # 1 - hi
    np.testing.assert_array_equal(b[late], [[1.0, 0.0]] * late.sum())
    np.testing.assert_array_equal(a[early], [[0.0, 2.0]] * early.sum())
    mid = ~late & ~early
    np.testing.assert_array_equal(a[mid], w1[mid])
    np.testing.assert_array_equal(b[mid], w2[mid])
    assert w1[..., 1].max() == 0 and w2[..., 0].max() == 0  # inputs untouched


def test_unreliable_flags_a_wrong_patch_only():
    tex = texture(48, 64, seed=3)
    i2 = shifted(tex, 3.0, 2.0)
    flow = np.zeros((48, 64, 2), np.float32)
    flow[...] = (3.0, 2.0)
    flow[20:30, 25:40] = (-4.0, 1.0)
    bad, m = OR.unreliable(tex, i2, flow)
    patch = np.zeros(bad.shape, bool)
    patch[21:29, 26:39] = True  # the interior (the 3x3 mean blurs the rim)
    assert bad[patch].mean() > 0.9
    far = np.ones(bad.shape, bool)
    far[18:32, 23:42] = False
    assert bad[far].mean() < 0.01
    assert m >= OR.FLOOR


def _dijkstra_bruteforce(img, sources, gamma):
    """Distances from the nearest of ``sources`` (flat indices), heapq, over
    the same 8-connected costs |step| + gamma |delta I|."""
    h, w = img.shape
    dist = np.full((h, w), np.inf)
    heap = []
    for i in sources:
        y, x = divmod(int(i), w)
        dist[y, x] = 0.0
        heapq.heappush(heap, (0.0, y, x))
    while heap:
        d, y, x = heapq.heappop(heap)
        if d > dist[y, x]:
            continue
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                yy, xx = y + dy, x + dx
                if (dy or dx) and 0 <= yy < h and 0 <= xx < w:
                    nd = d + np.hypot(dx, dy) + gamma * abs(float(img[yy, xx]) - float(img[y, x]))
                    if nd < dist[yy, xx]:
                        dist[yy, xx] = nd
                        heapq.heappush(heap, (nd, yy, xx))
    return dist.ravel()


def test_geodesic_source_matches_bruteforce_dijkstra():
    """The source returned is a nearest reliable pixel: its geodesic distance
    equals the multi-source minimum (ties may pick either)."""
    rng = np.random.default_rng(5)
    img = rng.uniform(0, 1, (14, 17)).astype(np.float32)
    bad = rng.uniform(size=img.shape) < 0.7
    good = np.flatnonzero(~bad.ravel())
    for gamma in (0.0, 3.0, 300.0):
        got = OR.geodesic_source(img, bad, gamma)
        assert (got[good] == good).all()
        nearest = _dijkstra_bruteforce(img, good, gamma)
        reached = np.empty_like(nearest)
        for src in np.unique(got):
            mine = got == src
            reached[mine] = _dijkstra_bruteforce(img, [src], gamma)[mine]
        np.testing.assert_allclose(reached, nearest, rtol=1e-6, atol=1e-5)
        assert nearest.max() > 0
    assert (OR.geodesic_source(img, np.ones(img.shape, bool)) == -1).all()


def test_geodesic_source_does_not_cross_an_edge():
    img = np.zeros((20, 30), np.float32)
    img[:, 15:] = 1.0  # a step edge at column 15
    bad = np.zeros(img.shape, bool)
    bad[:, 10:15] = True  # bad pixels left of the edge, right next to it
    src = OR.geodesic_source(img, bad, 3000.0).reshape(img.shape)
    cols = src[bad] % 30
    assert (cols < 10).all()  # filled from the left, never across the edge


def test_verified_fill_restores_visible_pixels_and_keeps_occluded_ones():
    h, w = 48, 64
    tex = texture(h, w, seed=7)
    i2 = shifted(tex, 3.0, 2.0)
    other = texture(h, w, seed=8)
    i2[30:42, 5:20] = other[30:42, 5:20]  # an "occluder" in I2: no flow maps I1 there
    flow = np.zeros((h, w, 2), np.float32)
    flow[...] = (3.0, 2.0)
    flow[8:18, 30:45] = (-5.0, 0.0)  # wrong flow on visible pixels
    flow[27:39, 2:17] = (9.0, -7.0)  # the occluded pixels' own flow
    out, took = OR.verified_fill(tex, i2, flow)
    assert np.abs(out[9:17, 31:44] - (3.0, 2.0)).max() < 1e-6
    core = (slice(30, 36), slice(6, 14))
    assert np.abs(out[core] - (9.0, -7.0)).max() < 1e-6  # kept: no candidate passes the test there
    assert took[9:17, 31:44].all()


def render_layers(h=72, w=96, vfront=(10.0, 0.0), vback=(0.0, 15.0), box=(24, 54, 20, 50), n=96, seed=11):
    """A textured square (rows box[0]:box[1], columns box[2]:box[3] at t = 0)
    moving vfront px per exposure in front of a background moving vback:
    I1 (t = 0), B (mean of n instants over [0, 1], midpoints), I2 (t = 1), the
    true w1, w2 (B's frame: the motion of the surface seen at t = 0 / t = 1) and
    the covered band (background pixels of I1 hidden at t = 1)."""
    back = texture(h, w, seed=seed)
    front = 0.3 + 0.7 * texture(h, w, seed=seed + 1, sigma=0.15)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)

    def frame(t):
        b = map_coordinates(back.astype(np.float64), [yy - t * vback[1], xx - t * vback[0]], order=3, mode="grid-wrap")
        f = map_coordinates(front.astype(np.float64), [yy - t * vfront[1], xx - t * vfront[0]], order=3,
                            mode="grid-wrap")
        inside = inside_at(t)
        return np.where(inside, f, b)

    def inside_at(t):
        y0, y1, x0, x1 = box
        return ((yy - t * vfront[1] >= y0) & (yy - t * vfront[1] < y1) & (xx - t * vfront[0] >= x0)
                & (xx - t * vfront[0] < x1))

    i1, i2 = frame(0.0), frame(1.0)
    blur = np.mean([frame((k + 0.5) / n) for k in range(n)], axis=0)
    in1, in2 = inside_at(0.0), inside_at(1.0)
    w1 = np.where(in1[..., None], vfront, vback).astype(np.float32)
    w2 = np.where(in2[..., None], vfront, vback).astype(np.float32)
    covered = in2 & ~in1
    return [a.astype(np.float32) for a in (i1, blur, i2)], w1, w2, in1, in2, covered


@pytest.mark.parametrize("seed", [11, 12])
def test_refine_recovers_a_covered_band_from_the_swapped_minimum(seed):
    """square's motions (object (10, 0), background (0, 15) px per exposure),
    rendered here; the pass must move the covered band to the background's motion."""
    (i1, blur, i2), tw1, tw2, in1, in2, covered = render_layers(seed=seed)
    lo, hi = min(i1.min(), blur.min(), i2.min()), max(i1.max(), blur.max(), i2.max())
    i1, blur, i2 = ((x - lo) / (hi - lo) for x in (i1, blur, i2))
    # the local minimum the solver ends in on some draws: s = 1 over the object and
    # the band, w1 the object's motion there, w2 unseen (a blend of the two motions)
    w1, w2 = tw1.copy(), tw2.copy()
    s = np.full(i1.shape, 0.5, np.float32)
    obj = in1 | covered
    s[obj] = 1.0
    w1[covered] = (10.0, 0.0)
    w2[obj] = (5.0, 7.5)
    truth_fwd = np.where(in1[..., None], (10.0, 0.0), (0.0, 15.0))
    before, _ = morph_fields(i1, i2, w1, w2, s)
    err0 = np.hypot(*(before - truth_fwd).transpose(2, 0, 1))
    assert err0[covered].mean() > 4.0  # the band carries the object's motion
    p = preset("aei", "accurate")
    v1, v2, s2, fw, bw = OR.refine(i1, blur, i2, w1, w2, s, 0.0, 0.0, p)
    err = np.hypot(*(fw - truth_fwd).transpose(2, 0, 1))
    assert err[covered].mean() < 1.0
    assert err.mean() < 0.5 * err0.mean()
    band_w1 = np.hypot(*(v1[covered] - (0.0, 15.0)).T)
    assert np.median(band_w1) < 0.5  # w1 in the band is the background's
    assert np.all(np.isfinite(fw)) and np.all(np.isfinite(bw)) and 0 <= s2.min() and s2.max() <= 1


def test_refine_without_unreliable_pixels_is_the_morph():
    tex = texture(40, 48, seed=2)
    w = np.zeros((40, 48, 2), np.float32)
    s = np.full((40, 48), 0.5, np.float32)
    v1, v2, s2, fw, bw = OR.refine(tex, tex, tex, w, w, s, 0.0, 0.0, preset("aei", "accurate"))
    assert np.abs(fw).max() == 0 and np.abs(bw).max() == 0
    np.testing.assert_array_equal(s2, s)


@pytest.mark.parametrize("kind", ["noise", "constant", "saturated"])
def test_refine_stays_finite_and_in_range(kind):
    rng = np.random.default_rng(4)
    shape = (40, 48)
    if kind == "noise":
        imgs = [rng.uniform(0, 1, shape).astype(np.float32) for _ in range(3)]
    elif kind == "constant":
        imgs = [np.full(shape, 0.5, np.float32)] * 3
    else:
        imgs = [np.where(rng.uniform(size=shape) < 0.5, 0.0, 1.0).astype(np.float32) for _ in range(3)]
    w1 = rng.uniform(-6, 6, shape + (2,)).astype(np.float32)
    w2 = rng.uniform(-6, 6, shape + (2,)).astype(np.float32)
    s = rng.uniform(0, 1, shape).astype(np.float32)
    v1, v2, s2, fw, bw = OR.refine(*imgs, w1, w2, s, 0.0, 0.0, preset("aei", "accurate"))
    for a in (v1, v2, s2, fw, bw):
        assert np.all(np.isfinite(a))
    assert 0 <= s2.min() and s2.max() <= 1
    # every motion it assigns is one it was given (own or a neighbour's, binned)
    assert np.abs(v1).max() <= 6 + 1e-3 and np.abs(v2).max() <= 6 + 1e-3


def test_refine_with_long_gaps_is_the_morph():
    (i1, blur, i2), tw1, tw2, in1, in2, covered = render_layers(seed=11)
    s = np.full(i1.shape, 1.0, np.float32)
    w1 = tw1.copy()
    w1[covered] = (10.0, 0.0)
    v1, v2, s2, fw, bw = OR.refine(i1, blur, i2, w1, tw2, s, 0.76, 0.09, preset("aei", "accurate"))
    f0, b0 = morph_fields(i1, i2, w1, tw2, s, 0.76, 0.09)
    np.testing.assert_array_equal(fw, f0)
    np.testing.assert_array_equal(bw, b0)
    assert v1 is w1 and s2 is s


def test_square_bad_draw_reaches_the_occlusion_goal():
    """square, texture draw 1 (the solver's swapped minimum: occluded 3.9 px):
    with the pass, occluded pixels <= 1.0 px (issue 7's goal) and all <= 0.2 px."""
    pytest.importorskip("numba")
    from tvtools.aeiflow import aei_flow
    from tvtools.aeiflow.api import normalise
    from tvtools.aeiflow.metrics import endpoint_error
    from tvtools.scenes import get_scene

    sc = get_scene("square", seed=1)
    unit = float(sc.describe()["params"].get("unit", 1 / 30))
    i1, i2, blur = sc.render(0.0), sc.render(unit), sc.exposure(0.0, unit)
    truth = sc.flow(0.0, unit)
    occ = sc.occlusion(0.0, unit).mask.astype(bool)
    res = aei_flow(i1, blur, i2, preset="accurate", occ_refine=False)  # the solve alone, then the pass here
    (a, b, c), _, _ = normalise(i1, blur, i2)
    _, _, _, fw, _ = OR.refine(a, b, c, res.w1, res.w2, res.s, 0.0, 0.0, res.params)
    e0, e1 = endpoint_error(res.forward, truth), endpoint_error(fw, truth)
    assert e0[occ].mean() > 2.0  # the draw is a hard one for the solver alone
    assert e1[occ].mean() <= 1.0
    assert e1.mean() <= 0.2
