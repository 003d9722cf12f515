"""The ffmpeg driver against ffmpeg's own ``lavfi`` virtual input device (a
real ffmpeg input path: the same demuxer/filter/pipe code a V4L2 camera
goes through), with ffmpeg itself run separately as the reference."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from tvtools.drivers import Continuous, open_camera
from tvtools.drivers.ffmpeg import FfmpegCamera, parse_device
from tvtools.frames import UserError

SRC = "testsrc2=size=160x120:rate=25"


def reference(ffmpeg_exe, spec, n, pix_fmt, dtype, shape):
    """ffmpeg's own rawvideo output of the first ``n`` frames of ``spec``."""
    out = subprocess.run([ffmpeg_exe, "-v", "error", "-nostdin", "-f", "lavfi", "-i", spec, "-frames:v", str(n),
                          "-f", "rawvideo", "-pix_fmt", pix_fmt, "-"], capture_output=True, check=True).stdout
    return np.frombuffer(out, dtype).reshape((n,) + shape)


def gone(pid: int) -> bool:
    """True when no process (not even a zombie) has this id."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("dtype,pix_fmt,raw", [("uint8", "gray", "u1"), ("uint16", "gray16le", "<u2")])
def test_lavfi_frames_equal_ffmpeg_output(ffmpeg_exe, dtype, pix_fmt, raw):
    with open_camera("ffmpeg", device="lavfi:" + SRC, layout="mono", dtype=dtype, frames=12) as cam:
        h = cam.start()
        got = list(cam.frames())
    assert (h.width, h.height, h.channels, h.dtype, h.fps) == (160, 120, 1, dtype, 25.0)
    assert len(got) == 12
    ref = reference(ffmpeg_exe, SRC, 12, pix_fmt, raw, (120, 160))
    for f, r in zip(got, ref, strict=True):
        assert f.data.dtype == dtype and f.data.shape == (120, 160)
        assert np.array_equal(f.data, r)
    assert len({f.data.tobytes() for f in got}) == 12  # a moving test pattern: every frame differs


def test_timestamps_follow_the_requested_rate():
    # the source runs at 30 fps; we ask for 25: an fps filter re-times it
    with open_camera("ffmpeg", device="lavfi:testsrc2=size=64x48:rate=30", fps=25, dtype="uint8", frames=20) as cam:
        frames = list(cam.frames())
        h = cam.header
    assert [f.index for f in frames] == list(range(20))
    t = np.array([f.meta.t_start for f in frames])
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert np.allclose(np.diff(t), 0.04, rtol=0, atol=1e-9)
    assert all(f.meta.t_end - f.meta.t_start == pytest.approx(0.04) for f in frames)
    assert h.fps == 25.0 and h.metadata["exposure_assumed"] is True and h.metadata["transfer"] == "srgb"
    assert cam.dropped == 0 and not any("dropped" in f.meta.tags for f in frames)


def test_size_roi_rgb_and_float():
    with open_camera("ffmpeg", device="lavfi:testsrc2=size=640x480:rate=30", width=320, height=240,
                     roi=(10, 20, 100, 50), layout="rgb", dtype="float32", frames=3) as cam:
        frames = list(cam.frames())
    assert len(frames) == 3
    for f in frames:
        assert f.data.shape == (50, 100, 3) and f.data.dtype == np.float32
        assert 0.0 <= f.data.min() and f.data.max() <= 1.0
    assert cam.header.white_level == 1.0


def test_rgb_crop_equals_ffmpeg_crop(ffmpeg_exe):
    with open_camera("ffmpeg", device="lavfi:" + SRC, roi=(8, 4, 32, 16), layout="rgb", dtype="uint8",
                     frames=4) as cam:
        got = np.stack([f.data for f in cam.frames()])
    ref = reference(ffmpeg_exe, SRC + ",crop=32:16:8:4", 4, "rgb24", "u1", (16, 32, 3))
    assert np.array_equal(got, ref)


def test_dropped_frames_from_pts_gaps():
    # select drops source frames 3, 7 and 8: real gaps in ffmpeg's own timestamps
    spec = r"testsrc2=size=32x32:rate=25,select=not(eq(n\,3)+between(n\,7\,8))"
    with open_camera("ffmpeg", device="lavfi:" + spec, dtype="uint8", frames=8) as cam:
        frames = list(cam.frames())
    t = [round(f.meta.t_start, 6) for f in frames]
    assert t == [0.0, 0.04, 0.08, 0.16, 0.2, 0.24, 0.36, 0.4]
    assert [f.meta.tags.get("dropped", 0) for f in frames] == [0, 0, 0, 1, 0, 0, 2, 0]
    assert cam.dropped == 3


def test_stop_mid_stream_leaves_no_process():
    cam = FfmpegCamera(device="lavfi:testsrc2=size=640x480:rate=30")
    cam.configure(dtype="uint16", layout="rgb")  # an endless stream of large frames
    it = cam.frames()
    next(it)
    pid = cam._proc.pid
    time.sleep(0.3)  # ffmpeg fills the pipe and blocks writing to it
    t = time.monotonic()
    cam.stop()
    assert time.monotonic() - t < 5
    assert gone(pid)
    # and it can start again
    assert next(cam.frames()).data.shape == (480, 640, 3)
    pid = cam._proc.pid
    cam.stop()
    assert gone(pid)


def test_stop_before_the_end_of_a_counted_stream():
    with open_camera("ffmpeg", device="lavfi:" + SRC, dtype="uint8", frames=1000) as cam:
        for i, _ in enumerate(cam.frames()):
            if i == 2:
                break
        pid = cam._proc.pid
    assert gone(pid)


@pytest.mark.parametrize("device,words", [
    ("lavfi:nosuchsource", "No such filter: 'nosuchsource'"),
    ("nosuchformat:x", "Unknown input format"),
])
def test_bad_device_gives_ffmpegs_error(device, words):
    with pytest.raises(UserError, match=words) as e:
        with open_camera("ffmpeg", device=device, frames=1) as cam:
            cam.start()
    assert device in str(e.value)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="V4L2 paths are Linux devices")
def test_missing_v4l2_device():
    with pytest.raises(UserError, match="/dev/video-tvtools-none.*No such file"):
        open_camera("ffmpeg", device="/dev/video-tvtools-none").start()


def test_bad_crop_is_ffmpegs_error():
    with pytest.raises(UserError, match="Invalid too big or non positive size"):
        open_camera("ffmpeg", device="lavfi:" + SRC, roi=(0, 0, 1000, 10)).start()


@pytest.mark.parametrize("settings,words", [
    ({"exposure": 1e-3}, "cannot set a device's exposure"),
    ({"gain": 2.0}, "cannot set a device's gain"),
    ({"program": Continuous(25, exposure=0.01)}, "cannot set a device's exposure"),
    ({"trigger": "software"}, "free-running"),
    ({"layout": "bayer_rggb"}, "mono or rgb"),
])
def test_settings_ffmpeg_cannot_honour(settings, words):
    with pytest.raises(UserError, match=words):
        open_camera("ffmpeg", device="lavfi:" + SRC, **settings)


def test_continuous_program_sets_the_rate():
    with open_camera("ffmpeg", device="lavfi:" + SRC, program=Continuous(10), dtype="uint8", frames=3) as cam:
        t = [f.meta.t_start for f in cam.frames()]
    assert np.allclose(t, [0.0, 0.1, 0.2])


def test_device_parsing():
    assert parse_device("lavfi:testsrc2=size=640x480:rate=30") == ("lavfi", "testsrc2=size=640x480:rate=30")
    assert parse_device("/dev/video0", "linux") == ("v4l2", "/dev/video0")
    assert parse_device("v4l2:/dev/video2", "darwin") == ("v4l2", "/dev/video2")
    assert parse_device("0", "darwin") == ("avfoundation", "0")
    assert parse_device("0:none", "darwin") == ("avfoundation", "0:none")
    assert parse_device("Integrated Camera", "win32") == ("dshow", "video=Integrated Camera")
    assert parse_device("dshow:video=Cam", "win32") == ("dshow", "video=Cam")
    with pytest.raises(UserError, match="needs device="):
        FfmpegCamera()
    with pytest.raises(UserError, match="no option 'scene'"):
        FfmpegCamera(device="lavfi:" + SRC, scene="fan")


def test_command_line():
    cam = FfmpegCamera(device="/dev/video0") if sys.platform.startswith("linux") else FfmpegCamera(
        device="v4l2:/dev/video0")
    cam.configure(width=640, height=480, fps=30, roi=(0, 0, 320, 240), dtype="uint8", frames=5)
    cmd = cam.command()
    i = cmd.index("-i")
    assert cmd[i - 2:i + 2] == ["-f", "v4l2", "-i", "/dev/video0"]
    assert "-framerate" in cmd[:i] and "-video_size" in cmd[:i]  # the device's own mode
    assert cmd[cmd.index("-vf") + 1] == "crop=320:240:0:0,showinfo=checksum=0"
    assert cmd[-3:] == ["-pix_fmt", "gray", "pipe:1"] and cmd[cmd.index("-frames:v") + 1] == "5"
