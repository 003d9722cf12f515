"""tv-prefilter's Python API: kernels against closed forms and scipy,
duals against Unser's closed form and biorthogonality, exposure-aware
weights against independent quadrature, the streaming filter against the
sim camera's closed-form grating, the Numba kernels against the numpy
reference and the float32 error bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.interpolate import BSpline

from tvtools.frames import Frame, FrameMeta, StreamHeader
from tvtools.frames.errors import UserError
from tvtools.prefilter import Prefilter, get_kernel, optimal_prefilter, parse_display, prefilter, reconstruct
from tvtools.prefilter import numba_kernels as nk
from tvtools.prefilter import reference as ref
from tvtools.prefilter.kernels import KernelError, gram_sequence

LAM, V = 16.0, 100.0  # the grating scene's defaults


def quad(f, a, b, points=()):
    pts = [p for p in points if a < p < b]
    return integrate.quad(f, a, b, points=pts or None, limit=400, epsabs=1e-13, epsrel=1e-12)[0]


# -- kernels ----------------------------------------------------------------

@pytest.mark.parametrize("spec", ["halfbox", "fullbox", "box:width=2.5", "triangle", "gaussian:sigma=0.3",
                                  "mitchell", "mitchell:B=0,C=0.5", "sinc", "sinc:width=4,window=hann", "strobe",
                                  "npr", "bspline:n=3", "transient:alpha=5"])
def test_kernel_integrals_match_scipy_quad(spec):
    """Weights are integrals of m over intervals: compare with adaptive quadrature of m itself."""
    k = get_kernel(spec)
    f = lambda u: float(k(np.array([u]))[0])  # noqa: E731
    knots = list(k._knots)
    assert quad(f, k.lo, k.hi, knots) == pytest.approx(1.0, abs=1e-9)
    rng = np.random.default_rng(1)
    a = rng.uniform(k.lo - 0.3, k.hi, 12)
    b = a + rng.uniform(0.001, 0.5, 12)
    got = k.integrate(a, b)
    want = [quad(f, max(x, k.lo), min(y, k.hi), knots) if min(y, k.hi) > max(x, k.lo) else 0.0
            for x, y in zip(a, b, strict=True)]
    np.testing.assert_allclose(got, want, atol=1e-11)


def test_kernel_closed_forms():
    m = get_kernel("mitchell")  # B = C = 1/3: m(0) = (6 - 2B)/6 = 8/9, m(1) = 1/18, m(2) = 0
    np.testing.assert_allclose(m(np.array([0.0, 1.0, 2.0, -1.0])), [8 / 9, 1 / 18, 0.0, 1 / 18], atol=1e-14)
    assert m.has_negative_lobes()  # C > 0: negative between |u| = 1 and 2
    assert m(np.array([1.5]))[0] < 0
    assert not get_kernel("mitchell:B=1,C=0").has_negative_lobes()  # the cubic B-spline
    np.testing.assert_allclose(get_kernel("mitchell:B=1,C=0")(np.linspace(-2, 2, 41)),
                               BSpline.basis_element([-2, -1, 0, 1, 2], extrapolate=False)(np.linspace(-2, 2, 41)),
                               atol=1e-14)
    for n in (0, 1, 2, 3, 5):
        u = np.linspace(-(n + 1) / 2 + 1e-9, (n + 1) / 2 - 1e-9, 97)
        knots = np.arange(n + 2) - (n + 1) / 2
        np.testing.assert_allclose(get_kernel(f"bspline:n={n}")(u), BSpline.basis_element(knots)(u), atol=1e-12)
    assert get_kernel("halfbox").support == (-0.25, 0.25) and get_kernel("fullbox").support == (-0.5, 0.5)
    tri = get_kernel("triangle")
    np.testing.assert_allclose(tri(np.array([0.0, 0.5, 1.0])), [1.0, 0.5, 0.0])
    g = get_kernel("gaussian:sigma=0.4")
    z = math.erf(4 / math.sqrt(2))  # truncated at 4 sigma, then normalised
    assert g(np.array([0.0]))[0] == pytest.approx(1 / (0.4 * math.sqrt(2 * math.pi) * z), rel=1e-12)
    s = get_kernel("strobe:pulses=3,width=0.1,span=1.5")
    centres = [-0.5, 0.0, 0.5]
    assert s.integrate(np.array([c - 0.05 for c in centres]), np.array([c + 0.05 for c in centres])) == \
        pytest.approx([1 / 3] * 3, abs=1e-14)
    assert s(np.array([0.25]))[0] == 0.0
    tr = parse_display("transient:alpha=5")  # a partition of unity, asymmetric
    t = np.linspace(0, 1, 11)[:-1]
    np.testing.assert_allclose(tr(t) + tr(t - 1), 1.0, atol=1e-14)
    assert tr(np.array([-0.5]))[0] == pytest.approx(1 - math.exp(-2.5)) and tr(np.array([0.5]))[0] == \
        pytest.approx(math.exp(-2.5))


def test_npr_is_a_blurred_exponential_afterglow():
    k = get_kernel("npr:width=4,decay=2,blur=0.1")
    raw = lambda v: math.exp(v / 2) if -4 <= v <= 0 else 0.0  # noqa: E731
    phi = lambda x: math.exp(-0.5 * (x / 0.1) ** 2) / (0.1 * math.sqrt(2 * math.pi))  # noqa: E731
    norm = quad(raw, -4, 0) * 1.0
    for u in (-4.1, -3.0, -1.0, -0.05, 0.0, 0.2):
        want = quad(lambda v, u=u: raw(v) * phi(u - v), -4, 0, (u,)) / norm
        assert k(np.array([u]))[0] == pytest.approx(want, abs=1e-10)
    u = np.linspace(-4.5, 0.5, 501)
    assert u[np.argmax(k(u))] > -0.3  # the present is weighted most, the trail falls behind it
    assert k(np.array([-3.0]))[0] < k(np.array([-1.0]))[0] < k(np.array([-0.3]))[0]


def test_custom_kernels_from_files(tmp_path):
    step = tmp_path / "w.txt"
    step.write_text("# tmix-like weights, earliest first\n1\n2\n3\n4\n")
    k = get_kernel(f"custom:file={step},width=1,interp=step")
    edges = np.linspace(-0.5, 0.5, 5)
    np.testing.assert_allclose(k.integrate(edges[:-1], edges[1:]), np.array([1, 2, 3, 4]) / 10, atol=1e-14)
    csv = tmp_path / "k.csv"
    csv.write_text("-1,0\n0,2\n1,0\n")
    k = get_kernel(f"custom:file={csv}")
    np.testing.assert_allclose(k(np.array([-0.5, 0.0, 0.25])), [0.5, 1.0, 0.75])
    np.savez(tmp_path / "k.npz", u=np.array([0.0, 1.0, 2.0]), m=np.array([1.0, 1.0, 0.0]))
    k = get_kernel(f"custom:file={tmp_path / 'k.npz'}")
    assert k.support == (0.0, 2.0) and k.total == pytest.approx(1.0)
    with pytest.raises(KernelError, match="width"):
        get_kernel(f"custom:file={step}")
    with pytest.raises(KernelError, match="no such file"):
        get_kernel("custom:file=nope.txt,width=1")


def test_kernel_spec_errors():
    for spec, word in [("wobble", "unknown kernel"), ("gaussian:sigma=-1", "positive"), ("mitchell:D=1", "D"),
                       ("box:width=abc", "not a number"), ("optimal", "--display"),
                       ("strobe:pulses=4,width=0.5", "overlap")]:
        with pytest.raises(KernelError, match=word):
            get_kernel(spec)
    with pytest.raises(KernelError, match="unknown display"):
        optimal_prefilter("crt")


# -- least-squares optimal pre-filters -------------------------------------

def test_dual_of_box_is_the_box():
    m = optimal_prefilter("box")
    assert m.support == pytest.approx((-0.5, 0.5))
    np.testing.assert_allclose(m(np.linspace(-0.49, 0.49, 25)), 1.0, atol=1e-12)
    assert m.info["condition"] == pytest.approx(1.0)


def test_dual_of_linear_matches_unsers_closed_form():
    """Gram sequence of the linear B-spline: (1/6, 2/3, 1/6); its inverse is
    b_l = sqrt(3) (sqrt(3) - 2)^|l|, so m(l) = b_l at the integers."""
    r = parse_display("linear")
    np.testing.assert_allclose(gram_sequence(r)[:3], [2 / 3, 1 / 6, 0.0], atol=1e-14)
    m = optimal_prefilter("linear", tol=1e-9)
    b = math.sqrt(3) * (math.sqrt(3) - 2) ** np.abs(np.arange(-4, 5))
    np.testing.assert_allclose(m(np.arange(-4.0, 5.0)), b, rtol=1e-7)
    np.testing.assert_allclose(m(np.array([0.5])), (b[4] + b[5]) / 2, rtol=1e-7)
    assert m.info["condition"] == pytest.approx(3.0, rel=1e-9)  # symbol from 1/3 to 1
    # the multi-peaked ringing shape of 000 Fig. 3.1: alternating peaks at every integer
    u = np.arange(-3.0, 4.0)
    assert np.all(np.sign(m(u)) == [-1, 1, -1, 1, -1, 1, -1]) and m.has_negative_lobes()


@pytest.mark.parametrize("display", ["bspline:n=3", "transient:alpha=5", "bspline:n=2"])
def test_dual_is_biorthogonal_to_the_display_shifts(display):
    """<m, r(. - k)> = delta_k, integrated independently by scipy."""
    r = parse_display(display)
    m = optimal_prefilter(display, tol=1e-8)
    pts = list(np.arange(math.floor(m.lo), math.ceil(m.hi) + 1, 0.5))
    for k in range(0, 4):
        v = quad(lambda u, k=k: m(np.array([u]))[0] * r(np.array([u - k]))[0], max(m.lo, r.lo + k),
                 min(m.hi, r.hi + k), pts)
        assert v == pytest.approx(1.0 if k == 0 else 0.0, abs=2e-6)


def test_optimal_prefilter_gives_the_l2_projection():
    """For s(t) with energy above Nyquist, c_k = <s, m(. - k)> makes the
    residual s - sum c_k r(. - k) orthogonal to every r(. - j) (normal equations)."""
    r = parse_display("linear")
    m = optimal_prefilter("linear", tol=1e-9)

    def s(t):
        return 0.3 + 0.5 * np.sin(2 * np.pi * 0.23 * t) + 0.4 * np.cos(2 * np.pi * 0.71 * t + 0.3)

    ks = np.arange(-5, 5)  # s~ on [j - 1, j + 1] needs c_k for |k - j| <= 2 only
    c = np.array([quad(lambda u, k=k: s(u) * m(np.array([u - k]))[0], k + m.lo, k + m.hi,
                       list(np.arange(k + m.lo, k + m.hi + 1))) for k in ks])
    for j in (-2, 0, 2):
        resid = quad(lambda t, j=j: (s(t) - reconstruct(c, ks.astype(float), r, np.array([t]), 1.0)[0])
                     * r(np.array([t - j]))[0], j - 1, j + 1, [j])
        assert abs(resid) < 1e-7
    # and the plain box pre-filter is not the projection for this display
    box = get_kernel("fullbox")
    cb = np.array([quad(lambda u, k=k: s(u), k - 0.5, k + 0.5) for k in ks])
    resid = quad(lambda t: (s(t) - reconstruct(cb, ks.astype(float), r, np.array([t]), 1.0)[0])
                 * r(np.array([t]))[0], -1, 1, [0])
    assert abs(resid) > 1e-3 and box.total == pytest.approx(1.0)


# -- the streaming filter ---------------------------------------------------

def regular(n, fps, exposure=None):
    return [FrameMeta.regular(i, fps, exposure) for i in range(n)]


def grating_average(x, a, b):
    k = 2 * np.pi / LAM
    return 0.5 + 0.4 * (np.cos(k * (x - V * b)) - np.cos(k * (x - V * a))) / (k * V * (b - a))


def sim_frames(n, fps, exposure=None, width=48, height=2, dtype="float32"):
    from tvtools.drivers import Continuous, open_camera

    cam = open_camera("sim", scene="grating", width=width, height=height, dtype=dtype,
                      program=Continuous(fps, exposure))
    out = []
    with cam:
        header = cam.start()
        for f in cam.frames():
            out.append(f)
            if len(out) == n:
                break
    return header, out


def test_box_output_is_the_grating_average_over_the_output_window():
    """Full-exposure 480 Hz grating frames, box pre-filter of width T (and 2.5 T)
    at 60 Hz with the default phase (support edges on frame edges): every output
    equals the scene's time average over its support (closed form), because the
    frames tile time exactly."""
    header, frames = sim_frames(120, 480.0)
    x = np.arange(48) + 0.5
    for width in (1.0, 2.5):
        pf = Prefilter(header, 60.0, f"box:width={width}")
        outs = pf.run(frames)
        assert len(outs) >= 5
        for o in outs:
            a, b = o.meta.t_start, o.meta.t_end
            assert b - a == pytest.approx(width / 60) and o.meta.tags["t_center"] == pytest.approx((a + b) / 2)
            np.testing.assert_allclose(o.data[1], grating_average(x, a, b), atol=2e-6)


def test_exposure_aware_weights_with_short_exposures_and_gaps():
    """500 Hz, 1.9 ms exposures (gaps of 0.1 ms), box of width T at 60 Hz: each
    frame's weight is its overlap with the output window, normalised."""
    n = 60
    metas = regular(n, 500.0, 1.9e-3)
    rng = np.random.default_rng(3)
    data = rng.random((n, 3, 5)).astype(np.float32)
    header = StreamHeader.for_array(data[0], fps=500.0)
    pf = Prefilter(header, 60.0, "fullbox", phase=0.5)
    outs = pf.run(zip(data, metas, strict=True))
    T = 1 / 60
    for o in outs:
        a, b = o.meta.t_start, o.meta.t_end
        ov = np.array([max(0.0, min(b, m.t_end) - max(a, m.t_start)) for m in metas])
        want = np.tensordot(ov / ov.sum(), data.astype(np.float64), axes=1)
        np.testing.assert_allclose(o.data, want, atol=1e-6)
        assert o.meta.tags["coverage"] == pytest.approx(ov.sum() / T, abs=1e-9)
        assert 0.94 < o.meta.tags["coverage"] < 0.96  # 1.9 of every 2 ms is exposed
    # a static scene keeps its brightness exactly, gaps or not
    const = np.full((n, 3, 5), 0.37, np.float32)
    out, _ = prefilter(const, 60.0, "mitchell", metas=metas)
    np.testing.assert_allclose(out, 0.37, rtol=3e-7)


