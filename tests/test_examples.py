"""The shipped examples run (the demo script end to end, on synthetic input)."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np

from tvtools.frames import read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_demo_script(tmp_path):
    env = dict(os.environ, PATH=str(pathlib.Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
    r = subprocess.run(["bash", str(ROOT / "examples" / "demo.sh"), str(tmp_path / "out")], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    h, frames, ms = read_all(out / "testsrc2.tvf")
    assert frames.shape == (120, 240, 320) and h.fps == 60.0
    h, frames, ms = read_all(out / "square_alternate.tvf")
    assert [m.tags["exposure"] for m in ms] == ["short", "long"] * 3
    h, png, _ = read_all(out / "grating_png")
    _, npz, _ = read_all(out / "grating.npz")
    assert png.dtype == np.uint16 and np.array_equal(png, npz[:4])
    assert (out / "grating.mp4").stat().st_size > 1000 and (out / "README.md").exists()
