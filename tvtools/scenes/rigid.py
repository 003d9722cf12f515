"""Fast exposures of one rigid layer moving over a static background (rotating; translating bars).

The exposure of a pixel under a layer with coverage c and texture T over a
static background B is

    avg = B + (1 / T_win) int c(t) (T(t) - B) dt.

In the layer's own frame the shape and the texture are static, so the
pixel just travels along a path in object coordinates: a circle of radius
rho about the rotation centre (``Spin``). This module splits every pixel's
path into

* runs where the coverage is constant (0 or 1 within 2 exp(-D^2 / 2 sigma^2)
  with D = :data:`CUT` sigma from the outline: the Gaussian tail beyond D),
  found by walking a precomputed *path table*: cells of (radius, angle)
  whose centre's signed distance to the outline, with the
  cell's half-size added, puts the whole cell farther than D from the
  outline, or not; a constant run contributes the exact integral of the
  texture's interpolant;
* transition runs (near the outline), integrated numerically on a fine
  time grid: trapezoid sums with exact Euler-Maclaurin corrections at ends
  where the coverage is constant (there the integrand is the texture
  polynomial, whose derivatives are known), so the sums converge
  spectrally for the Gaussian-smoothed outline; Romberg (as in
  :mod:`tvtools.scenes.quadrature`) where a run touches the window's ends.
  The first level has at most ``SAMPLE_STEP`` px of motion per sample *at
  that pixel's radius*; levels halve the spacing until two agree to tol/2
  (per second of the run).

The texture seen at a pixel is smooth in time: it is sampled, for every
pixel at once, at n Gauss-Legendre nodes on Q time panels (the separable
matrix tables of :func:`tvtools.scenes._kernels.texture_tables`) and
replaced by its Legendre interpolant per panel. Its error is bounded a
priori: for T = sum_k a_k cos(2 pi f_k . u(t) + phi_k) and a rotation with
|theta'| <= Omega, |theta^(j)| <= Omega q^(j-1),

    |d^m T / dt^m| <= sum_k a_k sum_j S(m, j) Omega^j q^(m-j) B_j(2 pi |f_k| rho)

(Faa di Bruno twice; S Stirling numbers of the second kind, B_j Touchard
polynomials), so the interpolation error is at most M_n L^n n! / (2n)! on a
panel of length L, and the Gauss-Legendre error of a pixel whose coverage
is constant over the whole window M_2n L^2n (n!)^4 / ((2n + 1) ((2n)!)^3).
Panels are chosen so that the bound at the largest radius is below tol/4.

Reported per pixel: the sum of these bounds and estimates (``info.error``
is their maximum) and the number of time samples (coverage evaluations plus
texture nodes). Everything numerical runs in the Numba kernel
:func:`tvtools.scenes._kernels.rigid_exposure`; this module plans.

Bars translating across themselves (``fence``) take an exact shortcut instead
(:meth:`RigidExposure._bars_exposure`): their coverage does not depend on y and
their texture is a sum of exponentials in t, so per-column time integrals and
one matrix product give every pixel.
"""

from __future__ import annotations

import math

import numpy as np

from . import shapes as S
from .quadrature import panels_for
from .texture import FlatTexture, SinTexture, psf_gain

#: Coverage is treated as exactly 0 / 1 farther than CUT sigma from an outline (error <= 2 exp(-CUT^2 / 2)).
CUT = 7.0
#: Path-table cell size in pixels (radial / across, and along the path).
CELL = 0.5
#: Refinement levels of the fine time grid beyond the fastest pixel's first level.
EXTRA_LEVELS = 6
#: Largest fine grid and largest number of texture nodes of one exposure (beyond: the Romberg path).
MAX_GRID = 1 << 18
MAX_NODES = 1024
#: Nodes per panel tried for the texture interpolant.
NODE_COUNTS = (2, 4, 8, 12, 16, 24)
#: Typical coverage samples of a pixel near an outline (for the choice of nodes per panel).
SAMPLES_GUESS = 40

_KINDS = {"poly": 0, "rect": 1, "disc": 2, "roundrect": 3, "bars": 4}
#: Path-table codes (as tvtools.scenes._kernels.KINK, LINE0).
KINK, LINE0 = 3, 4


# --------------------------------------------------------------------------- shape encoding


