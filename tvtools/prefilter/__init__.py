"""Temporal pre-filtering with overlapping kernels of any shape (000, Sec. 3-4).

A high-rate stream becomes a lower-rate one in which every output frame is
the input convolved with a temporal kernel m that may span several output
periods, each input frame weighted by the kernel integrated over its own
exposure window.

>>> import numpy as np
>>> from tvtools.prefilter import prefilter, get_kernel, optimal_prefilter
>>> frames = np.random.default_rng(0).random((100, 8, 8)).astype(np.float32)
>>> out, metas = prefilter(frames, rate=60, fps=480, kernel="mitchell")
>>> out.shape, round(metas[0].tags["t_center"], 6)
((9, 8, 8), 0.033333)
>>> m = optimal_prefilter("linear")          # the L2 dual of a linear-interpolating display
>>> round(float(m(np.array([0.0]))[0]), 3)   # sqrt(3): the dual's centre peak
1.732

Time is in seconds; kernels are defined in output periods T = 1 / rate,
relative to each output's sample time (its ``t_center`` tag). Arrays are
(frame, row, column[, channel]); intensities linear (see ``linearize``).

Public API: :class:`Prefilter` (streaming), :func:`prefilter` (arrays),
:func:`get_kernel`, :func:`optimal_prefilter`, :func:`reconstruct`,
:func:`parse_display`, :data:`KERNELS`. Method notes: ``docs/PREFILTER.md``.
"""

from __future__ import annotations

import numpy as np

from tvtools.frames.model import FrameMeta, StreamHeader

from .kernels import DISPLAYS, KERNELS, Kernel, KernelError, dual_kernel, parse_display, parse_kernel, reconstruct
from .stream import Prefilter, Stats

__all__ = [
    "DISPLAYS", "KERNELS", "Kernel", "KernelError", "Prefilter", "Stats", "dual_kernel", "get_kernel",
    "optimal_prefilter", "parse_display", "prefilter", "reconstruct",
]


def get_kernel(spec: str, display: str | None = None) -> Kernel:
    """A pre-filter kernel from ``NAME[:k=v,...]`` (normalised to integral 1;
    call it on u in output periods)."""
    return parse_kernel(spec, display)


def optimal_prefilter(display: str, tol: float = 1e-5) -> Kernel:
    """The least-squares optimal pre-filter (dual) for a display kernel
    (``box``, ``linear``, ``bspline:n=N``, ``transient:alpha=A``, ``sinc``)."""
    return dual_kernel(parse_display(display), tol)


def prefilter(frames: np.ndarray, rate: float, kernel: str | Kernel = "mitchell", *, fps: float | None = None,
              exposure: float | None = None, windows: np.ndarray | None = None, metas: list[FrameMeta] | None = None,
              header: StreamHeader | None = None, **options):
    """Filter an in-memory clip.

    Parameters
    ----------
    frames : ndarray of shape (n, H, W) or (n, H, W, 3)
        uint8, uint16 or float32 samples, linear unless ``header`` says otherwise.
    rate : float
        Output frames per second.
    kernel : str or Kernel
        Pre-filter (``"mitchell"``, ``"box:width=0.5"``, ``"optimal"`` with
        ``display=``...).
    fps, exposure : float, optional
        Regular timing: frame i exposed over [i / fps, i / fps + exposure]
        (exposure defaults to the whole period).
    windows : ndarray of shape (n, 2), optional
        Or each frame's exposure window [t_start, t_end] in seconds.
    metas : list of FrameMeta, optional
        Or full per-frame metadata.
    header : StreamHeader, optional
        Stream header (default: one describing ``frames``, linear).
    **options
        Passed to :class:`Prefilter` (``phase``, ``dtype``, ``edges``...);
        ``asynchronous`` defaults to True here (outputs computed in batches
        in a worker thread while the clip is fed in; the values are the same
        either way).

    Returns
    -------
    out : ndarray of shape (K, H, W[, C])
        The output frames.
    out_metas : list of FrameMeta
        Their metadata (``t_center`` tag: sample time; ``t_start``/``t_end``:
        the kernel's support).
    """
    frames = np.asarray(frames)
    n = frames.shape[0]
    if metas is None:
        if windows is not None:
            windows = np.asarray(windows, float)
            if windows.shape != (n, 2):
                raise ValueError(f"windows must have shape ({n}, 2)")
            metas = [FrameMeta(index=i, t_start=a, t_end=b) for i, (a, b) in enumerate(windows)]
        elif fps is not None:
            metas = [FrameMeta.regular(i, fps, exposure) for i in range(n)]
        else:
            raise ValueError("give fps, windows or metas: the pre-filter needs each frame's exposure window")
    if len(metas) != n:
        raise ValueError("one metadata entry per frame")
    if header is None:
        header = StreamHeader.for_array(frames[0], fps=fps)
    options.setdefault("asynchronous", True)  # the clip is in memory: outputs computed in batches meanwhile
    pf = Prefilter(header, rate, kernel, **options)
    outs = pf.run(zip(frames, metas, strict=True))
    if not outs:
        return np.empty((0,) + pf.header.shape, pf.header.np_dtype), []
    return np.stack([f.data for f in outs]), [f.meta for f in outs]
