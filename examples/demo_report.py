"""The demo's report: each result of examples/demo.sh measured against the scenes' ground truth.

    python examples/demo_report.py OUT

Reads what demo.sh wrote under OUT (the streams, OUT/timings.tsv, the PNG stills in OUT/png/) and writes
OUT/report.md and OUT/index.html (the same content, pictures side by side) and OUT/report.json (the
numbers). Ground truth comes from the scenes themselves, rebuilt from each capture's metadata (scene
name and parameters), so every figure is an independent check of a tool's output:

* tv-prefilter: the fan's apparent rotation between 60 fps output frames against its true rotation
  (tvtools.prefilter.wagonwheel): how many steps run backwards (the wagon-wheel effect);
* tv-fourier: the streamed coefficients against numpy.fft.rfft of the same windows;
* tv-codedsr: the reconstructed 500 fps frames against the captured ones (MSE, PSNR), beside the
  noise the code's F predicts;
* tv-aeiflow: the forward flow against the scene's true flow (mean endpoint and angular error);
* tv-smear: PSNR of the smeared frames and of the sharp input against the scene's true motion blur.
"""

from __future__ import annotations

import html
import json
import pathlib
import sys

import numpy as np


def load(path):
    from tvtools.frames import read_all

    return read_all(str(path))


def scene_of(header):
    """The scene a capture was rendered from, with the capture's parameters."""
    from tvtools.scenes import get_scene

    src = header.metadata["source"]
    while "recording_source" in src:  # replayed: the scene behind the recording
        src = src["recording_source"]
    return get_scene(src["scene"], **src["params"])


def psnr(mse: float) -> float:
    return float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf")


def prefilter_section(out, timings):
    from tvtools.prefilter.wagonwheel import fan_directions

    h, _, _ = load(out / "fan500.tvf")
    scene = scene_of(h)
    rows = []
    for k in ("point", "fullbox", "mitchell"):
        _, frames, metas = load(out / f"fan60_{k}.tvf")
        taus = np.array([m.tags["t_center"] for m in metas])
        chars, back = fan_directions(frames.astype(np.float64) / 65535, taus, scene)
        rows.append({"kernel": k, "frames": len(frames), "backward_steps": back, "steps": chars,
                     "seconds": timings.get(f"prefilter {k}")})
    return rows


def fourier_section(out):
    _, x, _ = load(out / "fan500.tvf")
    z = np.load(out / "fan_spectrum.npz")
    c, first, w = z["coefficients"], z["first_frame"], int(z["window"])
    worst = 0.0
    for j in np.linspace(0, len(first) - 1, 6).astype(int):
        ref = np.fft.rfft(x[first[j]:first[j] + w].astype(np.float64) - float(z["black_level"]), axis=0)
        ref = ref[z["bands"]]
        worst = max(worst, float(np.abs(c[j] - ref).max() / np.abs(ref).max()))
    # power-weighted mean AC band over the blades' annulus, first and last window: the spin-up
    H, W = c.shape[-2:]
    yy, xx = np.mgrid[:H, :W]
    r = np.hypot(xx + 0.5 - W / 2, yy + 0.5 - H / 2) / (0.45 * min(W, H))
    ring = (r > 0.35) & (r < 0.9)
    p = (np.abs(c[:, 1:]) ** 2)[..., ring].sum(axis=-1)
    mean_hz = (p * z["frequency_hz"][1:]).sum(axis=1) / np.maximum(p.sum(axis=1), 1e-30)
    # the true blade-passing frequency (3 blades) at the centre of the half-way and the last window
    h, _, _ = load(out / "fan500.tvf")
    prof = scene_of(h).profile
    mid = len(first) // 2
    fps = float(z["fps"])

    def blade_hz(j):
        t = (first[j] + np.array([0.0, w])) / fps
        return float(3 * np.diff(prof.angle(t))[0] / (2 * np.pi) / (w / fps))

    return {"windows": int(len(first)), "window": w, "max_rel_error_vs_numpy": worst,
            "mean_ac_hz_mid": float(mean_hz[mid]), "mean_ac_hz_last": float(mean_hz[-1]),
            "blade_hz_mid": blade_hz(mid), "blade_hz_last": blade_hz(len(first) - 1)}