class Terms:
    """A shape flattened into union terms ``fold -> shift -> primitive`` for the kernels.

    Attributes ``kind``, ``fold``, ``par`` (du, dv, a, b, r, orient), ``eoff`` (edge offsets),
    ``E`` (edges x1, y1, x2, y2, dx, dy, length) are the kernel arrays; ``leaves`` keeps
    (primitive Shape, fold, du, dv) for the numpy signed distance.
    """

    def __init__(self, leaves):
        self.leaves = leaves
        nt = len(leaves)
        self.kind = np.zeros(nt, np.int64)
        self.fold = np.zeros(nt, np.int64)
        self.par = np.zeros((nt, 6))
        edges = []
        self.eoff = np.zeros(nt + 1, np.int64)
        for t, (prim, n, du, dv) in enumerate(leaves):
            self.fold[t] = n
            self.par[t, 0], self.par[t, 1] = du, dv
            if isinstance(prim, S.Polygon):
                self.kind[t] = _KINDS["poly"]
                v = prim.vertices
                w = np.roll(v, -1, axis=0)
                e = w - v
                length = np.hypot(e[:, 0], e[:, 1])
                with np.errstate(invalid="ignore", divide="ignore"):
                    d = np.where(length[:, None] > 0, e / np.where(length > 0, length, 1.0)[:, None], 0.0)
                edges.append(np.column_stack([v, w, d, length]))
                self.par[t, 5] = prim.orient
            elif isinstance(prim, S.Rect):
                self.kind[t] = _KINDS["rect"]
                self.par[t, 2], self.par[t, 3] = prim.a, prim.b
            elif isinstance(prim, S.Disc):
                self.kind[t] = _KINDS["disc"]
                self.par[t, 4] = prim.r
            elif isinstance(prim, S.RoundRect):
                self.kind[t] = _KINDS["roundrect"]
                self.par[t, 2], self.par[t, 3], self.par[t, 4] = prim.a, prim.b, prim.r
            elif isinstance(prim, S.Bars):
                self.kind[t] = _KINDS["bars"]
                self.par[t, 2], self.par[t, 3] = prim.period, prim.half
            self.eoff[t + 1] = self.eoff[t] + (len(edges[-1]) if self.kind[t] == 0 else 0)
        self.E = np.vstack(edges) if edges else np.zeros((1, 7))

    def packed(self, use_var, use_inv):
        """The (5, terms + 1) int array of :func:`tvtools.scenes._kernels._shape_cov`."""
        nt = self.kind.size
        shp = np.zeros((5, nt + 1), np.int64)
        shp[0, :nt], shp[1, :nt], shp[2] = self.kind, self.fold, self.eoff
        shp[3, :nt], shp[4, :nt] = use_var, use_inv
        return shp

    def sdf(self, u, v, use):
        """Signed distance (numpy) of the union of the terms with ``use`` at object points (u, v)."""
        out = np.full(np.shape(u), np.inf)
        for t, (prim, n, du, dv) in enumerate(self.leaves):
            if not use[t]:
                continue
            fu, fv = S._fold(u, v, n) if n else (u, v)
            out = np.minimum(out, prim.sdf(fu - du, fv - dv))
        return out

    def radius(self, use):
        """Bounding radius about the object origin of the terms with ``use``."""
        r = 0.0
        for t, (prim, _n, du, dv) in enumerate(self.leaves):
            if use[t]:
                r = max(r, prim.radius + math.hypot(du, dv))
        return r


def encode_shape(shape) -> Terms | None:
    """:class:`Terms` of a shape built from Union, Radial, Shifted and primitives; None if unsupported."""
    leaves = []

    def walk(sh, n, du, dv):
        if isinstance(sh, S.Union):
            return all(walk(c, n, du, dv) for c in sh.shapes)
        if isinstance(sh, S.Radial):
            if n or du or dv:
                return False
            return walk(sh.blade, sh.n, 0.0, 0.0)
        if isinstance(sh, S.Shifted):
            return walk(sh.shape, n, du + sh.du, dv + sh.dv)
        if type(sh) in (S.Polygon, S.Star, S.Rect, S.Disc, S.RoundRect, S.Bars):
            leaves.append((sh, n, du, dv))
            return True
        return False

    return Terms(leaves) if walk(shape, 0, 0.0, 0.0) and leaves else None


# --------------------------------------------------------------------------- path tables


