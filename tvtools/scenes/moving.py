"""Translating scenes: ``square``, ``translate``, ``fence``, ``static-mover``.

Speeds of the first three are in pixels per *time unit* (parameter
``unit``, default 1/30 s), as in the alternate-exposure flow paper (001),
whose scenes state motion per time unit; a driver running at 30 frames/s
then sees exactly the paper's per-frame motion.
"""

from __future__ import annotations

import numpy as np

from .layered import LAYER_PARAMS, Layer, LayeredScene, with_defaults
from .motion import Linear, Path, Static
from .params import Param, register
from .shapes import Bars, Disc, Rect, RoundRect, margin

UNIT = Param("unit", "duration", 1 / 30, "the time unit of the speeds, seconds (e.g. 1/30, 40ms)", minimum=1e-9)


def _wrap(lo_pad, size, hi_pad):
    return (-lo_pad, size + hi_pad)


@register
class Square(LayeredScene):
    """001's ``square``: a textured square moving right over a textured background moving down.

    Default 320 x 225 (W x H); the square (``side`` px) moves ``fg_speed``
    px per time unit horizontally (centred at t = 0, wrapping around out of
    view), the background ``bg_speed`` px per unit vertically. Edge pixels
    mix several background and foreground points in a long exposure.
    """

    name = "square"
    summary = "001's square: textured square moving +10 px/unit right over a background moving +15 px/unit down"
    PARAMS = with_defaults(LAYER_PARAMS, width=320, height=225) + (
        UNIT,
        Param("fg_speed", "float", 10.0, "square's horizontal speed, px per time unit"),
        Param("bg_speed", "float", 15.0, "background's vertical speed, px per time unit"),
        Param("side", "float", 80.0, "side of the square in pixels", minimum=2.0),
    )

    def _build(self):
        p = self.params
        u = p["unit"]
        a = p["side"] / 2
        pad = a + margin(self.sigma) + 1
        self.layers = [
            Layer(self.texture(0, (0.45, 0.5, 0.4), 0.4), Linear(0, 0, 0, p["bg_speed"] / u)),
            Layer(self.texture(1, (0.6, 0.45, 0.5), 0.35), Linear(self.width / 2, self.height / 2, p["fg_speed"] / u, 0,
                  wrap_x=_wrap(pad, self.width, pad)), Rect(a, a)),
        ]


@register
class Translate(LayeredScene):
    """A textured rounded rectangle moving ``speed`` px per time unit over a static textured background.

    Large motion with occlusion and disocclusion (like 001's ``Ben``); the
    object wraps around out of view.
    """

    name = "translate"
    summary = "textured object moving ~30 px/unit over a static textured background (large motion, occlusion)"
    PARAMS = LAYER_PARAMS + (
        UNIT,
        Param("speed", "float", 30.0, "object's speed, px per time unit"),
        Param("direction", "float", 0.0, "direction of motion in degrees (0 right, 90 down)"),
        Param("object_width", "float", 120.0, "object width in pixels", minimum=2.0),
        Param("object_height", "float", 90.0, "object height in pixels", minimum=2.0),
    )

    def _build(self):
        p = self.params
        a, b = p["object_width"] / 2, p["object_height"] / 2
        shape = RoundRect(a, b, 0.2 * min(a, b))
        pad = shape.radius + margin(self.sigma) + 1
        ang = np.deg2rad(p["direction"])
        v = p["speed"] / p["unit"]
        self.layers = [
            Layer(self.texture(0, (0.4, 0.45, 0.5), 0.4), Static()),
            Layer(self.texture(1, (0.65, 0.5, 0.35), 0.3),
                  Linear(self.width / 2, self.height / 2, v * np.cos(ang), v * np.sin(ang),
                         wrap_x=_wrap(pad, self.width, pad), wrap_y=_wrap(pad, self.height, pad)), shape),
        ]


@register
class Fence(LayeredScene):
    """Thin textured vertical bars moving ``shift`` bar widths per time unit over a static background.

    With the default shift of one bar width per unit, 001's ``fence``: motion
    as large as the moving object's width.
    """

    name = "fence"
    summary = "thin textured bars moving their own width per time unit over a static background"
    PARAMS = LAYER_PARAMS + (
        UNIT,
        Param("bar_width", "float", 8.0, "bar width in pixels", minimum=1.0),
        Param("spacing", "float", 32.0, "bar period in pixels (> bar_width + 12 psf)", minimum=2.0),
        Param("shift", "float", 1.0, "motion in bar widths per time unit"),
    )

    def _build(self):
        p = self.params
        if p["spacing"] < p["bar_width"] + 12 * self.sigma:
            raise ValueError("fence: spacing must exceed bar_width + 12 psf (bars would touch)")
        v = p["shift"] * p["bar_width"] / p["unit"]
        self.layers = [
            Layer(self.texture(0, (0.35, 0.45, 0.35), 0.3), Static()),
            Layer(self.texture(1, (0.75, 0.6, 0.45), 0.2, fmin=0.02, fmax=0.25), Linear(p["spacing"] / 2, 0, v, 0),
                  Bars(p["spacing"], p["bar_width"] / 2)),
        ]


@register
class StaticMover(LayeredScene):
    """A static textured scene with one small disc circling at constant speed.

    For measuring "skip what the scene doesn't need": almost every pixel is
    static (and its exposure is closed-form); only the disc's path changes.
    """

    name = "static-mover"
    summary = "static textured scene with one small moving object"
    PARAMS = LAYER_PARAMS + (
        Param("radius", "float", 6.0, "object radius in pixels", minimum=0.5),
        Param("speed", "float", 100.0, "object speed in px/s"),
        Param("orbit", "float", 0.25, "radius of the circular path as a fraction of min(width, height)", minimum=0.0),
    )

    def _build(self):
        p = self.params
        cx, cy = self.width / 2, self.height / 2
        rho = p["orbit"] * min(self.width, self.height)
        om = p["speed"] / rho if rho > 0 else 0.0
        if rho > 0:
            def pose(t):
                return cx + rho * np.cos(om * t), cy + rho * np.sin(om * t), np.zeros_like(t)

            motion = Path(pose, lambda t0, t1: (abs(p["speed"]), 0.0))
        else:
            motion = Static(cx, cy)
        self.layers = [
            Layer(self.texture(0, (0.45, 0.45, 0.5), 0.4), Static()),
            Layer(self.texture(1, (0.9, 0.6, 0.2), 0.08), motion, Disc(p["radius"])),
        ]


__all__ = ["Fence", "Square", "StaticMover", "Translate", "Rect"]
