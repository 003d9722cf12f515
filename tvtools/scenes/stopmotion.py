"""``stopmotion``: rigid textured puppets posed frame by frame over a static set (003)."""

from __future__ import annotations

import numpy as np

from .layered import LAYER_PARAMS, Layer, LayeredScene
from .motion import Path, Static
from .params import Param, register
from .shapes import Disc, Polygon, RoundRect


class _Keyframes:
    """Pseudo-random keyframe poses of one puppet and their interpolation.

    Each pose component at integer frame k is c + sum_j a_j sin(2 pi f_j k + phi_j)
    (any k in O(1), bounded, no drift); the amplitudes are scaled so that the
    RMS change per frame is ``step`` px (translation) and ``turn`` radians.
    """

    def __init__(self, rng, centre, step, turn, fps, cubic):
        self.fps, self.cubic = float(fps), bool(cubic)
        self.c = np.array([centre[0], centre[1], 0.0])
        j = 3
        self.f = rng.uniform(0.01, 0.06, (3, j))
        self.phi = rng.uniform(0, 2 * np.pi, (3, j))
        a = rng.uniform(0.5, 1.0, (3, j))
        inc = (a * np.sqrt(2.0) * np.sin(np.pi * self.f)) ** 2  # mean square change per frame per term
        tr = np.sqrt(inc[:2].sum())
        a[:2] *= step / tr if tr > 0 else 0.0
        rr = np.sqrt(inc[2].sum())
        a[2] *= turn / rr if rr > 0 else 0.0
        self.a = a

    def key(self, k):
        """Poses at integer frames ``k`` (any shape): array k.shape + (3,) of (tx, ty, theta)."""
        k = np.asarray(k, float)[..., None, None]
        return self.c + (self.a * np.sin(2 * np.pi * self.f * k + self.phi)).sum(axis=-1)

    def pose(self, t):
        z = np.asarray(t, float) * self.fps
        k = np.floor(z)
        s = (z - k)[..., None]
        p1, p2 = self.key(k), self.key(k + 1)
        if not self.cubic:
            out = p1 + s * (p2 - p1)
        else:
            m1 = 0.5 * (p2 - self.key(k - 1))
            m2 = 0.5 * (self.key(k + 2) - p1)
            s2, s3 = s * s, s * s * s
            out = (2 * s3 - 3 * s2 + 1) * p1 + (s3 - 2 * s2 + s) * m1 + (-2 * s3 + 3 * s2) * p2 + (s3 - s2) * m2
        return out[..., 0], out[..., 1], out[..., 2]

    def speed(self, t0, t1):
        """Rigorous bounds (px/s, rad/s) over [t0, t1] from the Hermite basis' derivative bounds."""
        k = np.arange(np.floor(t0 * self.fps), np.floor(t1 * self.fps) + 1)
        p0, p1, p2, p3 = (self.key(k + d) for d in (-1, 0, 1, 2))
        if self.cubic:
            # |p'(s)| <= 1.5 |P2 - P1| + |m1| + |m2| per frame
            b = 1.5 * np.abs(p2 - p1) + 0.5 * np.abs(p2 - p0) + 0.5 * np.abs(p3 - p1)
        else:
            b = np.abs(p2 - p1)
        b = b.max(axis=0) * self.fps
        return float(np.hypot(b[0], b[1])), float(b[2])


class _Orbit:
    """Arcs (``motion=arc``): the puppet turns rigidly about a pivot ``radius`` px from its centre.

    The orbit angle at integer frame k is phi0 + w k + sum_j a_j sin(2 pi f_j k + p_j): a mean step
    of ``step`` px along the arc per frame (w = step / radius) with a +-30 % wobble of the speed.
    The pose is (pivot + radius (cos phi, sin phi), phi - phi0): the puppet keeps its side towards the
    pivot, like a pendulum or a propeller blade. ``phi`` is interpolated between frames (Catmull-Rom or
    linearly), so the true loci are circular arcs about the pivot.
    """

    def __init__(self, rng, centre, step, radius, fps, cubic):
        self.fps, self.cubic, self.r = float(fps), bool(cubic), float(radius)
        self.pivot = np.array(centre, float)
        self.phi0 = rng.uniform(0, 2 * np.pi)
        self.w = step / radius if radius > 0 else 0.0
        self.f = rng.uniform(0.01, 0.06, 2)
        self.ph = rng.uniform(0, 2 * np.pi, 2)
        # wobble: d/dk of a sin(2 pi f k) is at most 2 pi f a; keep it at 0.15 w per term
        self.a = 0.15 * self.w / (2 * np.pi * self.f)

    def _phi_key(self, k):
        k = np.asarray(k, float)
        return self.phi0 + self.w * k + (self.a * np.sin(2 * np.pi * self.f * k[..., None] + self.ph)).sum(-1)

    def _to_pose(self, phi):
        return (self.pivot[0] + self.r * np.cos(phi), self.pivot[1] + self.r * np.sin(phi), phi - self.phi0)

    def key(self, k):
        """Poses at integer frames ``k``: array k.shape + (3,) of (tx, ty, theta)."""
        return np.stack(self._to_pose(self._phi_key(k)), axis=-1)

    def pose(self, t):
        z = np.asarray(t, float) * self.fps
        k = np.floor(z)
        s = z - k
        p1, p2 = self._phi_key(k), self._phi_key(k + 1)
        if not self.cubic:
            phi = p1 + s * (p2 - p1)
        else:
            m1 = 0.5 * (p2 - self._phi_key(k - 1))
            m2 = 0.5 * (self._phi_key(k + 2) - p1)
            s2, s3 = s * s, s * s * s
            phi = (2 * s3 - 3 * s2 + 1) * p1 + (s3 - 2 * s2 + s) * m1 + (-2 * s3 + 3 * s2) * p2 + (s3 - s2) * m2
        return self._to_pose(phi)

    def speed(self, t0, t1):
        k = np.arange(np.floor(t0 * self.fps), np.floor(t1 * self.fps) + 1)
        p0, p1, p2, p3 = (self._phi_key(k + d) for d in (-1, 0, 1, 2))
        if self.cubic:
            b = 1.5 * np.abs(p2 - p1) + 0.5 * np.abs(p2 - p0) + 0.5 * np.abs(p3 - p1)
        else:
            b = np.abs(p2 - p1)
        w = float(b.max()) * self.fps
        return self.r * w, w