def _segments(prim, sigma):
    """Straight pieces of a primitive's outline: (segments (E, 4) x1 y1 x2 y2, outward normals (E, 2),
    end margin, truncated edge?), or None. Near one piece only and farther than the end margin from its
    ends, the primitive's coverage is exactly the edge function of the signed distance to its line:
    Phi(-d / sigma) for polygons (Owen's T corrections with |s| >= 9), CUTOFF-truncated for rectangles."""
    if isinstance(prim, S.Polygon):
        v = prim.vertices
        w = np.roll(v, -1, axis=0)
        e = w - v
        length = np.hypot(e[:, 0], e[:, 1])
        keep = length > 0
        nrm = prim.orient * np.column_stack([e[:, 1], -e[:, 0]]) / np.where(keep, length, 1.0)[:, None]
        return np.column_stack([v, w])[keep], nrm[keep], 9.0 * sigma, False
    if isinstance(prim, S.Rect):
        a, b = prim.a, prim.b
        seg = np.array([[a, -b, a, b], [-a, b, -a, -b], [a, b, -a, b], [-a, -b, a, -b]])
        nrm = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        return seg, nrm, S.CUTOFF * sigma, True
    return None


def _seg_dist(px, py, seg):
    """Distances (N, E) from points to segments, and the along-coordinate (N, E) from each start point."""
    x1, y1, x2, y2 = (seg[None, :, i] for i in range(4))
    ex, ey = x2 - x1, y2 - y1
    L = np.hypot(ex, ey)
    wx, wy = px[:, None] - x1, py[:, None] - y1
    along = (wx * ex + wy * ey) / L
    t = np.clip(along / L, 0.0, 1.0)
    return np.hypot(wx - ex * t, wy - ey * t), along, np.broadcast_to(L, along.shape)


class PathTable:
    """Cells along the paths pixels travel in object coordinates, each outside / inside / transition.

    Rotating: band b holds radii [b, b + 1) * CELL about the centre, with m_b cells of angle 2 pi / m_b
    (object angle). Translating: band b holds offsets across the motion [lo + b d, lo + (b + 1) d), cells of
    length ``cell`` along it (periodic with the bar period for :class:`~tvtools.scenes.shapes.Bars`).
    """

    def __init__(self, rotating, d_band, band_lo, states, cells, periods, extent, lines=None):
        self.lines = np.zeros((1, 4)) if lines is None or len(lines) == 0 else np.asarray(lines, float)
        self.rotating = rotating
        self.d_band = float(d_band)
        self.band_lo = float(band_lo)
        self.extent = float(extent)
        self.band_m = np.array([s.size for s in states], np.int64)
        self.band_off = np.concatenate([[0], np.cumsum(self.band_m)[:-1]]).astype(np.int64)
        self.band_cell = np.asarray(cells, float)
        self.band_period = np.asarray(periods, float)
        self.cell_state = np.concatenate(states).astype(np.int64)
        up, dn, changes = [], [], []
        for s, per in zip(states, periods, strict=True):
            u, d, nchg = _run_lengths(s, per > 0)
            up.append(u)
            dn.append(d)
            changes.append(nchg)
        self.dist_up = np.concatenate(up).astype(np.int64)
        self.dist_dn = np.concatenate(dn).astype(np.int64)
        self.max_changes = int(max(changes)) if changes else 0


def _run_lengths(s, periodic):
    """Cells to the next change of state going up / down from each cell (0 when the band is uniform)."""
    m = s.size
    if m == 0 or np.all(s == s[0]):
        z = np.zeros(m, np.int64)
        return z, z, 0
    if periodic:
        starts = np.flatnonzero(s != np.roll(s, 1))
        idx = np.arange(m)
        nxt = np.searchsorted(starts, idx, side="right")
        up = np.where(nxt < starts.size, starts[nxt % starts.size] - idx, starts[0] + m - idx)
        prv = np.searchsorted(starts, idx, side="right") - 1
        first = np.where(prv >= 0, starts[np.maximum(prv, 0)], starts[-1] - m)
        dn = idx - first + 1
        return up.astype(np.int64), dn.astype(np.int64), starts.size
    starts = np.concatenate([[0], np.flatnonzero(s[1:] != s[:-1]) + 1])
    idx = np.arange(m)
    nxt = np.searchsorted(starts, idx, side="right")
    up = np.where(nxt < starts.size, starts[np.minimum(nxt, starts.size - 1)] - idx, m - idx)
    prv = np.searchsorted(starts, idx, side="right") - 1
    dn = idx - starts[prv] + 1
    return up.astype(np.int64), dn.astype(np.int64), starts.size + 1


