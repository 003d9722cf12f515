"""YUV4MPEG2 reader and writer (tvtools/frames/y4m.py).

References: the writer's bytes are checked against the format spelled out
by hand (docs/_sections/y4m.md); ffmpeg (the real binary) is the reference
for reading its y4m and for decoding ours; the RGB round trip is checked
against its proven bound (<= 1 code); the parser is fuzzed against a small
independent framing of the same bytes.
"""

from __future__ import annotations

import base64
import io
import json
import subprocess

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tvtools.frames import (
    BAYER_PATTERNS,
    FormatError,
    Frame,
    FrameMeta,
    StreamHeader,
    TimestampError,
    TruncatedError,
    UserError,
    open_reader,
    open_writer,
    y4m,
)
from tvtools.frames.registry import Input
from tvtools.frames.streams import ByteSource

W, H = 160, 120  # ffmpeg test source size


# -- helpers ----------------------------------------------------------------
def reader_of(data: bytes, name: str = "mem.y4m", **options) -> y4m.Reader:
    return y4m.Reader(Input(name=name, stream=ByteSource(io.BytesIO(data), name, True)), **options)


def read_bytes(data: bytes, **options):
    r = reader_of(data, **options)
    return r.header, list(r)


def write_bytes(tmp_path, header, frames, metas=None, **options) -> bytes:
    path = tmp_path / "out.y4m"
    with y4m.Writer(str(path), header, **options) as w:
        for i, f in enumerate(frames):
            w.write(Frame(f, metas[i] if metas else FrameMeta.regular(i, header.fps)))
    return path.read_bytes()


def ffmpeg(exe, args, data=None) -> bytes:
    r = subprocess.run([exe, "-loglevel", "error", *args], input=data, capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr.decode(errors="replace")
    return r.stdout


def ffmpeg_testsrc(exe, pix_fmt, frames=10) -> bytes:
    src = ["-f", "lavfi", "-i", f"testsrc2=size={W}x{H}:rate=25", "-frames:v", str(frames)]
    return ffmpeg(exe, [*src, "-pix_fmt", pix_fmt, "-strict", "-1", "-f", "yuv4mpegpipe", "-"])


def ffmpeg_decode(exe, data: bytes, pix_fmt: str, vf: str | None = None) -> np.ndarray:
    args = ["-f", "yuv4mpegpipe", "-i", "-", *(["-vf", vf] if vf else []), "-f", "rawvideo", "-pix_fmt", pix_fmt, "-"]
    return np.frombuffer(ffmpeg(exe, args, data), "<u2" if pix_fmt.endswith("le") else "u1")


def irregular_metas(n: int) -> list[FrameMeta]:
    """Metadata no y4m header could derive: irregular times, gains, cameras, tags."""
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.001, 0.1, n)) + 1 / 3
    return [
        FrameMeta(
            index=3 * i + 5,
            t_start=float(t[i]),
            t_end=float(t[i] + 0.1 / 7),
            gain=[1.0, 2.5, 1 / 3][i % 3],
            camera_id=i % 2,
            tags={} if i == 0 else {"code": [1, 0, 1], "exposure": "short", "t_center": float(t[i]) + 1e-9, "é": i},
        )
        for i in range(n)
    ]


def rich_header(dtype: str, layout: str, width=8, height=6) -> StreamHeader:
    return StreamHeader(
        width=width,
        height=height,
        channels=3 if layout == "rgb" else 1,
        dtype=dtype,
        layout=layout,
        fps=1000 / 7,
        black_level=64.0,
        white_level=1023.0 if dtype == "uint16" else 250.0,
        metadata={"history": [{"tool": "tv-capture", "params": {"µs": 1.5e-7}}], "camera": "Ph\u00f6tron", "n": None},
    )


def random_frames(header: StreamHeader, n: int, seed=0) -> np.ndarray:
    info = np.iinfo(header.dtype)
    return np.random.default_rng(seed).integers(0, info.max, (n, *header.shape), dtype=header.dtype, endpoint=True)


LAYOUTS_EXACT = ["mono"] + ["bayer_" + p.lower() for p in BAYER_PATTERNS]


