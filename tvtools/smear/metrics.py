"""Image quality against a reference: PSNR and SSIM (for the tests and bench/smear.py).

SSIM is Wang, Bovik, Sheikh and Simoncelli (2004) with a Gaussian window
(sigma 1.5, truncated at 3.5 sigma: an 11 x 11 window), the standard
constants K1 = 0.01, K2 = 0.03, population (co)variances, averaged over the
pixels at least 5 px from the border and over the channels: the same
numbers as scikit-image's ``structural_similarity(..., gaussian_weights=True,
sigma=1.5, use_sample_covariance=False, data_range=L)``.
"""

from __future__ import annotations

import numpy as np


def psnr(x, ref, data_range: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB: 10 log10(L^2 / MSE) (inf for identical images)."""
    d = np.asarray(x, np.float64) - np.asarray(ref, np.float64)
    mse = float(np.mean(d * d))
    return float("inf") if mse == 0 else 10.0 * np.log10(data_range**2 / mse)


def ssim(x, ref, data_range: float = 1.0, sigma: float = 1.5) -> float:
    """Mean structural similarity of (H, W) or (H, W, C) images (see the module doc)."""
    from scipy import ndimage

    a = np.asarray(x, np.float64)
    b = np.asarray(ref, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"shapes differ: {a.shape} and {b.shape}")
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    c1 = (0.01 * data_range) ** 2
    c2 = (0.03 * data_range) ** 2
    r = int(3.5 * sigma + 0.5)

    def g(v):
        return ndimage.gaussian_filter(v, sigma, truncate=3.5, mode="nearest")

    vals = []
    for ch in range(a.shape[2]):
        x_, y_ = a[..., ch], b[..., ch]
        mx, my = g(x_), g(y_)
        vx = g(x_ * x_) - mx * mx
        vy = g(y_ * y_) - my * my
        cxy = g(x_ * y_) - mx * my
        s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
        vals.append(s[r:-r, r:-r].mean() if min(s.shape) > 2 * r else s.mean())
    return float(np.mean(vals))


__all__ = ["psnr", "ssim"]
