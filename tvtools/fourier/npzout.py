"""Analysis results as a numpy ``.npz`` archive, written in O(one step) memory.

Each output step (one DFT window) appends arrays of a fixed shape; they are
spooled to temporary files and assembled into ``name.npy`` entries of shape
(T_out, ...) when the writer closes, beside the constant entries given at
the start. ``dest`` ``-`` is stdout (the archive is streamed, zip64).
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile

import numpy as np

from tvtools.frames.npzfmt import SinkFile
from tvtools.frames.streams import ByteSink


class ArraysWriter:
    """``append(**arrays)`` per step; ``close()`` writes the archive (also
    on errors: the steps already computed are kept)."""

    def __init__(self, dest, constants: dict[str, np.ndarray]):
        self.dest = dest
        self.constants = {k: np.asarray(v) for k, v in constants.items()}
        self._spools: dict[str, tuple] = {}
        self.steps = 0
        self._closed = False

    def declare(self, name: str, shape: tuple, dtype) -> None:
        """Announce a per-step array, so that it is in the archive (with
        zero steps) even if no step comes."""
        if name not in self._spools:
            self._spools[name] = (tempfile.TemporaryFile(), tuple(shape), np.dtype(dtype))

    def append(self, **arrays) -> None:
        for k, v in arrays.items():
            v = np.ascontiguousarray(v)
            if k not in self._spools:
                self._spools[k] = (tempfile.TemporaryFile(), v.shape, v.dtype)
            f, shape, dtype = self._spools[k]
            if v.shape != shape or v.dtype != dtype:
                raise ValueError(f"{k}: step of shape {v.shape} {v.dtype}, expected {shape} {dtype}")
            f.write(memoryview(v).cast("B"))
        self.steps += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        sink = ByteSink(self.dest)
        try:
            with zipfile.ZipFile(SinkFile(sink), "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
                for k, (f, shape, dtype) in self._spools.items():
                    with zf.open(k + ".npy", "w", force_zip64=True) as out:
                        hdr = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False,
                               "shape": (self.steps,) + tuple(shape)}
                        np.lib.format.write_array_header_2_0(out, hdr)
                        f.seek(0)
                        shutil.copyfileobj(f, out, 1 << 20)
                for k, v in self.constants.items():
                    with zf.open(k + ".npy", "w", force_zip64=True) as out:
                        np.lib.format.write_array(out, v, allow_pickle=False)
        finally:
            for f, _, _ in self._spools.values():
                f.close()
            sink.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
