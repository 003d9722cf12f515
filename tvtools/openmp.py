"""Process-wide OpenMP settings for tvtools' parallel Numba kernels.

Numba's threading layer on Linux is GNU OpenMP when available. Its threads
spin at every barrier before they sleep; tvtools' solvers and streaming
kernels run thousands of short parallel regions, and on a machine whose
cores are busy with other work a spinning thread holds the core its
descheduled partner needs: tv-aeiflow with 2 threads ran 3-6x slower than
with 1 thread at load 4-7 (docs/AEIFLOW.md, "Threads"), tv-fourier's
streaming band power 1.5x slower (docs/BENCHMARKS.md). A short spin costs
nothing measurable on an idle machine.
"""

from __future__ import annotations

import os

#: GNU OpenMP spin count before a thread waiting at a barrier sleeps (see :func:`quiet_spin`).
GOMP_SPIN = "1000"


def quiet_spin() -> bool:
    """Make idle OpenMP threads sleep after a short spin instead of spinning
    for long: sets ``GOMP_SPINCOUNT``, unless the user set it or
    ``OMP_WAIT_POLICY``. It only takes effect before the process first
    starts Numba's (or any other) OpenMP threads, so every command calls it
    at start-up and every module of parallel kernels at import. Returns
    whether it set it."""
    if "GOMP_SPINCOUNT" in os.environ or "OMP_WAIT_POLICY" in os.environ:
        return False
    os.environ["GOMP_SPINCOUNT"] = GOMP_SPIN
    return True
