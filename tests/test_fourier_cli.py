"""tv-fourier end to end: every mode against the API's independent
references (numpy.fft windows, the grating's closed form), metadata passing
through, pipes, errors, the man page, the example script, and the real
600 fps guitar clip (its strings at ~80 and ~108 Hz)."""

from __future__ import annotations

import io
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tvtools.fourier import band_power, dominant_band, edit, exact_dft, stft
from tvtools.frames import read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: the command, run as a module so that the tests do not depend on how the console script is installed
FOURIER = [sys.executable, "-m", "tvtools.fourier.cli"]


def run(args, **kw):
    return subprocess.run([str(a) for a in args], capture_output=True, timeout=300, **kw)


def ok(r):
    assert r.returncode == 0, r.stderr.decode()
    return r


@pytest.fixture(scope="module")
def grating(tmp_path_factory):
    """120 frames of a 500 px/s grating (16 px bars: 31.25 Hz, band 2 of W = 32 at 500 Hz), 1.9 ms exposures,
    uint16 with a black level, made with tv-capture."""
    from conftest import tool

    path = tmp_path_factory.mktemp("fourier") / "grating.tvf"
    ok(run([tool("tv-capture"), "--scene", "grating", "--param", "speed=500", "--size", "32x8", "--fps", "500",
            "--frames", "120", "--exposure", "1.9ms", "--dtype", "uint16", "-o", path]))
    return path


def test_spectrum_npz_against_numpy(grating, tmp_path):
    out = tmp_path / "s.npz"
    ok(run([*FOURIER, "spectrum", "-i", grating, "--bands", "0-16", "--taper", "hann", "-o", out]))
    h, x, ms = read_all(grating)
    z = np.load(out)
    c = z["coefficients"]
    assert c.dtype == np.complex64 and c.shape == (9, 17, 8, 32)
    np.testing.assert_array_equal(z["bands"], np.arange(17))
    np.testing.assert_array_equal(z["last_frame"], 31 + 10 * np.arange(9))  # 500 Hz / 50 Hz: hop 10
    np.testing.assert_array_equal(z["first_frame"], z["last_frame"] - 31)
    np.testing.assert_allclose(z["frequency_hz"], np.arange(17) * 500 / 32)
    want = exact_dft(x, z["last_frame"], 32, list(range(17)), "hann", offset=h.black_level)
    assert np.abs(c - want).max() <= 1e-6 * np.abs(want).max()
    np.testing.assert_allclose(z["t_start"], [ms[f].t_start for f in z["first_frame"]])
    np.testing.assert_allclose(z["t_end"], [ms[f].t_end for f in z["last_frame"]])
    assert "exp(-2 pi i k m / W)" in str(z["convention"]) and str(z["taper"]) == "hann"
    assert json.loads(str(z["header"]))["metadata"]["history"][-1]["tool"] == "tv-fourier"


def test_power_stream_npz_and_mosaic(grating, tmp_path):
    h, x, ms = read_all(grating)
    ok(run([*FOURIER, "power", "-i", grating, "--hop", "8", "-o", tmp_path / "p.npz"]))
    z = np.load(tmp_path / "p.npz")
    ends = z["last_frame"]
    want = band_power(exact_dft(x, ends, 32, list(range(9))))
    np.testing.assert_allclose(z["power"], want, rtol=2e-6, atol=1e-6 * want.max())
    # as a frame stream: one frame per band, band position as the camera id
    ok(run([*FOURIER, "power", "-i", grating, "--hop", "8", "-o", tmp_path / "p.tvf"]))
    hp, frames, pm = read_all(tmp_path / "p.tvf")
    assert frames.shape == (len(ends) * 9, 8, 32) and hp.fps == pytest.approx(500 / 8)
    assert [m.camera_id for m in pm[:9]] == list(range(9)) and pm[4].tags["band"] == 4
    np.testing.assert_allclose(frames.reshape(len(ends), 9, 8, 32), want, rtol=2e-6, atol=1e-6 * want.max())
    assert pm[0].t_start == ms[0].t_start and pm[0].t_end == ms[31].t_end  # the window's exposure span
    assert hp.metadata["fourier"]["bands"] == list(range(9))
    # the mosaic: 3 x 3 tiles, band 2 (the grating's) the brightest of the AC bands
    ok(run([*FOURIER, "power", "-i", grating, "--mosaic", "--scale", "band", "-o", tmp_path / "m.tvf"]))
    hm, mos, _ = read_all(tmp_path / "m.tvf")
    assert mos.shape[1:] == (24, 96) and mos.dtype == np.float32 and mos.max() <= 1.0
    tiles = mos[0].reshape(3, 8, 3, 32).transpose(0, 2, 1, 3).reshape(9, 8, 32)
    np.testing.assert_allclose(tiles[2].max(), 1.0)


