"""The Fourier camera (paper 000, Sec. 5): a per-pixel sliding temporal DFT,
band power, dominant frequency, and edits in Fourier space.

>>> import numpy as np
>>> from tvtools.fourier import stft, band_power, edit
>>> frames = np.random.default_rng(0).random((200, 24, 32), np.float32)   # (T, H, W): 500 fps, say
>>> spec = stft(frames, window=32, hop=10, bands="0-8")
>>> spec.coefficients.shape            # (T_out, K, H, W) complex64
(17, 9, 24, 32)
>>> bool(np.allclose(spec.coefficients[0], np.fft.rfft(frames[:32], axis=0)[:9], atol=1e-4))
True
>>> out = edit(frames, {0: 0.0}, window=32, hop=8, at="input")   # remove the DC band: motion only

Convention (``docs/FOURIER.md``, ``man tv-fourier``): the window of output
``o`` holds input frames ``first_frame .. last_frame = first_frame + W - 1``
(``last_frame = W - 1 + round(o * hop)``); its coefficient of band ``k`` is

    X_k = sum_{m=0}^{W-1} w[m] (x[first_frame + m] - black) exp(-2 pi i k m / W)

numpy's ``rfft`` convention (negative exponent, no normalisation), with
``w`` the periodic (DFT-even) taper (rect: all ones) and ``black`` the
stream's black level. Band ``k`` is centred on ``k * fps / W`` Hz, ``k`` in
``0 .. W // 2``. Axes: (output, band, row, column[, channel]); intensities
linear; times in seconds.

The coefficients come from an absolute-phase sliding DFT (float32 state by
default, ``precision="double"`` for float64) with exact re-anchoring every
``resync`` frames (256, or 65,536 in float64), so the error does not grow
with the stream's length (bounds and measurements in ``docs/FOURIER.md``). Only
the requested bands are computed (plus the neighbours a taper mixes in),
and tiles whose samples do not move beyond ``static_threshold`` are not
slid at all.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from tvtools.frames.errors import UserError

#: Cosine-sum tapers, ``w[m] = sum_j (-1)^j a_j cos(2 pi j m / W)``, periodic
#: (DFT-even: the same as ``scipy.signal.get_window(name, W, fftbins=True)``).
TAPERS: dict[str, tuple[float, ...]] = {
    "rect": (1.0,),
    "hann": (0.5, 0.5),
    "hamming": (0.54, 0.46),
    "blackman": (0.42, 0.5, 0.08),
    "blackmanharris": (0.35875, 0.48829, 0.14128, 0.01168),
}

#: Arithmetic of the sliding state: ``single`` (float32, the default: twice the SIMD width) or ``double``.
PRECISIONS = ("single", "double")
#: Default frames between exact re-anchorings of the sliding state, per precision: the error of the state
#: is a function of at most this many frames of history, whatever the stream's length.
RESYNC_BY_PRECISION = {"single": 256, "double": 1 << 16}
#: The float64 state's period (kept under its old name).
RESYNC = RESYNC_BY_PRECISION["double"]
#: The float32 state's period for integer samples of at most 16 bits, whose frame differences are exact in
#: float32: measured at 1024 frames, 0.7-1.1e-7 of the largest coefficient, below float samples' 3.4e-7 at 256
#: (docs/FOURIER.md, "Stability"); re-anchoring costs W/R of the sliding work, 3 % instead of 12.5 %.
RESYNC_SINGLE_SHORT_INT = 1024


def default_resync(precision: str, dtype) -> int:
    """Frames between exact re-anchorings of the sliding state by default: :data:`RESYNC_BY_PRECISION`, or
    :data:`RESYNC_SINGLE_SHORT_INT` for a float32 state over integer samples of at most 16 bits."""
    dt = np.dtype(dtype)
    if precision == "single" and dt.kind in "ui" and dt.itemsize <= 2:
        return RESYNC_SINGLE_SHORT_INT
    return RESYNC_BY_PRECISION[precision]


#: Default tile (rows x samples per row): the unit of static detection and of
#: the kernel's work; whole 256-sample row runs keep its memory traffic contiguous. 4096 samples: fewer
#: per-tile overheads than 1024 (+5-45 %, measured, docs/FOURIER.md), the state (9 bands: 280 KiB in
#: float32) still in L2, and static detection barely coarser (static-mover: 83 % skipped instead of 87 %).
TILE = (16, 256)
#: Frames whose rows hold more than 256 and at most this many samples get tiles of whole rows instead
#: (:func:`default_tile`): a whole-row tile is one contiguous span of the ring and of the state, so the kernel
#: slides it in place, without copying its state in and out per chunk.
WHOLE_ROW_TILE = 1024
#: Below this many samples x frames per kernel call, run on one thread (a
#: parallel launch costs milliseconds on a busy machine).
PARALLEL_SAMPLES = 1 << 21
#: Ring-buffer budget of the streaming transform (bytes of frames per chunk): small, so that the outputs of
#: one chunk (K complex64 per sample and output) stay in the cache until their consumer reads them.
CHUNK_BYTES = 8 << 20

__all__ = [
    "CHUNK_BYTES",
    "PRECISIONS",
    "RESYNC",
    "RESYNC_BY_PRECISION",
    "RESYNC_SINGLE_SHORT_INT",
    "TAPERS",
    "TILE",
    "WHOLE_ROW_TILE",
    "BandPlan",
    "Editor",
    "SlidingDFT",
    "Spectrum",
    "band_colours",
    "band_frequencies",
    "band_plan",
    "band_power",
    "colour_code",
    "default_resync",
    "default_tile",
    "dominant_band",
    "edit",
    "exact_dft",
    "input_rate_padding",
    "iter_stft",
    "legend_strip",
    "mosaic",
    "noise_threshold",
    "output_ends",
    "parse_bands",
    "parse_gains",
    "stft",
    "taper_dft",
    "taper_weights",
    "twiddles",
]


# -- bands, tapers, twiddles ------------------------------------------------------


def parse_bands(spec: str | Iterable[int] | None, window: int, default: str = "0-8") -> list[int]:
    """Bands from ``"0-8"``, ``"0,2,5-7"`` or a list; ``None``: ``default``
    clipped to the window's ``0 .. window // 2``. Sorted, unique."""
    top = window // 2
    if spec is None:
        lo, hi = (int(v) for v in default.split("-"))
        return list(range(lo, min(hi, top) + 1))
    if isinstance(spec, str):
        out: set[int] = set()
        for part in spec.replace(" ", "").split(","):
            if not part:
                continue
            m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
            if not m:
                raise UserError(f"bands {spec!r}: {part!r} is not a band or a range like 0-8")
            a, b = int(m[1]), int(m[2] if m[2] is not None else m[1])
            if b < a:
                raise UserError(f"bands {spec!r}: range {part} runs backwards")
            out.update(range(a, b + 1))
        bands = sorted(out)
    else:
        bands = sorted({int(b) for b in spec})
    if not bands:
        raise UserError("no bands given")
    bad = [b for b in bands if not 0 <= b <= top]
    if bad:
        raise UserError(f"band {bad[0]} is outside 0..{top} (a {window}-frame window has bands 0..{top})")
    return bands