def codedsr_section(out, timings):
    _, truth, tm = load(out / "fan500.tvf")
    truth = truth.astype(np.float64) / 65535
    start = {round(m.t_start, 9): i for i, m in enumerate(tm)}
    rows = []
    for prog in ("coded", "box", "point"):
        h, sr, ms = load(out / f"sr_{prog}.tvf")
        idx = np.array([start[round(m.t_start, 9)] for m in ms])
        mse = float(np.mean((sr.astype(np.float64) - truth[idx]) ** 2))
        rows.append({"program": prog, "frames": len(sr), "mse": mse, "psnr_db": psnr(mse),
                     "predicted_noise_mse": h.metadata.get("codedsr", {}).get("predicted_mse"),
                     "seconds": timings.get(f"codedsr reconstruct {prog}")})
    return rows


def aeiflow_section(out, timings):
    h, frames, ms = load(out / "square_aei.tvf")
    scene = scene_of(h)
    gt = scene.flow(ms[0].t_mid, ms[2].t_mid)
    occ = scene.occlusion(ms[0].t_mid, ms[2].t_mid)
    f = np.load(out / "square_flow.npz")["forward"]
    ee = np.hypot(*(f - gt).transpose(2, 0, 1))
    # angular error of the space-time vectors (u, v, 1), Barron et al.
    num = (f * gt).sum(-1) + 1
    den = np.sqrt(((f ** 2).sum(-1) + 1) * ((gt ** 2).sum(-1) + 1))
    ae = np.degrees(np.arccos(np.clip(num / den, -1, 1)))
    valid = ~occ.outside if occ.outside is not None else np.ones(ee.shape, bool)
    vis = valid & ~occ.mask
    return {"mee_all": float(ee[valid].mean()), "mae_all": float(ae[valid].mean()),
            "mee_non_occluded": float(ee[vis].mean()), "mee_occluded": float(ee[valid & occ.mask].mean()),
            "true_motion_px": [float(np.abs(gt[..., 0]).max()), float(np.abs(gt[..., 1]).max())],
            "seconds": timings.get("aeiflow")}


def smear_section(out, timings):
    h, sharp, ms = load(out / "stopmotion.tvf")
    _, smeared, _ = load(out / "stopmotion_smeared.tvf")
    scene = scene_of(h)
    period = 1.0 / scene.params["fps"]
    shutter = 0.5 * period
    white = 65535.0
    e_smear, e_sharp = [], []
    for k, m in enumerate(ms):
        t = m.t_mid
        truth = scene.exposure(t - shutter / 2, t + shutter / 2)
        e_smear.append(np.mean((smeared[k] / white - truth) ** 2))
        e_sharp.append(np.mean((sharp[k] / white - truth) ** 2))
    return {"frames": len(ms), "shutter_s": shutter, "psnr_smeared_db": psnr(float(np.mean(e_smear))),
            "psnr_sharp_db": psnr(float(np.mean(e_sharp))), "seconds": timings.get("smear")}


def _table(head, rows):
    return ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|",
            *("| " + " | ".join(str(c) for c in r) + " |" for r in rows)]


def _pics(names, captions):
    return ["| " + " | ".join(captions) + " |", "|" + "|".join(" :---: " for _ in names) + "|",
            "| " + " | ".join(f"![{c}](png/{n}.png)" for n, c in zip(names, captions, strict=True)) + " |"]


def _s(x):
    return "–" if x is None else f"{x:.2f} s"


