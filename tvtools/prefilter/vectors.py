"""512-bit vectors for the pre-filter's Numba kernels, where the CPU has them.

LLVM compiles for AVX-512 machines with the ``prefer-256-bit`` tuning flag:
loops vectorise to 256-bit registers even where 512-bit ones would do twice
the work per instruction. The pre-filter's inner loop (uint8 -> float32
conversion and a multiply-add per sample and tap) is bound by the vector
instructions it issues, so 512-bit vectors make it about 1.3-1.6x cheaper in
CPU time (docs/PREFILTER.md, docs/BENCHMARKS.md). The arithmetic per sample
is the same (same operations, same order, same FMA contraction), so the
results are bit-identical; the tests check that.

Numba reads its target features once, when it is first imported, for the
whole process: :func:`wide_vectors` must run before that (``tv-prefilter``
calls it first thing; a Python caller calls it before importing numba or
anything that does). It never overrides a ``NUMBA_CPU_NAME`` or
``NUMBA_CPU_FEATURES`` the user set, and ``TVTOOLS_WIDE_VECTORS=0`` turns it
off. Compiled kernels are cached per feature set, so both builds coexist in
Numba's cache.
"""

from __future__ import annotations

import os
import sys


def wide_vectors() -> bool:
    """Ask Numba for 512-bit vectors (AVX-512F and BW hosts). Returns whether
    they are on for this process (False: numba already imported without them,
    the user chose the target, the host lacks AVX-512, or
    ``TVTOOLS_WIDE_VECTORS=0``)."""
    env = os.environ
    if "-prefer-256-bit" in env.get("NUMBA_CPU_FEATURES", ""):
        return True
    if env.get("TVTOOLS_WIDE_VECTORS", "1").strip() in ("0", "no", "off", "false"):
        return False
    if "numba" in sys.modules or env.get("NUMBA_CPU_NAME") or env.get("NUMBA_CPU_FEATURES"):
        return False
    try:
        import llvmlite.binding as llvm

        feats = llvm.get_host_cpu_features()
    except Exception:  # pragma: no cover - llvmlite without host introspection
        return False
    if not (feats.get("avx512f") and feats.get("avx512bw")):
        return False
    env["NUMBA_CPU_FEATURES"] = feats.flatten() + ",-prefer-256-bit"
    return True
