"""tv-fourier's in-memory iteration (:func:`tvtools.fourier.iter_stft`): a clip's sliding DFT a few outputs at a
time, against numpy's FFT of each window and against :func:`stft`."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tvtools.fourier import iter_stft, output_ends, stft


def _clip(T, H, W, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 40000, (H, W))
    t = np.arange(T)[:, None, None]
    x = base + 8000 * np.sin(2 * np.pi * 3 * t / 32 + rng.random((H, W))) + rng.integers(0, 500, (T, H, W))
    return np.clip(x, 0, 65535).astype(np.uint16)


def _numpy_windows(frames, ends, window, bands):
    """Each window's rfft in float64 (frames before the clip: zeros)."""
    out = []
    for e in ends:
        win = np.zeros((window,) + frames.shape[1:])
        a = max(0, e - window + 1)
        win[window - (e + 1 - a):] = frames[a : e + 1]
        out.append(np.fft.rfft(win, axis=0)[bands])
    return np.stack(out)


def test_iter_stft_equals_numpy_fft_across_re_anchorings():
    """700 frames (past two re-anchorings of the float32 state), hop 10, 9 bands, 3 outputs per step: every
    step's coefficients and power against numpy's FFT of its windows, within float32 precision; the steps
    cover every output once, in order, from one reused buffer."""
    frames = _clip(700, 12, 40)
    ends = output_ends(700, 32, 10)
    exact = _numpy_windows(frames, ends, 32, list(range(9)))
    scale = np.abs(exact).max()
    got, got_ends, bufs = [], [], set()
    for e, c in iter_stft(frames, 32, 10, "0-8", per_step=3):
        assert c.shape == (len(e), 9, 12, 40) and c.dtype == np.complex64 and len(e) <= 3
        bufs.add(c.__array_interface__["data"][0])
        got.append(c.copy())
        got_ends += list(e)
    assert got_ends == ends and len(bufs) == 1
    assert np.abs(np.concatenate(got) - exact).max() <= 1e-6 * scale
    pw = np.concatenate([c.copy() for _, c in iter_stft(frames, 32, 10, "0-8", per_step=5, power=True)])
    assert np.abs(pw - np.abs(exact) ** 2).max() <= 2e-6 * scale**2


@settings(max_examples=15, deadline=None)
@given(T=st.integers(1, 120), hop=st.sampled_from([1, 3, 7.5, 10]), per_step=st.integers(1, 9),
       bands=st.sampled_from(["0-8", "0", "2,5", "1-3"]), seed=st.integers(0, 5))
def test_iter_stft_gives_stft_values(T, hop, per_step, bands, seed):
    """Any clip length, hop, step size and band list: the same values as :func:`stft` (the same kernel on the
    same ring), bit for bit."""
    frames = _clip(T, 5, 9, seed)
    whole = stft(frames, 16, hop, bands)
    parts = [c.copy() for _, c in iter_stft(frames, 16, hop, bands, per_step=per_step)]
    if not parts:
        assert whole.coefficients.shape[0] == 0
        return
    np.testing.assert_array_equal(np.concatenate(parts), whole.coefficients)


def test_iter_stft_rejects_ends_outside_the_clip():
    frames = _clip(50, 4, 4)
    with pytest.raises(ValueError, match="ascend within"):
        list(iter_stft(frames, 16, ends=[20, 60]))
    with pytest.raises(ValueError, match="ascend within"):
        list(iter_stft(frames, 16, ends=[30, 20]))


def test_a_clip_shorter_than_the_window_has_no_outputs():
    """Fewer frames than the window: no output window, no error (stft raised IndexError until session 7)."""
    frames = _clip(5, 3, 4)
    spec = stft(frames, 16, 4, "0-3")
    assert spec.coefficients.shape == (0, 4, 3, 4) and spec.first_frame.size == 0
    assert list(iter_stft(frames, 16, 4, "0-3")) == []