# -- bit-exact round trips ----------------------------------------------------
@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
@pytest.mark.parametrize("layout", LAYOUTS_EXACT)
def test_roundtrip_exact_with_metadata(tmp_path, dtype, layout):
    header = rich_header(dtype, layout)
    frames = random_frames(header, 5)
    frames[0].flat[:2] = (0, np.iinfo(dtype).max)  # the extremes survive
    metas = irregular_metas(5)
    data = write_bytes(tmp_path, header, frames, metas, tvmeta=True)
    got_header, got = read_bytes(data)
    assert got_header.to_dict() == header.to_dict()
    assert len(got) == 5
    for f, ref, meta in zip(got, frames, metas, strict=True):
        assert f.data.dtype == ref.dtype and np.array_equal(f.data, ref)
        assert f.meta == meta  # dataclass equality: every field, floats exactly


@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
def test_writer_bytes_follow_the_documented_layout(tmp_path, dtype):
    """Independent of our reader: parse what the writer wrote by hand."""
    header = rich_header(dtype, "bayer_gbrg")
    frames = random_frames(header, 2, seed=3)
    metas = irregular_metas(2)
    data = write_bytes(tmp_path, header, frames, metas, tvmeta=True)
    line, rest = data.split(b"\n", 1)
    tokens = line.decode("ascii").split(" ")
    c = "Cmono16" if dtype == "uint16" else "Cmono"
    assert tokens[:9] == ["YUV4MPEG2", "W8", "H6", "F1000:7", "Ip", "A1:1", c, "XCOLORRANGE=FULL", tokens[8]]
    assert tokens[8].startswith("XTVH=") and len(tokens) == 9
    b64 = tokens[8][5:]
    assert json.loads(base64.urlsafe_b64decode(b64 + "=" * (-len(b64) % 4))) == header.to_dict()
    for f, meta in zip(frames, metas, strict=True):
        fl, rest = rest.split(b"\n", 1)
        want = f"FRAME XTVI={meta.index} XTVS={meta.t_start!r} XTVE={meta.t_end!r}"
        if meta.gain != 1.0:
            want += f" XTVG={meta.gain!r}"
        if meta.camera_id:
            want += f" XTVC={meta.camera_id}"
        if meta.tags:
            tags = json.dumps(meta.tags, separators=(",", ":")).encode()
            want += " XTVT=" + base64.urlsafe_b64encode(tags).rstrip(b"=").decode()
        assert fl.decode("ascii") == want
        payload = f.astype(f.dtype.newbyteorder("<")).tobytes()  # y4m 16-bit samples are little-endian
        assert rest[: len(payload)] == payload
        rest = rest[len(payload) :]
    assert rest == b""


@pytest.mark.parametrize("layout", ["mono", "bayer_rggb"])
def test_plain_output_for_ffmpeg_derives_metadata(tmp_path, layout):
    """Without tvmeta: bare FRAME lines, samples exact, Bayer layout kept,
    times derived from the F ratio as t = i * d / n."""
    header = StreamHeader(width=8, height=4, dtype="uint16", layout=layout, fps=30000 / 1001)
    frames = random_frames(header, 4)
    data = write_bytes(tmp_path, header, frames)
    line = data.split(b"\n", 1)[0]
    assert len(line) < y4m.FFMPEG_MAX_HEADER and b"F30000:1001" in line
    assert data.count(b"FRAME\n") == 4
    got_header, got = read_bytes(data)
    assert got_header.layout == layout and got_header.fps == 30000 / 1001
    assert got_header.metadata["exposure_assumed"] is True
    for i, f in enumerate(got):
        assert np.array_equal(f.data, frames[i])
        assert (f.meta.index, f.meta.t_start, f.meta.t_end) == (i, i * 1001 / 30000, (i + 1) * 1001 / 30000)


@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
def test_rgb_roundtrip_within_one_code(tmp_path, dtype):
    header = StreamHeader(width=64, height=40, channels=3, dtype=dtype, layout="rgb", fps=24.0)
    frames = random_frames(header, 3)
    m = np.iinfo(dtype).max
    corners = np.array([[r, g, b] for r in (0, m) for g in (0, m) for b in (0, m)], dtype)
    frames[0, 0, :8] = corners  # saturated primaries: chroma clipping
    frames[1, 1] = np.repeat(np.linspace(0, m, 64).astype(dtype)[:, None], 3, axis=1)  # greys
    data = write_bytes(tmp_path, header, frames, tvmeta=True)
    got_header, got = read_bytes(data)
    assert got_header.to_dict() == header.to_dict()
    out = np.stack([f.data for f in got])
    err = np.abs(out.astype(np.int64) - frames)
    assert err.max() <= 1  # the documented bound (y4m.rgb_to_ycbcr)
    assert np.array_equal(out[1, 1], frames[1, 1])  # greys exact
    assert 0.1 < err.mean() < 0.5  # it is lossy, but only by rounding