def test_maxfreq_colour_legend_and_band_map(grating, tmp_path):
    ok(run([*FOURIER, "maxfreq", "-i", grating, "-o", tmp_path / "mf.npz"]))
    z = np.load(tmp_path / "mf.npz")
    assert (z["band"] == 2).all()  # 500 px/s over 16 px bars: 31.25 Hz
    amp = 0.4 * np.sinc(500 * 1.9e-3 / 16) * 65535  # the grating's closed form, in code units
    np.testing.assert_allclose(z["rms"], amp / np.sqrt(2), rtol=2e-3)
    ok(run([*FOURIER, "maxfreq", "-i", grating, "-o", tmp_path / "mf.tvf"]))
    h, img, _ = read_all(tmp_path / "mf.tvf")
    assert h.layout == "rgb" and img.shape[1] > 8 and img.shape[2] == 32
    from tvtools.fourier import band_colours

    np.testing.assert_allclose(img[:, :8], np.broadcast_to(band_colours(8)[1], img[:, :8].shape), atol=1e-6)
    ok(run([*FOURIER, "maxfreq", "-i", grating, "--no-legend", "--threshold", "0.5", "-o",
            tmp_path / "mf2.tvf"]))
    h2, img2, _ = read_all(tmp_path / "mf2.tvf")
    assert img2.shape[1:] == (8, 32, 3) and img2.max() == 0  # all below a 50% RMS threshold: static, black


def test_edit_at_both_rates_keeps_exposure_metadata(grating, tmp_path):
    h, x, ms = read_all(grating)
    ok(run([*FOURIER, "edit", "-i", grating, "--gain", "0=0", "--gain", "2=3", "--at", "input", "--taper",
            "hann", "-o", tmp_path / "e.tvf"]))
    he, y, me = read_all(tmp_path / "e.tvf")
    assert y.shape == x.shape and y.dtype == np.float32 and he.white_level == h.white_level
    assert [(m.t_start, m.t_end, m.index) for m in me] == [(m.t_start, m.t_end, m.index) for m in ms]
    want, _ = edit(x, {0: 0, 2: 3}, 32, 8, "hann", "input", offset=h.black_level)
    np.testing.assert_allclose(y, want, rtol=1e-6, atol=1e-6 * 65535)
    # every gain 1: the input, bit for bit
    ok(run([*FOURIER, "edit", "-i", grating, "--gain", "0-16=1", "--at", "input", "-o", tmp_path / "i.tvf"]))
    np.testing.assert_array_equal(read_all(tmp_path / "i.tvf")[1], x.astype(np.float32))
    # at the output rate: the window centres, with their frames' metadata
    ok(run([*FOURIER, "edit", "-i", grating, "--gain", "0=0", "--abs", "-o", tmp_path / "o.tvf"]))
    ho, yo, mo = read_all(tmp_path / "o.tvf")
    want, idx = edit(x, {0: 0}, 32, 10, "rect", "output", offset=h.black_level, absolute=True)
    np.testing.assert_allclose(yo, want, rtol=1e-6, atol=1e-6 * 65535)
    assert [m.t_start for m in mo] == [ms[i].t_start for i in idx] and ho.fps == pytest.approx(50)
    assert mo[0].tags["centre_frame"] == 16


def test_pipe_colour_bayer_and_rate(tv, tmp_path):
    cap = run([tv("tv-capture"), "--scene", "grating", "--param", "speed=1000", "--size", "16x4", "--fps", "500",
               "--frames", "64", "--pixel-format", "bayer_rggb", "--dtype", "uint8"])
    ok(cap)
    r = ok(run([*FOURIER, "spectrum", "--rate", "125", "-o", "-"], input=cap.stdout))
    z = np.load(io.BytesIO(r.stdout))
    assert z["coefficients"].shape == (9, 9, 4, 16) and float(z["hop"]) == 4.0
    h, x, _ = read_all(_tmpfile(tmp_path, cap.stdout))
    want = exact_dft(x, z["last_frame"], 32, list(range(9)), offset=h.black_level)
    assert np.abs(z["coefficients"] - want).max() <= 1e-6 * np.abs(want).max()
    # Bayer power mosaics stay Bayer (even tile sizes)
    r = ok(run([*FOURIER, "power", "--mosaic"], input=cap.stdout))
    hm, m, _ = read_all(_tmpfile(tmp_path, r.stdout, "m.tvf"))
    assert hm.layout == "bayer_rggb" and m.shape[1:] == (12, 48)
    # maxfreq on Bayer: the dominant band per 2x2 cell (1000 px/s over 16 px: 62.5 Hz, band 4)
    r = ok(run([*FOURIER, "maxfreq", "-o", "-", "--format", "npz"], input=cap.stdout))
    assert (np.load(io.BytesIO(r.stdout))["band"] == 4).all()
    # colour: every channel
    cap = ok(run([tv("tv-capture"), "--scene", "square", "--param", "color=true", "--size", "24x16", "--fps",
                  "500", "--frames", "40", "--dtype", "float32", "--pixel-format", "rgb"]))
    r = ok(run([*FOURIER, "spectrum", "--hop", "4", "-o", "-"], input=cap.stdout))
    z = np.load(io.BytesIO(r.stdout))
    h, x, _ = read_all(_tmpfile(tmp_path, cap.stdout, "c.tvf"))
    assert z["coefficients"].shape == (3, 9, 16, 24, 3)
    want = exact_dft(x, z["last_frame"], 32, list(range(9)))
    assert np.abs(z["coefficients"] - want).max() <= 1e-6 * np.abs(want).max()


