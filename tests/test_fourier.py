"""tvtools.fourier against independent references: numpy.fft per window,
scipy's tapers, closed forms (sinusoids, impulses, constants), the numpy
twin of the kernel, the scenes' ground truth (grating speeds, the fan at
three speeds, static-mover's static background)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from tvtools.drivers import open_camera
from tvtools.fourier import (
    TAPERS,
    SlidingDFT,
    band_colours,
    band_plan,
    band_power,
    colour_code,
    dominant_band,
    edit,
    exact_dft,
    legend_strip,
    mosaic,
    output_ends,
    parse_bands,
    parse_gains,
    stft,
    taper_dft,
    taper_weights,
)
from tvtools.fourier import reference as ref
from tvtools.frames.errors import UserError


def rel_err(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300))


# -- against numpy.fft ----------------------------------------------------------------------------


@pytest.mark.parametrize("taper", list(TAPERS))
@pytest.mark.parametrize("window", [2, 3, 5, 8, 16, 32, 33])
def test_every_band_every_window_matches_numpy_rfft(taper, window):
    rng = np.random.default_rng(window)
    x = rng.random((3 * window + 7, 5, 11)).astype(np.float32) * 3 - 1
    bands = list(range(window // 2 + 1))
    sp = stft(x, window, hop=1, bands=bands, taper=taper, chunk=7)
    assert sp.coefficients.shape == (x.shape[0] - window + 1, len(bands), 5, 11)
    w = scipy.signal.get_window(taper if taper != "rect" else "boxcar", window, fftbins=True)
    for o, e in enumerate(sp.last_frame):
        want = np.fft.rfft(x[e - window + 1 : e + 1].astype(np.float64) * w[:, None, None], axis=0)
        assert rel_err(sp.coefficients[o], want) < 1e-6, (o, e)
    np.testing.assert_array_equal(sp.first_frame, sp.last_frame - window + 1)


def test_only_requested_bands_computed_and_matching():
    rng = np.random.default_rng(3)
    x = (rng.random((200, 8, 40)) * 4000).astype(np.uint16)
    for taper in ("rect", "hann", "blackmanharris"):
        sp = stft(x, 32, hop=10, bands="3,7-9,16", taper=taper)
        assert sp.bands == [3, 7, 8, 9, 16]
        want = exact_dft(x, sp.last_frame, 32, sp.bands, taper)
        assert rel_err(sp.coefficients, want) < 1e-6
    # the kernel slides only the rect bins a taper needs
    assert list(band_plan([3], 32, "rect").bins) == [3]
    assert list(band_plan([3], 32, "hann").bins) == [2, 3, 4]
    assert list(band_plan([0], 32, "blackman").bins) == [0, 1, 2]
    assert list(band_plan([16], 32, "hann").bins) == [15, 16]


def test_tapers_are_scipys_periodic_windows():
    for name in TAPERS:
        for W in (8, 31, 32):
            want = scipy.signal.get_window("boxcar" if name == "rect" else name, W, fftbins=True)
            np.testing.assert_allclose(taper_weights(name, W), want, atol=1e-12)
            np.testing.assert_allclose(taper_dft(name, W, range(W // 2 + 1)), np.fft.rfft(want), atol=1e-12)


@pytest.mark.parametrize("precision,state_tol", [("single", 1e-6), ("double", 1e-12)])
def test_kernel_matches_its_numpy_twin_and_serial_matches_parallel(precision, state_tol):
    from tvtools.fourier import _kernels

    rng = np.random.default_rng(7)
    W, T = 16, 90
    x = rng.random((T, 12, 20)).astype(np.float32)
    x[:, :8, :8] = 0.25  # a static tile (8x8) for the skip path
    x[40, 10, 15] = np.nan  # a non-finite tile
    ring = x.reshape(T, -1)
    for taper in ("rect", "hann"):
        results = []
        for fn in (_kernels.sdft_chunk, _kernels.sdft_chunk_serial, ref.sdft_chunk):
            sd = SlidingDFT(x.shape[1:], x.dtype, window=W, bands="0-8", taper=taper, tile=(8, 8), _ring=ring,
                            precision=precision)
            assert sd.re.dtype == (np.float32 if precision == "single" else np.float64)
            p = sd.plan
            ends = np.arange(W - 1, T, 3, dtype=np.int64)
            out = np.zeros((len(ends), len(sd.bands), sd.npix), np.complex64)
            mode = np.zeros(sd.ntiles, np.int8)
            fn(ring, 0, T, W, p.bins, p.realbin, sd._ctab, sd._stab, p.idx, p.conj, p.weight, p.plain, ends,
               sd.re, sd.im, sd.stale, 0.0, True, 8, 8, sd.row_len, 3.5, out.view(np.float32), mode)
            results.append((out, mode.copy(), sd.re.copy(), sd.im.copy()))
        (a, ma, ra, ia), (b, mb, _, _), (c, mc, rc, ic) = results
        np.testing.assert_array_equal(ma, mc)
        np.testing.assert_array_equal(mb, mc)
        assert sorted(set(mc.tolist())) == [0, 1, 2]  # all three paths taken
        finite = np.isfinite(c)
        np.testing.assert_array_equal(np.isfinite(a), finite)
        assert rel_err(a[finite], c[finite]) < 1e-6 and rel_err(b[finite], c[finite]) < 1e-6
        # the state of the slid tiles is the exact absolute-phase window sum (to the state's precision)
        slid = np.repeat(mc.reshape(2, 3) == 0, 8, axis=0)[:12]
        slid = np.repeat(slid, 8, axis=1)[:, :20].ravel()
        assert rel_err(ra[:, slid] + 1j * ia[:, slid], rc[:, slid] + 1j * ic[:, slid]) < state_tol


@pytest.mark.parametrize("precision,state_tol", [("single", 1e-6), ("double", 1e-12)])
def test_whole_row_tiles_slide_in_place_and_match_the_numpy_twin(precision, state_tol):
    """Tiles of whole rows are slid in the state arrays themselves (no copy): the kernel against its numpy
    twin over two calls (the state carried between them, a re-anchoring in the second), with a static, a
    non-finite and an active tile, integer and float samples."""
    from tvtools.fourier import _kernels

    rng = np.random.default_rng(8)
    W, T = 16, 120
    for dtype in (np.uint16, np.float32):
        x = (rng.random((T, 12, 20)) * 3000).astype(dtype)
        x[:, :4] = 700  # rows 0-3: a static tile
        if dtype == np.float32:
            x[70, 9, 3] = np.nan  # rows 8-11: non-finite in the second call
        ring = x.reshape(T, -1)
        results = []
        for fn in (_kernels.sdft_chunk_serial, ref.sdft_chunk):
            sd = SlidingDFT(x.shape[1:], x.dtype, window=W, bands="0-8", tile=(4, 20), _ring=ring,
                            precision=precision)
            p = sd.plan
            outs, modes = [], []
            for t0, n in ((0, 60), (60, 60)):
                if t0:
                    sd.stale[:] = True  # the second call re-anchors every tile exactly, in place
                ends = np.arange(max(W - 1, t0), t0 + n, 5, dtype=np.int64)
                out = np.zeros((len(ends), len(sd.bands), sd.npix), np.complex64)
                mode = np.zeros(sd.ntiles, np.int8)
                fn(ring, t0, n, W, p.bins, p.realbin, sd._ctab, sd._stab, p.idx, p.conj, p.weight, p.plain, ends,
                   sd.re, sd.im, sd.stale, 0.0, dtype == np.float32, 4, 20, sd.row_len, 0.0, out.view(np.float32),
                   mode)
                outs.append(out)
                modes.append(mode.copy())
            results.append((outs, modes, sd.re.copy(), sd.im.copy()))
        (a, ma, ra, ia), (c, mc, rc, ic) = results
        for i in range(2):
            np.testing.assert_array_equal(ma[i], mc[i])
            finite = np.isfinite(c[i])
            np.testing.assert_array_equal(np.isfinite(a[i]), finite)
            assert rel_err(a[i][finite], c[i][finite]) < 1e-6
        assert list(mc[0]) == [1, 0, 0] and list(mc[1]) == ([1, 0, 2] if dtype == np.float32 else [1, 0, 0])
        slid = slice(4 * 20, 8 * 20)  # the active tile's state: the exact absolute-phase window sum
        assert rel_err(ra[:, slid] + 1j * ia[:, slid], rc[:, slid] + 1j * ic[:, slid]) < state_tol


def test_power_output_is_the_coefficients_magnitude_squared():
    """The kernel's power path (no rotation, float32) against numpy's |rfft|^2,
    with a black level and a taper, and against the kernel's numpy twin."""
    from tvtools.fourier import _kernels

    rng = np.random.default_rng(12)
    x = (40 + rng.random((150, 6, 300)) * 900).astype(np.uint16)
    for taper in ("rect", "hann"):
        p = stft(x, 32, hop=9, bands="0-16", taper=taper, offset=40.0, power=True)
        assert p.coefficients.dtype == np.float32
        want = np.abs(exact_dft(x, p.last_frame, 32, p.bands, taper, offset=40.0)) ** 2
        np.testing.assert_allclose(p.coefficients, want, rtol=2e-6, atol=1e-6 * want.max())
    ring = x.reshape(150, -1)
    res = []
    for fn in (_kernels.sdft_chunk_serial, ref.sdft_chunk):
        sd = SlidingDFT(x.shape[1:], x.dtype, window=32, bands="1-5", taper="blackman", _ring=ring)
        q = sd.plan
        ends = np.arange(31, 150, 7, dtype=np.int64)
        out = np.zeros((len(ends), 5, sd.npix), np.float32)
        fn(ring, 0, 150, 32, q.bins, q.realbin, sd._ctab, sd._stab, q.idx, q.conj, q.weight, q.plain, ends, sd.re,
           sd.im, sd.stale, 0.0, False, *sd.tile, sd.row_len, 1280.0, out, np.zeros(sd.ntiles, np.int8))
        res.append(out)
    np.testing.assert_allclose(res[0], res[1], rtol=2e-6, atol=1e-6 * res[1].max())