def rotation_table(terms: Terms, use, sigma: float, min_extent: float = 0.0) -> PathTable:
    """Polar path table of the terms ``use`` of a shape spinning about its origin (out to ``min_extent`` at least).

    Cell codes: 0 outside, 1 inside, 2 transition, 3 (KINK) transition where the coverage has a kink
    (a cell across a sector boundary of a ``Radial`` term, or within reach of a moving disc or rounded
    rectangle, whose signed distance has kinks), 4 + i transition where only line i is near (see
    :func:`_segments`; ``table.lines[i]`` = outward normal, offset, truncated?).
    """
    reach = CUT * sigma
    extent = max(terms.radius(use) + reach, min_extent) + 2 * CELL
    nb = int(math.ceil(extent / CELL))
    var = np.flatnonzero(use)
    single = None
    if var.size == 1:
        t = int(var[0])
        prim, nfold, du, dv = terms.leaves[t]
        segs = _segments(prim, sigma)
        if segs is not None:
            single = (t, max(nfold, 1), du, dv) + segs
    lines = []
    line_id = {}
    states, cells = [], []
    for b in range(nb):
        hi = (b + 1) * CELL
        m = max(8, int(math.ceil(2 * math.pi * hi / CELL)))
        dpsi = 2 * math.pi / m
        psi = (np.arange(m) + 0.5) * dpsi
        rc = (b + 0.5) * CELL
        cu, cv = rc * np.cos(psi), rc * np.sin(psi)
        d = terms.sdf(cu, cv, use)
        half = 0.5 * CELL + 0.5 * hi * dpsi + 1e-6  # farthest point of the cell from its centre
        st = np.where(d > reach + half, 0, np.where(d < -(reach + half), 1, 2)).astype(np.int64)
        if (st == 2).any():
            sel = st == 2
            for t in var:
                prim, nfold, _, _ = terms.leaves[t]
                if nfold > 1:
                    sector = 2 * math.pi / nfold
                    k0 = np.floor((psi - 0.5 * dpsi) / sector - 0.5)
                    k1 = np.floor((psi + 0.5 * dpsi) / sector - 0.5)
                    st[sel & (k0 != k1)] = KINK
                if isinstance(prim, S.Disc | S.RoundRect):
                    one = np.zeros_like(use)
                    one[t] = True
                    st[sel & (np.abs(terms.sdf(cu, cv, one)) <= reach + half)] = KINK
        if single is not None and (st == 2).any():
            t, n, du, dv, seg, nrm, end, cut = single
            sel = np.flatnonzero(st == 2)
            sector = 2 * math.pi / n
            k = np.rint(psi[sel] / sector)
            inside_sector = np.abs(psi[sel] - k * sector) + 0.5 * dpsi < 0.5 * sector - 1e-9 if n > 1 else \
                np.ones(sel.size, bool)
            k = k.astype(int) % n
            ck, sk = np.cos(k * sector), np.sin(k * sector)
            fu = ck * cu[sel] + sk * cv[sel] - du  # folded into copy k, primitive coordinates
            fv = ck * cv[sel] - sk * cu[sel] - dv
            dist, along, L = _seg_dist(fu, fv, seg)
            order = np.argsort(dist, axis=1)
            e0 = order[:, 0]
            rows = np.arange(sel.size)
            second = dist[rows, order[:, 1]] if seg.shape[0] > 1 else np.full(sel.size, np.inf)
            al = along[rows, e0]
            ok = inside_sector & (second >= reach + half) & (al >= end + half) & (al <= L[rows, e0] - end - half)
            for i in np.flatnonzero(ok):
                key = (int(k[i]), int(e0[i]))
                if key not in line_id:
                    nx, ny = nrm[e0[i]]
                    h0 = nx * (seg[e0[i], 0] + du) + ny * (seg[e0[i], 1] + dv)
                    c, sn = math.cos(k[i] * sector), math.sin(k[i] * sector)
                    line_id[key] = len(lines)
                    lines.append((c * nx - sn * ny, sn * nx + c * ny, h0, 1.0 if cut else 0.0))
                st[sel[i]] = LINE0 + line_id[key]
        states.append(st)
        cells.append(dpsi)
    return PathTable(True, CELL, 0.0, states, cells, [2 * math.pi] * nb, extent, lines)


# --------------------------------------------------------------------------- a-priori texture bounds


def _stirling2(n):
    S2 = np.zeros((n + 1, n + 1))
    S2[0, 0] = 1.0
    for m in range(1, n + 1):
        for j in range(1, m + 1):
            S2[m, j] = j * S2[m - 1, j] + S2[m - 1, j - 1]
    return S2


_S2 = _stirling2(2 * max(NODE_COUNTS))


