"""The shell examples of examples/ (ffmpeg pipelines, RAW stills, high-speed replay, the batch
Makefile) and the benchmarks' --plot option, each run end to end against the installed commands.

Every check compares against a reference the examples do not compute: ffmpeg's own decoding, the
closed form of the synthetic input, rawpy's raw samples, the .mraw bytes read with numpy, the
guitar strings' pitches, or what ``make`` must rebuild after one clip changed.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from tvtools.frames import read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
BIN = pathlib.Path(sys.executable).parent


def env(**extra) -> dict:
    e = dict(os.environ, PATH=str(BIN) + os.pathsep + os.environ["PATH"])
    e.update(extra)
    return e


def run_example(name: str, *args, timeout=300, **extra) -> subprocess.CompletedProcess:
    r = subprocess.run(["bash", str(EXAMPLES / name), *map(str, args)], env=env(**extra), capture_output=True,
                       text=True, timeout=timeout)
    assert r.returncode == 0, f"{name} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def ffmpeg_gray(ffmpeg: str, path, w: int, h: int) -> np.ndarray:
    """Frames of a video decoded by ffmpeg itself to 8-bit grey, (n, h, w)."""
    raw = subprocess.run([ffmpeg, "-v", "error", "-i", str(path), "-pix_fmt", "gray", "-f", "rawvideo", "-"],
                         capture_output=True, check=True).stdout
    return np.frombuffer(raw, np.uint8).reshape(-1, h, w)


# -- 1. ffmpeg | tv-prefilter | ffmpeg ----------------------------------------------------------------

def test_ffmpeg_pipeline(tmp_path, ffmpeg_exe):
    out = tmp_path / "out"
    w, h, fps, frames, rate = 160, 120, 480, 240, 60
    r = run_example("ffmpeg_pipeline.sh", out, FFMPEG=ffmpeg_exe)
    assert "most common dominant frequency 55 Hz" in r.stdout

    # the high-speed stream kept by tv-convert is ffmpeg's own rendering of the lavfi source, bit for bit
    src = (f"nullsrc=s={w}x{h}:r={fps},format=gray,"
           f"geq=lum='128+100*sin(6*atan2(Y-({h}-1)/2\\,X-({w}-1)/2)-2*PI*55*T)'")
    ref = subprocess.run([ffmpeg_exe, "-v", "error", "-f", "lavfi", "-i", src, "-frames:v", str(frames),
                          "-f", "rawvideo", "-pix_fmt", "gray", "-"], capture_output=True, check=True).stdout
    ref = np.frombuffer(ref, np.uint8).reshape(frames, h, w)
    hh, hs, metas = read_all(out / "hs.tvf")
    assert hh.fps == fps and np.array_equal(hs[..., 0] if hs.ndim == 4 else hs, ref)
    assert metas[1].t_start == pytest.approx(1 / fps)

    # the MP4s: outputs whose Mitchell support (4 output periods) lies inside the 0.5 s input; point: one
    # instant per output period
    n_out = int(np.floor((frames / fps - 4 / rate) * rate + 1e-9)) + 1
    mitchell = ffmpeg_gray(ffmpeg_exe, out / "mitchell.mp4", w, h).astype(float)
    point = ffmpeg_gray(ffmpeg_exe, out / "point.mp4", w, h).astype(float)
    assert len(mitchell) == n_out and len(point) == round(frames / fps * rate)
    # the wheel's spokes: a sinusoid of amplitude 100 codes around the centre. Point sampling keeps its full
    # contrast (std 100/sqrt 2 over a ring); the pre-filter removes the 55 Hz flicker above Nyquist (30 Hz)
    yy, xx = np.mgrid[0:h, 0:w]
    rad = np.hypot(xx - (w - 1) / 2, yy - (h - 1) / 2)
    ring = (rad > 15) & (rad < 55)
    point_std = np.mean([f[ring].std() for f in point])
    mitchell_std = np.mean([f[ring].std() for f in mitchell])
    assert point_std == pytest.approx(100 / np.sqrt(2), rel=0.15)
    assert mitchell_std < 0.2 * point_std

    # the dominant frequency per pixel: the closed form says 55 Hz everywhere (5 Hz bins of a 96-frame window)
    z = np.load(out / "maxfreq.npz")
    band = z["band"][0]
    f = z["frequency_hz"][np.searchsorted(z["bands"], band[band >= 0])]
    assert np.mean(f == 55.0) > 0.95 and (band >= 0).mean() > 0.95
    import imageio.v3 as iio

    png = iio.imread(out / "maxfreq.png")
    assert png.dtype == np.uint8 and png.shape[1] == w and png.shape[0] > h and png.shape[2] == 3

    # y4m: plain loses the kernel's windows (each frame one period long, from 0); --y4m-meta keeps them
    _, _, m_plain = read_all(out / "mitchell_plain.y4m")
    hm, _, m_meta = read_all(out / "mitchell_meta.y4m")
    assert len(m_meta) == len(m_plain) == n_out
    for k, m in enumerate(m_meta):  # Mitchell centred 2 periods after each output's support starts
        assert m.tags["t_center"] == pytest.approx((k + 2) / rate, abs=1e-9)
        assert (m.t_start, m.t_end) == pytest.approx((k / rate, (k + 4) / rate), abs=1e-9)
    assert m_plain[3].t_start == pytest.approx(3 / rate) and m_plain[3].exposure == pytest.approx(1 / rate)
    assert not m_plain[3].tags and "prefilter" in hm.metadata


# -- 2. RAW stills -------------------------------------------------------------------------------------

def _srgb(x):
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def test_raw_stills(tmp_path, shared_data, ffmpeg_exe):
    rawpy = pytest.importorskip("rawpy")
    tifffile = pytest.importorskip("tifffile")
    folder = shared_data("camera_raw")
    out = tmp_path / "out"
    run_example("raw_stills.sh", out, folder, FFMPEG=ffmpeg_exe, timeout=400)
    raws = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".dng", ".kdc"))
    assert len(raws) == 3
    site_channel = {0: 0, 1: 1, 2: 2, 3: 1}  # rawpy colour index (color_desc RGBG) -> RGB channel
    for p in raws:
        with rawpy.imread(str(p)) as rp:
            raw = rp.raw_image_visible.astype(np.float64)
            cols = rp.raw_colors_visible.copy()
            black = np.asarray(rp.black_level_per_channel, np.float64)[cols]
            white = float(rp.white_level)
            model = rp.color_desc
        assert model == b"RGBG"
        lin = np.clip((raw - black) / (white - black), 0.0, 1.0)
        tif = tifffile.imread(out / f"{p.stem}.linear.tif")
        _, png, _ = read_all(out / f"{p.stem}.png")
        png = png[0]
        assert tif.dtype == np.uint16 and tif.shape == raw.shape + (3,)
        assert png.dtype == np.uint16 and png.shape == tif.shape
        # at each CFA site the demosaic keeps the measured sample: linear in the TIFF, sRGB in the PNG
        for c in range(4):
            m = cols == c
            ch = site_channel[c]
            # the TIFF keeps code values (same dtype, no gamma: tv-convert does not rescale), black subtracted
            assert np.abs(tif[..., ch][m] - np.clip(raw[m] - black[m], 0, None)).max() <= 0.5, (p.name, c)
            assert np.abs(png[..., ch][m] - _srgb(lin[m]) * 65535).max() <= 2.5, (p.name, c)
        info = (out / f"{p.stem}.info.txt").read_text()
        assert "bayer_" in info and f"{raw.shape[1]}x{raw.shape[0]}" in info
    import imageio.v3 as iio

    sheet = iio.imread(out / "contact.png")
    assert sheet.shape[:2] == (240, 3 * 320 + 2 * 4)
    thumbs = ffmpeg_gray(ffmpeg_exe, out / "contact.mp4", 320, 240)
    assert len(thumbs) == 3


# -- 3. replay of the real high-speed clips -------------------------------------------------------------

def test_replay_highspeed(tmp_path, shared_data, ffmpeg_exe):
    folder = shared_data("highspeed_video")
    guitar = shared_data("highspeed_video/mit_vidmag/guitar.mp4")
    shared_data("highspeed_video/mit_vidmag/camera.mp4")
    mraw = shared_data("highspeed_video/photron_mraw/data_showcase.mraw")
    out = tmp_path / "out"
    r = run_example("replay_highspeed.sh", out, folder, CAMERA_FRAMES="120", timeout=400)

    # the 600 fps truth, decoded by ffmpeg itself
    raw = subprocess.run([ffmpeg_exe, "-v", "error", "-i", str(guitar), "-pix_fmt", "rgb24", "-f", "rawvideo", "-"],
                         capture_output=True, check=True).stdout
    truth = np.frombuffer(raw, np.uint8).reshape(-1, 192, 432, 3).astype(np.float64)
    assert len(truth) == 300

    # the 300 fps box camera: every frame the mean of two 1/600 s sub-frames (rounded to uint8)
    hb, box, mb = read_all(out / "guitar_box300.tvf")
    assert hb.fps == 300 and len(box) == 150
    assert np.abs(box - truth.reshape(150, 2, 192, 432, 3).mean(axis=1)).max() <= 1.5
    assert [m.exposure for m in mb[:3]] == pytest.approx([1 / 300] * 3)

    # alternate: 5 ms short (gain 5 = long/short), 5 ms gap, 25 ms long, no gap: a 35 ms cycle
    _, _, ma = read_all(out / "guitar_alternate.tvf")
    for k, m in enumerate(ma):
        cycle, long = divmod(k, 2)
        t0 = 0.035 * cycle + (0.010 if long else 0.0)
        assert (m.t_start, m.t_end) == pytest.approx((t0, t0 + (0.025 if long else 0.005)), abs=1e-9)
        assert m.tags["exposure"] == ("long" if long else "short") and m.gain == pytest.approx(1 if long else 5)

    # coded, then reconstructed: without noise every 5 ms sub-frame is the mean of 3 truth frames
    hs, sr, _ = read_all(out / "guitar_coded_sr.tvf")
    assert hs.fps == 200 and len(sr) == 100
    expect = truth.reshape(100, 3, 192, 432, 3).mean(axis=1) / 255.0
    assert np.abs(sr - expect).max() < 0.01  # decoder differences between ffmpeg's rgb24 and ours: < 1 code

    # the guitar's low E (82.4 Hz) and A (110 Hz) strings: the two most common dominant frequencies of the
    # strongest pixels land on the 3 Hz bins at 81 and 108 Hz
    assert "81 Hz, 108 Hz" in r.stdout
    z = np.load(out / "guitar_maxfreq.npz")
    band, rms = z["band"], z["rms"]
    strong = (rms >= np.quantile(rms, 0.995, axis=(1, 2), keepdims=True)) & (band >= 0)
    f = z["frequency_hz"][np.searchsorted(z["bands"], band[strong])]
    vals, counts = np.unique(f, return_counts=True)
    top2 = sorted(vals[np.argsort(-counts)[:2]])
    assert abs(top2[0] - 82.4) <= 3 and abs(top2[1] - 110) <= 3

    # the Photron recording replayed at 30 fps: each frame the mean of 5 frames of the bare .mraw bytes
    hp, ph, _ = read_all(out / "photron30.tvf")
    ref = np.fromfile(mraw, np.uint8).reshape(75, 40, 640).astype(np.float64)
    assert hp.fps == 30 and len(ph) == 15
    assert np.abs(ph.astype(np.float64) - ref.reshape(15, 5, 40, 640).mean(axis=1)).max() <= 0.5 + 1e-9

    # camera.mp4, 120 frames at 300 fps (0.4 s) -> 100 fps box camera (40 frames) -> Mitchell at 60 Hz
    cam = ffmpeg_gray(ffmpeg_exe, out / "camera60.mp4", 512, 384)
    assert len(cam) == int(np.floor((0.4 - 4 / 60) * 60 + 1e-9)) + 1
    g60 = ffmpeg_gray(ffmpeg_exe, out / "guitar60.mp4", 432, 192)
    assert len(g60) == int(np.floor((0.5 - 4 / 60) * 60 + 1e-9)) + 1


# -- 4. the batch Makefile -------------------------------------------------------------------------------

def _make(args, **kw):
    return subprocess.run(["make", "-C", str(EXAMPLES / "batch"), *args], env=env(), capture_output=True,
                          text=True, timeout=300, **kw)


@pytest.mark.skipif(shutil.which("make") is None, reason="GNU make is not installed")
def test_batch_makefile(tmp_path, tv, ffmpeg_exe):
    clips, out = tmp_path / "clips", tmp_path / "out"
    clips.mkdir()
    n, fps, w, h = 100, 480, 64, 48
    for scene in ("fan", "grating", "square"):
        subprocess.run([tv("tv-capture"), "-q", "--scene", scene, "--size", f"{w}x{h}", "--fps", str(fps),
                        "--frames", str(n), "-o", str(clips / f"{scene}.tvf")], check=True, env=env())
    args = [f"IN={clips}", f"OUT={out}"]
    r = _make(["-j2", *args])
    assert r.returncode == 0, r.stdout + r.stderr

    rows = (out / "summary.tsv").read_text().splitlines()
    assert rows[0].split("\t")[:5] == ["clip", "frames", "fps", "size", "duration_s"]
    table = {ln.split("\t")[0]: ln.split("\t") for ln in rows[1:]}
    assert sorted(table) == ["fan", "grating", "square"]
    for name, row in table.items():
        assert row[1:5] == [str(n), f"{fps:.1f}", f"{w}x{h}", f"{n / fps:.6g}"], row
        video = ffmpeg_gray(ffmpeg_exe, out / f"{name}.60hz.mp4", w, h)
        assert len(video) == int(np.floor((n / fps - 4 / 60) * 60 + 1e-9)) + 1
        import imageio.v3 as iio

        png = iio.imread(out / f"{name}.maxfreq.png")
        assert png.shape[1] == w and png.shape[0] > h
        assert json.loads((out / f"{name}.info.json").read_text())["summary"]["frames"] == n
    assert not list(out.glob("*.part*"))
    assert _make(["-q", *args]).returncode == 0  # everything up to date

    # age everything, then change one clip: only its outputs and the summary are rebuilt
    old = time.time() - 1000
    for p in list(clips.iterdir()) + list(out.iterdir()):
        os.utime(p, (old, old))
    os.utime(clips / "grating.tvf", (old + 500, old + 500))
    assert _make(["-q", *args]).returncode == 1
    dry = _make(["-n", *args]).stdout
    commands = [ln for ln in dry.splitlines() if "tv-prefilter" in ln or "tv-fourier" in ln or "tv-info" in ln]
    assert commands and all("grating" in ln for ln in dry.splitlines() if "tv-convert -q -i" in ln)
    before = {p.name: p.stat().st_mtime for p in out.iterdir()}
    r = _make(["-j2", *args])
    assert r.returncode == 0, r.stdout + r.stderr
    changed = sorted(p.name for p in out.iterdir() if p.stat().st_mtime != before.get(p.name))
    assert changed == ["grating.60hz.mp4", "grating.info.json", "grating.maxfreq.png", "grating.maxfreq.tvmeta.json",
                       "summary.tsv"]
    assert _make(["-q", *args]).returncode == 0


# -- 5. the benchmarks' --plot ----------------------------------------------------------------------------

def test_bench_plot_writes_png(tmp_path):
    pytest.importorskip("matplotlib")
    png = tmp_path / "plots" / "startup.png"
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "startup.py"), "--plot", str(png)], env=env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import imageio.v3 as iio

    img = iio.imread(png)
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400
    # not blank: the bars are drawn in colour
    assert (np.ptp(img[..., :3].astype(int), axis=-1) > 50).mean() > 0.01


def test_bench_plot_helper_marks_ours_and_counts_left_out(tmp_path):
    pytest.importorskip("matplotlib")
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import _plot
    finally:
        sys.path.remove(str(ROOT / "bench"))
    rows = [("ours", 0.1, 0.01, True), ("peer", 1.0, 0.02), ("bad", float("nan"), 1.0), ("zero", 0.0, 1.0)]
    panel = _plot.scatter_panel(rows, "s", "err")
    assert [p.ours for p in panel.rows] == [True, False, False, False]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    _plot._draw_scatter(ax, panel)
    assert len(ax.collections) == 2  # two drawable points; the other two counted, not drawn
    assert any("2 points not drawable" in t.get_text() for t in ax.texts)
    plt.close(fig)
    out = _plot.plot_bars([("a", 3.0, True), ("b", 1.0)], "x", tmp_path / "b.png", goal=2.0)
    assert out.stat().st_size > 1000


def test_bench_plot_without_matplotlib_is_one_line(tmp_path):
    code = ("import runpy, sys; sys.modules['matplotlib'] = None; "
            f"sys.path.insert(0, {str(ROOT / 'bench')!r}); "
            f"sys.argv = ['io.py', '--plot', {str(tmp_path / 'x.png')!r}]; "
            f"runpy.run_path({str(ROOT / 'bench' / 'io.py')!r}, run_name='__main__')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "matplotlib" in lines[0] and "tvtools[plot]" in lines[0]
    assert not (tmp_path / "x.png").exists() and r.stdout == ""


def test_run_all_splits_plots():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import run_all
    finally:
        sys.path.remove(str(ROOT / "bench"))
    assert run_all.split_plots(["--quick", "--plots", "d"]) == (pathlib.Path("d"), ["--quick"])
    assert run_all.split_plots(["--plots=e"]) == (pathlib.Path("e"), [])
    assert run_all.split_plots(["--frames", "9"]) == (None, ["--frames", "9"])