def test_streaming_in_chunks_equals_whole_clip():
    rng = np.random.default_rng(11)
    x = (rng.random((300, 6, 10)) * 255).astype(np.uint8)
    whole = stft(x, 32, hop=7, bands="0-16", taper="hann")
    sd = SlidingDFT(x.shape[1:], x.dtype, window=32, bands="0-16", taper="hann", chunk=13)
    ends = list(whole.last_frame)
    got = []
    for f in x:
        sd.push(f[None])
        if sd.pending == sd.capacity:
            e = [v for v in ends if sd.done <= v < sd.count]
            got.append(sd.process(e))
    got.append(sd.process([v for v in ends if sd.done <= v < sd.count]))
    assert rel_err(np.concatenate(got), whole.coefficients) < 1e-6


# -- closed forms ---------------------------------------------------------------------------------


def test_sinusoids_land_in_their_band_with_their_power():
    """x = c + A cos(2 pi k0 t / W + phi) per pixel: rect |X_k0| = A W / 2,
    every other AC band 0; Hann: A W / 4 and A W / 8 on the neighbours."""
    W, T = 32, 160
    t = np.arange(T)[:, None, None]
    k0 = np.array([1, 3, 5, 8])[None, None, :]
    A = np.array([[0.1], [0.3]])[None]
    phi = 0.7
    x = (0.5 + A * np.cos(2 * np.pi * k0 * t / W + phi)).astype(np.float32)  # (T, 2, 4)
    sp = stft(x, W, hop=16, bands="0-16")
    P = band_power(sp.coefficients)  # (T_out, 17, 2, 4)
    for j, k in enumerate(k0.ravel()):
        for i, a in enumerate(A.ravel()):
            p = P[:, :, i, j]
            np.testing.assert_allclose(p[:, k], (a * W / 2) ** 2, rtol=2e-6)
            others = [b for b in range(1, 17) if b != k]
            assert p[:, others].max() < 1e-9 * (a * W / 2) ** 2
            np.testing.assert_allclose(p[:, 0], (0.5 * W) ** 2, rtol=1e-6)
            band, rms = dominant_band(sp.coefficients[0][:, i : i + 1, j : j + 1], sp.bands, W)
            assert band[0, 0] == k
            assert rms[0, 0] == pytest.approx(a / np.sqrt(2), rel=1e-5)  # RMS of a sinusoid
    hp = band_power(stft(x, W, hop=16, bands="0-16", taper="hann").coefficients)
    for j, k in enumerate(k0.ravel()):
        if k < 3:
            continue  # bands 0 and 1 also hold the mean's leakage (Hann: -1/4 of it in band 1)
        a = A.ravel()[1]
        np.testing.assert_allclose(hp[:, k, 1, j], (a * W / 4) ** 2, rtol=2e-6)
        np.testing.assert_allclose(hp[:, k - 1, 1, j], (a * W / 8) ** 2, rtol=2e-6)
        np.testing.assert_allclose(hp[:, k + 1, 1, j], (a * W / 8) ** 2, rtol=2e-6)
    # the mean's leakage is removed before picking the dominant band: k0 = 1 still wins with Hann
    c = stft(x, W, hop=16, bands="0-16", taper="hann").coefficients[0]
    band, rms = dominant_band(c, list(range(17)), W, "hann")
    np.testing.assert_array_equal(band, np.broadcast_to(k0[0], (2, 4)))


