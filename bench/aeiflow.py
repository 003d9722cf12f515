"""tv-aeiflow against the two-frame peers, runtime against error, one run.

Sections (``--sections``, default all):

* ``scenes``: the synthetic scenes of 001 (square, translate, windmill,
  fence), ``--seeds`` texture draws each. AEI gets I1 = the sharp frame at
  t0, B = the exposure over [t0, t0 + unit], I2 = the sharp frame at
  t0 + unit (the paper's setup, no gaps); every two-frame peer gets I1 and
  I2 (OpenCV DualTVL1 with pyramid factor 0.5, OpenCV DIS medium and
  DeepFlow, scikit-image TV-L1, our own --mode tvl1), and OpenCV DualTVL1
  once more with the sharp midpoint frame (flows I1 -> I1.5 -> I2
  concatenated, what the paper's peers got). Errors against
  ``scene.flow(t0, t0 + unit)``: mean angular error (deg) / mean endpoint
  error (px) over all pixels, the non-occluded ones and the occluded ones
  (``scene.occlusion``), mean over the draws; seconds per field.
* ``camera``: square through the ``sim`` driver's ``alternate`` program
  (Flea2 timing: gaps from the metadata, 0.76 and 0.09 long exposures).
* ``interp``: SSD against the scene's true frames at t = 0.25, 0.5, 0.75
  of Eq. 9 with the occlusion times and of the blend without them.
* ``skip``: the same solve with and without early stopping and tile
  skipping, on a scene that is mostly static and on square.
* ``speed``: a 225x320 AEI field per preset, 1 and 2 threads.
* ``middlebury``: two-frame mode on Grove2, Hydrangea, RubberWhale, Venus
  (../shared/data/middlebury_flow) beside the peers: MEE over known
  pixels, seconds per pair.

Ratios are ours / peer in the same run. Renders are cached in
``bench-out/aeiflow-cache``.

    python bench/aeiflow.py [--seeds 5] [--sections scenes,interp,...] [--threads 2] [--plot aeiflow.png]

The plot (``--plot``): seconds per field against mean endpoint error, per scene (all pixels),
and per method on Middlebury (mean over the four pairs), ours as stars.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import sys
import time

import _plot  # bench/_plot.py (this script's folder is on sys.path)
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CACHE = ROOT / "bench-out" / "aeiflow-cache"
MIDDLEBURY = ROOT.parent / "shared" / "data" / "middlebury_flow"
SCENES = ("square", "translate", "windmill", "fence")
PRESETS = ("fast", "balanced", "accurate", "paper")


# -- data ------------------------------------------------------------------------------

def triple(name: str, seed: int, **params) -> dict:
    """I1, B, I2, the true frames at 1/4, 1/2, 3/4, the flow and occlusion (cached)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    tag = "_".join(f"{k}{v}" for k, v in sorted(params.items()))
    path = CACHE / f"{name}_{seed}{'_' + tag if tag else ''}.npz"
    if path.exists():
        return dict(np.load(path))
    from tvtools.scenes import get_scene

    sc = get_scene(name, seed=seed, **params)
    unit = float(sc.describe()["params"].get("unit", 1 / 30))
    d = {"I1": sc.render(0.0), "I2": sc.render(unit), "B": sc.exposure(0.0, unit), "flow": sc.flow(0.0, unit)}
    occ = sc.occlusion(0.0, unit)
    d["occ"], d["outside"] = occ.mask, occ.outside
    for k in (1, 2, 3):
        d[f"t{k}"] = sc.render(k * unit / 4)
    np.savez(path, **d)
    return d


