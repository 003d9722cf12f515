"""tv-fourier's streaming band power with 1 and 2 threads, under GNU OpenMP's
default barrier spin and under tvtools' short one (``GOMP_SPINCOUNT=1000``,
tvtools/openmp.py). Each configuration runs in a fresh process (the setting
only takes effect before OpenMP starts its threads). Run it on a busy machine
too: the long spin only hurts when the cores are shared.

    python bench/openmp_spin.py [--frames 600]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

from _plot import add_plot_option, check, plot_bars

CHILD = r"""
import sys, time
sys.path.insert(0, "bench")
import numba, numpy as np
import fourier as B
th, size, T = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
numba.set_num_threads(th)
H, W, dt = ((240, 256, np.uint16) if size == "small" else (1000, 1024, np.uint8))
frames, _ = B.synthetic(T, H, W, dt)
B.ours_streaming(frames[:64], power=True)
best, _ = B.best(lambda: B.ours_streaming(frames, power=True), 3)
print(T / best)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600, help="frames of the 240x256 clip (1000x1024: a sixth)")
    add_plot_option(ap)
    a, _ = ap.parse_known_args()
    check(a.plot)
    rows = []
    os.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    base = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    print(f"load average at the start: {os.getloadavg()[0]:.1f}")
    print("| size | threads | default spin, frames/s | GOMP_SPINCOUNT=1000, frames/s | short / default |")
    print("| --- | --- | --- | --- | --- |")
    for size, T in (("240x256", a.frames), ("1000x1024", max(a.frames // 6, 40))):
        for th in (1, 2):
            fps = []
            # the default row: tvtools' modules would set the short spin at import unless the user chose, so it
            # sets OMP_WAIT_POLICY empty (libgomp then keeps its default; quiet_spin leaves a user's choice alone)
            for env in ({"OMP_WAIT_POLICY": ""}, {"GOMP_SPINCOUNT": "1000"}):
                r = subprocess.run([sys.executable, "-c", CHILD, str(th), "small" if size == "240x256" else "big",
                                    str(T)], env={**base, **env}, capture_output=True, text=True, timeout=600)
                if r.returncode:
                    print(r.stderr, file=sys.stderr)
                    return 1
                fps.append(float(r.stdout.strip().splitlines()[-1]))
            print(f"| {size} | {th} | {fps[0]:,.0f} | {fps[1]:,.0f} | {fps[1] / fps[0]:.2f} |")
            rows += [(f"{size}, {th} thr, default spin", fps[0], False), (f"{size}, {th} thr, short spin", fps[1], True)]
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    if a.plot:
        plot_bars(rows, "input frames/s (band power, best of 3)", a.plot,
                  "tv-fourier streaming: OpenMP's default barrier spin against tvtools' short one", log=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
