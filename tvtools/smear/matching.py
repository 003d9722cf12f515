"""Blob tracking by rotated-template normalised cross-correlation (paper 003, Sec. 2.2, Eq. 4).

Each blob b of frame i is rotated by one angle per blob of frame i + 1 (the
difference of their moment orientations) and by none, and every rendition
is matched, at every translation, against the moving image of frame i + 1
(its moving pixels, zero elsewhere); the best score gives the blob's rigid
motion. Then the angle is refined by a local search (halving steps from 4
degrees), each step re-matching the translation near the best one.

Scores: ``ncc="zero-mean"`` (default) removes the means of template and
window before Eq. 4 (the usual normalised cross-correlation; a placement on
a flat bright area then scores low), ``ncc="plain"`` is Eq. 4 as printed.
Windows are the template's bounding box; the template is zero outside the
blob, as the moving image is outside moving pixels, so the silhouette
counts as much as the texture. Sub-pixel translation from a parabola
through the peak and its neighbours.

Coordinates: x column, y row (down), pixels; angles radians, positive
clockwise on screen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .blobs import Blob

#: coarse-to-fine search: coarse maxima scoring more than this below the best are not refined
PEAK_DROP = 0.3
#: the default reduction of the coarse-to-fine search (1: none)
COARSE = 2
#: coarse maxima refined at full resolution
PEAKS = 3


@dataclass
class Rigid:
    """A rigid motion: x' = R(phi) (x - c) + c', c = (cx, cy), c' = (tx, ty).

    ``score``: the best normalised cross-correlation (1: perfect)."""

    phi: float
    cx: float
    cy: float
    tx: float
    ty: float
    score: float

    def apply(self, xs, ys):
        c, s = math.cos(self.phi), math.sin(self.phi)
        dx, dy = np.asarray(xs, np.float64) - self.cx, np.asarray(ys, np.float64) - self.cy
        return c * dx - s * dy + self.tx, s * dx + c * dy + self.ty

    def inverse(self, xs, ys):
        c, s = math.cos(self.phi), math.sin(self.phi)
        dx, dy = np.asarray(xs, np.float64) - self.tx, np.asarray(ys, np.float64) - self.ty
        return c * dx + s * dy + self.cx, -s * dx + c * dy + self.cy

    def reversed(self) -> Rigid:
        """The inverse motion, as a Rigid about c'."""
        return Rigid(-self.phi, self.tx, self.ty, self.cx, self.cy, self.score)


def wrap_half_turn(a: float) -> float:
    """Angle folded into (-pi/2, pi/2] (orientations are axes: theta and theta + pi are the same)."""
    return float(a - math.pi * math.ceil((a - math.pi / 2) / math.pi))


def rotated_template(source: np.ndarray, blob: Blob, phi: float, origin=(0, 0),
                     engine: str = "numba") -> tuple[np.ndarray, float, float]:
    """The blob's masked intensities rotated by ``phi`` about its centroid.

    ``source``: the frame's grayscale with every pixel outside this blob set to 0 (or a crop of it whose
    pixel [0, 0] is the image's pixel ``origin`` = (row, column)). Returns (T, oy, ox): the template
    (h, w) float32 and the centroid's position in it (row, column). ``engine``: bilinear sampling by the
    Numba kernel or by scipy.ndimage.map_coordinates (the reference; equal to rounding).
    """
    c, s = math.cos(phi), math.sin(phi)
    cx, cy = float(blob.cx), float(blob.cy)
    dx = blob.xs - cx
    dy = blob.ys - cy
    rx = c * dx - s * dy + cx
    ry = s * dx + c * dy + cy
    # the grid sits on whole image pixels, so that phi = 0 samples the blob exactly (no interpolation)
    x0, x1 = math.floor(rx.min()) - 1, math.ceil(rx.max()) + 1
    y0, y1 = math.floor(ry.min()) - 1, math.ceil(ry.max()) + 1
    if engine == "numpy":
        from scipy import ndimage

        gy, gx = np.mgrid[y0 : y1 + 1, x0 : x1 + 1].astype(np.float64)
        gx -= cx
        gy -= cy
        sx = c * gx + s * gy + cx - origin[1]
        sy = -s * gx + c * gy + cy - origin[0]
        t = ndimage.map_coordinates(source, [sy, sx], order=1, mode="constant", cval=0.0, prefilter=False)
        return t.astype(np.float32), cy - y0, cx - x0
    from ._kernels import rotate_bilinear

    t = np.empty((y1 - y0 + 1, x1 - x0 + 1), np.float32)
    rotate_bilinear(np.ascontiguousarray(source, np.float32), float(y0), float(x0), cx, cy, c, s,
                    float(origin[0]), float(origin[1]), t)
    return t, cy - y0, cx - x0