def test_off_bin_sinusoid_goes_to_the_nearest_band():
    W, fs = 32, 500.0
    t = np.arange(400) / fs
    for f in (47.0, 80.0, 110.0, 140.0, 185.0):  # 3.01, 5.12, 7.04, 8.96, 11.84 bins
        x = (0.5 + 0.2 * np.sin(2 * np.pi * f * t)).astype(np.float32)[:, None, None]
        for taper in ("rect", "hann", "blackman"):
            sp = stft(x, W, hop=10, bands="0-16", taper=taper)
            bands = [dominant_band(c, sp.bands, W, taper)[0][0, 0] for c in sp.coefficients]
            assert set(bands) == {round(f * W / fs)}, (f, taper, set(bands))


def test_constant_saturated_and_impulse_input():
    W = 32
    # constant (and saturated: the white level everywhere): DC = W c, every AC band 0 (to the rounding of the
    # state's twiddle table: float32 ~ 6e-8, float64 ~ 1e-16, relative to W c), no NaN
    for c, dt in ((0.37, np.float32), (65535, np.uint16), (255, np.uint8)):
        x = np.full((120, 16, 40), c, dt)
        for thr, precision, tol in ((0.0, "single", 0.0), (-1.0, "single", 2e-7), (-1.0, "double", 1e-9)):
            # skipped as static (exact), and slid
            sp = stft(x, W, hop=5, bands="0-16", static_threshold=thr, chunk=32, precision=precision)
            assert np.isfinite(sp.coefficients).all()
            np.testing.assert_allclose(sp.coefficients[:, 0].real, W * float(np.asarray(c, np.float32)), rtol=1e-6)
            late = sp.first_frame >= 32  # the first chunk sees the zeros before the stream: slid there
            ac = np.abs(sp.coefficients[:, 1:])
            assert ac.max() <= max(tol, 2e-7) * W * float(c)
            assert ac[late].max() <= tol * W * float(c)
            if thr == 0:  # after the first chunk skipped: exactly 0
                assert sp.stats["static"] > 0
    # a clipped (saturated) sinusoid: numpy's DFT of the clipped samples
    t = np.arange(200)
    x = np.clip(0.6 + 0.8 * np.sin(2 * np.pi * t / 16), 0, 1).astype(np.float32)[:, None, None]
    sp = stft(x, W, hop=3, bands="0-16")
    assert rel_err(sp.coefficients, exact_dft(x, sp.last_frame, W, sp.bands)) < 1e-6
    # an impulse at frame 50: |X_k| = 1 in every band of every window holding it, exactly 0 after it left
    x = np.zeros((160, 4, 4), np.float32)
    x[50, 2, 3] = 1.0
    sp = stft(x, W, hop=1, bands="0-16", static_threshold=-1)
    holding = (sp.first_frame <= 50) & (sp.last_frame >= 50)
    np.testing.assert_allclose(np.abs(sp.coefficients[holding][:, :, 2, 3]), 1.0, rtol=1e-6)
    m0 = 50 - sp.first_frame[holding]
    np.testing.assert_allclose(sp.coefficients[holding][:, 5, 2, 3], np.exp(-2j * np.pi * 5 * m0 / W), atol=1e-6)
    after = sp.last_frame > 50 + W - 1
    assert np.abs(sp.coefficients[after]).max() < 1e-12
    assert np.abs(sp.coefficients[:, :, :2]).max() == 0.0


