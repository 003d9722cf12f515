"""The streaming pre-filter: input frames in, filtered output frames out.

Output frame k samples the scene at tau_k = origin + (k + phase) T (T = 1 /
rate, seconds). Its value is

    out_k = sum_i w_ik x_i / sum_i w_ik,
    w_ik  = integral over frame i's open exposure of m((t - tau_k) / T) dt / T

so each input frame's weight is the kernel integrated over exactly the time
its shutter was open (from the frame metadata: ``t_start``/``t_end``, and a
coded shutter's ``slots`` tag), and short exposures, gaps, dropped frames and
irregular timing are all handled by the same formula. Normalising by the
covered kernel mass keeps a static scene's brightness; the fraction covered
is each output's ``coverage`` tag (1 for gap-free input).

Input values are taken as time averages of the scene over each frame's
exposure (what the ``sim`` and ``replay`` drivers produce, and what tvtools
assumes for video). Instantaneous samples (``t_start == t_end``) stand for
the time half-way to their neighbours.

An output is computed as soon as a frame starting after its support has
arrived, from the frames held in a ring buffer: memory is O(kernel support),
whatever the stream's length.
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tvtools.frames.errors import UserError
from tvtools.frames.model import DTYPES, Frame, FrameMeta, StreamHeader, dtype_max

from .kernels import Kernel, parse_kernel

EDGES = ("drop", "keep")
ACCUMULATE = ("float32", "float64")
LINEARIZE = ("auto", "yes", "no")
ENGINES = ("numba", "numpy")
_BAYER_COLOUR = {"R": 0, "G": 1, "B": 2}
_MAX_JOBS = 2  # asynchronous, one output at a time: outputs in flight before push waits for the oldest
_BATCH_RING_BYTES = 512 << 20  # batching outputs makes the ring hold more frames: not beyond this
MAX_BATCH = 8  # outputs per batch, at most (and the default; docs/PREFILTER.md, "Batches")


@dataclass
class _Entry:
    seq: int
    slot: int
    index: int
    t_start: float  # hull of the effective windows, seconds
    t_end: float
    wins: np.ndarray | None  # (k, 2) open windows, seconds (None: an instantaneous sample awaiting its right edge)
    gain: float
    t_sample: float = 0.0
    zero: bool = False
    left: float | None = None  # an instantaneous sample's left edge (None: unknown yet)


@dataclass(eq=False)
class _Job:
    """One output handed to the worker: its metadata and tap list; then its samples (or the sink's error)."""

    meta: FrameMeta
    slots: np.ndarray
    wts: np.ndarray
    dyn: np.ndarray
    seqs: np.ndarray
    seq: int = 0  # submission order
    threads: int = 0  # the submitting thread's Numba thread count
    done: bool = False  # set by the worker (under its lock) after data or error
    data: np.ndarray | None = None
    error: BaseException | None = None


class _Worker:
    """The asynchronous mode's worker thread: it takes the queued outputs in order, up to ``batch`` at a time,
    runs ``compute(group)`` on them (which sets each job's data, or its error) and marks them done.

    Not concurrent.futures, which needed a future and a work item per output and ran one worker pass per output
    even where an earlier batch had taken it: here a submission is a lock and a notify, and the worker wakes
    once per batch. (No speed-up could be measured from that alone: with the kernel stubbed out the reading
    thread spent 15-22 us of CPU per input frame either way, against 10-11 synchronous.) It also ends with its
    Prefilter: it holds it weakly, so one dropped without finish() or close() is collected and its finalizer
    stops the thread, where the executor's thread lived on, holding the ring."""

    def __init__(self, compute: weakref.WeakMethod, batch: int = 1):
        self._compute = compute  # weak: a Prefilter dropped unfinished is collected, and its finalizer stops us
        self.batch = batch
        self._cv = threading.Condition()
        self._waiting: deque[_Job] = deque()  # submitted, not yet taken
        self._stop = False
        self._thread: threading.Thread | None = None

    def submit(self, job: _Job) -> None:
        with self._cv:
            self._waiting.append(job)
            self._cv.notify()
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="tv-prefilter", daemon=True)
            self._thread.start()

    def wait(self, job: _Job) -> None:
        """Block until ``job`` is done."""
        if not job.done:
            with self._cv:
                while not job.done:
                    self._cv.wait()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._waiting and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                group = [self._waiting.popleft() for _ in range(min(self.batch, len(self._waiting)))]
            compute = self._compute()
            try:
                if compute is not None:
                    compute(group)
            except BaseException as e:  # re-raised in the caller's thread, at this output
                group[0].error = e
            del compute
            with self._cv:
                for j in group:
                    j.done = True
                self._cv.notify_all()

    def close(self) -> None:
        """Stop the thread after the group it is computing; outputs not yet taken are discarded (done, with
        no data)."""
        with self._cv:
            self._stop = True
            for j in self._waiting:
                j.done = True
            self._waiting.clear()
            self._cv.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()


