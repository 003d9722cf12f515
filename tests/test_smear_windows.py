"""tv-smear's tracking when a blob's search window holds none of the next frame's moving pixels (a puppet
taken off the set while another one keeps moving far away; small fragments of real footage with a short
``search``): the blob has no match, nothing fails."""

from __future__ import annotations

import numpy as np
import pytest

from tvtools.smear import smear
from tvtools.smear.blobs import find_blobs
from tvtools.smear.matching import track_blobs


def _pair():
    rng = np.random.default_rng(0)
    a = np.zeros((300, 300), np.float32)
    b = np.zeros_like(a)
    a[40:60, 50:80] = rng.random((20, 30)) + 0.5
    b[240:260, 230:260] = rng.random((20, 30)) + 0.5  # b's only moving pixels: about 250 px away
    return a, b


@pytest.mark.parametrize("radius", [16, 128])
@pytest.mark.parametrize("masked", [False, True])
def test_a_blob_with_no_moving_pixels_in_its_window_has_no_match(radius, masked):
    a, b = _pair()
    la, ba = find_blobs(a > 0, a, min_area=16)
    _, bb = find_blobs(b > 0, b, min_area=16)
    assert len(ba) == 1 and len(bb) == 1
    assert track_blobs(a, la, ba, b, bb, radius=radius, gray_b=b if masked else None) == [None]


def test_smear_with_a_puppet_removed_far_from_the_other_motion():
    """Frame 0 holds puppet A; frames 1-2 hold puppet B 250 px away, moving 6 px per frame. A's pixels have
    no match (its window in frame 1 has no moving pixels): they stay as they are, with the background beside
    them untouched; B is smeared along its motion (its row is no longer the sharp input)."""
    rng = np.random.default_rng(1)
    bg = np.full((300, 300), 0.2, np.float32)
    tex = (rng.random((20, 30)) * 0.5 + 0.5).astype(np.float32)
    f = np.stack([bg.copy() for _ in range(3)])
    f[0, 40:60, 50:80] = tex
    f[1, 240:260, 200:230] = tex
    f[2, 240:260, 206:236] = tex
    out = smear(f, np.arange(3) / 24.0, 0.5 / 24.0, background=bg)
    assert out.shape == f.shape and np.isfinite(out).all()
    np.testing.assert_array_equal(out[0, :120, :150], f[0, :120, :150])
    assert np.abs(out[1, 240:260, 190:245] - f[1, 240:260, 190:245]).max() > 0.05
