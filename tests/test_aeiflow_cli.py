"""tv-aeiflow, the command: inputs (three files, a stream from tv-capture,
image pairs), outputs (npz, .flo, PNG, interpolated frames), metadata
handling, errors, the man page and the example script."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer, read_all
from tvtools.frames.flo import read_flo

ROOT = pathlib.Path(__file__).resolve().parents[1]


def aeiflow() -> list[str]:
    """The command line of tv-aeiflow: the module itself, so the tests do not
    depend on how fresh the installed console script is."""
    return [sys.executable, "-m", "tvtools.aeiflow.cli"]


def run(args, **kw):
    return subprocess.run(args, capture_output=True, timeout=300, **kw)


def one_line_error(r, *words):
    assert r.returncode == 2, (r.returncode, r.stderr)
    err = r.stderr.decode()
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def spectrum(h, w, seed=0, sigma=0.1):
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.normal(size=(h, w)))
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    return f * np.exp(-(fx ** 2 + fy ** 2) / (2 * sigma ** 2))


def shifted(spec, dx, dy):
    h, w = spec.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    img = np.real(np.fft.ifft2(spec * np.exp(-2j * np.pi * (fx * dx + fy * dy))))
    return img


def write_frame(path, data, meta, fmt=None, **hmeta):
    data = np.asarray(data, np.float32)
    h = StreamHeader.for_array(data, metadata=hmeta)
    with open_writer(path, h, format=fmt) as w:
        w.write(Frame(data, meta))


def timed_triple(tmp_path, d=(5.0, 2.0), short=0.004, long=0.02, gaps=(0.006, 0.002), compensated=True):
    """Three .tvf files of a translating texture with exposure windows, and
    the displacement between the short images' mid-exposure times. Values
    follow the sensor model (gain x exposure time x intensity): compensated
    short frames carry gain long/short, else the long frame is long/short
    times brighter."""
    spec = spectrum(64, 80, 3)
    t1m = short / 2
    tl0 = short + gaps[0]
    tl1 = tl0 + long
    t2m = tl1 + gaps[1] + short / 2
    total = t2m - t1m
    base = shifted(spec, 0, 0)
    lo, hi = base.min() - 0.5, base.max() + 0.5

    def img(frac):
        return 0.2 + 0.6 * (shifted(spec, d[0] * frac, d[1] * frac) - lo) / (hi - lo)

    ts = ((tl0 - t1m) + (np.arange(300) + 0.5) / 300 * long) / total
    blur = np.mean([img(t) for t in ts], axis=0) * (1.0 if compensated else long / short)
    gain_s = long / short if compensated else 1.0
    files = []
    for name, data, t0, t1 in (("s1", img(0), 0.0, short), ("l", blur, tl0, tl1),
                               ("s2", img(1), tl1 + gaps[1], tl1 + gaps[1] + short)):
        p = tmp_path / f"{name}.tvf"
        write_frame(p, data, FrameMeta(t_start=t0, t_end=t1, gain=1.0 if name == "l" else gain_s,
                                       tags={"exposure": "short" if name != "l" else "long"}))
        files.append(str(p))
    tau1 = (tl0 - t1m) / long
    tau2 = (t2m - tl1) / long
    return files, np.array(d), (tau1, tau2)


def test_three_files_with_exposure_metadata(tmp_path):
    files, d, (tau1, tau2) = timed_triple(tmp_path, compensated=False)
    out = tmp_path / "flow.npz"
    r = run(aeiflow() + files + ["-o", str(out), "--flo", str(tmp_path / "f"), "--png", str(tmp_path / "f.png")])
    assert r.returncode == 0, r.stderr
    err = r.stderr.decode()
    assert "exposure metadata" in err and "long image x0.2 " in err  # gain x exposure time: 4 ms / 20 ms
    z = np.load(out)
    assert z["w1"].shape == (64, 80, 2) and z["s"].shape == (64, 80) and z["forward"].shape == (64, 80, 2)
    np.testing.assert_allclose(z["tau"], [tau1, tau2], rtol=1e-9)
    assert float(z["gain"]) == pytest.approx(0.2)
    inner = (slice(12, -12), slice(12, -12))
    assert np.median(np.hypot(*(z["forward"][inner] - d).transpose(2, 0, 1))) < 0.2
    np.testing.assert_array_equal(read_flo(tmp_path / "f.forward.flo"), z["forward"].astype(np.float32))
    for name in ("backward", "w1", "w2"):
        assert (tmp_path / f"f.{name}.flo").exists()
    import imageio.v3 as iio

    png = iio.imread(tmp_path / "f.png")
    assert png.shape == (64, 80, 3) and png.dtype == np.uint8


def test_png_inputs_without_metadata(tmp_path):
    import imageio.v3 as iio

    spec = spectrum(48, 64, 4)
    blur = np.mean([shifted(spec, 3 * (q + 0.5) / 200, 0) for q in range(200)], axis=0)
    imgs = [shifted(spec, 0, 0), blur, shifted(spec, 3, 0)]
    lo = min(i.min() for i in imgs)
    hi = max(i.max() for i in imgs)
    paths = []
    for k, im in enumerate(imgs):
        p = tmp_path / f"{k}.png"
        iio.imwrite(p, np.rint((im - lo) / (hi - lo) * 255).astype(np.uint8))
        paths.append(str(p))
    out = tmp_path / "o.npz"
    # the images were averaged in code values, so they are read as linear
    r = run(aeiflow() + [paths[0], paths[1], paths[2], "-o", str(out), "--linear"])
    assert r.returncode == 0, r.stderr
    assert "no exposure metadata" in r.stderr.decode()
    z = np.load(out)
    np.testing.assert_array_equal(z["tau"], [0, 0])
    assert abs(np.median(z["forward"][10:-10, 10:-10, 0]) - 3) < 0.3


def test_stream_from_tv_capture_triple_by_triple(tmp_path, tv):
    cap = run([tv("tv-capture"), "--scene", "translate", "--size", "96x64", "--param", "object_width=40",
               "--param", "object_height=30", "--param", "speed=8", "--program", "alternate", "--short", "2ms",
               "--long", "30ms", "--gaps", "1ms,1ms", "--dtype", "float32", "--frames", "5"])
    assert cap.returncode == 0, cap.stderr
    r = run(aeiflow() + ["-", "--preset", "fast", "-o", str(tmp_path / "f%d.npz"), "--interpolate", "3"],
            input=cap.stdout)
    assert r.returncode == 0, r.stderr
    assert r.stderr.decode().count("triple") >= 2
    z0, z1 = np.load(tmp_path / "f0.npz"), np.load(tmp_path / "f1.npz")
    assert z0["w1"].shape == (64, 96, 2)
    np.testing.assert_allclose(z0["tau"], [(1e-3 + 1e-3) / 30e-3, (1e-3 + 1e-3) / 30e-3], rtol=1e-6)
    assert z1["window_long"][0] > z0["window_long"][1]
    # the frames: 3 per triple, and the last short image
    path = tmp_path / "slow.tvf"
    path.write_bytes(r.stdout)
    header, frames, metas = read_all(str(path))
    assert frames.shape == (7, 64, 96)
    times = [m.t_start for m in metas]
    assert all(b > a for a, b in zip(times, times[1:], strict=False))
    assert all(m.tags["interpolated"] for m in metas)
    _, src, src_meta = read_all("-" if False else _save(tmp_path, cap.stdout))
    # fraction 0 of each triple is its first short image, the last frame the final short image
    np.testing.assert_allclose(frames[0], src[0], atol=1e-5)
    np.testing.assert_allclose(frames[3], src[2], atol=1e-5)
    np.testing.assert_allclose(frames[-1], src[4], atol=1e-5)
    assert times[0] == pytest.approx(src_meta[0].t_mid) and times[-1] == pytest.approx(src_meta[4].t_mid)


def _save(tmp_path, data):
    p = tmp_path / "capture.tvf"
    p.write_bytes(data)
    return str(p)


def test_tvl1_mode_on_an_image_pair(tmp_path):
    spec = spectrum(48, 64, 5)
    a, b = tmp_path / "a.tvf", tmp_path / "b.tvf"
    write_frame(a, shifted(spec, 0, 0), FrameMeta())
    write_frame(b, shifted(spec, -1.5, 2.0), FrameMeta())
    out = tmp_path / "t.npz"
    r = run(aeiflow() + ["--mode", "tvl1", str(a), str(b), "-o", str(out), "--flo", str(tmp_path / "t")])
    assert r.returncode == 0, r.stderr
    z = np.load(out)
    np.testing.assert_array_equal(z["flow"], z["forward"])
    inner = z["flow"][8:-8, 8:-8]
    assert abs(np.median(inner[..., 0]) + 1.5) < 0.05 and abs(np.median(inner[..., 1]) - 2.0) < 0.05
    np.testing.assert_array_equal(read_flo(tmp_path / "t.forward.flo"), z["flow"])


def test_user_errors_are_one_line(tmp_path):
    files, _, _ = timed_triple(tmp_path)
    one_line_error(run(aeiflow() + files[:2] + ["-o", str(tmp_path / "x.npz")]), "takes 1 or 3 inputs")
    one_line_error(run(aeiflow() + files), "nothing to write")
    one_line_error(run(aeiflow() + files + ["-o", str(tmp_path / "x.npz"), "--preset", "slow"]), "--preset")
    one_line_error(run(aeiflow() + files + ["-o", str(tmp_path / "x.npz"), "--gaps", "0.1"]), "--gaps")
    one_line_error(run(aeiflow() + files + ["-o", str(tmp_path / "x.npz"), "--gain", "loud"]), "--gain")
    one_line_error(run(aeiflow() + ["--mode", "tvl1"] + files[:2] + ["--interpolate", "2"]), "--mode aei")
    bad = tmp_path / "nan.tvf"
    data = np.zeros((16, 16), np.float32)
    data[3, 3] = np.nan
    write_frame(bad, data, FrameMeta())
    one_line_error(run(aeiflow() + [str(bad), files[1], files[2], "-o", str(tmp_path / "x.npz")]), "NaN")
    shorts = tmp_path / "shorts.tvf"
    h = StreamHeader.for_array(np.zeros((16, 16), np.float32))
    with open_writer(shorts, h) as w:
        for k in range(3):
            w.write(Frame(np.zeros((16, 16), np.float32), FrameMeta(index=k, t_start=k, t_end=k + 0.001,
                                                                    tags={"exposure": "short"})))
    one_line_error(run(aeiflow() + [str(shorts), "-q", "-o", str(tmp_path / "x.npz")]), "no short-long-short triple")


def test_frames_already_produced_are_flushed_on_error(tmp_path):
    """A stream whose fourth frame holds NaN: the first triple's frames come
    out, then one error line and exit status 2."""
    spec = spectrum(32, 48, 6)
    h = StreamHeader.for_array(np.zeros((32, 48), np.float32))
    src = tmp_path / "src.tvf"
    with open_writer(src, h) as w:
        for k in range(5):
            img = (0.5 + shifted(spec, k, 0)).astype(np.float32)
            if k == 3:
                img[0, 0] = np.nan
            w.write(Frame(img, FrameMeta(index=k, t_start=k, t_end=k + 0.5,
                                         tags={"exposure": "short" if k % 2 == 0 else "long"})))
    out = tmp_path / "slow.tvf"
    r = run(aeiflow() + [str(src), "-q", "--preset", "fast", "--interpolate", "2", "--frames-output", str(out)])
    one_line_error(r, "NaN")
    from tvtools.frames import open_reader

    got = 0
    with pytest.raises(Exception, match="(?i)trunc|end"):  # noqa: B017  the stream stops without its end record
        with open_reader(str(out)) as rd:
            for _ in rd:
                got += 1
    assert got == 2


def test_help_is_cheap_and_lists_examples():
    code = "import sys, tvtools.aeiflow.cli; print('numba' in sys.modules, 'scipy' in sys.modules)"
    r = run([sys.executable, "-c", code])
    assert r.stdout.split() == [b"False", b"False"]
    r = run(aeiflow() + ["--help"])
    assert r.returncode == 0 and b"Examples:" in r.stdout


def test_man_page_documents_every_option():
    from tvtools.cli import manpages

    have = manpages.command_options("tvtools.aeiflow.cli")
    page = manpages.page_options(ROOT / "man" / "tv-aeiflow.1")
    assert have - page == set(), have - page
    assert page - have == set(), page - have


def test_example_script_runs(tmp_path, tv):
    """examples/aeiflow.sh on a small capture, with PATH giving tv-aeiflow."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    shim = bindir / "tv-aeiflow"
    shim.write_text(f"#!/bin/sh\nexec {sys.executable} -m tvtools.aeiflow.cli \"$@\"\n")
    shim.chmod(0o755)
    env = dict(os.environ, PATH=f"{bindir}{os.pathsep}{pathlib.Path(tv('tv-capture')).parent}{os.pathsep}"
               f"{os.environ.get('PATH', '')}", SIZE="96x64", FRAMES="3", SLOWMO="3", PRESET="fast")
    out = tmp_path / "out"
    r = run(["bash", str(ROOT / "examples" / "aeiflow.sh"), str(out)], env=env)
    assert r.returncode == 0, (r.stdout.decode()[-2000:], r.stderr.decode()[-2000:])
    assert (out / "flow_00.png").exists() and (out / "flow_00.npz").exists()
    assert (out / "flow_00.forward.flo").exists() and (out / "slowmo.mp4").stat().st_size > 0
    _, frames, _ = read_all(str(out / "slowmo.tvf"))
    assert frames.shape[0] == 4


def test_tvl1_stream_to_one_npz(tmp_path, tv):
    """--mode tvl1 on a stream of N frames writes the N - 1 flows stacked in one .npz (this crashed with a
    KeyError once: two-frame flows carry no parameters); the grating moves 2 px per frame (100 px/s, 50 fps)."""
    cap = run([tv("tv-capture"), "--scene", "grating", "--size", "64x24", "--fps", "50", "--exposure", "0.1ms",
               "--dtype", "float32", "--frames", "4"])
    assert cap.returncode == 0, cap.stderr
    r = run(aeiflow() + ["--mode", "tvl1", "-", "--preset", "fast", "-o", str(tmp_path / "f.npz")], input=cap.stdout)
    assert r.returncode == 0, r.stderr
    z = np.load(tmp_path / "f.npz")
    assert z["forward"].shape == (3, 24, 64, 2) and "params" not in z.files
    inner = z["forward"][:, 4:-4, 8:-8]
    assert np.abs(np.median(inner[..., 0], axis=(1, 2)) - 2.0).max() < 0.3  # fast preset, a 1-D pattern
    assert np.abs(np.median(inner[..., 1])) < 0.1
