"""Golden pipeline tests, in netpbm's manner: whole pipelines of the
installed commands on fixed synthetic input, chained through pipes exactly
as a user would type them, their outputs checked twice:

* against an **independent** reference computed here from the pipeline's own
  input (closed forms, numpy block means and quadrature, numpy's rfft, the
  coded-sampling model, ffmpeg's y4m decoder, the scene's ground-truth flow),
  with the tolerance each step allows;
* against the **stored** references in ``tests/golden/``: exact SHA-256
  checksums where the output is bit-exact by design (integer samples from
  deterministic paths), reference arrays with stated tolerances where
  floating point may differ between machines (numba, BLAS, libm). These
  guard against unintended change.

When an output change is intended, rewrite the references with
``python tests/golden/regen.py`` and say why in the commit.

A stream's checksum covers its header fields, every frame's metadata (index,
exposure window, gain, camera id, tags) and samples; not the header's free
``metadata`` (provenance, which names files).
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tvtools.frames import read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"
CHECKSUMS = GOLDEN / "checksums.json"
BIN = pathlib.Path(sys.executable).parent  # the venv's console scripts


def sh(script: str, cwd: pathlib.Path, timeout: float = 240) -> None:
    """Run a shell pipeline as a user would (pipefail: any stage's failure fails it)."""
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    r = subprocess.run(["bash", "-o", "pipefail", "-ec", script], cwd=cwd, env=env, capture_output=True,
                       timeout=timeout)
    assert r.returncode == 0, f"{script}\n{r.stderr.decode()}"


def stream_digest(path: pathlib.Path) -> str:
    """SHA-256 of a stream's header fields, per-frame metadata and samples (see the module docstring)."""
    h, frames, metas = read_all(path)
    d = hashlib.sha256()
    fields = {k: getattr(h, k) for k in ("width", "height", "channels", "dtype", "layout", "fps", "black_level",
                                         "white_level")}
    d.update(json.dumps(fields, sort_keys=True).encode())
    for f, m in zip(frames, metas, strict=True):
        d.update(json.dumps([m.index, m.t_start.hex(), m.t_end.hex(), m.gain.hex(), m.camera_id, m.tags],
                            sort_keys=True).encode())
        d.update(np.ascontiguousarray(f).astype(f.dtype.newbyteorder("<")).tobytes())
    return d.hexdigest()


def file_digest(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def subsample(a: np.ndarray) -> np.ndarray:
    """What a reference array keeps: every frame, every 4th row and column (the folder stays small)."""
    return np.ascontiguousarray(a[:, ::4, ::4], dtype=np.float32)


# -- the pipelines ---------------------------------------------------------------------------------
# Each writes its files into a fresh folder; PIPELINES[name] = (shell script, {output: kind}), kind "exact"
# (a checksum) or "array" (a stored reference array, compared with the tolerance in TOLERANCES).

PIPELINES: dict[str, tuple[str, dict[str, str]]] = {
    # a 480 Hz 16-bit grating, box-filtered to 60 Hz in float, then quantised to 8 bits for display
    "prefilter-fullbox": (
        "tv-capture -q --scene grating --size 32x4 --fps 480 --frames 96 --dtype uint16 | tee cap.tvf"
        " | tv-prefilter -q --rate 60 --kernel fullbox --dtype float32 | tee pf.tvf"
        " | tv-convert -q --dtype uint8 -o out.tvf",
        {"cap.tvf": "exact", "pf.tvf": "array", "out.tvf": "exact"},
    ),
    # the fan at 480 Hz, 8 bits, Mitchell-filtered to 60 Hz, to a y4m file for ffmpeg
    "prefilter-mitchell-y4m": (
        "tv-capture -q --scene fan --size 48x40 --fps 480 --frames 64 --dtype uint8 | tee cap.tvf"
        " | tv-prefilter -q --rate 60 --kernel mitchell --dtype float32 | tee mf.tvf"
        " | tv-convert -q --dtype uint8 -o out.y4m",
        {"cap.tvf": "exact", "mf.tvf": "array", "out.y4m": "exact"},
    ),
    # replaying a 480 Hz recording as a 120 Hz camera: four sub-frames per frame
    "capture-replay": (
        "tv-capture -q --scene grating --size 32x4 --fps 480 --frames 48 --dtype uint16 | tee hs.tvf"
        " | tv-capture -q --driver replay --source - --fps 120 -o slow.tvf",
        {"hs.tvf": "exact", "slow.tvf": "exact"},
    ),
    # band powers of a moving grating: the sliding DFT
    "fourier-power": (
        "tv-capture -q --scene grating --param speed=250 --size 32x4 --fps 500 --frames 64 --dtype float32"
        " | tee cap.tvf | tv-fourier power -q --window 16 --hop 8 --bands 0-8 -o power.tvf",
        {"power.tvf": "array"},
    ),
    # four coded cameras simulated from a high-speed stream, then reconstructed to it
    "codedsr-simulate-reconstruct": (
        "tv-capture -q --scene fan --size 32x24 --fps 480 --frames 48 --dtype float32 | tee hs.tvf"
        " | tv-codedsr -q simulate --codes 0011,0101,1001,1110 | tee cams.tvf"
        " | tv-codedsr -q reconstruct -o sr.tvf",
        {"cams.tvf": "array", "sr.tvf": "array"},
    ),
    # AEI flow from an alternate-exposure capture of the square (short, long, short without gaps)
    "aeiflow-square": (
        "tv-capture -q --scene square --size 96x64 --program alternate --short 0.1ms --long 33.33ms"
        " --gaps 0ms,0ms --dtype float32 --frames 3 | tee aei.tvf | tv-aeiflow -q --preset fast -o flow.npz",
        {"flow.npz": "array"},
    ),
}

# Stored arrays against a rerun: float32 outputs whose last bits may differ between machines.
TOLERANCES = {
    ("prefilter-fullbox", "pf.tvf"): dict(rtol=0, atol=0.05),  # code values 0..65535
    ("prefilter-mitchell-y4m", "mf.tvf"): dict(rtol=0, atol=1e-3),  # code values 0..255
    ("fourier-power", "power.tvf"): dict(rtol=1e-4, atol=1e-6),  # |X_k|^2, X_0 up to 16
    ("codedsr-simulate-reconstruct", "cams.tvf"): dict(rtol=0, atol=1e-6),  # units of white
    ("codedsr-simulate-reconstruct", "sr.tvf"): dict(rtol=0, atol=1e-5),
    ("aeiflow-square", "flow.npz"): dict(rtol=0, atol=0.02),  # px: iterative solver, early stops
}


def outputs_of(name: str, folder: pathlib.Path) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """(checksums, reference arrays) of a pipeline's outputs in ``folder``."""
    sums, arrays = {}, {}
    for out, kind in PIPELINES[name][1].items():
        p = folder / out
        if kind == "exact":
            sums[out] = file_digest(p) if p.suffix == ".y4m" else stream_digest(p)
        elif p.suffix == ".npz":
            with np.load(p) as z:
                arrays[out] = subsample(z["forward"][None])[0]
        else:
            arrays[out] = subsample(read_all(p)[1])
    return sums, arrays


def run_pipeline(name: str, folder: pathlib.Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    sh(PIPELINES[name][0], folder)


def stored(name: str) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    sums = json.loads(CHECKSUMS.read_text())[name]
    arrays = {}
    npz = GOLDEN / f"{name}.npz"
    if npz.exists():
        with np.load(npz) as z:
            arrays = {k.replace("__", "."): z[k] for k in z.files}
    return sums, arrays


def check_stored(name: str, folder: pathlib.Path) -> None:
    """The outputs against tests/golden/ (exact checksums; arrays within TOLERANCES)."""
    sums, arrays = outputs_of(name, folder)
    want_sums, want_arrays = stored(name)
    assert sums == want_sums, (f"{name}: outputs changed (if intended: python tests/golden/regen.py, and say why "
                               f"in the commit): {sums} != {want_sums}")
    assert set(arrays) == set(want_arrays)
    for out, a in arrays.items():
        np.testing.assert_allclose(a, want_arrays[out], **TOLERANCES[(name, out)],
                                   err_msg=f"{name}: {out} differs from tests/golden/{name}.npz")


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """Every pipeline, run once (two at a time), in its own folder."""
    from concurrent.futures import ThreadPoolExecutor

    root = tmp_path_factory.mktemp("golden")
    with ThreadPoolExecutor(2) as pool:
        jobs = {n: pool.submit(run_pipeline, n, root / n) for n in PIPELINES}
    for j in jobs.values():
        j.result()
    return root


# -- the independent references ---------------------------------------------------------------------

def grating(x, t0, t1, mean=0.5, amplitude=0.4, lam=16.0, v=100.0):
    """Time average of mean + A sin(2 pi (x - v t) / lam) over [t0, t1] (docs/SCENES.md), pixel centres x."""
    k = 2 * np.pi / lam
    return mean + amplitude * (np.cos(k * (x - v * t1)) - np.cos(k * (x - v * t0))) / (k * v * (t1 - t0))


def mitchell(u, b=1 / 3, c=1 / 3):
    """The Mitchell-Netravali cubic (u in output periods, support [-2, 2], integral 1)."""
    u = np.abs(u)
    inner = ((12 - 9 * b - 6 * c) * u**3 + (-18 + 12 * b + 6 * c) * u**2 + (6 - 2 * b)) / 6
    outer = ((-b - 6 * c) * u**3 + (6 * b + 30 * c) * u**2 + (-12 * b - 48 * c) * u + (8 * b + 24 * c)) / 6
    return np.where(u < 1, inner, np.where(u < 2, outer, 0.0))


def test_prefilter_fullbox(ran):
    d = ran / "prefilter-fullbox"
    h, cap, metas = read_all(d / "cap.tvf")
    t0 = np.array([m.t_start for m in metas])
    t1 = np.array([m.t_end for m in metas])
    x = np.arange(32) + 0.5
    truth = grating(x[None], t0[:, None], t1[:, None])
    assert np.abs(cap[:, 0, :].astype(float) - np.rint(truth * 65535)).max() <= 1  # the capture: closed form
    _, pf, pm = read_all(d / "pf.tvf")
    # fullbox at 60 Hz over full-period 480 Hz frames: output k is the mean of frames 8k .. 8k+7
    blocks = cap.astype(np.float64).reshape(-1, 8, 4, 32).mean(axis=1)
    assert pf.shape == blocks.shape and pf.dtype == np.float32
    np.testing.assert_allclose(pf, blocks, rtol=0, atol=0.05)
    np.testing.assert_allclose([m.t_start for m in pm], t0[::8], atol=1e-12)
    _, out, _ = read_all(d / "out.tvf")
    assert out.dtype == np.uint8 and np.abs(out - np.rint(blocks / 65535 * 255)).max() <= 1
    check_stored("prefilter-fullbox", d)


def test_prefilter_mitchell_to_y4m_read_by_ffmpeg(ran, ffmpeg_exe):
    d = ran / "prefilter-mitchell-y4m"
    _, cap, metas = read_all(d / "cap.tvf")
    _, mf, mm = read_all(d / "mf.tvf")
    T = 1 / 60
    origin = metas[0].t_start
    # output k: instant origin + (k + 2) T (the first support starts at the origin); each input frame weighted by
    # the kernel integrated over its exposure window (here its whole period), by 8-point Gauss-Legendre
    # quadrature on each window (exact: a cubic there) (the cubic pieces join at whole output periods, on window boundaries)
    g, gw = np.polynomial.legendre.leggauss(8)
    ref = []
    for k in range(mf.shape[0]):
        c = origin + (k + 2) * T
        w = np.array([np.sum(gw * mitchell(((m.t_start + m.t_end) / 2 + (m.t_end - m.t_start) / 2 * g - c) / T))
                      * (m.t_end - m.t_start) / 2 / T for m in metas])
        assert abs(w.sum() - 1) < 1e-9  # the windows tile the support
        ref.append(np.tensordot(w, cap.astype(np.float64), axes=1))
    ref = np.array(ref)
    assert mf.shape[0] == 5  # 64 frames span 8 output periods; a support spans 4 (edges drop)
    np.testing.assert_allclose(mf, ref, rtol=0, atol=2e-3)
    np.testing.assert_allclose([m.tags.get("t_center", (m.t_start + m.t_end) / 2) for m in mm],
                               origin + (np.arange(mf.shape[0]) + 2) * T, atol=1e-9)
    # ffmpeg decodes the y4m to the frames we wrote: clip(rint(filtered)) in 8 bits
    r = subprocess.run([ffmpeg_exe, "-v", "error", "-i", str(d / "out.y4m"), "-f", "rawvideo", "-pix_fmt", "gray",
                        "-"], capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr.decode()
    dec = np.frombuffer(r.stdout, np.uint8).reshape(mf.shape)
    assert np.abs(dec.astype(int) - np.clip(np.rint(ref), 0, 255)).max() <= 1
    check_stored("prefilter-mitchell-y4m", d)


def test_capture_replay(ran):
    d = ran / "capture-replay"
    _, hs, hm = read_all(d / "hs.tvf")
    _, slow, sm = read_all(d / "slow.tvf")
    # a 120 Hz continuous frame of a 480 Hz recording: the mean of its four sub-frames (photometry: the
    # integral over the open shutter / the reference exposure, which is that shutter)
    blocks = hs.astype(np.float64).reshape(-1, 4, *hs.shape[1:]).mean(axis=1)
    assert slow.shape == blocks.shape and slow.dtype == np.uint16
    assert np.abs(slow - blocks).max() <= 0.5 + 1e-9
    np.testing.assert_allclose([(m.t_start, m.t_end) for m in sm], [(hm[4 * i].t_start, hm[4 * i + 3].t_end)
                                                                   for i in range(len(sm))], atol=1e-12)
    check_stored("capture-replay", d)


def test_fourier_power(ran):
    d = ran / "fourier-power"
    _, cap, _ = read_all(d / "cap.tvf")
    _, p, pm = read_all(d / "power.tvf")
    W, hop, K = 16, 8, 9
    n_out = (cap.shape[0] - W) // hop + 1
    assert p.shape[0] == n_out * K
    X = np.fft.rfft(np.stack([cap[o * hop:o * hop + W] for o in range(n_out)]).astype(np.float64), axis=1)
    ref = (np.abs(X[:, :K]) ** 2).reshape(n_out * K, *cap.shape[1:])
    assert [m.camera_id for m in pm] == list(range(K)) * n_out
    np.testing.assert_allclose(p, ref, rtol=2e-4, atol=1e-4)
    check_stored("fourier-power", d)


def test_codedsr_simulate_reconstruct(ran):
    d = ran / "codedsr-simulate-reconstruct"
    _, hs, _ = read_all(d / "hs.tvf")
    _, cams, cm = read_all(d / "cams.tvf")
    _, sr, _ = read_all(d / "sr.tvf")
    codes = ["0011", "0101", "1001", "1110"]
    C = np.array([[int(b) for b in c] for c in codes], float)
    # u = C s per frame time, written as u / 3 (3: the longest open time in sub-frames, the reference exposure)
    s = hs.astype(np.float64).reshape(-1, 4, *hs.shape[1:])
    u = np.einsum("cj,tj...->tc...", C, s) / 3
    assert [m.camera_id for m in cm] == [0, 1, 2, 3] * s.shape[0]
    np.testing.assert_allclose(cams, u.reshape(cams.shape), rtol=0, atol=2e-6)
    # no noise: the reconstruction is the high-speed stream
    np.testing.assert_allclose(sr, hs, rtol=0, atol=2e-5)
    check_stored("codedsr-simulate-reconstruct", d)


def test_aeiflow_square(ran):
    from tvtools.scenes import get_scene

    d = ran / "aeiflow-square"
    _, _, metas = read_all(d / "aei.tvf")
    with np.load(d / "flow.npz") as z:
        fwd = z["forward"]
    scene = get_scene("square", width=96, height=64)
    mid = [(m.t_start + m.t_end) / 2 for m in metas]
    truth = scene.flow(mid[0], mid[2])  # I1 -> I2, (dx, dy) px: 10 px right on the square, 15 down around it
    valid = scene.occlusion(mid[0], mid[2]).valid  # seen at both times (not occluded, not out of the frame)
    epe = np.hypot(*(fwd - truth).transpose(2, 0, 1))[valid]
    # the paper's 0.52 px on the full-size square; this 96x64 crop (the 80 px square nearly fills it) at the fast
    # preset: the bulk of the pixels within a fraction of a pixel, the outline's blur band worse
    assert fwd.shape == truth.shape and valid.mean() > 0.8
    assert np.median(epe) < 0.25 and epe.mean() < 1.5, (np.median(epe), epe.mean())
    check_stored("aeiflow-square", d)


def test_references_are_small_and_complete():
    sums = json.loads(CHECKSUMS.read_text())
    assert set(sums) == set(PIPELINES)
    for name, (_, outs) in PIPELINES.items():
        assert set(sums[name]) == {o for o, k in outs.items() if k == "exact"}
    assert sum(p.stat().st_size for p in GOLDEN.iterdir() if p.is_file()) < 200 * 1024