def test_nan_policy_nan_stays_in_the_windows_holding_it():
    rng = np.random.default_rng(5)
    x = rng.random((200, 8, 40)).astype(np.float32)
    x[90, 3, 17] = np.nan
    x[120, 7, 39] = np.inf
    sp = stft(x, 32, hop=1, bands="0-8")
    with np.errstate(invalid="ignore"):
        want = exact_dft(x, sp.last_frame, 32, sp.bands)  # numpy: NaN/Inf propagate the same way
    bad = ~np.isfinite(sp.coefficients)
    np.testing.assert_array_equal(bad, ~np.isfinite(want))
    hold = ((sp.first_frame <= 90) & (sp.last_frame >= 90))
    assert bad[hold][:, :, 3, 17].all() and not bad[~hold][:, :, 3, 17].any()
    assert rel_err(sp.coefficients[~bad], want[~bad]) < 1e-6  # recovered exactly once it left the window
    assert sp.stats["nonfinite"] > 0


def test_black_level_offset_and_partial_windows():
    rng = np.random.default_rng(2)
    x = (64 + rng.random((100, 4, 6)) * 900).astype(np.uint16)
    for taper in ("rect", "hann"):
        sp = stft(x, 16, hop=4, bands="0-8", taper=taper, offset=64.0)
        assert rel_err(sp.coefficients, exact_dft(x, sp.last_frame, 16, sp.bands, taper, offset=64.0)) < 1e-6
    # windows ending before frame W - 1 see zeros before the stream
    sp = stft(x, 16, bands="0-8", ends=[0, 3, 15, 40])
    assert rel_err(sp.coefficients, exact_dft(x, [0, 3, 15, 40], 16, sp.bands)) < 1e-6