def test_rgb_bound_holds_for_every_8bit_colour():
    v = np.arange(1 << 24, dtype=np.uint32).reshape(4096, 4096)
    rgb = np.stack([v >> 16, (v >> 8) & 255, v & 255], axis=-1).astype(np.uint8)
    planes = y4m.rgb_to_ycbcr(rgb, np.empty((3, 4096, 4096), np.uint8), 8)
    out = np.empty_like(rgb)
    y4m.ycbcr_to_rgb(planes[0], planes[1].astype(np.float32), planes[2].astype(np.float32), 8, True, out)
    assert np.abs(out.astype(np.int16) - rgb).max() == 1


def test_float32_is_refused(tmp_path):
    header = StreamHeader(width=4, height=4, dtype="float32")
    with pytest.raises(UserError, match=r"tv-convert --dtype uint16"):
        y4m.Writer(str(tmp_path / "f.y4m"), header)
    assert not list(tmp_path.iterdir())  # refused before creating anything


def test_registry_reads_and_writes_y4m_files(tmp_path):
    header = StreamHeader(width=6, height=4, fps=50.0)
    frames = random_frames(header, 3)
    path = tmp_path / "clip.y4m"
    with open_writer(str(path), header, tvmeta=True) as w:
        for i, f in enumerate(frames):
            w.write(Frame(f, FrameMeta.regular(i, 50.0)))
    with open_reader(str(path)) as r:
        assert r.format_name == "y4m" and r.header.to_dict() == header.to_dict()
        assert np.array_equal(np.stack([f.data for f in r]), frames)


def test_read_into_caller_buffer():
    data = b"YUV4MPEG2 W4 H2 F25:1 Cmono16\n" + b"FRAME\n" + bytes(range(16)) * 1 + b"FRAME\n" + bytes(16)
    r = reader_of(data)
    buf = r.header.empty_frame()
    f = r.read(out=buf)
    assert f.data is buf and np.array_equal(buf, np.frombuffer(bytes(range(16)), "<u2").reshape(2, 4))
    assert r.read(out=buf).data is buf and not buf.any()
    assert r.read(out=buf) is None


def test_retime_options(tmp_path):
    """fps= and exposure= re-time a stream, as the video reader's options do."""
    header = rich_header("uint8", "mono")
    metas = irregular_metas(3)
    data = write_bytes(tmp_path, header, random_frames(header, 3), metas, tvmeta=True)
    r = reader_of(data, fps=600.0)
    assert r.header.fps == 600.0 and r.header.metadata["exposure_assumed"] is True
    for i, (f, m) in enumerate(zip(r, metas, strict=True)):
        assert (f.meta.t_start, f.meta.t_end) == (i / 600, (i + 1) / 600)
        assert (f.meta.index, f.meta.gain, f.meta.tags) == (m.index, m.gain, m.tags)  # the rest is kept
    plain = write_bytes(tmp_path, header, random_frames(header, 3))
    r = reader_of(plain, exposure=1e-4)
    assert "exposure_assumed" not in r.header.metadata
    assert [(f.meta.t_start, f.meta.t_end) for f in r] == [(i * 7 / 1000, i * 7 / 1000 + 1e-4) for i in range(3)]
    with pytest.raises(UserError, match="fps"):
        reader_of(plain, fps=-1.0)


@pytest.mark.parametrize(
    ("fps", "ratio"),
    [(25.0, (25, 1)), (30000 / 1001, (30000, 1001)), (24000 / 1001, (24000, 1001)), (1e6, (1000000, 1)), (None, (0, 0))],
)
def test_frame_rate_ratio(fps, ratio):
    assert y4m.frame_rate(fps) == ratio


@pytest.mark.parametrize("fps", [1e-5, 1 / 3600, 123.456789, 12345.678])
def test_frame_rate_ratio_is_close(fps):
    n, d = y4m.frame_rate(fps)
    assert 0 < n < 2**31 and 0 < d < 2**31 and abs(n / d - fps) <= 1e-6 * fps


