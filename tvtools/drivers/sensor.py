"""The simulated sensor: light collected -> code values.

Photometry (used by the ``sim`` and ``replay`` drivers alike): a frame's
signal, in units of the white level, is

    s = gain * (1 / t_ref) * integral over the open shutter of L(t) dt

where L is the scene's linear intensity in [0, 1] and ``t_ref`` the
*reference exposure* (default: the program's longest open time). So a
continuous exposure of any length shows a static scene at its intensity, an
alternate program's gain-compensated short frames match its long ones, and
a coded camera's frame is (slot length / t_ref) times the sum of the
sub-frames its code lets in (002's u = A s, scaled by T/N / t_ref; stated
in each stream's ``metadata["photometry"]``).

Then, in this order: colour sampling (mono scenes give equal R, G, B; an RGB
scene seen by a mono sensor gives Rec. 709 luminance; a Bayer sensor keeps
one colour per pixel), shot noise (Poisson on ``full_well`` electrons at
white, before the gain), read noise (Gaussian, ``read_noise`` in units of
the white level, before the gain), saturation at the white level, and
quantisation ``black + s * (white - black)`` rounded to the output type.
Float32 output keeps ``s`` itself (black 0, white 1), not rounded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tvtools.frames.errors import UserError
from tvtools.frames.model import StreamHeader, dtype_max
from tvtools.frames.ops import bayer_masks

LUMA = np.array([0.2126, 0.7152, 0.0722])


@dataclass
class Sensor:
    layout: str = "mono"
    dtype: str = "uint16"
    black_level: float = 0.0
    white_level: float | None = None
    read_noise: float = 0.0
    full_well: float | None = None
    saturate: bool = True
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self):
        if self.white_level is None:
            self.white_level = 1.0 if self.dtype == "float32" else dtype_max(self.dtype)
        if self.dtype == "float32":
            self.black_level, self.white_level = 0.0, 1.0
        if not self.white_level > self.black_level:
            raise UserError(f"white level {self.white_level} must exceed black level {self.black_level}")
        if self.read_noise < 0:
            raise UserError("read noise must be >= 0")
        if self.full_well is not None and not self.full_well > 0:
            raise UserError("full well must be positive")
        self._rng = np.random.default_rng(self.seed)

    @property
    def channels(self) -> int:
        return 3 if self.layout == "rgb" else 1

    def header(self, width: int, height: int, fps: float | None, metadata: dict) -> StreamHeader:
        return StreamHeader(width=width, height=height, channels=self.channels, dtype=self.dtype, layout=self.layout,
                            fps=fps, black_level=self.black_level, white_level=self.white_level, metadata=metadata)

    def describe(self) -> dict:
        return {"read_noise": self.read_noise, "full_well": self.full_well, "saturate": self.saturate,
                "noise_seed": self.seed}

    def sample_colour(self, img: np.ndarray) -> np.ndarray:
        """Scene image (H, W) or (H, W, 3) -> what the sensor's layout sees."""
        if self.layout == "mono":
            return img @ LUMA if img.ndim == 3 else img
        if self.layout == "rgb":
            return img if img.ndim == 3 else np.repeat(img[..., None], 3, axis=2)
        if img.ndim == 2:
            return img
        out = np.empty(img.shape[:2])
        for ch, (_c, m) in enumerate(bayer_masks(self.layout[6:].upper(), img.shape[:2]).items()):
            out[m] = img[..., ch][m]
        return out

    def capture(self, signal: np.ndarray, gain: float = 1.0) -> np.ndarray:
        """``signal``: light collected in units of white, *including* the gain
        (s above), already colour-sampled. Returns the frame's samples."""
        s = np.asarray(signal, dtype=np.float64)
        if self.full_well is not None or self.read_noise:
            pre = s / gain
            if self.full_well is not None:
                pre = self._rng.poisson(np.clip(pre, 0, None) * self.full_well) / self.full_well
            if self.read_noise:
                pre = pre + self._rng.normal(0.0, self.read_noise, size=pre.shape)
            s = pre * gain
        if self.saturate:
            s = np.minimum(s, 1.0)
        if self.dtype == "float32":
            return s.astype(np.float32)
        code = np.rint(self.black_level + s * (self.white_level - self.black_level))
        return np.clip(code, 0, dtype_max(self.dtype)).astype(self.dtype)
