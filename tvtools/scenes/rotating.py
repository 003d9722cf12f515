"""Rotating scenes: ``star`` (000 Sec. 3.3), ``fan`` (000 Sec. 4.3), ``windmill`` (001)."""

from __future__ import annotations

import numpy as np

from .layered import LAYER_PARAMS, Layer, LayeredScene
from .motion import Spin, Static
from .moving import UNIT
from .params import Param, register
from .shapes import Disc, Polygon, Radial, Rect, Shifted, Star, Union

TWO_PI = 2.0 * np.pi


@register
class SpinningStar(LayeredScene):
    """000's synthetic test: a flat five-pointed star spinning about the frame centre on a flat background.

    Sharp, high-contrast edges moving at a speed that grows with the radius:
    the temporal intensity profile of a pixel is a train of pulses whose
    shape shows the effect of a temporal pre-filter.
    """

    name = "star"
    summary = "000's spinning five-pointed star (flat colours, edge speed grows with radius)"
    PARAMS = LAYER_PARAMS + (
        Param("rps", "float", 1.0, "revolutions per second (sign: direction)"),
        Param("points", "int", 5, "number of tips", minimum=2, maximum=64),
        Param("extent", "float", 0.42, "tip radius as a fraction of min(width, height)", minimum=0.01),
        Param("inner", "float", 0.45, "notch radius as a fraction of the tip radius", minimum=0.05, maximum=0.99),
    )

    def _build(self):
        p = self.params
        outer = p["extent"] * min(self.width, self.height)
        w = TWO_PI * p["rps"]
        self.layers = [
            Layer(self.flat((0.08, 0.12, 0.3)), Static()),
            Layer(self.flat((0.95, 0.85, 0.25)),
                  Spin.uniform(self.width / 2, self.height / 2, w), Star(p["points"], outer, outer * p["inner"])),
        ]


class _Profile:
    """Raised-cosine speed profile: rest, spin up, hold, spin down, repeating.

    omega(t) rises from 0 to omega_max as (1 - cos(pi s / up)) / 2 during the
    spin-up, holds, and falls back symmetrically; theta(t) is its exact integral.
    """

    def __init__(self, omega, rest, up, hold, down):
        self.w, self.rest, self.up, self.hold, self.down = omega, rest, up, hold, down
        self.period = rest + up + hold + down
        self.turn = omega * (up / 2 + hold + down / 2)  # angle per cycle

    def omega(self, t):
        t = np.asarray(t, float)
        s = np.mod(t, self.period) if self.period > 0 else t
        w, r, u, h, d = self.w, self.rest, self.up, self.hold, self.down
        out = np.zeros_like(s)
        a = s - r
        if u > 0:
            out = np.where((a >= 0) & (a < u), w * (1 - np.cos(np.pi * a / u)) / 2, out)
        out = np.where((a >= u) & (a < u + h), w, out)
        b = a - u - h
        if d > 0:
            out = np.where((b >= 0) & (b < d), w * (1 + np.cos(np.pi * b / d)) / 2, out)
        return out

    def angle(self, t):
        t = np.asarray(t, float)
        if self.period <= 0:
            return np.zeros_like(t)
        k = np.floor(t / self.period)
        s = t - k * self.period
        w, r, u, h, d = self.w, self.rest, self.up, self.hold, self.down
        a = np.clip(s - r, 0.0, u)
        th = w / 2 * (a - (u / np.pi) * np.sin(np.pi * a / u)) if u > 0 else 0.0 * a
        th = th + w * np.clip(s - r - u, 0.0, h)
        b = np.clip(s - r - u - h, 0.0, d)
        if d > 0:
            th = th + w / 2 * (b + (d / np.pi) * np.sin(np.pi * b / d))
        # whole cycles only matter modulo 2 pi; reducing keeps theta small on long streams
        return np.mod(k * self.turn, TWO_PI) + th

    def phase_times(self, t0, t1):
        """Phase boundaries (rest / up / hold / down / next cycle) strictly inside (t0, t1), sorted."""
        if self.period <= 0:
            return []
        marks = np.cumsum([0.0, self.rest, self.up, self.hold, self.down])[:-1]
        out = []
        for k in range(int(np.floor(t0 / self.period)), int(np.floor(t1 / self.period)) + 1):
            out += [k * self.period + m for m in marks if t0 < k * self.period + m < t1]
        return sorted(set(out))

    def smoothness(self, t0, t1):
        """(Omega, q, breaks) of :class:`~tvtools.scenes.motion.Spin`: theta^(j) = omega^(j-1) is bounded by
        (w/2) (pi/ramp)^(j-1) on a raised-cosine ramp and vanishes elsewhere; breaks at the phase boundaries."""
        om = float(self.omega_max(t0, t1))
        q = 0.0
        if self.period > 0:
            for a, length in ((self.rest, self.up), (self.rest + self.up + self.hold, self.down)):
                if length <= 0:
                    continue
                for k in range(int(np.floor(t0 / self.period)) - 1, int(np.floor(t1 / self.period)) + 2):
                    s = k * self.period + a
                    if s < t1 and s + length > t0:  # the window touches this ramp
                        q = max(q, np.pi / length)
                        om = max(om, abs(self.w) / 2)
        return om, q, self.phase_times(t0, t1)

    def omega_max(self, t0, t1):
        """Largest |omega| over [t0, t1]: at an end point, or the peak if a hold (or peak instant) lies inside."""
        if self.period <= 0 or t1 - t0 >= self.period:
            return abs(self.w)
        peak = self.rest + self.up  # start of the hold in each cycle
        k = np.ceil((t0 - peak - self.hold) / self.period)
        if k * self.period + peak <= t1:
            return abs(self.w)
        return float(np.abs(self.omega(np.array([t0, t1]))).max())


