"""Background plate and moving pixels (paper 003, Sec. 2.1, Eq. 1).

Conventions: frames are arrays (row, column[, channel]) of linear
intensities in any numeric type; the functions here work in float32. The
grayscale of an RGB frame is its Rec. 709 luminance, of any other channel
count the channel mean.
"""

from __future__ import annotations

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

    def plate(self) -> np.ndarray:
        return median_plate(self.frames)


def difference(frame: np.ndarray, plate: np.ndarray) -> np.ndarray:
    """The grayscale of the colour difference image, gray(|frame - plate|) (float32 (H, W)): the paper
    thresholds "grayscale versions of our color difference images", so an orange puppet on a grey set
    of the same luminance still differs."""
    return gray(np.abs(np.asarray(frame, np.float32) - np.asarray(plate, np.float32)))


def moving_mask(frame: np.ndarray, plate: np.ndarray, threshold: float) -> np.ndarray:
    """Eq. 1: True where gray(|frame - plate|) exceeds ``threshold`` (absolute, in the frames' units)."""
    return difference(frame, plate) > threshold


__all__ = ["DEFAULT_THRESHOLD", "PlateSampler", "difference", "gray", "median_plate", "moving_mask"]
