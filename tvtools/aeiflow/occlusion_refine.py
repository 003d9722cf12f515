"""Occlusion-aware post-pass over the AEI solver's result (the ``accurate`` preset).

Why: the solver of Eq. 13 ends, on some texture draws, in a local minimum
where the layers are swapped in the unseen parts of the paths: inside an
object that is seen for the whole exposure (s = 1) w2 is not seen by the
data at all and the TV fills it with a blend of the two motions; with that
blend the covered band in front of the object keeps the object's motion in
w1 (s = 1 there too) instead of the background's (s = the ramp d / v).
Evaluated with the scenes' ground truth, Eq. 13 (data term at the truth's
best s, TV of w1, w2 and s) is lower at the truth than at these results
(translate, all 5 draws; square, the 3 draws where the band is wrong), so
it is a minimisation problem, not the model's preference; but locally the
data term in the band prefers the wrong layer (Eq. 11 compares two surfaces
at the true moment of occlusion), so no pointwise step can leave it.

The pass makes moves the solver cannot make, then re-derives the
displacement fields:

1. :func:`fill_unseen`: where s > ``hi`` the path w2 is unseen and takes
   w1 (where s < 1 - ``hi``, w1 takes w2): a surface that is not occluded
   during the exposure moves the same before and after it.
2. :func:`unreliable`: the pixels where the forward field does not map I1
   onto I2 (3x3 mean of |I1(y) - I2(y + f)| above ``k`` times its median,
   at least ``floor``): the covered bands and the wrong ones, grown by
   ``dilate`` px and moved into B's frame along the gap's path.
3. :func:`block_moves`: the unreliable pixels, cut into ``block`` x
   ``block`` tiles, take per tile the (w1, w2) pair, among the tile's own
   values and the most common motions in a ring around it (w1's and w2's
   pooled), that minimises Eq. 13 over the tile's window (exact data term
   of Eq. 10 + lam Eq. 11 at the pointwise best s of a grid, plain TV of
   w1, w2 and s); ``sweeps`` passes.
4. the displacement fields by morphing the paths (:func:`.morph.morph_fields`);
5. :func:`verified_fill`: where the forward (backward) field still fails
   the photometric test, the flow of the nearest reliable pixel along a
   geodesic of I1 (I2) (edge cost ``gamma`` |delta I|) replaces it when it
   passes the test there (occluded pixels, which no flow maps, keep theirs).

With a gap longer than :data:`MAX_GAP` the pass only morphs (measured worse on
the occluded pixels with tv-capture's Flea2 timing).

Units: intensities normalised to [0, 1] (as the solver's); flows (dx, dy)
px per long exposure in B's frame (w1, w2), px between the short images
(forward, backward); s and the gaps in long exposures.
"""

from __future__ import annotations

import numpy as np

from .morph import morph_fields, sample

#: Defaults of the pass (measured, docs/AEIFLOW.md "Occlusion post-pass").
HI = 0.8
K_MEDIAN = 2.5
FLOOR = 0.02
DILATE = 2
BLOCK = 24
SWEEPS = 2
RING = 3
MARGIN = 4
NCAND = 2
NK = 32
GAMMA = 3000.0
#: Longest gap (long exposures) at which the pass runs; beyond it :func:`refine` only morphs. Measured through
#: tv-capture's alternate program (Flea2 timing, tau1 = 0.76, tau2 = 0.09; square, 3 draws): all pixels
#: 1.09 / 1.11 / 1.33 -> 0.95 / 1.09 / 1.25 px, but occluded 9.1 / 13.0 / 10.5 -> 12.8 / 12.6 / 14.1 px.
MAX_GAP = 0.05


def fill_unseen(w1: np.ndarray, w2: np.ndarray, s: np.ndarray, hi: float = HI):
    """(w1, w2) copies with w2 := w1 where s > hi and w1 := w2 where s < 1 - hi."""
    w1 = np.array(w1, np.float32, copy=True)
    w2 = np.array(w2, np.float32, copy=True)
    late = s > hi
    early = s < 1.0 - hi
    w2[late] = w1[late]
    w1[early] = w2[early]
    return w1, w2


def photometric_residual(src: np.ndarray, dst: np.ndarray, flow: np.ndarray):
    """(3x3 mean of |src(y) - dst(y + flow(y))|, mask of targets outside the image)."""
    from scipy.ndimage import uniform_filter

    h, w = src.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    tx = xx + flow[..., 0]
    ty = yy + flow[..., 1]
    outside = (tx < -0.5) | (tx > w - 0.5) | (ty < -0.5) | (ty > h - 0.5)
    r = np.abs(src.astype(np.float32) - sample(dst, tx, ty))
    return uniform_filter(r, 3, mode="nearest"), outside