def u8(a: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip(np.rint((a - lo) / (hi - lo) * 255), 0, 255).astype(np.uint8)


# -- peers -------------------------------------------------------------------------------

def peers():
    """name -> function(I0, I1) -> flow, for the installed peers."""
    out = {}
    try:
        import cv2

        def dualtvl1(a, b):
            tv = cv2.optflow.DualTVL1OpticalFlow_create()
            tv.setScaleStep(0.5)
            return tv.calc(a, b, None)

        def dualtvl1_default(a, b):
            return cv2.optflow.DualTVL1OpticalFlow_create().calc(a, b, None)

        def dis(a, b):
            return cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(a, b, None)

        def deepflow(a, b):
            return cv2.optflow.createOptFlow_DeepFlow().calc(a, b, None)

        out["OpenCV DualTVL1 (f=0.5)"] = ("u8", dualtvl1)
        out["OpenCV DualTVL1"] = ("u8", dualtvl1_default)
        out["OpenCV DIS medium"] = ("u8", dis)
        out["OpenCV DeepFlow"] = ("u8", deepflow)
    except (ImportError, AttributeError):
        print("(OpenCV peers not installed: pip install opencv-contrib-python-headless)")
    try:
        from skimage.registration import optical_flow_tvl1

        def sk(a, b):
            v, u = optical_flow_tvl1(a, b)
            return np.stack([u, v], axis=-1)

        out["scikit-image TV-L1"] = ("float", sk)
    except ImportError:
        print("(scikit-image not installed: pip install scikit-image)")
    return out


def run_peer(kind, fn, a, b, lo, hi):
    if kind == "u8":
        a, b = u8(a, lo, hi), u8(b, lo, hi)
    else:
        a, b = (a - lo) / (hi - lo), (b - lo) / (hi - lo)
    t = time.perf_counter()
    f = fn(a, b)
    return np.asarray(f, np.float64), time.perf_counter() - t


def concat(f1, f2):
    """Flow a -> c from a -> b and b -> c."""
    from tvtools.aeiflow.morph import sample

    h, w = f1.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    return f1 + sample(f2.astype(np.float32), xx + f1[..., 0], yy + f1[..., 1])


# -- tables ---------------------------------------------------------------------------------

def errors(flow, d):
    from tvtools.aeiflow.metrics import summary

    occ = d["occ"].astype(bool)
    valid = ~occ & ~d["outside"].astype(bool)
    return summary(flow, d["flow"]) + summary(flow, d["flow"], valid) + summary(flow, d["flow"], occ)


def table(title, rows, cols):
    print(f"\n### {title}\n")
    print("| " + " | ".join(cols) + " |")
    print("|" + "|".join(" --- " for _ in cols) + "|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    sys.stdout.flush()


def fmt(a, e):
    return f"{a:.2f}° / {e:.3f}" if np.isfinite(a) else "–"


def section_scenes(args, peer_fns):
    from tvtools.aeiflow import aei_flow, tvl1_flow

    summary_rows = []
    for name in SCENES:
        acc: dict[str, list] = {}
        for seed in range(args.seeds):
            d = triple(name, seed)
            lo = min(d["I1"].min(), d["I2"].min())
            hi = max(d["I1"].max(), d["I2"].max())
            for p in PRESETS:
                t = time.perf_counter()
                res = aei_flow(d["I1"], d["B"], d["I2"], preset=p, threads=args.threads)
                acc.setdefault(f"AEI {p} (ours)", []).append(errors(res.forward, d) + (time.perf_counter() - t,))
            t = time.perf_counter()
            f = tvl1_flow(d["I1"], d["I2"], threads=args.threads)
            acc.setdefault("tvl1 balanced (ours, 2 frames)", []).append(errors(f, d) + (time.perf_counter() - t,))
            for pname, (kind, fn) in peer_fns.items():
                if pname == "OpenCV DualTVL1":
                    continue
                f, dt = run_peer(kind, fn, d["I1"], d["I2"], lo, hi)
                acc.setdefault(pname, []).append(errors(f, d) + (dt,))
            if "OpenCV DualTVL1 (f=0.5)" in peer_fns:
                kind, fn = peer_fns["OpenCV DualTVL1 (f=0.5)"]
                f1, t1 = run_peer(kind, fn, d["I1"], d["t2"], lo, hi)
                f2, t2 = run_peer(kind, fn, d["t2"], d["I2"], lo, hi)
                acc.setdefault("OpenCV DualTVL1 (f=0.5) + midpoint", []).append(errors(concat(f1, f2), d) + (t1 + t2,))
        rows = []
        for method, vals in acc.items():
            m = np.nanmean(np.array(vals, float), axis=0)
            rows.append([method, fmt(m[0], m[1]), fmt(m[2], m[3]), fmt(m[4], m[5]), f"{m[6]:.2f}"])
            summary_rows.append((name, method, m))
        table(f"{name}: {args.seeds} texture draws, MAE / MEE (px)", rows,
              ["method", "all", "non-occluded", "occluded", "s / field"])
    return summary_rows


def section_camera(args):
    from tvtools.aeiflow import aei_flow, gaps_from_meta, long_gain_from_meta
    from tvtools.drivers import Alternate, open_camera
    from tvtools.scenes import get_scene

    rows = []
    for seed in range(min(args.seeds, 3)):
        cam = open_camera("sim", scene="square", params={"seed": seed}, dtype="float32", program=Alternate(),
                          frames=3)
        with cam:
            frames = list(cam.frames())
        s1, lg, s2 = frames
        tau1, tau2 = gaps_from_meta(s1.meta, lg.meta, s2.meta)
        k = long_gain_from_meta(s1.meta, lg.meta, s2.meta)
        sc = get_scene("square", seed=seed)
        d = {"flow": sc.flow(s1.meta.t_mid, s2.meta.t_mid)}
        occ = sc.occlusion(s1.meta.t_mid, s2.meta.t_mid)
        d["occ"], d["outside"] = occ.mask, occ.outside
        t = time.perf_counter()
        res = aei_flow(s1.data, lg.data, s2.data, tau1=tau1, tau2=tau2, long_gain=k, threads=args.threads)
        dt = time.perf_counter() - t
        rows.append([str(seed), f"{tau1:.3f}, {tau2:.3f}", f"{k:.3g}", *(fmt(*errors(res.forward, d)[i:i + 2])
                                                                          for i in (0, 2, 4)), f"{dt:.2f}"])
    table("square through tv-capture's alternate program (sim driver, Flea2 timing), balanced", rows,
          ["seed", "tau1, tau2", "long gain", "all", "non-occluded", "occluded", "s"])


def section_interp(args):
    from tvtools.aeiflow import aei_flow

    rows = []
    for preset in ("balanced", "accurate"):
        for name in SCENES:
            ssd = {True: np.zeros(3), False: np.zeros(3)}
            for seed in range(args.seeds):
                d = triple(name, seed)
                res = aei_flow(d["I1"], d["B"], d["I2"], preset=preset, threads=args.threads)
                for occ in (True, False):
                    for k, t in enumerate((0.25, 0.5, 0.75)):
                        img = res.interpolate(d["I1"], d["I2"], t, occlusion=occ)
                        ssd[occ][k] += float(np.sum((img - d[f"t{k + 1}"]) ** 2)) / args.seeds
            for occ in (True, False):
                rows.append([preset, name, "Eq. 9 with s" if occ else "blend, no s", *(f"{v:.2f}" for v in ssd[occ]),
                             f"{ssd[True].sum() / ssd[False].sum():.2f}" if not occ else ""])
    table("Interpolation SSD against the true frames (balanced and accurate; intensities in [0, 1])", rows,
          ["preset", "scene", "interpolation", "t = 0.25", "t = 0.5", "t = 0.75", "with s / without"])


def section_skip(args):
    from tvtools.aeiflow import aei_flow
    from tvtools.aeiflow.metrics import summary

    rows = []
    cases = [("static-mover", dict(width=320, height=225)), ("square", {})]
    for name, params in cases:
        d = triple(name, 0, **params)
        variants = [("early stop + tiles (default)", {}), ("no tile skipping", {"tile_tol": -1.0}),
                    ("no early stop, no tiles", {"tile_tol": -1.0, "tol": 0.0, "level_tol": 0.0})]
        base = None
        for label, extra in variants:
            from tvtools.aeiflow import params as P

            keep = P.AEI_PRESETS["balanced"]
            P.AEI_PRESETS["balanced"] = keep.replace(**extra)
            try:
                aei_flow(d["I1"][:32, :32], d["B"][:32, :32], d["I2"][:32, :32], threads=args.threads)
                best = None
                for _ in range(2):
                    t = time.perf_counter()
                    res = aei_flow(d["I1"], d["B"], d["I2"], threads=args.threads)
                    dt = time.perf_counter() - t
                    best = dt if best is None else min(best, dt)
            finally:
                P.AEI_PRESETS["balanced"] = keep
            a, e = summary(res.forward, d["flow"])
            its = sum(s.iterations for s in res.info.levels)
            base = best if base is None else base
            rows.append([name, label, f"{best:.2f}", f"{best / base:.2f}", str(its),
                         f"{100 * res.info.visited_fraction:.0f}%", fmt(a, e)])
    table("Skipping what the scene does not need (balanced, 225x320)", rows,
          ["scene", "variant", "s", "time / default", "inner iterations", "tile-iterations visited", "all MAE / MEE"])


_SPIN_CHILD = """
import sys, time, numpy as np
sys.path.insert(0, sys.argv[1])
from tvtools.aeiflow import aei_flow
d = dict(np.load(sys.argv[2]))
aei_flow(d["I1"], d["B"], d["I2"], preset="balanced", threads=2)
ts = []
for _ in range(3):
    t = time.perf_counter()
    aei_flow(d["I1"], d["B"], d["I2"], preset="balanced", threads=2)
    ts.append(time.perf_counter() - t)
print(min(ts))
"""


def _old_spin_balanced() -> float | None:
    """Balanced, 2 threads, in a child process with GNU OpenMP's default
    spin (what tv-aeiflow ran with before it set GOMP_SPINCOUNT) and without
    the per-level thread choice: the cause of the old 2-thread slowdown."""
    import subprocess

    triple("square", 0)
    env = dict(os.environ, GOMP_SPINCOUNT="300000")
    code = _SPIN_CHILD.replace("from tvtools.aeiflow import aei_flow",
                               "from tvtools.aeiflow import aei_flow, solver\nsolver.TUNE_THREADS = False")
    try:
        out = subprocess.run([sys.executable, "-c", code, str(ROOT), str(CACHE / "square_0.npz")], env=env,
                             capture_output=True, text=True, timeout=600, check=True).stdout
        return float(out.split()[-1])
    except (subprocess.SubprocessError, ValueError, IndexError):
        return None


def section_speed(args, peer_fns):
    """Seconds per 225x320 field, best of 3, the configurations interleaved
    (load drifts): 1 thread; 2 threads with the per-level choice between 2
    and 1 (the default); 2 threads always."""
    from tvtools.aeiflow import aei_flow, solver

    d = triple("square", 0)
    sk = peer_fns.get("scikit-image TV-L1")
    lo, hi = min(d["I1"].min(), d["I2"].min()), max(d["I1"].max(), d["I2"].max())
    configs = [(1, True, "1"), (2, True, "2 (per-level choice, default)"), (2, False, "2 (always 2)")]
    load0 = os.getloadavg()[0]
    rows = []
    ref = {}
    if sk is not None:
        ts = [run_peer(*sk, d["I1"], d["I2"], lo, hi)[1] for _ in range(3)]
        ref = min(ts)
        rows.append(["–", "scikit-image TV-L1 (2 frames)", f"{ref:.3f}", "1.00", "–"])
    for p in PRESETS:
        best = {c: np.inf for c in configs}
        chosen = {}
        for c in configs:
            solver.TUNE_THREADS = c[1]
            aei_flow(d["I1"], d["B"], d["I2"], preset=p, threads=c[0])
        for _ in range(3):
            for c in configs:
                solver.TUNE_THREADS = c[1]
                t = time.perf_counter()
                res = aei_flow(d["I1"], d["B"], d["I2"], preset=p, threads=c[0])
                best[c] = min(best[c], time.perf_counter() - t)
                chosen[c] = "/".join(str(lv.threads) for lv in res.info.levels)
        solver.TUNE_THREADS = True
        for c in configs:
            rows.append([c[2], f"AEI {p}", f"{best[c]:.3f}", f"{best[c] / ref:.2f}" if ref else "–", chosen[c]])
    old = _old_spin_balanced()
    if old is not None:
        rows.append(["2 (always 2), GOMP default spin (before)", "AEI balanced", f"{old:.3f}",
                     f"{old / ref:.2f}" if ref else "–", "2/2/2/2"])
    table(f"225x320 AEI field: seconds (best of 3; load {load0:.1f} -> {os.getloadavg()[0]:.1f})", rows,
          ["threads", "method", "s", "/ scikit-image", "threads per level (coarse to fine)"])


def section_middlebury(args, peer_fns):
    import imageio.v3 as iio

    from tvtools.aeiflow import tvl1_flow
    from tvtools.frames.flo import read_flo, unknown_mask

    if not MIDDLEBURY.exists():
        print("\n(../shared/data/middlebury_flow is absent: Middlebury section skipped)")
        return
    seqs = ("Grove2", "Hydrangea", "RubberWhale", "Venus")
    methods: dict[str, dict] = {}
    for seq in seqs:
        a = iio.imread(MIDDLEBURY / seq / "frame10.png")
        b = iio.imread(MIDDLEBURY / seq / "frame11.png")
        ga = (a[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32))
        gb = (b[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32))
        gt = read_flo(MIDDLEBURY / seq / "flow10.flo")
        known = ~unknown_mask(gt)
        tvl1_flow(ga[:40, :40], gb[:40, :40], threads=args.threads)
        for p in PRESETS:
            t = time.perf_counter()
            f = tvl1_flow(ga, gb, preset=p, threads=args.threads)
            dt = time.perf_counter() - t
            ee = float(np.hypot(*(f - gt).transpose(2, 0, 1))[known].mean())
            methods.setdefault(f"tvl1 {p} (ours)", {})[seq] = (ee, dt)
        for pname, (kind, fn) in peer_fns.items():
            if pname == "OpenCV DIS medium":
                continue
            f, dt = run_peer(kind, fn, ga, gb, 0.0, 255.0)
            ee = float(np.hypot(*(f - gt).transpose(2, 0, 1))[known].mean())
            methods.setdefault(pname, {})[seq] = (ee, dt)
    ref = methods.get("OpenCV DualTVL1")
    rows, points = [], []
    for m, per in methods.items():
        mee = np.mean([per[s][0] for s in seqs])
        mt = np.mean([per[s][1] for s in seqs])
        ratio = ""
        if ref:
            ratio = f"{mee / np.mean([ref[s][0] for s in seqs]):.2f} / {mt / np.mean([ref[s][1] for s in seqs]):.2f}"
        rows.append([m, *(f"{per[s][0]:.3f}" for s in seqs), f"**{mee:.3f}**", f"{mt:.2f}", ratio])
        points.append((m, mt, mee, "(ours" in m))
    table("Middlebury (two-frame mode): endpoint error over known pixels (px)", rows,
          ["method", *seqs, "mean", "s / pair", "MEE, time / OpenCV DualTVL1"])
    return points


def main() -> int:
    global SCENES
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="texture draws per scene (default 5)")
    ap.add_argument("--sections", default="scenes,camera,interp,skip,speed,middlebury")
    ap.add_argument("--threads", default="auto",
                    help="threads for ours and OpenCV (default auto: as tv-aeiflow chooses them)")
    ap.add_argument("--scenes", default="square,translate,windmill,fence", help="scenes of the scenes/interp sections")
    ap.add_argument("--plot", metavar="FILE.png", default=None,
                    help="also write the runtime-vs-error plot as PNG (needs matplotlib: the plot extra)")
    args = ap.parse_args()
    _plot.check(args.plot)
    from tvtools.aeiflow.api import quiet_spin

    quiet_spin()  # before OpenCV, scikit-image or numba start any threads
    if args.threads == "auto":
        from tvtools.aeiflow.api import auto_threads

        args.threads = auto_threads()
    args.threads = int(args.threads)
    SCENES = tuple(args.scenes.split(","))
    try:
        import cv2

        cv2.setNumThreads(args.threads)
    except ImportError:
        pass
    print(f"# tv-aeiflow benchmark: {platform.machine()}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}, python {platform.python_version()}, threads {args.threads}")
    peer_fns = peers()
    want = set(args.sections.split(","))
    t0 = time.perf_counter()
    panels = []
    if "scenes" in want:
        rows = section_scenes(args, peer_fns)
        panels.append(_plot.scatter_panel([(f"{name}: {method}", m[6], m[1], "(ours" in method, name)
                                           for name, method, m in rows],
                                          "seconds per field (lower is better)", "mean endpoint error, all pixels (px)",
                                          f"synthetic scenes, {args.seeds} texture draws each"))
    if "camera" in want:
        section_camera(args)
    if "interp" in want:
        section_interp(args)
    if "skip" in want:
        section_skip(args)
    if "speed" in want:
        section_speed(args, peer_fns)
    if "middlebury" in want:
        points = section_middlebury(args, peer_fns)
        if points:
            panels.append(_plot.scatter_panel(points, "seconds per pair (lower is better)",
                                              "mean endpoint error over known pixels (px)",
                                              "Middlebury, two-frame mode (mean of 4 pairs)"))
    if args.plot and panels:
        _plot.plot_panels(panels, args.plot, "tv-aeiflow beside the two-frame peers: runtime against error")
    print(f"\n(total {time.perf_counter() - t0:.0f} s, load now {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