def rotated_mask(blob: Blob, phi: float, shape, engine: str = "numba") -> np.ndarray:
    """The blob's support rotated like :func:`rotated_template` (same grid ``shape``): bool (h, w)."""
    y0, x0 = int(blob.ys.min()) - 2, int(blob.xs.min()) - 2  # a zero rim: bilinear samples fade out as before
    src = np.zeros((int(blob.ys.max()) - y0 + 3, int(blob.xs.max()) - x0 + 3), np.float32)
    src[blob.ys - y0, blob.xs - x0] = 1.0
    return rotated_template(src, blob, phi, origin=(y0, x0), engine=engine)[0] > 0.5


def _box_sums(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Sums of ``img`` (zero-padded) over every h x w window of a full correlation: shape (H + h - 1, W + w - 1),
    element [i, j] is the window whose top-left pixel is (i - h + 1, j - w + 1)."""
    p = np.pad(img.astype(np.float64), ((h, h - 1), (w, w - 1)))
    ii = p.cumsum(0).cumsum(1)
    return ii[h:, w:] - ii[:-h, w:] - ii[h:, :-w] + ii[:-h, :-w]


def _spectrum(img, fs, cache, key):
    """rfft2 of ``img`` (an array, or a function that makes it: called only when the transform is not cached)
    at size ``fs``, kept in ``cache`` (a dict, or None) under (key, fs)."""
    from scipy import fft as sfft

    k = None if cache is None or key is None else (key, tuple(fs))
    if k is None or k not in cache:
        f = sfft.rfft2(img() if callable(img) else img, fs)
        if k is None:
            return f
        cache[k] = f
    return cache[k]


def _rfft2_small(a, fs):
    """``scipy.fft.rfft2(a, fs)`` of a small array (a template, a mask) zero-padded to ``fs``: the transforms of the
    rows only along a's own rows (the others are zero), then along the columns; the same values, about twice
    as fast for a template of a third of the rows."""
    from scipy import fft as sfft

    return sfft.fft(sfft.rfft(a, n=fs[1], axis=1), n=fs[0], axis=0)


def _irfft2_part(spec, fs, rows, cols):
    """``scipy.fft.irfft2(spec, fs)[rows, cols]``: the inverse transforms along the columns, then along the rows
    wanted only (the same values to rounding, ~1e-12 of their scale)."""
    from scipy import fft as sfft

    return sfft.irfft(sfft.ifft(spec, axis=0)[rows], n=fs[1], axis=1)[:, cols]


def _fft_size(shape, h, w, pad):
    """The transform size of a full correlation of an image ``shape`` with an (h, w) kernel, at least that of
    a (pad[0], pad[1]) one (so that kernels of one blob's rotations share the image's transforms)."""
    from scipy import fft as sfft

    ph, pw = (h, w) if pad is None else (max(h, pad[0]), max(w, pad[1]))
    return [sfft.next_fast_len(shape[0] + ph - 1, True), sfft.next_fast_len(shape[1] + pw - 1, True)]


def ncc_map(image: np.ndarray, template: np.ndarray, *, plain: bool = False, mask=None, cache=None, key=None,
            pad=None, valid: bool = False, engine: str = "numba") -> np.ndarray:
    """Normalised cross-correlation (Eq. 4) of ``template`` at every offset of a full correlation with
    ``image`` (both zero outside): array (H + h - 1, W + w - 1), element [i, j] for the template's
    top-left pixel at (i - h + 1, j - w + 1). ``plain``: Eq. 4 as printed; else zero-mean.

    ``mask`` (h, w) bool: only the template's support counts (masked NCC, Padfield 2010): the window's
    sums run over the pixels under the mask, so the blob's own texture is compared with what the image
    shows under it, whatever surrounds it.

    ``cache`` (dict), ``key`` (hashable: which image this is) and ``pad`` ((h, w) at least): the image's
    transforms are kept and reused by later calls with the same key (the rotations of one template); the
    scores do not change. ``engine``: the scores from the correlations by the Numba kernel or by
    :func:`ncc_finish_reference`.

    ``valid`` (masked only): only the placements wholly inside ``image``, array (H - h + 1, W - w + 1), element
    [i, j] for the template's top-left pixel at (i, j) (:func:`ncc_direct`'s placements): circular correlations
    of the image's size (``pad`` unused), whose wrapped-around sums fall outside these placements; the
    transforms are smaller than a full correlation's by the template's size."""
    from scipy import fft as sfft

    h, w = template.shape
    if valid and mask is not None:
        H, W = image.shape
        full = (H - h + 1, W - w + 1)
        if min(full) < 1:
            return np.zeros((max(full[0], 0), max(full[1], 0)))
        fs = [sfft.next_fast_len(H, True), sfft.next_fast_len(W, True)]
        r0, c0 = h - 1, w - 1  # the valid placements' first index in the circular correlation
    else:
        valid = False
        full = (image.shape[0] + h - 1, image.shape[1] + w - 1)
        fs = _fft_size(image.shape, h, w, pad)
        r0 = c0 = 0
    t = template.astype(np.float64)
    if mask is not None:
        m = np.asarray(mask, np.float64)
        n = float(m.sum())
        if n < 1:
            return np.zeros(full)
        t = t * m
        img = image.astype(np.float64)
        # the three correlations share their transforms: 4 forward and 3 inverse FFTs, not 9 (2 with the
        # image's cached)
        fi = _spectrum(img, fs, cache, None if key is None else (key, "i"))
        fi2 = _spectrum(lambda: img * img, fs, cache, None if key is None else (key, "i2"))
        fm, ft = _rfft2_small(m[::-1, ::-1], fs), _rfft2_small(t[::-1, ::-1], fs)
        win = (slice(r0, r0 + full[0]), slice(c0, c0 + full[1]))
        s1 = _irfft2_part(fi * fm, fs, *win)
        s2 = _irfft2_part(fi2 * fm, fs, *win)
        num = _irfft2_part(fi * ft, fs, *win)
        return _finish(num, s1, s2, float(t.sum()), float((t * t).sum()), n, plain, 1e-6, engine)
    n = float(h * w)
    s1 = _box_sums(image, h, w)
    s2 = _box_sums(np.square(image, dtype=np.float64), h, w)
    fi = _spectrum(image.astype(np.float64), fs, cache, None if key is None else (key, "i"))
    if not plain:
        t = t - t.mean()  # zero-mean template: its sum is 0, the window's mean drops out of the numerator
    num = _irfft2_part(fi * _rfft2_small(t[::-1, ::-1], fs), fs, slice(0, full[0]), slice(0, full[1]))
    return _finish(num, s1, s2, 0.0, float((t * t).sum()), n, plain, 1e-9, engine)


def ncc_finish_reference(num, s1, s2, st: float, stt: float, n: float, plain: bool, rel: float) -> np.ndarray:
    """The NCC scores from the correlations (numpy; :func:`tvtools.smear._kernels.ncc_finish` is the kernel):
    ``num`` = image x template, ``s1`` = image x mask, ``s2`` = image^2 x mask (arrays of one shape), the
    template's sum ``st`` and sum of squares ``stt`` over its ``n`` pixels. Zero-mean: (num - s1 st / n) /
    sqrt((s2 - s1^2 / n) (stt - st^2 / n)); ``plain``: num / sqrt(s2 stt); 0 where the denominator is at most
    ``rel`` times its largest value; clipped to [-1, 1]."""
    if plain:
        den = np.sqrt(np.maximum(s2, 0.0) * stt)
    else:
        num = num - s1 * st / n
        den = np.sqrt(np.maximum(s2 - s1 * s1 / n, 0.0) * max(stt - st * st / n, 0.0))
    tiny = rel * max(float(den.max()), 1e-30)
    out = np.zeros_like(num)
    ok = den > tiny
    out[ok] = num[ok] / den[ok]
    return np.clip(out, -1.0, 1.0)


def _finish(num, s1, s2, st, stt, n, plain, rel, engine):
    """:func:`ncc_finish_reference` or its Numba kernel; ``s2`` is overwritten by the kernel."""
    if engine == "numpy" or num.size == 0:
        return ncc_finish_reference(num, s1, s2, st, stt, n, plain, rel)
    from ._kernels import ncc_finish

    out = np.empty(num.shape, np.float64)
    # s2 (a temporary of the caller's) is overwritten with the denominators
    ncc_finish(num, s1, s2, float(st), float(stt), float(n), bool(plain), float(rel), out)
    return out


def ncc_direct(window: np.ndarray, template: np.ndarray, *, plain: bool = False, mask=None) -> np.ndarray:
    """The same scores as :func:`ncc_map`, computed directly, at every placement of ``template`` (h, w)
    wholly inside ``window`` (H, W): array (H - h + 1, W - w + 1), element [i, j] for the template's
    top-left pixel at (i, j). Cheaper than FFTs for the few placements of a local search (a +-3 px
    search: 49 dot products of the template's size)."""
    from numpy.lib.stride_tricks import sliding_window_view

    h, w = template.shape
    win = np.asarray(window, np.float64)
    t = template.astype(np.float64)
    V = sliding_window_view(win, (h, w))
    V2 = sliding_window_view(win * win, (h, w))
    if mask is not None:
        m = np.asarray(mask, np.float64)
        n = float(m.sum())
        if n < 1:
            return np.zeros(V.shape[:2])
        t = t * m
        s1 = np.tensordot(V, m, axes=([2, 3], [0, 1]))
        s2 = np.tensordot(V2, m, axes=([2, 3], [0, 1]))
        num = np.tensordot(V, t, axes=([2, 3], [0, 1]))
        st, stt = float(t.sum()), float((t * t).sum())
        if plain:
            den = np.sqrt(np.maximum(s2, 0.0) * stt)
        else:
            num = num - s1 * st / n
            den = np.sqrt(np.maximum(s2 - s1 * s1 / n, 0.0) * max(stt - st * st / n, 0.0))
        rel = 1e-6
    else:
        n = float(h * w)
        s2 = V2.sum(axis=(2, 3))
        if plain:
            num = np.tensordot(V, t, axes=([2, 3], [0, 1]))
            den = np.sqrt(np.maximum(s2, 0.0) * float((t * t).sum()))
        else:
            s1 = V.sum(axis=(2, 3))
            t0 = t - t.mean()
            num = np.tensordot(V, t0, axes=([2, 3], [0, 1]))
            den = np.sqrt(np.maximum(s2 - s1 * s1 / n, 0.0) * float((t0 * t0).sum()))
        rel = 1e-9
    tiny = rel * max(float(den.max()), 1e-30)
    out = np.zeros_like(num)
    ok = den > tiny
    out[ok] = num[ok] / den[ok]
    return np.clip(out, -1.0, 1.0)


def _ncc_local(win, template, *, plain=False, mask=None, engine: str = "numba") -> np.ndarray:
    """:func:`ncc_direct` by the Numba kernel (``engine="numba"``) or the numpy reference."""
    if engine == "numpy":
        return ncc_direct(win, template, plain=plain, mask=mask)
    from ._kernels import ncc_local

    h, w = template.shape
    out = np.empty((win.shape[0] - h + 1, win.shape[1] - w + 1), np.float64)
    m = np.ones((1, 1), np.uint8) if mask is None else np.ascontiguousarray(mask, np.uint8)
    ncc_local(np.ascontiguousarray(win, np.float32), np.ascontiguousarray(template, np.float32), m,
              mask is not None, bool(plain), out)
    return out


def _peak(m: np.ndarray) -> tuple[float, float, float]:
    """(score, row, column) of the maximum, with a parabola's sub-pixel offset in each axis."""
    i, j = np.unravel_index(int(np.argmax(m)), m.shape)
    v = float(m[i, j])
    fy = fx = 0.0
    if 0 < i < m.shape[0] - 1:
        a, b = float(m[i - 1, j]), float(m[i + 1, j])
        d = a - 2 * v + b
        if d < 0:
            fy = float(np.clip(0.5 * (a - b) / d, -0.5, 0.5))
    if 0 < j < m.shape[1] - 1:
        a, b = float(m[i, j - 1]), float(m[i, j + 1])
        d = a - 2 * v + b
        if d < 0:
            fx = float(np.clip(0.5 * (a - b) / d, -0.5, 0.5))
    return v, i + fy, j + fx


class Target:
    """The next frame, ready to be searched.

    ``Target(moving_image)``: the paper's target, the grayscale with every non-moving pixel set to 0;
    templates are matched against it as they are (silhouette and texture). ``Target(gray, moving=mask)``:
    the next frame's grayscale itself, searched with the masked NCC (only the template's support counts)
    at the placements that reach its moving pixels (their bounding box, widened by the template's size).
    """

    def __init__(self, image: np.ndarray, moving=None):
        self.full = np.asarray(image, np.float32)
        self.masked = moving is not None
        #: (y0, y1, x0, x1) or None: the image region a global search may use (set per blob)
        self.window = None
        nz = (self.full if moving is None else np.asarray(moving)) != 0
        rows, cols = np.flatnonzero(nz.any(axis=1)), np.flatnonzero(nz.any(axis=0))
        self.empty = rows.size == 0
        if not self.empty:  # the bounding box of the nonzero (moving) pixels
            self.y0, self.y1 = int(rows[0]), int(rows[-1]) + 1
            self.x0, self.x1 = int(cols[0]), int(cols[-1]) + 1

    def _crop(self, h, w, window=None):
        if not self.masked:
            y0, y1, x0, x1 = self.y0, self.y1, self.x0, self.x1
        else:
            H, W = self.full.shape
            y0, x0 = max(self.y0 - h, 0), max(self.x0 - w, 0)
            y1, x1 = min(self.y1 + h, H), min(self.x1 + w, W)
        window = self.window if window is None else window
        if window is not None:
            wy0, wy1, wx0, wx1 = window
            y0, y1, x0, x1 = max(y0, wy0), min(y1, wy1), max(x0, wx0), min(x1, wx1)
        return self.full[y0:max(y1, y0), x0:max(x1, x0)], y0, x0

    def search(self, template, oy, ox, *, plain=False, mask=None, window=None, cache=None, pad=None):
        """Global search (within ``window`` (y0, y1, x0, x1), else ``self.window``, if set): (score, cx', cy')
        where the template's centre lands best; score -inf where the window holds nothing to search.
        ``cache``, ``pad``: see :func:`ncc_map` (the same crop's transforms reused)."""
        h, w = template.shape
        crop, y0, x0 = self._crop(h, w, window)
        if crop.size == 0:
            return -math.inf, math.nan, math.nan
        m = ncc_map(crop, template, plain=plain, mask=mask if self.masked else None, cache=cache,
                    key=(y0, x0) + crop.shape, pad=pad)
        v, i, j = _peak(m)
        return v, x0 + (j - w + 1) + ox, y0 + (i - h + 1) + oy

    def masked_search(self, template, oy, ox, mask, margin, *, plain=False, window=None, cache=None):
        """The masked target's global search (``Target(gray, moving=...)``): (score, cx', cy') like :meth:`search`,
        over the placements of the template (h, w) wholly inside the region R = the bounding box of the moving
        pixels widened by ``margin`` = (mh, mw) >= (h, w), within ``window`` (else ``self.window``) and the image;
        on a side where R meets the image's border also those partly outside the image (zeros there, as in a full
        correlation). With mh >= h every placement that reaches a moving pixel (within the window) is scored
        exactly as by a full correlation of R; the others are not searched. Calls with one ``margin`` share R and
        its transforms (``cache``)."""
        h, w = template.shape
        mh, mw = max(int(margin[0]), h), max(int(margin[1]), w)
        H, W = self.full.shape
        y0, x0 = max(self.y0 - mh, 0), max(self.x0 - mw, 0)
        y1, x1 = min(self.y1 + mh, H), min(self.x1 + mw, W)
        window = self.window if window is None else window
        if window is not None:
            wy0, wy1, wx0, wx1 = window
            y0, y1, x0, x1 = max(y0, wy0), min(y1, wy1), max(x0, wx0), min(x1, wx1)
        if y1 <= y0 or x1 <= x0:
            return -math.inf, math.nan, math.nan
        # zeros beyond the image's border, mh - 1 (mw - 1) of them: the same padded region for every template
        pt, pb = (mh - 1 if y0 == 0 else 0), (mh - 1 if y1 == H else 0)
        pl, pr = (mw - 1 if x0 == 0 else 0), (mw - 1 if x1 == W else 0)
        if y1 - y0 + pt + pb < h or x1 - x0 + pl + pr < w:
            # a window narrower than the template (a small search range): no placement wholly inside; the full
            # correlation of the window's crop, as :meth:`search` does
            return self.search(template, oy, ox, plain=plain, mask=mask, window=window, cache=cache)
        key = ("valid", y0, y1, x0, x1, mh, mw)
        crop = self.full[y0:y1, x0:x1]
        if pt or pb or pl or pr:
            crop = np.pad(crop, ((pt, pb), (pl, pr)))
        m = ncc_map(crop, template, plain=plain, mask=mask, cache=cache, key=key, valid=True)
        # element [i, j]: top-left at (y0 - pt + i, x0 - pl + j); keep the placements that overlap the image
        i0, j0 = max(pt - (h - 1), 0), max(pl - (w - 1), 0)
        i1 = min(m.shape[0], H - 1 - (y0 - pt) + 1)
        j1 = min(m.shape[1], W - 1 - (x0 - pl) + 1)
        m = m[i0:i1, j0:j1]
        if m.size == 0:
            return -math.inf, math.nan, math.nan
        v, i, j = _peak(m)
        return v, x0 - pl + j0 + j + ox, y0 - pt + i0 + i + oy

    def coarse_search(self, template, oy, ox, *, factor: int = 2, peaks: int = 3, plain=False, mask=None,
                      window=None, cache=None, pad=None):
        """:meth:`search` at 1/``factor`` resolution (crop, template and mask averaged over factor x factor
        blocks): a list of up to ``peaks`` candidates (score, cx', cy') at full resolution, best first (distinct
        coarse maxima, scoring within PEAK_DROP of the best), each within about ``factor`` px of a placement to
        be refined by :meth:`local`; the scores are the coarse ones. None where the template or the crop is too
        small to coarsen (fewer than 2 blocks a side, or an empty coarse mask): search at full resolution."""
        f = int(factor)
        h, w = template.shape
        crop, y0, x0 = self._crop(h, w, window)
        if crop.size == 0:
            return [(-math.inf, math.nan, math.nan)]
        hc, wc = -(-h // f), -(-w // f)
        Hc, Wc = crop.shape[0] // f, crop.shape[1] // f
        if min(hc, wc, Hc, Wc) < 2:
            return None
        tp = np.zeros((hc * f, wc * f), np.float64)
        tp[:h, :w] = template
        tc = tp.reshape(hc, f, wc, f).mean(axis=(1, 3))
        mc = None
        if self.masked and mask is not None:
            mp = np.zeros((hc * f, wc * f), np.float64)
            mp[:h, :w] = mask
            mc = mp.reshape(hc, f, wc, f).mean(axis=(1, 3)) >= 0.5
            if mc.sum() < 4:
                return None
        ck = ("coarse crop", f, y0, x0) + crop.shape
        if cache is not None and ck in cache:
            cc = cache[ck]  # the same crop for every angle of a blob: averaged once
        else:
            cc = crop[: Hc * f, : Wc * f].reshape(Hc, f, Wc, f).mean(axis=(1, 3), dtype=np.float64)
            if cache is not None:
                cache[ck] = cc
        pc = None if pad is None else (-(-pad[0] // f), -(-pad[1] // f))
        m = ncc_map(cc, tc, plain=plain, mask=mc, cache=cache, key=("coarse", f, y0, x0) + crop.shape, pad=pc)
        out = []
        for _ in range(max(int(peaks), 1)):
            v, i, j = _peak(m)
            if not math.isfinite(v) or v < -1.0 or (out and v < out[0][0] - PEAK_DROP):
                break
            # block (i - hc + 1, j - wc + 1) of the crop under the template's first block: full-resolution top-left
            out.append((v, x0 + f * (j - wc + 1) + ox, y0 + f * (i - hc + 1) + oy))
            ii, jj = int(round(i)), int(round(j))
            m[max(ii - 2, 0) : ii + 3, max(jj - 2, 0) : jj + 3] = -2.0  # the next peak elsewhere
        return out or [(-math.inf, math.nan, math.nan)]

    def local(self, template, oy, ox, cx, cy, radius: int, *, plain=False, mask=None):
        """Search only translations within ``radius`` px of centre (cx, cy): (score, cx', cy')."""
        h, w = template.shape
        ty = int(round(cy - oy))  # top-left of the template at the expected centre
        tx = int(round(cx - ox))
        r = int(radius)
        H, W = self.full.shape
        wy0, wx0 = ty - r, tx - r
        win = np.zeros((h + 2 * r, w + 2 * r), np.float32)
        sy0, sx0 = max(wy0, 0), max(wx0, 0)
        sy1, sx1 = min(wy0 + h + 2 * r, H), min(wx0 + w + 2 * r, W)
        if sy1 > sy0 and sx1 > sx0:
            win[sy0 - wy0 : sy1 - wy0, sx0 - wx0 : sx1 - wx0] = self.full[sy0:sy1, sx0:sx1]
        m = _ncc_local(win, template, plain=plain, mask=mask if self.masked else None)
        v, i, j = _peak(m)
        return v, wx0 + j + ox, wy0 + i + oy


def track_blob(source: np.ndarray, blob: Blob, target: Target, angles, *, plain: bool = False,
               refine_angle: bool = True, window=None, coarse: int | None = None) -> Rigid | None:
    """The best rigid motion of ``blob`` into ``target`` over the rotation candidates ``angles``
    (radians), then a local refinement of the angle. None when the target has no moving pixels.
    ``window`` (y0, y1, x0, x1): the region of the target searched (default: ``target.window``).
    ``coarse`` > 1 (default ``COARSE``): coarse to fine for a silhouette target (``Target(moving_image)``), each
    angle's translation searched at 1/coarse resolution (:meth:`Target.coarse_search`), then by the direct +-3 px
    search at full resolution around its best ``PEAKS`` coarse maxima, whose full-resolution score compares the
    angles; 1, or a masked target: every angle's search at full resolution."""
    if target.empty:
        return None
    best = None

    coarse = COARSE if coarse is None else coarse
    memo: dict = {}

    def tmpl(a):
        # each rendition once (the angle search revisits angles)
        if a not in memo:
            t, oy, ox = rotated_template(source, blob, a)
            memo[a] = t, (rotated_mask(blob, a, t.shape) if target.masked else None), oy, ox
        return memo[a]

    # every rotation's template fits in d x d: one transform size, so the crop's transforms are shared
    y0, y1, x0, x1 = blob.bbox
    d = int(math.ceil(math.hypot(y1 - y0, x1 - x0))) + 3
    cache: dict = {}
    margin = None
    if target.masked:
        # one search region for every angle (the largest rotated template's size): its transforms are shared
        sizes = [tmpl(a)[0].shape for a in angles]
        margin = (max(sz[0] for sz in sizes), max(sz[1] for sz in sizes))
    for a in angles:
        t, m, oy, ox = tmpl(a)
        found = None
        if target.masked:
            found = target.masked_search(t, oy, ox, m, margin, plain=plain, window=window, cache=cache)
        if coarse > 1 and not target.masked:
            # the silhouette search (Eq. 4 on the moving image) only: the masked NCC compares the blob's texture,
            # which half resolution blurs away (bench/smear.py: -2.4 dB on translate with the median plate)
            found = target.coarse_search(t, oy, ox, factor=coarse, peaks=PEAKS, plain=plain, mask=m, window=window,
                                         cache=cache, pad=(d, d))
            if found is not None:
                # coarse to fine: the direct +-3 px search at full resolution around each coarse peak, re-centred
                # (twice at most) while the best placement is on the search's rim; the best full-resolution score
                cands, found = found, (-math.inf, math.nan, math.nan)
                for _, cx, cy in cands:
                    if not math.isfinite(cx):
                        continue
                    for _ in range(3):
                        v, x, y = target.local(t, oy, ox, cx, cy, 3, plain=plain, mask=m)
                        rim = max(abs(x - round(cx - ox) - ox), abs(y - round(cy - oy) - oy)) >= 2.5
                        cx, cy = x, y
                        if not rim:
                            break
                    if v > found[0]:
                        found = (v, cx, cy)
        if found is None:
            found = target.search(t, oy, ox, plain=plain, mask=m, window=window, cache=cache, pad=(d, d))
        v, cx, cy = found
        if best is None or v > best[0]:
            best = (v, a, cx, cy)
    v, a, cx, cy = best
    if not (math.isfinite(cx) and math.isfinite(cy)):
        return None  # no placement in the window scored: none of the target's moving pixels lies near the blob
    if refine_angle:
        step = math.radians(4.0)
        while step >= math.radians(0.25) - 1e-12:
            moved = False
            for cand in (a - step, a + step):
                t, m, oy, ox = tmpl(cand)
                vv, x, y = target.local(t, oy, ox, cx, cy, 3, plain=plain, mask=m)
                if vv > v + 1e-6:
                    v, a, cx, cy, moved = vv, cand, x, y, True
                    break
            if not moved:
                step *= 0.5
        t, m, oy, ox = tmpl(a)
        vv, x, y = target.local(t, oy, ox, cx, cy, 2, plain=plain, mask=m)
        if vv >= v:
            v, cx, cy = vv, x, y
    return Rigid(float(a), blob.cx, blob.cy, float(cx), float(cy), float(v))


def candidate_angles(blob: Blob, others: list[Blob]) -> list[float]:
    """No rotation, plus one per blob of the next frame: the difference of the moment orientations."""
    out = [0.0]
    for b in others:
        a = wrap_half_turn(b.theta - blob.theta)
        if all(abs(a - o) > math.radians(1.0) for o in out):
            out.append(a)
    return out


def track_blobs(gray_a: np.ndarray, labels_a: np.ndarray, blobs_a: list[Blob], moving_b: np.ndarray,
                blobs_b: list[Blob], *, plain: bool = False, min_score: float = 0.5,
                refine_angle: bool = True, gray_b=None, radius: int = 0, threads: int = 1) -> list[Rigid | None]:
    """Rigid motion of every blob of frame a into frame b (None: no match scoring ``min_score``).

    ``gray_a``: frame a's grayscale; ``labels_a``: its blob labels; ``moving_b``: frame b's
    grayscale with non-moving pixels set to 0; ``blobs_b``: frame b's blobs (for the angles).
    ``gray_b``: frame b's grayscale; given, each blob is searched in it with the masked NCC (only the
    blob's own pixels count) near b's moving pixels, instead of in the moving image.
    ``radius`` > 0 (px): the search is local, a blob's displacement at most ``radius`` px (the search
    window: its bounding box widened by ``radius``; rotation candidates only from b's blobs whose centroid
    is that close and whose area is within a factor 4); 0: the paper's global search.
    ``threads``: blobs tracked in parallel (the result does not depend on it).
    """
    target = Target(moving_b) if gray_b is None else Target(gray_b, moving=moving_b != 0)

    def one(blob):
        y0, y1, x0, x1 = blob.bbox
        source = np.zeros_like(gray_a, dtype=np.float32)  # the blob alone on a zero background
        sel = labels_a[y0:y1, x0:x1] == blob.label
        source[y0:y1, x0:x1][sel] = gray_a[y0:y1, x0:x1][sel]
        others = blobs_b
        window = None
        if radius > 0:
            R = int(radius)
            others = [o for o in blobs_b if math.hypot(o.cx - blob.cx, o.cy - blob.cy) <= R + 0.5 * math.sqrt(
                blob.area + o.area) and 0.25 <= o.area / blob.area <= 4.0]
            window = (y0 - R, y1 + R, x0 - R, x1 + R)
        angles = candidate_angles(blob, others)
        r = track_blob(source, blob, target, angles, plain=plain, refine_angle=refine_angle,
                       window=window)
        return r if r is not None and r.score >= min_score else None

    if len(blobs_a) > 1 and threads > 1:
        # blobs are independent; the FFTs and the Numba kernel release the GIL: one thread per core
        from concurrent.futures import ThreadPoolExecutor

        # the largest (slowest) blobs first, so that the threads finish together
        order = sorted(range(len(blobs_a)), key=lambda i: -blobs_a[i].area)
        with ThreadPoolExecutor(min(threads, len(blobs_a))) as pool:
            done = dict(zip(order, pool.map(lambda i: one(blobs_a[i]), order), strict=True))
        return [done[i] for i in range(len(blobs_a))]
    return [one(b) for b in blobs_a]


def residual(gray_a: np.ndarray, ys, xs, gray_b: np.ndarray, dest) -> float:
    """Photometric check of a motion: the median |a(x) - b(x')| over pixels (ys, xs) of frame a and their
    destinations ``dest`` (n, 2) = (x', y') in frame b (bilinear; destinations outside b are left out;
    NaN when none is inside). Units: the frames' intensities."""
    from scipy import ndimage

    dest = np.asarray(dest, np.float64)
    ok = np.isfinite(dest[:, 0])
    if not ok.any():
        return math.nan
    v = ndimage.map_coordinates(np.asarray(gray_b, np.float32), [dest[ok, 1], dest[ok, 0]], order=1,
                                mode="constant", cval=np.nan, prefilter=False)
    d = np.abs(gray_a[np.asarray(ys)[ok], np.asarray(xs)[ok]] - v)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else math.nan


__all__ = ["Rigid", "Target", "candidate_angles", "ncc_direct", "ncc_map", "residual", "rotated_mask", "rotated_template",
           "track_blob", "track_blobs", "wrap_half_turn"]