def unreliable(src: np.ndarray, dst: np.ndarray, flow: np.ndarray, k: float = K_MEDIAN,
               floor: float = FLOOR) -> tuple[np.ndarray, float]:
    """Pixels of ``src``'s grid whose ``flow`` does not map ``src`` onto
    ``dst`` (residual above max(k median, floor); targets outside the image
    are not judged), and that threshold."""
    r, outside = photometric_residual(src, dst, flow)
    m = max(k * float(np.median(r)), floor)
    return (r > m) & ~outside, m


def _tv(u: np.ndarray) -> float:
    """Isotropic TV with forward differences (the solver's discretisation), summed."""
    gx = np.zeros_like(u)
    gy = np.zeros_like(u)
    gx[:, :-1] = u[:, 1:] - u[:, :-1]
    gy[:-1] = u[1:] - u[:-1]
    return float(np.hypot(gx, gy).sum())


def _motions(vals: np.ndarray, n: int) -> list[np.ndarray]:
    """The ``n`` most common motions among ``vals`` (N, 2), binned to 1 px, each the median of its bin."""
    key = np.rint(vals).astype(np.int64)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    return [np.median(vals[inv == i], axis=0).astype(np.float32) for i in np.argsort(-cnt, kind="stable")[:n]]


def block_moves(img1, img2, blur, w1, w2, s, mask, tau1, tau2, p, kernels: str = "numba", block: int = BLOCK,
                sweeps: int = SWEEPS, ring: int = RING, margin: int = MARGIN, ncand: int = NCAND, nk: int = NK,
                stagger: bool = False):
    """Step 3 of the module docstring. ``img1``, ``img2``: (H, W, 3) with
    gradients (:func:`.pyramid.with_gradient`); ``blur`` (H, W); ``w1``,
    ``w2`` (H, W, 2), ``s`` (H, W) in B's frame; ``mask``: the pixels that
    may move; ``p``: :class:`.params.Params` (alpha, beta, lam, eps,
    spacing). Returns new (w1, w2, s) and the number of tiles that moved."""
    from scipy.ndimage import binary_dilation, find_objects

    from .solver import TILE, backend

    K = backend(kernels)
    h, w = s.shape
    w1 = np.array(w1, np.float32, copy=True)
    w2 = np.array(w2, np.float32, copy=True)
    s = np.array(s, np.float32, copy=True)
    if not mask.any():
        return w1, w2, s, 0
    yy, xx = np.mgrid[0:h, 0:w]
    sk = (np.arange(nk + 1) / nk).astype(np.float32)
    table = np.zeros((h, w, nk + 1), np.float32)
    bl = np.ascontiguousarray(blur, np.float32)
    moved = 0
    for sweep in range(sweeps):
        off = block // 2 if stagger and sweep % 2 else 0
        nbx = (w + off + block - 1) // block + 1
        lab = np.where(mask, ((yy + off) // block) * nbx + (xx + off) // block + 1, 0)
        for k, sl in ((k, sl) for k, sl in enumerate(find_objects(lab), start=1) if sl is not None):
            comp = lab == k
            y0, y1 = max(sl[0].start - margin, 0), min(sl[0].stop + margin, h)
            x0, x1 = max(sl[1].start - margin, 0), min(sl[1].stop + margin, w)
            win = (slice(y0, y1), slice(x0, x1))
            border = binary_dilation(comp, iterations=ring) & ~comp
            if not border.any():
                continue
            cands = _motions(np.concatenate([w1[border], w2[border]]), ncand)
            active = np.zeros(((h + TILE - 1) // TILE, (w + TILE - 1) // TILE), np.uint8)
            active[y0 // TILE:(y1 - 1) // TILE + 1, x0 // TILE:(x1 - 1) // TILE + 1] = 1
            cw = comp[win]
            best = None
            for c1 in [None, *cands]:
                for c2 in [None, *cands]:
                    a1 = w1.copy() if c1 is not None else w1
                    a2 = w2.copy() if c2 is not None else w2
                    if c1 is not None:
                        a1[comp] = c1
                    if c2 is not None:
                        a2[comp] = c2
                    K.aei_s_table(img1, img2, bl, *(np.ascontiguousarray(a[..., j]) for a in (a1, a2) for j in (0, 1)),
                                  tau1, tau2, p.spacing, p.lam, p.eps, active, table)
                    t = table[win]
                    sw = s[win].copy()
                    sw[cw] = sk[np.argmin(t[cw], axis=1)]
                    ki = np.clip(np.rint(sw * nk).astype(np.int64), 0, nk)
                    e = float(np.take_along_axis(t, ki[..., None], 2).sum())
                    e += p.alpha * sum(_tv(np.ascontiguousarray(a[win][..., j])) for a in (a1, a2) for j in (0, 1))
                    e += p.beta * _tv(sw)
                    if best is None or e < best[0]:
                        best = (e, c1, c2, sw)
            _, c1, c2, sw = best
            if c1 is not None or c2 is not None:
                if c1 is not None:
                    w1[comp] = c1
                if c2 is not None:
                    w2[comp] = c2
                s[win][cw] = sw[cw]
                moved += 1
    return w1, w2, s, moved


def geodesic_source(img: np.ndarray, bad: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """For every pixel, the flat index of the nearest pixel outside ``bad``
    along 8-connected paths of cost |step| + gamma |I(q) - I(p)| (Dijkstra,
    scipy); -1 where none is reachable (all bad)."""
    from scipy import sparse
    from scipy.sparse.csgraph import dijkstra

    h, w = img.shape
    g = img.astype(np.float64)
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, costs = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ya, yb = slice(0, h - dy), slice(dy, h)
        xa, xb = slice(max(0, -dx), w - max(0, dx)), slice(max(0, dx), w - max(0, -dx))
        rows.append(idx[ya, xa].ravel())
        cols.append(idx[yb, xb].ravel())
        costs.append((np.hypot(dx, dy) + gamma * np.abs(g[ya, xa] - g[yb, xb])).ravel())
    graph = sparse.coo_matrix((np.concatenate(costs) + 1e-9, (np.concatenate(rows), np.concatenate(cols))),
                              shape=(h * w, h * w)).tocsr()
    good = np.flatnonzero(~bad.ravel())
    if good.size == 0:
        return np.full(h * w, -1, np.int64)
    _, _, src = dijkstra(graph, directed=False, indices=good, min_only=True, return_predecessors=True)
    return src.astype(np.int64)


def verified_fill(src: np.ndarray, dst: np.ndarray, flow: np.ndarray, k: float = K_MEDIAN, floor: float = FLOOR,
                  gamma: float = GAMMA) -> tuple[np.ndarray, np.ndarray]:
    """Step 5: (new flow, pixels replaced). A pixel whose ``flow`` fails
    the photometric test (:func:`unreliable`) takes the flow of its
    geodesic nearest reliable pixel in ``src`` when that flow passes the
    test (below the same threshold) at the pixel."""
    bad, m = unreliable(src, dst, flow, k, floor)
    if not bad.any():
        return flow, bad
    srcidx = geodesic_source(src, bad, gamma)
    flat = flow.reshape(-1, 2)
    cand = np.where((srcidx >= 0)[:, None], flat[np.maximum(srcidx, 0)], flat).reshape(flow.shape)
    r2, _ = photometric_residual(src, dst, cand)
    take = bad & (r2 < m)
    return np.where(take[..., None], cand, flow).astype(np.float32), take


def _to_long_frame(mask: np.ndarray, w1: np.ndarray, tau1: float) -> np.ndarray:
    """A mask on I1's grid moved to B's frame: B-pixel x looks at x - tau1 w1(x) in I1 (nearest)."""
    if tau1 == 0:
        return mask
    h, w = mask.shape
    yy, xx = np.mgrid[0:h, 0:w]
    x = np.clip(np.rint(xx - tau1 * w1[..., 0]), 0, w - 1).astype(np.intp)
    y = np.clip(np.rint(yy - tau1 * w1[..., 1]), 0, h - 1).astype(np.intp)
    return mask[y, x]


def refine(i1, blur, i2, w1, w2, s, tau1: float, tau2: float, p, kernels: str = "numba", hi: float = HI,
           k: float = K_MEDIAN, floor: float = FLOOR, dilate: int = DILATE, block: int = BLOCK,
           sweeps: int = SWEEPS, gamma: float = GAMMA, stagger: bool = False, ncand: int = NCAND,
           max_gap: float = MAX_GAP):
    """The whole pass (module docstring): normalised (H, W) ``i1``,
    ``blur``, ``i2``; the solver's ``w1``, ``w2`` (H, W, 2) and ``s``;
    the gaps; the solver's :class:`.params.Params`. Returns (w1, w2, s,
    forward, backward). With a gap longer than ``max_gap`` long exposures
    only the morph (:data:`MAX_GAP`)."""
    from scipy.ndimage import binary_dilation

    from . import pyramid as pyr

    a = np.ascontiguousarray(i1, np.float32)
    c = np.ascontiguousarray(i2, np.float32)
    if max(tau1, tau2) > max_gap:
        return (w1, w2, s, *morph_fields(a, c, w1, w2, s, tau1, tau2))
    fw, _ = morph_fields(a, c, w1, w2, s, tau1, tau2)
    bad, _ = unreliable(a, c, fw, k, floor)
    if dilate:
        bad = binary_dilation(bad, iterations=dilate)
    v1, v2 = fill_unseen(w1, w2, s, hi)
    bad = _to_long_frame(bad, v1, tau1)
    v1, v2, s2, _ = block_moves(pyr.with_gradient(a), pyr.with_gradient(c), blur, v1, v2, s, bad, tau1, tau2, p,
                                kernels, block=block, sweeps=sweeps, stagger=stagger, ncand=ncand)
    fw, bw = morph_fields(a, c, v1, v2, s2, tau1, tau2)
    fw, _ = verified_fill(a, c, fw, k, floor, gamma)
    bw, _ = verified_fill(c, a, bw, k, floor, gamma)
    return v1, v2, s2, fw, bw