@dataclass
class Stats:
    """Counters of one filtering run (``Prefilter.stats``)."""

    inputs: int = 0
    outputs: int = 0
    empty: int = 0  # outputs skipped: no input exposure inside the support
    clipped: int = 0  # output samples clipped to the integer range
    taps_max: int = 0
    taps_total: int = 0
    dropped_taps: int = 0
    dropped_weight_max: float = 0.0
    coverage_min: float = math.inf
    held_max: int = 0
    tiles_computed: int = 0
    tiles_total: int = 0
    ring_slots: int = 0
    worker_cpu: float = 0.0  # CPU seconds of the worker thread (asynchronous: kernels, and the sink)
    batched: int = 0  # outputs computed together with others (asynchronous mode with ``batch`` > 1)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def static_fraction(self) -> float:
        """Fraction of output tiles copied instead of computed."""
        return 1.0 - self.tiles_computed / self.tiles_total if self.tiles_total else 0.0


def _phase_auto(k: Kernel) -> float:
    """The phase putting the first output's support start on the origin."""
    p = (-k.lo) % 1.0
    return 0.0 if abs(p - 1.0) < 1e-12 else p


class Prefilter:
    """Streaming temporal pre-filter (000 Sec. 3-4).

    Parameters
    ----------
    header : StreamHeader
        The input stream's header (frames (H, W[, C]); Bayer mosaics are
        filtered as they are: a linear temporal filter commutes with
        demosaicing).
    rate : float
        Output frames per second.
    kernel : str or Kernel
        ``NAME[:k=v,...]`` (see :data:`tvtools.prefilter.kernels.KERNELS`),
        times in output periods.
    display : str, optional
        The display's reconstruction kernel, for ``kernel="optimal"``.
    phase : float, optional
        Output instants tau_k = origin + (k + phase) T. Default: the phase
        that starts the first output's support at the origin (a box kernel
        then exposes [kT, kT + w] like a camera's shutter).
    origin : float, optional
        Seconds; default the first input frame's ``t_start``.
    dtype : str, optional
        Output sample type (default the input's). Integer output rounds half
        up and clips, counting clipped samples (negative lobes); float32
        keeps negative values. Values stay on the input's code scale.
    accumulate : "float32" or "float64"
        Accumulator type; float32's error bound is in ``docs/PREFILTER.md``.
    drop_taps : float
        Drop the smallest taps of each output while their total |weight|
        stays within this fraction of the output's sum of |weights|.
    static_tol : float, "auto" or None
        Skip static tiles: a tile whose samples stayed within this many code
        values of a reference over the current and the previous output's
        windows copies the previous output (error <= 2 * tol * L1(m)).
        ``"auto"``: the largest difference the noise (estimated from the
        first two frames) makes over a tile, plus one sigma.
        None: off.
    edges : "drop" or "keep"
        Emit only outputs whose kernel support the input covers entirely, or
        also the partial ones at the start and end (renormalised; their
        ``coverage`` tag says how much).
    linearize : "auto", "yes" or "no"
        Filter in linear light when the header's transfer is srgb, bt709 or
        gamma G (auto), insist on it (yes), or filter code values (no).
    black_frame : ndarray, optional
        Dark frame subtracted at the output rate (input shape).
    demosaic : bool
        Bilinear demosaic of Bayer output to RGB (after the black frame).
    engine : "numba" or "numpy"
        Numba kernels, or the numpy reference (float64, slow).
    min_coverage : float
        Outputs whose exposed input covers less than this fraction of the
        kernel's mass are skipped (counted in ``stats.empty``) rather than
        amplified by the normalisation.
    asynchronous : bool
        Compute output frames in a worker thread, overlapping the caller's
        reading of the next input frames (the kernels release the GIL);
        outputs then come back from a later :meth:`push` or :meth:`finish`,
        still in order. Ignored with ``static_tol`` (the static-tile state is
        updated per input frame).
    sink : callable, optional
        ``sink(frame)`` receives every output :class:`Frame`, in order, as
        soon as it is computed: asynchronously, from the worker thread, so a
        live pipeline sees each output while the input is still stalled (a
        slow camera) instead of at the next :meth:`push`. With a sink,
        :meth:`push`, :meth:`finish` and :meth:`drain` return no frames; an
        exception the sink raises (a closed pipe) comes back from the next
        :meth:`push`, :meth:`finish` or :meth:`drain`, and later outputs are
        then not passed to it. The attribute may be set after construction,
        before the first push. Asynchronous, the frame's array is valid only
        during the call (every output is computed into the same buffer, which
        saves allocating and faulting in a frame per output): a sink that
        keeps frames copies them.
    batch : int
        Asynchronous mode: when outputs queue up for the worker (the input
        comes faster than one output at a time is computed), compute up to
        this many of them (1 to 8, default 8) in one pass
        (:func:`numba_kernels.gather_batch`: each input frame is read and
        converted once for all the queued outputs it belongs to, instead of
        once per output). Outputs never wait for a batch to fill: a live
        camera slower than the worker gets each output alone, as soon as its
        taps are in. 1: one at a time. Not used when integer input is blended
        in linear light (a LUT) or with static tiles, and lowered when the
        larger ring it needs would pass 512 MiB.
    """

    def __init__(self, header: StreamHeader, rate: float, kernel: str | Kernel = "mitchell", *,
                 display: str | None = None, phase: float | None = None, origin: float | None = None,
                 dtype: str | None = None, accumulate: str = "float32", drop_taps: float = 1e-5,
                 static_tol: float | str | None = None, edges: str = "drop", linearize: str = "auto",
                 black_frame: np.ndarray | None = None, demosaic: bool = False, engine: str = "numba",
                 tile: tuple[int, int] = (16, 256), band_rows: int = 64, min_coverage: float = 0.05,
                 asynchronous: bool = False, sink=None, batch: int = MAX_BATCH):
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise UserError(f"the output rate must be a positive number of frames/s, got {rate!r}")
        for name, v, allowed in (("edges", edges, EDGES), ("accumulate", accumulate, ACCUMULATE),
                                 ("linearize", linearize, LINEARIZE), ("engine", engine, ENGINES)):
            if v not in allowed:
                raise UserError(f"{name} must be one of {', '.join(allowed)}, got {v!r}")
        if not (isinstance(batch, int) and 1 <= batch <= MAX_BATCH):
            raise UserError(f"batch must be an integer from 1 to {MAX_BATCH}, got {batch!r}")
        if not (0 <= drop_taps < 1):
            raise UserError(f"drop_taps must be in [0, 1), got {drop_taps!r}")
        self.in_header = header
        self.rate = float(rate)
        self.T = 1.0 / self.rate
        self.kernel = kernel if isinstance(kernel, Kernel) else parse_kernel(kernel, display)
        self.kernel_spec = kernel if isinstance(kernel, str) else self.kernel.spec()
        self.display = display
        self.lo, self.hi = self.kernel.lo, self.kernel.hi
        self.phase = _phase_auto(self.kernel) if phase is None else float(phase)
        if not math.isfinite(self.phase):
            raise UserError("phase must be finite")
        self.origin = origin
        self.edges = edges
        self.drop_taps = float(drop_taps)
        self.min_coverage = float(min_coverage)
        self.engine = engine
        self.out_dtype = dtype or header.dtype
        if self.out_dtype not in DTYPES:
            raise UserError(f"output dtype must be one of {', '.join(DTYPES)}")
        self.acc_dtype = np.float32 if accumulate == "float32" else np.float64
        self.accumulate = accumulate

        h = header
        self.shape = h.shape
        self.wc = h.width * h.channels
        self.N = h.height * self.wc
        # -- linear light
        from .transfer import Transfer, curve_name

        self.curve = None
        self.warnings: list[str] = []
        if linearize != "no":
            try:
                self.curve = curve_name(h.metadata.get("transfer"))
            except UserError:
                if linearize == "yes":
                    raise
                self.warnings.append(f"transfer {h.metadata.get('transfer')!r} unknown: filtering code values")
            if linearize == "yes" and self.curve is None:
                raise UserError("--linearize yes: the stream's header names no transfer curve (it is linear)")
        self.transfer = Transfer(self.curve, h.black_level, h.white_level) if self.curve else None
        self.lut = np.zeros(0, self.acc_dtype)
        if self.transfer is not None and h.dtype != "float32":
            self.lut = self.transfer.lut(h.dtype, self.acc_dtype)
        # -- post-processing at the output rate
        self.demosaic = bool(demosaic)
        if self.demosaic and not h.is_bayer:
            raise UserError(f"--demosaic needs Bayer input, this stream is {h.layout}")
        self.black = None
        if black_frame is not None:
            b = np.asarray(black_frame, np.float64)
            if b.shape != self.shape and not (h.channels == 1 and b.shape == self.shape + (1,)):
                raise UserError(f"the black frame is {b.shape}, the stream's frames {self.shape}")
            b = b.reshape(self.shape)
            if self.transfer is not None:
                b = self.transfer.decode(b)
            self.black = b.astype(self.acc_dtype)
        int_out = self.out_dtype != "float32"
        self.top = dtype_max(self.out_dtype) if int_out else 0.0
        self.post = self.demosaic or self.black is not None or (self.transfer is not None and int_out)
        self.base_dtype = (self.acc_dtype if self.post else np.dtype(self.out_dtype))
        self.quantise = int_out and not self.post
        if self.transfer is not None and int_out:
            self._thresholds = self.transfer.quantiser(int(self.top))
        # -- tiles
        self.static = static_tol is not None
        self.static_tol = static_tol
        if self.static:
            self.th, self.tw = int(tile[0]), int(tile[1])
            if self.th < 1 or self.tw < 1:
                raise UserError("tiles must be at least 1x1")
            if static_tol != "auto":
                try:
                    self.static_tol = float(static_tol)
                except (TypeError, ValueError):
                    raise UserError(f"static tolerance must be a number or auto, got {static_tol!r}") from None
                if not self.static_tol >= 0:
                    raise UserError("static tolerance must be >= 0")
        else:
            self.th, self.tw = max(1, int(band_rows)), self.wc
        self.ntiles = ((h.height + self.th - 1) // self.th) * ((self.wc + self.tw - 1) // self.tw)
        self._dyn_all = np.ones(self.ntiles, np.bool_)
        self._clipped = np.zeros(self.ntiles, np.int64)
        # every output through gather_batch (alone or with others, the same values), except a LUT or static
        # tiles: those go through gather, one at a time
        self._grouped = self.lut.shape[0] == 0 and not self.static
        self._acc = np.empty(self.N if engine == "numba" and not self._grouped else 0, self.acc_dtype)
        self._prev = np.zeros(self.N if self.static else 1, self.base_dtype)
        # -- state
        self._ring = None
        self._free: list[int] = []
        self._held: deque[_Entry] = deque()
        self._pending: int | None = None
        self._pending_view = None
        self._last: _Entry | None = None
        self._seq = 0
        self._next_k: int | None = None
        self._cache: OrderedDict = OrderedDict()
        self.stats = Stats()
        self.last_taps: list[tuple[int, float]] = []
        self._nk = None
        self._worker = None
        if asynchronous and not self.static:
            self._worker = _Worker(weakref.WeakMethod(self._work))
            weakref.finalize(self, self._worker.close)  # dropped without finish() or close(): the thread stops
        self._jobs: deque[_Job] = deque()  # submitted, not yet collected, in order
        self.batch = 1
        self._max_jobs = _MAX_JOBS
        if self._worker is not None and self.lut.shape[0] == 0:
            self.batch = batch
            frame_bytes = self.N * np.dtype(header.np_dtype).itemsize
            while self.batch > 1 and self._slots_for(2 * self.batch) * frame_bytes > _BATCH_RING_BYTES:
                self.batch -= 1
            if self.batch > 1:
                self._max_jobs = 2 * self.batch  # a batch being computed while the reader queues the next
            self._worker.batch = self.batch
        self._batch_buf: np.ndarray | None = None
        self._scratch: np.ndarray | None = None
        self._clipped_b = np.zeros((header.height + self.th - 1) // self.th, np.int64)
        self._job_seq = 0
        self._done_seq = 0
        self._deferred: deque[tuple[int, int]] = deque()  # (last job reading it, slot), in job order
        self._ready: list[Frame] = []
        self.sink = sink
        self._sink_failed = False
        self._out_buf: np.ndarray | None = None
        self._grow(self._initial_slots())
        self.header = self._out_header()

    # -- set-up -----------------------------------------------------------
    def _initial_slots(self) -> int:
        return self._slots_for(self._max_jobs if self._worker is not None else 0)

    def _slots_for(self, jobs: int) -> int:
        """Ring slots for the kernel's support and, asynchronous, ``jobs`` outputs in flight."""
        fps = self.in_header.fps
        n = int(math.ceil((self.hi - self.lo) * self.T * fps)) + 6 if fps else 16
        if jobs and fps:
            # asynchronous: the slots of frames evicted while outputs are in flight stay taken until those
            # outputs are done, so the reader needs room for the frames of every output period in flight
            # (up to _max_jobs) to keep reading while the worker computes, instead of waiting for it
            n += (jobs + 1) * int(math.ceil(fps * self.T)) + 2
        return n

    def _grow(self, n: int) -> None:
        old = self._ring
        new = np.empty((n,) + self.shape, self.in_header.np_dtype)
        if old is not None:
            new[: old.shape[0]] = old
            start = old.shape[0]
        else:
            start = 0
        self._ring = new
        self._ring_flat = new.reshape(n, self.N)
        self._free.extend(range(n - 1, start - 1, -1))
        self.stats.ring_slots = n

    def _kernels(self):
        if self._nk is None:
            if self.engine == "numba":
                from . import numba_kernels as nk
            else:
                from . import reference as nk
            self._nk = nk
        return self._nk

    def _out_header(self) -> StreamHeader:
        h = self.in_header
        changes: dict[str, Any] = {"fps": self.rate, "dtype": self.out_dtype,
                                   "black_level": h.black_level, "white_level": h.white_level}
        if self.black is not None:
            changes["black_level"] = 0.0
            changes["white_level"] = float(h.white_level - np.median(self.black))
        if self.demosaic:
            changes.update(layout="rgb", channels=3)
        params = {"rate": self.rate, "kernel": self.kernel_spec, "phase": self.phase, "edges": self.edges,
                  "accumulate": self.accumulate}
        if self.display:
            params["display"] = self.display
        if self.static:
            params["static_tol"] = self.static_tol
        out = h.with_history("tv-prefilter", params, **changes)
        out.metadata["prefilter"] = {
            "kernel": self.kernel.describe(), "period": self.T, "phase": self.phase,
            "origin": self.origin if self.origin is not None else "the first input frame's t_start",
            "support": [self.lo * self.T, self.hi * self.T], "linear_light": self.curve is not None,
            "note": "out_k = sum_i w_ik x_i / sum_i w_ik, w_ik = integral of m((t - t_center) / T) dt / T over "
                    "frame i's exposure; t_start/t_end of each output = t_center + support",
        }
        for k in ("coefficients", "gram"):
            out.metadata["prefilter"]["kernel"].pop(k, None)
        if self.transfer is not None and self.out_dtype == "float32":
            out.metadata["transfer"] = "linear"
        return out

    # -- input ------------------------------------------------------------
    def warm_up(self) -> None:
        """Load the kernels this stream needs now (from Numba's cache, or compile them) rather than at
        the first output: on one output row, with the stream's types."""
        if self.engine != "numba":
            return
        nk = self._kernels()
        row = np.zeros((1, self.wc), self.in_header.np_dtype)
        if self._grouped:
            one = [np.zeros(1, np.int64)]
            nk.gather_batch(row, one, one, [np.ones(1, self.acc_dtype)], np.empty((1, self.wc), self.base_dtype),
                            np.empty((1, 1, nk._BCHUNK), self.acc_dtype), self.wc, self.th, np.zeros(1, np.int64),
                            self.quantise, float(self.top))
            return
        tiles = (self.wc + self.tw - 1) // self.tw  # one row: one tile per tw samples
        nk.gather(row, np.zeros(1, np.int64), np.zeros(1, np.int64), np.ones(1, self.acc_dtype),
                  np.empty(self.wc, self.base_dtype), np.empty(self.wc, self.acc_dtype), self.wc, self.th, self.tw,
                  np.ones(tiles, np.bool_), np.zeros(self.wc if self.static else 1, self.base_dtype),
                  np.zeros(tiles, np.int64), self.lut, self.quantise, float(self.top))

    def input_buffer(self) -> np.ndarray:
        """An array (the header's frame shape and type) to read the next
        input frame into; passing it to :meth:`push` then costs no copy."""
        if self._pending is None:
            while not self._free and self._jobs:
                self._collect(block_one=True)  # in-flight outputs still read the slots to be freed
            if not self._free:
                self._grow(2 * self._ring.shape[0])
            self._pending = self._free.pop()
            self._pending_view = self._ring[self._pending]
        return self._pending_view

    def tau(self, k: int) -> float:
        """Sample time (seconds) of output grid index k."""
        return self.origin + (k + self.phase) * self.T

    def push(self, data: np.ndarray, meta: FrameMeta) -> list[Frame]:
        """Add one input frame; returns the output frames it completed."""
        if data is not self._pending_view:
            buf = self.input_buffer()
            d = np.asarray(data)
            if d.shape != buf.shape:
                if d.shape == buf.shape + (1,):
                    d = d[..., 0]
                else:
                    raise UserError(f"frame of shape {d.shape} does not match the stream's {buf.shape}")
            np.copyto(buf, d, casting="unsafe")
        slot = self._pending
        self._pending = None
        self._pending_view = None
        if self.transfer is not None and self.in_header.dtype == "float32":
            self._ring[slot] = self.transfer.decode(self._ring[slot])
        e = self._entry(slot, meta)
        out: list[Frame] = []
        if self._next_k is None:
            self._start(e)
        else:
            while self._s1(self._next_k) < e.t_start:
                f = self._emit(self._next_k)
                self._next_k += 1
                if f is not None:
                    out.append(f)
            self._evict()
        self._held.append(e)
        self._last = e
        self.stats.inputs += 1
        if self._worker is not None:
            self._collect()
            out.extend(self._ready)
            self._ready = []
        self.stats.held_max = max(self.stats.held_max, len(self._held))
        if self.static:
            self._detect(e)
        return self._deliver(out)

    def _deliver(self, out: list[Frame]) -> list[Frame]:
        """Synchronous outputs to the sink (if any): what push/finish/drain return."""
        if self.sink is None or not out:
            return out
        for f in out:
            self.sink(f)
        return []

    def _entry(self, slot: int, meta: FrameMeta) -> _Entry:
        t0, t1 = float(meta.t_start), float(meta.t_end)
        if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0:
            raise UserError(f"frame {meta.index}: bad exposure window [{t0!r}, {t1!r}]")
        last = self._last
        if last is not None and not t0 > last.t_sample:
            raise UserError(f"frames must arrive in time order: frame {meta.index} starts at {t0!r} s, "
                            f"not after frame {last.index}'s {last.t_sample!r} s (split interleaved cameras first)")
        e = _Entry(self._seq, slot, int(meta.index), t0, t1, None, float(meta.gain), t_sample=t0)
        self._seq += 1
        slots = meta.tags.get("slots") if meta.tags else None
        if t1 > t0:
            wins = np.array([[t0, t1]])
            if isinstance(slots, list) and slots:
                try:
                    s = np.array(slots, float).reshape(-1, 2)
                    if (s[:, 1] >= s[:, 0]).all() and s.min() >= t0 - 1e-12 and s.max() <= t1 + 1e-12:
                        wins = s
                except (TypeError, ValueError):
                    pass
            e.wins = wins
        else:  # an instantaneous sample: it stands for the time half-way to its neighbours
            e.zero = True
            if last is not None:
                left = max(last.t_end, 0.5 * (0.5 * (last.t_start + last.t_end) + t0)) if not last.zero else \
                    0.5 * (last.t_sample + t0)
            elif self.in_header.fps:
                left = t0 - 0.5 / self.in_header.fps
            else:
                left = None
            e.t_start = t0 if left is None else left
            e.t_end = t0
            e.wins = None
            e.left = left
        if last is not None and last.zero and last.wins is None:
            self._close_zero(last, min(t0, 0.5 * (last.t_sample + 0.5 * (t0 + t1))) if not e.zero
                             else 0.5 * (last.t_sample + t0))
        return e

    def _close_zero(self, e: _Entry, right: float) -> None:
        left = e.left if e.left is not None else e.t_sample - (right - e.t_sample)
        e.t_start, e.t_end = left, right
        e.wins = np.array([[left, right]])

    def _start(self, e: _Entry) -> None:
        if self.origin is None:
            self.origin = e.t_start
        x = (e.t_start - self.origin) / self.T - self.phase
        eps = 1e-9
        if self.edges == "drop":
            self._next_k = int(math.ceil(x - self.lo - eps))
        else:
            self._next_k = int(math.floor(x - self.hi + eps)) + 1

    def _s0(self, k: int) -> float:
        return self.tau(k) + self.lo * self.T

    def _s1(self, k: int) -> float:
        # the point kernel looks a hair past its instant: a frame starting exactly there (up to rounding) holds it
        return self.tau(k) + (self.hi + (1e-9 if self.kernel.delta else 0.0)) * self.T

    def _evict(self) -> None:
        s0 = self._s0(self._next_k)
        held = self._held
        delta = self.kernel.delta
        while held and held[0].wins is not None and held[0].t_end < s0:
            if delta and (len(held) < 2 or not held[1].t_end < s0):
                break  # the point kernel may need the last frame before a gap
            slot = held.popleft().slot
            if self._jobs:
                self._deferred.append((self._job_seq, slot))
            else:
                self._free.append(slot)

    def _collect(self, block_one: bool = False) -> None:
        """Move finished outputs (in order) to ``_ready``; free the slots no in-flight output reads."""
        while self._jobs and (block_one or self._jobs[0].done):
            job = self._jobs[0]
            if not job.done:  # (after close every job is done)
                self._worker.wait(job)
            self._jobs.popleft()
            self._done_seq = job.seq
            block_one = False
            if job.error is not None:
                raise job.error  # what the worker (or the sink) raised
            data, job.data = job.data, None
            if data is not None:
                self._ready.append(Frame(data, job.meta))
        deferred = self._deferred  # in job order: free from the left (a rescan per push cost ~30 us a frame)
        while deferred and deferred[0][0] <= self._done_seq:
            self._free.append(deferred.popleft()[1])

    def _detect(self, e: _Entry) -> None:
        nk = self._kernels()
        frame = self._ring_flat[e.slot]
        if e.seq == 0:
            self._ref = frame.copy()
            self._last_change = np.zeros(self.ntiles, np.int64)
            self._computed_first = np.full(self.ntiles, -1, np.int64)
            return
        if self.static_tol == "auto":
            # noise of a frame difference (robust: 1.4826 MAD), then the largest such difference expected
            # over one tile's samples (Gaussian extreme value), plus one sigma of margin
            d = frame.astype(np.float64) - self._ref.astype(np.float64)
            sigma_d = 1.4826 * float(np.median(np.abs(d - np.median(d))))
            n = self.th * min(self.tw, self.wc)
            self.static_tol = sigma_d * (math.sqrt(2.0 * math.log(max(n, 2))) + 1.0)
            self.stats.extra["static_tol"] = self.static_tol
        nk.detect_static(frame, self._ref, self.wc, self.th, self.tw, float(self.static_tol), self._last_change,
                         e.seq)

    # -- output -----------------------------------------------------------
    def _weights(self, taps: list[_Entry], tau: float) -> np.ndarray:
        k = self.kernel
        if k.delta:
            tau = tau + 1e-9 * self.T  # an instant on a frame boundary belongs to the frame starting there
            inside = [i for i, e in enumerate(taps) if ((e.wins[:, 0] <= tau) & (tau < e.wins[:, 1])).any()]
            if inside:
                j = inside[0]
            else:
                dist = [max(e.t_start - tau, tau - e.t_end, 0.0) for e in taps]
                j = int(np.argmin(dist))
            w = np.zeros(len(taps))
            w[j] = 1.0
            return w
        wins = [e.wins for e in taps]
        counts = np.array([w.shape[0] for w in wins])
        u = (np.concatenate(wins) - tau) * self.rate
        key = (tuple(counts), np.round(u, 10).tobytes())
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        per = k.integrate(u[:, 0], u[:, 1])
        if counts.max() == 1:
            w = per
        else:
            w = np.add.reduceat(per, np.concatenate([[0], np.cumsum(counts)[:-1]]))
        self._cache[key] = w
        if len(self._cache) > 1024:
            self._cache.popitem(last=False)
        return w

    def _emit(self, k: int) -> Frame | None:
        tau = self.tau(k)
        s0, s1 = self._s0(k), self._s1(k)
        taps = [e for e in self._held if e.t_end >= s0 and e.t_start <= s1]
        if self.kernel.delta and not taps and self._held:
            taps = list(self._held)
        if not taps:
            self.stats.empty += 1
            return None
        W = self._weights(taps, tau)
        total = float(W.sum())
        if not total > self.min_coverage * self.kernel.total:
            self.stats.empty += 1  # no (or too little) exposure inside the support: not amplified
            return None
        w = W / total
        absw = np.abs(w)
        absw[absw < 1e-15] = 0.0  # windows that only touch the support's end points
        l1 = float(absw.sum())
        keep = absw > 0
        dropped = 0.0
        if self.drop_taps > 0 and keep.sum() > 1:
            order = np.argsort(absw)
            cum = np.cumsum(absw[order])
            n_drop = int(np.searchsorted(cum, self.drop_taps * l1, side="right"))
            n_drop = min(n_drop, len(order) - 1)
            if n_drop:
                keep[order[:n_drop]] = False
                dropped = float(cum[n_drop - 1])
        idx = np.nonzero(keep)[0]
        wk = w[idx]
        wk = wk / wk.sum()
        self.stats.dropped_taps += int(np.count_nonzero(absw > 0) - idx.size)
        self.stats.dropped_weight_max = max(self.stats.dropped_weight_max, dropped / l1 if l1 else 0.0)
        kept = [taps[i] for i in idx]
        gains = [e.gain for e in kept]
        gain = gains[0] if min(gains) == max(gains) else float(np.dot(wk, gains))
        coverage = total / self.kernel.total
        self.stats.coverage_min = min(self.stats.coverage_min, coverage)
        self.stats.taps_max = max(self.stats.taps_max, len(kept))
        self.stats.taps_total += len(kept)
        self.last_taps = [(e.index, float(x)) for e, x in zip(kept, wk, strict=True)]
        tags = {"t_center": tau, "taps": len(kept), "coverage": round(coverage, 12),
                "inputs": [kept[0].index, kept[-1].index]}
        if dropped:
            tags["weight_dropped"] = dropped
        meta = FrameMeta(index=self.stats.outputs, t_start=s0, t_end=tau + self.hi * self.T, gain=gain, camera_id=0,
                         tags=tags)
        self.stats.outputs += 1
        args = self._prepare(kept, wk)
        if self._worker is None:
            return Frame(self._compute(*args) if not self._grouped else self._compute_batch([_Job(meta, *args)])[0],
                         meta)
        self._job_seq += 1
        job = _Job(meta, *args, seq=self._job_seq, threads=self._threads())
        self._jobs.append(job)
        self._worker.submit(job)
        if len(self._jobs) > self._max_jobs:
            self._collect(block_one=True)
        return None

    def _prepare(self, taps: list[_Entry], w: np.ndarray):
        """The caller's half of an output: slots, weights, tiles to compute, sequence numbers."""
        self._kernels()
        slots = np.fromiter((e.slot for e in taps), np.int64, len(taps))
        seqs = np.fromiter((e.seq for e in taps), np.int64, len(taps))
        wts = w.astype(self.acc_dtype)
        if self.static:
            dyn = ~(self._last_change <= self._computed_first)
            self._computed_first[dyn] = taps[0].seq
            self.stats.tiles_computed += int(dyn.sum())
        else:
            dyn = self._dyn_all
            self.stats.tiles_computed += self.ntiles
        self.stats.tiles_total += self.ntiles
        return slots, wts, dyn, seqs

    def _threads(self) -> int:
        """The calling thread's Numba thread count (0: numpy engine)."""
        if self.engine != "numba":
            return 0
        import numba

        return numba.get_num_threads()

    def _work(self, group: list[_Job]) -> None:
        """The worker's half of a group of queued outputs (in order, up to ``batch``): compute them, then
        hand each to the sink or leave its samples in the job."""
        c0 = time.thread_time()
        try:
            self._compute_async(group[0].threads, group)
        finally:
            self.stats.worker_cpu += time.thread_time() - c0

    def _compute_async(self, threads: int, group: list[_Job]) -> None:
        """Compute ``group``'s outputs in the worker thread, with the caller's Numba thread count (Numba's
        count is per thread, and a worker left at the default would run the kernels on every core, beside
        the reading thread they were meant to leave a core to), and pass them to the sink in order."""
        if threads:
            import numba

            if numba.get_num_threads() != threads:
                numba.set_num_threads(threads)
        if not self._grouped:
            datas = [self._compute(group[0].slots, group[0].wts, group[0].dyn, group[0].seqs)]
        else:
            datas = self._compute_batch(group)
            if len(group) > 1:
                self.stats.batched += len(group)
        sink = self.sink
        for job, data in zip(group, datas, strict=True):
            if sink is None:
                job.data = data
            elif not self._sink_failed:
                try:
                    sink(Frame(data, job.meta))
                except BaseException as e:
                    self._sink_failed = True  # no later output after one that did not get through
                    job.error = e

    def _compute_batch(self, group: list[_Job]) -> list[np.ndarray]:
        """One or several outputs' samples in one pass over their input frames (:func:`numba_kernels.gather_batch`,
        the same values whichever outputs go together; the worker thread when asynchronous)."""
        nk = self._nk
        K = len(group)
        workers = max(1, self._threads())  # one set of accumulators per Numba thread (they share the bands)
        if self._scratch is None or self._scratch.shape[0] != workers:
            self._scratch = np.empty((workers, self.batch, nk._BCHUNK if self.engine == "numba" else 1),
                                     self.acc_dtype)
        if self.sink is not None and self._worker is not None and not self.post:
            # the sink is done with each output when it returns, and the next batch starts after the last call
            if self._batch_buf is None:
                self._batch_buf = np.empty((self.batch, self.N), self.base_dtype)
            outs = self._batch_buf[:K]
        else:
            outs = np.empty((K, self.N), self.base_dtype)
        nk.gather_batch(self._ring_flat, [j.slots for j in group], [j.seqs for j in group], [j.wts for j in group],
                        outs, self._scratch, self.wc, self.th, self._clipped_b, self.quantise, float(self.top))
        self.stats.clipped += int(self._clipped_b.sum())
        if not self.post:
            return [o.reshape(self.shape) for o in outs]
        return [self._postprocess(o.reshape(self.shape)) for o in outs]

    def _compute(self, slots: np.ndarray, wts: np.ndarray, dyn: np.ndarray, seqs: np.ndarray) -> np.ndarray:
        """One output frame's samples through :func:`numba_kernels.gather` (a LUT or static tiles; runs in the
        worker thread when asynchronous)."""
        nk = self._nk
        if self.sink is not None and self._worker is not None and not self.post:
            # the worker computes one output at a time and the sink is done with it when it returns
            if self._out_buf is None:
                self._out_buf = np.empty(self.N, self.base_dtype)
            base = self._out_buf
        else:
            base = np.empty(self.N, self.base_dtype)
        nk.gather(self._ring_flat, slots, seqs, wts, base, self._acc, self.wc, self.th, self.tw, dyn, self._prev,
                  self._clipped, self.lut, self.quantise, float(self.top))
        if self.static:
            np.copyto(self._prev, base)
        self.stats.clipped += int(self._clipped.sum())
        if not self.post:
            return base.reshape(self.shape)
        return self._postprocess(base.reshape(self.shape))

    def _postprocess(self, x: np.ndarray) -> np.ndarray:
        if self.black is not None:
            x = x - self.black
        if self.demosaic:
            pat = self.in_header.bayer_pattern
            colour = np.array([[_BAYER_COLOUR[pat[0]], _BAYER_COLOUR[pat[1]]],
                               [_BAYER_COLOUR[pat[2]], _BAYER_COLOUR[pat[3]]]], np.int64)
            rgb = np.empty(x.shape + (3,), np.float32 if self.engine == "numba" else np.float64)
            self._kernels().demosaic(np.ascontiguousarray(x, rgb.dtype), colour, rgb)
            x = rgb
        if self.out_dtype == "float32":
            return x.astype(np.float32)
        if self.transfer is not None:
            codes, clipped = self.transfer.quantise(x, int(self.top), self._thresholds)
            self.stats.clipped += clipped
            return codes.astype(self.out_dtype)
        v = np.floor(x + 0.5)
        self.stats.clipped += int(np.count_nonzero((v < 0) | (v > self.top)))
        return np.clip(v, 0, self.top).astype(self.out_dtype)

    def finish(self) -> list[Frame]:
        """End of input: the outputs still pending (``edges="keep"``: also the
        partially covered ones)."""
        out: list[Frame] = []
        last = self._last
        if last is None:
            return out
        if last.zero and last.wins is None:
            if last.left is not None:
                right = 2 * last.t_sample - last.left
            else:  # a single instantaneous frame: half a nominal period either side
                right = last.t_sample + (0.5 / self.in_header.fps if self.in_header.fps else 0.5 * self.T)
            self._close_zero(last, right)
        end = max(e.t_end for e in self._held) if self._held else last.t_end
        eps = 1e-9 * self.T
        while True:
            k = self._next_k
            covered = self._s1(k) < end if self.kernel.delta else self._s1(k) <= end + eps
            if self.edges == "drop" and not covered:
                break
            if self.edges == "keep" and not self._s0(k) < end:
                break
            f = self._emit(k)
            self._next_k += 1
            if f is not None:
                out.append(f)
        if self._worker is not None:
            while self._jobs:
                self._collect(block_one=True)
            out.extend(self._ready)
            self._ready = []
            self.close()
        return self._deliver(out)

    def drain(self) -> list[Frame]:
        """The outputs already being computed (asynchronous mode), without
        emitting new ones: for flushing what was produced when the input fails."""
        while self._jobs:
            self._collect(block_one=True)
        out, self._ready = self._ready, []
        return self._deliver(out)

    def close(self) -> None:
        """Stop the worker thread (asynchronous mode); pending outputs are discarded."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def run(self, frames) -> list[Frame]:
        """Filter an iterable of :class:`Frame` (or (data, meta) pairs) to the end; returns all outputs."""
        out: list[Frame] = []
        for f in frames:
            data, meta = (f.data, f.meta) if isinstance(f, Frame) else f
            out.extend(self.push(data, meta))
        out.extend(self.finish())
        return out
