"""The Fourier camera against its peers: runtime and error in one run.

1. The paper's configuration (000, Sec. 5): 240x256 at 500 Hz, W = 32,
   bands 0-8, one output every 10 frames (50 Hz). Ours (the sliding DFT:
   streaming through the ring buffer, frames copied in as the API's ``push``
   does; in memory with ``iter_stft``, the clip itself as the ring and 8
   outputs at a time in one reused buffer; ``stft``, one array of every
   output) beside numpy ``rfft`` of
   each window (the obvious peer) and scipy.fft with 2 workers. Error: the
   largest deviation from an exact long-double DFT over 64 pixels and every
   window, relative to the largest coefficient. Goal: >= 20,000 input
   frames/s.
2. 1000x1024 at 500 Hz, same transform. Goal: >= 2x real time (1000 frames/s).
3. Band-pass video (keep band 3 only, every input frame): ours (edit, at the
   input rate, Hann-weighted overlap-add) beside an Eulerian-video-
   magnification style ideal temporal band-pass (FFT of the whole clip, mask,
   inverse). Error against the input's known band-3 component.
4. Skip what the scene doesn't need: static-mover (sim camera), static tiles
   skipped vs every tile slid; the outputs compared.
5. Stability (``--stability`` or by default): the sliding recurrences over
   10^6 frames of a 16-pixel image against an exact DFT.

Input: numpy-generated frames for 1-3 (the scenes render far slower than the
transform runs: the fan takes ~0.1 s per 256x240 frame), uint16 (1, 3) and
uint8 (2): a static texture, four regions flickering at the centres of bands
2, 3, 5 and 7, a grating moving through the frame, and noise. The sim
camera's static-mover for 4.

Every timing table also gives each row's speed in units of a fixed in-memory
reference loop (float32 multiply-add over 64 MiB, ten passes) timed in the
same run, so that figures from runs on a loaded machine can be compared.

    python bench/fourier.py [--frames 1000] [--big-frames 300] [--repeat 3] [--no-stability] [--plot FILE.png]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import _plot  # noqa: E402  (bench/_plot.py: this script's folder is on sys.path)

from tvtools.fourier import SlidingDFT, edit, iter_stft, stft  # noqa: E402

FS, W, HOP, BANDS = 500.0, 32, 10, list(range(9))


def synthetic(T: int, H: int, Wd: int, dtype, seed: int = 0):
    """(frames, band3) : a textured scene with flickering regions at band
    centres (2, 3, 5, 7 of W = 32 at 500 Hz), a moving grating and noise;
    ``band3`` is the exact band-3 component (float64, (T, H, Wd)) for 3."""
    rng = np.random.default_rng(seed)
    top = 255 if dtype == np.uint8 else 65535
    base = 0.3 + 0.2 * rng.random((H, Wd))
    amp = np.zeros((4, H, Wd))
    for i in range(4):
        r0, c0 = (i // 2) * H // 2, (i % 2) * Wd // 2
        amp[i, r0 + H // 8 : r0 + 3 * H // 8, c0 + Wd // 8 : c0 + 3 * Wd // 8] = 0.1 + 0.02 * i
    phase = rng.uniform(0, 2 * np.pi, (4, H, Wd))
    ks = np.array([2, 3, 5, 7])
    xx = np.arange(Wd)[None, :]
    frames = np.empty((T, H, Wd), dtype)
    for t in range(T):
        v = base.copy()
        for i, k in enumerate(ks):
            v += amp[i] * np.cos(2 * np.pi * k * t / W + phase[i])
        band = slice(H // 2 - H // 16, H // 2 + H // 16)
        v[band] += 0.15 * np.sin(2 * np.pi * (xx - 200.0 * t / FS) / 24.0)
        v += rng.normal(0, 0.002, (H, Wd))
        frames[t] = np.clip(np.rint(v * top), 0, top).astype(dtype)
    tt = np.arange(T)[:, None, None]
    band3 = top * amp[1][None] * np.cos(2 * np.pi * 3 * tt / W + phase[1][None])
    return frames, band3


def exact_subset(frames, ends, pix):
    """Long-double DFT of every window at pixels ``pix`` (flat indices): (n_out, 9, len(pix))."""
    x = frames.reshape(len(frames), -1)[:, pix].astype(np.longdouble)
    pi = 4 * np.arctan(np.longdouble(1))
    ang = 2 * pi * ((np.arange(9)[:, None] * np.arange(W)[None, :]) % W) / W
    c, s = np.cos(ang), -np.sin(ang)
    out = np.empty((len(ends), 9, len(pix)), complex)
    for o, e in enumerate(ends):
        win = x[e - W + 1 : e + 1]
        out[o] = (c @ win).astype(float) + 1j * (s @ win).astype(float)
    return out


def best(fn, repeat):
    """The best wall time of ``repeat`` runs, and the last result."""
    t, _, out = best_cpu(fn, repeat)
    return t, out


def best_cpu(fn, repeat):
    """(best wall time, CPU time of that run (all threads), result) of ``repeat`` runs."""
    runs = []
    out = None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        runs.append((time.perf_counter() - t, time.process_time() - c))
    w, cpu = min(runs)
    return w, cpu, out


def reference_loop(repeat=3):
    """Seconds of a fixed in-memory workload (float32 ``y = 1.0001 x; y += x``
    over 64 MiB, ten passes; best of ``repeat``): the yardstick of the
    'per reference loop' columns."""
    x = np.ones(1 << 24, np.float32)
    y = np.empty_like(x)
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(10):
            np.multiply(x, 1.0001, out=y)
            y += x
        runs.append(time.perf_counter() - t)
    return min(runs)


def ours_memory(frames, tau=-1.0, precision="single"):
    """The in-memory API: one fresh result array for every window's coefficients."""
    return stft(frames, W, HOP, BANDS, static_threshold=tau, precision=precision)