def write_report(out, r):
    t = r["timings"]
    L = ["# tvtools demo", "",
         "Everything below was made by `make demo` (examples/demo.sh) on the built-in synthetic camera and "
         "measured against the scenes' exact ground truth by examples/demo_report.py; times are wall-clock "
         "on this machine.", "",
         "## 1. Capture: the fan at 500 fps", "",
         f"`tv-capture --scene fan` spinning up from rest to 20 rev/s: {r['capture']['frames']} frames of "
         f"{r['capture']['size']} in {_s(t.get('capture'))} (exact exposure integrals, 1.9 ms each).", "",
         "## 2. tv-prefilter: the wagon-wheel effect", "",
         "Each 60 fps output against the fan's true rotation: `+` forward, `-` backwards, `.` blurred.", ""]
    L += _table(["kernel", "frames", "backward steps", "time", "steps"],
                [[p["kernel"], p["frames"], p["backward_steps"], _s(p["seconds"]), f"`{p['steps']}`"]
                 for p in r["prefilter"]])
    L += ["", *_pics(["fan500", "fan60_point", "fan60_fullbox", "fan60_mitchell"],
                     ["500 fps input", "point", "fullbox", "mitchell"]), "",
          "MP4s: `fan60_point.mp4`, `fan60_fullbox.mp4`, `fan60_mitchell.mp4`.", "",
          "## 3. tv-fourier: per-pixel temporal DFT", ""]
    f = r["fourier"]
    L += [f"{f['windows']} windows of W = {f['window']}: largest error of the streamed coefficients against "
          f"numpy.fft.rfft {f['max_rel_error_vs_numpy']:.1e} (relative). Power-weighted mean AC frequency on "
          f"the blades {f['mean_ac_hz_mid']:.0f} Hz half-way through, {f['mean_ac_hz_last']:.0f} Hz in the last "
          f"window, as the true blade-passing frequency rises from {f['blade_hz_mid']:.0f} to "
          f"{f['blade_hz_last']:.0f} Hz (the texture on the blades adds higher harmonics). maxfreq in "
          f"{_s(t.get('fourier maxfreq'))}.", "",
          *_pics(["fan_maxfreq"], ["dominant band (blue low, red high; black static)"]), "",
          "## 4. tv-codedsr: four coded cameras at 125 fps back to 500 fps", ""]
    L += _table(["sampling", "frames", "MSE vs truth", "PSNR", "predicted noise MSE", "time"],
                [[c["program"], c["frames"], f"{c['mse']:.2e}", f"{c['psnr_db']:.1f} dB",
                  "–" if c["predicted_noise_mse"] is None else f"{c['predicted_noise_mse']:.2e}", _s(c["seconds"])]
                 for c in r["codedsr"]])
    L += ["", *_pics(["fan500", "sr_coded", "sr_box", "sr_point"], ["truth", "coded", "box", "point"]), "",
          "## 5. tv-aeiflow: motion and occlusion from short / long / short exposures", ""]
    a = r["aeiflow"]
    L += [f"Mean endpoint error {a['mee_all']:.3f} px over all pixels ({a['mae_all']:.2f}°), "
          f"{a['mee_non_occluded']:.3f} px on non-occluded, {a['mee_occluded']:.3f} px on occluded ones; "
          f"true motion up to {a['true_motion_px'][0]:.0f} px across, {a['true_motion_px'][1]:.0f} px down; "
          f"{_s(a['seconds'])}.", "",
          *_pics(["square_long", "square_flow-0000"], ["long exposure", "estimated flow"]), "",
          "`square_slowmo.mp4`: 8 frames interpolated per pair with the occlusion times (Eq. 9).", "",
          "## 6. tv-smear: motion blur for stop motion", ""]
    s = r["smear"]
    L += [f"{s['frames']} frames, 180° shutter ({s['shutter_s'] * 1e3:.1f} ms): PSNR against the true motion "
          f"blur {s['psnr_smeared_db']:.1f} dB smeared, {s['psnr_sharp_db']:.1f} dB for the sharp input; "
          f"{_s(s['seconds'])}.", "",
          *_pics(["stopmotion_sharp", "stopmotion_smeared"], ["input (sharp)", "tv-smear"]), ""]
    md = "\n".join(L) + "\n"
    (out / "report.md").write_text(md)
    (out / "index.html").write_text(_html(md))