def touchard(A, m):
    """Touchard polynomials B_j(A) = sum_i S(j, i) A^i for j = 0..m: array A.shape + (m + 1,)."""
    A = np.asarray(A, float)[..., None]
    return (A ** np.arange(m + 1)) @ _S2[: m + 1, : m + 1].T


def derivative_bound(m, amp, B, omega_L, q_L):
    """Bound of L^m |d^m T / dt^m| for a rotation: sum_k amp_k sum_j S(m, j) (Omega L)^j (q L)^(m-j) B_j(A_k).

    ``amp`` (K, C) component amplitudes (coefficient x PSF gain); ``B`` (..., K, >m) Touchard values
    B_j(2 pi |f_k| rho) (:func:`touchard`); returns (...,), the largest over channels.
    """
    j = np.arange(1, m + 1)
    w = _S2[m, 1 : m + 1] * omega_L**j * (q_L ** (m - j) if q_L > 0 else (j == m).astype(float))
    d = B[..., 1 : m + 1] @ w  # (..., K)
    return (d[..., :, None] * amp).sum(axis=-2).max(axis=-1)


def _interp_factor(n):
    return math.exp(math.lgamma(n + 1) - math.lgamma(2 * n + 1))


def _gl_factor(n):
    return math.exp(4 * math.lgamma(n + 1) - math.log(2 * n + 1) - 3 * math.lgamma(2 * n + 1))


# --------------------------------------------------------------------------- the exposure


