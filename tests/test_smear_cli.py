"""tv-smear as a command: a tv-capture pipe (metadata = the virtual shutter, the input's size and type),
the true blur of the stopmotion scene, exact copies of static input, one-line errors with exit 2, the real
footage in ../shared/data, and the example pipeline."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer, read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]


def run(args, **kw):
    kw.setdefault("capture_output", True)
    return subprocess.run(args, timeout=240, **kw)


def write_stream(path, frames, fps=24.0, dtype="float32"):
    frames = np.asarray(frames)
    h = StreamHeader(width=frames.shape[2], height=frames.shape[1], channels=1 if frames.ndim == 3 else 3,
                     dtype=dtype, layout="mono" if frames.ndim == 3 else "rgb", fps=fps)
    with open_writer(str(path), h) as w:
        for k, f in enumerate(frames):
            w.write(Frame(np.ascontiguousarray(f.astype(dtype)), FrameMeta(index=k, t_start=k / fps,
                                                                          t_end=k / fps + 1e-4)))


def test_capture_pipe_keeps_size_type_and_sets_the_shutter(tv, tmp_path):
    cap = subprocess.Popen([tv("tv-capture"), "--scene", "stopmotion", "--size", "96x72", "--param", "fps=24",
                            "--param", "step=8", "--fps", "24", "--exposure", "0.1ms", "--frames", "6",
                            "--dtype", "uint16"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    out = tmp_path / "o.tvf"
    r = run([tv("tv-smear"), "--shutter", "180deg", "-o", str(out)], stdin=cap.stdout)
    cap.stdout.close()
    assert cap.wait(60) == 0 and r.returncode == 0, r.stderr.decode()
    h, frames, metas = read_all(out)
    assert (h.width, h.height, h.dtype) == (96, 72, "uint16") and len(metas) == 6
    assert h.metadata["history"][-1]["tool"] == "tv-smear"
    for k, m in enumerate(metas):
        mid = k / 24 + 0.5e-4
        assert m.t_start == pytest.approx(mid - 0.25 / 24) and m.t_end == pytest.approx(mid + 0.25 / 24)
        assert m.tags["shutter"] == pytest.approx(0.5 / 24)
    _, ins, _ = read_all(subprocess.run([tv("tv-capture"), "--scene", "stopmotion", "--size", "96x72", "--param",
                                         "fps=24", "--param", "step=8", "--fps", "24", "--exposure", "0.1ms",
                                         "--frames", "6", "--dtype", "uint16", "-o", str(tmp_path / "in.tvf")],
                                        capture_output=True).returncode == 0 and tmp_path / "in.tvf")
    assert any(np.abs(a.astype(int) - b.astype(int)).max() > 500 for a, b in zip(frames, ins, strict=True))


def test_cli_beats_no_blur_on_the_scene_truth(tv, tmp_path):
    """Through the command (seconds given as a duration, a clean --background plate given as a file): closer
    to the scene's true exposure than the stills."""
    from tvtools.scenes import get_scene
    from tvtools.smear.metrics import psnr

    sc = get_scene("stopmotion", width=96, height=72, fps=24, motion="arc", step=10, puppets=1, color=True,
                   radius=0.2)
    stills = np.stack([sc.still(k) for k in range(8)]).astype(np.float32)
    src = tmp_path / "s.tvf"
    write_stream(src, stills)
    sc.layers = sc.layers[:1]  # the set without its puppet: a clean plate
    plate = tmp_path / "plate.tvf"
    write_stream(plate, sc.render(0.0)[None].astype(np.float32))
    out = tmp_path / "o.tvf"
    r = run([tv("tv-smear"), "-i", str(src), "--shutter", "20.833ms", "--background", str(plate), "-o", str(out)])
    assert r.returncode == 0, r.stderr.decode()
    _, frames, _ = read_all(out)
    for k in (3, 4):
        true = get_scene("stopmotion", width=96, height=72, fps=24, motion="arc", step=10, puppets=1, color=True,
                         radius=0.2).blurred(k, 0.5 / 24)
        assert psnr(frames[k], true) > psnr(stills[k], true) + 3