# -- ffmpeg interop -----------------------------------------------------------
@pytest.mark.parametrize(("pix_fmt", "raw_fmt"), [("gray", "gray"), ("gray16le", "gray16le")])
def test_read_ffmpeg_gray(ffmpeg_exe, pix_fmt, raw_fmt):
    data = ffmpeg_testsrc(ffmpeg_exe, pix_fmt)
    ref = ffmpeg_decode(ffmpeg_exe, data, raw_fmt).reshape(10, H, W)
    header, frames = read_bytes(data)
    assert header.layout == "mono" and header.dtype == ("uint16" if "16" in pix_fmt else "uint8")
    assert header.fps == 25.0 and header.metadata["exposure_assumed"] is True
    assert header.metadata["y4m"]["colorspace"] == ("mono16" if "16" in pix_fmt else "mono")
    assert header.metadata["y4m"]["color_range"] == "FULL"
    assert header.metadata["transfer"] == "bt709" and header.metadata["transfer_assumed"] is True
    assert len(frames) == 10
    for i, f in enumerate(frames):
        assert np.array_equal(f.data, ref[i])
        assert (f.meta.index, f.meta.t_start, f.meta.t_end) == (i, i / 25, (i + 1) / 25)


def test_read_ffmpeg_gray10(ffmpeg_exe):
    data = ffmpeg_testsrc(ffmpeg_exe, "gray10le", frames=3)
    assert b" Cmono10 " in data.split(b"\n", 1)[0] + b" "
    ref = ffmpeg_decode(ffmpeg_exe, data, "gray10le").reshape(3, H, W)
    header, frames = read_bytes(data)
    assert header.dtype == "uint16" and header.white_level == 1023
    assert np.array_equal(np.stack([f.data for f in frames]), ref)


def test_444alpha_drops_alpha():
    planes = np.random.default_rng(5).integers(0, 256, (4, 2, 3), dtype=np.uint8)
    head = b"YUV4MPEG2 W3 H2 F25:1 "
    _, with_alpha = read_bytes(head + b"C444alpha\n" + b"FRAME\n" + planes.tobytes())
    _, without = read_bytes(head + b"C444\n" + b"FRAME\n" + planes[:3].tobytes())
    assert np.array_equal(with_alpha[0].data, without[0].data)


# Our RGB against ffmpeg's rgb24 decode told the same matrix (BT.601), range
# and chroma siting, with bilinear chroma upsampling (ours is linear too):
# both evaluate the same equations, ffmpeg in fixed point, we in float32, so
# a value near a rounding boundary may round either way: tolerance 1 code.
# The mean error bounds systematic mistakes (a wrong matrix, range or siting
# costs several codes on average; see the negative control below).
COLOUR_CASES = [
    ("yuv444p", None, "C444", "limited", "center"),
    ("yuv420p", None, "C420jpeg", "limited", "center"),
    ("yuvj420p", None, "C420jpeg", "full", "center"),
    ("yuv420p", b"C420mpeg2", "C420mpeg2", "limited", "left"),
    ("yuv420p", b"C420paldv", "C420paldv", "limited", "topleft"),
    ("yuv422p", None, "C422", "limited", "left"),
]


@pytest.mark.parametrize(("pix_fmt", "retag", "ctag", "rng", "loc"), COLOUR_CASES)
def test_read_ffmpeg_colour(ffmpeg_exe, pix_fmt, retag, ctag, rng, loc):
    data = ffmpeg_testsrc(ffmpeg_exe, pix_fmt)
    if retag:  # same samples, other chroma siting (ffmpeg writes these tags only from sources that carry it)
        data = data.replace(b"C420jpeg", retag, 1)
    assert f" {ctag} ".encode() in data.split(b"\n", 1)[0] + b" "
    vf = (
        f"scale=in_range={rng}:out_range=full:in_color_matrix=bt601:in_chroma_loc={loc}"
        ":flags=bilinear+accurate_rnd+full_chroma_int"
    )
    ref = ffmpeg_decode(ffmpeg_exe, data, "rgb24", vf).reshape(10, H, W, 3)
    header, frames = read_bytes(data)
    assert header.layout == "rgb" and header.dtype == "uint8" and len(frames) == 10
    assert header.metadata["y4m"]["matrix"] == "bt601"
    assert header.metadata["y4m"]["color_range"] == ("FULL" if rng == "full" else None)
    err = np.abs(np.stack([f.data for f in frames]).astype(np.int16) - ref)
    assert err.max() <= 1 and err.mean() < 0.01
    if loc != "center":  # negative control: the siting matters, so the test can see it
        wrong = vf.replace(f"in_chroma_loc={loc}", "in_chroma_loc=center")
        ref2 = ffmpeg_decode(ffmpeg_exe, data, "rgb24", wrong).reshape(10, H, W, 3)
        assert np.abs(np.stack([f.data for f in frames]).astype(np.int16) - ref2).mean() > 0.5


