"""Flow error measures (Barron et al.; Baker et al.'s Middlebury evaluation)."""

from __future__ import annotations

import numpy as np


def endpoint_error(flow: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-pixel endpoint error |flow - truth| in pixels, (H, W)."""
    d = np.asarray(flow, np.float64) - np.asarray(truth, np.float64)
    return np.hypot(d[..., 0], d[..., 1])


def angular_error(flow: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per-pixel angular error in degrees between the space-time vectors
    (dx, dy, 1) of ``flow`` and ``truth``, (H, W)."""
    f = np.asarray(flow, np.float64)
    g = np.asarray(truth, np.float64)
    num = 1.0 + f[..., 0] * g[..., 0] + f[..., 1] * g[..., 1]
    den = np.sqrt((1.0 + f[..., 0] ** 2 + f[..., 1] ** 2) * (1.0 + g[..., 0] ** 2 + g[..., 1] ** 2))
    return np.degrees(np.arccos(np.clip(num / den, -1.0, 1.0)))


def summary(flow: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, float]:
    """(mean angular error in degrees, mean endpoint error in px) over ``mask`` (default all pixels)."""
    ae = angular_error(flow, truth)
    ee = endpoint_error(flow, truth)
    if mask is not None:
        ae, ee = ae[mask], ee[mask]
    if ae.size == 0:
        return float("nan"), float("nan")
    return float(ae.mean()), float(ee.mean())
