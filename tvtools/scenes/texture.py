"""Band-limited procedural textures: seeded sums of plane sinusoids.

A texture is ``T(u) = m + Re sum_k c_k exp(i 2 pi f_k . u)`` in object
coordinates u (pixels), with K frequencies |f_k| in [fmin, fmax] cycles/px
and sum_k |c_k| <= contrast, so T stays in [m - contrast, m + contrast].

Why sinusoids: everything the ground truth needs is then exact and cheap.

* Rigid motion x = R(theta) u + t keeps a sinusoid a sinusoid, with
  frequency g = R(theta) f and phase -2 pi g . t, so the image of a moved
  texture on the pixel grid is separable per component: one complex matrix
  product (H, K) @ (K, W) per frame.
* The pixel response (an isotropic Gaussian PSF of standard deviation sigma
  pixels, see :mod:`tvtools.scenes.shapes`) multiplies component k by
  exp(-2 pi^2 sigma^2 |f_k|^2), exactly; being isotropic, it commutes with
  rotation, so a rendered rotated texture is exactly the rotated rendering.
* The time average under translation at constant velocity v over a window
  of length T multiplies component k by sinc(g_k . v T) at the mid-window
  position (numpy's normalised sinc), exactly.
"""

from __future__ import annotations

import numpy as np

#: Largest m * n * k of one matrix product: OpenBLAS runs smaller products on one thread, which avoids
#: its thread start-up and, on busy machines, its spinning threads (10x slower than one thread here).
#: Complex products go multi-threaded from about 50 000 (a 40 x 24 x 144 product: 3.6 ms on two busy
#: threads, 0.36 ms on one).
_MATMUL_SIZE = 40_000