@pytest.mark.parametrize("pix_fmt", ["yuv420p16le", "yuv444p16le"])
def test_read_ffmpeg_colour_16bit(ffmpeg_exe, pix_fmt):
    """16-bit: ffmpeg's own rgb48 decode stretches limited white to 65280, not
    65535 (H.273), and wraps out-of-gamut values, so it cannot be the
    reference. ffmpeg upsamples the chroma (to yuv444p16); the BT.601/H.273
    conversion is redone here in float64. Tolerance 1 code (rounding)."""
    data = ffmpeg_testsrc(ffmpeg_exe, pix_fmt, frames=3)
    yuv = ffmpeg_decode(ffmpeg_exe, data, "yuv444p16le", "scale=flags=bilinear+accurate_rnd+full_chroma_int")
    y, cb, cr = yuv.reshape(3, 3, H, W).transpose(1, 0, 2, 3).astype(np.float64)
    y = (y - 4096) * 65535 / (219 * 256)
    cb, cr = ((c - 32768) * 65535 / (224 * 256) for c in (cb, cr))
    r, b = y + 1.402 * cr, y + 1.772 * cb
    g = (y - 0.299 * r - 0.114 * b) / 0.587
    ref = np.clip(np.rint(np.stack([r, g, b], axis=-1)), 0, 65535)
    header, frames = read_bytes(data)
    assert header.dtype == "uint16" and header.white_level == 65535
    err = np.abs(np.stack([f.data for f in frames]) - ref)
    assert err.max() <= 1 and err.mean() < 0.01


@pytest.mark.parametrize(("dtype", "layout", "pix_fmt"), [("uint8", "mono", "gray"), ("uint16", "bayer_grbg", "gray16le")])
def test_ffmpeg_reads_our_mono_exactly(tmp_path, ffmpeg_exe, dtype, layout, pix_fmt):
    header = StreamHeader(width=64, height=48, dtype=dtype, layout=layout, fps=30000 / 1001)
    frames = random_frames(header, 7)
    data = write_bytes(tmp_path, header, frames)
    ref = ffmpeg_decode(ffmpeg_exe, data, pix_fmt).reshape(frames.shape)
    assert np.array_equal(ref, frames)  # every frame, none dropped or repeated


# ffmpeg decoding our full-range BT.601 4:4:4 (told only by XCOLORRANGE=FULL):
# our quantisation costs <= 1 code, ffmpeg's fixed-point decode may round the
# other way once more: tolerance 2 codes (measured: 1 in 8 bits, 2 in 16).
@pytest.mark.parametrize(("dtype", "pix_fmt"), [("uint8", "rgb24"), ("uint16", "rgb48le")])
def test_ffmpeg_reads_our_rgb(tmp_path, ffmpeg_exe, dtype, pix_fmt):
    header = StreamHeader(width=64, height=48, channels=3, dtype=dtype, layout="rgb", fps=25.0)
    frames = random_frames(header, 4)
    data = write_bytes(tmp_path, header, frames)
    ref = ffmpeg_decode(ffmpeg_exe, data, pix_fmt).reshape(frames.shape)
    err = np.abs(ref.astype(np.int64) - frames)
    assert err.max() <= 2 and err.mean() < 0.5


def test_ffmpeg_refuses_tvmeta_streams(tmp_path, ffmpeg_exe):
    """Why tvmeta is off by default: ffmpeg cannot read those streams (its
    demuxer caps the header line at 96 bytes). It must fail loudly, not
    mis-count frames."""
    header = StreamHeader(width=16, height=8, fps=25.0)
    data = write_bytes(tmp_path, header, random_frames(header, 3), tvmeta=True)
    r = subprocess.run(
        [ffmpeg_exe, "-loglevel", "error", "-f", "yuv4mpegpipe", "-i", "-", "-f", "rawvideo", "-"],
        input=data,
        capture_output=True,
        timeout=60,
    )
    assert r.returncode != 0 and not r.stdout


