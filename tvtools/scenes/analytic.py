"""Scenes whose exposures are closed forms: ``grating`` and ``flicker``."""

from __future__ import annotations

import numpy as np

from .base import COMMON, Scene
from .params import Param, register
from .texture import SinTexture


@register
class Grating(Scene):
    """Vertical sinusoidal bars moving horizontally (the issue's closed-form scene).

    ``I(x, y, t) = mean + amplitude * sin(2 pi (x - v t) / wavelength)``, point-sampled
    at pixel centres x = column + 0.5 (no PSF: the signal is band-limited).
    Exposure (time average over [t0, t1], T = t1 - t0, t_m = (t0 + t1) / 2):

        mean + amplitude * sin(2 pi (x - v t_m) / wavelength) * sinc(v T / wavelength)

    with numpy's normalised sinc(z) = sin(pi z) / (pi z); exact (float64 rounding).
    Flow is (v (t1 - t0), 0) everywhere and nothing is ever occluded.
    """

    name = "grating"
    summary = "vertical sinusoidal bars, I = 0.5 + 0.4 sin(2 pi (x - v t) / 16), v = 100 px/s; closed forms"
    PARAMS = COMMON + (
        Param("wavelength", "float", 16.0, "period of the bars in pixels", minimum=1e-6),
        Param("speed", "float", 100.0, "velocity v in px/s (positive: to the right)"),
        Param("mean", "float", 0.5, "mean intensity", minimum=0.0, maximum=1.0),
        Param("amplitude", "float", 0.4, "amplitude (mean +- amplitude must stay in [0, 1])", minimum=0.0),
    )

    def _setup(self):
        p = self.params
        if p["mean"] - p["amplitude"] < 0 or p["mean"] + p["amplitude"] > 1:
            raise ValueError("grating: mean +- amplitude leaves [0, 1]")
        self.k = 2.0 * np.pi / p["wavelength"]

    def _columns(self, region):
        return np.arange(region[2], region[3]) + 0.5

    def _render_block(self, ts, region):
        p = self.params
        x = self._columns(region)
        row = p["mean"] + p["amplitude"] * np.sin(self.k * (x[None, :] - p["speed"] * np.asarray(ts)[:, None]))
        return np.broadcast_to(row[:, None, :, None], (len(ts), region[1] - region[0], x.size, 1)).copy()

    def _exposure_exact(self, t0, t1, region):
        p = self.params
        x = self._columns(region)
        tm = 0.5 * (t0 + t1)
        v = p["speed"]
        row = p["mean"] + p["amplitude"] * np.sin(self.k * (x - v * tm)) * np.sinc(v * (t1 - t0) / p["wavelength"])
        return np.broadcast_to(row[None, :, None], (region[1] - region[0], x.size, 1)).copy()

    def speed_bound(self, t0, t1):
        return abs(self.params["speed"])

    def _track(self, t0, region):
        ids, (x, y) = super()._track(t0, region)
        return ids, (x, y, np.full(x.shape, float(t0)))

    def _move(self, anchor, ts):
        # the bars move rigidly: a point seen at x at t0 is at x + v (t - t0)
        x, y, t0 = anchor
        shape = np.broadcast_shapes(np.shape(ts), x.shape)
        xs = x + self.params["speed"] * (np.asarray(ts, float) - t0)
        return np.broadcast_to(xs, shape), np.broadcast_to(y, shape)


def _avg_abs_sin(t0, t1, f):
    """Mean of |sin(pi f t)| over [t0, t1] (t1 > t0, f > 0), exact."""

    def prim(t):
        th = np.pi * f * t
        k = np.floor(th / np.pi)
        return 2.0 * k + 1.0 - np.cos(th - k * np.pi)

    return (prim(t1) - prim(t0)) / (np.pi * f * (t1 - t0))


def _avg_square(t0, t1, f, duty):
    """Mean of the indicator frac(f t) < duty over [t0, t1], exact."""

    def prim(t):
        z = f * t
        k = np.floor(z)
        return k * duty + np.minimum(z - k, duty)

    return (prim(t1) - prim(t0)) / (f * (t1 - t0))


@register
class Flicker(Scene):
    """A static textured scene under flickering light: temporal change without motion.

    ``I(x, t) = T(x) * L(t)`` with T a static band-limited texture and the
    illumination ``L(t) = 1 - depth + depth * w(t)``, where w in [0, 1] is

    * ``sine``: (1 + cos(2 pi f t)) / 2,
    * ``mains``: |sin(pi f t)| (a lamp on rectified AC: f is the flicker rate, twice the mains frequency),
    * ``square``: 1 while frac(f t) < duty, else 0.

    Exposures are exact: T(x) times the closed-form mean of L over the window.
    Flow is zero and nothing is occluded.
    """

    name = "flicker"
    summary = "static textured scene under flickering illumination (sine / mains / square); closed forms"
    PARAMS = COMMON + (
        Param("color", "bool", False, "RGB (true) or mono (false) output"),
        Param("psf", "float", 0.5, "std of the Gaussian PSF in pixels", minimum=0.0, maximum=4.0),
        Param("freq", "float", 100.0, "flicker frequency f in Hz", minimum=0.0),
        Param("depth", "float", 0.8, "modulation depth (0: steady light, 1: fully dark at minimum)",
              minimum=0.0, maximum=1.0),
        Param("waveform", "choice", "sine", "shape of the illumination", choices=("sine", "mains", "square")),
        Param("duty", "float", 0.5, "on fraction of the square waveform", minimum=0.0, maximum=1.0),
    )

    def _setup(self):
        p = self.params
        self.channels = 3 if p["color"] else 1
        mean = (0.5, 0.45, 0.4) if self.channels == 3 else 0.45
        self.tex = SinTexture([p["seed"], 0], channels=self.channels, mean=mean, contrast=0.4)
        self._cache = {}

    def _texture(self, region):
        if region not in self._cache:
            r0, r1, c0, c1 = region
            self._cache.clear()
            self._cache[region] = self.tex.grid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5, 0, 0, 0,
                                                self.params["psf"])[0]
        return self._cache[region]

    def illumination(self, t):
        """L(t), elementwise over times in seconds, in [1 - depth, 1]."""
        p = self.params
        t = np.asarray(t, float)
        f = p["freq"]
        if p["waveform"] == "sine":
            w = 0.5 * (1.0 + np.cos(2 * np.pi * f * t))
        elif p["waveform"] == "mains":
            w = np.abs(np.sin(np.pi * f * t))
        else:
            w = (np.mod(f * t, 1.0) < p["duty"]).astype(float)
        return 1.0 - p["depth"] + p["depth"] * w

    def mean_illumination(self, t0, t1):
        """Exact mean of L over [t0, t1] (t1 > t0)."""
        p = self.params
        f = p["freq"]
        if f == 0:
            return float(self.illumination(t0))
        if p["waveform"] == "sine":
            w = 0.5 * (1.0 + np.cos(np.pi * f * (t0 + t1)) * np.sinc(f * (t1 - t0)))
        elif p["waveform"] == "mains":
            w = _avg_abs_sin(t0, t1, f)
        else:
            w = _avg_square(t0, t1, f, p["duty"])
        return float(1.0 - p["depth"] + p["depth"] * w)

    def _render_block(self, ts, region):
        return self._texture(region)[None] * self.illumination(ts)[:, None, None, None]

    def _exposure_exact(self, t0, t1, region):
        return self._texture(region) * self.mean_illumination(t0, t1)


__all__ = ["Flicker", "Grating"]
