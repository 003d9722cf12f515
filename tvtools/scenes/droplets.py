"""``droplets``: many small bright particles falling under gravity (stochastic motion, 000 Sec. 4.4)."""

from __future__ import annotations

import math

import numpy as np

from .base import Scene
from .layered import LAYER_PARAMS
from .params import Param, register
from .shapes import edge, margin
from .texture import SinTexture

MIXED_EPS = 1e-3


@register
class Droplets(Scene):
    """A stream of droplets falling over a dark static textured background.

    Droplet i is a disc of radius r_i (uniform in [min_radius, max_radius])
    entering above the frame with downward speed v0_i (uniform in
    [speed / 2, speed]) and a small sideways speed, accelerating with
    ``gravity`` px/s^2; it falls out below the frame and re-enters after a
    random pause (its cycle), always out of view. Seeded, so "random" but
    repeatable, and any time t is O(1) to render.

    Pixel response: Gaussian PSF coverage a_i = Phi(-(|x - p_i| - r_i) / psf).
    Droplets are light, composited without a depth order:

        I = B * prod_i (1 - a_i) + (1 - prod_i (1 - a_i)) * sum_i a_i c_i / sum_i a_i

    (B the background, c_i the droplet's brightness), which is "over"
    compositing wherever droplets do not overlap and stays in [0, 1] and
    continuous where they do. The surface seen at a point is the droplet
    whose disc contains it most deeply (smallest signed distance), else the
    background (id 0). Exposures: the background is exact; near the droplets'
    paths, per pixel, the composite is integrated over the times some droplet can
    reach it (:meth:`_exposure_fast`; adaptive Romberg with ``_fast = False``).
    """

    name = "droplets"
    summary = "many small droplets falling under gravity over a dark background (stochastic motion)"
    PARAMS = LAYER_PARAMS + (
        Param("count", "int", 300, "number of droplets", minimum=0, maximum=100000),
        Param("gravity", "float", 1500.0, "acceleration in px/s^2 (downwards)", minimum=0.0),
        Param("speed", "float", 300.0, "largest entry speed in px/s", minimum=1e-3),
        Param("min_radius", "float", 1.0, "smallest droplet radius in pixels", minimum=0.1),
        Param("max_radius", "float", 2.5, "largest droplet radius in pixels", minimum=0.1),
        Param("spread", "float", 0.5, "width of the stream as a fraction of the frame width", minimum=0.0),
    )

    def _setup(self):
        p = self.params
        self.channels = 3 if p["color"] else 1
        self.sigma = float(p["psf"])
        rmin, rmax = sorted((p["min_radius"], p["max_radius"]))
        rng = np.random.default_rng([p["seed"], 7])
        n = p["count"]
        w, h = self.width, self.height
        self.m = margin(self.sigma)
        self.r = rng.uniform(rmin, rmax, n)
        self.x0 = w / 2 + rng.uniform(-0.5, 0.5, n) * p["spread"] * w
        self.v0 = rng.uniform(0.5, 1.0, n) * p["speed"]
        self.u = rng.normal(0.0, 0.05 * p["speed"], n)
        self.g = p["gravity"]
        self.ytop = -(self.r + self.m)
        drop = h + 2 * (self.r + self.m)
        if self.g > 0:
            self.tau = (-self.v0 + np.sqrt(self.v0**2 + 2 * self.g * drop)) / self.g
        else:
            self.tau = drop / self.v0
        self.period = self.tau * rng.uniform(1.05, 1.8, n)
        self.phase = rng.uniform(0.0, 1.0, n) * self.period
        bright = rng.uniform(0.6, 1.0, n)
        tint = np.array([0.85, 0.93, 1.0]) if self.channels == 3 else np.array([1.0])
        self.col = bright[:, None] * tint[None, :]
        self.bg = SinTexture([p["seed"], 8], channels=self.channels,
                             mean=(0.12, 0.13, 0.16) if self.channels == 3 else 0.13, contrast=0.1)
        self.foot = int(math.ceil(rmax + self.m)) + 1
        self._cache = {}

    # -- geometry ----------------------------------------------------------

    def _positions(self, t):
        """Droplet centres at times ``t`` (any shape): (x, y) of shape t.shape + (P,)."""
        age = np.mod(np.asarray(t, float)[..., None] - self.phase, self.period)
        return self._at_age(age, slice(None))

    def _at_age(self, age, sel):
        return self.x0[sel] + self.u[sel] * age, self.ytop[sel] + self.v0[sel] * age + 0.5 * self.g * age**2

    def speed_bound(self, t0, t1):
        if self.r.size == 0:
            return 0.0
        # only visible droplets matter: they are younger than their fall time tau
        return float(np.max(np.hypot(self.u, self.v0 + self.g * self.tau)))

    def _background(self, region):
        if region not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            r0, r1, c0, c1 = region
            self._cache[region] = self.bg.grid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5, 0, 0, 0, self.sigma)[0]
        return self._cache[region]

    def _splat(self, ts, region, grow=0.0):
        """Footprint entries of every droplet near ``region`` at each time of ``ts``.

        Returns (it, ip, rows, cols, sd): time index, droplet index, pixel, signed distance
        of the pixel centre to the droplet outline, for pixels of ``region`` within the cutoff.
        """
        r0, r1, c0, c1 = region
        X, Y = self._positions(np.asarray(ts, float))  # (nt, P)
        reach = self.r + self.m + grow
        near = (X + reach > c0) & (X - reach < c1) & (Y + reach > r0) & (Y - reach < r1)
        it, ip = np.nonzero(near)
        f = self.foot + int(math.ceil(grow))
        off = np.arange(-f, f + 1)
        cx = np.floor(X[it, ip]).astype(int)
        cy = np.floor(Y[it, ip]).astype(int)
        cols = cx[:, None, None] + off[None, None, :]
        rows = cy[:, None, None] + off[None, :, None]
        sd = np.hypot(cols + 0.5 - X[it, ip][:, None, None], rows + 0.5 - Y[it, ip][:, None, None]) - self.r[ip][:, None, None]
        ok = (rows >= r0) & (rows < r1) & (cols >= c0) & (cols < c1) & (sd < self.m + grow)
        k, a, b = np.nonzero(ok)
        return it[k], ip[k], rows[k, a, 0], cols[k, 0, b], sd[k, a, b]

    def _render_block(self, ts, region):
        ts = np.asarray(ts, float)
        nt = len(ts)
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        bg = self._background(region)
        out = np.array(np.broadcast_to(bg, (nt, h, w, self.channels)))
        if self.r.size == 0:
            return out
        it, ip, rows, cols, sd = self._splat(ts, region)
        a = np.minimum(edge(sd, self.sigma), 1.0 - 1e-12)
        idx = (it * h + (rows - r0)) * w + (cols - c0)
        size = nt * h * w
        keep = np.exp(np.bincount(idx, np.log1p(-a), size)).reshape(nt, h, w, 1)
        sa = np.bincount(idx, a, size)
        mix = np.stack([np.bincount(idx, a * self.col[ip, c], size) for c in range(self.channels)], axis=-1)
        mix = np.divide(mix, sa[:, None], out=np.zeros_like(mix), where=sa[:, None] > 0).reshape(nt, h, w, -1)
        return out * keep + (1.0 - keep) * mix

    def _exposure_plan(self, t0, t1, region):
        """The background is exact wherever no droplet comes within its reach during the window.

        A droplet moves at most s = (speed bound) (t1 - t0) / 2 from its
        mid-window position, so only pixels within r_i + cutoff + s of that
        position can change; a droplet restarting its cycle inside the window
        does so out of view, above or below the frame.
        """
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        base = np.array(self._background(region))
        known = np.ones((h, w), bool)
        if self.r.size:
            sweep = self.speed_bound(t0, t1) * (t1 - t0) / 2
            _, _, rows, cols, _ = self._splat(np.array([0.5 * (t0 + t1)]), region, grow=sweep + 1.0)
            known[rows - r0, cols - c0] = False
        return base, known

    def _exposure_fast(self, t0, t1, region, tol, base, known):
        """The pixels the plan leaves open, by :func:`tvtools.scenes._kernels.droplet_exposure`.

        Candidate droplets per TILE x TILE block: those whose path during the window (split where
        the droplet restarts its cycle, out of view) passes within r + CUTOFF sigma + 1 px of the block
        (x is linear and y monotone in the droplet's age, so the bounding box of a path piece is that of
        its end points). Returns (err, samples, converged) or None (windows longer than the shortest cycle).
        """
        from .base import MAX_PANELS
        from .shapes import CUTOFF

        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        rr, cc = np.nonzero(~known)
        if rr.size == 0 or self.r.size == 0:
            return np.zeros((h, w)), np.zeros((h, w), int), True
        dur = t1 - t0
        if dur >= self.period.min():
            return None
        tile = 8
        nty, ntx = (h + tile - 1) // tile, (w + tile - 1) // tile
        a0 = np.mod(t0 - self.phase, self.period)
        wraps = a0 + dur > self.period
        # path pieces: (droplet, age at start, age at end)
        ids = np.concatenate([np.arange(self.r.size), np.flatnonzero(wraps)])
        ages_a = np.concatenate([a0, np.zeros(int(wraps.sum()))])
        ages_b = np.concatenate([np.minimum(a0 + dur, self.period), (a0 + dur - self.period)[wraps]])
        xa, ya = self._at_age(ages_a, ids)
        xb, yb = self._at_age(ages_b, ids)
        reach = self.r[ids] + CUTOFF * self.sigma + 1.0
        bx0 = np.floor((np.minimum(xa, xb) - reach - c0) / tile).astype(int)
        bx1 = np.floor((np.maximum(xa, xb) + reach - c0) / tile).astype(int)
        by0 = np.floor((np.minimum(ya, yb) - reach - r0) / tile).astype(int)
        by1 = np.floor((np.maximum(ya, yb) + reach - r0) / tile).astype(int)
        bx0, by0 = np.maximum(bx0, 0), np.maximum(by0, 0)
        bx1, by1 = np.minimum(bx1, ntx - 1), np.minimum(by1, nty - 1)
        keep = (bx1 >= bx0) & (by1 >= by0)
        ids, bx0, bx1, by0, by1 = ids[keep], bx0[keep], bx1[keep], by0[keep], by1[keep]
        nx_, ny_ = bx1 - bx0 + 1, by1 - by0 + 1
        cnt = nx_ * ny_
        rep = np.repeat(np.arange(ids.size), cnt)
        k = np.arange(rep.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        tiles = (by0[rep] + k // nx_[rep]) * ntx + (bx0[rep] + k % nx_[rep])
        pairs = np.unique(tiles * self.r.size + ids[rep])  # one entry per (tile, droplet)
        ptile, pdrop = pairs // self.r.size, pairs % self.r.size
        cand_off = np.searchsorted(ptile, np.arange(nty * ntx + 1)).astype(np.int64)
        speed = np.hypot(self.u, self.v0 + self.g * np.minimum(a0 + dur, self.period))
        bvals = np.ascontiguousarray(self._background(region)[rr, cc], dtype=float)
        n = rr.size
        out = np.empty((n, self.channels))
        res = np.empty((3, n))
        from ._kernels import droplet_exposure, run_chunks

        dro = np.vstack([self.x0, self.u, self.ytop, self.v0, self.phase, self.period, self.r, speed])
        run_chunks(droplet_exposure, n, (cc + c0 + 0.5).astype(float), (rr + r0 + 0.5).astype(float),
                   ((rr // tile) * ntx + cc // tile).astype(np.int64), bvals, cand_off, pdrop.astype(np.int64),
                   dro, np.ascontiguousarray(self.col, dtype=float), float(self.g), float(self.sigma),
                   float(t0), float(t1), float(self.SAMPLE_STEP), float(tol) / 2, MAX_PANELS, out, res)
        err, ns, conv = res[0], res[1].astype(int), res[2] > 0.5
        base[rr, cc] = out
        e = np.zeros((h, w))
        e[rr, cc] = err
        samp = np.zeros((h, w), int)
        samp[rr, cc] = ns
        return e, samp, bool(conv.all())

    # -- ground truth --------------------------------------------------------

    def _ids_shared(self, xs, ys, t):
        """Surface ids of points (N,) at one time ``t`` (a candidate map on pixel centres, then an exact test)."""
        ext = self.foot + 2
        region = (-ext, self.height + ext, -ext, self.width + ext)
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        cand = np.full(h * w, -1)
        if self.r.size:
            it, ip, rows, cols, sd = self._splat(np.array([t]), region, grow=0.75)
            near = sd <= 0.75
            ip, rows, cols, sd = ip[near], rows[near], cols[near], sd[near]
            order = np.argsort(-sd, kind="stable")  # deepest last wins
            cand[((rows - r0) * w + (cols - c0))[order]] = ip[order]
        cr = np.floor(ys).astype(int) - r0
        cc = np.floor(xs).astype(int) - c0
        inside = (cr >= 0) & (cr < h) & (cc >= 0) & (cc < w)
        c = np.where(inside, cand[np.clip(cr, 0, h - 1) * w + np.clip(cc, 0, w - 1)], -1)
        ids = np.zeros(xs.shape, int)
        has = c >= 0
        if has.any():
            X, Y = self._positions(np.float64(t))
            j = c[has]
            hit = np.hypot(xs[has] - X[j], ys[has] - Y[j]) <= self.r[j]
            ids[np.flatnonzero(has)[hit]] = j[hit] + 1
        return ids

    def _ids_pointwise(self, xs, ys, ts):
        """Surface ids of points (N,) each at its own time (brute force over droplets, in chunks)."""
        ids = np.zeros(xs.shape, int)
        if self.r.size == 0:
            return ids
        step = max(1, (1 << 20) // self.r.size)
        for i in range(0, xs.size, step):
            X, Y = self._positions(ts[i : i + step])  # (n, P)
            sd = np.hypot(xs[i : i + step, None] - X, ys[i : i + step, None] - Y) - self.r
            best = np.argmin(sd, axis=1)
            ok = sd[np.arange(best.size), best] <= 0
            ids[i : i + step] = np.where(ok, best + 1, 0)
        return ids

    def _surface_ids(self, xs, ys, ts):
        xs = np.asarray(xs, float)
        ys = np.asarray(ys, float)
        tb = np.broadcast_to(np.asarray(ts, float), xs.shape)
        if xs.ndim == 2:
            return np.stack([self._ids_shared(xs[j], ys[j], float(tb[j, 0])) for j in range(xs.shape[0])])
        return self._ids_pointwise(xs.ravel(), ys.ravel(), tb.ravel()).reshape(xs.shape)

    def _track(self, t0, region):
        r0, r1, c0, c1 = region
        yy, xx = np.mgrid[r0:r1, c0:c1]
        x = (xx + 0.5).ravel()
        y = (yy + 0.5).ravel()
        ids = self._ids_shared(x, y, float(t0))
        age0 = np.zeros(x.size)
        drop = ids > 0
        if drop.any():
            j = ids[drop] - 1
            age0[drop] = np.mod(t0 - self.phase[j], self.period[j])
        return ids, (ids, x, y, age0, np.full(x.size, float(t0)))

    def _move(self, anchor, ts):
        ids, x, y, age0, t0s = anchor
        shape = np.broadcast_shapes(np.shape(ts), ids.shape)
        tb = np.broadcast_to(np.asarray(ts, float), shape)
        xs = np.array(np.broadcast_to(x, shape))
        ys = np.array(np.broadcast_to(y, shape))
        drop = ids > 0
        if drop.any():
            j = ids[drop] - 1
            px0, py0 = self._at_age(age0[drop], j)
            px, py = self._at_age(age0[drop] + (tb[..., drop] - t0s[drop]), j)
            xs[..., drop] = x[drop] + (px - px0)
            ys[..., drop] = y[drop] + (py - py0)
        return xs, ys

    def mixed(self, t, *, roi=None):
        """Pixels where some droplet's coverage is strictly between 1e-3 and 1 - 1e-3 at ``t``: bool (H, W)."""
        region = self._region(roi)
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        out = np.zeros(h * w, bool)
        if self.r.size:
            _, _, rows, cols, sd = self._splat(np.array([float(t)]), region)
            a = edge(sd, self.sigma)
            sel = (a > MIXED_EPS) & (a < 1 - MIXED_EPS)
            out[((rows - r0) * w + (cols - c0))[sel]] = True
        return out.reshape(h, w)


__all__ = ["Droplets"]