# -- malformed input: one clear error ----------------------------------------
GOOD = b"YUV4MPEG2 W4 H2 F25:1 Ip A1:1 Cmono\n" + (b"FRAME\n" + bytes(8)) * 3


@pytest.mark.parametrize(
    ("data", "exc", "pattern"),
    [
        (b"YUV4MPEG3 W4 H2\n", FormatError, "bad magic"),
        (b"\x89TVF", FormatError, "bad magic"),
        (b"YUV4MPEG2 W4 H2 Cmono", TruncatedError, "inside the y4m stream header"),
        (b"YUV4MPEG2 H2 Cmono\n", FormatError, "lacks the frame size"),
        (b"YUV4MPEG2 W4 H-2 Cmono\n", FormatError, "frame size parameter"),
        (b"YUV4MPEG2 W4 H2 Cmono\xff\n", FormatError, "colour space"),
        (b"YUV4MPEG2 W4 H2 C420mpeg3\n", FormatError, "unknown y4m colour space C420mpeg3"),
        (b"YUV4MPEG2 W4 H2 F25 Cmono\n", FormatError, "ratio"),
        (b"YUV4MPEG2 W4 H2 Iz Cmono\n", FormatError, "interlacing"),
        (b"YUV4MPEG2 W4 H2 Q7 Cmono\n", FormatError, "unknown y4m header parameter"),
        (b"YUV4MPEG2 W0 H2 Cmono\n", FormatError, "width 0"),
        (b"YUV4MPEG2 W99999999999 H2 Cmono\n", FormatError, "frame size parameter"),
        (b"YUV4MPEG2 W70000 H2 Cmono\n", FormatError, "width 70000"),
        (b"YUV4MPEG2 W60000 H60000 Cmono16\n", FormatError, "GiB"),  # refused before allocating
        (b"YUV4MPEG2 W5 H3 Cmono XTVL=bayer_rggb\n", FormatError, "even width"),
        (b"YUV4MPEG2 W4 H2 C444 XTVL=bayer_rggb\n", FormatError, "XTVL"),
        (b"YUV4MPEG2 W4 H2 Cmono XTVH=e30\n", FormatError, "stream header lacks"),
        (b"YUV4MPEG2 W4 H2 Cmono XTVH=%%%\n", FormatError, "not base64url"),
        (b"YUV4MPEG2 W4 H2 Cmono XTVH=W10\n", FormatError, "XTVH"),
        (GOOD[:-3], TruncatedError, "input ends inside frame 2 .5 of 8 bytes"),
        (GOOD + b"FRA", TruncatedError, "inside the FRAME line of frame 3"),
        (GOOD + b"\n", FormatError, "frame 3: expected a FRAME line"),
        (GOOD.replace(b"FRAME", b"FRAMX", 2).replace(b"FRAMX", b"FRAME", 1), FormatError, "frame 1: expected"),
        (GOOD[:50] + GOOD[56:], FormatError, "frame 1: expected a FRAME line"),  # a FRAME line missing
        (GOOD + b"FRAME XTVS=zero\n" + bytes(8), FormatError, "frame 3: bad FRAME parameter"),
        (GOOD + b"FRAME XTVT=e30x\n" + bytes(8), FormatError, "frame 3: corrupt XTVT"),
        (GOOD + b"FRAME garbage\n" + bytes(8), FormatError, "frame 3: unknown FRAME parameter"),
        (GOOD + b"FRAME XTVI=1", TruncatedError, "FRAME line of frame 3"),
    ],
)
def test_malformed_input(data, exc, pattern):
    with pytest.raises(exc, match=pattern) as info:
        read_bytes(data)
    assert str(info.value).startswith("mem.y4m: ")


def test_xtvh_must_match_the_y4m_header(tmp_path):
    header = StreamHeader(width=4, height=2)
    good = write_bytes(tmp_path, header, random_frames(header, 1), tvmeta=True)
    other = y4m.header_line(StreamHeader(width=4, height=4), tvmeta=True)
    bad = good.split(b"\n", 1)[0].split(b" XTVH=")[0] + b" " + other.split(b" ")[-1] + good.split(b"\n", 1)[1]
    with pytest.raises(FormatError, match="contradicts"):
        read_bytes(bad)


