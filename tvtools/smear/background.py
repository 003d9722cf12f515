"""Background plate and moving pixels (paper 003, Sec. 2.1, Eq. 1).

Conventions: frames are arrays (row, column[, channel]) of linear
intensities in any numeric type; the functions here work in float32. The
grayscale of an RGB frame is its Rec. 709 luminance, of any other channel
count the channel mean.
"""

from __future__ import annotations

import math

import numpy as np

LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)

#: the paper's threshold: 7.8 % of the intensity scale's range
DEFAULT_THRESHOLD = 0.078


def gray(frame) -> np.ndarray:
    """(H, W) or (H, W, C) -> float32 (H, W): Rec. 709 luminance for C = 3, the channel mean otherwise."""
    a = np.asarray(frame)
    if a.ndim == 2:
        return a.astype(np.float32, copy=False)
    if a.shape[2] == 3:
        return np.ascontiguousarray(a.astype(np.float32, copy=False) @ LUMA)
    return a.astype(np.float32, copy=False).mean(axis=2)


def median_plate(frames) -> np.ndarray:
    """The background plate: the per-pixel (and per-channel) temporal median of ``frames``
    (a sequence or an array (N, H, W[, C])), float32 of one frame's shape.

    The paper's choice: the colour each pixel shows most of the time, one pixel at a time
    (Sec. 2.1); an object that stands still in more than half of the frames becomes part of it.
    """
    stack = np.asarray(frames if isinstance(frames, np.ndarray) else np.stack(list(frames)))
    if stack.ndim < 3 or stack.shape[0] == 0:
        raise ValueError("the median plate needs at least one frame")
    return np.median(stack.astype(np.float32, copy=False), axis=0).astype(np.float32)


def noise_sigma(frames) -> float:
    """Robust temporal noise: 1.4826 MAD of the differences of consecutive frames' grayscale, / sqrt(2)
    (most pixels of a stop-motion sequence are static, so the median difference is the noise's)."""
    st = _stack(frames)
    if st.shape[0] < 2:
        return 0.0
    g = st if st.ndim == 3 else np.stack([gray(f) for f in st])
    d = np.abs(np.diff(g, axis=0))
    return float(1.4826 * np.median(d) / math.sqrt(2.0))


def mode_tolerance(threshold: float, value_range: float, sigma: float = 0.0) -> float:
    """The width of the mode's window (absolute, frames' units): 4 noise sigmas, at least 0.2 % of the
    range (quantisation, interpolation), at most half the moving-pixel threshold."""
    r = float(value_range)
    return float(min(max(4.0 * sigma, 0.002 * r), 0.5 * float(threshold) * r))


def _stack(frames) -> np.ndarray:
    stack = np.asarray(frames if isinstance(frames, np.ndarray) else np.stack(list(frames)))
    if stack.ndim < 3 or stack.shape[0] == 0:
        raise ValueError("the plate needs at least one frame")
    return stack.astype(np.float32, copy=False)


def mode_plate(frames, tol: float, *, engine: str = "numba") -> np.ndarray:
    """The background plate as the per-pixel temporal *mode*: float32 of one frame's shape.

    For each pixel the grayscale values over the frames are sorted and the window [v, v + tol] holding
    the most of them is found (the densest cluster; ties: the darker); the plate is the mean colour of
    the frames in it. The paper's idea of the median (the colour the pixel shows most of the time, one
    pixel at a time, Sec. 2.1) made robust: in stop motion the set is the same in every frame it shows
    through, while a puppet passing over the pixel shows a different part of itself each frame, so the
    set's value wins as soon as it is the most frequent one, where the median needs it in more than
    half of the frames (a puppet covering a pixel in most frames puts itself into the median plate).
    ``tol``: absolute, in the frames' units (see :func:`mode_tolerance`; above the noise).
    """
    stack = _stack(frames)
    n = stack.shape[0]
    shape = stack.shape[1:]
    data = stack.reshape(n, -1, 1 if stack.ndim == 3 else shape[-1])
    g = (stack if stack.ndim == 3 else gray(stack.reshape(n * shape[0], shape[1], shape[2]))).reshape(n, -1)
    g = np.ascontiguousarray(g, np.float32)
    if engine == "numpy":
        out = mode_plate_reference(g, data, tol)
    else:
        from . import _kernels

        out = np.empty(data.shape[1:], np.float32)
        _kernels.mode_plate(g, np.ascontiguousarray(data), np.float32(tol), out)
    return out.reshape(shape)