def _tmpfile(tmp_path, data: bytes, name="in.tvf"):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_nonfinite_policies(tmp_path):
    x = np.random.default_rng(0).random((80, 4, 6)).astype(np.float32)
    x[40, 1, 2] = np.nan
    src = tmp_path / "nan.npz"
    np.savez(src, frames=x, t_start=np.arange(80) / 500.0, t_end=np.arange(80) / 500.0 + 0.002)
    r = run([*FOURIER, "spectrum", "-i", src, "-o", tmp_path / "a.npz"])
    err = r.stderr.decode()
    assert r.returncode == 2 and err.count("\n") == 1 and "NaN" in err, err
    ok(run([*FOURIER, "spectrum", "-i", src, "--nonfinite", "keep", "--hop", "1", "-o", tmp_path / "k.npz"]))
    z = np.load(tmp_path / "k.npz")
    bad = ~np.isfinite(z["coefficients"])
    hold = (z["first_frame"] <= 40) & (z["last_frame"] >= 40)
    assert bad[hold][:, :, 1, 2].all() and not bad[~hold].any() and not bad[:, :, 0].any()
    ok(run([*FOURIER, "spectrum", "-i", src, "--nonfinite", "zero", "-o", tmp_path / "z.npz"]))
    assert np.isfinite(np.load(tmp_path / "z.npz")["coefficients"]).all()


def test_static_skipping_from_the_command_line(tv, tmp_path):
    cap = ok(run([tv("tv-capture"), "--scene", "static-mover", "--size", "96x64", "--fps", "500", "--frames",
                  "96", "--dtype", "uint16", "-o", tmp_path / "sm.tvf"]))
    assert cap.returncode == 0
    r = ok(run([*FOURIER, "spectrum", "-i", tmp_path / "sm.tvf", "-o", tmp_path / "a.npz"]))
    assert "static and skipped" in r.stderr.decode()
    ok(run([*FOURIER, "spectrum", "-i", tmp_path / "sm.tvf", "--static-threshold", "off", "-o",
            tmp_path / "b.npz"]))
    a, b = np.load(tmp_path / "a.npz")["coefficients"], np.load(tmp_path / "b.npz")["coefficients"]
    assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max()
    # auto: the threshold from the noise; with 1% Gaussian noise the static wall is skipped, within the stated bound
    h, x, ms = read_all(tmp_path / "sm.tvf")
    noisy = np.clip(x + np.random.default_rng(3).normal(0, 0.01 * 65535, x.shape), 0, 65535).astype(np.uint16)
    np.savez(tmp_path / "noisy.npz", frames=noisy, t_start=[m.t_start for m in ms], t_end=[m.t_end for m in ms])
    r = ok(run([*FOURIER, "spectrum", "-i", tmp_path / "noisy.npz", "--static-threshold", "auto", "-o",
                tmp_path / "c.npz"]))
    err = r.stderr.decode()
    assert "static threshold from the noise" in err and "static and skipped" in err, err
    tau = float(err.split("static threshold from the noise: ")[1].split()[0])
    assert 6 * 0.01 * 65535 < tau < 12 * 0.01 * 65535  # 8 sigma, sigma = 0.01 of white
    ok(run([*FOURIER, "spectrum", "-i", tmp_path / "noisy.npz", "--static-threshold", "off", "-o",
            tmp_path / "d.npz"]))
    c, d = np.load(tmp_path / "c.npz")["coefficients"], np.load(tmp_path / "d.npz")["coefficients"]
    assert np.abs(c[:, 1:] - d[:, 1:]).max() <= 32 * tau
    np.testing.assert_allclose(c[:, 0], d[:, 0], rtol=1e-6)  # the DC band is exact either way


