"""tv-capture, the sim and replay drivers and the sensor model, against
closed forms (the grating), against each other (replay of sim == sim), and
against the programs' own numbers."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from tvtools.drivers import Alternate, Box, Coded, Continuous, open_camera, parse_codes
from tvtools.drivers.sensor import Sensor
from tvtools.frames import read_all
from tvtools.frames.errors import UserError

LAM, V = 16.0, 100.0


def grating_average(x, windows):
    """Closed form of the grating's time average over open windows, derived
    here: mean of 0.5 + 0.4 sin(k(x - v t)) over [a, b] is
    0.5 + 0.4 (cos(k(x - v b)) - cos(k(x - v a))) / (k v (b - a))."""
    k = 2 * np.pi / LAM
    total = sum(b - a for a, b in windows)
    acc = 0.0
    for a, b in windows:
        acc = acc + 0.5 * (b - a) + 0.4 * (np.cos(k * (x - V * b)) - np.cos(k * (x - V * a))) / (k * V)
    return acc / total


def frames_of(cam, n):
    out = []
    with cam:
        for f in cam.frames():
            out.append(f)
            if len(out) == n:
                break
    return out


def test_grating_exposures_match_closed_form_with_gaps():
    x = np.arange(48) + 0.5
    cases = [
        (Continuous(500.0, 1.9e-3), None),
        (Alternate(short=1e-3, long=7e-3, gaps=(2.5e-3, 0.3e-3)), None),
        (Coded(parse_codes("0011,0101,1001,1110"), 8e-3), None),
        (Box(3, 6e-3), None),
    ]
    for prog, _ in cases:
        t_ref = prog.longest_open_time()
        frames = frames_of(open_camera("sim", scene="grating", width=48, height=4, dtype="float32", program=prog), 8)
        exposures = [e for k in range(8) for e in prog.exposures(k)][:8]
        for f, e in zip(frames, exposures, strict=True):
            assert (f.meta.t_start, f.meta.t_end, f.meta.camera_id) == (e.t_start, e.t_end, e.camera_id)
            want = grating_average(x, e.slots) * e.open_time / t_ref * e.gain
            np.testing.assert_allclose(f.data[2], np.minimum(want, 1.0), atol=1e-6, rtol=0)


def hs_recording(tmp_path, scene, n, fps=500.0, **params):
    from tvtools.frames import open_writer

    cam = open_camera("sim", scene=scene, params=params, dtype="float32", fps=fps)
    path = tmp_path / "hs.tvf"
    with cam:
        h = cam.start()
        with open_writer(path, h) as w:
            for i, f in enumerate(cam.frames()):
                w.write(f)
                if i + 1 == n:
                    break
    return path


@pytest.mark.parametrize("prog", [
    Alternate(short=2e-3, long=12e-3, gaps=(4e-3, 2e-3)),
    Coded(parse_codes("0011,0101,1001,1110"), 8e-3),
    Box(4, 8e-3),
    Continuous(100.0, 6e-3),
], ids=["alternate", "coded", "box", "continuous"])
def test_replay_of_sim_equals_sim(tmp_path, prog):
    params = dict(width=40, height=6)
    rec = hs_recording(tmp_path, "grating", 200, **params)
    rep = frames_of(open_camera("replay", source=str(rec), program=prog, dtype="float32"), 12)
    direct = frames_of(open_camera("sim", scene="grating", params=params, dtype="float32", program=prog), 12)
    assert len(rep) == 12
    for a, b in zip(rep, direct, strict=True):
        assert a.meta.tags == b.meta.tags and a.meta.index == b.meta.index
        assert a.meta.t_end == pytest.approx(b.meta.t_end, abs=1e-12)
        assert a.meta.t_start == pytest.approx(b.meta.t_start, abs=1e-12)
        assert a.meta.gain == b.meta.gain and a.meta.camera_id == b.meta.camera_id
        np.testing.assert_allclose(a.data, b.data, atol=1e-6)


def test_replay_of_a_supersampled_scene(tmp_path):
    """square has no closed form: both paths are within the 0.5/65535 bound each."""
    params = dict(width=64, height=48)
    prog = Alternate(short=2e-3, long=8e-3, gaps=(2e-3, 2e-3))
    rec = hs_recording(tmp_path, "square", 30, **params)
    rep = frames_of(open_camera("replay", source=str(rec), program=prog, dtype="float32"), 4)
    direct = frames_of(open_camera("sim", scene="square", params=params, dtype="float32", program=prog), 4)
    for a, b in zip(rep, direct, strict=True):
        np.testing.assert_allclose(a.data, b.data, atol=4 * 0.5 / 65535 * 6.6)


def test_replay_refuses_a_program_that_cuts_subframes(tmp_path):
    rec = hs_recording(tmp_path, "grating", 20, width=8, height=2)
    cam = open_camera("replay", source=str(rec), program=Continuous(100.0, 3e-3))
    with pytest.raises(UserError, match="cuts the recording's sub-frame"):
        frames_of(cam, 2)


def test_cli_replay_source_fps_retimes_the_recording(tv, tmp_path):
    """--source-fps is the recording's real rate, --fps the slower camera's: a clip stored at 30 fps but
    captured at 600 becomes a 300 fps box camera summing pairs of sub-frames (reference: numpy)."""
    from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer

    rng = np.random.default_rng(3)
    data = rng.uniform(0.1, 0.4, (12, 4, 6)).astype(np.float32)
    rec = tmp_path / "stored30.tvf"
    with open_writer(rec, StreamHeader.for_array(data[0], fps=30.0)) as w:
        for i, d in enumerate(data):
            w.write(Frame(d, FrameMeta.regular(i, 30.0)))
    out = tmp_path / "cam300.tvf"
    r = run([tv("tv-capture"), "--driver", "replay", "--source", str(rec), "--source-fps", "600", "--fps", "300",
             "--exposure", f"{2 / 600}", "--dtype", "float32", "-o", str(out)])
    assert r.returncode == 0, r.stderr
    h, frames, ms = read_all(out)
    assert h.fps == 300.0 and len(frames) == 6
    np.testing.assert_allclose([m.t_start for m in ms], np.arange(6) / 300, atol=1e-12)
    np.testing.assert_allclose([m.t_end - m.t_start for m in ms], 2 / 600, atol=1e-12)
    np.testing.assert_allclose(frames, data.reshape(6, 2, 4, 6).mean(axis=1), atol=1e-6)


def test_sensor_noise_saturation_quantisation():
    s = Sensor(dtype="uint16", read_noise=0.01, seed=1)
    out = s.capture(np.full((200, 200), 0.5)).astype(float) / 65535
    assert abs(out.mean() - 0.5) < 1e-3 and abs(out.std() - 0.01) < 5e-4
    s = Sensor(dtype="float32", full_well=1000.0, seed=2)
    out = s.capture(np.full((300, 300), 0.4), gain=2.0)  # electrons 0.2 * 1000, then x2
    assert abs(out.mean() - 0.4) < 2e-3
    assert abs(out.var() - 4 * 0.2 / 1000) < 0.1 * 4 * 0.2 / 1000
    s = Sensor(dtype="uint8", black_level=16)
    np.testing.assert_array_equal(s.capture(np.array([[0.0, 0.5, 1.0, 2.0]])), [[16, np.rint(16 + 0.5 * 239), 255, 255]])
    s = Sensor(layout="bayer_grbg")
    rgb = np.random.default_rng(0).random((4, 6, 3))
    m = s.sample_colour(rgb)
    assert m[0, 0] == rgb[0, 0, 1] and m[0, 1] == rgb[0, 1, 0] and m[1, 0] == rgb[1, 0, 2] and m[1, 1] == rgb[1, 1, 1]


def run(args, **kw):
    return subprocess.run(args, capture_output=True, timeout=120, **kw)


def test_cli_alternate_metadata(tv, tmp_path):
    out = tmp_path / "a.tvf"
    r = run([tv("tv-capture"), "--scene", "square", "--size", "64x48", "--program", "alternate", "--short", "6.02ms",
             "--long", "39.65ms", "--gaps", "27.31ms,0.48ms", "--frames", "4", "-o", str(out)])
    assert r.returncode == 0, r.stderr
    h, frames, ms = read_all(out)
    assert frames.shape == (4, 48, 64) and frames.dtype == np.uint16
    assert [m.tags["exposure"] for m in ms] == ["short", "long"] * 2
    np.testing.assert_allclose([m.exposure for m in ms], [6.02e-3, 39.65e-3] * 2, rtol=1e-9)
    np.testing.assert_allclose([m.t_start for m in ms], [0, 33.33e-3, 73.46e-3, 106.79e-3], atol=1e-12)
    assert ms[0].gain == pytest.approx(39.65 / 6.02) and ms[1].gain == 1.0
    assert h.metadata["history"][-1]["tool"] == "tv-capture"
    # gain compensation: the static background matches in brightness (the square moves, the corners don't
    # change much over 40 ms at 15 px/unit... compare the means of the whole frame loosely)
    assert abs(frames[0].mean() - frames[1].mean()) < 0.05 * frames[1].mean()


def test_cli_coded_split_and_codes_file(tv, tmp_path):
    codes = tmp_path / "codes.json"
    codes.write_text(json.dumps({"codes": ["0011", "0101", "1001", "1110"], "F": 0.6944}))
    r = run([tv("tv-capture"), "--scene", "grating", "--size", "32x4", "--program", "coded", "--codes", str(codes),
             "--frame-time", "16ms", "--frames", "8", "--split", "-o", str(tmp_path / "cam%d.tvf")])
    assert r.returncode == 0, r.stderr
    for c, code in enumerate(["0011", "0101", "1001", "1110"]):
        h, frames, ms = read_all(tmp_path / f"cam{c}.tvf")
        assert len(ms) == 2 and {m.camera_id for m in ms} == {c} and {m.tags["code"] for m in ms} == {code}
        assert h.metadata["camera_id"] == c
        first, last = code.index("1"), code.rindex("1")
        np.testing.assert_allclose([m.t_start for m in ms], [first * 4e-3, 16e-3 + first * 4e-3], atol=1e-12)
        np.testing.assert_allclose([m.t_end for m in ms], [(last + 1) * 4e-3, 16e-3 + (last + 1) * 4e-3], atol=1e-12)


def test_cli_errors(tv):
    def one_line(r, word):
        err = r.stderr.decode()
        assert r.returncode == 2 and err.count("\n") == 1 and word in err and "Traceback" not in err, err

    one_line(run([tv("tv-capture"), "--fps", "500", "--exposure", "3ms", "--frames", "2"]), "longer than the frame")
    one_line(run([tv("tv-capture"), "--fps", "500"]), "--frames")
    one_line(run([tv("tv-capture"), "--scene", "nope", "--fps", "5", "--frames", "1"]), "unknown scene")
    one_line(run([tv("tv-capture"), "--param", "bogus=1", "--fps", "5", "--frames", "1"]), "bogus")
    one_line(run([tv("tv-capture"), "--driver", "ffmpeg", "--device", "lavfi:testsrc2", "--program", "alternate",
                  "--frames", "2"]), "cannot run the alternate program")
    one_line(run([tv("tv-capture"), "--program", "coded", "--codes", "0012", "--frame-time", "1ms", "--frames", "1"]),
             "0012")


def test_cli_ffmpeg_lavfi(tv):
    r = run([tv("tv-capture"), "--driver", "ffmpeg", "--device", "lavfi:testsrc2=size=64x48:rate=25", "--frames",
             "7", "-o", "-", "--format", "npz"])
    assert r.returncode == 0, r.stderr
    import io

    z = np.load(io.BytesIO(r.stdout))
    assert z["frames"].shape == (7, 48, 64) and z["frames"].dtype == np.uint8
    np.testing.assert_allclose(np.diff(z["t_start"]), 0.04, atol=1e-9)


def test_plan(tv, tmp_path):
    plan = tmp_path / "takes.toml"
    plan.write_text("""