@register
class Fan(LayeredScene):
    """000's rotating fan: textured blades that spin up, hold, spin down and rest, in a loop.

    With ``blades`` blades at ``rps`` revolutions per second the pattern repeats
    ``blades * rps`` times per second; at the default peak (3 blades, 20 rev/s)
    that is 60 Hz, so a 60 frames/s camera sees the fan frozen and slower rates
    run backwards: the whole wagon-wheel range is crossed on every spin-up.
    """

    name = "fan"
    summary = "000's fan: blades spinning up / holding / down, crossing the wagon-wheel range"
    PARAMS = LAYER_PARAMS + (
        Param("rps", "float", 20.0, "peak revolutions per second"),
        Param("blades", "int", 3, "number of blades", minimum=1, maximum=16),
        Param("rest", "duration", 0.25, "standstill at the start of each cycle, s", minimum=0.0),
        Param("up", "duration", 1.0, "spin-up time, s", minimum=0.0),
        Param("hold", "duration", 1.0, "time at peak speed, s", minimum=0.0),
        Param("down", "duration", 1.0, "spin-down time, s", minimum=0.0),
        Param("extent", "float", 0.45, "blade tip radius as a fraction of min(width, height)", minimum=0.01),
    )

    def _build(self):
        p = self.params
        R = p["extent"] * min(self.width, self.height)
        n = p["blades"]
        half = min(0.22, 0.8 * np.tan(np.pi / n)) if n > 1 else 0.22
        blade = Polygon(np.array([(0.12, -0.06), (0.85, -half), (1.0, -0.4 * half), (0.97, 0.35 * half),
                                  (0.8, 0.75 * half), (0.12, 0.06)]) * R)
        prof = _Profile(TWO_PI * p["rps"], p["rest"], p["up"], p["hold"], p["down"])
        self.profile = prof
        self.layers = [
            Layer(self.texture(0, (0.55, 0.5, 0.45), 0.3), Static()),
            Layer(self.texture(1, (0.2, 0.25, 0.35), 0.12, fmin=0.02, fmax=0.15),
                  Spin(self.width / 2, self.height / 2, prof.angle, prof.omega_max, prof.smoothness),
                  Union(Radial(n, blade), Disc(0.16 * R))),
        ]

    def omega(self, t):
        """Angular speed in rad/s at times ``t`` (the speed profile)."""
        return self.profile.omega(t)


@register
class Windmill(LayeredScene):
    """001's ``windmill``: textured rectangular blades rotating in the image plane over a static background."""

    name = "windmill"
    summary = "001's windmill: textured blades rotating in-plane over a static textured background"
    PARAMS = LAYER_PARAMS + (
        UNIT,
        Param("rotation", "float", 5.0, "rotation in degrees per time unit (sign: direction)"),
        Param("blades", "int", 4, "number of blades", minimum=1, maximum=16),
        Param("extent", "float", 0.45, "blade tip radius as a fraction of min(width, height)", minimum=0.01),
    )

    def _build(self):
        p = self.params
        R = p["extent"] * min(self.width, self.height)
        w = np.deg2rad(p["rotation"]) / p["unit"]
        hub = 0.12 * R
        length = R - hub
        width = min(0.28 * R, 1.6 * hub * np.tan(np.pi / p["blades"])) if p["blades"] > 1 else 0.28 * R
        blade = Shifted(Rect(length / 2, width / 2), hub + length / 2)
        self.layers = [
            Layer(self.texture(0, (0.5, 0.55, 0.6), 0.35), Static()),
            Layer(self.texture(1, (0.6, 0.45, 0.35), 0.3),
                  Spin.uniform(self.width / 2, self.height / 2, w), Union(Radial(p["blades"], blade), Disc(hub * 1.3))),
        ]


__all__ = ["Fan", "SpinningStar", "Windmill"]