@register
class StopMotion(LayeredScene):
    """Rigid textured puppets that translate and rotate between frames over a static textured set.

    The animator's poses are keyframes at t_k = k / fps (``poses(k)``,
    ``still(k)`` renders one as a stop-motion camera captures it, with no
    blur). The ground-truth *continuous* motion passes through every pose,
    interpolated per pose component by Catmull-Rom splines (``interp=cubic``,
    C1) or linearly (``interp=linear``); ``motion`` picks translation and
    rotation (``mixed``), ``translate`` or ``rotate`` only, or ``arc``: each
    puppet turns about a pivot (circular loci, the orbit angle interpolated); :meth:`exposure` over any shutter
    interval is then the true motion-blurred frame that tv-smear tries to
    synthesise (``blurred(k, shutter)`` centres the shutter on t_k), and
    :meth:`flow` / :meth:`occlusion` give its motion and occlusion.
    """

    name = "stopmotion"
    summary = "003's stop motion: rigid textured puppets posed per frame over a static set; true motion blur"
    PARAMS = LAYER_PARAMS + (
        Param("fps", "float", 12.0, "animation frame rate: one pose every 1/fps s", minimum=1e-6),
        Param("puppets", "int", 2, "number of puppets (0: the set alone, the clean plate)", minimum=0,
              maximum=8),
        Param("step", "float", 6.0, "RMS translation between frames in pixels", minimum=0.0),
        Param("turn", "float", 8.0, "RMS rotation between frames in degrees", minimum=0.0),
        Param("interp", "choice", "cubic", "motion between poses", choices=("cubic", "linear")),
        Param("motion", "choice", "mixed", "kind of motion: mixed (translate and turn), translate only, "
              "rotate only (in place), arc (turn about a pivot at distance radius)",
              choices=("mixed", "translate", "rotate", "arc")),
        Param("radius", "float", 0.15, "motion=arc: pivot distance as a fraction of min(width, height)",
              minimum=0.0),
    )

    def _build(self):
        p = self.params
        rng = np.random.default_rng(self.seed_for(99))
        n = p["puppets"]
        s = min(self.width, self.height)
        shapes = [
            RoundRect(0.14 * s, 0.09 * s, 0.03 * s),
            Polygon(np.array([(-1, 1), (1, 1), (1, -0.3), (0, -1), (-1, -0.3)]) * 0.1 * s),
            Disc(0.09 * s),
        ]
        means = [(0.8, 0.4, 0.3), (0.3, 0.6, 0.8), (0.7, 0.75, 0.3)]
        self.keys = []
        self.layers = [Layer(self.texture(0, (0.42, 0.45, 0.4), 0.35), Static())]
        for i in range(n):
            centre = (self.width * (i + 1) / (n + 1), self.height * (0.4 + 0.2 * (i % 2)))
            cubic = p["interp"] == "cubic"
            if p["motion"] == "arc":
                kf = _Orbit(rng, centre, p["step"], p["radius"] * s, p["fps"], cubic)
            else:
                step = 0.0 if p["motion"] == "rotate" else p["step"]
                turn = 0.0 if p["motion"] == "translate" else np.deg2rad(p["turn"])
                kf = _Keyframes(rng, centre, step, turn, p["fps"], cubic)
            self.keys.append(kf)
            self.layers.append(Layer(self.texture(i + 1, means[i % 3], 0.18), Path(kf.pose, kf.speed),
                                     shapes[i % 3]))

    def keyframe_time(self, k) -> float:
        """Time in seconds of animation frame ``k``."""
        return float(k) / self.params["fps"]

    def poses(self, k) -> np.ndarray:
        """Puppet poses at animation frame ``k``: array (puppets, 3) of (tx px, ty px, theta rad).

        A puppet point u (object coordinates) is at R(theta) u + (tx, ty) in the image.
        """
        if not self.keys:
            return np.zeros((0, 3))
        return np.stack([kf.key(np.float64(k)) for kf in self.keys])

    def still(self, k, *, roi=None) -> np.ndarray:
        """Frame ``k`` as the stop-motion camera takes it: the posed scene, no motion blur."""
        return self.render(self.keyframe_time(k), roi=roi)

    def blurred(self, k, shutter: float, **kw):
        """The true motion-blurred frame ``k``: the exposure over [t_k - shutter / 2, t_k + shutter / 2].

        Keyword arguments go to :meth:`exposure` (``tol``, ``info``, ``roi``...).
        """
        t = self.keyframe_time(k)
        return self.exposure(t - shutter / 2, t + shutter / 2, **kw)


__all__ = ["StopMotion"]