def test_oversized_header_line(monkeypatch):
    monkeypatch.setattr(y4m, "MAX_LINE", 1000)
    with pytest.raises(FormatError, match="longer than 1000 bytes"):
        read_bytes(b"YUV4MPEG2 W4 H2 Cmono X" + b"a" * 5000 + b"\n")
    with pytest.raises(FormatError, match="FRAME line of frame 0 is longer"):
        read_bytes(b"YUV4MPEG2 W4 H2 Cmono\nFRAME X" + b"a" * 5000)


def test_empty_stream_and_no_rate():
    header, frames = read_bytes(b"YUV4MPEG2 W4 H2 F0:0 Cmono\n")
    assert header.fps is None and frames == []
    _, frames = read_bytes(b"YUV4MPEG2 W4 H2 F0:0 Cmono\n" + b"FRAME\n" + bytes(8))
    assert (frames[0].meta.t_start, frames[0].meta.t_end) == (0.0, 1.0)


def test_limited_mono_sets_levels():
    header, _ = read_bytes(b"YUV4MPEG2 W4 H2 F25:1 Cmono16 XCOLORRANGE=LIMITED\n")
    assert (header.black_level, header.white_level) == (4096.0, 60160.0)


# -- fuzzing: truncation and corruption -------------------------------------
def _samples():
    """(bytes, reference frames, reference metas, header line length, frame spans)
    for a few small valid streams. Sample values are >= 0x80 so no payload
    byte is 'F' or a newline: a misframed read can never find a FRAME line
    inside pixel data."""
    out = []
    rng = np.random.default_rng(11)
    cases = [
        (StreamHeader(width=5, height=3, fps=25.0), False),
        (StreamHeader(width=4, height=2, dtype="uint16", layout="bayer_bggr", fps=1 / 3, metadata={"k": [1]}), True),
        (StreamHeader(width=3, height=2, channels=3, layout="rgb", fps=60.0), True),
        (StreamHeader(width=2, height=2, dtype="uint16", fps=None), False),
    ]
    for header, tvmeta in cases:
        n = 3
        raw = rng.integers(0x80, 0x100, (n, header.frame_nbytes), dtype=np.uint8)
        frames = raw.view(header.np_dtype.newbyteorder("<")).reshape(n, *header.shape).astype(header.np_dtype)
        metas = irregular_metas(n) if tvmeta else None
        buf = io.BytesIO()
        buf.write(y4m.header_line(header, tvmeta))
        spans = []
        ref_frames = []
        for i in range(n):
            start = buf.tell()
            meta = metas[i] if tvmeta else FrameMeta.regular(i, header.fps)
            buf.write(y4m.frame_line(meta) if tvmeta else y4m.FRAME_LINE)
            if header.layout == "rgb":  # the payload is YCbCr: write it raw, decode it once for reference
                payload = raw[i].tobytes()
            else:
                payload = frames[i].astype(header.np_dtype.newbyteorder("<")).tobytes()
            buf.write(payload)
            spans.append((start, buf.tell()))
        data = buf.getvalue()
        _, decoded = read_bytes(data)
        if header.layout == "rgb":
            ref_frames = [f.data for f in decoded]
        else:
            ref_frames = list(frames)
            assert all(np.array_equal(a, b.data) for a, b in zip(ref_frames, decoded, strict=True))
        ref_metas = [f.meta for f in decoded]
        if tvmeta:
            assert ref_metas == metas
        out.append((data, ref_frames, ref_metas, data.index(b"\n") + 1, spans, header))
    return out


SAMPLES = _samples()
FORMAT_ERRORS = (FormatError, TimestampError)  # TruncatedError is a FormatError


def _read_until_error(data: bytes):
    got, err = [], None
    try:
        r = reader_of(data)
        while (f := r.read()) is not None:
            got.append(f)
    except FORMAT_ERRORS as exc:
        err = exc
    return got, err