def test_irregular_timing_and_coded_slots_against_quadrature():
    """Random exposure windows, one frame with a coded shutter (two open slots):
    weights equal scipy's integral of m over exactly the open time."""
    rng = np.random.default_rng(7)
    n = 40
    starts = np.cumsum(rng.uniform(1e-3, 3e-3, n))
    ends = starts + rng.uniform(0, 2e-3, n)
    metas = [FrameMeta(index=i, t_start=a, t_end=b) for i, (a, b) in enumerate(zip(starts, ends, strict=True))]
    metas[20] = metas[20].copy(t_end=metas[20].t_start + 2e-3,
                               tags={"slots": [[metas[20].t_start, metas[20].t_start + 0.5e-3],
                                               [metas[20].t_start + 1.5e-3, metas[20].t_start + 2e-3]]})
    ends[20] = metas[20].t_end
    data = rng.random((n, 2, 3)).astype(np.float32)
    header = StreamHeader.for_array(data[0])
    k = get_kernel("mitchell")
    rate = 100.0
    pf = Prefilter(header, rate, "mitchell", drop_taps=0)
    outs = pf.run(zip(data, metas, strict=True))
    assert outs
    f = lambda u: float(k(np.array([u]))[0])  # noqa: E731
    for o in outs:
        tau = o.meta.tags["t_center"]
        w = []
        for m in metas:
            slots = m.tags.get("slots", [[m.t_start, m.t_end]])
            w.append(sum(quad(f, (a - tau) * rate, (b - tau) * rate, [-1, 0, 1]) for a, b in slots))
        w = np.array(w)
        want = np.tensordot(w / w.sum(), data.astype(np.float64), axes=1)
        np.testing.assert_allclose(o.data, want, atol=2e-6)