def mode_plate_reference(g: np.ndarray, data: np.ndarray, tol: float, chunk: int = 4096) -> np.ndarray:
    """Plain numpy reference of the mode kernel: g (N, P) grayscale, data (N, P, C) -> (P, C)."""
    n, npx = g.shape
    out = np.empty(data.shape[1:], np.float32)
    for a in range(0, npx, chunk):
        b = min(a + chunk, npx)
        order = np.argsort(g[:, a:b], axis=0, kind="stable")
        sv = np.take_along_axis(g[:, a:b], order, 0)
        # count[k] = #{j >= k : sv[j] - sv[k] <= tol}
        later = np.arange(n)[None, :, None] >= np.arange(n)[:, None, None]
        count = ((sv[None, :, :] - sv[:, None, :] <= np.float32(tol)) & later).sum(1)
        bk = np.argmax(count, axis=0)
        best = count[bk, np.arange(b - a)]
        r = np.arange(n)[:, None]
        member = (r >= bk[None]) & (r < (bk + best)[None])              # in sorted order
        d = np.take_along_axis(data[:, a:b], order[..., None], 0).astype(np.float64)
        out[a:b] = ((d * member[..., None]).sum(0) / best[:, None]).astype(np.float32)
    return out


PLATES = ("mode", "median")


def estimate_plate(frames, method: str = "mode", *, threshold: float = DEFAULT_THRESHOLD, value_range=None,
                   engine: str = "numba") -> np.ndarray:
    """The background plate of ``frames`` by ``method`` (``mode``: :func:`mode_plate` with the window
    :func:`mode_tolerance`; ``median``: :func:`median_plate`). ``value_range``: the intensity range
    (None: 1 for float frames, the integer type's maximum)."""
    if method == "median":
        return median_plate(frames)
    if method != "mode":
        raise ValueError(f"plate method must be one of {', '.join(PLATES)}, got {method!r}")
    if value_range is None:
        a = frames if isinstance(frames, np.ndarray) else np.asarray(frames[0])
        value_range = float(np.iinfo(a.dtype).max) if a.dtype.kind in "iu" else 1.0
    return mode_plate(frames, mode_tolerance(threshold, value_range, noise_sigma(frames)), engine=engine)


class PlateSampler:
    """Keeps at most ``n`` frames spread evenly over a stream of unknown length, for the median.

    Every ``stride``-th frame is kept; when ``n`` are held, every second one is dropped and the
    stride doubles (deterministic decimation), so the kept frames always span the whole stream
    seen so far at most twice as densely as needed. Memory: O(n) frames.
    """

    def __init__(self, n: int):
        self.n = max(1, int(n))
        self.stride = 1
        self.seen = 0
        self.frames: list[np.ndarray] = []

    def add(self, frame: np.ndarray) -> None:
        if self.seen % self.stride == 0:
            self.frames.append(np.array(frame, np.float32))
            if len(self.frames) > self.n:
                self.frames = self.frames[::2]
                self.stride *= 2
        self.seen += 1

    def plate(self, method: str = "median", *, threshold: float = DEFAULT_THRESHOLD, value_range=1.0) -> np.ndarray:
        """The plate of the kept frames (see :func:`estimate_plate`)."""
        return estimate_plate(self.frames, method, threshold=threshold, value_range=value_range)


def difference(frame: np.ndarray, plate: np.ndarray) -> np.ndarray:
    """The grayscale of the colour difference image, gray(|frame - plate|) (float32 (H, W)): the paper
    thresholds "grayscale versions of our color difference images", so an orange puppet on a grey set
    of the same luminance still differs."""
    return gray(np.abs(np.asarray(frame, np.float32) - np.asarray(plate, np.float32)))


def moving_mask(frame: np.ndarray, plate: np.ndarray, threshold: float) -> np.ndarray:
    """Eq. 1: True where gray(|frame - plate|) exceeds ``threshold`` (absolute, in the frames' units)."""
    return difference(frame, plate) > threshold


__all__ = ["DEFAULT_THRESHOLD", "PLATES", "PlateSampler", "difference", "estimate_plate", "gray", "median_plate",
           "mode_plate", "mode_plate_reference", "mode_tolerance", "moving_mask"]
