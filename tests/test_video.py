"""Video through ffmpeg: real clips (frame counts, re-timing, equality with
ffmpeg's own PNG decode), the stdin pipe, lossless 16-bit sources, the
writer (checked by decoding with ffmpeg itself) and clean shutdown."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest

from tvtools.frames import (
    FormatError,
    Frame,
    FrameMeta,
    StreamHeader,
    UserError,
    open_reader,
    open_writer,
    read_all,
)

GUITAR = "highspeed_video/mit_vidmag/guitar.mp4"
GUITAR_FRAMES = "highspeed_video/mit_vidmag/guitar_frames_000-063"
CAMERA = "highspeed_video/mit_vidmag/camera.mp4"
ALTERNATING = "alternating_exposure"


def encode(ffmpeg_exe, dest, *args):
    subprocess.run([ffmpeg_exe, "-v", "error", "-y", *args, str(dest)], check=True, stdin=subprocess.DEVNULL)
    return dest


@pytest.fixture(scope="module")
def testsrc(tmp_path_factory, ffmpeg_exe):
    """A 2 s, 25 fps testsrc2 clip, index at the front (streamable)."""
    dest = tmp_path_factory.mktemp("video") / "testsrc.mp4"
    return encode(ffmpeg_exe, dest, "-f", "lavfi", "-i", "testsrc2=size=160x120:rate=25:duration=2",
                  "-c:v", "libx264", "-pix_fmt", "yuv420p", "-movflags", "+faststart")


def ffmpeg_decode(ffmpeg_exe, path, pix_fmt, shape, dtype=np.uint8):
    raw = subprocess.run([ffmpeg_exe, "-v", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", pix_fmt, "-"],
                         capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype).reshape((-1,) + tuple(shape))


def ffmpeg_rate(ffmpeg_exe, path) -> str:
    text = subprocess.run([ffmpeg_exe, "-hide_banner", "-i", str(path)], capture_output=True, text=True).stderr
    return re.search(r"([\d.]+k?) fps", text).group(1)


def psnr(a, b) -> float:
    mse = np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def smooth_pattern(n, h=120, w=160):
    """Moving colour gradients (no edges, so chroma subsampling costs little)."""
    y, x = np.mgrid[0:h, 0:w].astype(float)
    frames = []
    for i in range(n):
        r = 128 + 90 * np.sin(2 * np.pi * (x / 200 + i / 30))
        g = 128 + 90 * np.cos(2 * np.pi * (y / 150 - i / 40))
        b = 128 + 50 * np.sin(2 * np.pi * ((x + y) / 300 + i / 25))
        frames.append(np.stack([r, g, b], -1))
    return np.clip(np.rint(frames), 0, 255).astype(np.uint8)


def write(dest, header, frames, **options):
    with open_writer(dest, header, **options) as w:
        for i, f in enumerate(frames):
            w.write(Frame(f, FrameMeta.regular(i, header.fps)))


# -- reading real clips ---------------------------------------------------------


def test_guitar_retimed_to_600_fps_equals_ffmpeg_pngs(shared_data):
    from PIL import Image

    path = shared_data(GUITAR)
    pngs = shared_data(GUITAR_FRAMES)
    with open_reader(path, fps=600) as r:
        h = r.header
        assert r.format_name == "video" and r.n_frames == 300
        assert (h.width, h.height, h.channels, h.dtype, h.layout, h.fps) == (432, 192, 3, "uint8", "rgb", 600.0)
        md = h.metadata
        assert md["container_fps"] == pytest.approx(30000 / 1001)  # the 29.97 fps playback rate
        assert md["transfer"] == "bt709" and md["exposure_assumed"] is True
        assert (md["source_codec"], md["source_pix_fmt"]) == ("h264", "yuvj420p")
        frames = list(r)
    assert len(frames) == 300  # SOURCE.md: 300 consecutive frames captured at 600 fps
    i = np.arange(300)
    assert np.allclose([f.meta.t_start for f in frames], i / 600, rtol=0, atol=1e-12)
    assert np.allclose([f.meta.t_end for f in frames], (i + 1) / 600, rtol=0, atol=1e-12)
    # The PNGs are ffmpeg's own RGB decode of the same frames (5.1; ours is the
    # ffmpeg imageio-ffmpeg ships). swscale's YUV->RGB rounding may move a code
    # by one between versions; today they are identical.
    ref = np.stack([np.asarray(Image.open(pngs / f"frame_{k:03d}.png").convert("RGB")) for k in range(64)])
    got = np.stack([f.data for f in frames[:64]])
    diff = np.abs(got.astype(int) - ref)
    assert diff.max() <= 1 and diff.mean() < 0.01


def test_alternating_exposure_clips(shared_data):
    for name, count in (("2exp_3stop_10-11-10.30.42.mp4", 74), ("3exp_2stop_10-11-10.34.11.mp4", 71)):
        h, frames, metas = read_all(shared_data(f"{ALTERNATING}/{name}"))
        assert frames.shape == (count, 136, 256, 3) and h.fps == 24.0
        assert metas[-1].t_start == pytest.approx((count - 1) / 24)
    means = frames.reshape(len(frames), -1).mean(1)
    assert means[0] < means[1] < means[2] > means[3]  # 3 exposures, 2 stops apart: 45 / 80 / 114 / 34 ...
    h, frames, metas = read_all(shared_data(f"{ALTERNATING}/dynamic_2exp_scene_000_ref_low_step1.gif"))
    assert frames.shape == (5, 136, 256, 3)
    assert h.fps == pytest.approx(1 / 0.6)  # 600 ms per frame
    assert np.allclose(frames.reshape(5, -1).mean(1), [44.5, 104.8, 44.6, 104.4, 44.4], atol=2)


def test_stdin_pipe_equals_file(testsrc, monkeypatch):
    h_file, from_file, m_file = read_all(testsrc)
    assert from_file.shape == (50, 120, 160, 3)
    r_fd, w_fd = os.pipe()
    data = testsrc.read_bytes()

    def produce():  # a slow producer, in small pieces, like an upstream tool
        with os.fdopen(w_fd, "wb") as f:
            for k in range(0, len(data), 4096):
                f.write(data[k : k + 4096])

    t = threading.Thread(target=produce, daemon=True)
    t.start()
    with os.fdopen(r_fd, "rb") as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        with open_reader("-") as r:
            assert r.n_frames is None and r.format_name == "video"
            h_pipe = r.header
            from_pipe = np.stack([f.data for f in r])
    t.join(5)
    assert h_pipe.to_dict() == h_file.to_dict()
    assert np.array_equal(from_pipe, from_file)


def test_mp4_with_index_at_the_end_from_a_pipe_is_explained(tmp_path, ffmpeg_exe, monkeypatch):
    # (large enough that the index is beyond what ffmpeg keeps buffered)
    clip = encode(ffmpeg_exe, tmp_path / "late.mp4", "-f", "lavfi", "-i", "testsrc2=size=160x120:rate=25:duration=4",
                  "-c:v", "libx264", "-pix_fmt", "yuv420p")
    with open(clip, "rb") as f:
        monkeypatch.setattr(sys, "stdin", f)
        with pytest.raises(FormatError, match="faststart"):
            read_all("-")
    assert len(read_all(clip)[1]) == 100  # from the file it is fine


def test_lossless_16_bit_and_grey_sources_are_exact(tmp_path, ffmpeg_exe):
    rng = np.random.default_rng(5)
    rgb48 = rng.integers(0, 65536, (4, 6, 8, 3), dtype=np.uint16)
    gray16 = rng.integers(0, 65536, (4, 6, 8), dtype=np.uint16)
    gray10 = rng.integers(0, 1024, (4, 6, 8), dtype=np.uint16)
    gray8 = rng.integers(0, 256, (4, 6, 8), dtype=np.uint8)
    cases = [  # (data, raw pix_fmt, expected decode, dtype, layout)
        (rgb48, "rgb48le", rgb48, "uint16", "rgb"),
        (gray16, "gray16le", gray16, "uint16", "mono"),
        (gray10, "gray10le", (gray10 << 6) | (gray10 >> 4), "uint16", "mono"),  # ffmpeg's 10 -> 16 bit scaling
        (gray8, "gray", gray8, "uint8", "mono"),
    ]
    for k, (data, pix_fmt, expected, dtype, layout) in enumerate(cases):
        clip = tmp_path / f"c{k}.mkv"
        subprocess.run([ffmpeg_exe, "-v", "error", "-f", "rawvideo", "-pix_fmt", pix_fmt, "-s", "8x6", "-r", "25",
                        "-i", "-", "-c:v", "ffv1", str(clip)], input=data.tobytes(), check=True)
        h, got, _ = read_all(clip)
        assert (h.dtype, h.layout, h.white_level) == (dtype, layout, 65535.0 if dtype == "uint16" else 255.0)
        assert np.array_equal(got, expected), pix_fmt


def test_not_a_video(tmp_path):
    bad = tmp_path / "noise.bin"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(FormatError, match="noise.bin"):
        read_all(bad)


# -- closing --------------------------------------------------------------------


def _assert_closes_quickly(r):
    assert r.read() is not None and r.read() is not None
    proc = r._proc
    t0 = time.monotonic()
    r.close()
    assert time.monotonic() - t0 < 2.0
    assert proc.returncode is not None  # reaped: no zombie
    assert not os.path.exists(f"/proc/{proc.pid}") or sys.platform != "linux"


def test_close_mid_stream_ends_ffmpeg(tmp_path, ffmpeg_exe, monkeypatch):
    clip = encode(ffmpeg_exe, tmp_path / "long.mp4", "-f", "lavfi", "-i", "testsrc2=size=64x48:rate=25:duration=120",
                  "-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p", "-movflags", "+faststart")
    _assert_closes_quickly(open_reader(clip))
    # from a pipe whose producer never stops: ffmpeg and the feeding thread end too
    r_fd, w_fd = os.pipe()
    data = clip.read_bytes()

    def produce():
        try:
            with os.fdopen(w_fd, "wb") as f:
                f.write(data)
                while True:
                    f.write(b"\0" * 4096)
        except OSError:
            pass

    t = threading.Thread(target=produce, daemon=True)
    t.start()
    stdin = os.fdopen(r_fd, "rb")
    monkeypatch.setattr(sys, "stdin", stdin)
    r = open_reader("-")
    _assert_closes_quickly(r)
    r._feeder.join(2)
    assert not r._feeder.is_alive()
    stdin.close()  # the producer now fails and ends
    t.join(2)


def test_close_real_clip_after_two_frames(shared_data):
    _assert_closes_quickly(open_reader(shared_data(CAMERA)))


# -- writing --------------------------------------------------------------------


def test_mp4_writer_quality_count_and_rate(tmp_path, ffmpeg_exe):
    frames = smooth_pattern(40)
    header = StreamHeader.for_array(frames[0], fps=600.0, metadata={"transfer": "bt709"})
    write(tmp_path / "out.mp4", header, frames)
    decoded = ffmpeg_decode(ffmpeg_exe, tmp_path / "out.mp4", "rgb24", frames.shape[1:])
    assert len(decoded) == 40 and ffmpeg_rate(ffmpeg_exe, tmp_path / "out.mp4") == "600"
    # default CRF 18; most of the loss is 4:2:0 chroma and 8-bit YUV rounding
    assert psnr(decoded, frames) > 38
    h, back, metas = read_all(tmp_path / "out.mp4")  # our reader: tags survive
    assert h.fps == 600.0 and h.metadata["transfer"] == "bt709" and "transfer_assumed" not in h.metadata
    assert psnr(back, frames) > 38


def test_uint16_frames_are_scaled_between_black_and_white(tmp_path, ffmpeg_exe):
    rng = np.random.default_rng(1)
    base = smooth_pattern(10).astype(float) / 255
    x16 = np.clip(base * 4400 + 800 + rng.normal(0, 2, base.shape), 0, 65535).astype(np.uint16)  # some below black
    header = StreamHeader.for_array(x16[0], fps=30.0, black_level=1000, white_level=5000)
    with pytest.warns(UserWarning, match="scaled to 8 bits"):
        write(tmp_path / "u16.mp4", header, x16)
    expected = np.clip(np.rint((x16.astype(float) - 1000) / 4000 * 255), 0, 255)
    decoded = ffmpeg_decode(ffmpeg_exe, tmp_path / "u16.mp4", "rgb24", x16.shape[1:])
    assert len(decoded) == 10 and psnr(decoded, expected) > 38
    assert psnr(decoded, np.clip(x16 / 257, 0, 255)) < 25  # not a plain 16 -> 8 bit shift


def test_mono_odd_size_is_padded(tmp_path, ffmpeg_exe):
    gray = smooth_pattern(5, h=25, w=33)[..., 1]
    with pytest.warns(UserWarning, match="padded"):
        write(tmp_path / "odd.mp4", StreamHeader.for_array(gray[0], fps=25.0), gray)
    decoded = ffmpeg_decode(ffmpeg_exe, tmp_path / "odd.mp4", "gray", (26, 34))
    assert len(decoded) == 5 and psnr(decoded[:, :25, :33], gray) > 38


@pytest.mark.parametrize("ext,bound", [(".mkv", 38), (".mov", 38), (".avi", 35), (".webm", 35), (".gif", 25)])
def test_other_containers(tmp_path, ffmpeg_exe, ext, bound):
    frames = smooth_pattern(8, h=48, w=64)
    write(tmp_path / f"o{ext}", StreamHeader.for_array(frames[0], fps=25.0), frames)
    decoded = ffmpeg_decode(ffmpeg_exe, tmp_path / f"o{ext}", "rgb24", frames.shape[1:])
    assert len(decoded) == 8 and psnr(decoded, frames) > bound
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # temporary name renamed


def test_writer_to_stdout_is_fragmented_mp4(tmp_path, ffmpeg_exe):
    script = (
        "import numpy as np\n"
        "from tvtools.frames import open_writer, Frame, FrameMeta, StreamHeader\n"
        "h = StreamHeader(width=64, height=48, channels=3, layout='rgb', fps=50.0)\n"
        "with open_writer('-', h, format='video') as w:\n"
        "    for i in range(12):\n"
        "        w.write(Frame(np.full((48, 64, 3), 20 * i, np.uint8), FrameMeta.regular(i, 50.0)))\n"
    )
    out = tmp_path / "piped.mp4"
    with open(out, "wb") as f:
        subprocess.run([sys.executable, "-c", script], stdout=f, check=True)
    decoded = ffmpeg_decode(ffmpeg_exe, out, "gray", (48, 64))
    assert len(decoded) == 12 and ffmpeg_rate(ffmpeg_exe, out) == "50"
    assert np.allclose(decoded.reshape(12, -1).mean(1), 20 * np.arange(12), atol=2)


def test_writer_refusals(tmp_path):
    with pytest.raises(UserError, match="demosaic first"):
        open_writer(tmp_path / "b.mp4", StreamHeader(width=8, height=8, layout="bayer_rggb"))
    with pytest.raises(UserError, match="MPEG-1/2"):
        open_writer(tmp_path / "b.mpg", StreamHeader(width=8, height=8, fps=600.0))
    w = open_writer(tmp_path / "empty.mp4", StreamHeader(width=8, height=8))
    with pytest.raises(UserError, match="no frames"):
        w.close()
    assert not list(tmp_path.iterdir())


def test_round_trip_through_our_reader_keeps_geometry(tmp_path):
    frames = smooth_pattern(6, h=40, w=64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # uint8 even-sized RGB: no conversion, no padding
        write(tmp_path / "rt.mkv", StreamHeader.for_array(frames[0], fps=120.0), frames)
    h, back, metas = read_all(tmp_path / "rt.mkv")
    assert back.shape == frames.shape and h.fps == 120.0
    assert metas[5].t_start == pytest.approx(5 / 120)


def test_read_into_caller_buffer(testsrc):
    with open_reader(testsrc) as r:
        buf = r.header.empty_frame()
        first = r.read(out=buf)
        assert first.data is buf
        second = r.read(out=buf)
        assert second.data is buf and second.meta.index == 1
    _, ref, _ = read_all(testsrc)
    assert np.array_equal(buf, ref[1])


def test_writer_to_a_named_pipe_writes_in_place(tmp_path, ffmpeg_exe, fifo_reader):
    """-o FIFO (or /dev/null): ffmpeg writes into it and it stays a FIFO (files go to a temporary name then
    a rename, which would have replaced it with a regular file)."""
    import stat

    frames = smooth_pattern(6, h=48, w=64)
    fifo = tmp_path / "o.mkv"
    os.mkfifo(fifo)
    th, got = fifo_reader(fifo)
    write(fifo, StreamHeader.for_array(frames[0], fps=25.0), frames)
    th.join(30)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not list(tmp_path.glob(".o.part*"))
    (tmp_path / "copy.mkv").write_bytes(bytes(got))
    decoded = ffmpeg_decode(ffmpeg_exe, tmp_path / "copy.mkv", "rgb24", frames.shape[1:])
    assert len(decoded) == 6 and psnr(decoded, frames) > 38
