"""Rigid motions of scene layers: the pose (tx, ty, theta) as a function of time.

A pose maps an object point u to the image point x = R(theta) u + (tx, ty)
(pixels; theta in radians; with y pointing down a positive theta turns
clockwise on screen). All methods are elementwise over arrays of times of
any shape.
"""

from __future__ import annotations

import numpy as np


class Motion:
    """Base class. ``static`` motions never change."""

    static = False

    def pose(self, t):
        """(tx, ty, theta) at times ``t`` (arrays shaped like ``t``)."""
        raise NotImplementedError

    def pose_from(self, t0: float, t):
        """The pose at ``t`` continued without jumps from ``t0`` (differs from :meth:`pose` only for wraps)."""
        return self.pose(t)

    def speed(self, t0: float, t1: float) -> tuple[float, float]:
        """Bounds over [t0, t1] of the speed of the origin (px/s) and of |dtheta/dt| (rad/s)."""
        raise NotImplementedError

    def velocity(self, t0: float, t1: float):
        """(vx, vy) px/s if the motion is a jump-free constant-velocity translation over [t0, t1], else None."""
        return None


class Static(Motion):
    """A fixed pose."""

    static = True

    def __init__(self, tx: float = 0.0, ty: float = 0.0, th: float = 0.0):
        self.p = (float(tx), float(ty), float(th))

    def pose(self, t):
        t = np.asarray(t, float)
        return tuple(np.full(t.shape, v) for v in self.p)

    def speed(self, t0, t1):
        return 0.0, 0.0

    def velocity(self, t0, t1):
        return (0.0, 0.0)


class Linear(Motion):
    """Translation at constant velocity, optionally wrapping around a period in x and/or y.

    Parameters
    ----------
    x0, y0 : float
        Position at t = 0 (pixels).
    vx, vy : float
        Velocity in px/s.
    th : float
        Fixed angle (radians).
    wrap_x, wrap_y : tuple of float, optional
        (lo, hi): the coordinate is kept in [lo, hi) by jumps of hi - lo (placed
        where the object is out of view, so the jump is never seen).
    """

    def __init__(self, x0, y0, vx, vy, th=0.0, wrap_x=None, wrap_y=None):
        self.x0, self.y0, self.vx, self.vy, self.th = (float(v) for v in (x0, y0, vx, vy, th))
        self.wrap_x, self.wrap_y = wrap_x, wrap_y

    @staticmethod
    def _wrap(p, w):
        if w is None:
            return p
        lo, hi = w
        return lo + np.mod(p - lo, hi - lo)

    @staticmethod
    def _cycle(p, w):
        if w is None:
            return 0
        lo, hi = w
        return np.floor((p - lo) / (hi - lo))

    def pose(self, t):
        t = np.asarray(t, float)
        x = self._wrap(self.x0 + self.vx * t, self.wrap_x)
        y = self._wrap(self.y0 + self.vy * t, self.wrap_y)
        return x, y, np.full(t.shape, self.th)

    def pose_from(self, t0, t):
        t = np.asarray(t, float)
        x0, y0, _ = self.pose(np.float64(t0))
        return x0 + self.vx * (t - t0), y0 + self.vy * (t - t0), np.full(t.shape, self.th)

    def speed(self, t0, t1):
        return float(np.hypot(self.vx, self.vy)), 0.0

    def velocity(self, t0, t1):
        for p0, v, w in ((self.x0, self.vx, self.wrap_x), (self.y0, self.vy, self.wrap_y)):
            if self._cycle(p0 + v * t0, w) != self._cycle(p0 + v * t1, w):
                return None
        return (self.vx, self.vy)


class Spin(Motion):
    """Rotation about a fixed centre: pose (cx, cy, angle(t)).

    Parameters
    ----------
    cx, cy : float
        Centre in pixels (the object's origin).
    angle : callable
        theta(t) in radians, elementwise.
    omega_max : callable
        omega_max(t0, t1): bound of |dtheta/dt| over [t0, t1] in rad/s.
    smoothness : callable, optional
        smoothness(t0, t1) -> (Omega, q, breaks): theta is monotone over [t0, t1] and analytic between
        the times ``breaks`` (inside the window), with |theta'| <= Omega and |theta^(j)| <= Omega q^(j-1)
        (j >= 2) there. Enables the fast exposure path (:mod:`tvtools.scenes.rigid`); None if unknown.
    """

    def __init__(self, cx, cy, angle, omega_max, smoothness=None):
        self.cx, self.cy = float(cx), float(cy)
        self.angle, self.omega_max = angle, omega_max
        self.smoothness = smoothness

    @classmethod
    def uniform(cls, cx, cy, omega):
        """Constant angular speed ``omega`` (rad/s): theta = omega t."""
        w = float(omega)
        return cls(cx, cy, lambda t: w * np.asarray(t, float), lambda t0, t1: abs(w),
                   lambda t0, t1: (abs(w), 0.0, []))

    def pose(self, t):
        t = np.asarray(t, float)
        return np.full(t.shape, self.cx), np.full(t.shape, self.cy), self.angle(t)

    def speed(self, t0, t1):
        return 0.0, float(self.omega_max(t0, t1))


class Path(Motion):
    """Any smooth motion given by functions.

    Parameters
    ----------
    pose : callable
        pose(t) -> (tx, ty, theta), elementwise.
    speed : callable
        speed(t0, t1) -> (bound of the origin's speed in px/s, bound of |dtheta/dt| in rad/s).
    """

    def __init__(self, pose, speed):
        self._pose, self._speed = pose, speed

    def pose(self, t):
        return self._pose(np.asarray(t, float))

    def speed(self, t0, t1):
        return self._speed(t0, t1)
