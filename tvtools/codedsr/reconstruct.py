"""N camera streams -> the N x rate stream (002 Sec. 3).

Coded and point sampling are frame independent (FIS): the camera frames of
one frame time (a *block*) hold ``u = C s + n`` for that frame time's N
sub-frames only, so each block is solved on its own, ``s = C^-1 u`` (the ML
estimate of 002 Eq. 6 for a square C), as soon as its N frames have
arrived: memory is one block, whatever the stream length. Its error has
covariance ``sigma^2 (C^T C)^-1``, so the output MSE is ``sigma^2 F``.

Box sampling (N staggered full-frame-time exposures) is not: camera frame m
(slot units from the first frame) integrates slots m .. m + N - 1 of a
sequence that never splits into blocks. For comparison it is reconstructed
by regularised least squares over a sliding window of K frame times (K N
measurements, K N + N - 1 unknowns),

    s = argmin ||A s - u||^2 + lambda ||D s||^2       (D: first differences in time)

keeping the window's central block; the window slides one block at a time.
With lambda = 0 the system is rank deficient (N - 1 periodic patterns are
invisible to box cameras) and the minimum-norm solution is used; the
condition number of A^T A + lambda D^T D is reported, with a warning above
1e6. The noise MSE factor of the kept block, trace(R R^T)/N, is reported too
(it grows with K at lambda = 0: 002 Fig. 3, right).

Units: camera frames are turned into the paper's u with their stream's
photometry (``metadata["codedsr"]["u_scale"]`` or ``metadata["photometry"]
["reference_exposure"]`` / slot, see :mod:`tvtools.codedsr.simulate`), the
header's black and white levels and each frame's gain, so the output is in
units of white of the sub-frames s. Timing: each block's start and slot
come from the frames' exposure windows and codes (trigger gaps between
frame times are seen and kept), or from ``frame_time`` and ``trigger_gap``
when the timestamps mean nothing (frame k of every camera = block k).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tvtools.frames.errors import UserError
from tvtools.frames.model import Frame, FrameMeta, StreamHeader

from .matrices import check_codes, codes_to_matrix, db, noise_factor

#: condition number of the box system above which a warning is given
ILL_POSED_COND = 1e6


# -- the per-pixel mixing, kernel and reference ------------------------------------

def mix_numpy(u: np.ndarray, m: np.ndarray, offset: np.ndarray | None = None) -> np.ndarray:
    """Reference of :func:`mix`: ``out[j] = sum_i m[j, i] u[i] + offset[j]``
    with ``np.einsum`` (float64), returned as float32."""
    out = np.einsum("ji,ip->jp", np.asarray(m, np.float64), np.asarray(u, np.float64))
    if offset is not None:
        out += np.asarray(offset, np.float64)[:, None]
    return out.astype(np.float32)


def mix(u, m: np.ndarray, offset: np.ndarray | None = None, out: np.ndarray | None = None) -> np.ndarray:
    """``out[j, p] = sum_i m[j, i] u[i][p] + offset[j]``: u an (N, P) array
    or a sequence of N 1-D arrays of P pixels (frames flattened; any sample
    type, read as is), m (J, N), out (J, P) float32. Numba, parallel over
    pixel chunks, float64 accumulation."""
    from ._kernels import mix as kernel

    if isinstance(u, np.ndarray):
        frames = np.ascontiguousarray(u)
        p = frames.shape[1]
    else:
        rows = [np.ascontiguousarray(r).reshape(-1) for r in u]
        if len({r.dtype for r in rows}) > 1:
            rows = [r.astype(np.float32) for r in rows]
        frames = tuple(rows)
        p = rows[0].shape[0]
        if any(r.shape[0] != p for r in rows):
            raise UserError("frames of different sizes cannot be mixed")
    m = np.ascontiguousarray(m, dtype=np.float64)
    off = np.zeros(m.shape[0]) if offset is None else np.ascontiguousarray(offset, dtype=np.float64)
    if out is None:
        out = np.empty((m.shape[0], p), dtype=np.float32)
    kernel(frames, m, off, out)
    return out


# -- what each camera is ---------------------------------------------------------------

@dataclass
class CameraUnits:
    """How camera i's samples become the paper's u: ``u = (sample - black)
    * u_scale / ((white - black) * gain)``."""

    black: float
    white: float
    u_scale: float

    def factor(self, gain: float) -> float:
        return self.u_scale / ((self.white - self.black) * gain)


def units_from_header(h: StreamHeader, slot: float | None, fallback_scale: float,
                      reference_exposure: float | None = None) -> CameraUnits:
    """u_scale from (in this order) ``reference_exposure`` / slot, the
    stream's ``metadata["codedsr"]["u_scale"]``, its ``metadata["photometry"]
    ["reference_exposure"]`` / slot, else ``fallback_scale`` (the most ones
    of any code: the sim/replay drivers' default reference exposure)."""
    md = h.metadata or {}
    scale = None
    if reference_exposure is not None:
        if not slot:
            raise UserError("--reference-exposure needs the slot length (timestamps or --frame-time)")
        scale = reference_exposure / slot
    elif isinstance(md.get("codedsr"), dict) and md["codedsr"].get("u_scale"):
        scale = float(md["codedsr"]["u_scale"])
    elif isinstance(md.get("photometry"), dict) and md["photometry"].get("reference_exposure") and slot:
        scale = float(md["photometry"]["reference_exposure"]) / slot
    if scale is None:
        scale = fallback_scale
    if not (scale > 0 and math.isfinite(scale)):
        raise UserError(f"the photometric scale {scale!r} is not a positive number")
    return CameraUnits(black=h.black_level, white=h.white_level, u_scale=scale)


# -- per-camera preprocessing (colour, alignment, crop) -------------------------------

@dataclass
class Preprocess:
    """Per-camera 3 x 3 colour transforms (``rgb_ref = M @ rgb_cam``, linear
    units), homographies (camera pixel coordinates -> reference pixel
    coordinates, x = column, y = row, pixel centres at integers) and a crop
    ``(x, y, w, h)`` of the reference view, applied in that order."""

    color: list[np.ndarray] | None = None
    homographies: list[np.ndarray] | None = None
    crop: tuple[int, int, int, int] | None = None
    _maps: list | None = field(default=None, repr=False)
    valid: np.ndarray | None = field(default=None, repr=False)

    @property
    def identity(self) -> bool:
        return self.color is None and self.homographies is None

    def check(self, n: int) -> None:
        """One transform per camera (before any frame is processed)."""
        for name, mats in (("colour file", self.color), ("alignment file", self.homographies)):
            if mats is not None and len(mats) != n:
                what = "transforms" if name == "colour file" else "homographies"
                raise UserError(f"the {name} has {len(mats)} {what} for {n} cameras")

    def prepare(self, shape: tuple[int, ...], n: int) -> tuple[int, ...]:
        """Precompute the warp maps for frames of ``shape``; returns the
        output frame shape."""
        from .align import homography_maps

        h, w = shape[:2]
        if self.color is not None:
            if len(shape) != 3 or shape[2] != 3:
                raise UserError("a colour transform needs RGB frames (demosaic Bayer input with tv-convert "
                                "--demosaic)")
            if len(self.color) != n:
                raise UserError(f"the colour file has {len(self.color)} transforms for {n} cameras")
        if self.homographies is not None:
            if len(self.homographies) != n:
                raise UserError(f"the alignment file has {len(self.homographies)} homographies for {n} cameras")
            self._maps = [homography_maps(hm, (h, w)) for hm in self.homographies]
            valid = np.ones((h, w), dtype=bool)
            for xs, ys in self._maps:
                valid &= (xs >= 0) & (ys >= 0) & (xs <= w - 1) & (ys <= h - 1)
            self.valid = valid
        out = shape
        if self.crop is not None:
            x, y, cw, ch = self.crop
            if x < 0 or y < 0 or x + cw > w or y + ch > h:
                raise UserError(f"--crop {cw}x{ch}+{x}+{y} lies outside the {w}x{h} frame")
            out = (ch, cw) + tuple(shape[2:])
        return out

    def apply(self, cam: int, u: np.ndarray) -> np.ndarray:
        """One camera's frame in u units (H, W[, 3]) float32 -> preprocessed."""
        from ._kernels import warp_bilinear

        if self.color is not None:
            u = np.ascontiguousarray(u @ np.asarray(self.color[cam], dtype=np.float32).T)
        if self._maps is not None:
            xs, ys = self._maps[cam]
            src = u if u.ndim == 3 else u[..., None]
            out = np.empty(xs.shape + (src.shape[2],), dtype=np.float32)
            warp_bilinear(np.ascontiguousarray(src, dtype=np.float32), xs, ys, np.float32(0.0), out)
            u = out if u.ndim == 3 else out[..., 0]
        if self.crop is not None:
            x, y, cw, ch = self.crop
            u = u[y:y + ch, x:x + cw]
        return u


# -- timing of the incoming frames ----------------------------------------------------

def code_span(code: str) -> tuple[int, int]:
    """First and last open slot of a code."""
    first = code.index("1")
    return first, code.rindex("1")


@dataclass
class _Block:
    t0: float
    slot: float
    frames: dict[int, Frame] = field(default_factory=dict)


class BlockAssembler:
    """Groups coded camera frames into blocks (one frame per camera and
    frame time). ``timing="stamps"``: a frame of code w with window [a, b]
    belongs to the block starting at ``a - first(w) * slot`` with ``slot =
    (b - a) / (last(w) - first(w) + 1)``; ``timing="index"``: camera i's
    k-th frame belongs to block k, starting at ``k (frame_time + gap)``.
    Completed blocks come out in time order; a block overtaken by a later
    complete one (a dropped frame) is skipped with a warning."""

    def __init__(self, codes: list[str], timing: str = "stamps", frame_time: float | None = None,
                 trigger_gap: float = 0.0, warn=None):
        self.codes = codes
        self.n = len(codes)
        self.spans = [code_span(c) for c in codes]
        self.timing = timing
        self.frame_time, self.gap = frame_time, trigger_gap
        self.pending: list[_Block] = []
        self.count = [0] * self.n
        self.seen = [False] * self.n
        self.warn = warn or (lambda msg: None)
        self.dropped = 0
        self.blocks_done = 0

    def add(self, cam: int, frame: Frame) -> list[_Block]:
        if not 0 <= cam < self.n:
            raise UserError(f"frame {frame.meta.index} comes from camera {cam}, but there are {self.n} codes "
                            f"(cameras 0..{self.n - 1})")
        tag = frame.meta.tags.get("code") if frame.meta.tags else None
        if tag is not None and tag != self.codes[cam]:
            raise UserError(f"frame {frame.meta.index} of camera {cam} was taken with code {tag}, "
                            f"but the codes give camera {cam} {self.codes[cam]}")
        self.seen[cam] = True
        if self.timing == "index":
            k = self.count[cam]
            slot = self.frame_time / self.n
            t0 = k * (self.frame_time + self.gap)
        else:
            f, last = self.spans[cam]
            slot = (frame.meta.t_end - frame.meta.t_start) / (last - f + 1)
            if not slot > 0:
                raise UserError(f"frame {frame.meta.index} of camera {cam} has no exposure window "
                                f"([{frame.meta.t_start}, {frame.meta.t_end}]): give --frame-time for "
                                "streams without timestamps")
            t0 = frame.meta.t_start - f * slot
        self.count[cam] += 1
        tol = 1e-3 * slot
        blk = next((b for b in self.pending if abs(b.t0 - t0) <= tol), None)
        if blk is None:
            blk = _Block(t0, slot)
            self.pending.append(blk)
            self.pending.sort(key=lambda b: b.t0)
        elif abs(blk.slot - slot) > 1e-6 * slot:
            raise UserError(f"camera {cam}'s frame {frame.meta.index} has {slot * 1e3:.6g} ms slots, the other "
                            f"cameras' frames of that frame time {blk.slot * 1e3:.6g} ms")
        if cam in blk.frames:
            raise UserError(f"camera {cam} has two frames in the frame time starting at {t0:.9g} s")
        blk.frames[cam] = frame
        out = []
        if len(blk.frames) == self.n:
            i = self.pending.index(blk)
            for old in self.pending[:i]:
                missing = sorted(set(range(self.n)) - set(old.frames))
                self.warn(f"frame time at {old.t0:.6f} s lacks camera(s) {', '.join(map(str, missing))}: skipped")
                self.dropped += 1
            self.pending = self.pending[i + 1:]
            out.append(blk)
            self.blocks_done += 1
        if len(self.pending) > 8:
            never = [c for c in range(self.n) if not self.seen[c]]
            if never:
                raise UserError(f"no frame from camera(s) {', '.join(map(str, never))} in 8 frame times: "
                                f"the input holds fewer than the {self.n} cameras the codes describe")
            old = self.pending.pop(0)
            missing = sorted(set(range(self.n)) - set(old.frames))
            self.warn(f"frame time at {old.t0:.6f} s lacks camera(s) {', '.join(map(str, missing))}: skipped")
            self.dropped += 1
        return out

    def finish(self) -> None:
        for old in self.pending:
            if len(old.frames) < self.n:
                self.dropped += 1
        if self.pending:
            self.warn(f"the input ended inside {len(self.pending)} incomplete frame time(s): not reconstructed")
        self.pending = []


# -- coded reconstruction --------------------------------------------------------------

class CodedSolver:
    """s = C^-1 u per block, with units, colour, alignment and crop.

    ``units[i]``: camera i's :class:`CameraUnits`; ``pre``: a
    :class:`Preprocess` (or None)."""

    def __init__(self, codes: list[str], units: list[CameraUnits], pre: Preprocess | None = None):
        self.codes = list(codes)
        self.c = check_codes(codes)
        self.n = len(codes)
        self.cinv = np.linalg.inv(self.c)
        self.F = noise_factor(self.c)
        self.units = units
        self.pre = pre if pre is not None and not (pre.identity and pre.crop is None) else None
        self.shape: tuple[int, ...] | None = None
        self.out_shape: tuple[int, ...] | None = None
        self._u: np.ndarray | None = None
        self._out: np.ndarray | None = None

    def _setup(self, shape):
        self.shape = tuple(shape)
        self.out_shape = self.pre.prepare(self.shape, self.n) if self.pre is not None else self.shape
        if self.pre is not None:
            self._u = np.empty((self.n, int(np.prod(self.out_shape))), dtype=np.float32)

    def solve(self, datas: list[np.ndarray], gains: list[float]) -> np.ndarray:
        """N camera frames (camera order) -> (N, *out_shape) float32: the N
        sub-frames in units of white, first slot first."""
        if self.shape is None:
            self._setup(datas[0].shape)
        for i, d in enumerate(datas):
            if d.shape != self.shape:
                raise UserError(f"camera {i}'s frames are {d.shape}, camera 0's {self.shape}")
        a = np.array([self.units[i].factor(gains[i]) for i in range(self.n)])
        black = np.array([u.black for u in self.units])
        if self.pre is None:  # units folded into the matrix: the frames are read once, as they are
            m = self.cinv * a[None, :]
            out = mix(datas, m, -(m @ black))
        else:
            for i, d in enumerate(datas):
                u = (d.astype(np.float32) - np.float32(black[i])) * np.float32(a[i])
                self._u[i] = self.pre.apply(i, u).reshape(-1)
            out = mix(self._u, self.cinv)
        return out.reshape((self.n,) + tuple(self.out_shape))


# -- box reconstruction (sliding-window regularised least squares) ---------------------

def box_window_system(n: int, k: int, lam: float) -> dict[str, Any]:
    """The sliding-window box system: K N measurements (row r integrates
    unknowns r .. r + N - 1), L = K N + N - 1 unknowns. Returns the solve
    matrix R (L x K N: s = R u), the condition number of A^T A + lambda D^T
    D (inf at lambda = 0, where R is the pseudo-inverse) and the rank."""
    rows, cols = n * k, n * k + n - 1
    a = np.zeros((rows, cols))
    for r in range(rows):
        a[r, r:r + n] = 1.0
    d = np.diff(np.eye(cols), axis=0)
    normal = a.T @ a + lam * (d.T @ d)
    if lam > 0:
        r_mat = np.linalg.solve(normal, a.T)
        cond = float(np.linalg.cond(normal))
    else:
        r_mat = np.linalg.pinv(a)
        cond = math.inf
    return {"A": a, "R": r_mat, "cond": cond, "rank": int(np.linalg.matrix_rank(normal)), "unknowns": cols}


class BoxSolver:
    """Streaming sliding-window reconstruction of box sampling (see the
    module docstring). Feed camera frames in slot order with ``add(m, u)``
    (m: the slot where the frame's exposure starts, from 0; u its values in
    the paper's units, float32), collect ``(block, (N, ...) array)`` pairs;
    ``finish()`` flushes the end with windows clamped to the data."""

    def __init__(self, n: int, window: int = 8, lam: float = 0.05, warn=None, log=None):
        if window < 1:
            raise UserError("--window must be at least 1 frame time")
        if not (lam >= 0 and math.isfinite(lam)):
            raise UserError("--lambda must be a non-negative number")
        self.n, self.k, self.lam = n, int(window), float(lam)
        self.warn = warn or (lambda msg: None)
        self.log = log or (lambda msg: None)
        self.cap = self.k * n + n
        self.ring: np.ndarray | None = None
        self.have: dict[int, bool] = {}
        self.m_last = -1
        self.next_block = 0
        self._systems: dict[int, dict] = {}
        self.F_interior: float | None = None
        self.cond: float | None = None

    def system(self, k: int) -> dict:
        if k not in self._systems:
            s = box_window_system(self.n, k, self.lam)
            self._systems[k] = s
            if k == self.k or self.cond is None:
                self.cond = s["cond"]
                o = (k * self.n - 1) // 2  # the kept block's first unknown in an interior window
                rr = s["R"][o:o + self.n]
                self.F_interior = float(np.sum(rr * rr)) / self.n
                self._report = (k, s)
        return self._systems[k]

    def report(self) -> None:
        """Log the window's conditioning and noise factor, warn when it is
        ill-posed (once; called with the first output block)."""
        if getattr(self, "_reported", False) or not hasattr(self, "_report"):
            return
        self._reported = True
        k, s = self._report
        self.log(f"box: window {k} frame times ({k * self.n} frames, {s['unknowns']} unknowns), lambda "
                 f"{self.lam:g}: condition number {s['cond']:.3g}, noise factor {self.F_interior:.4g} "
                 f"({db(self.F_interior):+.2f} dB)")
        if self.lam == 0:
            self.warn(f"box sampling is ill-posed: rank {s['rank']} of {s['unknowns']} unknowns "
                      "(lambda = 0: minimum-norm solution; raise --lambda)")
        elif s["cond"] > ILL_POSED_COND:
            self.warn(f"box system is ill-posed: condition number {s['cond']:.3g} > {ILL_POSED_COND:g}; "
                      "noise is amplified (raise --lambda or shorten --window)")

    def _m0(self, b: int, k: int) -> int:
        return max(0, b * self.n - (k * self.n - 1) // 2)

    def add(self, m: int, u: np.ndarray) -> list[tuple[int, np.ndarray]]:
        if self.ring is None:
            self.ring = np.zeros((self.cap, u.size), dtype=np.float32)
            self.shape = u.shape
            self.system(self.k)
        if m != self.m_last + 1:
            raise UserError(f"box reconstruction needs every camera frame in order: frame at slot {m} follows slot "
                            f"{self.m_last} (a dropped frame, or interleaved files out of step)")
        self.ring[m % self.cap] = u.reshape(-1)
        self.m_last = m
        out = []
        while True:
            b = self.next_block
            m0 = self._m0(b, self.k)
            if m0 + self.k * self.n - 1 > self.m_last:
                break
            out.append((b, self._solve(b, m0, self.k)))
            self.next_block += 1
        return out

    def _solve(self, b: int, m0: int, k: int) -> np.ndarray:
        self.report()
        s = self.system(k)
        o = b * self.n - m0
        rows = s["R"][o:o + self.n]  # (N, K N)
        m_eff = np.zeros((self.n, self.cap))
        for r in range(k * self.n):
            m_eff[:, (m0 + r) % self.cap] += rows[:, r]
        out = mix(self.ring, m_eff)
        return out.reshape((self.n,) + tuple(self.shape))

    def finish(self) -> list[tuple[int, np.ndarray]]:
        """The blocks left at the end of the stream: block b is covered while
        b N <= the last frame's slot; windows end at the last frame."""
        out = []
        total = self.m_last + 1
        if total <= 0:
            return out
        k = min(self.k, total // self.n)
        if k < 1:
            raise UserError(f"box reconstruction needs at least {self.n} camera frames, got {total}")
        if k < self.k:
            self.warn(f"only {total} camera frames: the box window shrinks to {k} frame times")
        while self.next_block * self.n <= self.m_last:
            b = self.next_block
            m0 = min(self._m0(b, k), total - k * self.n)
            out.append((b, self._solve(b, m0, k)))
            self.next_block += 1
        return out


# -- the streaming driver ----------------------------------------------------------------

@dataclass
class ReconstructOptions:
    """Everything ``reconstruct`` needs besides its inputs."""

    program: str = "auto"  # auto | coded | point | box
    codes: list[str] | None = None
    cameras: int | None = None
    frame_time: float | None = None
    trigger_gap: float = 0.0
    reference_exposure: float | None = None
    window: int = 8
    lam: float = 0.05
    pre: Preprocess | None = None


def detect_program(header: StreamHeader, first: Frame | None, o: ReconstructOptions) -> tuple[str, list[str] | None, int]:
    """(program, codes, N) from the options, the header's program metadata
    (written by the sim and replay drivers and tv-codedsr simulate), or the
    first frame's code tag."""
    md = header.metadata or {}
    prog_md = md.get("program") if isinstance(md.get("program"), dict) else {}
    name = o.program
    if name == "auto":
        if o.codes:
            name = "coded"
        elif prog_md.get("program") in ("coded", "point", "box"):
            name = prog_md["program"]
        elif first is not None and first.meta.tags.get("code"):
            name = "coded"
        elif first is not None and "phase" in (first.meta.tags or {}):
            name = "box"
        else:
            raise UserError("cannot tell how the cameras sampled: give --codes (coded), --program point|box "
                            "--cameras N")
    if name in ("coded", "point"):
        codes = o.codes
        if codes is None and name == "point" and o.cameras:
            codes = ["".join("1" if j == c else "0" for j in range(o.cameras)) for c in range(o.cameras)]
        if codes is None and isinstance(prog_md.get("codes"), list):
            codes = [str(c) for c in prog_md["codes"]]
        if codes is None and name == "point" and prog_md.get("cameras"):
            n = int(prog_md["cameras"])
            codes = ["".join("1" if j == c else "0" for j in range(n)) for c in range(n)]
        if codes is None:
            raise UserError("the input does not say its codes: give --codes CODES|FILE")
        md_codes = prog_md.get("codes") if isinstance(prog_md.get("codes"), list) else None
        if o.codes and md_codes and len(md_codes) != len(o.codes):
            raise UserError(f"the input was taken by {len(md_codes)} cameras ({','.join(map(str, md_codes))}); "
                            f"--codes gives {len(o.codes)}")
        check_codes(codes, n=o.cameras, where="codes")
        return "coded", list(codes), len(codes)
    if name == "box":
        n = o.cameras or prog_md.get("cameras")
        if not n:
            raise UserError("box reconstruction needs --cameras N")
        return "box", None, int(n)
    raise UserError(f"unknown program {name!r} (auto, coded, point, box)")


class _Inputs:
    """One interleaved reader (camera = frame's camera id) or N readers
    (camera = position), read round-robin: yields (camera, frame)."""

    def __init__(self, readers):
        self.readers = readers

    def __iter__(self) -> Iterator[tuple[int, Frame]]:
        if len(self.readers) == 1:
            for f in self.readers[0]:
                yield f.meta.camera_id, f
            return
        its = [iter(r) for r in self.readers]
        while True:
            for i, it in enumerate(its):
                f = next(it, None)
                if f is None:
                    return
                yield i, f


def reconstruct_stream(readers: list, o: ReconstructOptions, warn=None, log=None):
    """Open the reconstruction: ``(header, frames)`` with ``frames`` an
    iterator of output :class:`Frame` objects (float32, units of white of the
    sub-frames; exposure windows one slot each; tags ``block`` and ``slot``).
    ``readers``: one interleaved reader or one per camera."""
    warn = warn or (lambda msg: None)
    log = log or (lambda msg: None)
    h0 = readers[0].header
    for r in readers[1:]:
        if r.header.shape != h0.shape:
            raise UserError(f"{r.name}: frames of {r.header.width}x{r.header.height}x{r.header.channels}, "
                            f"the first input's are {h0.width}x{h0.height}x{h0.channels}")
    stream = iter(_Inputs(readers))
    first = next(stream, None)
    if first is None:  # like the other commands: a finished, empty stream and a warning, not an error
        warn("the input holds no frames: no output")
        return (h0.with_history("tv-codedsr reconstruct", {"program": o.program}, dtype="float32", black_level=0.0,
                                white_level=1.0), iter(()))
    program, codes, n = detect_program(h0, first[1], o)
    if len(readers) > 1 and len(readers) != n:
        raise UserError(f"{len(readers)} input files for {n} cameras")
    if o.pre is not None:
        o.pre.check(n)
    if o.pre is not None and o.pre.homographies is not None and h0.is_bayer:
        raise UserError("alignment warps need mono or RGB frames: demosaic Bayer input first "
                        "(tv-convert --demosaic)")
    timing = "index" if o.frame_time is not None else "stamps"
    if o.trigger_gap and timing != "index":
        raise UserError("--trigger-gap sets the timing with --frame-time; with timestamps the gaps are seen "
                        "in the frames' exposure windows")

    def first_slot(frame: Frame, span: tuple[int, int]) -> float | None:
        if timing == "index":
            return o.frame_time / n
        e = frame.meta.t_end - frame.meta.t_start
        return e / (span[1] - span[0] + 1) if e > 0 else None

    hdrs = readers if len(readers) > 1 else [readers[0]] * n
    if program == "coded":
        spans = [code_span(c) for c in codes]
        slot = first_slot(first[1], spans[min(first[0], n - 1)])
        cmat = codes_to_matrix(codes)
        fallback = float(cmat.sum(axis=1).max())
        units = [units_from_header(hdrs[i].header, slot, fallback, o.reference_exposure) for i in range(n)]
        solver = CodedSolver(codes, units, o.pre)
        out_header = _out_header(h0, n, slot, program, codes, solver.F, o, units)
        pred = out_header.metadata["codedsr"].get("predicted_mse")
        summary = (f"coded reconstruction of {n} cameras: F = {solver.F:.4g} ({db(solver.F):+.2f} dB)"
                   + (f", predicted output MSE sigma^2 F = {pred:.3g}" if pred is not None else ""))
        asm = BlockAssembler(codes, timing, o.frame_time, o.trigger_gap, warn)
        return out_header, _coded_frames(first, stream, asm, solver, n, log, summary)
    # box
    slot = (o.frame_time / n) if timing == "index" else (first[1].meta.t_end - first[1].meta.t_start) / n
    if not slot > 0:
        raise UserError("box frames need exposure windows (or --frame-time)")
    units = [units_from_header(hdrs[i].header, slot, float(n), o.reference_exposure) for i in range(n)]
    solver = BoxSolver(n, o.window, o.lam, warn, log)
    solver.system(o.window)
    out_header = _out_header(h0, n, slot, "box", None, solver.F_interior, o, units)
    out_header.metadata["codedsr"].update(window=o.window, lam=o.lam,
                                          cond=solver.cond if math.isfinite(solver.cond) else None,
                                          rank_deficient=not math.isfinite(solver.cond))
    return out_header, _box_frames(first, stream, solver, n, slot, timing, units, o)


def _out_header(h0, n, slot, program, codes, f, o, units) -> StreamHeader:
    md = h0.metadata or {}
    sim = md.get("codedsr") if isinstance(md.get("codedsr"), dict) else {}
    sigma = sim.get("sigma")
    cycle = None
    if o.frame_time is not None:
        cycle = o.frame_time + o.trigger_gap
    elif sim.get("frame_time"):
        cycle = float(sim["frame_time"]) + float(sim.get("trigger_gap") or 0.0)
    fps = (n / cycle) if cycle else (1.0 / slot if slot else None)
    params = {"program": program, "cameras": n}
    if codes:
        params["codes"] = codes
    if program == "box":
        params.update(window=o.window, lam=o.lam)
    h = h0.with_history("tv-codedsr reconstruct", params, dtype="float32", black_level=0.0, white_level=1.0,
                        fps=fps)
    if o.pre is not None and o.pre.crop is not None:
        x, y, w, hh = o.pre.crop
        h = h.replace(width=w, height=hh)
    h.metadata["codedsr"] = {
        "stage": "reconstruct", "program": program, "cameras": n, "codes": codes, "slot": slot,
        "F": f, "F_db": db(f) if f else None,  # box: of the window's kept (interior) block "u_scale": [u.u_scale for u in units],
        "sigma": sigma,
        # sigma^2 F: the Gaussian model (with Poisson noise too the MSE depends on the signal)
        "predicted_mse": (float(sigma) ** 2 * f) if (sigma and f and not sim.get("photons")) else None,
        "units": "white level of the high-speed sub-frames (the paper's s)",
    }
    h.metadata["photometry"] = {"model": "reconstructed sub-frames s in units of white", "reference_exposure": slot}
    return h


def _coded_frames(first, stream, asm: BlockAssembler, solver: CodedSolver, n: int, log,
                  summary: str) -> Iterator[Frame]:
    """Blocks as they complete; the summary line is logged with the first
    block (so an error in the input stays the only line on stderr)."""
    index = 0
    pending = [first]

    def frames_in():
        yield from pending
        yield from stream

    for cam, f in frames_in():
        for blk in asm.add(cam, f):
            datas = [blk.frames[i].data for i in range(n)]
            gains = [blk.frames[i].meta.gain for i in range(n)]
            s = solver.solve(datas, gains)
            if index == 0:
                log(summary)
            k = asm.blocks_done - 1
            for j in range(n):
                t0 = blk.t0 + j * blk.slot
                yield Frame(s[j], FrameMeta(index=index, t_start=t0, t_end=t0 + blk.slot, gain=1.0, camera_id=0,
                                            tags={"block": k, "slot": j}))
                index += 1
    asm.finish()
    if asm.dropped:
        log(f"{asm.dropped} incomplete frame time(s) skipped")


def _box_frames(first, stream, solver: BoxSolver, n, slot, timing, units, o) -> Iterator[Frame]:
    index = 0
    origin = None
    count = [0] * n
    prepared = False

    def frames_in():
        yield first
        yield from stream

    def emit(results):
        nonlocal index
        for b, s in results:
            for j in range(n):
                t0 = origin + (b * n + j) * slot
                yield Frame(s[j], FrameMeta(index=index, t_start=t0, t_end=t0 + slot, gain=1.0, camera_id=0,
                                            tags={"block": b, "slot": j}))
                index += 1

    for cam, f in frames_in():
        if not 0 <= cam < n:
            raise UserError(f"frame {f.meta.index} comes from camera {cam}, but box sampling has {n} cameras")
        if timing == "index":
            m = count[cam] * n + cam
            if origin is None:
                origin = 0.0
        else:
            if origin is None:
                if cam != 0:
                    raise UserError("box reconstruction: the first frame must be camera 0's")
                origin = f.meta.t_start
            pos = (f.meta.t_start - origin) / slot
            m = int(round(pos))
            if abs(pos - m) > 1e-3:
                raise UserError(f"camera {cam}'s frame {f.meta.index} starts {pos:.4f} slots after the first: box "
                                "cameras must be staggered by whole slots")
            e = f.meta.t_end - f.meta.t_start
            if abs(e - n * slot) > 1e-6 * n * slot:
                raise UserError(f"camera {cam}'s frame {f.meta.index} is exposed {e * 1e3:.6g} ms, not the "
                                f"{n * slot * 1e3:.6g} ms frame time of box sampling")
            if m % n != cam:
                raise UserError(f"camera {cam}'s frame {f.meta.index} starts at slot {m}, which is camera {m % n}'s "
                                "phase")
        count[cam] += 1
        u = (f.data.astype(np.float32) - np.float32(units[cam].black)) * np.float32(units[cam].factor(f.meta.gain))
        if o.pre is not None:
            if not prepared:
                o.pre.prepare(u.shape, n)
                prepared = True
            u = o.pre.apply(cam, u)
        yield from emit(solver.add(m, u))
    yield from emit(solver.finish())