def test_colour_and_bayer_frames_transform_every_sample():
    rng = np.random.default_rng(9)
    rgb = rng.random((80, 6, 8, 3)).astype(np.float32)
    sp = stft(rgb, 16, hop=8, bands="0-8")
    assert sp.coefficients.shape == (9, 9, 6, 8, 3)
    assert rel_err(sp.coefficients, exact_dft(rgb, sp.last_frame, 16, sp.bands)) < 1e-6
    # dominant band of colour: channel powers summed; of Bayer: each 2x2 cell's total
    t = np.arange(64)[:, None, None]
    bay = np.zeros((64, 4, 4), np.float32) + 0.5
    bay[:, 0:2, 0:2] += (0.1 * np.cos(2 * np.pi * 3 * t / 16))  # cell (0, 0): band 3
    bay[:, 0, 0] += (0.3 * np.cos(2 * np.pi * 5 * t / 16))[:, 0, 0]  # its R site alone: band 5, stronger
    bay[:, 2:4, 2:4] += (0.1 * np.cos(2 * np.pi * 2 * t / 16))
    c = stft(bay, 16, hop=16, bands="0-8").coefficients[0]
    band, _ = dominant_band(c, list(range(9)), 16, layout="bayer_rggb", threshold=1e-3)
    np.testing.assert_array_equal(band, [[5, 5, -1, -1], [5, 5, -1, -1], [-1, -1, 2, 2], [-1, -1, 2, 2]])
    band, _ = dominant_band(c, list(range(9)), 16, layout="mono", threshold=1e-3)
    assert band[0, 0] == 5 and band[0, 1] == 3


# -- skip what the scene doesn't need ---------------------------------------------------------------


def capture(scene, n, size=(96, 72), fps=500.0, dtype="float32", tol=None, **params):
    """``n`` frames of a sim camera at ``fps`` with a 1.9 ms shutter, stacked."""
    cam = open_camera("sim", scene=scene, params={"width": size[0], "height": size[1], **params}, dtype=dtype,
                      fps=fps, exposure=1.9e-3, **({"tol": tol} if tol else {}))
    frames = []
    with cam:
        cam.start()
        for f in cam.frames():
            frames.append(f.data)
            if len(frames) == n:
                break
    return np.stack(frames)


def test_static_mover_tiles_skipped_and_outputs_match_the_full_computation():
    x = capture("static-mover", 112, dtype="uint16")
    full = stft(x, 32, hop=10, bands="0-8", static_threshold=-1)
    skip = stft(x, 32, hop=10, bands="0-8", static_threshold=0.0, chunk=32)
    assert full.stats["static"] == 0
    frac = skip.stats["static"] / skip.stats["tile_chunks"]
    assert frac > 0.6, frac  # the disc touches a few tiles per chunk; the rest is exactly static
    assert rel_err(skip.coefficients, full.coefficients) < 1e-6
    # a threshold above the noise-free variation skips more, within its stated bound W * tau per rect bin
    tau = 50.0
    loose = stft(x, 32, hop=10, bands="0-8", static_threshold=tau, chunk=32)
    assert loose.stats["static"] >= skip.stats["static"]
    assert np.abs(loose.coefficients - full.coefficients).max() <= 32 * tau + 1e-3