def _vec(a, n):
    """A contiguous float64 array of n values (broadcasting scalars)."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, float), (n,)))


class RigidExposure:
    """Per-scene state of the fast path for a :class:`~tvtools.scenes.layered.LayeredScene`.

    Applies when every layer is static except the top one, which spins (``Spin`` with a smoothness
    description; the Numba kernel) or translates bars across themselves (``Linear``: :meth:`_bars_exposure`),
    with a flat or sinusoid texture and an encodable shape. Build with :meth:`build` (None when it does not apply).
    """

    def __init__(self, scene, li, terms, use_var, use_inv, table):
        self.scene, self.li, self.terms = scene, li, terms
        self.use_var, self.use_inv = use_var, use_inv
        self.table = table
        self._bg = None

    @classmethod
    def build(cls, scene):
        from .motion import Linear, Spin

        layers = scene.layers
        if len(layers) < 2 or not all(lay.motion.static for lay in layers[:-1]):
            return None
        top = layers[-1]
        if not isinstance(top.texture, SinTexture | FlatTexture) or top.shape is None:
            return None
        terms = encode_shape(top.shape)
        if terms is None:
            return None
        nt = len(terms.leaves)
        if isinstance(top.motion, Spin) and top.motion.smoothness is not None:
            # terms a rotation about the origin leaves unchanged: discs on the axis
            inv = (terms.kind == _KINDS["disc"]) & (terms.par[:, 0] == 0) & (terms.par[:, 1] == 0)
            use_var = ~inv
            if not use_var.any():
                return None
            table = rotation_table(terms, use_var, scene.sigma, terms.radius(inv) + S.margin(scene.sigma))
            return cls(scene, len(layers) - 1, terms, use_var, inv, table)
        if isinstance(top.motion, Linear) and nt == 1 and terms.kind[0] == _KINDS["bars"] and top.motion.th == 0:
            if top.motion.vy != 0 or top.motion.vx == 0:
                return None
            return cls(scene, len(layers) - 1, terms, np.ones(1, bool), np.zeros(1, bool), None)
        return None

    def _bars_exposure(self, t0, t1, region, tol, base, known):
        """Bars translating across themselves: per-column weights, then one matrix product for all pixels.

        The coverage c(x, t) does not depend on y, and the texture seen at a pixel is
        m + Re sum_k A_k(x, y) exp(-2 pi i (g_k . v) (t - t_m)) with A_k(x, y) = w_k exp(2 pi i g_k . ((x, y) - p_m)),
        so the exposure is B + [(m - B) W_0(x) + Re sum_k A_k(x, y) W_k(x)] / T with the per-column integrals
        W_0 = int c dt and W_k = int c exp(-2 pi i (g_k . v)(t - t_m)) dt, computed by composite Gauss-Legendre
        (8 nodes per panel) on P and 2P panels until they agree (the error estimate); no texture interpolation.
        """
        sc = self.scene
        layer = sc.layers[self.li]
        motion = layer.motion
        vel = motion.velocity(t0, t1)
        if vel is None:
            return None
        vx = float(vel[0])
        r0, r1, c0, c1 = region
        h, w = r1 - r0, c1 - c0
        rr, cc = np.nonzero(~known)
        if rr.size == 0:
            return np.zeros((h, w)), np.zeros((h, w), int), True
        bars = self.terms.leaves[0][0]
        dur = t1 - t0
        tm = 0.5 * (t0 + t1)
        pmx, pmy, _ = (float(a) for a in motion.pose_from(t0, np.float64(tm)))
        cols = np.unique(cc)
        x = cols + c0 + 0.5  # (ncol,)
        tex = layer.texture
        flat = isinstance(tex, FlatTexture)
        if flat:
            nu = np.zeros(0)
        else:
            nu = tex.freqs[:, 0] * vx  # g . v (cycles/s); theta = 0: g = f
        gx, gw = np.polynomial.legendre.leggauss(8)

        def weights(P):
            edges = t0 + dur * np.arange(P + 1) / P
            ts = (0.5 * (edges[:-1] + edges[1:]))[:, None] + (0.5 * dur / P) * gx[None, :]
            ws = np.broadcast_to((0.5 * dur / P) * gw, ts.shape)
            ts, ws = ts.ravel(), ws.ravel()
            c = bars.coverage(x[:, None] - (pmx + vx * (ts[None, :] - tm)), 0.0, sc.sigma)  # (ncol, nodes)
            w0 = c @ ws
            wk = (c * ws) @ np.exp(-2j * np.pi * np.outer(ts - tm, nu)) if nu.size else np.zeros((x.size, 0))
            return w0, wk

        gain = None if flat else psf_gain(tex.freqs, sc.sigma)
        amp = None if flat else np.abs(tex.coef) * gain[:, None]  # (K, C)
        bvals = self.background(region)[rr, cc]  # (N, C)
        dmax = float(np.abs(np.asarray(tex.mean)[None, :] - bvals).max())
        P = max(2, int(math.ceil(abs(vx) * dur / sc.SAMPLE_STEP)))
        w0, wk = weights(P)
        ok = False
        while P <= (1 << 14):
            w0b, wkb = weights(2 * P)
            est = dmax * np.abs(w0b - w0)
            if wk.shape[1]:
                est = est + np.abs(wkb - wk) @ amp.max(axis=1)
            est = est / dur + 1e-12  # float64 rounding of the sums
            w0, wk, P = w0b, wkb, 2 * P
            if est.max() <= tol / 2:
                ok = True
                break
        ci = np.searchsorted(cols, cc)
        C = sc.channels
        val = (np.asarray(tex.mean, float)[None, :] - bvals) * w0[ci][:, None]
        if not flat:
            # A_k(x, y) W_k(x) summed over k, separably: Re[(exp(2 pi i g_y (y - pmy)))_(y,k) @ (w_k e_x W_k)_(k,x)]
            ys = np.unique(rr)
            ey = np.exp(2j * np.pi * np.outer(ys + r0 + 0.5 - pmy, tex.freqs[:, 1]))  # (ny, K)
            ex = np.exp(2j * np.pi * np.outer(tex.freqs[:, 0], x - pmx)) * wk.T  # (K, ncol)
            yi = np.searchsorted(ys, rr)
            for ch in range(C):
                grid = (ey @ ((tex.coef[:, ch] * gain)[:, None] * ex)).real  # (ny, ncol)
                val[:, ch] += grid[yi, ci]
        base[rr, cc] = bvals + val / dur
        e = np.zeros((h, w))
        e[rr, cc] = est[ci]
        samp = np.zeros((h, w), int)
        samp[rr, cc] = 12 * P  # Gauss-Legendre nodes of the last two rules (8 P and 4 P per column)
        return e, samp, ok

    def background(self, region):
        """Composite of the static layers below the moving one on ``region``: (h, w, C) (full frame cached)."""
        if self._bg is None:
            sc = self.scene
            full = (0, sc.height, 0, sc.width)
            ts = np.zeros(1)
            out = None
            for li, layer in enumerate(sc.layers[: self.li]):
                if layer.shape is None:
                    _, tex = sc._layer_values(li, layer, ts, full)
                    out = np.array(tex[0])
                    continue
                sub = sc._sub(layer, *layer.motion.pose(ts)[:2], full)
                if sub is None:
                    continue
                cov, tex = sc._layer_values(li, layer, ts, sub)
                a0, a1, b0, b1 = sub
                view = out[a0:a1, b0:b1]
                view += cov[0][..., None] * (tex[0] - view)
            self._bg = out
        r0, r1, c0, c1 = region
        return self._bg[r0:r1, c0:c1]

    def exposure(self, t0, t1, region, tol, base, known):
        """Fill the unknown pixels of ``base`` (h, w, C); returns (err, samples, converged) or None."""
        if self.table is None:  # bars translating across themselves
            return self._bars_exposure(t0, t1, region, tol, base, known)
        sc = self.scene
        layer = sc.layers[self.li]
        motion = layer.motion
        sigma = sc.sigma
        r0, r1, c0, c1 = region
        dur = t1 - t0
        rr, cc = np.nonzero(~known)
        if rr.size == 0:
            return np.zeros(known.shape), np.zeros(known.shape, int), True
        x = cc + c0 + 0.5
        y = rr + r0 + 0.5
        tab = self.table
        # ---- motion over the window
        smooth = motion.smoothness(t0, t1)
        if smooth is None:
            return None
        omega, qrate, breaks = smooth
        ax, ay = motion.cx, motion.cy
        rho = np.hypot(x - ax, y - ay)
        inside = rho < tab.extent
        rmax = float(rho[inside].max()) if inside.any() else 0.0
        vmax = omega * rmax
        step = sc.SAMPLE_STEP
        n0 = panels_for(vmax, dur, step)
        nf = min(MAX_GRID, n0 << EXTRA_LEVELS)
        tf = t0 + dur * np.arange(nf + 1) / nf
        tf[-1] = t1
        ptx, pty, th = motion.pose(tf)
        ptx, pty = np.asarray(ptx, float), np.asarray(pty, float)
        dth = np.diff(th)
        dth -= 2 * np.pi * np.round(dth / (2 * np.pi))  # the fan's angle is reduced modulo 2 pi per cycle
        thu = np.concatenate([[0.0], np.cumsum(dth)])
        dirn = 1 if thu[-1] >= 0 else -1
        if np.any(dirn * dth < -1e-12):
            return None  # not monotone
        tau = np.maximum.accumulate(dirn * thu)  # angle travelled
        s0 = float(th[0])
        th = np.asarray(th, float)
        cth, sth = np.cos(th), np.sin(th)
        # ---- texture panels and nodes
        tex = layer.texture
        flat = isinstance(tex, FlatTexture)
        tol_tex, tol_cov = tol / 4, tol / 2
        pieces = np.concatenate([[t0], [b for b in breaks if t0 < b < t1], [t1]])
        lens = np.diff(pieces)
        if flat:
            n, qs = 1, np.ones(lens.size, int)
            amp = None
        else:
            gain = psf_gain(tex.freqs, sigma)
            amp = np.abs(tex.coef) * gain[:, None]  # (K, C)
            fabs = np.hypot(tex.freqs[:, 0], tex.freqs[:, 1])
            Bmax = touchard(2 * np.pi * fabs * rmax, 2 * max(NODE_COUNTS))
            choice = None
            for nn in NODE_COUNTS:
                qs = []
                for L in lens:
                    q = 1
                    while self._tex_bound(nn, L / q, Bmax, amp, omega, qrate, True) > tol_tex:
                        q *= 2
                        if q * nn > MAX_NODES:
                            break
                    qs.append(q)
                J = nn * sum(qs)
                # per pixel: J texture nodes (K complex products each), J x nn Legendre coefficients, and
                # an nn-term Legendre sum per coverage sample (about SAMPLES_GUESS of them)
                cost = J * (4 * tex.freqs.shape[0] + nn) + SAMPLES_GUESS * 3 * nn
                if choice is None or cost < choice[0]:
                    choice = (cost, nn, qs)
            _, n, qs = choice
            qs = np.array(qs)
            if n * qs.sum() > MAX_NODES:
                return None
        pa = np.concatenate([a + (b - a) * np.arange(q) / q for a, b, q in zip(pieces[:-1], pieces[1:], qs, strict=True)])
        pb = np.concatenate([a + (b - a) * np.arange(1, q + 1) / q for a, b, q in
                             zip(pieces[:-1], pieces[1:], qs, strict=True)])
        pb[-1] = t1
        Q = pa.size
        pan_of = np.clip(np.searchsorted(pa, tf, side="right") - 1, 0, Q - 1).astype(np.int64)
        xloc = np.clip((2 * tf - pa[pan_of] - pb[pan_of]) / (pb[pan_of] - pa[pan_of]), -1.0, 1.0)
        if n == 1:
            gx, gw = np.zeros(1), np.array([2.0])
        else:
            gx, gw = np.polynomial.legendre.leggauss(n)
        P = np.polynomial.legendre.legvander(gx, n - 1)  # (n nodes, n degrees)
        Mleg = ((2 * np.arange(n) + 1) / 2)[:, None] * (gw[:, None] * P).T
        C = sc.channels
        if flat:
            tmean = np.broadcast_to(tex.mean, (C,)).astype(float)
            UW = np.zeros((1, 1, C, 1), np.complex128)
            VT = np.zeros((1, 1, 1), np.complex128)
            ridx = np.zeros(x.size, np.int64)
            cidx = np.zeros(x.size, np.int64)
            tex_int = tex_gl = np.zeros(1)
            d_tex = 1.0
        else:
            from ._kernels import texture_tables

            tn = ((pa + pb) / 2)[:, None] + ((pb - pa) / 2)[:, None] * gx[None, :]
            ntx, nty, nth = motion.pose(tn.ravel())
            rlo, rhi = int(rr.min()), int(rr.max()) + 1
            clo, chi = int(cc.min()), int(cc.max()) + 1
            J = tn.size
            UW, VT = texture_tables(tex.freqs[:, 0].copy(), tex.freqs[:, 1].copy(),
                                    np.ascontiguousarray(tex.coef * gain[:, None]),
                                    _vec(nth, J), _vec(ntx, J), _vec(nty, J),
                                    float(c0 + clo) + 0.5, chi - clo, float(r0 + rlo) + 0.5, rhi - rlo)
            ridx = (rr - rlo).astype(np.int64)
            cidx = (cc - clo).astype(np.int64)
            tmean = tex.mean.astype(float)
            L = float(np.max(pb - pa))
            d_tex = max(rmax, 1e-9) / 64  # bounds on a radius grid (they grow with the radius)
            rg = d_tex * np.arange(65)
            Bg = touchard(2 * np.pi * fabs[None, :] * rg[:, None], 2 * n)
            tex_int = np.broadcast_to(self._tex_bound(n, L, Bg, amp, omega, qrate, True), rg.shape).copy()
            tex_gl = np.broadcast_to(self._tex_bound(n, L, Bg, amp, omega, qrate, False), rg.shape).copy()
        bvals = self.background(region)[rr, cc].astype(float)
        turns = tau[-1] / (2 * np.pi) + 1
        max_runs = int(2 * (tab.max_changes + 2) * (turns + 1)) + 8
        terms = self.terms
        N = x.size
        out = np.empty((N, C))
        res = np.empty((3, N))
        scal = np.array([ax, ay, sigma, True, tab.d_band, tab.band_lo, dirn, s0, 0.0, 0.0, n, flat,
                         dur / nf, omega, 0.0, step, tol_cov, d_tex, 2.0 * math.exp(-CUT**2 / 2), max_runs,
                         bool(self.use_inv.any())], float)
        grid = np.vstack([tf, tau, _vec(ptx, tf.size), _vec(pty, tf.size), cth, sth, xloc])
        from ._kernels import rigid_exposure, run_chunks

        run_chunks(rigid_exposure, N, np.vstack([x, y]).astype(float), np.vstack([ridx, cidx]).astype(np.int64),
                   np.ascontiguousarray(bvals), terms.packed(self.use_var, self.use_inv), terms.par, terms.E,
                   np.vstack([tab.band_off, tab.band_m]), np.vstack([tab.band_cell, tab.band_period]),
                   np.vstack([tab.cell_state, tab.dist_up, tab.dist_dn]), tab.lines, grid, pan_of,
                   np.vstack([pa, pb]), Mleg, tmean, UW, VT, np.vstack([tex_int, tex_gl]), scal, out, res)
        err, ns, conv = res[0], res[1].astype(int), res[2] > 0.5
        base[rr, cc] = out
        e = np.zeros(known.shape)
        e[rr, cc] = err
        samp = np.zeros(known.shape, int)
        samp[rr, cc] = ns
        return e, samp, bool(conv.all())

    @staticmethod
    def _tex_bound(n, L, B, amp, omega, qrate, interp):
        """A-priori bound of the texture's interpolation (or Gauss-Legendre) error on a panel of length L.

        :func:`derivative_bound` with Touchard values ``B`` (..., K, >= 2n + 1) at the radii of interest.
        """
        m = n if interp else 2 * n
        if omega == 0 and qrate == 0:
            return np.zeros(B.shape[:-2])
        bound = derivative_bound(m, amp, B, omega * L, qrate * L)
        return bound * (_interp_factor(n) if interp else _gl_factor(n))
