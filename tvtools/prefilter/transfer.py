"""Transfer curves, so that frames are blended in linear light.

A stream whose header says ``metadata["transfer"]`` is ``srgb``, ``bt709``
or ``gamma G`` holds display-encoded code values; averaging those (what
ffmpeg's ``tmix`` does) darkens moving edges. The pre-filter decodes to
linear values on the stream's own scale (``black + L * (white - black)``,
L in [0, 1]), filters, and encodes back for integer output.

Curves are defined on unit values v = (code - black) / (white - black) and
extended to negative values by odd symmetry (noise below black survives).
"""

from __future__ import annotations

import numpy as np

from tvtools.frames.errors import UserError

KNOWN = ("srgb", "bt709", "gamma")


def curve_name(transfer: str | None) -> str | None:
    """Normalised name of a header's transfer, None for linear/absent;
    raises for curves we cannot invert (pq, hlg...)."""
    if transfer is None or str(transfer).lower() in ("linear", ""):
        return None
    t = str(transfer).lower()
    if t in ("srgb", "bt709") or t.startswith("gamma"):
        if t.startswith("gamma"):
            gamma_of(t)
        return t
    raise UserError(f"the stream's transfer curve {transfer!r} is not one tv-prefilter can decode "
                    "(srgb, bt709, gamma G); use --linearize no to filter its code values")


def gamma_of(t: str) -> float:
    try:
        g = float(t.split()[1] if " " in t else t[5:])
    except (ValueError, IndexError):
        raise UserError(f"transfer {t!r} is not 'gamma G'") from None
    if not g > 0:
        raise UserError(f"transfer {t!r}: gamma must be positive")
    return g


def decode_unit(v: np.ndarray, curve: str) -> np.ndarray:
    """Encoded unit values -> linear unit values."""
    v = np.asarray(v, np.float64)
    a = np.abs(v)
    if curve == "srgb":
        lin = np.where(a <= 0.04045, a / 12.92, ((a + 0.055) / 1.055) ** 2.4)
    elif curve == "bt709":
        lin = np.where(a < 0.081, a / 4.5, ((a + 0.099) / 1.099) ** (1 / 0.45))
    else:
        lin = a ** gamma_of(curve)
    return np.sign(v) * lin


def encode_unit(lin: np.ndarray, curve: str) -> np.ndarray:
    """Linear unit values -> encoded unit values (inverse of :func:`decode_unit`)."""
    lin = np.asarray(lin, np.float64)
    a = np.abs(lin)
    if curve == "srgb":
        v = np.where(a <= 0.0031308, 12.92 * a, 1.055 * a ** (1 / 2.4) - 0.055)
    elif curve == "bt709":
        v = np.where(a < 0.018, 4.5 * a, 1.099 * a ** 0.45 - 0.099)
    else:
        v = a ** (1.0 / gamma_of(curve))
    return np.sign(lin) * v


class Transfer:
    """Decode/encode on a stream's code scale [black, white]."""

    def __init__(self, curve: str, black: float, white: float):
        self.curve, self.black, self.span = curve, float(black), float(white) - float(black)
        if not self.span > 0:
            raise UserError(f"white level {white} is not above black level {black}")

    def decode(self, code: np.ndarray) -> np.ndarray:
        return self.black + self.span * decode_unit((np.asarray(code, np.float64) - self.black) / self.span,
                                                    self.curve)

    def encode(self, lin: np.ndarray) -> np.ndarray:
        return self.black + self.span * encode_unit((np.asarray(lin, np.float64) - self.black) / self.span,
                                                    self.curve)

    def lut(self, dtype: str, acc_dtype) -> np.ndarray:
        """code -> linear value for every code of an integer type."""
        n = 256 if dtype == "uint8" else 65536
        return self.decode(np.arange(n)).astype(acc_dtype)

    def quantiser(self, top: int) -> np.ndarray:
        """Linear-value thresholds: code c is the output for linear values in
        [thr[c - 1], thr[c]), i.e. encode(v) rounds to c (the curve is
        monotone, so this is exact rounding in the encoded domain)."""
        return self.decode(np.arange(top) + 0.5)

    def quantise(self, lin: np.ndarray, top: int, thresholds: np.ndarray) -> tuple[np.ndarray, int]:
        """Linear values -> codes 0..top (rounded in the encoded domain), clipped count."""
        codes = np.searchsorted(thresholds, lin.ravel(), side="right").reshape(lin.shape)
        lo = self.decode(np.array([-0.5]))[0]
        hi = self.decode(np.array([top + 0.5]))[0]
        clipped = int(np.count_nonzero((lin < lo) | (lin >= hi)))
        return codes, clipped