def ours_streaming(frames, power=False, tau=-1.0, pix=None, precision="single", outputs=True):
    """As the command runs: frames copied a chunk at a time into the ring
    buffer, one output buffer reused; the outputs at samples ``pix`` (flat
    indices) are kept for the error check. ``outputs=False``: the state
    update alone (no window is output)."""
    T = len(frames)
    sd = SlidingDFT(frames.shape[1:], frames.dtype, window=W, bands=BANDS, static_threshold=tau, precision=precision)
    ends = list(range(W - 1, T, HOP)) if outputs else []
    buf = np.empty((sd.capacity // HOP + 2, len(BANDS)) + frames.shape[1:], np.float32 if power else np.complex64)
    kept, i = [], 0
    while i < T:
        k = min(sd.capacity - sd.pending, T - i)
        sd.push(frames[i : i + k])
        i += k
        e = [v for v in ends if sd.done <= v < sd.count]
        out = sd.process(e, power=power, out=buf)
        if pix is not None:
            kept.append(out.reshape(out.shape[0], out.shape[1], -1)[:, :, pix])
    return sd, kept


def ours_iter(frames, power=False, pix=None, precision="single", per_step=8):
    """The in-memory iteration (``iter_stft``): the clip itself as the ring, ``per_step`` outputs at a time
    into one reused buffer; the outputs at samples ``pix`` kept for the error check."""
    kept = []
    for _, c in iter_stft(frames, W, HOP, BANDS, static_threshold=-1.0, power=power, precision=precision,
                          per_step=per_step):
        if pix is not None:
            kept.append(c.reshape(c.shape[0], c.shape[1], -1)[:, :, pix])
    return kept


def numpy_rfft(frames, ends, workers=None):
    """numpy's (or scipy's, with workers) rfft of each window in float64, into reused buffers."""
    win = np.empty((W,) + frames.shape[1:])
    full = np.empty((W // 2 + 1,) + frames.shape[1:], complex)
    keep = []
    if workers:
        import scipy.fft
    for e in ends:
        np.copyto(win, frames[e - W + 1 : e + 1])
        if workers:
            full[...] = scipy.fft.rfft(win, axis=0, workers=workers)
        else:
            np.fft.rfft(win, axis=0, out=full)
        keep.append(full[:9].copy())
    return np.stack(keep)


def rel_error(coeffs, ends_idx, exact, pix):
    c = coeffs.reshape(coeffs.shape[0], 9, -1)[ends_idx][:, :, pix]
    return float(np.abs(c - exact).max() / np.abs(exact).max())


def table(rows, header):
    print("| " + " | ".join(header) + " |")
    print("| " + " | ".join("---" for _ in header) + " |")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()


def section_transform(T, H, Wd, dtype, repeat, peers_windows, label, t_ref):
    frames, _ = synthetic(T, H, Wd, dtype)
    ends = list(range(W - 1, T, HOP))
    rng = np.random.default_rng(1)
    pix = rng.choice(H * Wd, 64, replace=False)
    ours_iter(frames[: 2 * W])
    ours_iter(frames[: 2 * W], power=True)
    for precision in ("single", "double"):  # compile / load the kernels outside the timing
        ours_streaming(frames[: 2 * W], precision=precision)
        ours_streaming(frames[: 2 * W], power=True, precision=precision)
    exact = exact_subset(frames, ends, pix)
    rows = []
    for precision in ("single", "double"):
        t, cpu, (_, kept) = best_cpu(lambda p=precision: ours_streaming(frames, pix=pix, precision=p), repeat)
        e = float(np.abs(np.concatenate(kept) - exact).max() / np.abs(exact).max())
        rows.append((f"ours, streaming, {precision}: coefficients (complex64)", T / t, T / cpu, e))
        t, cpu, (_, kept) = best_cpu(lambda p=precision: ours_streaming(frames, power=True, pix=pix, precision=p),
                                     repeat)
        e = float(np.abs(np.concatenate(kept) - np.abs(exact) ** 2).max() / (np.abs(exact) ** 2).max())
        rows.append((f"ours, streaming, {precision}: band power only (power, maxfreq)", T / t, T / cpu, e))
        t, cpu, _ = best_cpu(lambda p=precision: ours_streaming(frames, precision=p, outputs=False), repeat)
        rows.append((f"ours, streaming, {precision}: state update only (no outputs)", T / t, T / cpu, float("nan")))
    for power in (False, True):
        t, cpu, kept = best_cpu(lambda pw=power: ours_iter(frames, power=pw, pix=pix), repeat)
        ref = np.abs(exact) ** 2 if power else exact
        e = float(np.abs(np.concatenate(kept) - ref).max() / np.abs(ref).max())
        rows.append((f"ours, in memory (iter_stft: the clip as the ring, 8 outputs at a time): "
                     f"{'band power' if power else 'coefficients'}", T / t, T / cpu, e))
    if T * H * Wd * 8 * 9 / HOP <= 1.2e9:
        t, cpu, spec = best_cpu(lambda: ours_memory(frames), max(1, repeat - 1))
        rows.append(("ours, in memory (stft, single: one fresh array of every output)", T / t, T / cpu,
                     rel_error(spec.coefficients, np.arange(len(ends)), exact, pix)))
        del spec
    nw = min(peers_windows, len(ends))
    for name, workers in (("numpy rfft per window (float64)", None), ("scipy.fft rfft per window, 2 workers", 2)):
        t, cpu, co = best_cpu(lambda workers=workers: numpy_rfft(frames, ends[:nw], workers), 1)
        rows.append((f"{name}; {nw} windows timed", nw * HOP / t, nw * HOP / cpu,
                     rel_error(co, np.arange(nw), exact[:nw], pix)))
    ref = rows[0][1]
    print(f"### {label}: {Wd}x{H} {np.dtype(dtype).name}, {T} frames at {FS:g} Hz, W={W}, bands 0-8, "
          f"hop {HOP} ({FS / HOP:g} Hz out)\n")
    table([(n, f"{fps:,.0f}", f"{fps / FS:.2f}x", f"{fps / ref:.3f}", f"{cfps:,.0f}", f"{fps * t_ref:,.0f}",
            "-" if e != e else f"{e:.1e}")
           for n, fps, cfps, e in rows],
          ["method", "input frames/s", "x real time", "speed vs ours", "frames per CPU-second",
           "frames per reference loop", "max rel. error"])
    print("Error: the largest deviation from a long-double DFT of the same windows at 64 random pixels, relative "
          "to the largest coefficient (power: to the largest power). 'frames per reference loop': input frames "
          f"processed in the time of the fixed reference loop ({1000 * t_ref:.0f} ms in this run).\n")
    return rows


def section_bandpass(T, H, Wd, repeat):
    frames, band3 = synthetic(T, H, Wd, np.uint16)
    gains = {k: (1.0 if k == 3 else 0.0) for k in range(W // 2 + 1)}
    edit(frames[:W], gains, W, 8, "hann", "input")  # compile
    t_ours, (y, _) = best(lambda: edit(frames, gains, W, 8, "hann", "input"), repeat)

    def evm():
        spec = np.fft.rfft(frames.astype(np.float64), axis=0)  # the whole clip in memory
        f = np.fft.rfftfreq(T, 1 / FS)
        lo, hi = (3 - 0.5) * FS / W, (3 + 0.5) * FS / W
        spec[(f < lo) | (f >= hi)] = 0
        return np.fft.irfft(spec, n=T, axis=0)

    t_evm, z = best(evm, 1)
    inner = slice(W, T - W)
    region = np.abs(band3).max(axis=0) > 0  # where the band-3 flicker is
    truth = band3[inner][:, region]
    rms = float(np.sqrt(np.mean(truth**2)))

    def errors(a):
        e_in = float(np.sqrt(np.mean((a[inner][:, region] - truth) ** 2)) / rms)
        e_out = float(np.sqrt(np.mean(a[inner][:, ~region] ** 2)) / rms)
        e_end = float(np.sqrt(np.mean((a[:W][:, region] - band3[:W][:, region]) ** 2)) / rms)
        return f"{e_in:.1e}", f"{e_out:.1e}", f"{e_end:.1e}"

    print(f"### Band-pass video (band 3 = {3 * FS / W:g} Hz only), {Wd}x{H} uint16, {T} frames\n")
    mem_evm = T * H * Wd * 16 / 2**20
    table([("ours: edit, gains 3=1 others 0, Hann overlap-add, hop 8", f"{T / t_ours:,.0f}", "1.000", *errors(y),
            f"{(W + 256) * H * Wd * 8 / 2**20:.0f} MiB (ring + state)"),
           ("EVM-style ideal band-pass (FFT of the whole clip)", f"{T / t_evm:,.0f}", f"{t_ours / t_evm:.3f}",
            *errors(z), f"{mem_evm:.0f} MiB (whole spectrum)")],
          ["method", "input frames/s", "speed vs ours", "error in the band-3 region", "leakage elsewhere",
           f"error, first {W} frames", "memory"])
    print("Errors: RMS, relative to the RMS of the true band-3 component, over frames W .. T-W unless stated; "
          "'leakage elsewhere' is what passes the filter outside the band-3 region (the moving grating's "
          "sidelobes).\n")


def section_static(repeat, n=600):
    from tvtools.drivers import open_camera

    cam = open_camera("sim", scene="static-mover", params={"width": 256, "height": 240}, dtype="uint16", fps=FS,
                      exposure=1.9e-3)
    frames = []
    with cam:
        cam.start()
        for f in cam.frames():
            frames.append(f.data)
            if len(frames) == n:
                break
    x = np.stack(frames)
    pix = np.arange(0, x[0].size, 7)
    runs = {("coef", -1.0): lambda: ours_streaming(x, tau=-1.0, pix=pix),
            ("coef", 0.0): lambda: ours_streaming(x, tau=0.0, pix=pix),
            ("power", -1.0): lambda: ours_streaming(x, power=True, tau=-1.0),
            ("power", 0.0): lambda: ours_streaming(x, power=True, tau=0.0)}
    for power in (False, True):  # compile and warm up
        ours_streaming(x[: 2 * W], power=power, tau=0.0)
    t = {k: float("inf") for k in runs}
    cpu = dict(t)
    got = {}
    for _ in range(repeat):  # interleaved: the machine's drift hits every configuration alike
        for k, fn in runs.items():
            t0, c0 = time.perf_counter(), time.process_time()
            got[k] = fn()
            t[k] = min(t[k], time.perf_counter() - t0)
            cpu[k] = min(cpu[k], time.process_time() - c0)
    (sd_skip, skip), (_, full) = got[("coef", 0.0)], got[("coef", -1.0)]
    a, b = np.concatenate(skip), np.concatenate(full)
    diff = float(np.abs(a - b).max() / np.abs(b).max())
    frac = sd_skip.stats["static"] / sd_skip.stats["tile_chunks"]
    print(f"### Static tiles skipped: static-mover (sim camera), 256x240 uint16, {n} frames, streaming "
          f"(best of {repeat}, interleaved)\n")
    rows = []
    for kind, label in (("coef", "coefficients"), ("power", "band power")):
        f, k = (kind, -1.0), (kind, 0.0)
        rows.append((f"every tile slid: {label}", f"{n / t[f]:,.0f}", "1.00", f"{n / cpu[f]:,.0f}", "1.00", "0 %",
                     "-"))
        rows.append((f"static tiles skipped (threshold 0: exact): {label}", f"{n / t[k]:,.0f}", f"{t[f] / t[k]:.2f}",
                     f"{n / cpu[k]:,.0f}", f"{cpu[f] / cpu[k]:.2f}", f"{100 * frac:.0f} %",
                     f"{diff:.1e}" if kind == "coef" else "-"))
    table(rows, ["method", "input frames/s", "speed-up", "frames/CPU-s", "CPU speed-up", "tile-chunks skipped",
                 "max rel. difference"])
    print("A skipped tile writes its DC (summed directly) and leaves its zero bands alone where the reused output "
          "buffer holds zeros already; the difference is over every 7th sample of every output.\n")


def section_stability(N=1_000_000):
    from tvtools.fourier import _kernels, reference

    rng = np.random.default_rng(0)
    x = rng.random((N, 16), dtype=np.float32)
    cps = np.array([9_999, 99_999, N - 1], np.int64)
    scale = np.abs(reference.drift_exact(x, W, 0, cps)).max()
    rows = []
    names = [("float32 textbook recurrence X = w^k (X + x[t] - x[t-W])", "drift_f32_recurrence"),
             ("float32 absolute-phase sum", "drift_f32_modulated"),
             ("float32 absolute-phase, Neumaier-compensated", "drift_f32_neumaier"),
             ("float64 absolute-phase, no re-anchoring", "drift_f64_modulated")]
    exact = reference.drift_exact(x, W, 3, cps)
    for label, name in names:
        fn = getattr(_kernels, name)
        got = fn(x, W, 3, cps)
        err = np.abs(got - exact).max(axis=1) / scale
        rows.append((label, *[f"{e:.1e}" for e in err]))
    # ours: float64 + exact re-anchoring every 65536 frames, through the real kernel (bin 3 only)
    sd = SlidingDFT((1, 16), np.float32, window=W, bands=[3], static_threshold=-1.0, chunk=4096, precision="double")
    errs, pos = [], 0
    for c in cps:
        while pos <= c:
            k = min(4096, c + 1 - pos)
            sd.push(x[pos : pos + k].reshape(k, 1, 16))
            pos += k
            sd.process([])
        errs.append(np.abs(sd.state_coefficients().reshape(16) - exact[len(errs)]).max() / scale)
    rows.append(("ours, double: float64 absolute-phase + exact re-anchoring every 65536",
                 *[f"{e:.1e}" for e in errs]))
    # ours, single: float32 state, groups of 8 frames, exact re-anchoring every 256 frames, through the real kernel
    sd = SlidingDFT((1, 16), np.float32, window=W, bands=[3], static_threshold=-1.0, chunk=4096, precision="single")
    errs, pos = [], 0
    for c in cps:
        while pos <= c:
            k = min(4096, c + 1 - pos)
            sd.push(x[pos : pos + k].reshape(k, 1, 16))
            pos += k
            sd.process([])
        errs.append(np.abs(sd.state_coefficients().reshape(16) - exact[len(errs)]).max() / scale)
    rows.append(("ours, single (default): float32, groups of 8, exact re-anchoring every 256",
                 *[f"{e:.1e}" for e in errs]))
    print(f"### Stability: bin 3 of W = {W}, 16 pixels of uniform [0, 1) noise, error relative to the "
          "largest coefficient\n")
    table(rows, ["recurrence", "after 10^4", "after 10^5", "after 10^6"])


def plot(path, tables, goals):
    """Input frames/s of every row of the transform tables as bars, one panel per frame size, the goal
    dashed (bench/_plot.py; the errors are in the tables)."""
    import _plot  # bench/_plot.py (this script's folder is on sys.path)

    panels = []
    for name, rows in tables.items():
        panels.append(_plot.bars_panel([(n, fps, n.startswith("ours")) for n, fps, _, _ in rows],
                                       "input frames/s (higher is better)", name, log=True, goal=goals.get(name)))
    _plot.plot_panels(panels, path, "tv-fourier: sliding temporal DFT, W = 32, bands 0-8, hop 10")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames of the 240x256 clip")
    ap.add_argument("--big-frames", type=int, default=300, help="frames of the 1000x1024 clip")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each timing (the best is kept)")
    ap.add_argument("--no-stability", action="store_true", help="skip the 10^6-frame stability table")
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    ap.add_argument("--sections", default="transform,bandpass,static,stability",
                    help="comma-separated subset of transform,bandpass,static,stability")
    _plot.add_plot_option(ap)
    a = ap.parse_args()
    _plot.check(a.plot)
    import numba

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}, numpy "
          f"{np.__version__}, numba {numba.__version__} ({numba.get_num_threads()} threads); "
          f"load average {os.getloadavg()[0]:.1f}\n")
    t_ref = reference_loop()
    print(f"reference loop (float32 multiply-add over 64 MiB, 10 passes): {1000 * t_ref:.0f} ms\n")
    if a.quick:
        rows = section_transform(200, 48, 64, np.uint16, 1, 5, "Paper configuration (quick: 64x48)", t_ref)
        section_bandpass(200, 24, 32, 1)
        if a.plot:
            plot(a.plot, {"quick 64x48": rows}, {})
        return 0
    sections = set(a.sections.split(","))
    if "transform" in sections:
        paper = section_transform(a.frames, 240, 256, np.uint16, a.repeat, 30, "Paper configuration", t_ref)
        big = section_transform(a.big_frames, 1000, 1024, np.uint8, max(1, a.repeat - 1), 3, "1 MPixel", t_ref)
        if a.plot:
            plot(a.plot, {"240x256 uint16": paper, "1000x1024 uint8": big},
                 {"240x256 uint16": 20_000.0, "1000x1024 uint8": 2 * FS})
    if "bandpass" in sections:
        section_bandpass(600, 120, 128, a.repeat)
    if "static" in sections:
        section_static(max(a.repeat, 5))
    if "stability" in sections and not a.no_stability:
        section_stability()
    return 0


if __name__ == "__main__":
    sys.exit(main())