def test_static_tiles_in_a_reused_output_buffer_are_exact_whatever_it_held():
    """Static tiles write only their DC and leave zero bands that already hold zeros untouched: outputs written
    into a reused buffer filled with garbage (NaN, -0.0, Inf, random values) in between, for rect and tapered
    bands, coefficients and power, equal the DFT computed from the samples (numpy), every window."""
    rng = np.random.default_rng(21)
    x = np.full((160, 16, 24), 900, np.uint16)
    x[:, 8:, 12:] = (rng.random((160, 8, 12)) * 4000).astype(np.uint16)  # one active tile of four
    x[100:, :8, :12] += 7  # a static tile that steps once (active around the step, static again later)
    for taper, bands in (("rect", "0-8"), ("hann", "0-4,9")):
        for power in (False, True):
            sd = SlidingDFT(x.shape[1:], x.dtype, window=32, bands=bands, taper=taper, tile=(8, 12), chunk=40,
                            static_threshold=0.0, offset=100.0)
            K = len(sd.bands)
            buf = np.empty((8, K) + x.shape[1:], np.float32 if power else np.complex64)
            i, got, ends_all = 0, [], []
            while i < len(x):
                k = min(sd.capacity - sd.pending, len(x) - i)
                sd.push(x[i : i + k])
                i += k
                ends = [e for e in range(31, len(x), 5) if sd.done <= e < sd.count]
                out = sd.process(ends, power=power, out=buf)
                got.append(out.copy())
                ends_all += ends
                junk = buf.view(np.float32)
                junk[...] = rng.choice(np.array([np.nan, -0.0, np.inf, 3.0, 0.0], np.float32), junk.shape)
            got = np.concatenate(got)
            assert sd.stats["static"] > 0
            want = exact_dft(x, np.array(ends_all), 32, sd.bands, taper, offset=100.0)
            if power:
                want = np.abs(want) ** 2
            assert np.isfinite(got).all()
            assert rel_err(got, want) < 2e-6, (taper, power)


# -- scenes: the fan at three speeds, regions at different speeds ------------------------------------


def spectral_centroid(coeffs, bands, mask, taper):
    """Power-weighted mean AC band over ``mask`` (the window mean's taper
    leakage removed first, as :func:`dominant_band` does)."""
    what = taper_dft(taper, 32, bands)
    c = coeffs - coeffs[:, :1] * (what / what[0])[None, :, None, None]
    p = band_power(c).mean(axis=0)[:, mask].sum(axis=1)  # (K,)
    b = np.asarray(bands)
    return float((b[1:] * p[1:]).sum() / p[1:].sum())


def test_fan_at_three_speeds_moves_energy_to_higher_bands():
    """Fig. 5.1: as the fan speeds up, the blades' energy moves up the bands
    (the power-weighted mean AC band over the blades' annulus rises)."""
    yy, xx = np.mgrid[0:32, 0:32] + 0.5
    r = np.hypot(xx - 16, yy - 16)
    annulus = (r > 5) & (r < 13)  # the blades (tip radius 0.45 * 32 = 14.4 px) sweep this
    cents = {"rect": [], "hann": []}
    for rps in (2.0, 6.0, 15.0):
        x = capture("fan", 40, size=(32, 32), tol=1e-3, rps=rps, rest=0.0, up=1e-3, hold=100.0)
        for taper in cents:
            sp = stft(x, 32, hop=8, bands="0-16", taper=taper)
            cents[taper].append(spectral_centroid(sp.coefficients, sp.bands, annulus, taper))
    for taper, c in cents.items():
        assert c[0] < c[1] < c[2] and c[2] > 2 * c[0], (taper, c)


def grating(n, speed, width=32, height=4, fps=500.0):
    return capture("grating", n, size=(width, height), fps=fps, speed=speed, wavelength=16.0)


def test_maxfreq_separates_regions_moving_at_different_speeds():
    """Three gratings side by side: 250 and 1000 px/s with 16 px bars flicker at
    v / lambda = 15.625 and 62.5 Hz, i.e. bands 1 and 4 of W = 32 at 500 Hz;
    the third stands still (static)."""
    n = 96
    x = np.concatenate([grating(n, 250.0), grating(n, 1000.0), grating(n, 0.0)], axis=2)
    sp = stft(x, 32, hop=16, bands="0-16")
    for c in sp.coefficients:
        band, rms = dominant_band(c, sp.bands, 32, threshold=0.01)
        assert (band[:, :32] == 1).all() and (band[:, 32:64] == 4).all() and (band[:, 64:] == -1).all()
        # the grating's closed form: a 0.4-amplitude sinusoid blurred by the 1.9 ms shutter (sinc)
        for v, sl in ((250.0, slice(0, 32)), (1000.0, slice(32, 64))):
            amp = 0.4 * np.sinc(v * 1.9e-3 / 16.0)
            np.testing.assert_allclose(rms[:, sl], amp / np.sqrt(2), rtol=2e-3)


# -- display helpers ------------------------------------------------------------------------------------


