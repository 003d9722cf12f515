"""tv-smear against the peers, in one run: accuracy on the stopmotion scene's true motion blur, speed.

Accuracy (--size, default 320x240; 24 frames/s; a 180-degree shutter, s = 1/48 s): for each scene
(``translate``, ``rotate``, ``arc``: the stopmotion scene's ``motion`` parameter, 16 px per frame,
15 degrees RMS turn; colour) the stills of frames 0..N-1 are the input and the scene's exact exposure
over [t_k - s/2, t_k + s/2] the reference, on the middle frames. Rows:

* (a) no blur: the still itself;
* (b) averaging: (f[k-1] + f[k] + f[k+1]) / 3;
* (c) ffmpeg ``minterpolate`` (mi_mode=mci, mc_mode=aobmc, me_mode=bidir, vsbmc=1) to 8x the rate, then
  ``tmix`` over the 5 sub-frames spanning the shutter (the common open-source recipe), on 16-bit linear
  frames (gbrp16le), the ffmpeg of imageio-ffmpeg;
* tv-smear with every default (the per-pixel temporal mode plate, linear loci), with spline loci, with
  the paper's median plate, and with the clean plate (the set rendered without its puppets: stopmotion
  ``puppets=0``; the paper: "if a clean background plate is not available, median filtering").

Defaults (the issue's check): the default stopmotion scene (``motion`` mixed, translate, arc, rotate;
320x240 mono uint16, 24 frames at 24 fps, 0.1 ms exposures, as ``tv-capture --scene stopmotion
--param fps=24 --param motion=M --size 320x240 --fps 24 --exposure 0.1ms --frames 24 --dtype uint16``
renders them), tv-smear with no option beside the sharp input and ``--edge-motion full`` (Eq. 5's full
motion, the defaults before session 6), PSNR against the scene's exposure over [t - s/2, t + s/2] on frames
4-19.

PSNR (dB, peak 1) and SSIM (tvtools.smear.metrics, Gaussian window; equal to scikit-image's) of linear
values, and the margin of the best tv-smear row over (c).

Speed (640x480, colour): seconds per frame of tv-smear (API, after a warm-up pass over the same frames:
kernels loaded and FFT plans made in this process and in tv-smear's worker process) and of ffmpeg
minterpolate+tmix on the same frames (8-bit y4m in, null out), on a busy scene (3 puppets, 16 px per
frame) and a nearly static one (1 puppet, 1 px per frame) and a static one (no motion: copied); the busy
scene also on one thread and with ``--parallel thread`` (the second direction in a thread, not the
worker process). CPU: this process's and the worker's. The plate (mode, once per sequence) is timed apart.

Real footage: the guitar clip of ../shared/data (every 20th frame, 24 frames, sRGB decoded to linear),
a still of the result in the output folder.

    python bench/smear.py [--out bench-out/smear] [--size 320x240] [--quick] [--plot smear.png]

``--plot``: PSNR against seconds per frame for every method of the accuracy table (ours as stars), and
the 640x480 speed as bars with the 0.5 s/frame goal (bench/_plot.py; needs matplotlib).

Rendered scenes are cached in the output folder (a rerun skips the rendering).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _plot import Point, add_plot_option, bars_panel, check, plot_panels, scatter_panel  # noqa: E402

FPS = 24.0
SHUTTER = 0.5 / FPS
SCENES = ("translate", "rotate", "arc")


def scene_kw(motion, w, h, **extra):
    return {**dict(width=w, height=h, fps=FPS, color=True, motion=motion, step=16.0, turn=15.0), **extra}


def render(out, motion, w, h, n, ev, **extra):
    """Stills 0..n-1, true blurred frames ``ev``, clean plate (cached as npz)."""
    from tvtools.scenes import get_scene

    tag = "_".join(f"{k}{v}" for k, v in sorted(extra.items()))
    span = f"{ev[0]}-{ev[-1]}" if len(ev) else "none"
    path = os.path.join(out, f"scene_{motion}_{w}x{h}_{n}_{span}{tag}.npz")
    if os.path.exists(path):
        d = np.load(path)
        return d["stills"], d["true"], d["plate"]
    sc = get_scene("stopmotion", **scene_kw(motion, w, h, **extra))
    stills = np.stack([sc.still(k) for k in range(n)]).astype(np.float32)
    true = np.stack([sc.blurred(k, SHUTTER) for k in ev]).astype(np.float32) if len(ev) else stills[:0].copy()
    sc.layers = sc.layers[:1]
    plate = sc.render(0.0).astype(np.float32)
    np.savez(path, stills=stills, true=true, plate=plate)
    return stills, true, plate


def ffmpeg_exe():
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


MINTERP = "minterpolate=fps={fps}:mi_mode=mci:mc_mode=aobmc:me_mode=bidir:vsbmc=1"


def ffmpeg_blur(stills, up=8):
    """minterpolate to up x FPS, tmix over up/2 + 1 sub-frames (the shutter), frame k's centred window."""
    n, h, w, _ = stills.shape
    taps = up // 2 + 1
    vf = f"format=gbrp16le,{MINTERP.format(fps=FPS * up)},tmix=frames={taps}"
    raw = (np.clip(stills, 0, 1) * 65535 + 0.5).astype("<u2").tobytes()
    r = subprocess.run([ffmpeg_exe(), "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb48le", "-s", f"{w}x{h}",
                        "-r", str(FPS), "-i", "-", "-vf", vf, "-f", "rawvideo", "-pix_fmt", "rgb48le", "-"],
                       input=raw, capture_output=True, check=True)
    sub = np.frombuffer(r.stdout, "<u2").reshape(-1, h, w, 3).astype(np.float32) / 65535
    # tmix output j mixes sub-frames j - taps + 1 .. j: centred on frame k at j = k * up + taps // 2
    out = np.empty_like(stills)
    for k in range(n):
        j = min(k * up + taps // 2, sub.shape[0] - 1)
        out[k] = sub[j]
    return out


def accuracy(out_dir, w, h, n, quick):
    from tvtools.smear import smear
    from tvtools.smear.background import median_plate
    from tvtools.smear.metrics import psnr, ssim

    ev = list(range(n // 2 - 2, n // 2 + 2)) if not quick else [n // 2]
    rows = []
    for motion in SCENES:
        stills, true, plate = render(out_dir, motion, w, h, n, ev)
        times = np.arange(n) / FPS
        cand = {
            "(a) no blur": stills[ev],
            "(b) average of 3": np.stack([(stills[k - 1] + stills[k] + stills[k + 1]) / 3 for k in ev]),
        }
        t0 = time.perf_counter()
        cand["(c) ffmpeg minterpolate+tmix"] = ffmpeg_blur(stills)[ev]
        secs = {"(a) no blur": math.nan, "(b) average of 3": math.nan,
                "(c) ffmpeg minterpolate+tmix": (time.perf_counter() - t0) / n}
        runs = (("tv-smear defaults (mode plate, linear)", dict()),
                ("tv-smear spline, mode plate", dict(path="spline")),
                ("tv-smear linear, median plate", dict(background=median_plate(stills))),
                ("tv-smear linear, clean plate", dict(background=plate)),
                ("tv-smear spline, clean plate", dict(background=plate, path="spline")))
        for name, kw in runs:
            t0 = time.perf_counter()
            o = smear(stills, times, SHUTTER, **kw)
            secs[name] = (time.perf_counter() - t0) / n
            cand[name] = o[ev]
        res = {}
        for name, imgs in cand.items():
            p = float(np.mean([psnr(a, b) for a, b in zip(imgs, true, strict=True)]))
            s = float(np.mean([ssim(a, b) for a, b in zip(imgs, true, strict=True)]))
            res[name] = (p, s, secs[name])
        rows.append((motion, res))
        still = np.concatenate([stills[ev[0]], cand["(c) ffmpeg minterpolate+tmix"][0],
                                cand["tv-smear defaults (mode plate, linear)"][0], true[0]], axis=1)
        save_png(os.path.join(out_dir, f"{motion}_still_ffmpeg_ours_true.png"), still)
    return rows


def defaults(out_dir, motions=("mixed", "translate", "arc", "rotate")):
    """The issue's check, through the commands: ``tv-capture`` renders the default stopmotion scene (uint16
    mono, 0.1 ms snapshots), ``tv-smear`` runs with no option; PSNR against the scene's exposure over
    [t - s/2, t + s/2] (t: each frame's mid-exposure time) on frames 4-19.
    Returns (motion, PSNR of the output, PSNR of the sharp input, tv-smear's wall seconds per frame, PSNR of the
    output with ``--edge-motion full``)."""
    from tvtools.frames import read_all
    from tvtools.scenes import get_scene
    from tvtools.smear.metrics import psnr

    bindir = os.path.dirname(sys.executable)
    w, h, n, ev = 320, 240, 24, range(4, 20)
    rows = []
    for motion in motions:
        inp, out = os.path.join(out_dir, f"default_{motion}.tvf"), os.path.join(out_dir, f"default_{motion}_smear.tvf")
        subprocess.run([os.path.join(bindir, "tv-capture"), "-q", "--scene", "stopmotion", "--param", "fps=24",
                        "--param", f"motion={motion}", "--size", f"{w}x{h}", "--fps", "24", "--exposure", "0.1ms",
                        "--frames", str(n), "--dtype", "uint16", "-o", inp], check=True)
        t0 = time.perf_counter()
        subprocess.run([os.path.join(bindir, "tv-smear"), "-q", "-i", inp, "-o", out], check=True)
        sec = (time.perf_counter() - t0) / n
        full = out.replace("_smear.tvf", "_smear_full.tvf")
        subprocess.run([os.path.join(bindir, "tv-smear"), "-q", "-i", inp, "--edge-motion", "full", "-o", full],
                       check=True)
        _, sharp, metas = read_all(inp)
        _, blur, _ = read_all(out)
        _, blur_full, _ = read_all(full)
        sc = get_scene("stopmotion", width=w, height=h, fps=FPS, motion=motion)
        # one PSNR over the 16 frames together (the mean squared error of all of them)
        true = np.stack([np.asarray(sc.exposure(metas[k].t_mid - SHUTTER / 2, metas[k].t_mid + SHUTTER / 2),
                                    np.float64).reshape(h, w) for k in ev])
        b = np.stack([np.asarray(blur[k], np.float64).reshape(h, w) for k in ev]) / 65535
        a = np.stack([np.asarray(sharp[k], np.float64).reshape(h, w) for k in ev]) / 65535
        bf = np.stack([np.asarray(blur_full[k], np.float64).reshape(h, w) for k in ev]) / 65535
        rows.append((motion, psnr(b, true), psnr(a, true), sec, psnr(bf, true)))
    return rows


def save_png(path, lin):
    import imageio.v3 as iio

    from tvtools.frames.ops import apply_gamma

    iio.imwrite(path, (np.clip(apply_gamma(np.clip(lin, 0, 1), "srgb"), 0, 1) * 255 + 0.5).astype(np.uint8))


def speed(out_dir, quick):
    from tvtools.smear.background import estimate_plate

    w, h = 640, 480
    n = 5 if quick else 7
    cases = [("busy (3 puppets, 16 px/frame)", dict(puppets=3)),
             ("nearly static (1 puppet, 1 px/frame)", dict(puppets=1, step=1.0, turn=0.5))]
    rows = []
    for name, extra in cases:
        motion = "mixed"
        kw = dict(extra)
        stills, _, plate = render(out_dir, motion, w, h, n, [], **kw)
        rows.append((name, *time_ours_ffmpeg(stills, estimate_plate)))
        if extra.get("puppets") == 3:
            # the same busy frames on one thread (blobs, directions and TV-L1 boxes one after the other): what
            # the threads gain, in the same run; ffmpeg's time is the row above's
            one = time_ours_ffmpeg(stills, estimate_plate, threads=1, paths=("linear",), ffmpeg=False)
            rows.append((name.replace("busy", "busy, 1 thread"), *one[:2], rows[-1][3], *one[3:]))
            # the default threads with the second direction in a thread of this process (--parallel thread):
            # what the worker process gains over threads sharing one GIL
            thr = time_ours_ffmpeg(stills, estimate_plate, paths=("linear",), ffmpeg=False, parallel="thread")
            rows.append((name.replace("busy", "busy, --parallel thread"), *thr[:2], rows[-2][3], *thr[3:]))
    static = np.repeat(stills[:1], n, axis=0)
    rows.append(("static (no motion)", *time_ours_ffmpeg(static, estimate_plate)))
    return rows


def worker_cpu() -> float:
    """User + system CPU seconds of tv-smear's worker process so far (tvtools/smear/workers.py; Linux /proc;
    0 without one)."""
    from tvtools.smear import workers

    w = workers._worker
    try:
        with open(f"/proc/{w.proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (AttributeError, OSError, ValueError, IndexError):
        return 0.0


def time_ours_ffmpeg(stills, estimate_plate, threads=None, paths=("linear", "spline"), ffmpeg=True,
                     parallel="process"):
    """(linear s/frame, spline s/frame, ffmpeg s/frame, plate s/frame, linear CPU s/frame: the user + system
    time of this process, all threads, and of tv-smear's worker process) on these frames; NaN for a path not in ``paths`` (ffmpeg: not run)."""
    from tvtools.smear import Smearer, SmearParams, workers

    n = stills.shape[0]
    res = {"linear": math.nan, "spline": math.nan}
    cpu = math.nan
    t0 = time.perf_counter()
    plate = estimate_plate(stills, "mode", value_range=1.0)
    tplate = (time.perf_counter() - t0) / n
    if parallel == "process":
        workers.ready(120)  # the worker process started (a long clip pays that once)
    for path in paths:
        prm = dict(shutter=SHUTTER, path=path, value_range=1.0, threads=threads, parallel=parallel)
        warm = Smearer(plate, SmearParams(**prm))
        for i in range(n):  # warm-up: kernels loaded, FFT plans made in both processes (a long clip pays it once)
            warm.push(stills[i], i / FPS)
        warm.finish()
        sm = Smearer(plate, SmearParams(**prm))
        sm.push(stills[0], 0.0)
        t0, c0, w0 = time.perf_counter(), time.process_time(), worker_cpu()
        k = 0
        for i in range(1, n):
            k += len(sm.push(stills[i], i / FPS))
        k += len(sm.finish())
        res[path] = (time.perf_counter() - t0) / max(k, 1)
        if path == "linear":
            cpu = (time.process_time() - c0 + worker_cpu() - w0) / max(k, 1)
    if not ffmpeg:
        return res["linear"], res["spline"], math.nan, tplate, cpu
    h, w = stills.shape[1:3]
    y4m = (np.clip(stills, 0, 1) * 255 + 0.5).astype(np.uint8).tobytes()
    vf = f"{MINTERP.format(fps=FPS * 8)},tmix=frames=5,select=eq(mod(n\\,8)\\,2)"
    t0 = time.perf_counter()
    subprocess.run([ffmpeg_exe(), "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r",
                    str(FPS), "-i", "-", "-vf", vf, "-fps_mode", "passthrough", "-f", "null", "-"], input=y4m,
                   check=True, capture_output=True)
    tff = (time.perf_counter() - t0) / n
    return res["linear"], res["spline"], tff, tplate, cpu


def real_clip(out_dir):
    """The guitar clip, every 20th frame: smeared without failing; a still saved."""
    from tvtools.frames import read_all
    from tvtools.prefilter.transfer import decode_unit
    from tvtools.smear import smear

    here = os.path.dirname(os.path.abspath(__file__))
    clip = os.path.join(here, "..", "..", "shared", "data", "highspeed_video", "mit_vidmag", "guitar.mp4")
    if not os.path.exists(clip):
        return None
    y4m = os.path.join(out_dir, "guitar_24.y4m")
    subprocess.run([ffmpeg_exe(), "-v", "error", "-y", "-i", clip, "-vf", "select=not(mod(n\\,20))", "-frames:v",
                    "24", "-fps_mode", "passthrough", "-pix_fmt", "yuv444p", "-f", "yuv4mpegpipe", y4m], check=True)
    hdr, frames, _ = read_all(y4m)
    lin = decode_unit(np.stack(frames).astype(np.float64) / 255, "srgb").astype(np.float32)
    t0 = time.perf_counter()
    out = smear(lin, np.arange(len(lin)) / FPS, 0.5 / FPS, path="spline")
    el = time.perf_counter() - t0
    k = len(lin) // 2
    save_png(os.path.join(out_dir, "guitar_still_in_out.png"), np.concatenate([lin[k], out[k]], axis=1))
    changed = float(np.mean(np.abs(out - lin) > 1e-4))
    return lin.shape, el / len(lin), changed


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench-out/smear")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--quick", action="store_true")
    add_plot_option(ap)
    a = ap.parse_args(argv)
    check(a.plot)
    os.makedirs(a.out, exist_ok=True)
    w, h = (int(v) for v in a.size.lower().split("x"))
    print(f"# bench/smear.py  {platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, "
          f"python {sys.version.split()[0]}")
    print("\n## defaults: the default stopmotion scene, 320x240 mono uint16, 24 frames, tv-smear with no option "
          "(PSNR dB of frames 4-19 together)\n")
    print("| motion | tv-smear defaults | sharp input | margin | s/frame | --edge-motion full (margin) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for motion, po, ps, sec, pf in defaults(a.out, ("mixed",) if a.quick else ("mixed", "translate", "arc",
                                                                                 "rotate")):
        print(f"| {motion} | {po:.2f} | {ps:.2f} | {po - ps:+.2f} | {sec:.3f} | {pf:.2f} ({pf - ps:+.2f}) |",
              flush=True)
    print(f"\n## accuracy: {w}x{h} colour, 24 fps, shutter 1/48 s, {a.frames} frames (PSNR dB / SSIM; s/frame)\n")
    rows = accuracy(a.out, w, h, a.frames, a.quick)
    names = list(rows[0][1])
    print("| method | " + " | ".join(r[0] for r in rows) + " |")
    print("| --- |" + " --- |" * len(rows))
    for nm in names:
        cells = []
        for r in rows:
            p, q, sec = r[1][nm]
            cells.append(f"{p:.2f} / {q:.4f}" + (f"; {sec:.2f} s" if math.isfinite(sec) else ""))
        print(f"| {nm} | " + " | ".join(cells) + " |")
    margins = []
    for motion, res in rows:
        best = max((v[0], k) for k, v in res.items() if k.startswith("tv-smear"))
        others = max(v[0] for k, v in res.items() if not k.startswith("tv-smear"))
        dflt = res["tv-smear defaults (mode plate, linear)"][0]
        margins.append(f"{motion}: defaults {dflt - res['(c) ffmpeg minterpolate+tmix'][0]:+.2f} dB over (c), "
                       f"{dflt - others:+.2f} dB over the best peer; best tv-smear ({best[1]}) "
                       f"{best[0] - others:+.2f} dB over the best peer")
    print("\n" + "\n".join(margins))
    print("\n## speed: 640x480 colour, seconds per frame (ratio to ffmpeg minterpolate+tmix)\n")
    print("| scene | tv-smear linear | tv-smear spline | ffmpeg minterpolate+tmix | mode plate (once) | "
          "CPU s/frame, linear |")
    print("| --- | --- | --- | --- | --- | --- |")
    sp = speed(a.out, a.quick)

    def cell(v, tff):
        return f"{v:.3f} ({v / tff:.2f}x)" if math.isfinite(v) else "-"

    for name, lin, spl, tff, tpl, cpu in sp:
        print(f"| {name} | {cell(lin, tff)} | {cell(spl, tff)} | {tff:.3f} | {tpl:.3f} | {cpu:.3f} |")
    rc = real_clip(a.out)
    if rc is None:
        print("\nreal clip: ../shared/data/highspeed_video/mit_vidmag/guitar.mp4 absent, skipped")
    else:
        shape, per, changed = rc
        print(f"\nreal clip guitar.mp4 (every 20th frame, {shape[0]} frames {shape[2]}x{shape[1]}): {per:.3f} s per "
              f"frame, {100 * changed:.1f}% of samples changed; still: {a.out}/guitar_still_in_out.png")
    if a.plot:
        pts = [Point(nm, v[2], v[0], nm.startswith("tv-smear"), motion) for motion, res in rows
               for nm, v in res.items() if not nm.startswith("(a)") and not nm.startswith("(b)")]
        bars = [Point(f"{'tv-smear ' + p if p else 'ffmpeg'}: {name.split(' (')[0]}", v, ours=bool(p))
                for name, lin, spl, tff, *_ in sp for p, v in (("linear", lin), ("spline", spl), ("", tff))
                if "1 thread" not in name]
        out = plot_panels([scatter_panel(pts, "seconds per frame", "PSNR dB (higher is better)",
                                         f"accuracy, {w}x{h}", logy=False),
                           bars_panel(bars, "seconds per frame, 640x480 (goal 0.5)", "speed", goal=0.5)],
                          a.plot, "tv-smear beside ffmpeg minterpolate+tmix")
        print(f"\nplot: {out}")


if __name__ == "__main__":
    main()