def taper_weights(taper: str, window: int) -> np.ndarray:
    """The taper ``w[m]``, ``m = 0 .. window - 1`` (float64, periodic)."""
    a = _taper_coefficients(taper)
    m = np.arange(window)
    w = np.zeros(window)
    for j, aj in enumerate(a):
        w += (-1) ** j * aj * _cos_exact(j * m, window)
    w[np.abs(w) < 1e-14] = 0.0  # Hann, Blackman: exactly zero at m = 0, not 1e-17
    return w


def _taper_coefficients(taper: str) -> tuple[float, ...]:
    try:
        return TAPERS[taper]
    except KeyError:
        raise UserError(f"unknown taper {taper!r} (known: {', '.join(TAPERS)})") from None


def _cos_exact(km, window):
    """cos(2 pi km / window) with the argument reduced exactly and the
    quarter turns exact (so k = 0 and k = W/2 have real twiddles)."""
    a = np.asarray(km) % window
    v = np.cos(2 * np.pi * a / window)
    if window % 4 == 0:
        v = np.where(a == 0, 1.0, v)
        v = np.where(a == window // 2, -1.0, v)
        v = np.where((a == window // 4) | (a == 3 * window // 4), 0.0, v)
    elif window % 2 == 0:
        v = np.where(a == 0, 1.0, np.where(a == window // 2, -1.0, v))
    else:
        v = np.where(a == 0, 1.0, v)
    return v


def _sin_exact(km, window):
    a = np.asarray(km) % window
    v = np.sin(2 * np.pi * a / window)
    if window % 4 == 0:
        v = np.where((a == 0) | (a == window // 2), 0.0, v)
        v = np.where(a == window // 4, 1.0, np.where(a == 3 * window // 4, -1.0, v))
    elif window % 2 == 0:
        v = np.where((a == 0) | (a == window // 2), 0.0, v)
    else:
        v = np.where(a == 0, 0.0, v)
    return v


def twiddles(bins: Sequence[int], window: int) -> tuple[np.ndarray, np.ndarray]:
    """``(cos, -sin)`` tables (len(bins), window) of ``exp(-2 pi i k m / W)``."""
    k = np.asarray(bins, np.int64)[:, None]
    m = np.arange(window)[None, :]
    return _cos_exact(k * m, window), -_sin_exact(k * m, window)


def taper_dft(taper: str, window: int, bands: Sequence[int]) -> np.ndarray:
    """``sum_m w[m] exp(-2 pi i k m / W)`` for each band: the coefficients of
    a constant 1 (what the black level contributes, per unit)."""
    c, s = twiddles(bands, window)
    w = taper_weights(taper, window)
    return (c + 1j * s) @ w


@dataclass
class BandPlan:
    """Which rect bins the kernel slides, and how they combine into the
    tapered bands: ``X^w_b = sum_j weight[b, j] * (conj?) X[idx[b, j]]``."""

    window: int
    bands: list[int]
    taper: str
    bins: np.ndarray  # (nb,) int64, rect bins in 0 .. W//2
    idx: np.ndarray  # (K, J) int64 into bins, -1 pads
    conj: np.ndarray  # (K, J) bool
    weight: np.ndarray  # (K, J) float64

    @property
    def realbin(self) -> np.ndarray:
        return (self.bins == 0) | (2 * self.bins == self.window)

    @property
    def plain(self) -> np.ndarray:
        """Bands that are one rect bin as it is (all of them for ``rect``)."""
        return (np.all(self.idx[:, 1:] < 0, axis=1) & (self.weight[:, 0] == 1.0) & ~self.conj[:, 0])


def band_plan(bands: Sequence[int], window: int, taper: str = "rect") -> BandPlan:
    """The rect bins a cosine-sum taper needs: a taper with J terms mixes
    bins ``k - J + 1 .. k + J - 1`` into band ``k`` (``X_{-k} = conj X_k``
    and ``X_{k+W} = X_k`` for real input)."""
    a = _taper_coefficients(taper)
    if not bands:
        e = np.zeros((0, 1), np.int64)
        return BandPlan(window, [], taper, np.zeros(0, np.int64), e, np.zeros((0, 1), bool), np.zeros((0, 1)))
    terms: list[list[tuple[int, bool, float]]] = []
    need: set[int] = set()
    for b in bands:
        acc: dict[tuple[int, bool], float] = {}
        for j, aj in enumerate(a):
            for k, wt in ([(b, aj)] if j == 0 else [(b - j, (-1) ** j * aj / 2), (b + j, (-1) ** j * aj / 2)]):
                k %= window
                conj = k > window // 2
                if conj:
                    k = window - k
                if conj and (k == 0 or 2 * k == window):
                    conj = False  # real bins: conj X = X
                acc[(k, conj)] = acc.get((k, conj), 0.0) + wt
                need.add(k)
        terms.append([(k, c, w) for (k, c), w in sorted(acc.items()) if w != 0.0])
    bins = np.array(sorted(need), np.int64)
    pos = {int(k): i for i, k in enumerate(bins)}
    J = max(len(t) for t in terms)
    idx = np.full((len(bands), J), -1, np.int64)
    conj = np.zeros((len(bands), J), bool)
    weight = np.zeros((len(bands), J))
    for bi, t in enumerate(terms):
        for j, (k, c, w) in enumerate(t):
            idx[bi, j], conj[bi, j], weight[bi, j] = pos[k], c, w
    return BandPlan(window, list(bands), taper, bins, idx, conj, weight)


def noise_threshold(frames: np.ndarray, factor: float = 8.0) -> float:
    """A static threshold from the noise: ``factor`` times a robust estimate
    of the temporal noise (sigma = 1.4826 median |x[t+1] - x[t]| / sqrt 2
    over every sample of ``frames`` (n >= 2, *shape)), in sample units. Meant
    for scenes that are mostly static, where the median difference is noise."""
    x = np.asarray(frames, np.float64)
    if len(x) < 2:
        return 0.0
    d = np.abs(np.diff(x, axis=0))
    return float(factor * 1.4826 * np.median(d) / np.sqrt(2.0))


def default_tile(row_len: int, rows: int | None = None) -> tuple[int, int]:
    """The tile for frames of ``row_len`` samples per row (width times channels) and ``rows`` rows:
    :data:`TILE`, or whole rows (about 4096 samples per tile) when ``256 < row_len <= WHOLE_ROW_TILE``; for
    frames of fewer than ``16 x`` that many rows, ``ceil(rows / 16)`` rows (at least a quarter of it: about
    1024 samples), so that small frames still get about 16 tiles (static detection stays local, both threads
    get work)."""
    if TILE[1] < row_len <= WHOLE_ROW_TILE:
        th, tw = max(1, (TILE[0] * TILE[1]) // row_len), row_len
    else:
        th, tw = TILE
    if rows:
        th = min(th, max(max(1, th // 4), -(-int(rows) // 16)))
    return (th, tw)


def band_frequencies(bands: Sequence[int], window: int, fps: float | None) -> np.ndarray:
    """Centre frequency of each band in Hz (``k * fps / W``); in cycles per
    frame when ``fps`` is None."""
    return np.asarray(bands, float) * ((fps or 1.0) / window)


def output_ends(n_frames: int, window: int, hop: float, final: bool = False) -> list[int]:
    """Last frames of the output windows of an ``n_frames`` stream: ``W - 1 +
    round(o * hop)`` while inside the stream; ``final`` adds ``n_frames - 1``
    if the last window stops short of it (so every frame is covered)."""
    ends = []
    o = 0
    while True:
        e = window - 1 + int(math.floor(o * hop + 0.5))
        if e >= n_frames:
            break
        ends.append(e)
        o += 1
    if final and n_frames >= window and (not ends or ends[-1] != n_frames - 1):
        ends.append(n_frames - 1)
    return ends


# -- the sliding DFT ------------------------------------------------------------


class SlidingDFT:
    """Per-pixel sliding temporal DFT over ``window`` frames, streaming.

    Frames go into a ring buffer (:meth:`slot` + :meth:`commit`, or
    :meth:`push`); :meth:`process` advances the transform over every
    committed frame and returns the coefficients of the windows ending at the
    given frames. Memory: the ring (``window + chunk`` frames) and the state
    (two float32, or float64, per computed bin and sample).

    Parameters
    ----------
    shape : tuple
        Frame shape (H, W) or (H, W, C); every sample (Bayer site, colour
        channel) is transformed independently.
    dtype : numpy dtype
        Sample type of the frames (uint8, uint16, float32 or float64).
    window : int
        W, frames per window (>= 2).
    bands : str or list of int, optional
        Bands to compute (default ``0-8`` clipped to ``W // 2``).
    taper : str
        ``rect`` (the paper's plain DFT), ``hann``, ``hamming``, ``blackman``,
        ``blackmanharris``.
    offset : float
        Subtracted from every sample (the black level) before the transform.
    static_threshold : float
        Tiles none of whose samples moves more than this (sample units) from
        its value at the start of a chunk's windows are skipped: their DC
        band is a running sum and every other rect bin is taken as zero
        (error <= W * threshold per rect bin). 0 (default) skips only tiles
        that do not change at all (exact); negative: never skip.
    tile : (rows, samples), optional
        Tile size: the unit of the kernel's work and of static detection
        (default :func:`default_tile`: 16 x 256, or whole rows for rows of
        257 to 1024 samples, about 4096 samples; fewer rows in frames of
        fewer than 16 tile heights). Tiles of whole rows are slid in place.
    precision : ``"single"`` or ``"double"``
        The sliding arithmetic and state: float32 (default; twice the SIMD
        width, re-anchored every 256 frames, every 1024 for integer samples
        of at most 16 bits) or float64 (re-anchored every 65,536). Error
        bounds in ``docs/FOURIER.md``.
    resync : int, optional
        Frames between exact re-anchorings of the state (bounds the error
        independently of the stream's length; default per precision and
        sample type, :func:`default_resync`).
    chunk : int, optional
        Frames per kernel call at most (default: as many as fit 8 MiB, 16
        to 256, and at least ``window``), and the ring's capacity.
    check_finite : bool, optional
        Look for NaN/Inf (default: for float input). Windows holding one get
        NaN/Inf coefficients; the pixel recovers exactly once it leaves.
    """

    def __init__(self, shape, dtype, *, window: int = 32, bands=None, taper: str = "rect", offset: float = 0.0,
                 static_threshold: float = 0.0, tile: tuple[int, int] | None = None, resync: int | None = None,
                 chunk: int | None = None, check_finite: bool | None = None, precision: str = "single",
                 _ring: np.ndarray | None = None):
        window = int(window)
        if window < 2:
            raise UserError(f"the window must hold at least 2 frames, got {window}")
        self.window = window
        self.shape = tuple(int(s) for s in shape)
        if len(self.shape) not in (2, 3):
            raise UserError(f"frames must be (H, W) or (H, W, C), got shape {self.shape}")
        self.dtype = np.dtype(dtype)
        if self.dtype.kind not in "uif":
            raise UserError(f"samples of type {self.dtype} are not supported")
        self.plan = band_plan([] if isinstance(bands, (list, tuple)) and not bands else parse_bands(bands, window),
                              window, taper)
        self.bands = self.plan.bands
        self.taper = taper
        self.offset = float(offset)
        self.static_threshold = float(static_threshold)
        self.row_len = self.shape[1] * (self.shape[2] if len(self.shape) == 3 else 1)
        tile = default_tile(self.row_len, self.shape[0]) if tile is None else tile
        self.tile = (max(1, int(tile[0])), max(1, int(tile[1])))
        if precision not in PRECISIONS:
            raise UserError(f"precision must be single or double, got {precision!r}")
        self.precision = precision
        self.state_dtype = np.dtype(np.float32 if precision == "single" else np.float64)
        self.resync = max(1, int(resync if resync is not None else default_resync(precision, self.dtype)))
        self.npix = self.shape[0] * self.row_len
        self.check_finite = self.dtype.kind == "f" if check_finite is None else bool(check_finite)
        nb = len(self.plan.bins)
        c64, s64 = twiddles(self.plan.bins, window)
        # the tables in the state's type: a sample enters and later leaves with the same rounded twiddle
        self._ctab = np.ascontiguousarray(c64, self.state_dtype)
        self._stab = np.ascontiguousarray(s64, self.state_dtype)
        self._what = taper_dft(taper, window, self.bands)  # (K,) coefficients of a constant 1
        self.re = np.zeros((nb, self.npix), self.state_dtype)
        self.im = np.zeros((nb, self.npix), self.state_dtype)
        th, tw = self.tile
        self.ntiles = -(-self.shape[0] // th) * -(-self.row_len // tw)
        self.stale = np.zeros(self.ntiles, bool)
        if _ring is not None:
            self.ring = _ring
            self.chunk = int(chunk or 256)
            self.count = _ring.shape[0]
        else:
            frame_bytes = self.npix * self.dtype.itemsize
            self.chunk = int(chunk) if chunk else int(min(256, max(16, CHUNK_BYTES // max(frame_bytes, 1))))
            self.chunk = max(self.chunk, window)  # room for a window's worth of frames at once
            self.ring = np.zeros((window + self.chunk, self.npix), self.dtype)
            self.count = 0
        self.done = 0
        self._anchor = 0
        self.stats = {"tile_chunks": 0, "static": 0, "nonfinite": 0, "anchors": 0}

    # -- feeding ---------------------------------------------------------------
    @property
    def capacity(self) -> int:
        """Frames that may wait for :meth:`process` at most."""
        return self.ring.shape[0] - self.window

    @property
    def pending(self) -> int:
        return self.count - self.done

    def slot(self) -> np.ndarray:
        """A writable view (the frame shape) where frame ``count`` goes."""
        if self.pending >= self.capacity:
            raise RuntimeError("the ring is full: call process() first")
        return self.ring[self.count % self.ring.shape[0]].reshape(self.shape)

    def commit(self) -> None:
        """The frame written into :meth:`slot` is complete."""
        self.count += 1

    def push(self, frames: np.ndarray) -> None:
        """Copy frames (n, *shape) into the ring (at most :attr:`capacity` pending)."""
        n = len(frames)
        if self.pending + n > self.capacity:
            raise RuntimeError(f"{n} frames do not fit the ring ({self.capacity - self.pending} free): process() first")
        flat = np.asarray(frames).reshape(n, -1)
        L = self.ring.shape[0]
        a = self.count % L
        k = min(n, L - a)
        self.ring[a : a + k] = flat[:k]
        self.ring[: n - k] = flat[k:]
        self.count += n

    def frame(self, t: int) -> np.ndarray:
        """Frame ``t`` as held in the ring (a view; only the last
        ``ring length`` frames are there)."""
        L = self.ring.shape[0]
        if not (self.count - L <= t < self.count) or t < 0:
            raise IndexError(f"frame {t} is no longer (or not yet) in the ring")
        return self.ring[t % L].reshape(self.shape)

    # -- transforming ----------------------------------------------------------
    def process(self, ends: Sequence[int] = (), *, power: bool = False, out: np.ndarray | None = None) -> np.ndarray:
        """Slide over every pending frame; return the coefficients (n_out, K,
        *shape) complex64 of the windows ending at ``ends`` (absolute frame
        indices among the pending frames, ascending), or with ``power`` their
        power |X|^2 as float32 (computed without rotating the state).

        ``out``: an array (>= n_out, K, *shape) of that type to write into
        (a view of its first n_out entries is returned): reusing one buffer
        spares fresh memory, whose first touch costs more than the transform
        on some machines."""
        from . import _kernels

        t0, n = self.done, self.pending
        ends = np.asarray(ends, np.int64)
        if len(ends) and (ends[0] < t0 or ends[-1] >= t0 + n or np.any(np.diff(ends) <= 0)):
            raise ValueError(f"output ends must ascend within the pending frames {t0}..{t0 + n - 1}")
        K = len(self.bands)
        dtype = np.float32 if power else np.complex64
        if out is None:
            out = np.empty((len(ends), K, self.npix), dtype)
        else:
            if out.dtype != dtype or out.shape[0] < len(ends) or math.prod(out.shape[1:]) != K * self.npix:
                raise ValueError(f"out must be {dtype.__name__} of shape (>= {len(ends)}, {K}) + {self.shape}")
            out = out[: len(ends)].reshape(len(ends), K, self.npix)
        if n == 0 or K == 0:
            self.done = t0 + n
            return out.reshape((len(ends), K) + self.shape)
        tau = self.static_threshold
        mode = np.zeros(self.ntiles, np.int8)
        ring = self.ring
        dcoff = self.offset * self.window
        s = 0
        while s < n:
            if t0 + s - self._anchor >= self.resync:
                # exact re-anchoring on schedule: every tile's state is summed afresh from its window
                self.stale[:] = True
                self._anchor = t0 + s
                self.stats["anchors"] += 1
            m = min(self.chunk, n - s, self._anchor + self.resync - (t0 + s))
            sel = ends[(ends >= t0 + s) & (ends < t0 + s + m)]
            first = int(np.searchsorted(ends, t0 + s))
            o = out[first : first + len(sel)]
            p = self.plan
            kern = _kernels.sdft_chunk if m * self.npix >= PARALLEL_SAMPLES else _kernels.sdft_chunk_serial
            kern(ring, t0 + s, m, self.window, p.bins, p.realbin, self._ctab, self._stab, p.idx, p.conj, p.weight,
                 p.plain, sel, self.re, self.im, self.stale, float(tau), self.check_finite, self.tile[0], self.tile[1],
                 self.row_len, float(dcoff), o if power else o.view(np.float32), mode)
            self.stats["tile_chunks"] += self.ntiles
            self.stats["static"] += int(np.count_nonzero(mode == 1))
            self.stats["nonfinite"] += int(np.count_nonzero(mode == 2))
            s += m
        self.done = t0 + n
        return out.reshape((len(ends), K) + self.shape)

    def state_coefficients(self) -> np.ndarray:
        """The sliding state rotated to window phase (in float64): the rect-bin
        coefficients (nb, *shape) complex128 of the window ending at the last
        processed frame (``plan.bins`` order; no taper, no black level), as
        the sliding update holds them (valid for tiles slid in the last
        chunk; the stability tests read it)."""
        e = self.done - 1
        ph = (e - self.window + 1) % self.window
        rot = self._ctab[:, ph].astype(np.float64) - 1j * self._stab[:, ph].astype(np.float64)  # w^(k ph)
        X = rot[:, None] * (self.re.astype(np.float64) + 1j * self.im.astype(np.float64))
        return X.reshape((len(self.plan.bins),) + self.shape)

    def direct(self, e: int) -> np.ndarray:
        """The coefficients (K, *shape) complex64 of the window ending at
        frame ``e`` straight from the ring (float64 sums), without sliding."""
        ts = np.arange(e - self.window + 1, e + 1)
        win = np.zeros((self.window, self.npix))
        for m, t in enumerate(ts):
            if t >= 0:
                win[m] = self.frame(int(t)).reshape(-1)
        win -= self.offset
        win *= taper_weights(self.taper, self.window)[:, None]
        c, s = twiddles(self.bands, self.window)
        X = (c + 1j * s) @ win
        return X.astype(np.complex64).reshape((len(self.bands),) + self.shape)

    @property
    def skipped_fraction(self) -> float:
        """Fraction of (tile, chunk) pairs skipped as static so far."""
        return self.stats["static"] / max(1, self.stats["tile_chunks"])


@dataclass
class Spectrum:
    """Coefficients of a clip: ``coefficients`` (T_out, K, H, W[, C])
    complex64, ``bands`` (K,), ``first_frame`` and ``last_frame`` (T_out,)
    the input frames each window spans (inclusive)."""

    coefficients: np.ndarray
    bands: list[int]
    first_frame: np.ndarray
    last_frame: np.ndarray
    window: int
    taper: str
    stats: dict = field(default_factory=dict)


def stft(frames: np.ndarray, window: int = 32, hop: float = 1, bands=None, taper: str = "rect", *,
         offset: float = 0.0, static_threshold: float = 0.0, tile=None, resync: int | None = None,
         chunk: int = 256, check_finite: bool | None = None, ends: Sequence[int] | None = None,
         power: bool = False, precision: str = "single") -> Spectrum:
    """The sliding DFT of a clip held in memory (no copy of ``frames``).

    ``frames``: (T, H, W) or (T, H, W, C), C-contiguous, any sample type.
    Outputs at ``output_ends(T, window, hop)`` unless ``ends`` is given;
    ``power``: ``coefficients`` holds |X|^2 (float32) instead.
    See :class:`SlidingDFT` for the other parameters."""
    frames = np.ascontiguousarray(frames)
    T = frames.shape[0]
    ring = frames.reshape(T, -1)
    sd = SlidingDFT(frames.shape[1:], frames.dtype, window=window, bands=bands, taper=taper, offset=offset,
                    static_threshold=static_threshold, tile=tile, resync=resync, chunk=chunk,
                    check_finite=check_finite, precision=precision, _ring=ring)
    ends = np.asarray(output_ends(T, window, hop) if ends is None else ends, np.int64)
    coeffs = np.empty((len(ends), len(sd.bands)) + frames.shape[1:], np.float32 if power else np.complex64)
    # process in slices (process() re-anchors on schedule within each)
    step = 1 << 14
    for a in range(0, T, step):
        b = min(T, a + step)
        sd.count = b
        lo, hi = np.searchsorted(ends, a), np.searchsorted(ends, b)
        sd.process(ends[lo:hi], power=power, out=coeffs[lo:hi])
    return Spectrum(coeffs, sd.bands, ends - window + 1, ends, window, taper, dict(sd.stats))


def iter_stft(frames: np.ndarray, window: int = 32, hop: float = 1, bands=None, taper: str = "rect", *,
              per_step: int = 8, offset: float = 0.0, static_threshold: float = 0.0, tile=None,
              resync: int | None = None, check_finite: bool | None = None, ends: Sequence[int] | None = None,
              power: bool = False, precision: str = "single"):
    """The sliding DFT of a clip held in memory, a few outputs at a time: yields ``(ends, coefficients)`` for
    each step of up to ``per_step`` consecutive outputs, ``coefficients`` (n, K, *frame shape) complex64
    (float32 |X|^2 with ``power``) a view of one buffer that the next step overwrites (copy what you keep).

    The same values as :func:`stft` (the same kernel and state; tests compare them), without its two costs
    at scale: ``frames`` is the ring itself (no copy of the clip, as :func:`stft`; :meth:`SlidingDFT.push`
    copies every frame), and the outputs go to a buffer of ``per_step`` outputs that stays in the cache while
    the caller consumes it, instead of one array of every output (whose first touch costs more than the
    transform on some machines). See :class:`SlidingDFT` for the other parameters."""
    frames = np.ascontiguousarray(frames)
    T = frames.shape[0]
    sd = SlidingDFT(frames.shape[1:], frames.dtype, window=window, bands=bands, taper=taper, offset=offset,
                    static_threshold=static_threshold, tile=tile, resync=resync, check_finite=check_finite,
                    precision=precision, _ring=frames.reshape(T, -1))
    ends = np.asarray(output_ends(T, window, hop) if ends is None else ends, np.int64)
    if len(ends) and (ends[0] < 0 or ends[-1] >= T or np.any(np.diff(ends) <= 0)):
        raise ValueError(f"output ends must ascend within the clip's frames 0..{T - 1}")
    per_step = max(1, int(per_step))
    buf = np.empty((min(per_step, max(len(ends), 1)), len(sd.bands)) + frames.shape[1:],
                   np.float32 if power else np.complex64)
    for lo in range(0, len(ends), per_step):
        e = ends[lo : lo + per_step]
        sd.count = int(e[-1]) + 1  # slide up to the step's last output (frames after the last one: not needed)
        yield e, sd.process(e, power=power, out=buf)


def exact_dft(frames: np.ndarray, ends: Sequence[int], window: int, bands: Sequence[int], taper: str = "rect",
              offset: float = 0.0) -> np.ndarray:
    """Reference: each window straight through ``numpy.fft.rfft`` in float64
    (zeros before the stream) -> (n_out, K, *frame shape) complex128."""
    frames = np.asarray(frames)
    w = taper_weights(taper, window)
    out = np.empty((len(ends), len(bands)) + frames.shape[1:], complex)
    for o, e in enumerate(ends):
        a = max(0, e - window + 1)
        win = np.zeros((window,) + frames.shape[1:])
        win[window - (e + 1 - a):] = frames[a : e + 1]
        win -= offset
        win *= w.reshape((-1,) + (1,) * (frames.ndim - 1))
        out[o] = np.fft.rfft(win, axis=0)[list(bands)]
    return out


# -- power, dominant band, display ------------------------------------------------


def band_power(coefficients: np.ndarray) -> np.ndarray:
    """``|X_k|^2`` (float32), same shape: the power of each band."""
    c = np.asarray(coefficients)
    return (c.real.astype(np.float32) ** 2 + c.imag.astype(np.float32) ** 2)


def _combine_pixels(power: np.ndarray, layout: str) -> np.ndarray:
    """(..., H, W[, C]) -> (..., H, W): sum over channels; Bayer: over each
    2x2 cell (every site of the cell gets the cell's total)."""
    if layout == "rgb":
        return power.sum(axis=-1)
    if layout.startswith("bayer_"):
        H, W = power.shape[-2:]
        cells = power.reshape(power.shape[:-2] + (H // 2, 2, W // 2, 2)).sum(axis=(-3, -1))
        return np.repeat(np.repeat(cells, 2, axis=-2), 2, axis=-1)
    return power


def dominant_band(coefficients: np.ndarray, bands: Sequence[int], window: int, taper: str = "rect", *,
                  threshold: float = 0.0, layout: str = "mono", is_power: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The dominant non-DC band of each pixel, and its AC RMS amplitude.

    ``coefficients`` (K, H, W[, C]) of one window. With a taper other than
    rect, the window's (weighted) mean leaks into the low bands (Hann: band
    1 gets -1/2 of the DC); it is removed first, ``X_k - X_0 What_k /
    What_0`` (``What`` the taper's own DFT), which needs band 0 among
    ``bands``. The AC RMS is ``sqrt(sum_{k in bands, k > 0} m_k |X_k|^2 /
    (W * sum_m w[m]^2))`` with ``m_k = 2`` (1 for ``k = W/2``): with a rect
    taper and every band, the temporal standard deviation of the window
    (Parseval), in sample units. Colour: powers summed over channels;
    Bayer: over each 2x2 cell. Returns ``(band, rms)``: band numbers (H, W)
    int16, -1 where the RMS is below ``threshold`` (static) or no AC band
    was requested. ``is_power``: ``coefficients`` holds |X|^2 already (a
    rect taper only: there is no leakage to remove)."""
    bands = list(bands)
    w = taper_weights(taper, window)
    c = np.asarray(coefficients)
    if is_power:
        if taper != "rect":
            raise UserError("the dominant band from powers needs the rect taper")
        p = _combine_pixels(c, layout)
    else:
        what = taper_dft(taper, window, bands)
        if taper != "rect" and np.any(np.abs(what[1:] if bands and bands[0] == 0 else what) > 1e-9):
            if 0 not in bands:
                raise UserError(f"the dominant band with a {taper} taper needs band 0 (to remove the mean's leakage)")
            i0 = bands.index(0)
            c = c - c[i0][None] * (what / what[i0]).reshape((-1,) + (1,) * (c.ndim - 1))
        p = _combine_pixels(band_power(c), layout)  # (K, H, W)
    ac = [i for i, b in enumerate(bands) if b > 0]
    H, Wd = p.shape[-2:]
    if not ac:
        return np.full((H, Wd), -1, np.int16), np.zeros((H, Wd), np.float32)
    mult = np.array([1.0 if 2 * bands[i] == window else 2.0 for i in ac])
    pac = p[ac].astype(np.float64)
    rms = np.sqrt(np.tensordot(mult, pac, axes=1) / (window * float(np.sum(w * w))))
    arg = np.argmax(pac, axis=0)
    band = np.asarray(bands)[ac][arg].astype(np.int16)
    band[rms < threshold] = -1
    return band, rms.astype(np.float32)


def band_colours(n: int) -> np.ndarray:
    """``n`` distinct colours (n, 3) in [0, 1], blue (lowest band) through
    cyan, green, yellow to red (highest): a hue ramp at full saturation."""
    if n <= 0:
        return np.zeros((0, 3))
    hue = np.linspace(240.0, 0.0, n) if n > 1 else np.array([120.0])
    h = hue / 60.0
    x = 1 - np.abs(h % 2 - 1)
    z = np.zeros(n)
    o = np.ones(n)
    sector = np.floor(h).astype(int) % 6
    table = [(o, x, z), (x, o, z), (z, o, x), (z, x, o), (x, z, o), (o, z, x)]
    rgb = np.empty((n, 3))
    for s, (r, g, b) in enumerate(table):
        sel = sector == s
        rgb[sel] = np.stack([r[sel], g[sel], b[sel]], axis=1)
    return rgb


def colour_code(band: np.ndarray, bands: Sequence[int], static=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Band map (H, W) int -> RGB float32 (H, W, 3): each AC band its
    :func:`band_colours` colour, static pixels (-1) ``static``."""
    ac = [b for b in bands if b > 0]
    cols = band_colours(len(ac))
    lut = np.zeros((max(bands, default=0) + 2, 3), np.float32)
    lut[-1] = static
    for b, c in zip(ac, cols, strict=True):
        lut[b] = c
    return lut[np.where(band < 0, lut.shape[0] - 1, band)]


# A 3x5 pixel font for legend labels (digits, '.', 'H', 'z', '-', ' ').
_FONT = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001001001001",
    "8": "111101111101111", "9": "111101111001111", ".": "000000000000010", "H": "101101111101101",
    "z": "000111001010111", "-": "000000111000000", " ": "000000000000000", "s": "000011110011110",
}


def _draw_text(img: np.ndarray, x: int, y: int, text: str, scale: int = 1, colour=(1.0, 1.0, 1.0)) -> int:
    """Draw ``text`` with the 3x5 font at (x, y) (top-left, pixels); returns the x after it."""
    for ch in text:
        glyph = _FONT.get(ch, _FONT[" "])
        for i, bit in enumerate(glyph):
            if bit == "1":
                r, c = y + (i // 3) * scale, x + (i % 3) * scale
                img[r : r + scale, c : c + scale] = colour
        x += 4 * scale
    return x


def legend_strip(width: int, bands: Sequence[int], fps: float | None, window: int) -> np.ndarray:
    """A legend (rows, width, 3) float32: one swatch per AC band in its
    colour, labelled with its centre frequency (Hz, or the band number
    when the rate is unknown); a black swatch marked '-' is 'static'."""
    ac = [b for b in bands if b > 0]
    cols = band_colours(len(ac))
    scale = 2 if width >= 240 else 1
    rows = 10 * scale + 4  # even: video encoders want even frame sizes
    strip = np.full((rows, width, 3), 0.15, np.float32)
    items = [("-", (0.0, 0.0, 0.0))] + [
        (f"{b * fps / window:.0f}" if fps else f"{b}", tuple(c)) for b, c in zip(ac, cols, strict=True)]
    slot = max(1, width // len(items))
    for i, (label, col) in enumerate(items):
        x0 = i * slot
        sw = max(1, min(slot - 2, 6 * scale))
        strip[2 : 2 + 5 * scale + 2, x0 + 1 : x0 + 1 + sw] = col
        _draw_text(strip, x0 + sw + 2 * scale, 3, label[: max(0, (slot - sw - 2 * scale) // (4 * scale))], scale)
    return strip


def mosaic(power: np.ndarray, *, cols: int = 3, scale="shared", log: bool = False, decades: float = 6.0,
           count: int = 9) -> np.ndarray:
    """The paper's tiled display: the first ``count`` bands of ``power``
    (K, H, W[, C]) in a grid ``cols`` wide, lowest band top left, as float32
    in [0, 1].

    ``scale``: ``"shared"`` (every band over the largest power shown),
    ``"band"`` (each band over its own largest) or a number (a fixed
    reference power, so the display does not flicker). ``log``: ``1 +
    log10(P / ref) / decades`` clipped to [0, 1], else ``P / ref``."""
    p = np.asarray(power, np.float64)[:count]
    K = p.shape[0]
    rows = -(-K // cols)
    if isinstance(scale, str):
        if scale == "shared":
            ref = np.full(K, p.max() if p.size else 1.0)
        elif scale == "band":
            ref = p.reshape(K, -1).max(axis=1)
        else:
            raise UserError(f"mosaic scale must be shared, band or a number, got {scale!r}")
    else:
        ref = np.full(K, float(scale))
    ref = np.where(ref > 0, ref, 1.0).reshape((K,) + (1,) * (p.ndim - 1))
    with np.errstate(divide="ignore"):
        v = 1 + np.log10(p / ref) / decades if log else p / ref
    v = np.clip(np.nan_to_num(v, nan=0.0, neginf=0.0), 0, 1)
    H, Wd = p.shape[1:3]
    grid = np.zeros((rows * H, cols * Wd) + p.shape[3:], np.float32)
    for k in range(K):
        r, c = divmod(k, cols)
        grid[r * H : (r + 1) * H, c * Wd : (c + 1) * Wd] = v[k]
    return grid


# -- editing in Fourier space -----------------------------------------------------------


def _complex(text: str) -> complex:
    t = text.strip().lower().replace(" ", "")
    m = re.fullmatch(r"([^@]+)@([-+0-9.e]+)(deg|rad)?", t)
    try:
        if m:
            mag, ang = float(m[1]), float(m[2])
            return complex(mag * math.cos(ang if m[3] == "rad" else math.radians(ang)),
                           mag * math.sin(ang if m[3] == "rad" else math.radians(ang)))
        return complex(t.replace("i", "j"))
    except ValueError:
        raise UserError(f"gain {text!r} is not a number (2.5, 1+0.5j, or 2@90 for magnitude@degrees)") from None


def parse_gains(specs: Iterable[str] | dict, window: int) -> dict[int, complex]:
    """``["0=0", "1-3=2.5", "8=0.5", "2=1@90"]`` -> {band: complex gain};
    later entries override earlier ones; bands not named keep gain 1."""
    if isinstance(specs, dict):
        items = [(parse_bands([int(k)], window), complex(v)) for k, v in specs.items()]
    else:
        items = []
        for s in specs:
            lhs, sep, rhs = str(s).partition("=")
            if not sep:
                raise UserError(f"gain {s!r} is not BANDS=GAIN (e.g. 0=0, 1-3=2.5)")
            items.append((parse_bands(lhs, window), _complex(rhs)))
    gains: dict[int, complex] = {}
    for bands, g in items:
        if not (math.isfinite(g.real) and math.isfinite(g.imag)):
            raise UserError(f"gain {g} is not finite")
        for b in bands:
            gains[b] = g
    return gains


class Editor:
    """Edits a stream in Fourier space: ``y = IDFT(G X)`` with per-band
    complex gains ``G`` on the window's DFT ``X`` (gain ``g`` on band ``k``
    multiplies bins ``k`` and, conjugated, ``W - k``, so the output is real;
    only the real part of the gain counts on bands 0 and W/2).

    By linearity ``y = x + IDFT((G - 1) X)``: only the bands whose gain is
    not 1 are transformed, and with every gain 1 the output *is* the input.
    When fewer bands pass (gain not 0) than change (a band-pass), ``y =
    IDFT(G X)`` is synthesised from those instead (:attr:`direct`);
    :attr:`bands` are the bands to transform either way.

    The gains act on the plain (rect) DFT of the window, so that a constant
    lives in band 0 alone and ``{0: 0}`` removes it exactly whatever the
    taper; the taper weighs the overlap-add. ``at="output"``: one frame per
    window, the edited window's centre sample ``m = W // 2``. ``at="input"``:
    every input frame, the taper-weighted average of the edited windows that
    hold it, ``y[n] = x[n] + sum_o w[m] c_o[m] / sum_o w[m]`` (``m = n -
    first_frame(o)``, ``c_o = IDFT((G - 1) X_o)``), which needs ``hop <= W``;
    the stream is extended by copies of its first and last frames so that
    every frame gets the full weight (:func:`input_rate_padding`). A frame
    with no weight at all would pass through unedited (counted in
    :attr:`unedited`).

    ``offset`` (the black level) is subtracted before and added after, so
    gains act on light above black.
    """

    def __init__(self, gains: dict[int, complex], window: int, taper: str = "rect", at: str = "output",
                 offset: float = 0.0, absolute: bool = False, span: int | None = None):
        self.window = window
        self.taper = taper
        self.at = at
        self.offset = float(offset)
        self.absolute = absolute
        self.w = taper_weights(taper, window)
        self._wmax = float(np.max(self.w))
        full = {b: complex(gains.get(b, 1.0)) for b in range(window // 2 + 1)}
        changed = sorted(b for b, g in full.items() if g != 1)
        passed = sorted(b for b, g in full.items() if g != 0)
        #: synthesise ``y`` from the bands that pass (a band-pass) when they are fewer than the changed ones
        #: (``y = x + correction``); with every gain 1 nothing is transformed at all
        self.direct = bool(changed) and len(passed) < len(changed)
        bands = passed if self.direct else changed
        self.bands = bands
        self.g1 = np.array([full[b] if self.direct else full[b] - 1 for b in bands], complex)
        self.mult = np.array([1.0 if b == 0 or 2 * b == window else 2.0 for b in bands])
        if bands:
            k = np.asarray(bands)[None, :]
            m = np.arange(window)[:, None]
            A = self.mult[None, :] * (_cos_exact(k * m, window) + 1j * _sin_exact(k * m, window)) / window  # w^(km)
            real = (k[0] == 0) | (2 * k[0] == window)  # only the real part of the gain on real bins
            self.g1 = np.where(real, self.g1.real, self.g1)
            self.A = A  # (W, Ke): the correction at m is Re(sum_k A[m, k] (g_k - 1) X_k)
        else:
            self.A = np.zeros((window, 0), complex)
        self._As = np.ascontiguousarray(np.concatenate([self.A.real, -self.A.imag], axis=1))  # (W, 2 Ke)
        #: frames in flight in the overlap-add (a ring of accumulators, allocated on the first window)
        self.span = int(span) if span else 2 * window
        if self.span < window:
            raise ValueError("the overlap-add ring must hold at least one window")
        self._num = None
        self._den = np.zeros(self.span)
        self._scratch: dict[str, np.ndarray] = {}
        self.unedited = 0

    def _buf(self, name: str, shape) -> np.ndarray:
        """A reused scratch array (fresh memory is slow to touch on some machines)."""
        b = self._scratch.get(name)
        if b is None or b.shape != tuple(shape):
            b = self._scratch[name] = np.empty(shape)
        return b

    def correction(self, coeffs: np.ndarray, positions) -> np.ndarray:
        """``Re(sum_k A[m, k] (g_k - 1) X_k)`` at window positions ``m`` for
        one window's rect coefficients (Ke, *shape) -> (len(positions), *shape)
        float64 (a reused buffer: valid until the next call); in the
        :attr:`direct` form ``Re(sum_k A[m, k] g_k X_k)``, the edited window
        itself (above the black level)."""
        positions = list(positions)
        rest = coeffs.shape[1:]
        if not self.bands:
            return np.zeros((len(positions),) + rest)
        Ke = len(self.bands)
        X = coeffs.reshape(Ke, -1)
        npix = X.shape[1]
        stacked = self._buf("stacked", (2 * Ke, npix))  # [Re; Im] of (g - 1) X: one real product (BLAS)
        g = self.g1[:, None]
        np.multiply(X.real, g.real, out=stacked[:Ke])
        stacked[:Ke] -= X.imag * g.imag
        np.multiply(X.real, g.imag, out=stacked[Ke:])
        stacked[Ke:] += X.imag * g.real
        c = self._buf(f"c{len(positions)}", (len(positions), npix))
        A = self._As if len(positions) == self.window else np.ascontiguousarray(self._As[positions])
        from . import _kernels

        if A.size * npix >= PARALLEL_SAMPLES * 8:
            _kernels.synthesis(A, stacked, c)
        else:
            _kernels.synthesis_serial(A, stacked, c)
        return c.reshape((len(positions),) + rest)

    def finish(self, y: np.ndarray) -> np.ndarray:
        if self.absolute:
            return (self.offset + np.abs(y - self.offset)).astype(np.float32)
        return y.astype(np.float32)

    def at_output(self, x_centre: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
        """The edited centre sample of one window: ``x`` at position W//2 and
        the window's coefficients of :attr:`bands`."""
        c = self.correction(coeffs, [self.window // 2])[0]
        base = self.offset if self.direct else x_centre.astype(np.float64)
        return self.finish(base + c)

    def add_window(self, first: int, coeffs: np.ndarray) -> None:
        """Overlap-add one window's correction (input-rate mode); frames
        ``first .. first + W - 1`` must be within ``span`` of the oldest frame
        not yet popped."""
        rows = (first + np.arange(self.window)) % self.span
        self._den[rows] += self.w
        if not self.bands:
            return
        c = self.correction(coeffs, range(self.window))
        if self._num is None:
            self._num = np.zeros((self.span,) + coeffs.shape[1:])
        c *= self.w.reshape((-1,) + (1,) * (c.ndim - 1))
        self._num[rows] += c

    def discard(self, n: int) -> None:
        """Forget frame ``n`` (a copy padding the stream's ends)."""
        r = n % self.span
        self._den[r] = 0.0
        if self._num is not None:
            self._num[r] = 0.0

    def pop(self, n: int, x: np.ndarray) -> np.ndarray:
        """The finished frame ``n`` (input-rate mode), given its input ``x``."""
        r = n % self.span
        den = self._den[r]
        self._den[r] = 0.0
        if den <= 1e-9 * self._wmax:
            self.unedited += 1
            if self._num is not None:
                self._num[r] = 0.0
            return self.finish(x.astype(np.float64))
        base = self.offset if self.direct else x.astype(np.float64)
        if self._num is None:
            return self.finish(np.broadcast_to(base, x.shape).astype(np.float64))
        y = base + self._num[r] / den
        self._num[r] = 0.0
        return self.finish(y)


def input_rate_padding(n_frames: int, window: int, hop: int) -> tuple[int, int, list[int]]:
    """The overlap-add schedule of an ``n_frames`` stream: ``(P, Q, ends)``.

    The stream is extended by ``P = W - hop`` copies of its first frame
    before it and ``Q`` copies of its last frame after it, so that every real
    frame is covered by windows of full taper weight (as a frame in the
    middle of the stream is); ``ends`` are the windows' last frames in the
    extended stream, ``W - 1 + o * hop``, up to the last window that still
    covers a real frame."""
    P = window - hop
    last = P + n_frames - 1
    o_max = last // hop
    Q = o_max * hop + window - 1 - last
    return P, Q, [window - 1 + o * hop for o in range(o_max + 1)]


def edit(frames: np.ndarray, gains, window: int = 32, hop: float | None = None, taper: str = "rect",
         at: str = "output", *, offset: float = 0.0, absolute: bool = False, static_threshold: float = 0.0
         ) -> tuple[np.ndarray, np.ndarray]:
    """Edit a clip in memory: ``gains`` ({band: gain} or ``["0=0", ...]``).

    Returns ``(frames_out float32, index)``: at the output rate one frame per
    window (its centre, input frame ``index``); at the input rate every
    input frame, from windows every ``hop`` (<= W, default W // 4) frames over
    the stream extended by copies of its first and last frames
    (:func:`input_rate_padding`). See :class:`Editor`."""
    frames = np.ascontiguousarray(frames)
    T = frames.shape[0]
    g = parse_gains(gains, window)
    if at not in ("output", "input"):
        raise UserError("at must be 'output' or 'input'")
    hop = hop if hop is not None else (max(1, window // 4) if at == "input" else 1)
    ed = Editor(g, window, taper, at, offset, absolute)
    if at == "output":
        ends = output_ends(T, window, hop)
        coeffs = _edit_coefficients(frames, ends, ed, window, taper, offset, static_threshold)
        idx = np.asarray([e - window + 1 + window // 2 for e in ends], np.int64)
        out = np.stack([ed.at_output(frames[i], coeffs[o]) for o, i in enumerate(idx)]) if len(idx) else \
            np.empty((0,) + frames.shape[1:], np.float32)
        return out, idx
    if int(hop) != hop or not 1 <= hop <= window:
        raise UserError(f"overlap-add needs a whole hop in 1..window, got {hop}")
    hop = int(hop)
    if T == 0:
        return np.empty(frames.shape, np.float32), np.arange(0)
    P, Q, ends = input_rate_padding(T, window, hop)
    ext = np.concatenate([np.repeat(frames[:1], P, axis=0), frames, np.repeat(frames[-1:], Q, axis=0)])
    coeffs = _edit_coefficients(ext, ends, ed, window, taper, offset, static_threshold)
    out = np.empty(frames.shape, np.float32)
    done = 0  # frames (of the extended stream) finished: no later window holds them
    for o, e in enumerate(ends):
        ed.add_window(e - window + 1, coeffs[o])
        nxt = ends[o + 1] - window + 1 if o + 1 < len(ends) else len(ext)
        for t in range(done, nxt):
            if P <= t < P + T:
                out[t - P] = ed.pop(t, frames[t - P])
            else:
                ed.discard(t)
        done = max(done, nxt)
    return out, np.arange(T)


def _edit_coefficients(frames, ends, ed, window, taper, offset, static_threshold):
    """The rect coefficients of the edited bands (the taper weighs the overlap-add only)."""
    if ed.bands:
        return stft(frames, window, 1, ed.bands, "rect", offset=offset, static_threshold=static_threshold,
                    ends=ends).coefficients
    return np.zeros((len(ends), 0) + frames.shape[1:], np.complex64)