def test_instantaneous_samples_stand_for_half_way_to_their_neighbours():
    """Point samples of a linear ramp at irregular times through a symmetric
    kernel: the Voronoi cell weights reproduce a linear signal at tau exactly
    when the cells are symmetric; with regular sampling the error is zero."""
    t = np.arange(80) / 400.0
    metas = [FrameMeta(index=i, t_start=x, t_end=x) for i, x in enumerate(t)]
    data = (3.0 + 50.0 * t)[:, None, None].astype(np.float32) * np.ones((1, 2, 2), np.float32)
    out, om = prefilter(data, 40.0, "triangle", metas=metas)
    taus = np.array([m.tags["t_center"] for m in om])
    np.testing.assert_allclose(out[:, 0, 0], 3.0 + 50.0 * taus, atol=1e-5)


def test_point_kernel_picks_the_frame_holding_the_sample_time():
    data = np.arange(50, dtype=np.float32)[:, None, None] * np.ones((1, 1, 2), np.float32)
    out, om = prefilter(data, 30.0, "point", fps=300.0)
    for o, m in zip(out, om, strict=True):
        assert o[0, 0] == math.floor(m.tags["t_center"] * 300.0 + 1e-9)
    # in a gap between short exposures: the nearest frame
    metas = regular(50, 300.0, 1e-3)
    out, om = prefilter(data, 30.0, "point", metas=metas, phase=0.05)
    for o, m in zip(out, om, strict=True):
        tc = m.tags["t_center"]
        nearest = min(range(50), key=lambda i: max(metas[i].t_start - tc, tc - metas[i].t_end, 0))
        assert o[0, 0] == nearest


@pytest.mark.parametrize("fps,rate", [(500.0, 60.0), (1000.0, 24.0), (60.0, 24.0), (480.0, 60.0)])
def test_rate_ratios_phase_and_metadata(fps, rate):
    n = int(fps * 0.5)
    data = np.zeros((n, 2, 2), np.float32)
    for phase in (None, 0.25):
        out, om = prefilter(data, rate, "mitchell", fps=fps, phase=phase)
        T = 1 / rate
        ph = 0.0 if phase is None else phase
        taus = np.array([m.tags["t_center"] for m in om])
        k = np.rint(taus / T - ph)
        np.testing.assert_allclose(taus, (k + ph) * T, atol=1e-12)
        assert np.all(np.diff(k) == 1)
        np.testing.assert_allclose([m.t_start for m in om], taus - 2 * T, atol=1e-12)
        np.testing.assert_allclose([m.t_end for m in om], taus + 2 * T, atol=1e-12)
        # every output is fully covered by the input, and none is missing
        assert om[0].t_start >= -1e-12 and om[-1].t_end <= n / fps + 1e-12
        assert om[0].t_start - T < 0 and om[-1].t_end + T > n / fps
        assert [m.index for m in om] == list(range(len(om)))


def test_edges_keep_emits_partial_outputs_renormalised():
    data = np.full((40, 1, 2), 5.0, np.float32)
    out, om = prefilter(data, 60.0, "triangle", fps=480.0, edges="keep")
    drop, dm = prefilter(data, 60.0, "triangle", fps=480.0)
    assert len(om) == len(dm) + 2  # one partial output at each end
    cov = [m.tags["coverage"] for m in om]
    assert cov[0] == pytest.approx(0.5) and cov[-1] == pytest.approx(0.5) and cov[1] == pytest.approx(1.0)
    np.testing.assert_allclose(out, 5.0, rtol=1e-6)
    # a kernel whose covered mass is tiny (mitchell's negative tail) is not amplified: those are skipped
    _, mm = prefilter(data, 60.0, "mitchell", fps=480.0, edges="keep")
    assert min(m.tags["coverage"] for m in mm) >= 0.05


def test_memory_is_bounded_by_the_kernel_support():
    data = np.zeros((1, 4, 4), np.uint8)
    header = StreamHeader.for_array(data[0], fps=500.0)
    pf = Prefilter(header, 60.0, "mitchell")
    n_out = 0
    for i in range(3000):
        n_out += len(pf.push(data[0], FrameMeta.regular(i, 500.0)))
    support = 4 * 500 / 60  # 33.3 input frames
    assert pf.stats.held_max <= support + 3 and pf.stats.ring_slots <= support + 8
    assert n_out == 356  # (3000 / 500 - 4 / 60) * 60 + 1 full outputs


def test_asynchronous_mode_gives_the_same_frames_in_order():
    """The worker-thread mode (the CLI's) against the synchronous one, with irregular
    timing that makes the ring buffer grow while outputs are in flight."""
    rng = np.random.default_rng(12)
    n = 400
    starts = np.cumsum(rng.choice([1e-3, 2e-3, 9e-3], n))
    metas = [FrameMeta(index=i, t_start=a, t_end=a + 0.8e-3) for i, a in enumerate(starts)]
    data = rng.integers(0, 255, (n, 9, 11)).astype(np.uint8)
    header = StreamHeader.for_array(data[0])
    sync = Prefilter(header, 60.0, "gaussian:sigma=1.5").run(zip(data, metas, strict=True))
    pa = Prefilter(header, 60.0, "gaussian:sigma=1.5", asynchronous=True)
    outs = []
    for d, m in zip(data, metas, strict=True):
        buf = pa.input_buffer()
        buf[...] = d
        outs.extend(pa.push(buf, m))
    outs.extend(pa.finish())
    assert len(outs) == len(sync) > 10
    for a, b in zip(outs, sync, strict=True):
        assert a.meta == b.meta
        np.testing.assert_array_equal(a.data, b.data)


def test_asynchronous_worker_keeps_the_callers_thread_count_and_reads_ahead():
    """Numba's thread count is per thread: the worker must run the kernels with the caller's count (the
    CLI leaves one core to its reader), not the default of all cores; and the ring holds room for the
    frames of the outputs in flight, so reading does not wait for the worker at every output."""
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one core: the thread count cannot differ from the default")
    header = StreamHeader(width=16, height=8, dtype="uint8", fps=500.0)
    sync = Prefilter(header, 60.0, "mitchell")
    pa = Prefilter(header, 60.0, "mitchell", asynchronous=True)
    support = 4 * 500 / 60
    assert sync.stats.ring_slots <= support + 8  # synchronous: O(kernel support) as before
    assert pa.stats.ring_slots >= support + 3 * 500 / 60  # + the frames of the periods in flight
    seen = []
    compute, compute_batch = pa._compute, pa._compute_batch

    def spy(*args):
        seen.append(numba.get_num_threads())
        return compute(*args)

    def spy_batch(group):
        seen.extend([numba.get_num_threads()] * len(group))
        return compute_batch(group)

    pa._compute, pa._compute_batch = spy, spy_batch
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        rng = np.random.default_rng(3)
        frames = rng.integers(0, 256, (120, 8, 16)).astype(np.uint8)
        outs = []
        for i, d in enumerate(frames):
            outs.extend(pa.push(d, FrameMeta.regular(i, 500.0)))
        outs.extend(pa.finish())
    finally:
        numba.set_num_threads(before)
    ref_out = Prefilter(header, 60.0, "mitchell").run(
        (d, FrameMeta.regular(i, 500.0)) for i, d in enumerate(frames))
    assert len(seen) == len(outs) == len(ref_out) > 5 and set(seen) == {1}
    assert pa.stats.ring_slots == Prefilter(header, 60.0, "mitchell", asynchronous=True).stats.ring_slots  # no growth
    for a, b in zip(outs, ref_out, strict=True):
        np.testing.assert_array_equal(a.data, b.data)