def _matmul_real(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Re(a @ b) for a (m, k), b (k, n), computed in row blocks small enough for single-threaded BLAS."""
    m, k = a.shape
    n = b.shape[1]
    rows = max(1, _MATMUL_SIZE // max(1, k * n))
    if rows >= m:
        return (a @ b).real
    out = np.empty((m, n))
    for i in range(0, m, rows):
        out[i : i + rows] = (a[i : i + rows] @ b).real
    return out


def psf_gain(freqs: np.ndarray, sigma: float) -> np.ndarray:
    """Gain of an isotropic Gaussian PSF (std ``sigma`` px) at frequencies (K, 2) cycles/px: (K,)."""
    return np.exp(-2.0 * np.pi**2 * sigma**2 * np.sum(freqs**2, axis=-1))


def _rot(freqs, th):
    """g = R(th) f for each angle of ``th`` (nt,): (nt, K, 2)."""
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    fx, fy = freqs[None, :, 0], freqs[None, :, 1]
    return np.stack([c * fx - s * fy, s * fx + c * fy], axis=-1)


class SinTexture:
    """Seeded band-limited noise.

    Parameters
    ----------
    seed : int or sequence of int
        Seed of ``numpy.random.default_rng``.
    channels : int
        1 (mono) or 3 (RGB, per-channel amplitudes and phases, so it is coloured).
    components : int
        Number K of sinusoids.
    fmin, fmax : float
        Band of |f| in cycles per pixel (log-uniform inside it).
    mean : float or sequence of float
        Mean intensity (per channel).
    contrast : float
        Bound of |T - mean|; ``mean +- contrast`` must lie in [0, 1].
    slope : float
        Amplitudes fall as |f|**-slope (1: pink-ish, natural-looking).
    """

    def __init__(self, seed, *, channels: int = 1, components: int = 24, fmin: float = 0.012,
                 fmax: float = 0.2, mean=0.5, contrast: float = 0.4, slope: float = 1.0):
        rng = np.random.default_rng(seed)
        k = int(components)
        rad = np.exp(rng.uniform(np.log(fmin), np.log(fmax), k))
        ang = rng.uniform(0.0, np.pi, k)
        self.freqs = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=-1)
        amp = rad ** (-slope)
        phase = rng.uniform(0.0, 2.0 * np.pi, k)
        if channels == 1:
            coef = (amp * np.exp(1j * phase))[:, None]
        else:
            w = rng.uniform(0.4, 1.0, (k, channels))
            jitter = rng.normal(0.0, 0.8, (k, channels))
            coef = amp[:, None] * w * np.exp(1j * (phase[:, None] + jitter))
        coef *= contrast / np.abs(coef).sum(axis=0, keepdims=True)
        self.coef = coef
        self.mean = np.broadcast_to(np.asarray(mean, float), (channels,)).copy()
        self.channels = channels
        self.contrast = float(contrast)
        lo, hi = self.mean - contrast, self.mean + contrast
        if lo.min() < 0 or hi.max() > 1:
            raise ValueError("texture mean +- contrast leaves [0, 1]")

    def _assemble(self, x, y, g, weights):
        """mean + Re sum_k weights[t, k, c] exp(i 2 pi (g_x x + g_y y)) -> (nt, h, w, C)."""
        nt = weights.shape[0]
        two_pi_i = 2j * np.pi
        c = self.channels
        h, w = len(y), len(x)
        if g.shape[0] == 1 or np.ptp(g, axis=0).max() == 0:
            u = np.exp(two_pi_i * y[:, None] * g[0, None, :, 1])  # (h, K)
            v = np.exp(two_pi_i * g[0, :, 0, None] * x[None, :])  # (K, w)
            m = weights[:, :, :, None] * v[None, :, None, :]  # (nt, K, C, w)
            m = m.transpose(1, 0, 2, 3).reshape(g.shape[1], -1)
            out = _matmul_real(u, m).reshape(h, nt, c, w).transpose(1, 0, 3, 2)
        else:
            out = np.empty((nt, h, c, w))
            for i in range(nt):
                u = np.exp(two_pi_i * y[:, None] * g[i, None, :, 1])  # (h, K)
                v = np.exp(two_pi_i * g[i, :, 0, None] * x[None, :])  # (K, w)
                out[i] = _matmul_real(u, (weights[i, :, :, None] * v[:, None, :]).reshape(g.shape[1], -1)).reshape(h, c, w)
            out = out.transpose(0, 1, 3, 2)
        return out + self.mean

    def grid(self, x, y, tx, ty, th, sigma: float) -> np.ndarray:
        """The texture moved by poses (tx, ty, th) and seen through the PSF, on a pixel grid.

        Parameters
        ----------
        x : ndarray, shape (w,)
            Column centres (c + 0.5) in pixels.
        y : ndarray, shape (h,)
            Row centres (r + 0.5) in pixels.
        tx, ty, th : ndarray, shape (nt,)
            Pose per time: image point = R(th) u + (tx, ty); th in radians.
        sigma : float
            PSF standard deviation in pixels.

        Returns
        -------
        ndarray of shape (nt, h, w, C)
        """
        tx, ty, th = (np.atleast_1d(np.asarray(a, float)) for a in (tx, ty, th))
        g = _rot(self.freqs, th)  # (nt, K, 2)
        phase = np.exp(-2j * np.pi * (g[..., 0] * tx[:, None] + g[..., 1] * ty[:, None]))
        weights = self.coef[None] * (psf_gain(self.freqs, sigma) * 1.0)[None, :, None] * phase[:, :, None]
        return self._assemble(np.asarray(x, float), np.asarray(y, float), g, weights)

    def grid_average_linear(self, x, y, p_mid, velocity, duration: float, th: float, sigma: float) -> np.ndarray:
        """Exact time average under translation at constant velocity: (h, w, C).

        The pose moves as (tx, ty) = p_mid + velocity (t - t_mid) with angle ``th``
        fixed, over a window of ``duration`` seconds centred on t_mid.
        """
        g = _rot(self.freqs, np.array([float(th)]))
        gv = g[0] @ np.asarray(velocity, float) * duration  # cycles swept per component
        phase = np.exp(-2j * np.pi * (g[0] @ np.asarray(p_mid, float)))
        weights = self.coef * (psf_gain(self.freqs, sigma) * np.sinc(gv) * phase)[:, None]
        return self._assemble(np.asarray(x, float), np.asarray(y, float), g, weights[None])[0]

    def at(self, u, v, sigma: float = 0.0) -> np.ndarray:
        """Direct evaluation at object coordinates (any shape): (..., C). A slow reference."""
        u = np.asarray(u, float)[..., None]
        v = np.asarray(v, float)[..., None]
        ph = np.exp(2j * np.pi * (u * self.freqs[:, 0] + v * self.freqs[:, 1]))  # (..., K)
        w = self.coef * psf_gain(self.freqs, sigma)[:, None]
        return (ph @ w).real + self.mean


class FlatTexture:
    """A constant colour with the :class:`SinTexture` interface."""

    def __init__(self, value):
        self.mean = np.atleast_1d(np.asarray(value, float)).copy()
        self.channels = self.mean.size

    def grid(self, x, y, tx, ty, th, sigma: float) -> np.ndarray:
        nt = np.atleast_1d(tx).size
        return np.broadcast_to(self.mean, (nt, len(y), len(x), self.channels))

    def grid_average_linear(self, x, y, p_mid, velocity, duration, th, sigma) -> np.ndarray:
        return np.broadcast_to(self.mean, (len(y), len(x), self.channels))

    def at(self, u, v, sigma: float = 0.0) -> np.ndarray:
        return np.broadcast_to(self.mean, np.shape(u) + (self.channels,))
