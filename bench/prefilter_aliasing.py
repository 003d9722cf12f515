"""Temporal aliasing and reconstruction error of every pre-filter against
the scenes' ground truth (paper 000, Sec. 3 and 4.3).

For each scene the continuous signal s(t) is sampled 32 times per output
period (as the paper discretises its star experiment): the ``grating``
through its closed-form exposures, the ``star`` and the ``fan`` (spinning up
from rest through the whole wagon-wheel range) as instantaneous renders,
which tv-prefilter treats as standing for the time half-way to their
neighbours (the midpoint rule). Every kernel then filters that stream to the
output rate (60 frames/s; 30 for the star), and:

* error: the display's reconstruction s~(t) = sum_k c_k r((t - tau_k)/T)
  (Eq. 3.3) against s(t) on the fine grid, RMS over pixels and times away
  from the clip's ends, in units of white, for the display kernels box
  (zero-order hold), linear, cubic B-spline and transient (Eq. 3.6);
* aliasing: the energy that lands below the output Nyquist frequency f_N
  from above it -- the filter applied to s_hp (s with everything below f_N
  removed by an FFT along time), whose samples all land below f_N -- per
  sample, relative to the signal's AC energy, in dB (0 dB: all of it);
* fan: the apparent rotation between consecutive output frames (circular
  cross-correlation of the blades' angular profile, within +-60 degrees, the
  3-blade symmetry) against the true one: '+' forward, '-' backwards (the
  wagon-wheel effect), '.' no angular structure left (blurred to a disc).
  Point and box sampling run backwards while the fan spins up; Mitchell
  should not.

Finally the paper's claim is checked: for each display, its L2-optimal
pre-filter (``optimal`` with that ``--display``) gives the lowest
reconstruction error among all kernels.

    python bench/prefilter_aliasing.py [--quick] [--plot prefilter_aliasing.png]

The plot: per scene, each kernel's aliased energy against its reconstruction error on a box
(zero-order hold) display; the shutters a camera offers (point, halfbox, fullbox) are the peers.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np
from _plot import add_plot_option, check, plot_panels, scatter_panel

from tvtools.prefilter.wagonwheel import fan_directions

STEPS = 32  # fine samples per output period
OPT = "optimal:tol=1e-4|"  # duals truncated where |b_l| < 1e-4 b_0 (the cubic's still spans +-15 periods)
KERNELS = ["point", "halfbox", "fullbox", "triangle", "gaussian:sigma=0.5", "mitchell", "sinc", "npr",
           "strobe:pulses=3,width=0.05", OPT + "box", OPT + "linear", OPT + "bspline:n=3", OPT + "transient:alpha=5"]
DISPLAYS = ["box", "linear", "bspline:n=3", "transient:alpha=5"]
OPTIMAL_FOR = {d: OPT + d for d in DISPLAYS}


def fine_signal(name: str, rate: float, duration: float, size: tuple[int, int]):
    """(t, s): fine sample times (n,) and the scene there (n, H, W) float32."""
    from tvtools.scenes import get_scene

    dt = 1.0 / (rate * STEPS)
    n = int(round(duration / dt))
    t = (np.arange(n) + 0.5) * dt
    w, h = size
    if name == "grating":
        sc = get_scene("grating", width=w, height=h, speed=41.0 * 16)  # 41 Hz per pixel: above 30 Hz Nyquist
        s = np.stack([sc.exposure(a - dt / 2, a + dt / 2) for a in t]).astype(np.float32)
    elif name == "star":
        sc = get_scene("star", width=w, height=h, rps=1.5)
        s = sc.render_many(t).astype(np.float32)
    else:
        sc = get_scene("fan", width=w, height=h, rest=0.3, up=1.2, hold=0.5)
        s = np.concatenate([sc.render_many(t[i:i + 256]) for i in range(0, n, 256)]).astype(np.float32)
    return sc, t, s


def run_kernel(spec: str, t: np.ndarray, s: np.ndarray, rate: float):
    from tvtools.frames import FrameMeta, StreamHeader
    from tvtools.prefilter import Prefilter

    kernel, _, display = spec.partition("|")
    h = StreamHeader.for_array(s[0], fps=rate * STEPS)
    pf = Prefilter(h, rate, kernel, display=display or None, drop_taps=1e-6)
    outs = []
    for i in range(len(t)):
        outs.extend(pf.push(s[i], FrameMeta(index=i, t_start=float(t[i]), t_end=float(t[i]))))
    outs.extend(pf.finish())
    c = np.stack([o.data for o in outs]).astype(np.float64)
    taus = np.array([o.meta.tags["t_center"] for o in outs])
    return c, taus


def reconstruction_error(c, taus, r, t, s, period, keep):
    """RMS of s~ - s over the fine times ``keep`` (the same window for every kernel)."""
    from tvtools.prefilter import reconstruct

    rec = reconstruct(c, taus, r, t[keep], period)
    return float(np.sqrt(np.mean((rec - s[keep]) ** 2)))


def widest_support(rate: float) -> float:
    """Seconds: the largest |support end| of all kernels and displays (sets the common evaluation window)."""
    from tvtools.prefilter import get_kernel, parse_display

    ext = [max(-k.lo, k.hi) for k in (get_kernel(*spec.split("|")) if "|" in spec else get_kernel(spec)
                                      for spec in KERNELS)]
    ext += [max(-r.lo, r.hi) for r in (parse_display(d) for d in DISPLAYS)]
    return max(ext) / rate


def highpass(s: np.ndarray, t: np.ndarray, f_cut: float) -> np.ndarray:
    """s with every temporal frequency below f_cut removed (FFT along time)."""
    dt = t[1] - t[0]
    S = np.fft.rfft(s.astype(np.float64), axis=0)
    f = np.fft.rfftfreq(len(t), dt)
    S[f < f_cut] = 0
    return np.fft.irfft(S, n=len(t), axis=0).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller frames, shorter clips")
    add_plot_option(ap)
    a, _ = ap.parse_known_args()
    check(a.plot)
    panels = []
    from tvtools.prefilter import parse_display

    sz = (48, 45) if a.quick else (80, 75)
    scenes = [("grating", 60.0, 2.5, (32, 2)), ("star", 30.0, 3.0, sz), ("fan", 60.0, 2.0, sz)]
    displays = {d: parse_display(d) for d in DISPLAYS}
    print(f"# bench/prefilter_aliasing.py: {STEPS} fine samples per output period; errors RMS in units of white; "
          f"{platform.machine()}, {os.cpu_count()} cores")
    claims = []
    fan_rows = {}
    for name, rate, duration, size in scenes:
        t0 = time.perf_counter()
        scene, t, s = fine_signal(name, rate, duration, size)
        s_hp = highpass(s, t, rate / 2)
        render_s = time.perf_counter() - t0
        T = 1 / rate
        # one evaluation window for every kernel: away from the ends by the widest support and 0.1 s
        # (FFT wrap-around of the high-pass)
        edge = widest_support(rate) + 0.1
        keep = (t > t[0] + edge) & (t < t[-1] - edge)
        print(f"\n## {name}: {size[0]}x{size[1]}, {len(t)} samples at {rate * STEPS:g} Hz -> {rate:g} frames/s "
              f"(Nyquist {rate / 2:g} Hz; signal made in {render_s:.1f} s)")
        head = f"{'kernel':40} {'aliasing':>9} " + " ".join(f"{'err ' + d.split(':')[0][:9]:>14}" for d in DISPLAYS)
        print(head)
        errs = {}
        points = []
        for spec in KERNELS:
            c, taus = run_kernel(spec, t, s, rate)
            c_hp, _ = run_kernel(spec, t, s_hp, rate)
            # energy per sample landing below Nyquist from above it, relative to the signal's AC energy
            inner = (taus > t[0] + edge) & (taus < t[-1] - edge)
            alias = float(np.mean(c_hp[inner] ** 2) / np.mean((s[keep] - s[keep].mean(axis=0)) ** 2))
            row = {d: reconstruction_error(c, taus, r, t, s, T, keep) for d, r in displays.items()}
            errs[spec] = row
            label = spec.replace("|", " for ")
            points.append((label.replace(OPT.rstrip("|") + " for ", "optimal for "), max(alias, 1e-12), row["box"],
                           spec not in ("point", "halfbox", "fullbox")))
            print(f"{label:40} {10 * math.log10(max(alias, 1e-12)):7.1f}dB "
                  + " ".join(f"{row[d]:14.5f}" for d in DISPLAYS))
            if name == "fan":
                chars, back = fan_directions(c, taus, scene)
                pad = int(round((taus[0] - t[0]) * rate))  # align the strings on output time
                fan_rows[label] = (" " * pad + chars, back)
        panels.append(scatter_panel(points, "aliased energy / AC energy (lower is better)",
                                    "RMS error, box display (units of white)",
                                    f"{name}: {rate:g} frames/s, {size[0]}x{size[1]}"))
        for d in DISPLAYS:
            best = min(errs, key=lambda k: errs[k][d])
            opt = OPTIMAL_FOR[d]
            holds = errs[opt][d] <= errs[best][d] * (1 + 1e-6)
            claims.append((name, d, opt, best, errs[opt][d], errs[best][d], holds))
    print("\n## fan, apparent rotation per output step, one column per 1/60 s (+ forward, - backwards: wagon "
          "wheel, . blurred to a disc, = no shift, 0 at rest)")
    for label, (chars, back) in fan_rows.items():
        print(f"{label:40} backwards {back:3d}  {chars}")
    print("\n## claim (000 Sec. 3.2-3.3): for each display, its L2-optimal pre-filter has the lowest error")
    for name, d, _opt, best, e_opt, e_best, holds in claims:
        verdict = "holds" if holds else f"fails: {best.replace('|', ' for ')} is lower ({e_best:.5f})"
        print(f"{name:8} display {d:18} optimal {e_opt:.5f}  {verdict}")
    if a.plot:
        plot_panels(panels, a.plot, "Temporal pre-filters (000): aliasing against reconstruction error; "
                    "stars: tv-prefilter's kernels, circles: a camera's shutters (point, halfbox, fullbox)",
                    columns=3)


if __name__ == "__main__":
    main()
