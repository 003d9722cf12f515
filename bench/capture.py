"""Render speed of the synthetic camera, per scene, against exposure error.

For every scene, at 256x240 (and 1000x1024 with --large), continuous exposures of each length of
``--exposures`` starting at t = 1.5 s (the fan holds 20 rev/s there): frames/s of the scene's
exposure with the fast paths (tvtools.scenes.rigid, the droplets kernel), the time samples per pixel
and the estimated error; beside, in the same run,

* the generic adaptive Romberg path of the same scene (``scene._fast = False``, what every scene
  used before the fast paths; the reference they are tested against) and the speed-up over it;
* the naive peer a user would write: a fixed midpoint rule of the scene's ``render`` with
  ``--naive-samples`` samples per exposure, and that peer's error against our bounded result.

The first exposure of each scene is not timed (it builds the scene's tables and, the very first
time, compiles the Numba kernels: about 15 s, then cached).

    OPENBLAS_NUM_THREADS=1 python bench/capture.py [--scenes fan,star] [--frames 3] [--exposures 1.9ms,20ms]
        [--plot capture.png]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from _plot import add_plot_option, check, plot_runtime_vs_error


def _timed(fn, t0s):
    t = time.perf_counter()
    out = [fn(t0) for t0 in t0s]
    return out, (time.perf_counter() - t) / len(t0s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default=None, help="comma-separated scene names (default: all)")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--exposures", default="0.5ms,1.9ms,20ms", help="comma-separated exposure lengths")
    ap.add_argument("--large", action="store_true", help="also 1000x1024 (slow for supersampled scenes)")
    ap.add_argument("--naive-samples", type=int, default=64)
    ap.add_argument("--no-romberg", action="store_true", help="skip the generic Romberg path (slow at 20 ms)")
    ap.add_argument("--no-naive", action="store_true", help="skip the naive peer")
    add_plot_option(ap)
    a = ap.parse_args()
    check(a.plot)
    points = []  # (label, seconds per frame, error, ours, scene) for --plot

    from tvtools.scenes import get_scene, list_scenes, parse_duration

    names = a.scenes.split(",") if a.scenes else [s.name for s in list_scenes()]
    exposures = [parse_duration(e) for e in a.exposures.split(",")]
    sizes = [(256, 240)] + ([(1000, 1024)] if a.large else [])
    print(f"# bench/capture.py: {a.frames} frames per cell, exposures from t = 1.5 s; {platform.machine()}, "
          f"{os.cpu_count()} cores, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"{'scene':13} {'size':>9} {'exposure':>8} {'fps':>8} {'samples/px':>10} {'est. err':>9}"
          f" | {'romberg fps':>11} {'samples/px':>10} {'speed x':>8} | {'naive fps':>9} {'naive err':>9} {'speed x':>8}")
    for name in names:
        for w, h in sizes:
            scene = get_scene(name, width=w, height=h)
            scene.exposure(1.5, 1.5 + 1e-4)  # tables, kernels (not timed)
            for exp in exposures:
                t0s = [1.5 + i * 0.04 for i in range(a.frames)]  # the fan holds 20 rev/s here
                res, dt = _timed(lambda t0, s=scene, e=exp: s.exposure(t0, t0 + e, info=True), t0s)
                ours = [r[0] for r in res]
                infos = [r[1] for r in res]
                points.append((f"{name} {exp * 1e3:g} ms", dt, max(i.error for i in infos), True, name))
                line = (f"{name:13} {w:>4}x{h:<4} {exp * 1e3:6.1f}ms {1 / dt:8.1f} "
                        f"{np.mean([i.mean_samples for i in infos]):10.1f} {max(i.error for i in infos):9.1e}")
                if a.no_romberg:
                    line += f" | {'-':>11} {'-':>10} {'-':>8}"
                else:
                    scene._fast = False
                    try:
                        rres, dr = _timed(lambda t0, s=scene, e=exp: s.exposure(t0, t0 + e, info=True), t0s)
                    finally:
                        scene._fast = True
                    points.append((f"{name} {exp * 1e3:g} ms romberg", dr, max(r[1].error for r in rres), False,
                                   name))
                    line += (f" | {1 / dr:11.2f} {np.mean([r[1].mean_samples for r in rres]):10.1f} "
                             f"{dr / dt:8.1f}")
                if a.no_naive:
                    line += f" | {'-':>9} {'-':>9} {'-':>8}"
                else:
                    n = a.naive_samples
                    t = time.perf_counter()
                    errs = []
                    for t0, ref in zip(t0s, ours, strict=True):
                        ts = t0 + (np.arange(n) + 0.5) / n * exp
                        naive = np.mean([scene.render(tt) for tt in ts], axis=0)
                        errs.append(float(np.abs(naive - ref).max()))
                    dn = (time.perf_counter() - t) / a.frames
                    line += f" | {1 / dn:9.1f} {max(errs):9.1e} {dn / dt:8.1f}"
                    points.append((f"{name} {exp * 1e3:g} ms naive", dn, max(errs), False, name))
                print(line, flush=True)
    if a.plot:
        plot_runtime_vs_error(points, "seconds per frame (lower is better)", "exposure error (units of white)",
                              a.plot, "Synthetic camera: ours (fast paths) beside the generic Romberg path "
                              f"and a naive {a.naive_samples}-sample midpoint rule. Error: ours and Romberg "
                              "estimated, naive against ours")


if __name__ == "__main__":
    main()
