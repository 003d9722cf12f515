"""Scenes made of rigid textured layers composited back to front.

Layer 0 is a plane (no outline) that is static or translates at constant
velocity; every later layer is a shape (:mod:`tvtools.scenes.shapes`) with a
texture (:mod:`tvtools.scenes.texture`) moved by a rigid motion
(:mod:`tvtools.scenes.motion`). A pixel's value at time t is

    I = I_behind + c (T - I_behind), layer by layer,

with c the layer's coverage of the pixel (Gaussian PSF, exact for
rectangles and polygons) and T its texture seen through the same PSF. At a boundary
pixel this blends the two PSF-weighted surface averages, which is exact for
flat textures and a close approximation for textured ones.

Exposures: the plane's time average is exact (sinc per texture component)
and, composited with the static layers, is the answer wherever no moving
layer can reach during the window; where a translating (or flat) layer
covers a pixel for the whole window, that layer's exact average is. Only the
remaining pixels, near moving outlines, are integrated by adaptive Romberg
(see :meth:`LayeredScene._exposure_plan`), or, when the only moving layer is a
rigid one on top (spinning, or bars translating), by the faster rigid-layer
path of :mod:`tvtools.scenes.rigid`.

Ground truth: the surface seen at a pixel is the topmost layer whose
outline contains the pixel centre; its points follow the layer's rigid
motion (flow) and are hidden when a layer above contains them (occlusion).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .base import COMMON, Scene
from .motion import Linear, Motion, Static
from .params import Param
from .shapes import Shape, margin
from .texture import FlatTexture, SinTexture


def with_defaults(params, **defaults):
    """``params`` with some defaults replaced (e.g. a scene's own frame size)."""
    return tuple(dataclasses.replace(p, default=defaults[p.name]) if p.name in defaults else p for p in params)


LAYER_PARAMS = COMMON + (
    Param("color", "bool", False, "RGB (true) or mono (false) output"),
    Param("psf", "float", 0.5, "pixel response: std of the isotropic Gaussian PSF in pixels", minimum=0.2, maximum=4.0),
)

#: Block size (pixels) of the coverage culling in :meth:`LayeredScene._coverage`.
BLOCK = 8
#: Coverage is exactly 0 / 1 (or below 1e-17 off it) beyond this many PSF sigma from an outline.
REACH = 8.5

#: Coverage strictly between these marks a pixel as mixed (see :meth:`LayeredScene.mixed`).
MIXED_EPS = 1e-3


class Layer:
    """A textured rigid layer.

    Parameters
    ----------
    texture : SinTexture or FlatTexture
        Texture in object coordinates.
    motion : Motion
        Its pose over time.
    shape : Shape, optional
        Outline in object coordinates; None for the full plane (layer 0 only).
    """

    def __init__(self, texture, motion: Motion, shape: Shape | None = None):
        self.texture, self.motion, self.shape = texture, motion, shape

    @property
    def radius(self) -> float:
        return np.inf if self.shape is None else self.shape.radius


class LayeredScene(Scene):
    """Base of the rigid-layer scenes; subclasses build ``self.layers`` in :meth:`_build`."""

    PARAMS = LAYER_PARAMS
    layers: list[Layer]

    def _setup(self):
        self.channels = 3 if self.params.get("color") else 1
        self.sigma = float(self.params.get("psf", 0.5))
        self._cache: dict = {}
        self.layers = []
        self._build()
        if not self.layers or self.layers[0].shape is not None:
            raise ValueError("layer 0 must be a full plane")

    def _build(self):
        raise NotImplementedError

    def seed_for(self, *parts) -> list[int]:
        """A sub-seed for one texture or random choice, derived from the scene seed."""
        return [int(self.params.get("seed", 0)), *(int(p) for p in parts)]

    def texture(self, index: int, mean, contrast: float, **kw) -> SinTexture:
        """The scene's texture number ``index``: RGB means ``mean`` (mono: their average)."""
        m = np.atleast_1d(np.asarray(mean, float))
        if self.channels == 1:
            m = m.mean(keepdims=True)
        else:
            m = np.broadcast_to(m, (3,))
        return SinTexture(self.seed_for(index), channels=self.channels, mean=m, contrast=contrast, **kw)

    def flat(self, value) -> FlatTexture:
        """A flat colour (RGB triple; mono: its average)."""
        v = np.atleast_1d(np.asarray(value, float))
        return FlatTexture(v.mean(keepdims=True) if self.channels == 1 else np.broadcast_to(v, (3,)))

    # -- rendering -----------------------------------------------------------

    def _sub(self, layer, tx, ty, region):
        """Rows/columns of ``region`` a layer at poses (tx, ty) can touch, or None."""
        r0, r1, c0, c1 = region
        rad = layer.radius
        if not math.isfinite(rad):
            return (r0, r1, c0, c1)
        pad = rad + margin(self.sigma)
        a0 = max(r0, int(math.floor(np.min(ty) - pad)))
        a1 = min(r1, int(math.ceil(np.max(ty) + pad)))
        b0 = max(c0, int(math.floor(np.min(tx) - pad)))
        b1 = min(c1, int(math.ceil(np.max(tx) + pad)))
        if a0 >= a1 or b0 >= b1:
            return None
        return (a0, a1, b0, b1)

    def _coverage(self, shape, u, v):
        """Coverage of ``shape`` at object coordinates u, v of shape (nt, h, w).

        Blocks of BLOCK x BLOCK pixels whose centre is farther from the outline than
        the block's radius plus the coverage's reach are exactly 0 or 1 (the signed
        distance is 1-Lipschitz); only the others are evaluated pixel by pixel.
        """
        nt, h, w = u.shape
        b = BLOCK
        if h * w < 4 * b * b:
            return shape.coverage(u, v, self.sigma)
        rc = np.minimum(np.arange(0, h, b) + b // 2, h - 1)
        cc = np.minimum(np.arange(0, w, b) + b // 2, w - 1)
        sd = shape.sdf(u[:, rc][:, :, cc], v[:, rc][:, :, cc])
        reach = b * np.sqrt(2.0) + REACH * self.sigma
        inside = sd < -reach
        todo = ~inside & (sd <= reach)
        cov = np.repeat(np.repeat(inside.astype(float), b, axis=1), b, axis=2)[:, :h, :w]
        mask = np.repeat(np.repeat(todo, b, axis=1), b, axis=2)[:, :h, :w]
        if mask.any():
            cov[mask] = shape.coverage(u[mask], v[mask], self.sigma)
        return cov

    def _layer_values(self, li, layer, ts, sub):
        """(coverage (nt, h, w) or None, texture (nt, h, w, C)) of a layer on ``sub``; static ones cached."""
        key = (li, sub)
        if layer.motion.static and key in self._cache:
            return self._cache[key]
        a0, a1, b0, b1 = sub
        x = np.arange(b0, b1) + 0.5
        y = np.arange(a0, a1) + 0.5
        tsel = ts[:1] if layer.motion.static else ts
        tx, ty, th = layer.motion.pose(tsel)
        tex = layer.texture.grid(x, y, tx, ty, th, self.sigma)
        cov = None
        if layer.shape is not None:
            dx = x[None, None, :] - tx[:, None, None]
            dy = y[None, :, None] - ty[:, None, None]
            c, s = np.cos(th)[:, None, None], np.sin(th)[:, None, None]
            cov = self._coverage(layer.shape, c * dx + s * dy, c * dy - s * dx)
        if layer.motion.static:
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = (cov, tex)
        return cov, tex

    def _render_block(self, ts, region):
        ts = np.asarray(ts, float)
        nt = len(ts)
        r0, r1, c0, c1 = region
        out = None
        for li, layer in enumerate(self.layers):
            if layer.shape is None:
                _, tex = self._layer_values(li, layer, ts, region)
                out = np.array(np.broadcast_to(tex, (nt, r1 - r0, c1 - c0, self.channels)))
                continue
            tx, ty, _ = layer.motion.pose(ts[:1] if layer.motion.static else ts)
            sub = self._sub(layer, tx, ty, region)
            if sub is None:
                continue
            cov, tex = self._layer_values(li, layer, ts, sub)
            a0, a1, b0, b1 = sub
            view = out[:, a0 - r0 : a1 - r0, b0 - c0 : b1 - c0]
            view += cov[..., None] * (tex - view)
        return out

    # -- exposures -----------------------------------------------------------

    def speed_bound(self, t0, t1):
        best = 0.0
        for layer in self.layers:
            v, w = layer.motion.speed(t0, t1)
            rad = layer.radius
            best = max(best, v + (w * rad if w and math.isfinite(rad) else 0.0))
        return best

    def _exposure_plan(self, t0, t1, region):
        """Exact averages wherever one surface is seen for the whole window.

        The signed distance d to a layer's outline at mid-window bounds the
        whole window: no point of the layer moves farther than its sweep
        s = (speed bound) (t1 - t0) / 2 from its mid-window position, so the
        layer cannot touch pixels with d > REACH sigma + s and covers pixels
        with d < -(REACH sigma + s) completely. A pixel no moving layer can touch
        gets the background's exact average (composited with the static layers);
        a pixel completely covered by the topmost layer touching it gets that
        layer's exact texture average when the layer translates at constant
        velocity (or is flat). All other pixels are left to the quadrature.
        """
        bg = self.layers[0]
        vel = bg.motion.velocity(t0, t1)
        if vel is None:
            return None, None
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        x = np.arange(c0, c1) + 0.5
        y = np.arange(r0, r1) + 0.5
        dur = t1 - t0
        tm = np.array([0.5 * (t0 + t1)])
        tx, ty, th = bg.motion.pose_from(t0, tm)
        base = np.array(bg.texture.grid_average_linear(x, y, (tx[0], ty[0]), vel, dur, th[0], self.sigma))
        top = np.zeros((h, w), int)  # topmost moving layer that may touch each pixel (0: none)
        full = np.zeros((h, w), bool)  # ... and whether it covers the pixel for the whole window
        reach = REACH * self.sigma
        first_moving = None
        unsure = np.zeros((h, w), bool)
        ts = np.linspace(t0, t1, 65)
        for li, layer in enumerate(self.layers[1:], start=1):
            if layer.motion.static:
                sub = self._sub(layer, *layer.motion.pose(ts[:1])[:2], region)
                if sub is None:
                    continue
                cov, tex = self._layer_values(li, layer, ts, sub)
                a0, a1, b0, b1 = sub
                view = base[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0]
                view += cov[0][..., None] * (tex[0] - view)
                if first_moving is not None:  # a static layer over a moving one: leave its outline numerical
                    unsure[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] |= cov[0] > 0
                continue
            first_moving = li if first_moving is None else first_moving
            v, om = layer.motion.speed(t0, t1)
            rad = layer.radius
            if isinstance(layer.motion, Linear) and layer.motion.velocity(t0, t1) is None:
                # wrapped during the window: everything it sweeps is numerical
                px, py, _ = layer.motion.pose(ts)
                slack = v * dur / 64
                sub = self._sub(layer, np.r_[px - slack, px + slack], np.r_[py - slack, py + slack], region)
                if sub is not None:
                    a0, a1, b0, b1 = sub
                    top[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = li
                    full[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] = False
                continue
            sweep = (v + (om * rad if om and math.isfinite(rad) else 0.0)) * dur / 2
            px, py, pth = layer.motion.pose(tm)
            sub = self._sub(layer, np.r_[px - sweep, px + sweep], np.r_[py - sweep, py + sweep], region)
            if sub is None:
                continue
            a0, a1, b0, b1 = sub
            dx = (np.arange(b0, b1) + 0.5)[None, :] - px[0]
            dy = (np.arange(a0, a1) + 0.5)[:, None] - py[0]
            c, sn = np.cos(pth[0]), np.sin(pth[0])
            d = layer.shape.sdf(c * dx + sn * dy, c * dy - sn * dx)
            touch = d <= reach + sweep
            sl = (slice(a0 - r0, a1 - r0), slice(b0 - c0, b1 - c0))
            top[sl] = np.where(touch, li, top[sl])
            full[sl] = np.where(touch, d <= -(reach + sweep), full[sl])
        known = (top == 0) & ~unsure
        for li in np.unique(top[top > 0]):
            layer = self.layers[li]
            lvel = layer.motion.velocity(t0, t1)
            if lvel is None and not isinstance(layer.texture, FlatTexture):
                continue
            sel = (top == li) & full & ~unsure
            if not sel.any():
                continue
            rr = np.flatnonzero(sel.any(axis=1))
            cc = np.flatnonzero(sel.any(axis=0))
            a0, a1, b0, b1 = rr[0], rr[-1] + 1, cc[0], cc[-1] + 1
            ltx, lty, lth = layer.motion.pose_from(t0, tm)
            avg = layer.texture.grid_average_linear(x[b0:b1], y[a0:a1], (ltx[0], lty[0]), lvel or (0.0, 0.0), dur,
                                                    lth[0], self.sigma)
            part = sel[a0:a1, b0:b1]
            base[a0:a1, b0:b1][part] = avg[part]
            known[a0:a1, b0:b1] |= part
        return base, known

    def _exposure_fast(self, t0, t1, region, tol, base, known):
        """The rigid-layer fast path (:mod:`tvtools.scenes.rigid`) where it applies, else None."""
        rig = getattr(self, "_rigid", None)
        if rig is None:
            from .rigid import RigidExposure

            rig = self._rigid = RigidExposure.build(self) or False
        if rig is False:
            return None
        return rig.exposure(t0, t1, region, tol, base, known)

    # -- ground truth --------------------------------------------------------

    def _inverse(self, layer, t, xs, ys, continued_from=None):
        if continued_from is None:
            tx, ty, th = layer.motion.pose(t)
        else:
            tx, ty, th = layer.motion.pose_from(continued_from, t)
        c, s = np.cos(th), np.sin(th)
        dx, dy = xs - tx, ys - ty
        return c * dx + s * dy, c * dy - s * dx

    def _track(self, t0, region):
        r0, r1, c0, c1 = region
        yy, xx = np.mgrid[r0:r1, c0:c1]
        x = (xx + 0.5).ravel()
        y = (yy + 0.5).ravel()
        t = np.full(x.shape, float(t0))
        ids = np.zeros(x.size, int)
        for li, layer in enumerate(self.layers[1:], start=1):
            u, v = self._inverse(layer, t, x, y)
            ids[layer.shape.inside(u, v)] = li
        us = np.empty_like(x)
        vs = np.empty_like(y)
        for li in np.unique(ids):
            sel = ids == li
            us[sel], vs[sel] = self._inverse(self.layers[li], t[sel], x[sel], y[sel])
        return ids, (ids, us, vs, t)

    def _move(self, anchor, ts):
        ids, us, vs, t0s = anchor
        shape = np.broadcast_shapes(np.shape(ts), ids.shape)
        tb = np.broadcast_to(np.asarray(ts, float), shape)
        xs = np.empty(shape)
        ys = np.empty(shape)
        t0 = float(t0s[0]) if t0s.size else 0.0
        shared = np.ndim(ts) == 0 or np.shape(ts)[-1] == 1  # one time per row: poses once per time
        for li in np.unique(ids):
            sel = ids == li
            tx, ty, th = self.layers[li].motion.pose_from(t0, np.asarray(ts, float) if shared else tb[..., sel])
            c, s = np.cos(th), np.sin(th)
            xs[..., sel] = c * us[sel] - s * vs[sel] + tx
            ys[..., sel] = s * us[sel] + c * vs[sel] + ty
        return xs, ys

    def _surface_ids(self, xs, ys, ts):
        ts = np.asarray(ts, float)
        ids = np.zeros(np.shape(xs), int)
        for li, layer in enumerate(self.layers[1:], start=1):
            u, v = self._inverse(layer, ts, xs, ys)
            ids[layer.shape.inside(u, v)] = li
        return ids

    def mixed(self, t, *, roi=None):
        """Pixels where some outline's coverage is strictly between 1e-3 and 1 - 1e-3 at ``t``: bool (H, W)."""
        region = self._region(roi)
        r0, r1, c0, c1 = region
        out = np.zeros((r1 - r0, c1 - c0), bool)
        ts = np.array([float(t)])
        for li, layer in enumerate(self.layers[1:], start=1):
            tx, ty, _ = layer.motion.pose(ts)
            sub = self._sub(layer, tx, ty, region)
            if sub is None:
                continue
            cov, _ = self._layer_values(li, layer, ts, sub)
            a0, a1, b0, b1 = sub
            out[a0 - r0 : a1 - r0, b0 - c0 : b1 - c0] |= (cov[0] > MIXED_EPS) & (cov[0] < 1 - MIXED_EPS)
        return out


__all__ = ["LAYER_PARAMS", "Layer", "LayeredScene", "Static", "with_defaults"]