[defaults]
size = "32x8"
dtype = "float32"

[[take]]
name = "hs"
scene = "grating"
fps = 500
frames = 5
output = "hs.tvf"

[[take]]
name = "alt"
scene = "flicker"
program = "alternate"
frames = 4
output = "out/alt.npz"
params = { freq = "50" }
""")
    (tmp_path / "out").mkdir()
    r = run([tv("tv-capture"), "--plan", str(plan)])
    assert r.returncode == 0, r.stderr
    assert len(read_all(tmp_path / "hs.tvf")[1]) == 5
    h, frames, ms = read_all(tmp_path / "out" / "alt.npz")
    assert frames.shape == (4, 8, 32) and h.metadata["source"]["params"]["freq"] == 50.0
    plan.write_text("[[take]]\nscene = 'grating'\nbogus = 1\noutput = 'x.tvf'\n")
    r = run([tv("tv-capture"), "--plan", str(plan)])
    assert r.returncode == 2 and b"unknown key 'bogus'" in r.stderr


def test_list_scenes_and_drivers(tv):
    r = run([tv("tv-capture"), "--list-scenes"])
    assert r.returncode == 0
    for name in ("grating", "star", "fan", "square", "translate", "windmill", "fence", "flicker", "droplets",
                 "stopmotion"):
        assert f"\n{name} ".encode() in b"\n" + r.stdout
    r = run([tv("tv-capture"), "--list-drivers"])
    assert all(d in r.stdout for d in (b"sim", b"replay", b"ffmpeg", b"genicam"))