def _frame_count_by_hand(data: bytes) -> int | None:
    """Independent framing: the number of frames a y4m of these bytes holds
    (header line; then FRAME lines each followed by one frame of planes),
    None where it is not one."""
    head, sep, rest = data.partition(b"\n")
    if not sep:
        return None
    params = {t[:1]: t[1:] for t in head.split(b" ")[1:] if t}
    try:
        w, h = int(params[b"W"]), int(params[b"H"])
    except (KeyError, ValueError):
        return None
    c = params.get(b"C", b"420jpeg").decode("latin-1")  # 4:2:0 is the y4m default
    base = c[:4] if c.startswith("mono") else c[:3]
    suffix = c[len(base) :]
    deep = suffix.removeprefix("" if base == "mono" else "p") in ("9", "10", "12", "14", "16")
    chroma = {"mono": 0, "444": w * h, "422": -(-w // 2) * h, "420": -(-w // 2) * -(-h // 2), "411": -(-w // 4) * h}
    if base not in chroma or not (suffix == "" or deep or (base, suffix) in {("444", "alpha")} or
                                  (base == "420" and suffix in ("jpeg", "mpeg2", "paldv"))):
        return None
    planes = 3 if suffix == "alpha" else 2
    size = (w * h + planes * chroma[base]) * (2 if deep else 1)
    n = 0
    while rest:
        line, sep, rest = rest.partition(b"\n")
        if not sep or not line.startswith(b"FRAME") or len(rest) < size:
            return None
        rest = rest[size:]
        n += 1
    return n


@pytest.mark.parametrize("sample", range(len(SAMPLES)))
def test_every_truncation(sample):
    """Cut at every byte: the complete frames come out exactly, then a
    TruncatedError, or a clean end when the cut falls on a frame boundary."""
    data, ref_frames, ref_metas, hlen, spans, _ = SAMPLES[sample]
    ends = {end: k + 1 for k, (_, end) in enumerate(spans)}
    ends[hlen] = 0
    for cut in range(len(data)):
        got, err = _read_until_error(data[:cut])
        complete = sum(1 for _, end in spans if end <= cut)
        assert len(got) == complete, cut
        for f, ref, meta in zip(got, ref_frames, ref_metas, strict=False):
            assert np.array_equal(f.data, ref) and f.meta == meta
        if cut in ends:
            assert err is None, (cut, err)
        else:
            assert isinstance(err, TruncatedError if cut >= 10 else FormatError), (cut, err)  # < 10: bad magic
            assert str(err).startswith("mem.y4m: ")


EDIT = st.tuples(st.sampled_from(["flip", "insert", "delete"]), st.floats(0, 1, exclude_max=True), st.integers(0, 255))


@settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(sample=st.integers(0, len(SAMPLES) - 1), edits=st.lists(EDIT, min_size=1, max_size=3), cut=st.booleans())
def test_corruption_is_an_error_or_harmless(sample, edits, cut):
    data, ref_frames, ref_metas, hlen, spans, header = SAMPLES[sample]
    buf = bytearray(data)
    by_pos = {int(pos * len(data)): (op, v) for op, pos, v in edits}  # one edit per byte
    edits = [(op, pos, v) for pos, (op, v) in sorted(by_pos.items(), reverse=True)]
    for op, pos, v in edits:  # highest first: lower positions keep their meaning
        if op == "flip":
            buf[pos] ^= v or 1
        elif op == "insert":
            buf.insert(pos, v)
        else:
            del buf[pos]
    first = edits[-1][1]
    if cut:  # and maybe cut the end off too
        del buf[first + (len(buf) - first) // 2 :]
    got, err = _read_until_error(bytes(buf))

    if first >= hlen:  # header intact: every frame before the damage is exact
        for k, f in enumerate(got):
            if spans[k][1] <= first:
                assert np.array_equal(f.data, ref_frames[k]) and f.meta == ref_metas[k]
    if err is not None:
        assert str(err).startswith("mem.y4m: ")
        return
    # No error: the bytes are a valid y4m of exactly the frames we read.
    assert _frame_count_by_hand(bytes(buf)) == len(got)
    if first >= hlen:  # same framing: no frame may appear, or vanish unless the end was cut (y4m has no end marker)
        assert len(got) == len(ref_frames) or (cut and len(got) < len(ref_frames))
        for k, f in enumerate(got):  # y4m has no checksum: only damaged frames may differ
            assert f.data.shape == header.shape
            if not any(spans[k][0] <= pos < spans[k][1] for _, pos, _ in edits):
                assert np.array_equal(f.data, ref_frames[k]) and f.meta == ref_metas[k]
    # else a damaged header may have reframed the same bytes: a valid, different stream (checked above)
