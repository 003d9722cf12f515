"""Coarse-to-fine pyramids, resampling and image derivatives (numpy/scipy).

Index conventions: arrays (row, column); positions x = column, y = row; a
pixel's centre is at its index. Resampling maps centres onto centres: a
sample of a level of size n taken from one of size m sits at
(i + 0.5) m / n - 0.5.
"""

from __future__ import annotations

import math

import numpy as np


def level_sizes(shape: tuple[int, int], factor: float, levels: int) -> list[tuple[int, int]]:
    """Sizes (H, W) from the finest (index 0) to the coarsest level."""
    h, w = shape
    out = [(h, w)]
    for k in range(1, levels):
        out.append((max(1, round(h * factor ** k)), max(1, round(w * factor ** k))))
    return out


def choose_levels(shape: tuple[int, int], factor: float = 0.5, max_motion: float | None = None,
                  min_size: int = 16, coarse_motion: float = 1.0) -> int:
    """Pyramid depth from the image size and the expected motion.

    Without ``max_motion``: the deepest pyramid whose coarsest level keeps
    its shorter side at ``min_size`` px or more (a level too small to hold
    texture only adds error). With ``max_motion`` (px at full resolution):
    enough levels that it shrinks to ``coarse_motion`` px at the coarsest
    level, where the linearised data terms still see it, going down to
    ``min_size / 2`` px if the motion needs it, and no deeper than that.
    """
    if not 0 < factor < 1:
        raise ValueError(f"pyramid factor must be in (0, 1), got {factor}")

    def by_size(limit):
        n = 1
        while min(shape) * factor ** n >= limit:
            n += 1
        return n

    if max_motion is None:
        return by_size(min_size)
    need = 1
    while float(max_motion) * factor ** (need - 1) > coarse_motion:
        need += 1
    return max(1, min(by_size(max(2, min_size // 2)), need))


def _axis_weights(n_out: int, n_in: int):
    pos = (np.arange(n_out) + 0.5) * (n_in / n_out) - 0.5
    pos = np.clip(pos, 0, n_in - 1)
    i0 = np.floor(pos).astype(np.intp)
    i1 = np.minimum(i0 + 1, n_in - 1)
    f = (pos - i0).astype(np.float32)
    return i0, i1, f


def resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Bilinear resampling of (H, W[, C]) to ``size`` = (h, w), centres onto centres."""
    h, w = size
    r0, r1, fr = _axis_weights(h, img.shape[0])
    c0, c1, fc = _axis_weights(w, img.shape[1])
    a = img.astype(np.float32, copy=False)
    fr = fr.reshape((-1,) + (1,) * (a.ndim - 1))
    rows = a[r0] * (1 - fr) + a[r1] * fr
    fc = fc.reshape((1, -1) + (1,) * (a.ndim - 2))
    return rows[:, c0] * (1 - fc) + rows[:, c1] * fc


def smooth(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing (reflecting border), float32."""
    if sigma <= 0:
        return img.astype(np.float32, copy=False)
    from scipy.ndimage import gaussian_filter

    return gaussian_filter(img.astype(np.float32, copy=False), sigma, mode="nearest", truncate=3.0)


def downsample_sigma(factor: float) -> float:
    """Anti-alias blur before a zoom by ``factor`` (Sanchez et al.'s 0.6 sqrt(1/f^2 - 1))."""
    return 0.6 * math.sqrt(1.0 / factor ** 2 - 1.0)


def build(img: np.ndarray, sizes: list[tuple[int, int]], factor: float, presmooth: float = 0.0) -> list[np.ndarray]:
    """Image pyramid, finest first: each level the previous one blurred and resampled."""
    out = [smooth(img, presmooth)]
    for size in sizes[1:]:
        prev = out[-1]
        ratio = min(size[0] / prev.shape[0], size[1] / prev.shape[1])
        sigma = downsample_sigma(min(max(ratio, 1e-3), 0.999)) if ratio < 1 else 0.0
        out.append(resize(smooth(prev, sigma), size))
    return out


def upsample_flow(fx: np.ndarray, fy: np.ndarray, size: tuple[int, int]):
    """Flow of a coarse level to ``size``: resampled, and scaled by the size ratio."""
    h, w = size
    sx = w / fx.shape[1]
    sy = h / fx.shape[0]
    return resize(fx, size) * np.float32(sx), resize(fy, size) * np.float32(sy)


def gradient(img: np.ndarray):
    """x and y derivatives by the 5-point stencil (-1, 8, 0, -8, 1) / 12,
    replicated border (central differences one pixel from the border)."""
    a = np.pad(img.astype(np.float32, copy=False), 2, mode="edge")
    gx = (a[2:-2, :-4] - 8 * a[2:-2, 1:-3] + 8 * a[2:-2, 3:-1] - a[2:-2, 4:]) / 12
    gy = (a[:-4, 2:-2] - 8 * a[1:-3, 2:-2] + 8 * a[3:-1, 2:-2] - a[4:, 2:-2]) / 12
    return gx.astype(np.float32), gy.astype(np.float32)


def with_gradient(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) float32: intensity, d/dx, d/dy (one look-up samples all three)."""
    gx, gy = gradient(img)
    return np.ascontiguousarray(np.stack([img.astype(np.float32), gx, gy], axis=-1))


def spline_coefficients(img3: np.ndarray) -> np.ndarray:
    """Cubic B-spline coefficients of each channel of an (H, W, C) image
    (``scipy.ndimage.spline_filter``, order 3, mirror boundary), float32."""
    from scipy.ndimage import spline_filter

    out = np.empty(img3.shape, np.float32)
    for k in range(img3.shape[2]):
        out[..., k] = spline_filter(img3[..., k].astype(np.float64), order=3, mode="mirror")
    return out