def _box_means(frames, per):
    """Closed form of a fullbox output at an integer rate ratio: the mean of each run of ``per`` frames,
    rounded half up to uint8."""
    n = len(frames) // per
    m = frames[: n * per].astype(np.float64).reshape(n, per, *frames.shape[1:]).mean(axis=1)
    return np.floor(m + 0.5).astype(np.uint8)


def test_sink_gets_each_output_as_soon_as_it_is_computed():
    """A live pipeline: with a sink, every output the frames pushed so far determine reaches it from the
    worker thread while no further frame arrives (the input stalls), not at the next push."""
    import threading
    import time

    rng = np.random.default_rng(5)
    frames = rng.integers(0, 256, (40, 6, 10)).astype(np.uint8)
    header = StreamHeader(width=10, height=6, dtype="uint8", fps=480.0)
    got, threads = [], set()
    done = threading.Event()

    def sink(f):
        got.append(Frame(f.data.copy(), f.meta))  # the array is only valid during the call
        threads.add(threading.get_ident())
        if len(got) == 4:
            done.set()

    pa = Prefilter(header, 60.0, "fullbox", asynchronous=True, sink=sink)
    for i, d in enumerate(frames):  # frame 39 starts after output 3's support: outputs 0-3 are determined
        assert pa.push(d, FrameMeta.regular(i, 480.0)) == []
    assert done.wait(60), f"only {len(got)} of 4 outputs reached the sink while the input stalled"
    time.sleep(0.05)
    assert len(got) == 4 and threading.get_ident() not in threads
    expect = _box_means(frames, 8)
    for k, f in enumerate(got):
        assert f.meta.index == k
        np.testing.assert_array_equal(f.data, expect[k])
    assert pa.finish() == [] and len(got) == 5  # the end of input completes output 4 (frames 32-39)
    np.testing.assert_array_equal(got[4].data, expect[4])


@pytest.mark.parametrize("static_tol", [None, 0.0])
def test_warm_up_loads_the_streams_kernel_and_leaves_the_output_unchanged(static_tol):
    """warm_up runs the kernel on one row with the stream's types (several tiles per row with static
    skipping): the kernel for those types is loaded, and the outputs still match the numpy reference."""
    rng = np.random.default_rng(9)
    frames = rng.integers(0, 65536, (30, 3, 600)).astype(np.uint16)
    header = StreamHeader(width=600, height=3, dtype="uint16", fps=480.0)
    pf = Prefilter(header, 60.0, "triangle", accumulate="float64", static_tol=static_tol)
    pf.warm_up()
    from numba import from_dtype

    sig = tuple(from_dtype(np.dtype(t)) for t in (pf._ring_flat.dtype, np.float64, pf.base_dtype))
    if static_tol is None:  # every output through the batch kernel (outputs alone: K = 1)
        assert any((a.dtype, b.dtype, c.dtype) == sig for a, _, b, _, _, c, *_ in nk._gather_batch.signatures)
    else:
        assert any((a.dtype, b.dtype, c.dtype) == sig for a, _, b, c, *_ in nk._gather_plain.signatures)
    got = pf.run((d, FrameMeta.regular(i, 480.0)) for i, d in enumerate(frames))
    want = Prefilter(header, 60.0, "triangle", engine="numpy").run(
        (d, FrameMeta.regular(i, 480.0)) for i, d in enumerate(frames))
    assert len(got) == len(want) > 0
    for a, b in zip(got, want, strict=True):
        assert np.abs(a.data.astype(int) - b.data.astype(int)).max() <= 1


def test_sink_errors_come_back_to_the_caller_and_stop_later_outputs():
    header = StreamHeader(width=4, height=2, dtype="uint8", fps=480.0)
    calls = []

    def sink(f):
        calls.append(f.meta.index)
        if f.meta.index == 1:
            raise BrokenPipeError("downstream closed")

    pa = Prefilter(header, 60.0, "fullbox", asynchronous=True, sink=sink)
    with pytest.raises(BrokenPipeError):
        for i in range(200):
            pa.push(np.zeros((2, 4), np.uint8), FrameMeta.regular(i, 480.0))
        pa.finish()
    pa.close()
    assert calls == [0, 1]
    sync_calls = []
    ps = Prefilter(header, 60.0, "fullbox", sink=lambda f: sync_calls.append(f.meta.index))  # synchronous sink
    for i in range(40):
        assert ps.push(np.zeros((2, 4), np.uint8), FrameMeta.regular(i, 480.0)) == []
    assert sync_calls == [0, 1, 2, 3] and ps.finish() == [] and sync_calls == [0, 1, 2, 3, 4]


def test_time_order_and_shape_errors():
    header = StreamHeader(width=2, height=2, dtype="float32")
    pf = Prefilter(header, 10.0, "fullbox")
    pf.push(np.zeros((2, 2), np.float32), FrameMeta(index=0, t_start=0.1, t_end=0.11))
    with pytest.raises(UserError, match="time order"):
        pf.push(np.zeros((2, 2), np.float32), FrameMeta(index=1, t_start=0.05, t_end=0.06))
    with pytest.raises(UserError, match="shape"):
        pf.push(np.zeros((3, 2), np.float32), FrameMeta(index=2, t_start=0.2, t_end=0.21))
    with pytest.raises(UserError, match="positive"):
        Prefilter(header, -1.0)


# -- Numba kernels against the numpy reference ------------------------------

def _random_ring(rng, dtype, S, N, lo=-0.5, span=2.0):
    """A ring of S random frames of N samples and its code top (0 for float32): integers over the whole code
    range, float32 uniform on [lo, lo + span) (negative samples included)."""
    if dtype == "float32":
        return (rng.random((S, N)) * span + lo).astype(np.float32), 0.0
    top = 255 if dtype == "uint8" else 65535
    return rng.integers(0, top + 1, (S, N)).astype(dtype), top