def test_mosaic_layout_and_scales():
    p = np.arange(1, 10, dtype=np.float64)[:, None, None] * np.ones((9, 2, 3))
    m = mosaic(p, scale="shared")
    assert m.shape == (6, 9) and m.dtype == np.float32
    np.testing.assert_allclose(m[0, 0], 1 / 9) and np.testing.assert_allclose(m[4, 8], 1.0)
    np.testing.assert_allclose(m[2, 0], 4 / 9)  # the fourth band: second row, first column
    assert np.all(mosaic(p, scale="band") == 1.0)
    lg = mosaic(p, scale=9.0, log=True, decades=1.0)
    np.testing.assert_allclose(lg[0, 0], 1 + np.log10(1 / 9), rtol=1e-6)
    assert mosaic(np.zeros((9, 2, 2)), log=True).max() == 0


def test_colour_code_and_legend():
    cols = band_colours(8)
    assert np.allclose(cols[0], [0, 0, 1]) and np.allclose(cols[-1], [1, 0, 0])
    assert len({tuple(np.round(c, 3)) for c in cols}) == 8
    img = colour_code(np.array([[1, 8], [-1, 4]]), list(range(9)))
    np.testing.assert_allclose(img[0, 0], cols[0]) and np.testing.assert_allclose(img[0, 1], cols[7])
    np.testing.assert_allclose(img[1, 0], 0) and np.testing.assert_allclose(img[1, 1], cols[3])
    strip = legend_strip(256, list(range(9)), 500.0, 32)
    assert strip.shape[1] == 256 and strip.shape[2] == 3
    # every band's swatch colour appears in the legend
    flat = strip.reshape(-1, 3)
    for c in cols:
        assert np.any(np.all(np.abs(flat - c) < 1e-6, axis=1))


# -- editing in Fourier space ------------------------------------------------------------------------------