def test_errors_are_one_line_exit_2(grating, tmp_path):
    def one_line(args, word):
        r = run([*FOURIER] + args)
        err = r.stderr.decode()
        assert r.returncode == 2 and err.count("\n") == 1 and word in err and "Traceback" not in err, (args, err)

    one_line(["bogus", "-i", grating], "MODE")
    one_line(["power", "-i", grating, "--gain", "0=0"], "--gain")
    one_line(["edit", "-i", grating], "--gain")
    one_line(["edit", "-i", grating, "--gain", "0=0", "--bands", "1"], "--bands")
    one_line(["power", "-i", grating, "--bands", "17"], "band 17")
    one_line(["power", "-i", grating, "--hop", "3", "--rate", "50"], "--hop or --rate")
    one_line(["spectrum", "-i", grating, "-o", tmp_path / "x.tvf"], ".npz")
    one_line(["edit", "-i", grating, "--gain", "0=0", "--at", "input", "--hop", "40"], "--hop")
    one_line(["power", "-i", grating, "--taper", "kaiser"], "kaiser")
    one_line(["power", "-i", grating, "--window", "1"], "window")
    one_line(["edit", "-i", grating, "--gain", "0=zz"], "zz")
    one_line(["power", "-i", tmp_path / "missing.tvf"], "missing.tvf")
    x = np.zeros((5, 2, 2), np.float32)
    np.savez(tmp_path / "norate.npz", frames=x)
    one_line(["power", "-i", tmp_path / "norate.npz", "--rate", "50"], "--fps")


def test_help_is_fast_and_names_every_mode():
    import time

    t = time.perf_counter()
    r = ok(run([*FOURIER, "--help"]))
    assert time.perf_counter() - t < 3.0  # the interpreter's start included, on a loaded machine
    out = r.stdout.decode()
    assert all(m in out for m in ("power", "maxfreq", "edit", "spectrum"))
    r = ok(run([sys.executable, "-X", "importtime", "-c", "import tvtools.fourier.cli"]))
    assert b"numba" not in r.stderr and b"scipy" not in r.stderr  # numba is imported on the first transform


def test_man_page_documents_exactly_the_options():
    from tvtools.cli import manpages

    have = manpages.command_options("tvtools.fourier.cli")
    documented = manpages.page_options(ROOT / "man" / "tv-fourier.1")
    assert have == documented, (sorted(have - documented), sorted(documented - have))


def test_example_pipelines_run(tmp_path):
    shim = tmp_path / "bin"
    shim.mkdir()
    (shim / "tv-fourier").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m tvtools.fourier.cli "$@"\n')
    (shim / "tv-fourier").chmod(0o755)
    env = dict(os.environ, SIZE="32x32", FRAMES="72")
    env["PATH"] = os.pathsep.join([str(shim), str(pathlib.Path(sys.executable).parent), env.get("PATH", "")])
    r = run(["bash", ROOT / "examples" / "fourier.sh", tmp_path / "ex"], env=env)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    for name in ("fan.tvf", "bands.mp4", "motion.mp4", "boosted.mp4", "maxfreq.mp4", "spectrum.npz"):
        assert (tmp_path / "ex" / name).stat().st_size > 0, name
    h, fan, _ = read_all(tmp_path / "ex" / "fan.tvf")
    hm, motion, _ = read_all(tmp_path / "ex" / "motion.tvf")
    assert motion.shape == fan.shape
    # motion only: the static wall (the corners) is gone, the blades are not
    corner = (slice(None), slice(0, 4), slice(0, 4))
    assert np.abs(motion[40:][corner]).max() < 1e-3 * 65535 < np.abs(motion[40:]).max()


def test_guitar_strings_at_80_and_110_hz(shared_data):
    """The real 600 fps clip (../shared/data/highspeed_video/SOURCE.md): over
    the pixels with the most 40-290 Hz energy, the two strongest bands of a
    60-frame window (10 Hz bands) are the low E (~80 Hz) and A (~110 Hz)."""
    h, x, _ = read_all(shared_data("highspeed_video/mit_vidmag/guitar.mp4"), fps=600)
    assert h.fps == 600 and x.shape == (300, 192, 432, 3)
    grey = np.ascontiguousarray(x.mean(axis=-1, dtype=np.float32))
    sp = stft(grey, 60, hop=10, bands="4-29")
    p = band_power(sp.coefficients).mean(axis=0)  # (26, H, W)
    energy = p.sum(axis=0)
    sel = energy >= np.quantile(energy, 0.995)
    spec = p[:, sel].sum(axis=1)
    top2 = {int(b) for b in np.asarray(sp.bands)[np.argsort(spec)[::-1][:2]]}
    assert top2 == {8, 11}, top2
    # and maxfreq finds both strings among those pixels
    bands = np.stack([dominant_band(c, sp.bands, 60)[0] for c in sp.coefficients])[:, sel]
    counts = {b: int(np.count_nonzero(bands == b)) for b in (8, 11)}
    assert min(counts.values()) > 0.1 * bands.size, counts