def float32_bound(w, frames):
    """Documented bound (docs/PREFILTER.md): |err| <= gamma_{ceil(n/8)+9} * sum_k |w_k| |x_k|, u = 2^-24, for n
    taps of consecutive frames."""
    n = len(w)
    g = (math.ceil(n / 8) + 9) * 2.0 ** -24
    g = g / (1 - g)
    return g * np.tensordot(np.abs(w), np.abs(frames.astype(np.float64)), axes=1)


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
@pytest.mark.parametrize("static", [False, True])
def test_numba_gather_matches_the_numpy_reference(dtype, static):
    rng = np.random.default_rng(5)
    H, W, S = 37, 53, 41
    ring, top = _random_ring(rng, dtype, S, H * W)
    slots = rng.permutation(S)[:23].astype(np.int64)
    seqs = np.arange(23, dtype=np.int64) + 5  # consecutive frames, the groups of eight starting mid-way
    w64 = rng.normal(0.05, 0.1, 23)
    w64 /= w64.sum()
    w64[0] += 1.0  # strong negative lobes: integer output must clip both ways
    w64[1] -= 1.0
    th, tw = (5, 16) if static else (8, W)
    ntiles = ((H + th - 1) // th) * ((W + tw - 1) // tw)
    dyn = rng.random(ntiles) > 0.3 if static else np.ones(ntiles, bool)
    prev = rng.random(H * W).astype(np.float32)
    lut = np.zeros(0, np.float32)
    out_n = np.empty(H * W, np.float32)
    out_r = np.empty(H * W, np.float32)
    cl = np.zeros(ntiles, np.int64)
    nk.gather(ring, slots, seqs, w64.astype(np.float32), out_n, np.empty(H * W, np.float32), W, th, tw, dyn, prev,
              cl, lut, False, 0.0)
    ref.gather(ring, slots, seqs, w64, out_r, None, W, th, tw, dyn, prev, cl, lut, False, 0.0)
    bound = float32_bound(w64.astype(np.float32).astype(np.float64), ring[slots]) + np.abs(out_r) * 2.0 ** -24
    assert np.all(np.abs(out_n.astype(np.float64) - out_r.astype(np.float64)) <= bound + 1e-30)
    # quantised output: equal up to ties at .5
    if dtype != "float32":
        qn, qr = np.empty(H * W, dtype), np.empty(H * W, dtype)
        cn, cr = np.zeros(ntiles, np.int64), np.zeros(ntiles, np.int64)
        nk.gather(ring, slots, seqs, w64.astype(np.float32), qn, np.empty(H * W, np.float32), W, th, tw, dyn,
                  prev.astype(dtype), cn, lut, True, float(top))
        ref.gather(ring, slots, seqs, w64, qr, None, W, th, tw, dyn, prev.astype(dtype), cr, lut, True,
                   float(top))
        assert np.abs(qn.astype(int) - qr.astype(int)).max() <= 1
        # they differ only where the exact value lies within the float32 bound of a rounding tie
        exact = np.tensordot(w64, ring[slots].astype(np.float64), axes=1)
        inside = (qn != qr) & (exact > -0.5) & (exact < top + 0.5)
        tie = np.abs(exact - (np.floor(exact) + 0.5))
        assert np.all(tie[inside] <= bound[inside] + 1e-9)
        assert abs(int(cn.sum()) - int(cr.sum())) <= 2 and cr.sum() > 0  # negative weights overshoot


@pytest.mark.parametrize("ntaps", [3, 6, 33])
@pytest.mark.parametrize("use_lut", [False, True])
@pytest.mark.parametrize("static", [False, True])
def test_numba_gather_across_chunk_boundaries(ntaps, use_lut, static):
    """Segments longer than the kernel's accumulator chunk (whole chunks plus a remainder, in bands and in
    tiles), partial groups of eight at both ends, with and without a LUT: quantised output equal to the float64
    reference except within the float32 bound of a rounding tie, and the clipped counts agree."""
    rng = np.random.default_rng(11 + ntaps)
    C = nk._BCHUNK
    W = 2 * C + 37 if static else C // 3 + 5  # a 16-row band then spans several chunks and a remainder
    H = 19
    S = 40
    ring = rng.integers(0, 256, (S, H * W)).astype(np.uint8)
    slots = rng.permutation(S)[:ntaps].astype(np.int64)
    seqs = np.arange(ntaps, dtype=np.int64) + 3
    w64 = rng.random(ntaps) + 0.1
    w64 /= w64.sum()
    if ntaps > 3:
        w64[0] += 1.5  # a negative lobe: some outputs clip at both ends
        w64[1] -= 1.5
    th, tw = (4, C + 100) if static else (16, W)
    ntiles = ((H + th - 1) // th) * ((W + tw - 1) // tw)
    dyn = rng.random(ntiles) > 0.3 if static else np.ones(ntiles, bool)
    if static:
        dyn[0] = True
    prev = rng.integers(0, 256, H * W).astype(np.uint8)
    lut = (np.arange(256) ** 1.5 / 255 ** 0.5).astype(np.float32) if use_lut else np.zeros(0, np.float32)
    qn, qr = np.empty(H * W, np.uint8), np.empty(H * W, np.uint8)
    cn, cr = np.zeros(ntiles, np.int64), np.zeros(ntiles, np.int64)
    nk.gather(ring, slots, seqs, w64.astype(np.float32), qn, np.empty(H * W, np.float32), W, th, tw, dyn, prev, cn,
              lut, True, 255.0)
    ref.gather(ring, slots, seqs, w64, qr, None, W, th, tw, dyn, prev, cr, lut, True, 255.0)
    x = lut[ring[slots]].astype(np.float64) if use_lut else ring[slots].astype(np.float64)
    exact = np.tensordot(w64, x, axes=1)
    bound = float32_bound(w64.astype(np.float32).astype(np.float64), x) + np.abs(exact) * 2.0 ** -24 + 1e-6
    differ = qn != qr
    assert np.abs(qn.astype(int) - qr.astype(int)).max() <= 1
    tie = np.abs(exact - (np.floor(exact) + 0.5))
    assert np.all(tie[differ] <= bound[differ])
    assert abs(int(cn.sum()) - int(cr.sum())) <= int(differ.sum())
    if ntaps > 3:
        assert cr.sum() > 0
    # static tiles copied from prev, samples untouched elsewhere
    rows = np.arange(H * W) // W
    cols = np.arange(H * W) % W
    tile = (rows // th) * ((W + tw - 1) // tw) + cols // tw
    np.testing.assert_array_equal(qn[~dyn[tile]], prev[~dyn[tile]])


def _runs(rng, K, S, lo=3, hi=40, gaps=False):
    """K consecutive outputs' tap runs over a ring of S slots, as a stream makes them: each run a contiguous
    stretch of the time-ordered frames (ring rows in a scrambled order), later outputs starting later, and
    their frames' sequence numbers (from a random first one, so groups of eight start anywhere). ``gaps``:
    some taps dropped from each run (a strobe kernel, dropped taps)."""
    rows = rng.permutation(S).astype(np.int64)
    first = int(rng.integers(0, 1000))
    runs, seqs, start = [], [], 0
    for _ in range(K):
        n = int(rng.integers(lo, hi))
        start = min(start + int(rng.integers(0, 10)), S - n)
        keep = np.arange(start, start + n)
        if gaps and n > 2:
            keep = keep[rng.random(n) < 0.6] if (rng.random(n) < 0.6).any() else keep[:1]
        runs.append(rows[keep])
        seqs.append((first + keep).astype(np.int64))
    return runs, seqs


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
@pytest.mark.parametrize("K", [1, 2, 3, 5, 8])
@pytest.mark.parametrize("acc", [np.float32, np.float64])
def test_numba_gather_batch_matches_the_reference_within_the_float32_bound(dtype, K, acc):
    """K outputs in one pass (frames in groups of eight, outputs in blocks of 1-5 accumulators, bands longer than
    the accumulator chunk): each output within the documented bound of the float64 reference (float output),
    equal to it except within that bound of a rounding tie (integer output), clipped counts agreeing."""
    rng = np.random.default_rng(K * 7 + len(dtype))
    W, H, S, th = nk._BCHUNK // 3 + 11, 13, 60, 8  # a band spans two chunks and a remainder
    ring, top = _random_ring(rng, dtype, S, H * W)
    runs, seqs = _runs(rng, K, S)
    w64 = []
    for r in runs:
        w = rng.normal(0.05, 0.1, r.size)
        w /= w.sum()
        w[0] += 0.8  # negative lobes: integer output clips at both ends
        w[-1] -= 0.8
        w64.append(w)
    bands = (H + th - 1) // th
    scratch = np.empty((bands, 8, nk._BCHUNK), acc)
    quantise = dtype != "float32"
    out_dtype = dtype if quantise else "float32"
    on, orf = np.empty((K, H * W), out_dtype), np.empty((K, H * W), out_dtype)
    cn, cr = np.zeros(bands, np.int64), np.zeros(bands, np.int64)
    wk = [w.astype(acc) for w in w64]
    nk.gather_batch(ring, runs, seqs, wk, on, scratch, W, th, cn, quantise, float(top))
    ref.gather_batch(ring, runs, seqs, [w.astype(np.float64) for w in wk], orf, None, W, th, cr, quantise,
                     float(top))
    u = 2.0 ** -24 if acc is np.float32 else 2.0 ** -53
    differ_total = 0
    for j, (r, w) in enumerate(zip(runs, wk, strict=True)):
        x = ring[r].astype(np.float64)
        exact = np.tensordot(w.astype(np.float64), x, axes=1)
        g = (math.ceil(r.size / 8) + 9) * u  # gamma_(ceil(n/8) + 9): docs/PREFILTER.md, section 4
        bound = g / (1 - g) * np.tensordot(np.abs(w.astype(np.float64)), np.abs(x), axes=1) + np.abs(exact) * u
        if not quantise:
            assert np.all(np.abs(on[j].astype(np.float64) - exact) <= bound + 2.0 ** -24 * np.abs(exact) + 1e-30)
        else:
            differ = on[j] != orf[j]
            differ_total += int(differ.sum())
            assert np.abs(on[j].astype(int) - orf[j].astype(int)).max() <= 1
            tie = np.abs(exact - (np.floor(exact) + 0.5))
            assert np.all(tie[differ] <= bound[differ] + 1e-9)
    if quantise:
        assert cr.sum() > 0 and abs(int(cn.sum()) - int(cr.sum())) <= differ_total


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
@pytest.mark.parametrize("acc", [np.float32, np.float64])
def test_an_output_is_bit_for_bit_the_same_alone_or_in_any_batch(dtype, acc):
    """Each output of a batch of eight equals, bit for bit (and in its clipped count), the same output computed
    alone and in a smaller batch with other neighbours: the groups are fixed by sequence number, so a run's
    values do not depend on how the worker's timing batched its outputs. With gaps in the taps too, and with
    any number of workers sharing the bands."""
    rng = np.random.default_rng(len(dtype) + (acc is np.float64))
    W, H, S, th = 301, 9, 90, 4
    ring, top = _random_ring(rng, dtype, S, H * W, lo=-1.0, span=4.0)
    quantise = dtype != "float32"
    bands = (H + th - 1) // th
    scratch = np.empty((bands, 8, nk._BCHUNK), acc)
    for gaps in (False, True):
        runs, seqs = _runs(rng, 8, S, lo=5, hi=40, gaps=gaps)
        w = []
        for r in runs:
            x = rng.normal(0.05, 0.2, r.size)
            w.append((x / x.sum()).astype(acc))
        K = len(runs)
        outs = np.empty((K, H * W), dtype if quantise else "float32")
        clipped = np.zeros(bands, np.int64)
        nk.gather_batch(ring, runs, seqs, w, outs, scratch, W, th, clipped, quantise, float(top))
        for lo, hi in [(j, j + 1) for j in range(K)] + [(2, 5), (0, 3), (5, 8)]:
            sub_out = np.empty((hi - lo, H * W), outs.dtype)
            c = np.zeros(bands, np.int64)
            nk.gather_batch(ring, runs[lo:hi], seqs[lo:hi], w[lo:hi], sub_out, scratch, W, th, c, quantise,
                            float(top))
            assert sub_out.tobytes() == outs[lo:hi].tobytes(), (gaps, lo, hi)
        for workers in (1, 2, 3, 7):  # the workers share the bands: any number gives the same values
            other = np.empty_like(outs)
            c = np.zeros(bands, np.int64)
            nk.gather_batch(ring, runs, seqs, w, other, np.empty((workers, 8, nk._BCHUNK), acc), W, th, c,
                            quantise, float(top))
            assert other.tobytes() == outs.tobytes() and np.array_equal(c, clipped), workers
        if quantise:
            assert clipped.sum() > 0


def test_batch_plan_holds_every_outputs_weights_once():
    """The plan's groups are the frames' sequence numbers divided by eight, in time order, each frame at its
    number mod eight with its weight in each output it belongs to and zero elsewhere; a position no output reads
    holds a frame of the same group at zero weight; each group's output range covers exactly the outputs its
    frames belong to (with gaps in the taps too)."""
    rng = np.random.default_rng(2)
    for K in (1, 2, 3, 4, 8):
        for _ in range(20):
            runs, seqs = _runs(rng, K, 70, lo=1, hi=35, gaps=bool(rng.integers(0, 2)))
            w = [rng.random(r.size) + 0.1 for r in runs]
            gslots, gw, glo, ghi = nk.batch_plan(runs, seqs, w, np.float64)
            slot_of = {int(q): int(x) for r, sq in zip(runs, seqs, strict=True) for x, q in zip(r, sq, strict=True)}
            ids = sorted({q // 8 for q in slot_of})
            assert gslots.shape == (len(ids), 8) and gw.shape == (len(ids), 8, K)
            want = np.zeros((len(ids), 8, K))
            for j, (sq, wj) in enumerate(zip(seqs, w, strict=True)):
                for q, x in zip(sq.tolist(), wj, strict=True):
                    want[ids.index(q // 8), q % 8, j] = x
            np.testing.assert_array_equal(gw, want)
            for g, gid in enumerate(ids):
                members = {slot_of[q] for q in slot_of if q // 8 == gid}
                for f in range(8):
                    if gid * 8 + f in slot_of:
                        assert gslots[g, f] == slot_of[gid * 8 + f]
                    else:
                        assert gslots[g, f] in members and not gw[g, f].any()
                nz = np.nonzero(gw[g].any(axis=0))[0]
                assert (glo[g], ghi[g]) == (nz[0], nz[-1])


def test_asynchronous_batches_only_when_outputs_queue_up():
    """A reader far ahead of the worker gets outputs computed several at a time (and bit for bit the frames of
    one at a time); a live source slower than the worker gets each output alone; a stream whose
    larger ring would pass 512 MiB does not batch; a LUT stream does not batch."""
    header = StreamHeader(width=1024, height=64, dtype="uint8", fps=500.0)
    rng = np.random.default_rng(4)
    frames = rng.integers(0, 256, (16, 64, 1024)).astype(np.uint8)
    metas = [FrameMeta.regular(i, 500.0) for i in range(200)]
    pa = Prefilter(header, 60.0, "mitchell", asynchronous=True)
    assert pa.batch == 8
    got = []
    for i in range(200):
        got.extend(f.data.copy() for f in pa.push(frames[i % 16], metas[i]))
    got.extend(f.data.copy() for f in pa.finish())
    want = Prefilter(header, 60.0, "mitchell").run((frames[i % 16], metas[i]) for i in range(200))
    assert len(got) == len(want) > 15 and pa.stats.batched >= len(got) // 2
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b.data)
    import time as _time

    small = StreamHeader(width=16, height=8, dtype="uint8", fps=500.0)
    live = Prefilter(small, 60.0, "mitchell", asynchronous=True)
    n = 0
    for i in range(80):
        _time.sleep(0.002)  # a 500 Hz camera: the worker needs microseconds per output
        n += len(live.push(frames[0][:8, :16], metas[i]))
    n += len(live.finish())
    assert n > 5 and live.stats.batched <= 2
    big = StreamHeader(width=4096, height=4096, dtype="uint16", fps=500.0)  # 32 MiB frames: np.empty, untouched
    assert Prefilter(big, 60.0, "mitchell", asynchronous=True).batch == 1
    srgb = StreamHeader(width=16, height=8, dtype="uint8", fps=500.0, metadata={"transfer": "srgb"})
    assert Prefilter(srgb, 60.0, "mitchell", asynchronous=True).batch == 1


def test_numba_static_detection_and_demosaic_match_references():
    rng = np.random.default_rng(9)
    H, W = 24, 40
    a = rng.integers(0, 255, H * W).astype(np.uint8)
    ref0 = a.copy()
    b = a.copy()
    b[5 * W + 7] += 3  # tile (row 0, col 0) with th=8, tw=16 changes by 3
    b[20 * W + 33] += 1
    lc_n, lc_r = np.zeros(15, np.int64), np.zeros(15, np.int64)
    rn, rr = ref0.copy(), ref0.copy()
    nk.detect_static(b, rn, W, 8, 16, 2.0, lc_n, 7)
    ref.detect_static(b, rr, W, 8, 16, 2.0, lc_r, 7)
    assert list(np.nonzero(lc_n)[0]) == list(np.nonzero(lc_r)[0]) == [0]
    np.testing.assert_array_equal(rn, rr)
    raw = rng.random((H, W)).astype(np.float32)
    for pattern in ("RGGB", "BGGR", "GRBG", "GBRG"):
        colour = np.array([["RGB".index(pattern[0]), "RGB".index(pattern[1])],
                           ["RGB".index(pattern[2]), "RGB".index(pattern[3])]])
        o_n, o_r = np.empty((H, W, 3), np.float32), np.empty((H, W, 3))
        nk.demosaic(raw, colour, o_n)
        ref.demosaic(raw, colour, o_r)
        np.testing.assert_allclose(o_n, o_r, atol=1e-6)


def test_float32_accumulation_bound_and_float64_option():
    """16-bit input near white, 300 taps: float32 stays within the documented
    bound of the float64 reference; --accumulate float64 is exact to 1e-9."""
    rng = np.random.default_rng(11)
    n, fps, rate = 330, 3000.0, 10.0
    data = rng.integers(60000, 65536, (n, 6, 7)).astype(np.uint16)
    metas = regular(n, fps)
    header = StreamHeader.for_array(data[0], fps=fps)
    pf32 = Prefilter(header, rate, "box:width=0.9", dtype="float32", drop_taps=0)
    out32 = pf32.run(zip(data, metas, strict=True))
    pf64 = Prefilter(header, rate, "box:width=0.9", dtype="float32", accumulate="float64", drop_taps=0)
    out64 = pf64.run(zip(data, metas, strict=True))
    assert pf32.stats.taps_max >= 270
    for a, b in zip(out32, out64, strict=True):
        lo, hi = a.meta.tags["inputs"]
        taps = data[lo:hi + 1].astype(np.float64)
        # exact value from the same (float64) weights, recomputed independently by overlap lengths
        t0, t1 = a.meta.t_start, a.meta.t_end
        ov = np.array([max(0.0, min(t1, m.t_end) - max(t0, m.t_start)) for m in metas[lo:hi + 1]])
        exact = np.tensordot(ov / ov.sum(), taps, axes=1)
        bound = float32_bound(ov / ov.sum(), taps) + exact * 2.0 ** -24
        assert np.all(np.abs(a.data - exact) <= bound)
        np.testing.assert_allclose(b.data, exact, rtol=0, atol=exact.max() * 2.0 ** -23)
        assert np.abs(b.data.astype(np.float64) - exact).max() <= np.abs(a.data - exact).max() + 1e-9


def test_negative_lobes_float_keeps_integer_clips_and_counts():
    """A step through the sinc kernel overshoots below 0 and above white."""
    n = 200
    data = np.zeros((n, 2, 3), np.float32)
    data[n // 2:] = 1.0
    out_f, _ = prefilter(data, 50.0, "sinc", fps=1000.0)
    assert out_f.min() < -0.01 and out_f.max() > 1.01
    u8 = (data * 255).astype(np.uint8)
    header = StreamHeader.for_array(u8[0], fps=1000.0)
    pf = Prefilter(header, 50.0, "sinc")
    outs = pf.run(zip(u8, regular(n, 1000.0), strict=True))
    want_clipped = int(sum(np.count_nonzero((np.floor(o * 255 + 0.5) < 0) | (np.floor(o * 255 + 0.5) > 255))
                           for o in out_f))
    assert want_clipped > 0 and abs(pf.stats.clipped - want_clipped) <= 2
    got = np.stack([o.data for o in outs]).astype(float)
    np.testing.assert_allclose(got, np.clip(np.floor(out_f * 255 + 0.5), 0, 255), atol=1)


def test_negligible_taps_are_dropped_and_reported():
    rng = np.random.default_rng(2)
    data = rng.random((300, 3, 3)).astype(np.float32)
    full, _ = prefilter(data, 50.0, "gaussian:sigma=0.5,truncate=6", fps=1000.0, drop_taps=0)
    header = StreamHeader.for_array(data[0], fps=1000.0)
    pf = Prefilter(header, 50.0, "gaussian:sigma=0.5,truncate=6", drop_taps=1e-3)
    cut = np.stack([o.data for o in pf.run(zip(data, regular(300, 1000.0), strict=True))])
    assert pf.stats.dropped_taps > 0 and 0 < pf.stats.dropped_weight_max <= 1e-3
    assert np.abs(cut - full).max() <= 2e-3 * np.abs(data).max()
    assert pf.stats.taps_max < 6 * 2 * 0.5 * 20  # fewer than the full 6-sigma support


def test_static_tiles_skip_work_and_stay_within_tolerance():
    """A static texture with one small moving square (static-mover-like):
    tol 0 gives exactly the full computation; with noise and a tolerance the
    error is within 2 tol L1."""
    rng = np.random.default_rng(4)
    H, W, n = 64, 96, 240
    bg = rng.integers(20, 230, (H, W)).astype(np.float64)
    data = np.repeat(bg[None], n, axis=0)
    for i in range(n):
        x = 10 + i // 4
        data[i, 20:28, x:x + 8] = 250
    u8 = data.astype(np.uint8)
    header = StreamHeader.for_array(u8[0], fps=480.0)
    full = [o.data for o in Prefilter(header, 60.0, "mitchell").run(zip(u8, regular(n, 480.0), strict=True))]
    pf = Prefilter(header, 60.0, "mitchell", static_tol=0.0)
    skip = [o.data for o in pf.run(zip(u8, regular(n, 480.0), strict=True))]
    np.testing.assert_array_equal(np.stack(skip), np.stack(full))
    assert pf.stats.static_fraction > 0.7
    noisy = np.clip(data + rng.normal(0, 1.0, data.shape), 0, 255).astype(np.float32)
    hf = StreamHeader.for_array(noisy[0], fps=480.0)
    exact = np.stack([o.data for o in Prefilter(hf, 60.0, "mitchell").run(zip(noisy, regular(n, 480.0),
                                                                                strict=True))])
    pf = Prefilter(hf, 60.0, "mitchell", static_tol="auto")
    approx = np.stack([o.data for o in pf.run(zip(noisy, regular(n, 480.0), strict=True))])
    tol = pf.static_tol
    assert 5.0 < tol < 12.0  # the largest difference of two noisy frames over a 16x256 tile, sigma 1
    l1 = get_kernel("mitchell").l1()
    assert np.abs(approx - exact).max() <= 2 * tol * l1 + 1e-3
    assert pf.stats.static_fraction > 0.5


# -- Bayer, black frame, linear light ---------------------------------------

def test_bayer_filtering_commutes_with_demosaicing_and_black_frame():
    from tvtools.frames.ops import demosaic_bilinear

    rng = np.random.default_rng(6)
    n, H, W = 60, 8, 10
    raw = rng.integers(40, 4000, (n, H, W)).astype(np.uint16)
    black = rng.integers(30, 40, (H, W)).astype(np.float64)
    header = StreamHeader(width=W, height=H, dtype="uint16", layout="bayer_grbg", fps=480.0, black_level=32,
                          white_level=4095)
    pf = Prefilter(header, 60.0, "triangle", dtype="float32", demosaic=True, black_frame=black)
    outs = pf.run(zip(raw, regular(n, 480.0), strict=True))
    assert pf.header.layout == "rgb" and pf.header.channels == 3 and pf.header.black_level == 0
    metas = regular(n, 480.0)
    k = get_kernel("triangle")
    for o in outs:
        tau = o.meta.tags["t_center"]
        w = np.array([k.integrate(np.array([(m.t_start - tau) * 60]), np.array([(m.t_end - tau) * 60]))[0]
                      for m in metas])
        # the other order: black-subtract and demosaic every input frame, then filter
        frames = np.stack([demosaic_bilinear(f.astype(np.float64) - black, "GRBG") for f in raw])
        want = np.tensordot(w / w.sum(), frames, axes=1)
        np.testing.assert_allclose(o.data, want, atol=2e-3)


def test_linear_light_for_transfer_encoded_input():
    from tvtools.prefilter.transfer import decode_unit, encode_unit

    rng = np.random.default_rng(8)
    n = 64
    codes = rng.integers(0, 256, (n, 4, 5)).astype(np.uint8)
    header = StreamHeader(width=5, height=4, dtype="uint8", fps=480.0, metadata={"transfer": "srgb"})
    lin = Prefilter(header, 60.0, "fullbox")
    out = np.stack([o.data for o in lin.run(zip(codes, regular(n, 480.0), strict=True))])
    raw = Prefilter(header, 60.0, "fullbox", linearize="no")
    out_raw = np.stack([o.data for o in raw.run(zip(codes, regular(n, 480.0), strict=True))])
    # independent: decode with the IEC 61966-2-1 curve written out here, average 8 frames, encode, round
    def dec(v):
        return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)
    for j in range(out.shape[0]):
        block = codes[8 * j:8 * j + 8].astype(np.float64) / 255
        mean_lin = dec(block).mean(axis=0)
        want = np.rint(np.where(mean_lin <= 0.0031308, 12.92 * mean_lin, 1.055 * mean_lin ** (1 / 2.4) - 0.055)
                       * 255)
        assert np.abs(out[j].astype(int) - want).max() <= 1
        np.testing.assert_allclose(out_raw[j], np.floor(codes[8 * j:8 * j + 8].mean(axis=0) + 0.5), atol=1)
    assert (out.astype(int) >= out_raw.astype(int) - 1).all()  # blending in linear light is brighter
    assert (out.astype(int) > out_raw.astype(int)).mean() > 0.5
    v = np.linspace(-0.2, 1.2, 57)
    for curve in ("srgb", "bt709", "gamma 2.2"):
        np.testing.assert_allclose(encode_unit(decode_unit(v, curve), curve), v, atol=1e-12)
    with pytest.raises(UserError, match="linear"):
        Prefilter(StreamHeader(width=2, height=2, dtype="uint8"), 60.0, linearize="yes")


def test_doctest_example_of_the_package():
    import doctest

    import tvtools.prefilter as P

    assert doctest.testmod(P, verbose=False).failed == 0


# -- 512-bit vectors (tvtools.prefilter.vectors) ------------------------------

# What both builds compute, as source: run here, and in a fresh process that asks for 512-bit vectors first.
_GATHER_ALL = r"""
def _gather_all(d, nk):
    outs = {}
    for name, lut, quantise, dtype in (("q", np.zeros(0, np.float32), True, np.uint8),
                                       ("f", np.zeros(0, np.float32), False, np.float32),
                                       ("lut", d["lut"], True, np.uint8)):
        o = np.empty(d["ring"].shape[1], dtype)
        cl = np.zeros(d["dyn"].shape[0], np.int64)
        nk.gather(d["ring"], d["slots"], d["seqs"], d["w"], o, np.empty(o.shape[0], np.float32), int(d["wc"]), 8,
                  int(d["wc"]), d["dyn"], np.zeros(1, dtype), cl, lut, quantise, 255.0)
        outs[name], outs[name + "_clipped"] = o, cl
    cuts = [(0, 20), (5, 28), (10, 33)]
    ob = np.empty((3, d["ring"].shape[1]), np.uint8)
    cb = np.zeros(d["dyn"].shape[0], np.int64)
    nk.gather_batch(d["ring"], [d["slots"][a:b] for a, b in cuts], [d["seqs"][a:b] for a, b in cuts],
                    [d["w"][a:b] / d["w"][a:b].sum() for a, b in cuts], ob, np.empty((2, 3, nk._BCHUNK), np.float32),
                    int(d["wc"]), 8, cb, True, 255.0)
    outs["batch"], outs["batch_clipped"] = ob, cb
    return outs
"""
exec(_GATHER_ALL)

_WIDE_SCRIPT = r"""
import sys
import numpy as np
from tvtools.prefilter.vectors import wide_vectors
on = wide_vectors()
from tvtools.prefilter import numba_kernels as nk
""" + _GATHER_ALL + r"""
np.savez(sys.argv[2], **_gather_all(np.load(sys.argv[1]), nk))
print("wide" if on else "narrow")
"""


def test_wide_vectors_give_bit_identical_outputs(tmp_path):
    """The 512-bit build (a fresh process asking for it before numba loads) computes exactly what this
    process's build computes, samples and clipped counts, on frames spanning several chunks, with 33 taps
    (a remainder of 1), negative lobes and a LUT, one output at a time and three in one pass; skipped where
    the host has no AVX-512."""
    import os
    import subprocess
    import sys

    rng = np.random.default_rng(21)
    wc, H = 1031, 19
    w = rng.random(33) + 0.05
    w /= w.sum()
    w[0] += 1.2
    w[1] -= 1.2
    d = {"ring": rng.integers(0, 256, (40, H * wc)).astype(np.uint8),
         "slots": rng.permutation(40)[:33].astype(np.int64), "seqs": np.arange(33, dtype=np.int64) + 2,
         "w": w.astype(np.float32),
         "lut": (np.arange(256) ** 2.2 / 255 ** 1.2).astype(np.float32), "wc": np.int64(wc),
         "dyn": np.ones((H + 7) // 8, np.bool_)}
    np.savez(tmp_path / "in.npz", **d)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES",
                                                             "TVTOOLS_WIDE_VECTORS")}
    r = subprocess.run([sys.executable, "-c", _WIDE_SCRIPT, str(tmp_path / "in.npz"), str(tmp_path / "out.npz")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    if r.stdout.strip() != "wide":
        pytest.skip("no AVX-512 on this host")
    got = np.load(tmp_path / "out.npz")
    here = _gather_all(d, nk)  # noqa: F821 (defined by exec above)
    for k, v in here.items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)
    assert here["q_clipped"].sum() > 0  # the negative lobe clips: the counts are compared, not vacuous


def test_wide_vectors_never_override_the_user_or_a_loaded_numba(monkeypatch):
    import os

    import numba  # noqa: F401  (loaded: too late to change its target)

    from tvtools.prefilter.vectors import wide_vectors

    monkeypatch.delenv("NUMBA_CPU_FEATURES", raising=False)
    assert wide_vectors() is False
    assert "NUMBA_CPU_FEATURES" not in os.environ
    monkeypatch.setenv("TVTOOLS_WIDE_VECTORS", "0")
    assert wide_vectors() is False
    monkeypatch.setenv("NUMBA_CPU_FEATURES", "+avx2,-prefer-256-bit")
    monkeypatch.delenv("TVTOOLS_WIDE_VECTORS")
    assert wide_vectors() is True  # already asked for by the user


def test_a_dropped_asynchronous_stream_stops_its_worker_thread():
    """A Prefilter left without finish() or close() is collected (its worker holds it weakly) and its
    finalizer stops the worker thread, even with outputs in flight when it is dropped."""
    import gc
    import threading
    import time as _time
    import weakref

    header = StreamHeader(width=16, height=8, dtype="uint8", fps=500.0)
    before = set(threading.enumerate())
    pf = Prefilter(header, 60.0, "mitchell", asynchronous=True)
    pf.warm_up()
    for i in range(60):
        pf.push(np.zeros((8, 16), np.uint8), FrameMeta.regular(i, 500.0))
    workers = [t for t in threading.enumerate() if t not in before]
    assert len(workers) == 1 and workers[0].name == "tv-prefilter"
    ref = weakref.ref(pf)
    del pf
    deadline = _time.monotonic() + 20
    while (ref() is not None or workers[0].is_alive()) and _time.monotonic() < deadline:
        gc.collect()
        _time.sleep(0.01)
    assert ref() is None and not workers[0].is_alive()