def numpy_edit(x, gains, W, hop, taper, at):
    """An independent inverse: full complex FFT of each (plain) window,
    Hermitian gains, ifft, then the window centre, or the taper-weighted
    average of the windows over the stream extended by copies of its end
    frames."""
    w = taper_weights(taper, W)
    G = np.ones(W, complex)
    for b, g in gains.items():
        G[b] = g
        if 0 < b < W - b:
            G[W - b] = np.conj(g)
        if b == 0 or 2 * b == W:
            G[b] = g.real
    T = x.shape[0]
    shp = (-1,) + (1,) * (x.ndim - 1)
    if at == "output":
        out = []
        for e in output_ends(T, W, hop):
            y = np.fft.ifft(np.fft.fft(x[e - W + 1 : e + 1].astype(np.float64), axis=0) * G.reshape(shp), axis=0)
            out.append(y.real[W // 2])
        return np.stack(out)
    P = W - hop
    ext = np.concatenate([np.repeat(x[:1], P, axis=0), x, np.repeat(x[-1:], W, axis=0)]).astype(np.float64)
    num = np.zeros(ext.shape)
    den = np.zeros(len(ext))
    s = 0
    while s <= P + T - 1:  # every window that holds a real frame
        y = np.fft.ifft(np.fft.fft(ext[s : s + W], axis=0) * G.reshape(shp), axis=0).real
        num[s : s + W] += w.reshape(shp) * y
        den[s : s + W] += w
        s += hop
    return num[P : P + T] / den[P : P + T].reshape(shp)


@pytest.mark.parametrize("taper,at,hop", [("rect", "output", 10), ("hann", "output", 7), ("rect", "input", 8),
                                          ("hann", "input", 8), ("blackman", "input", 4), ("rect", "input", 32)])
def test_edit_matches_an_independent_inverse(taper, at, hop):
    rng = np.random.default_rng(4)
    x = (rng.random((150, 5, 7)) * 1000).astype(np.float32)
    gains = {0: 0.3, 2: 2.5, 3: 2.5, 5: 1 + 1j, 16: 0.5}
    got, idx = edit(x, gains, 32, hop, taper, at)
    want = numpy_edit(x, parse_gains(gains, 32), 32, hop, taper, at)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-3)


def test_edit_with_all_gains_one_reproduces_the_input_exactly():
    rng = np.random.default_rng(8)
    x = (rng.random((100, 4, 6)) * 65535).astype(np.uint16)
    for at in ("input", "output"):
        got, idx = edit(x, ["0-16=1"], 32, 8, "hann", at)
        np.testing.assert_array_equal(got, x[idx].astype(np.float32))
    # and short clips (fewer frames than the window) at the input rate
    got, idx = edit(x[:5], {2: 3.0}, 32, 8, "hann", "input")
    np.testing.assert_allclose(got, numpy_edit(x[:5], {2: 3.0}, 32, 8, "hann", "input"), rtol=1e-5, atol=1e-2)
    # a gain of 1 on a band leaves it alone: rect DC removal at the window centre is x - window mean
    y, idx = edit(x, {0: 0.0, 3: 1.0}, 32, 8, "rect", "output")
    means = np.stack([x[i - 16 : i + 16].astype(np.float64).mean(axis=0) for i in idx])
    np.testing.assert_allclose(y, x[idx] - means, atol=0.02)


def test_edit_removing_dc_keeps_only_the_moving_part():
    """x = c + A cos(2 pi 3 t / W): without the DC band, exactly the sinusoid
    whatever the taper (the gains act on the plain DFT; near the stream's
    ends the windows hold copies of the end frames); boosting band 3 by 2
    doubles it; the black level stays out; a static pixel becomes 0."""
    W = 32
    t = np.arange(200)[:, None, None]
    ones = np.ones((1, 2, 3))
    x = (100 + 700 + 50 * np.cos(2 * np.pi * 3 * t / W)).astype(np.float32) * ones.astype(np.float32)
    inner = slice(W, 200 - W)
    for taper in ("rect", "hann", "blackman"):
        y, idx = edit(x, {0: 0}, W, 4, taper, "input", offset=100.0)
        wave = 50 * np.cos(2 * np.pi * 3 * idx / W)[:, None, None] * ones
        np.testing.assert_allclose(y[inner], (100 + wave)[inner], atol=1e-3)
        y, idx = edit(x, {0: 0}, W, 4, taper, "input", offset=100.0, absolute=True)
        np.testing.assert_allclose(y[inner], (100 + np.abs(wave))[inner], atol=1e-3)
        still = np.full((60, 1, 2), 1234.0, np.float32)
        np.testing.assert_allclose(edit(still, {0: 0}, W, 8, taper, "input")[0], 0, atol=1e-3)
    y, idx = edit(x, {3: 2.0}, W, 10, "rect", "output")
    np.testing.assert_allclose(y, (800 + 100 * np.cos(2 * np.pi * 3 * idx / W))[:, None, None] * ones, atol=1e-3)


# -- parsing ------------------------------------------------------------------------------------------------


def test_parsing_bands_and_gains():
    assert parse_bands("0-3,7,5-6", 32) == [0, 1, 2, 3, 5, 6, 7]
    assert parse_bands(None, 32) == list(range(9)) and parse_bands(None, 8) == [0, 1, 2, 3, 4]
    for bad in ("17", "3-1", "x", ""):
        with pytest.raises(UserError):
            parse_bands(bad, 32)
    g = parse_gains(["0=0", "1-3=2.5", "8=0.5", "2=2@90", "4=1+0.5j"], 32)
    assert g[0] == 0 and g[1] == 2.5 and g[3] == 2.5 and g[8] == 0.5 and g[4] == 1 + 0.5j
    assert g[2] == pytest.approx(2j)
    for bad in (["3"], ["3=abc"], ["40=1"], ["1=nan"]):
        with pytest.raises(UserError):
            parse_gains(bad, 32)
    assert output_ends(50, 32, 10) == [31, 41] and output_ends(50, 32, 10, final=True) == [31, 41, 49]
    assert output_ends(40, 32, 2.5) == [31, 34, 36, 39]  # round half up: 2.5 -> 3, 7.5 -> 8


def test_default_tiles_hold_about_4096_samples_and_small_frames_keep_about_16_tiles():
    """docs/FOURIER.md: 16 x 256 tiles, whole rows for rows of 257-1024 samples (about 4096 samples a tile),
    and frames of fewer than 16 tile heights get ceil(rows / 16) rows a tile, at least a quarter tile."""
    from tvtools.fourier import default_tile

    assert default_tile(2048, 1000) == (16, 256)
    assert default_tile(1024, 1000) == (4, 1024)
    assert default_tile(512, 480) == (8, 512)
    assert default_tile(256, 240) == (15, 256)  # 16 tiles of 15 rows
    assert default_tile(64, 72) == (5, 256)  # ceil(72 / 16) = 5 rows
    assert default_tile(1024, 8) == (1, 1024)  # at least a quarter of 4 rows: 1
    assert default_tile(256, 16) == (4, 256)  # a quarter of 16 rows, not 1
    for rows in range(16, 400, 7):
        th, _ = default_tile(256, rows)
        assert th == max(4, min(16, -(-rows // 16)))
        assert -(-rows // th) >= 12 or th == 4  # about 16 tiles down the frame, or the quarter-tile floor
