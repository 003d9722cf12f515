"""The wagon-wheel effect measured: the apparent rotation of the ``fan`` scene between output frames.

Used by ``bench/prefilter_aliasing.py`` and the demo report (paper 000, Sec. 4.3): point and box
sampling make a spinning-up fan appear to turn backwards; a good pre-filter blurs the blades instead.
"""

from __future__ import annotations

import numpy as np


def angular_profiles(frames: np.ndarray, n_angles: int = 360) -> np.ndarray:
    """Each frame's mean intensity around the image centre, per degree: (frames, n_angles), mean removed.

    Sampled (bilinear) on 12 circles between 0.35 and 0.9 of the fan's radius (0.45 of the smaller image
    side, the scene's default extent), pixel centres at (column + 0.5, row + 0.5)."""
    from scipy.ndimage import map_coordinates

    H, W = frames.shape[1:3]
    R = 0.45 * min(W, H)
    radii = np.linspace(0.35 * R, 0.9 * R, 12)
    th = np.deg2rad(np.arange(n_angles))
    xs = W / 2 + radii[:, None] * np.cos(th)[None, :] - 0.5
    ys = H / 2 + radii[:, None] * np.sin(th)[None, :] - 0.5
    prof = np.stack([map_coordinates(np.asarray(f, np.float64), [ys.ravel(), xs.ravel()], order=1)
                     .reshape(radii.size, n_angles).mean(0) for f in frames])
    return prof - prof.mean(axis=1, keepdims=True)


def fan_directions(frames: np.ndarray, times: np.ndarray, scene) -> tuple[str, int]:
    """Per step between consecutive frames: '+' forward, '-' backwards, '.' blurred, '0'/'=' no motion.

    ``frames`` (n, H, W) mono output frames of the ``fan`` scene ``scene`` (a
    :class:`tvtools.scenes.rotating.Fan`), ``times`` (n,) their centre times in seconds. The apparent
    step is the lag of the circular cross-correlation of consecutive angular profiles within ±60° (the
    3-blade symmetry), compared in sign with the scene's true rotation ``scene.profile.angle``.
    The static wall behind the blades is removed by subtracting the profiles' mean over the clip (the
    turning blades average out); a step whose blade contrast is below a quarter of the first frame's
    (the fan at rest) counts as blurred. Returns the step characters and the count of backward steps."""
    prof = angular_profiles(frames)
    prof = prof - prof.mean(axis=0, keepdims=True)
    ref = prof[0].std()  # the fan at rest
    true = np.rad2deg(np.diff(scene.profile.angle(np.asarray(times, np.float64))))
    chars = []
    back = 0
    for k in range(len(prof) - 1):
        a, b = prof[k], prof[k + 1]
        if min(a.std(), b.std()) < 0.25 * ref:
            chars.append(".")
            continue
        xc = np.fft.irfft(np.fft.rfft(b) * np.conj(np.fft.rfft(a)), n=a.size)
        lags = np.arange(a.size)
        ok = (lags <= 60) | (lags > 300)
        lag = int(lags[ok][np.argmax(xc[ok])])
        shift = lag if lag <= 180 else lag - 360
        if abs(true[k]) < 0.5 or shift == 0:
            chars.append("0" if abs(true[k]) < 0.5 else "=")
            continue
        # positive angle turns clockwise on screen with y down; the scene's angles grow the same way
        forward = np.sign(shift) == np.sign(true[k])
        chars.append("+" if forward else "-")
        back += not forward
    return "".join(chars), back
