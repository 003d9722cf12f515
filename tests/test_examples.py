"""The demo (examples/demo.sh + examples/demo_report.py) end to end, on a small fan.

The report's figures are each tool's output measured against the scenes' ground truth; the
assertions here are the papers' claims about them, so a tool that regresses fails this test:
Mitchell pre-filtering removes the wagon-wheel effect that point sampling shows (000), the streamed
DFT matches numpy's, coded sampling beats box sampling (002), AEI flow is sub-pixel on square (001),
and smearing brings the sharp stop-motion frames closer to the true motion blur (003).
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np

from tvtools.frames import read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_demo_script(tmp_path):
    env = dict(os.environ, PATH=str(pathlib.Path(sys.executable).parent) + os.pathsep + os.environ["PATH"],
               SIZE="96x90")
    out = tmp_path / "out"
    r = subprocess.run(["bash", str(ROOT / "examples" / "demo.sh"), str(out)], env=env,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert f"Results are in {out}/" in r.stdout
    h, frames, ms = read_all(out / "fan500.tvf")
    assert frames.shape == (625, 90, 96) and h.fps == 500.0
    rep = json.loads((out / "report.json").read_text())
    back = {p["kernel"]: p["backward_steps"] for p in rep["prefilter"]}
    assert back["mitchell"] == 0 and back["point"] >= 10, back
    assert rep["fourier"]["max_rel_error_vs_numpy"] < 1e-6
    psnr = {c["program"]: c["psnr_db"] for c in rep["codedsr"]}
    assert psnr["coded"] > psnr["box"], psnr
    coded = next(c for c in rep["codedsr"] if c["program"] == "coded")
    assert abs(coded["mse"] / coded["predicted_noise_mse"] - 1) < 0.2  # noise-limited, as F predicts
    assert rep["aeiflow"]["mee_all"] < 0.6, rep["aeiflow"]
    assert rep["smear"]["psnr_smeared_db"] > rep["smear"]["psnr_sharp_db"], rep["smear"]
    html = (out / "index.html").read_text()
    for name in ("fan60_mitchell", "sr_coded", "square_flow-0000", "stopmotion_smeared"):
        assert f"png/{name}.png" in html and (out / "png" / f"{name}.png").stat().st_size > 200
    for mp4 in ("fan60_point", "fan60_mitchell", "sr_coded_slowmo", "square_slowmo", "stopmotion_smeared"):
        assert (out / f"{mp4}.mp4").stat().st_size > 1000
    assert set(rep["timings"]) >= {"capture", "prefilter mitchell", "aeiflow", "smear"}
    assert np.all(np.array(list(rep["timings"].values())) > 0)


def test_make_grating_npz_is_read_with_its_times(tmp_path, tv):
    """examples/make_grating.py's .npz: a valid tvtools input whose frames are the grating's exposure
    averages (checked against a 2000-point midpoint rule of the formula, not the script's closed form)."""
    out = tmp_path / "g.npz"
    subprocess.run([sys.executable, str(ROOT / "examples" / "make_grating.py"), str(out)], check=True, timeout=60)
    h, frames, ms = read_all(out)
    assert frames.shape == (100, 64, 256) and frames.dtype == np.uint16
    assert np.allclose([m.t_end - m.t_start for m in ms], 1.9e-3) and np.allclose(ms[7].t_start, 7 / 500)
    x = np.arange(256) + 0.5
    for k in (0, 37, 99):
        t = ms[k].t_start + (np.arange(2000) + 0.5) / 2000 * 1.9e-3
        ref = (0.5 + 0.4 * np.sin(2 * np.pi * (x[None] - 100.0 * t[:, None]) / 16.0)).mean(axis=0)
        assert np.abs(frames[k, 10] / 65535 - ref).max() < 1.0 / 65535
    r = subprocess.run([tv("tv-info"), str(out)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "256x64" in r.stdout
