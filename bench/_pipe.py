"""The raw-pipe baseline the I/O benchmarks compare against: whole frames read from stdin, nothing else."""

from __future__ import annotations

import os
import time


def read_raw_frames(nbytes: int, big_pipe: bool = True, slots: int = 1) -> tuple[int, float | None]:
    """Read stdin in frames of ``nbytes`` with readinto into one buffer (or ``slots`` in turn) until EOF.

    Returns (whole frames read, perf_counter time of the first one or None). ``big_pipe`` enlarges the
    pipe first, as tvtools' own readers do (tvtools.frames.streams.enlarge_pipe). ``slots`` > 1: each frame
    into the next of that many buffers in turn (a ring that keeps the latest frames, as a temporal filter
    must), so the kernel copies into memory last written ``slots`` frames ago instead of into one buffer
    that stays in cache."""
    from tvtools.frames.streams import enlarge_pipe

    if big_pipe:
        enlarge_pipe(0)
    bufs = [bytearray(b"\x01") * nbytes for _ in range(slots)]  # written: faulted in before the first frame
    mvs = [memoryview(b) for b in bufs]
    f = os.fdopen(0, "rb", buffering=0, closefd=False)
    count, t_first = 0, None
    while True:
        mv = mvs[count % slots]
        got = 0
        while got < nbytes:
            r = f.readinto(mv[got:])
            if not r:
                break
            got += r
        if got < nbytes:
            return count, t_first
        count += 1
        if t_first is None:
            t_first = time.perf_counter()