def _html(md: str) -> str:
    """A minimal Markdown-to-HTML rendering of the report (headings, paragraphs, tables, images)."""
    import re

    def inline(s):
        s = html.escape(s)
        s = re.sub(r"!\[([^\]]*)\]\(([^)]*)\)", r'<img src="\2" alt="\1" style="max-width:100%">', s)
        return re.sub(r"`([^`]*)`", r"<code>\1</code>", s)

    body, lines, i = [], md.splitlines(), 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("#"):
            n = len(ln) - len(ln.lstrip("#"))
            body.append(f"<h{n}>{inline(ln[n:].strip())}</h{n}>")
        elif ln.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip("|").split("|")]
                if not all(set(c) <= set(":- ") for c in cells):
                    rows.append(cells)
                i += 1
            i -= 1
            body.append("<table border=1 cellpadding=4>" + "".join(
                "<tr>" + "".join(f"<{'th' if k == 0 else 'td'}>{inline(c)}</{'th' if k == 0 else 'td'}>"
                                 for c in r) + "</tr>" for k, r in enumerate(rows)) + "</table>")
        elif ln.strip():
            body.append(f"<p>{inline(ln)}</p>")
        i += 1
    return ("<!doctype html><meta charset=utf-8><title>tvtools demo</title>"
            "<body style='font-family:sans-serif;max-width:70em;margin:auto'>" + "\n".join(body) + "</body>\n")


STRIPS = {  # side-by-side composites of the stills (the README's tour shows these)
    "strip_prefilter": ["fan500", "fan60_point", "fan60_fullbox", "fan60_mitchell"],
    "strip_codedsr": ["fan500", "sr_coded", "sr_box", "sr_point"],
    "strip_aeiflow": ["square_long", "square_flow-0000"],
    "strip_smear": ["stopmotion_sharp", "stopmotion_smeared"],
}


def write_strips(out) -> None:
    """OUT/png/strip_*.png: each row of stills side by side, 4 px apart, as 8-bit RGB."""
    import imageio.v3 as iio

    for name, parts in STRIPS.items():
        ims = []
        for part in parts:
            im = np.asarray(iio.imread(out / "png" / f"{part}.png"))
            im = np.repeat(im[..., None], 3, axis=2) if im.ndim == 2 else im[..., :3]
            if im.dtype != np.uint8:
                im = (im / np.iinfo(im.dtype).max * 255 + 0.5).astype(np.uint8)
            ims.append(im)
        h = max(i.shape[0] for i in ims)
        ims = [np.pad(i, ((0, h - i.shape[0]), (0, 4), (0, 0)), constant_values=255) for i in ims]
        iio.imwrite(out / "png" / f"{name}.png", np.concatenate(ims, axis=1)[:, :-4])


def main() -> None:
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "demo-out")
    timings = {}
    for line in (out / "timings.tsv").read_text().splitlines():
        name, sec = line.rsplit("\t", 1)
        timings[name] = float(sec)
    h, frames, _ = load(out / "fan500.tvf")
    r = {"timings": timings, "capture": {"frames": len(frames), "size": f"{h.width}x{h.height}"},
         "prefilter": prefilter_section(out, timings), "fourier": fourier_section(out),
         "codedsr": codedsr_section(out, timings), "aeiflow": aeiflow_section(out, timings),
         "smear": smear_section(out, timings)}
    (out / "report.json").write_text(json.dumps(r, indent=1) + "\n")
    write_report(out, r)
    write_strips(out)
    for p in r["prefilter"]:
        print(f"   prefilter {p['kernel']:8} backward steps {p['backward_steps']:3d} of {p['frames'] - 1}")
    print(f"   fourier  coefficients vs numpy rfft: {r['fourier']['max_rel_error_vs_numpy']:.1e}")
    for c in r["codedsr"]:
        print(f"   codedsr  {c['program']:6} PSNR {c['psnr_db']:.1f} dB")
    print(f"   aeiflow  MEE {r['aeiflow']['mee_all']:.3f} px")
    print(f"   smear    PSNR {r['smear']['psnr_smeared_db']:.1f} dB (sharp input {r['smear']['psnr_sharp_db']:.1f} dB)")


if __name__ == "__main__":
    main()
