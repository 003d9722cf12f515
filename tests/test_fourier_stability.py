"""Numerical stability of the sliding DFT on long streams (docs/FOURIER.md,
"Stability"): the final windows of 10^6 (make test) and 10^7 (make stress)
frames against an exact DFT in extended precision, the stated bound, no
growth trend; the alternative recurrences measured beside it, and their
numpy twins."""

from __future__ import annotations

import numpy as np
import pytest

from tvtools.fourier import RESYNC_BY_PRECISION, RESYNC_SINGLE_SHORT_INT, SlidingDFT, default_resync
from tvtools.fourier import reference as ref

W = 32
U64 = 2.0**-53
U32 = 2.0**-24


def exact_window(frames: np.ndarray) -> np.ndarray:
    """DFT of one window (W, npix) in long double (64-bit mantissa where the
    platform has it): every bin 0..W/2, independent of numpy.fft."""
    x = frames.astype(np.longdouble)
    pi = 4 * np.arctan(np.longdouble(1))  # pi to long double precision (np.pi is a double)
    ang = 2 * pi * ((np.arange(W // 2 + 1)[:, None] * np.arange(W)[None, :]) % W) / W
    re = np.cos(ang) @ x
    im = -np.sin(ang) @ x
    return re.astype(np.float64) + 1j * im.astype(np.float64)


def run_stream(n_frames: int, checkpoints, npix=16, seed=0, block=4096, precision="double", dtype=np.float32):
    """Stream ``n_frames`` of uniform noise through the sliding DFT (all 17 bins, no skipping) and return, at
    each checkpoint frame, the relative error (max over bins and pixels, over the largest exact coefficient) of
    the sliding state and of the complex64 output. ``dtype``: float32 noise in [0, 1), or uint16 noise over
    the whole range (the default re-anchoring period of each, :func:`default_resync`)."""
    rng = np.random.default_rng(seed)
    sd = SlidingDFT((1, npix), dtype, window=W, bands=f"0-{W // 2}", static_threshold=-1, chunk=block,
                    precision=precision)

    def noise(n):
        if np.dtype(dtype).kind == "f":
            return rng.random((n, 1, npix), dtype=np.float32)
        return rng.integers(0, 65536, (n, 1, npix)).astype(dtype)

    cps = sorted(checkpoints)
    errs64, errs32 = [], []
    t = 0
    while t < n_frames:
        n = min(block, n_frames - t)
        if cps and cps[0] < t + n:
            n = cps[0] - t + 1
        sd.push(noise(n))
        t += n
        want_out = [t - 1] if cps and cps[0] == t - 1 else []
        out = sd.process(want_out)
        if want_out:
            cps.pop(0)
            win = np.stack([sd.frame(s) for s in range(t - W, t)]).reshape(W, npix)
            exact = exact_window(win)
            scale = np.abs(exact).max()
            errs64.append(np.abs(sd.state_coefficients().reshape(W // 2 + 1, npix) - exact).max() / scale)
            errs32.append(np.abs(out[0].reshape(W // 2 + 1, npix) - exact).max() / scale)
    return np.array(errs64), np.array(errs32)


def stated_bound(precision: str, n_since_anchor: int, groups: int) -> float:
    """The worst-case error bound of docs/FOURIER.md ("Bound"), absolute, for
    samples in [0, xmax = 1) and a window of W: float64 state, or float32
    state with ``groups`` state roundings over the ``n_since_anchor`` frames
    since the last anchoring."""
    if precision == "double":
        return ((n_since_anchor + 4096) * (W + 2) + W * W + 4 * W) * U64
    # state roundings (|Y| <= W xmax each), the differences' tree sums (gamma_5, |d| <= 2 xmax), the anchoring
    # (the same update over W frames), the twiddle table's rounding, the output's rotation
    return (groups * W + 5 * 2 * n_since_anchor + (W // 8 * W + 5 * W) + W + 3 * W) * U32


def check_stream(n_frames: int, precision: str, dtype=np.float32):
    R = default_resync(precision, dtype)
    # windows after 10^4 frames and the final windows, each at 4 phases of the re-anchoring cycle (4163 = 67 mod 256)
    early = [10_000 + j * 4163 for j in range(4)]
    late = [n_frames - 1 - j * 4163 for j in range(4)][::-1]
    cycle_ends = [k * R - 1 for k in range(1, n_frames // R + 1)][-3:]
    cps = sorted(set(early + cycle_ends + late))
    e_state, e32 = run_stream(n_frames, cps, precision=precision, dtype=dtype)
    e_state = dict(zip(cps, e_state, strict=True))
    e32 = dict(zip(cps, e32, strict=True))
    # float32 output precision: <= 1e-6 everywhere
    assert max(e32.values()) <= 1e-6, e32
    # the stated bound (docs/FOURIER.md), independent of the stream's length, over the scale (the largest exact
    # coefficient, >= 0.9 W / 2 for uniform [0, 1) noise). Every checkpoint is a group end: at most R (single:
    # one group per frame at worst) frames and groups since the anchoring
    bound = stated_bound(precision, R, R) / (W * 0.5 * 0.9)
    assert max(e_state.values()) <= bound, (max(e_state.values()), bound)
    # no growth: the final windows are no worse than the windows after 10^4 frames by more than the re-anchoring
    # cycle allows (sqrt(R / 10^4) = 2.6 for a random walk; unbounded growth would be sqrt(n / 10^4) >= 10)
    assert max(e_state[c] for c in late) <= 4 * max(e_state[c] for c in early), e_state
    return e_state, e32


@pytest.mark.parametrize("precision", ["single", "double"])
def test_million_frames_final_window_matches_an_exact_dft(precision):
    e_state, e32 = check_stream(1_000_000, precision)
    if precision == "double":
        assert max(e_state.values()) < 1e-13  # measured ~2e-15; the bound above is ~3e-11
    else:
        assert max(e_state.values()) < 1e-6  # measured ~3e-7 (float noise: its differences round); bound ~2e-5


def test_million_frames_of_16_bit_samples_with_the_longer_float32_period():
    """uint16 samples (exact float32 differences): the float32 state is re-anchored every 1024 frames, not 256;
    the final windows of 10^6 frames still within float32 output precision, the stated bound at R = 1024 and no
    growth (the same checks as float input at 256)."""
    assert default_resync("single", np.uint16) == RESYNC_SINGLE_SHORT_INT == 1024
    assert default_resync("single", np.uint8) == 1024 and default_resync("single", np.int16) == 1024
    assert default_resync("single", np.float32) == default_resync("single", np.uint32) == RESYNC_BY_PRECISION["single"]
    assert default_resync("double", np.uint16) == RESYNC_BY_PRECISION["double"]
    e_state, e32 = check_stream(1_000_000, "single", np.uint16)
    assert max(e_state.values()) < 1e-6


@pytest.mark.stress
@pytest.mark.parametrize("precision", ["single", "double"])
def test_ten_million_frames_final_window_matches_an_exact_dft(precision):
    e_state, e32 = check_stream(10_000_000, precision)
    assert max(e_state.values()) < (1e-13 if precision == "double" else 1e-6)


def test_the_trend_check_catches_a_drifting_recurrence():
    """The textbook float32 sliding DFT, X = w^k (X + x[t] - x[t-W]), over the
    same 10^6 frames: its error grows ~10x from 10^4 to 10^6 frames, which the
    no-growth check above would reject; float64 without re-anchoring grows
    as a random walk too (at 1e-15)."""
    from tvtools.fourier import _kernels

    rng = np.random.default_rng(1)
    x = rng.random((1_000_000, 8), dtype=np.float32)
    cps = np.array([10_000, 999_999], np.int64)
    exact = np.stack([exact_window(x[c - W + 1 : c + 1]) for c in cps])  # (2, 17, 8)
    scale = np.abs(exact).max(axis=(1, 2))
    for name, k in (("drift_f32_recurrence", 3), ("drift_f64_modulated", 3)):
        got = getattr(_kernels, name)(x, W, k, cps)
        err = np.abs(got - exact[:, k]).max(axis=1) / scale
        assert err[1] > 4 * err[0], (name, err)
        if name == "drift_f32_recurrence":
            assert err[1] > 1e-6  # fails the float32-precision requirement
        else:
            assert err[1] < 1e-13  # but tiny: float64 alone is already far below float32 precision


def test_drift_kernels_match_their_numpy_twins():
    from tvtools.fourier import _kernels

    rng = np.random.default_rng(2)
    x = rng.random((3000, 5), dtype=np.float32)
    cps = np.array([40, 1000, 2999], np.int64)
    exact = ref.drift_exact(x, W, 2, cps)
    for name in ("drift_f32_recurrence", "drift_f32_modulated", "drift_f32_neumaier", "drift_f64_modulated"):
        a = getattr(_kernels, name)(x, W, 2, cps)
        b = getattr(ref, name)(x, W, 2, cps)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6 * np.abs(exact).max(), err_msg=name)
        np.testing.assert_allclose(a, exact, rtol=0, atol=1e-4 * np.abs(exact).max(), err_msg=name)