def test_static_stream_is_copied_bit_for_bit(tv, tmp_path):
    rng = np.random.default_rng(0)
    base = rng.integers(1000, 50000, (30, 40)).astype(np.uint16)
    src = tmp_path / "s.tvf"
    write_stream(src, np.stack([base] * 4), dtype="uint16")
    out = tmp_path / "o.tvf"
    r = run([tv("tv-smear"), "-i", str(src), "-o", str(out)])
    assert r.returncode == 0, r.stderr.decode()
    _, frames, _ = read_all(out)
    for f in frames:
        np.testing.assert_array_equal(f, base)


def test_one_frame_input(tv, tmp_path):
    src = tmp_path / "s.tvf"
    img = np.random.default_rng(1).random((20, 30)).astype(np.float32)
    write_stream(src, img[None])
    out = tmp_path / "o.tvf"
    r = run([tv("tv-smear"), "-i", str(src), "-o", str(out)])
    assert r.returncode == 0, r.stderr.decode()
    _, frames, _ = read_all(out)
    assert len(frames) == 1
    np.testing.assert_array_equal(frames[0], img)


@pytest.mark.parametrize("args,needle", [
    (["--shutter", "abc"], "--shutter"),
    (["--shutter", "3"], "at most 2"),
    (["--shutter", "-1"], "--shutter"),
    (["--weight", "gauss"], "--weight"),
    (["--weight", "comet:decay=-2"], "decay"),
    (["--threshold", "1.5"], "--threshold"),
])
def test_bad_options_give_one_line_and_exit_2(tv, tmp_path, args, needle):
    src = tmp_path / "s.tvf"
    write_stream(src, np.zeros((3, 8, 8)))
    r = run([tv("tv-smear"), "-i", str(src), "-o", str(tmp_path / "o.tvf"), *args])
    err = r.stderr.decode().strip()
    assert r.returncode == 2 and needle in err and len(err.splitlines()) == 1, err


def test_bad_input_gives_one_line_and_exit_2(tv, tmp_path):
    # NaN in a float stream
    bad = np.zeros((3, 8, 8), np.float32)
    bad[1, 2, 2] = np.nan
    src = tmp_path / "nan.tvf"
    write_stream(src, bad)
    r = run([tv("tv-smear"), "-q", "-i", str(src), "-o", str(tmp_path / "o.tvf")])  # -q: only the error
    err = r.stderr.decode().strip()
    assert r.returncode == 2 and "NaN" in err and len(err.splitlines()) == 1, err
    # a background plate of the wrong size
    good = tmp_path / "g.tvf"
    write_stream(good, np.zeros((3, 8, 8)))
    plate = tmp_path / "p.tvf"
    write_stream(plate, np.zeros((1, 9, 8)))
    r = run([tv("tv-smear"), "-i", str(good), "--background", str(plate), "-o", str(tmp_path / "o2.tvf")])
    err = r.stderr.decode().strip()
    assert r.returncode == 2 and "--background" in err and len(err.splitlines()) == 1, err
    r = run([tv("tv-smear"), "-i", str(tmp_path / "missing.tvf"), "-o", str(tmp_path / "o3.tvf")])
    assert r.returncode == 2 and len(r.stderr.decode().strip().splitlines()) == 1


def test_real_footage_runs(tv, tmp_path, shared_data, ffmpeg_exe):
    """A real clip (the guitar, decimated to 12 frames, 160x90): runs, one sane output per input frame."""
    clip = shared_data("highspeed_video/mit_vidmag/guitar.mp4")
    y4m = tmp_path / "g.y4m"
    subprocess.run([ffmpeg_exe, "-v", "error", "-i", str(clip), "-vf", "select=not(mod(n\\,20)),scale=160:90",
                    "-frames:v", "12", "-fps_mode", "passthrough", "-pix_fmt", "yuv444p", "-f", "yuv4mpegpipe",
                    str(y4m)], check=True, timeout=60)
    out = tmp_path / "o.tvf"
    r = run([tv("tv-smear"), "-i", str(y4m), "-o", str(out)])
    assert r.returncode == 0, r.stderr.decode()
    h, frames, metas = read_all(out)
    _, ins, _ = read_all(y4m)
    assert len(frames) == len(ins) == 12 and frames[0].shape == ins[0].shape
    for a, b in zip(frames, ins, strict=True):
        assert np.abs(a.astype(float) - b.astype(float)).mean() < 10  # a blur of the same picture


