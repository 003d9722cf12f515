"""Coded sampling against box and point sampling (002 Sec. 3.1, Fig. 4), and speed.

1. 002's experiment: N = 15 cameras simulated from a high-speed stream,
   Gaussian noise sigma = 0.1 on each camera frame u (the paper's model,
   intensities in [0, 1]), coded sampling (the 15 x 15 S-matrix) against box
   sampling; then N = 4 with the codes 0011,0101,1001,1110 against box and
   point. Streams: the real 600 fps clip ../shared/data/highspeed_video/
   mit_vidmag/guitar.mp4 (Rec. 709 luma of the decoded values, taken as
   linear; first 300 frames) when present, and the synthetic ``droplets``
   scene (002 used marbles falling into water) rendered by the ``sim``
   driver at 500 fps, 96x72 px (rendering droplets is slow, so the size is
   small). Box sampling is reconstructed two ways: our streaming
   sliding-window least squares (window K = 8 frame times, lambda = 0:
   minimum norm, "without regularisation", and the default lambda = 0.05),
   and 002's square NK x NK system (Eq. 5, the sub-frames after the K frame
   times taken as known; K = 6 here) solved exactly, whose MSE is sigma^2
   F_box. MSE is against the high-speed ground truth; the ratio is box over
   coded (002: 32x, 15 dB for N = 15).
2. Exhaustive N = 4 code search: ours (Numba, symmetry pruning; warm, and
   a fresh process including Numba's cache load) beside a naive numpy loop
   over all 2^16 matrices and a batched numpy evaluation. Goal <= 0.05 s.
3. Reconstruction throughput at 1000 x 1024 (float32 camera frames ->
   float32 sub-frames) for N = 4 and 15: ours (Numba kernel, units folded
   into the matrix) beside ``np.einsum`` of the inverse and a BLAS matmul,
   same run, same data; max |difference| reported.

    python bench/codedsr.py [--quick] [--repeat 5] [--plot codedsr.png]
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import time

import numpy as np
from _plot import add_plot_option, bars_panel, check, plot_panels

ROOT = pathlib.Path(__file__).resolve().parents[1]
GUITAR = ROOT.parent / "shared" / "data" / "highspeed_video" / "mit_vidmag" / "guitar.mp4"
CODES4 = ["0011", "0101", "1001", "1110"]
SIGMA = 0.1


def db(x):
    return 10 * math.log10(x)


# -- streams -------------------------------------------------------------------------

def guitar_stream(n_frames: int):
    from tvtools.frames import open_reader

    out = []
    with open_reader(str(GUITAR), fps=600) as r:
        for f in r:
            rgb = f.data.astype(np.float32) / 255.0
            out.append(rgb @ np.array([0.2126, 0.7152, 0.0722], np.float32))
            if len(out) == n_frames:
                break
    return np.stack(out), 600.0


def droplets_stream(n_frames: int, size=(96, 72)):
    from tvtools.drivers import open_camera

    cam = open_camera("sim", scene="droplets", params=dict(width=size[0], height=size[1]), dtype="float32",
                      fps=500.0, frames=n_frames)
    with cam:
        cam.start()
        return np.stack([f.data for f in cam.frames()]), 500.0


# -- the experiment --------------------------------------------------------------------

def coded_mse(hs, fps, codes, seed):
    from tvtools.codedsr.reconstruct import CameraUnits, CodedSolver
    from tvtools.codedsr.simulate import simulate

    n = len(codes)
    _, frames, info = simulate(hs, fps, codes=codes, sigma=SIGMA, seed=seed)
    solver = CodedSolver(codes, [CameraUnits(0.0, 1.0, info.u_scale)] * n)
    out = np.concatenate([solver.solve([f.data for f in frames[b * n:(b + 1) * n]], [1.0] * n)
                          for b in range(len(frames) // n)])
    return float(np.mean((out.astype(np.float64) - hs[:len(out)]) ** 2)), solver.F


def box_window_mse(hs, fps, n, window, lam, seed):
    from tvtools.codedsr.reconstruct import BoxSolver
    from tvtools.codedsr.simulate import simulate

    _, frames, info = simulate(hs, fps, program="box", cameras=n, sigma=SIGMA, seed=seed)
    solver = BoxSolver(n, window, lam)
    outs = {}
    for m, f in enumerate(frames):
        for b, s in solver.add(m, f.data * np.float32(info.u_scale)):
            outs[b] = s
    for b, s in solver.finish():
        outs[b] = s
    out = np.concatenate([outs[b] for b in sorted(outs)])
    return float(np.mean((out.astype(np.float64) - hs[:len(out)]) ** 2)), solver.cond


def box_square_mse(hs, n, k, seed):
    """002 Eq. 5: u = A s + n with the square NK x NK box matrix per chunk of
    K frame times, solved by A^-1 (numpy)."""
    from tvtools.codedsr.matrices import box_matrix

    rng = np.random.default_rng(seed)
    a = box_matrix(n, k)
    ainv = np.linalg.inv(a)
    err, count = 0.0, 0
    chunk = n * k
    for c0 in range(0, len(hs) - chunk + 1, chunk):
        s = hs[c0:c0 + chunk].reshape(chunk, -1).astype(np.float64)
        u = a @ s + rng.normal(0.0, SIGMA, size=s.shape)
        err += float(np.sum((ainv @ u - s) ** 2))
        count += s.size
    return err / count, float(np.trace(np.linalg.inv(a.T @ a)) / chunk)


def experiment(name, hs, fps, rows):
    from tvtools.codedsr import matrices, search

    s15 = matrices.matrix_to_codes(search.smatrix(15))
    for n, codes in ((15, s15), (4, CODES4)):
        use = hs[: (len(hs) // (n * 6)) * n * 6]  # whole chunks of 6 frame times for the square system
        t0 = time.perf_counter()
        c_mse, f = coded_mse(use, fps, codes, seed=1)
        t_coded = time.perf_counter() - t0
        label = "S-matrix" if n == 15 else ",".join(codes)
        rows.append((name, n, f"coded {label}", c_mse, SIGMA**2 * f, 1.0, t_coded))
        if n == 4:
            p_mse, pf = coded_mse(use, fps, ["1000", "0100", "0010", "0001"], seed=2)
            rows.append((name, n, "point (interleaved, 1/N exposure)", p_mse, SIGMA**2 * pf, p_mse / c_mse, 0.0))
        for lam in (0.0, 0.05):
            t0 = time.perf_counter()
            b_mse, cond = box_window_mse(use, fps, n, 8, lam, seed=3)
            what = "minimum norm" if lam == 0 else f"lambda {lam:g}, cond {cond:.3g}"
            rows.append((name, n, f"box, sliding window K=8, {what}", b_mse, None, b_mse / c_mse,
                         time.perf_counter() - t0))
        b_mse, fb = box_square_mse(use, n, 6, seed=4)
        rows.append((name, n, "box, 002 square NK x NK system, K=6", b_mse, SIGMA**2 * fb, b_mse / c_mse, 0.0))


# -- search speed -------------------------------------------------------------------------

def naive_numpy_search():
    best = math.inf
    for code in range(1 << 16):
        c = np.array([(code >> b) & 1 for b in range(16)], float).reshape(4, 4)
        if (c.sum(axis=1) < 2).any():
            continue
        g = c.T @ c
        if abs(np.linalg.det(g)) < 1e-9:
            continue
        best = min(best, np.trace(np.linalg.inv(g)) / 4)
    return best


def search_speed(repeat):
    from tvtools.codedsr import search

    search.exhaustive(4)  # load the kernel
    warm = []
    for _ in range(max(repeat, 20)):
        t0 = time.perf_counter()
        r = search.exhaustive(4)
        warm.append(time.perf_counter() - t0)
    code = "import time; t=time.perf_counter(); from tvtools.codedsr import search; search.exhaustive(4); " \
           "print(time.perf_counter()-t)"
    fresh = statistics.median(float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                                   check=True).stdout) for _ in range(3))
    t0 = time.perf_counter()
    naive = naive_numpy_search()
    t_naive = time.perf_counter() - t0
    batch = []
    for _ in range(3):
        t0 = time.perf_counter()
        bb, _ = search.exhaustive_numpy(4, 2)
        batch.append(time.perf_counter() - t0)
    assert abs(naive - r.F) < 1e-12 and abs(bb - r.F) < 1e-12
    return {"ours (warm)": statistics.median(warm), "ours (fresh process, incl. numba cache load)": fresh,
            "numpy, naive loop over 2^16": t_naive, "numpy, batched over 2^16": statistics.median(batch)}, r


# -- reconstruction throughput --------------------------------------------------------------

def throughput(repeat, shape=(1000, 1024)):
    from tvtools.codedsr import matrices, search
    from tvtools.codedsr.reconstruct import CameraUnits, CodedSolver

    out = []
    rng = np.random.default_rng(0)
    for n, codes in ((4, CODES4), (15, matrices.matrix_to_codes(search.smatrix(15)))):
        cams = [rng.random(shape, dtype=np.float32) for _ in range(n)]
        solver = CodedSolver(codes, [CameraUnits(0.0, 1.0, 1.0)] * n)
        cinv = solver.cinv.astype(np.float32)
        stack = np.stack(cams)
        ours = solver.solve(cams, [1.0] * n)  # compile / warm
        ref = np.einsum("ji,ihw->jhw", cinv, stack)
        diff = float(np.abs(ours - ref).max())
        t = {"ours": [], "einsum": [], "matmul": []}
        for _ in range(repeat):
            t0 = time.perf_counter()
            solver.solve(cams, [1.0] * n)
            t["ours"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            np.einsum("ji,ihw->jhw", cinv, np.stack(cams))
            t["einsum"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            (cinv @ np.stack(cams).reshape(n, -1)).reshape((n,) + shape)
            t["matmul"].append(time.perf_counter() - t0)
        med = {k: statistics.median(v) for k, v in t.items()}
        out.append((n, {k: n / v for k, v in med.items()}, diff))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer frames (a smoke run)")
    ap.add_argument("--repeat", type=int, default=5)
    add_plot_option(ap)
    a = ap.parse_args()
    check(a.plot)
    print(f"# bench/codedsr.py: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}; sigma = {SIGMA} on u")

    rows = []
    streams = []
    if GUITAR.exists():
        t0 = time.perf_counter()
        hs, fps = guitar_stream(180 if a.quick else 300)
        streams.append((f"guitar.mp4 {hs.shape[2]}x{hs.shape[1]} @600fps, {len(hs)} frames", hs, fps,
                        time.perf_counter() - t0))
    else:
        print("# ../shared/data/highspeed_video/mit_vidmag/guitar.mp4 absent: real clip skipped")
    t0 = time.perf_counter()
    hs, fps = droplets_stream(90 if a.quick else 180)
    streams.append((f"droplets 96x72 @500fps, {len(hs)} frames", hs, fps, time.perf_counter() - t0))
    for name, hs, fps, t_load in streams:
        print(f"# {name}: loaded/rendered in {t_load:.1f} s")
        experiment(name, hs, fps, rows)

    print("\n## 1. Reconstruction MSE against the high-speed ground truth (sigma = 0.1 on u)\n")
    print("| stream | N | sampling | MSE | sigma^2 F | MSE / coded | dB |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: |")
    for name, n, what, mse, pred, ratio, _ in rows:
        p = f"{pred:.5f}" if pred is not None else ""
        print(f"| {name} | {n} | {what} | {mse:.5f} | {p} | {ratio:.2f}x | {db(ratio):+.1f} |")

    print("\n## 2. Exhaustive N = 4 code search (F = 0.6944, -1.58 dB)\n")
    mse_bars = [(f"{name.split()[0]} N={n}: {what}", mse, what.startswith("coded"), f"{name.split()[0]}, N = {n}")
                for name, n, what, mse, *_ in rows]
    times, r = search_speed(a.repeat)
    base = times["ours (warm)"]
    print(f"ours: {r.visited} matrices visited for the {r.represents} with >= 2 ones per row (of 2^16)\n")
    print("| search | seconds | vs ours (warm) |")
    print("| --- | ---: | ---: |")
    for k, v in times.items():
        print(f"| {k} | {v:.5f} | {v / base:.0f}x |")

    print("\n## 3. Reconstruction throughput, 1000x1024 float32, output frames/s (median of "
          f"{a.repeat})\n")
    print("| N | ours (Numba) | np.einsum of C^-1 | BLAS matmul | ours / einsum | ours / matmul | max diff |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    tp_bars = []
    for n, fps_, diff in throughput(a.repeat):
        tp_bars += [(f"N={n} {k}", v, k == "ours", f"N = {n}") for k, v in fps_.items()]
        print(f"| {n} | {fps_['ours']:.0f} | {fps_['einsum']:.0f} | {fps_['matmul']:.0f} | "
              f"{fps_['ours'] / fps_['einsum']:.1f}x | {fps_['ours'] / fps_['matmul']:.1f}x | {diff:.1e} |")
    if a.plot:
        plot_panels([bars_panel(mse_bars, "reconstruction MSE against the high-speed truth (lower is better)",
                                f"1. coded against box and point sampling, sigma = {SIGMA}", log=True),
                     bars_panel([(k, v, k.startswith("ours")) for k, v in times.items()],
                                "seconds (lower is better)", "2. exhaustive N = 4 code search", log=True),
                     bars_panel(tp_bars, "output frames/s at 1000x1024 (higher is better)",
                                "3. reconstruction throughput", log=True)],
                    a.plot, "tv-codedsr: coded sampling (002) and its speed, ours beside the peers", columns=1)


if __name__ == "__main__":
    main()
