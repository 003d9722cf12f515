"""Smearing pixels along their loci (paper 003, Sec. 3.1-3.2, Eq. 5) and compositing.

Each moving pixel, of colour c, is a unit square that travels along its
locus during one half of the virtual shutter s (forward: t_i .. t_i + s/2,
backward: t_i - s/2 .. t_i). Eq. 5 as implemented: the time (seconds) the
square spends in each destination pixel, counting the fraction of the
pixel it overlaps::

    w(q) = integral over the half of  overlap(q, square at L(t)) rho(t) dt

(the overlap of two unit squares is the bilinear weight, so the integral
is a bilinear splat at sub-steps of at most ``step`` px along the locus,
midpoint rule). ``rho`` is the shutter's weighting: 1 (``box``), or a
comet's exponential bias towards one end of the shutter (mean 1 over the
shutter, so the exposure keeps its brightness). Each destination pixel
accumulates c w and the occupancy w (Sec. 3.1). Compositing (Sec. 3.2):

    out = (A + max(0, s - W) S) / max(s, W)

with A and W the sums over both halves and S the static pixel for the
remaining time. Pixels no locus reached and that do not move themselves are
the input, bit for bit. Foreground pixels (occluders) take no deposits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tvtools.frames.errors import UserError

#: sub-step of the locus in pixels
STEP = 0.25


@dataclass(frozen=True)
class Weight:
    """The shutter's weighting rho over normalised shutter time v in [0, 1] (0: t_i - s/2, 1: t_i + s/2).

    kind 0: box (rho = 1); kind 1: comet, rho = D exp(D (v - 1)) / (1 - exp(-D)) with the head at the
    end (``head="end"``) or mirrored (``head="start"``).
    """

    kind: int = 0
    head_end: bool = True
    decay: float = 4.0

    def spec(self) -> str:
        if self.kind == 0:
            return "box"
        return f"comet:head={'end' if self.head_end else 'start'},decay={self.decay:g}"

    def rho(self, v):
        v = np.asarray(v, np.float64)
        if self.kind == 0:
            return np.ones_like(v)
        if not self.head_end:
            v = 1.0 - v
        d = self.decay
        return d * np.exp(d * (v - 1.0)) / (1.0 - math.exp(-d))


def parse_weight(text: str) -> Weight:
    """``box`` or ``comet[:head=end|start][,decay=D]`` (D > 0, default 4)."""
    t = (text or "").strip().lower()
    name, _, rest = t.partition(":")
    if name == "box" and not rest:
        return Weight()
    if name != "comet":
        raise UserError(f"--weight {text!r}: expected box or comet[:head=end|start,decay=D]")
    head, decay = "end", 4.0
    for item in filter(None, (s.strip() for s in rest.split(","))):
        k, eq, v = item.partition("=")
        if not eq:
            raise UserError(f"--weight {text!r}: {item!r} is not key=value")
        if k == "head":
            if v not in ("end", "start"):
                raise UserError(f"--weight {text!r}: head must be end or start")
            head = v
        elif k == "decay":
            try:
                decay = float(v)
            except ValueError:
                raise UserError(f"--weight {text!r}: decay must be a number") from None
            if not (math.isfinite(decay) and 0 < decay <= 100):
                raise UserError(f"--weight {text!r}: decay must be in (0, 100]")
        else:
            raise UserError(f"--weight {text!r}: unknown key {k!r} (head, decay)")
    return Weight(1, head == "end", decay)


def splat(xs, ys, colours, seg, h, dt, weight: Weight, forward: bool, fg, acc, occ, *, step: float = STEP,
          engine: str = "numba") -> None:
    """Accumulate one half of the shutter into ``acc`` (H, W, C) and ``occ`` (H, W), float64, in place."""
    if xs.size == 0 or h <= 0 or dt <= 0:
        return
    args = (np.ascontiguousarray(xs, np.int64), np.ascontiguousarray(ys, np.int64),
            np.ascontiguousarray(colours, np.float64), np.ascontiguousarray(seg, np.float64), float(h), float(dt),
            int(weight.kind), bool(weight.head_end), float(weight.decay), bool(forward),
            np.ascontiguousarray(fg, np.bool_), acc, occ, float(step))
    if engine == "numba":
        from . import _kernels

        _kernels.splat_half(*args)
    elif engine == "numpy":
        splat_reference(*args)
    else:
        raise ValueError(f"unknown engine {engine!r}")


def splat_reference(xs, ys, colours, seg, h, dt, kind, head_end, decay, forward, fg, acc, occ, step):
    """The plain numpy reference of the kernel (vectorised over pixels with the same sub-step count)."""
    H, W = occ.shape
    from .paths import hermite

    p0 = np.stack([xs, ys], -1).astype(np.float64)
    p1, m0, m1 = seg[:, 0:2], seg[:, 2:4], seg[:, 4:6]
    uk = h * np.arange(1, 9) / 8.0
    pts = hermite(p0[:, None], p1[:, None], m0[:, None], m1[:, None], uk[None, :, None])
    pts = np.concatenate([p0[:, None], pts], 1)
    length = np.sqrt((np.diff(pts, axis=1) ** 2).sum(-1)).sum(1)
    ns = np.maximum(1, np.ceil(length / step)).astype(np.int64)
    if kind == 1:
        ns = np.maximum(ns, 16)  # _kernels.COMET_MIN
    wgt = Weight(int(kind), bool(head_end), float(decay))
    for n in np.unique(ns):
        sel = np.nonzero(ns == n)[0]
        f = (np.arange(n) + 0.5) / n
        v = 0.5 + 0.5 * f if forward else 0.5 - 0.5 * f
        wt = dt / n * wgt.rho(v)  # (n,)
        pos = hermite(p0[sel, None], p1[sel, None], m0[sel, None], m1[sel, None], (h * f)[None, :, None])
        x, y = pos[..., 0], pos[..., 1]
        ix, iy = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
        fx, fy = x - ix, y - iy
        col = colours[sel][:, None, :]
        for dy in (0, 1):
            for dx in (0, 1):
                qx, qy = ix + dx, iy + dy
                w = wt[None, :] * (fy if dy else 1 - fy) * (fx if dx else 1 - fx)
                ok = (qx >= 0) & (qx < W) & (qy >= 0) & (qy < H) & (w > 0)
                ok[ok] &= ~fg[qy[ok], qx[ok]]
                np.add.at(occ, (qy[ok], qx[ok]), w[ok])
                cc = np.broadcast_to(col, w.shape + (col.shape[-1],))
                np.add.at(acc, (qy[ok], qx[ok]), w[ok][:, None] * cc[ok])


def compose(frame: np.ndarray, static: np.ndarray, acc: np.ndarray, occ: np.ndarray, moving: np.ndarray,
            shutter: float, dtype=np.float32) -> np.ndarray:
    """Sec. 3.2: out = (A + max(0, s - W) S) / max(s, W) where a locus reached or the pixel moves;
    the frame itself (exactly, in ``dtype``) elsewhere. ``frame``, ``static``, ``acc``: (H, W, C)."""
    out = frame.astype(dtype, copy=True)
    act = (occ > 0) | moving
    if not act.any():
        return out
    s = float(shutter)
    w = occ[act][:, None]
    val = (acc[act] + np.maximum(0.0, s - w) * static[act]) / np.maximum(s, w)
    out[act] = val.astype(dtype)
    return out


__all__ = ["STEP", "Weight", "compose", "parse_weight", "splat", "splat_reference"]
