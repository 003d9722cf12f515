"""Adaptive time integration of rendered frames (Romberg over a region quadtree).

The exposure of a scene without a closed form is the time average of its
rendered image over ``[t0, t1]``. This module computes it per pixel by
Romberg integration (trapezoid rule on 2^k panels, Richardson-extrapolated
up to ``depth`` columns), doubling the panel count until the estimated
error of every pixel is below ``tol``:

    error estimate = |R(k, j) - R(k-1, j')|   (successive diagonal entries)

This is conservative for any convergence order p >= 1 once the integrand is
resolved (the true error of the newer entry is about estimate / (2^p - 1)).
Resolution is enforced up front: the first level already has at least one
sample per ``step`` pixels of image motion (``n_min``, from the scene's speed
bound), so that no edge or particle can pass a pixel between two samples
unseen and fool the estimate.

Regions that have converged stop; regions that have not are split into
quadrants (down to ``min_tile`` pixels) where that is cheaper by a simple
cost model (a call costs CALL_PIXELS plus one unit per pixel and sample), so
that only the pixels that need many samples (moving edges) get them. Each
region renders all the new times of a level in one vectorised call.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

#: Elements (samples x pixels x channels) rendered per call, bounding memory.
CHUNK = 1 << 21
#: Extra pixels worth rendering to save one render call (see :func:`merge_rects`).
MERGE_PIXELS = 8192
#: The fixed cost of a render call, in pixel-samples (see :func:`_plan`).
CALL_PIXELS = 4096


def panels_for(speed: float, duration: float, step: float) -> int:
    """Smallest power-of-two panel count (>= 1) with at most ``step`` px of motion per panel."""
    need = max(1.0, abs(speed) * abs(duration) / max(step, 1e-9))
    return 1 << max(0, math.ceil(math.log2(need) - 1e-12))


def _render_times(render, ts, region, channels):
    r0, r1, c0, c1 = region
    per = max(1, (r1 - r0) * (c1 - c0) * channels)
    step = max(1, CHUNK // per)
    acc = None
    for i in range(0, len(ts), step):
        block = render(ts[i : i + step], region)
        s = block.sum(axis=0)
        acc = s if acc is None else acc + s
    return acc


def adaptive_average(
    render: Callable[[np.ndarray, tuple[int, int, int, int]], np.ndarray],
    t0: float,
    t1: float,
    region: tuple[int, int, int, int],
    channels: int,
    *,
    tol: float,
    n_min: int = 2,
    max_panels: int = 1 << 15,
    min_tile: int = 16,
    depth: int = 4,
    out: np.ndarray,
    err: np.ndarray,
    samples: np.ndarray,
    origin: tuple[int, int] = (0, 0),
    known: np.ndarray | None = None,
) -> bool:
    """Fill ``out`` with the time average over ``[t0, t1]`` of ``render`` on ``region``.

    Parameters
    ----------
    render : callable
        ``render(ts, (r0, r1, c0, c1))`` -> ndarray of shape (len(ts), r1 - r0, c1 - c0, channels):
        the instantaneous image at each time ``ts`` (seconds) on rows r0:r1, columns c0:c1.
    t0, t1 : float
        Window in seconds, ``t1 > t0``.
    region : tuple of int
        (r0, r1, c0, c1) in frame pixels.
    channels : int
        Channels of the rendered image.
    tol : float
        Target absolute error per pixel (intensity units of the average).
    n_min : int
        Panels of the first level (a power of two; see :func:`panels_for`).
    max_panels : int
        Give up refining beyond this panel count (the error then stays recorded).
    min_tile : int
        Regions are not split below this size in pixels.
    depth : int
        Richardson columns (order h^(2 depth) on smooth integrands).
    out : ndarray of shape (H, W, channels)
        Written at ``region`` minus ``origin``.
    err, samples : ndarray of shape (H, W)
        Estimated absolute error (float) and number of time samples (int) per pixel, written likewise.
    origin : tuple of int
        (row, column) of ``out[0, 0]`` in frame pixels.
    known : ndarray of bool, shape (H, W), optional
        Pixels of ``out`` that already hold an exact value: they neither need to
        converge nor get overwritten.

    Returns
    -------
    bool
        True when every pixel met ``tol``.
    """
    dur = t1 - t0
    orow, ocol = origin
    n0 = min(max(1, int(n_min)), max(1, max_panels // 2))
    ok = True

    def sl(reg):
        r0, r1, c0, c1 = reg
        return slice(r0 - orow, r1 - orow), slice(c0 - ocol, c1 - ocol)

    def finish(reg, value, est, n):
        s = sl(reg)
        if known is None:
            out[s] = value
            err[s] = est
            samples[s] = n + 1
        else:
            todo = ~known[s]
            out[s][todo] = value[todo]
            err[s][todo] = est[todo]
            samples[s][todo] = n + 1

    # level 0: trapezoid on n0 panels, on the parts of the region that hold unknown pixels
    ts = t0 + dur * np.arange(n0 + 1) / n0
    wts = np.ones(n0 + 1)
    wts[0] = wts[-1] = 0.5
    r0, r1, c0, c1 = region
    if known is None:
        parts = [(region, True)]
    else:
        _, parts = _plan(region, known[sl(region)], n0 + 1, min_tile)
    stack = []
    for reg, todo in parts:
        if not todo:
            continue
        first = None
        per = max(1, (reg[1] - reg[0]) * (reg[3] - reg[2]) * channels)
        step = max(1, CHUNK // per)
        for i in range(0, n0 + 1, step):
            block = render(ts[i : i + step], reg)
            s = np.einsum("t,t...->...", wts[i : i + step], block)  # not tensordot: BLAS threads cost more here
            first = s if first is None else first + s
        stack.append((reg, n0, [first / n0]))
    while stack:
        reg, n, row = stack.pop()
        h = dur / n
        mids = t0 + h * (np.arange(n) + 0.5)
        tnew = 0.5 * (row[0] + _render_times(render, mids, reg, channels) / n)
        new = [tnew]
        for j in range(1, min(len(row), depth) + 1):
            new.append(new[j - 1] + (new[j - 1] - row[j - 1]) / (4.0**j - 1.0))
        est = np.abs(new[-1] - row[-1]).max(axis=-1)
        n2 = 2 * n
        conv = est <= tol
        if known is not None:
            conv |= known[sl(reg)]
        if conv.all():
            finish(reg, new[-1], est, n2)
            continue
        if n2 >= max_panels:
            finish(reg, new[-1], est, n2)
            ok = False
            continue
        _, parts = _plan(reg, conv, n2, min_tile)
        r0, c0 = reg[0], reg[2]
        if len(parts) == 1 and parts[0] == reg:
            stack.append((reg, n2, new))
            continue
        for sub, todo in parts:
            part = (slice(sub[0] - r0, sub[1] - r0), slice(sub[2] - c0, sub[3] - c0))
            if todo:
                stack.append((sub, n2, [x[part].copy() for x in new]))
            else:
                finish(sub, new[-1][part], est[part], n2)
    return ok


def _plan(reg, conv, nt, min_tile):
    """Cheapest way to render the next ``nt`` samples of the unconverged pixels of ``reg``.

    Cost model: CALL_PIXELS + pixels x nt per render call. Either render the
    region whole, or split it into quadrants (converged ones are finished) and
    plan each. Returns (cost, [(sub-region, still to refine?), ...]).
    """
    r0, r1, c0, c1 = reg
    hh, ww = r1 - r0, c1 - c0
    whole = CALL_PIXELS + hh * ww * nt
    if hh <= min_tile and ww <= min_tile:
        return whole, [(reg, True)]
    rs = [r0, r0 + hh // 2, r1] if hh > min_tile else [r0, r1]
    cs = [c0, c0 + ww // 2, c1] if ww > min_tile else [c0, c1]
    cost, parts = 0, []
    for a in range(len(rs) - 1):
        for b in range(len(cs) - 1):
            sub = (rs[a], rs[a + 1], cs[b], cs[b + 1])
            sc = conv[rs[a] - r0 : rs[a + 1] - r0, cs[b] - c0 : cs[b + 1] - c0]
            if sc.all():
                parts.append((sub, False))
                continue
            c, p = _plan(sub, sc, nt, min_tile)
            cost += c
            parts += p
            if cost >= whole:
                return whole, [(reg, True)]
    return cost, parts


def unknown_rects(known: np.ndarray, origin: tuple[int, int], tile: int = 32) -> list[tuple[int, int, int, int]]:
    """Rectangles (r0, r1, c0, c1), in frame pixels, covering every False pixel of ``known``.

    The mask is cut into bands of ``tile``-pixel tiles (rows of tiles, or
    columns of tiles, whichever covers less area, e.g. columns for vertical
    bars); within a band, runs of consecutive tiles holding unknown pixels
    become one rectangle, trimmed to the unknown pixels' extent (few
    rectangles: few vectorised render calls).
    """
    by_rows = _band_rects(known, origin, tile)
    by_cols = [(a, b, c, d) for c, d, a, b in _band_rects(known.T, origin[::-1], tile)]
    cost = [sum(_area(r) + MERGE_PIXELS for r in rs) for rs in (by_rows, by_cols)]
    return merge_rects(by_rows if cost[0] <= cost[1] else by_cols)


def _band_rects(known, origin, tile):
    orow, ocol = origin
    h, w = known.shape
    out = []
    for r in range(0, h, tile):
        band = ~known[r : r + tile]
        cols = band.any(axis=0)
        if not cols.any():
            continue
        tiles = np.add.reduceat(cols, np.arange(0, w, tile)) > 0
        c = 0
        nt = tiles.size
        while c < nt:
            if not tiles[c]:
                c += 1
                continue
            e = c
            while e + 1 < nt and tiles[e + 1]:
                e += 1
            a, b = c * tile, min(w, (e + 1) * tile)
            sub = band[:, a:b]
            rr = np.flatnonzero(sub.any(axis=1))
            cc = np.flatnonzero(sub.any(axis=0))
            out.append((int(orow + r + rr[0]), int(orow + r + rr[-1] + 1), int(ocol + a + cc[0]), int(ocol + a + cc[-1] + 1)))
            c = e + 1
    return out


def _area(r):
    return (r[1] - r[0]) * (r[3] - r[2])


def merge_rects(rects, overhead: int = MERGE_PIXELS):
    """Greedily merge rectangles whose common bounding box wastes fewer than ``overhead`` pixels.

    A render call has a fixed cost worth rendering about that many extra pixels;
    the merged rectangles may overlap (both copies then compute the same values).
    """
    rects = list(rects)
    while len(rects) > 1:
        best = None
        for i in range(len(rects)):
            for j in range(i + 1, len(rects)):
                a, b = rects[i], rects[j]
                box = (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))
                waste = _area(box) - _area(a) - _area(b)
                if waste < overhead and (best is None or waste < best[0]):
                    best = (waste, i, j, box)
        if best is None:
            break
        _, i, j, box = best
        rects = [r for k, r in enumerate(rects) if k not in (i, j)] + [box]
    return rects
