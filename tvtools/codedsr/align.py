"""Geometric and colour calibration of the N cameras (002 Sec. 4).

002 puts the cameras' optical centres close together, assumes a planar or
distant scene and aligns the views by projective transforms estimated from a
checkerboard, then fits a 3 x 3 colour transform per camera (from a
Macbeth chart). Conventions here:

* **Homography** ``H_c`` (3 x 3) maps camera c's pixel coordinates to the
  reference view's: ``[x_ref, y_ref, 1] ~ H_c [x_c, y_c, 1]`` with x =
  column, y = row and pixel centres at integers (OpenCV's convention, so
  ``cv2.findHomography(corners_c, corners_ref)`` gives ``H_c`` directly).
  Reconstruction samples camera c at ``H_c^-1 x`` for every reference pixel
  x (bilinear; outside camera c's view: 0, and the common field of view is
  reported).
* **Colour transform** ``M_c`` (3 x 3): ``rgb_ref = M_c @ rgb_c`` on linear
  values, applied before the warp (both are linear, so the order does not
  change the result).

Estimating the homographies from one checkerboard view per camera
(:func:`calibrate`, ``tv-codedsr align``):

* ``method="intensity"`` (no extra package): coarse-to-fine Gauss–Newton on
  the 8 homography parameters plus a gain and an offset (coded cameras see
  the same static board with different exposure), minimising
  ``sum_x (I_c(H_c^-1 x) - a I_ref(x) - b)^2`` over a Gaussian pyramid after
  an initial translation from phase correlation. A checkerboard is periodic:
  the views must agree to within about half a square at the start (cameras
  side by side, a board that fills part of the view).
* ``method="corners"`` (OpenCV, the ``peers`` extra): the board's inner
  corners by ``cv2.findChessboardCorners`` + ``cornerSubPix`` in every view,
  then the normalised DLT (:func:`fit_homography`) from camera corners to
  reference corners.

Colour (RGB views): after alignment, ``M_c`` is the least-squares fit of the
reference view's values by camera c's, each view divided by its code's
number of ones (a static scene's u is ones x s), over the pixels every view
sees well exposed.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from tvtools.frames.errors import UserError

# -- warping ---------------------------------------------------------------------------


def homography_maps(h: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Sampling positions in the camera for every reference pixel: ``H^-1``
    applied to the (H, W) grid. Returns (xs, ys) float64 (H, W)."""
    hh, ww = shape
    hinv = np.linalg.inv(np.asarray(h, dtype=np.float64))
    ys, xs = np.mgrid[0:hh, 0:ww].astype(np.float64)
    q = hinv[2, 0] * xs + hinv[2, 1] * ys + hinv[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        cx = (hinv[0, 0] * xs + hinv[0, 1] * ys + hinv[0, 2]) / q
        cy = (hinv[1, 0] * xs + hinv[1, 1] * ys + hinv[1, 2]) / q
    bad = ~(np.isfinite(cx) & np.isfinite(cy)) | (q <= 0)
    cx[bad], cy[bad] = -1.0, -1.0
    return np.ascontiguousarray(cx), np.ascontiguousarray(cy)


def warp_numpy(src: np.ndarray, xs: np.ndarray, ys: np.ndarray, fill: float = 0.0) -> np.ndarray:
    """Reference of the bilinear warp kernel: ``src`` (H, W[, C]) sampled at
    (xs, ys) (array index units), ``fill`` outside [0, W-1] x [0, H-1]."""
    img = src if src.ndim == 3 else src[..., None]
    h, w = img.shape[:2]
    inside = (xs >= 0) & (ys >= 0) & (xs <= w - 1) & (ys <= h - 1)
    x = np.where(inside, xs, 0.0)
    y = np.where(inside, ys, 0.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    a = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    b = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    out = (a * (1 - fy) + b * fy).astype(np.float32)
    out[~inside] = fill
    return out if src.ndim == 3 else out[..., 0]


def warp(src: np.ndarray, xs: np.ndarray, ys: np.ndarray, fill: float = 0.0) -> np.ndarray:
    """Bilinear warp (Numba kernel): like :func:`warp_numpy`, float32 out."""
    from ._kernels import warp_bilinear

    img = np.ascontiguousarray(src if src.ndim == 3 else src[..., None], dtype=np.float32)
    out = np.empty(xs.shape + (img.shape[2],), dtype=np.float32)
    warp_bilinear(img, np.ascontiguousarray(xs, dtype=np.float64), np.ascontiguousarray(ys, dtype=np.float64),
                  np.float32(fill), out)
    return out if src.ndim == 3 else out[..., 0]


def apply_homography(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (P, 2) (x, y) through a homography."""
    p = np.c_[pts, np.ones(len(pts))] @ np.asarray(h, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


# -- homography from point correspondences --------------------------------------------


def _normaliser(pts: np.ndarray) -> np.ndarray:
    c = pts.mean(axis=0)
    d = np.sqrt(((pts - c) ** 2).sum(axis=1)).mean()
    s = math.sqrt(2) / d if d > 0 else 1.0
    return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1.0]])


def fit_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Normalised DLT (Hartley): H with ``dst ~ H src`` in least squares,
    from P >= 4 point pairs (P, 2); ``H[2, 2] = 1``."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or len(src) < 4:
        raise UserError("a homography needs at least 4 matching points")
    ts, td = _normaliser(src), _normaliser(dst)
    s = apply_homography(ts, src)
    d = apply_homography(td, dst)
    rows = []
    for (x, y), (u, v) in zip(s, d, strict=True):
        rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vt = np.linalg.svd(np.array(rows))
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.inv(td) @ hn @ ts
    return h / h[2, 2]


# -- homography from images (coarse-to-fine Gauss-Newton) ------------------------------


def _blur(img: np.ndarray, sigma: float) -> np.ndarray:
    r = max(1, int(math.ceil(3 * sigma)))
    x = np.arange(-r, r + 1)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    k /= k.sum()
    p = np.pad(img, r, mode="edge")
    p = np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 1, p)
    return np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), 0, p)


def _down(img: np.ndarray) -> np.ndarray:
    h, w = (img.shape[0] // 2) * 2, (img.shape[1] // 2) * 2
    a = img[:h, :w]
    return 0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2])


def _standardise(img: np.ndarray) -> np.ndarray:
    img = np.asarray(img, np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    s = img.std()
    if not s > 0:
        raise UserError("a calibration view is flat (no texture to align)")
    return (img - img.mean()) / s


def phase_correlation(ref: np.ndarray, img: np.ndarray) -> tuple[float, float]:
    """Translation (dx, dy) with ``img(x + d) ~ ref(x)``, whole pixels
    refined by a parabola through the peak."""
    win = np.outer(np.hanning(ref.shape[0]), np.hanning(ref.shape[1]))
    fa, fb = np.fft.fft2(ref * win), np.fft.fft2(img * win)
    cross = fb * np.conj(fa)
    cross /= np.maximum(np.abs(cross), 1e-12)
    corr = np.real(np.fft.ifft2(cross))
    py, px = np.unravel_index(np.argmax(corr), corr.shape)
    h, w = corr.shape

    def sub(c_m, c_0, c_p):
        den = c_m - 2 * c_0 + c_p
        return 0.5 * (c_m - c_p) / den if den < 0 else 0.0

    dy = py + sub(corr[(py - 1) % h, px], corr[py, px], corr[(py + 1) % h, px])
    dx = px + sub(corr[py, (px - 1) % w], corr[py, px], corr[py, (px + 1) % w])
    if dy > h / 2:
        dy -= h
    if dx > w / 2:
        dx -= w
    return float(dx), float(dy)


def _level_affine(level: int) -> np.ndarray:
    """Full-resolution pixel coordinates -> pyramid level ``level``'s."""
    a = 0.5 ** level
    t = -a * (2**level - 1) / 2
    return np.array([[a, 0, t], [0, a, t], [0, 0, 1.0]])


def _refine(ref: np.ndarray, img: np.ndarray, g: np.ndarray, iterations: int, stride: int,
            margin: int = 4) -> np.ndarray:
    """Gauss–Newton on G (ref -> img pixel coordinates of this level). Pixels
    within ``margin`` of either image's border (where the pre-blur saw the
    replicated edge) are left out."""
    h, w = ref.shape
    gy, gx = np.gradient(img)
    stack = np.ascontiguousarray(np.stack([img, gx, gy], axis=2), dtype=np.float32)
    ys, xs = np.mgrid[margin:h - margin:stride, margin:w - margin:stride].astype(np.float64)
    xs, ys = xs.ravel(), ys.ravel()
    rv = ref[margin:h - margin:stride, margin:w - margin:stride].ravel()
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    s = max(w, h) / 2
    t = np.array([[1 / s, 0, -c[0] / s], [0, 1 / s, -c[1] / s], [0, 0, 1.0]])
    tinv = np.linalg.inv(t)
    gn = t @ g @ tinv
    gn = gn / gn[2, 2]
    xn, yn = (xs - c[0]) / s, (ys - c[1]) / s
    alpha, beta = 1.0, 0.0
    for _ in range(iterations):
        q = gn[2, 0] * xn + gn[2, 1] * yn + 1.0
        u = (gn[0, 0] * xn + gn[0, 1] * yn + gn[0, 2]) / q
        v = (gn[1, 0] * xn + gn[1, 1] * yn + gn[1, 2]) / q
        px, py = u * s + c[0], v * s + c[1]
        ok = (px >= margin) & (py >= margin) & (px <= w - 1 - margin) & (py <= h - 1 - margin)
        if ok.sum() < 50:
            raise UserError("calibration views do not overlap enough to align")
        samp = warp(stack, px[ok].reshape(1, -1), py[ok].reshape(1, -1))[0]
        iv, ix, iy = samp[:, 0].astype(np.float64), samp[:, 1] * s, samp[:, 2] * s
        x_, y_, q_, u_, v_ = xn[ok], yn[ok], q[ok], u[ok], v[ok]
        r = iv - alpha * rv[ok] - beta
        jac = np.empty((len(r), 10))
        jac[:, 0] = ix * x_ / q_
        jac[:, 1] = ix * y_ / q_
        jac[:, 2] = ix / q_
        jac[:, 3] = iy * x_ / q_
        jac[:, 4] = iy * y_ / q_
        jac[:, 5] = iy / q_
        jac[:, 6] = -(ix * u_ + iy * v_) * x_ / q_
        jac[:, 7] = -(ix * u_ + iy * v_) * y_ / q_
        jac[:, 8] = -rv[ok]
        jac[:, 9] = -1.0
        jtj = jac.T @ jac
        jtj += 1e-6 * np.diag(np.diag(jtj)) + 1e-12 * np.eye(10)
        delta = -np.linalg.solve(jtj, jac.T @ r)
        gn = gn + np.array([[delta[0], delta[1], delta[2]], [delta[3], delta[4], delta[5]],
                            [delta[6], delta[7], 0.0]])
        alpha += delta[8]
        beta += delta[9]
        if np.max(np.abs(delta[:8])) < 1e-7:
            break
    return tinv @ gn @ t


def estimate_homography(ref: np.ndarray, img: np.ndarray, levels: int | None = None, iterations: int = 40,
                        init: np.ndarray | None = None) -> np.ndarray:
    """H with ``[x_ref, y_ref, 1] ~ H [x_img, y_img, 1]`` from two views of
    a planar scene (see the module docstring). ``ref``/``img``: (H, W) or
    (H, W, 3) arrays of the same size, any brightness scale."""
    a, b = _standardise(ref), _standardise(img)
    if a.shape != b.shape:
        raise UserError(f"calibration views differ in size: {a.shape} and {b.shape}")
    if levels is None:
        levels = max(1, min(5, int(math.floor(math.log2(max(min(a.shape) / 32, 1)))) + 1))
    pa, pb = [_blur(a, 1.0)], [_blur(b, 1.0)]
    for _ in range(levels - 1):
        pa.append(_blur(_down(pa[-1]), 0.7))
        pb.append(_blur(_down(pb[-1]), 0.7))
    if init is None:
        dx, dy = phase_correlation(pa[-1], pb[-1])
        g = np.array([[1, 0, dx], [0, 1, dy], [0, 0, 1.0]])
        g = np.linalg.inv(_level_affine(levels - 1)) @ g @ _level_affine(levels - 1)
    else:
        g = np.linalg.inv(np.asarray(init, dtype=np.float64))
    for lev in range(levels - 1, -1, -1):
        al = _level_affine(lev)
        gl = al @ g @ np.linalg.inv(al)
        size = pa[lev].size
        stride = max(1, int(math.sqrt(size / 40000)))
        gl = _refine(pa[lev], pb[lev], gl, iterations, stride)
        g = np.linalg.inv(al) @ gl @ al
    h = np.linalg.inv(g)
    return h / h[2, 2]


def checkerboard_corners(img: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """Inner corners (P, 2) of a checkerboard with ``pattern`` = (columns,
    rows) of inner corners, by OpenCV (the ``peers`` extra)."""
    try:
        import cv2
    except ImportError:
        raise UserError("--pattern (checkerboard corners) needs OpenCV: pip install 'tvtools[peers]'; "
                        "without it use the intensity method") from None
    g = np.asarray(img, np.float64)
    if g.ndim == 3:
        g = g.mean(axis=2)
    lo, hi = np.percentile(g, 1), np.percentile(g, 99)
    u8 = np.clip((g - lo) / max(hi - lo, 1e-12) * 255, 0, 255).astype(np.uint8)
    ok, corners = cv2.findChessboardCorners(u8, pattern)
    if not ok:
        raise UserError(f"no {pattern[0]}x{pattern[1]} checkerboard found in a calibration view")
    corners = cv2.cornerSubPix(u8, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
    return corners.reshape(-1, 2).astype(np.float64)


# -- colour ----------------------------------------------------------------------------


def fit_color_transform(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares M (3 x 3) with ``dst ~ M @ src`` per sample; src, dst
    (P, 3) linear RGB."""
    src, dst = np.asarray(src, np.float64).reshape(-1, 3), np.asarray(dst, np.float64).reshape(-1, 3)
    if len(src) < 3:
        raise UserError("a colour transform needs at least 3 samples")
    mt, *_ = np.linalg.lstsq(src, dst, rcond=None)
    return mt.T


# -- calibration of N views ------------------------------------------------------------


def calibrate(views: list[np.ndarray], weights: list[float] | None = None, reference: int = 0,
              method: str = "intensity", pattern: tuple[int, int] | None = None, color: bool = False,
              homographies: list[np.ndarray] | None = None, log=None) -> dict:
    """Homographies (and colour transforms) of N views of a static planar
    scene, each relative to view ``reference``. ``weights``: each view's
    exposure (its code's number of ones; brightness is divided by it for the
    colour fit). ``homographies``: known ones (e.g. from an earlier
    checkerboard calibration) instead of estimating them, for a colour fit
    on a colour chart whose colours differ between cameras (the intensity
    alignment works on grey levels). Returns the calibration document (see
    :func:`write_calibration`)."""
    log = log or (lambda msg: None)
    n = len(views)
    if not 0 <= reference < n:
        raise UserError(f"--reference {reference} is not one of the {n} cameras")
    weights = list(weights) if weights is not None else [1.0] * n
    shape = views[0].shape
    hs = []
    if homographies is not None:
        if len(homographies) != n:
            raise UserError(f"{len(homographies)} homographies for {n} views")
        hs = [np.asarray(h, np.float64) for h in homographies]
        method = "given"
    elif method == "corners":
        if pattern is None:
            raise UserError("the corners method needs --pattern COLSxROWS (inner corners)")
        corners = [checkerboard_corners(v, pattern) for v in views]
        for c in range(n):
            hs.append(np.eye(3) if c == reference else fit_homography(corners[c], corners[reference]))
    elif method == "intensity":
        for c in range(n):
            hs.append(np.eye(3) if c == reference else estimate_homography(views[reference], views[c]))
    else:
        raise UserError(f"unknown alignment method {method!r} (intensity, corners)")
    doc = {"format": "tv-codedsr calibration 1", "cameras": n, "reference": reference, "width": shape[1],
           "height": shape[0],
           "convention": "H maps camera pixel (x = column, y = row, centres at integers) to reference pixel; "
                         "color: rgb_ref = M @ rgb_camera (linear)",
           "method": method, "homographies": [h.tolist() for h in hs]}
    # residual: mean absolute difference of the aligned, exposure-normalised views
    maps = [homography_maps(h, shape[:2]) for h in hs]
    valid = np.ones(shape[:2], dtype=bool)
    for xs, ys in maps:
        valid &= (xs >= 0) & (ys >= 0) & (xs <= shape[1] - 1) & (ys <= shape[0] - 1)
    aligned = [warp(np.asarray(v, np.float32) / np.float32(w), xs, ys) for v, w, (xs, ys) in
               zip(views, weights, maps, strict=True)]
    ref = aligned[reference]
    doc["common_view_fraction"] = float(valid.mean())
    if color:
        if len(shape) != 3 or shape[2] != 3:
            raise UserError("--color needs RGB views")
        ok = valid & np.all([(a > 0.02 * a.max()).all(axis=-1) & (a < 0.98 * a.max()).all(axis=-1)
                             for a in aligned], axis=0)
        if ok.sum() < 16:
            raise UserError("too few well-exposed pixels in the common view to fit colour transforms")
        doc["color_transforms"] = [np.eye(3).tolist() if c == reference else
                                   fit_color_transform(aligned[c][ok], ref[ok]).tolist() for c in range(n)]
    for c in range(n):
        if c != reference:
            d = aligned[c][valid] - ref[valid]
            scale = np.abs(ref[valid]).mean() or 1.0
            log(f"camera {c}: aligned to camera {reference}, mean |difference| {np.abs(d).mean() / scale:.3%} "
                "of the mean level")
    return doc


def write_calibration(path: str, doc: dict) -> None:
    text = json.dumps(doc, indent=2) + "\n"
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


def _matrices(doc, key, path, n):
    mats = doc.get(key)
    if not isinstance(mats, list):
        raise UserError(f"{path}: needs a '{key}' list of 3x3 matrices")
    out = []
    for i, m in enumerate(mats):
        try:
            a = np.array(m, dtype=np.float64)
        except (TypeError, ValueError):
            a = np.zeros(0)
        if a.shape != (3, 3) or not np.isfinite(a).all():
            raise UserError(f"{path}: {key}[{i}] is not a finite 3x3 matrix")
        if abs(np.linalg.det(a)) < 1e-12 * max(1.0, np.abs(a).max() ** 3):
            raise UserError(f"{path}: {key}[{i}] is singular")
        out.append(a)
    if n is not None and len(out) != n:
        raise UserError(f"{path}: {len(out)} {key} for {n} cameras")
    return out


def read_calibration(path: str, key: str, n: int | None = None) -> list[np.ndarray]:
    """``key`` = ``homographies`` or ``color_transforms`` of a calibration
    file (JSON), validated: finite, invertible 3 x 3, one per camera."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except FileNotFoundError:
        raise UserError(f"{path}: no such calibration file") from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: not a JSON calibration file ({exc})") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}: not a calibration document")
    return _matrices(doc, key, path, n)