def test_help_is_fast_and_does_not_import_numba(tmp_path):
    code = "import sys, tvtools.smear.cli; assert 'numba' not in sys.modules and 'scipy' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0


def test_example_pipeline_runs_on_small_input(tmp_path):
    env = dict(os.environ, SIZE="64x48", FRAMES="9")
    env["PATH"] = str(pathlib.Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    r = run(["bash", str(ROOT / "examples" / "smear.sh"), str(tmp_path / "ex")], env=env)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    for name in ("smear", "spline", "comet"):
        h, frames, metas = read_all(tmp_path / "ex" / f"{name}.tvf")
        assert len(metas) == 9 and (h.width, h.height, h.channels) == (64, 48, 3)
        assert (tmp_path / "ex" / f"{name}.mp4").stat().st_size > 0
        assert (tmp_path / "ex" / f"{name}.png").stat().st_size > 0
    _, spline, metas = read_all(tmp_path / "ex" / "spline.tvf")
    assert metas[0].t_end - metas[0].t_start == pytest.approx(0.75 / 24)


@pytest.mark.parametrize("motion, margin", [
    ("mixed", 1.0),
    pytest.param("translate", 1.0, marks=pytest.mark.stress),
    pytest.param("arc", 1.0, marks=pytest.mark.stress),
    pytest.param("rotate", 0.5, marks=pytest.mark.stress),
])
def test_defaults_beat_the_sharp_input_on_default_stopmotion(tv, tmp_path, motion, margin):
    """With every default (mode plate, both matches, photometric check, the neighbours' background as the
    fill, the motion along straight edges removed), the output is closer to the scene's true blur than the sharp
    stills are, by 1 dB (the lead's regression: 50 vs 58 dB on mixed); on ``rotate`` (puppets turning in place:
    a true blur of a fraction of a pixel, the stills at 70.8 dB) by 0.5 dB (measured +0.95 dB; with Eq. 5's
    full motion, edge_motion="full", 1.4 dB below the stills). ``mixed`` in every run; the other motions with
    ``make stress``."""
    from tvtools.scenes import get_scene
    from tvtools.smear.metrics import psnr

    w, hh, n, fps = 320, 240, 24, 24.0
    inp, out = tmp_path / "sm.tvf", tmp_path / "sms.tvf"
    r = run([tv("tv-capture"), "-q", "--scene", "stopmotion", "--param", "fps=24", "--param", f"motion={motion}",
             "--size", f"{w}x{hh}", "--fps", "24", "--exposure", "0.1ms", "--frames", str(n), "--dtype", "uint16",
             "-o", str(inp)])
    assert r.returncode == 0, r.stderr.decode()
    r = run([tv("tv-smear"), "-q", "-i", str(inp), "-o", str(out)])
    assert r.returncode == 0, r.stderr.decode()
    _, sharp, _ = read_all(inp)
    _, blur, _ = read_all(out)
    sc = get_scene("stopmotion", width=w, height=hh, fps=fps, motion=motion)
    ev = range(4, 20)
    true = np.stack([sc.blurred(k, 0.5 / fps) for k in ev]).reshape(len(ev), hh, w)
    a = np.asarray(sharp, np.float64)[list(ev)].reshape(true.shape) / 65535
    b = np.asarray(blur, np.float64)[list(ev)].reshape(true.shape) / 65535
    assert psnr(b, true) > psnr(a, true) + margin, (psnr(b, true), psnr(a, true))
