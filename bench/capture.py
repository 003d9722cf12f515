"""Render speed of the synthetic camera, per scene, against exposure error.

For every scene, at 256x240 and 1000x1024, a short (0.5 ms) and a long
(20 ms) continuous exposure through the ``sim`` driver (float32 output, no
noise): frames/s, the time samples per pixel the adaptive quadrature used,
and its estimated error, beside the naive peer a user would write (a fixed
midpoint rule of the same scene's ``render`` with 64 samples per exposure,
what averaging a 3200 fps / 12800 fps render would give), with that peer's
error against our bounded result, in the same run.

    python bench/capture.py [--scenes grating,square] [--frames 3] [--large]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default=None, help="comma-separated scene names (default: all)")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--large", action="store_true", help="also 1000x1024 (slow for supersampled scenes)")
    ap.add_argument("--naive-samples", type=int, default=64)
    a = ap.parse_args()

    from tvtools.scenes import get_scene, list_scenes

    names = a.scenes.split(",") if a.scenes else [s.name for s in list_scenes()]
    sizes = [(256, 240)] + ([(1000, 1024)] if a.large else [])
    print(f"# bench/capture.py: {a.frames} frames per cell; {platform.machine()}, {os.cpu_count()} cores")
    print(f"{'scene':13} {'size':>9} {'exposure':>8} {'fps':>8} {'samples/px':>10} {'est. err':>9}"
          f" | {'naive fps':>9} {'naive err':>9} {'speed x':>8}")
    for name in names:
        for w, h in sizes:
            scene = get_scene(name, width=w, height=h)
            for exp in (0.5e-3, 20e-3):
                t0s = [1.5 + i * 0.04 for i in range(a.frames)]  # the fan holds 20 rev/s here
                t = time.perf_counter()
                ours, infos = [], []
                for t0 in t0s:
                    img, inf = scene.exposure(t0, t0 + exp, info=True)
                    ours.append(img)
                    infos.append(inf)
                dt = (time.perf_counter() - t) / a.frames
                n = a.naive_samples
                t = time.perf_counter()
                errs = []
                for t0, ref in zip(t0s, ours, strict=True):
                    ts = t0 + (np.arange(n) + 0.5) / n * exp
                    naive = np.mean([scene.render(tt) for tt in ts], axis=0)
                    errs.append(float(np.abs(naive - ref).max()))
                dn = (time.perf_counter() - t) / a.frames
                mean_samples = np.mean([i.mean_samples for i in infos])
                est = max(i.error for i in infos)
                print(f"{name:13} {w:>4}x{h:<4} {exp * 1e3:6.1f}ms {1 / dt:8.1f} {mean_samples:10.1f} {est:9.1e}"
                      f" | {1 / dn:9.1f} {max(errs):9.1e} {dn / dt:8.1f}", flush=True)


if __name__ == "__main__":
    main()
