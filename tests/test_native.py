"""The native .tvf stream: exact round trips, an independent byte-level
reader written from docs/FORMAT.md, and fuzzed truncation/corruption."""

from __future__ import annotations

import io
import json
import os
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tvtools.frames import (
    Frame,
    FrameMeta,
    StreamHeader,
    UserError,
    open_reader,
    open_writer,
    read_all,
)
from tvtools.frames.errors import FormatError, TimestampError, TruncatedError
from tvtools.frames.native import Reader
from tvtools.frames.registry import Input
from tvtools.frames.streams import ByteSource

LAYOUTS = {1: ["mono", "bayer_rggb", "bayer_bggr", "bayer_grbg", "bayer_gbrg"], 3: ["rgb"]}


def make_frames(dtype, channels, n=4, h=6, w=8, seed=0):
    rng = np.random.default_rng(seed)
    shape = (n, h, w) if channels == 1 else (n, h, w, channels)
    if dtype == "float32":
        return rng.normal(size=shape).astype(np.float32)
    top = np.iinfo(dtype).max
    return rng.integers(0, top, size=shape, endpoint=True).astype(dtype)


def metas(n):
    return [
        FrameMeta(index=i, t_start=i / 3.0, t_end=i / 3.0 + 1e-3 * (i + 1), gain=1.5 + i, camera_id=i % 2,
                  tags={"code": "0101"[: i + 1], "t_center": i / 7.0, "list": [1, 2.5, "x"]})
        for i in range(n)
    ]


def write_stream(path, header, frames, ms):
    with open_writer(path, header) as w:
        for f, m in zip(frames, ms, strict=True):
            w.write(Frame(f, m))


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
@pytest.mark.parametrize("channels,layout", [(c, lay) for c, ls in LAYOUTS.items() for lay in ls])
def test_round_trip_exact(tmp_path, dtype, channels, layout):
    frames = make_frames(dtype, channels)
    ms = [m.copy(camera_id=0) for m in metas(len(frames))]
    h = StreamHeader.for_array(frames[0], layout=layout, fps=3.0, black_level=12.0,
                               metadata={"history": [{"tool": "test", "params": {"a": 1}}], "note": "é"})
    p = tmp_path / "x.tvf"
    write_stream(p, h, frames, ms)
    h2, got, ms2 = read_all(p)
    assert h2 == h
    assert got.dtype == frames.dtype and np.array_equal(got, frames)
    assert ms2 == ms


def independent_read(data: bytes):
    """A reader written from docs/FORMAT.md alone, with struct and json."""
    assert data[:8] == b"\x89TVF\r\n\x1a\n"
    major, minor, hlen = struct.unpack_from("<HHI", data, 8)
    pos = 16
    header = json.loads(data[pos:pos + hlen])
    pos += hlen
    dt = np.dtype(header["dtype"]).newbyteorder("<")
    shape = (header["height"], header["width"]) + ((header["channels"],) if header["channels"] > 1 else ())
    frames, ms = [], []
    while True:
        tag = data[pos:pos + 4]
        if tag == b"TEND":
            (count,) = struct.unpack_from("<Q", data, pos + 8)
            assert count == len(frames) and pos + 16 == len(data)
            return header, frames, ms
        assert tag == b"FRAM"
        tlen, plen, index, t0, t1, gain, cam, flags = struct.unpack_from("<IQqdddiI", data, pos + 4)
        pos += 56
        tags = json.loads(data[pos:pos + tlen]) if tlen else {}
        pos += tlen
        frames.append(np.frombuffer(data, dt, count=int(np.prod(shape)), offset=pos).reshape(shape))
        pos += plen
        ms.append(dict(index=index, t_start=t0, t_end=t1, gain=gain, camera_id=cam, tags=tags))


def test_bytes_match_documented_layout(tmp_path):
    frames = make_frames("uint16", 3, n=3)
    ms = metas(3)
    h = StreamHeader.for_array(frames[0], fps=3.0)
    p = tmp_path / "x.tvf"
    write_stream(p, h, frames, ms)
    header, got, ms2 = independent_read(p.read_bytes())
    assert header["width"] == 8 and header["height"] == 6 and header["layout"] == "rgb"
    assert all(np.array_equal(a, b) for a, b in zip(got, frames, strict=True))
    assert [m.to_dict() for m in ms] == ms2


def _reader(data: bytes, **kw):
    src = ByteSource(io.BytesIO(data), "test", owns=True)
    return Reader(Input(name="test", stream=src), **kw)


def _valid_stream(n=3):
    frames = make_frames("uint8", 1, n=n, h=4, w=4)
    buf = io.BytesIO()
    h = StreamHeader.for_array(frames[0], fps=10.0)
    from tvtools.frames.native import _END, _REC, _json_dumps, encode_header

    buf.write(encode_header(h))
    for i, f in enumerate(frames):
        tags = _json_dumps({"k": i})
        buf.write(_REC.pack(b"FRAM", len(tags), f.nbytes, i, i / 10, i / 10 + 0.05, 1.0, 0, 0) + tags + f.tobytes())
    buf.write(_END.pack(b"TEND", 0, n))
    return buf.getvalue(), frames


def _read_all_or_error(data):
    try:
        r = _reader(data)
        got = [f.data.copy() for f in r]
        return got, None
    except UserError as exc:
        return None, exc


def test_truncation_at_every_byte_is_reported():
    data, frames = _valid_stream()
    got, err = _read_all_or_error(data)
    assert err is None and len(got) == len(frames)
    for cut in range(len(data)):
        got, err = _read_all_or_error(data[:cut])
        assert isinstance(err, FormatError), f"cut at {cut} gave no error"


@settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_corruption_gives_clean_error_or_exact_frames(data):
    raw, frames = _valid_stream()
    b = bytearray(raw)
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(st.sampled_from(["flip", "insert", "delete", "truncate"]))
        pos = data.draw(st.integers(0, max(len(b) - 1, 0)))
        if kind == "flip" and b:
            b[pos] ^= data.draw(st.integers(1, 255))
        elif kind == "insert":
            b[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
        elif kind == "delete" and b:
            del b[pos:pos + data.draw(st.integers(1, 8))]
        elif kind == "truncate":
            del b[pos:]
    try:
        r = _reader(bytes(b))
        got = [f for f in r]
    except UserError:
        return  # the clean error
    # No error: then the stream must be exactly a valid one. Corruption of
    # payload bytes or metadata values cannot be detected (no checksum), but
    # the frame count and sizes must be right.
    assert len(got) == len(frames)
    assert all(f.data.shape == frames[0].shape for f in got)


def test_absurd_header_refused_before_allocation():
    from tvtools.frames.native import _PRE, MAGIC

    body = json.dumps({"width": 100000, "height": 100000, "dtype": "uint8"}).encode()
    with pytest.raises(FormatError, match="outside|GiB"):
        _reader(_PRE.pack(MAGIC, 1, 0, len(body)) + body)
    body = json.dumps({"width": 60000, "height": 60000, "channels": 3, "layout": "rgb", "dtype": "float32"}).encode()
    with pytest.raises(FormatError, match="GiB"):
        _reader(_PRE.pack(MAGIC, 1, 0, len(body)) + body)
    with pytest.raises(FormatError, match="header length"):
        _reader(_PRE.pack(MAGIC, 1, 0, 1 << 30))


def test_nan_policy_and_timestamps(tmp_path):
    frames = make_frames("float32", 1, n=3)
    frames[1, 2, 3] = np.nan
    frames[1, 0, 0] = np.inf
    h = StreamHeader.for_array(frames[0])
    p = tmp_path / "n.tvf"
    write_stream(p, h, frames, [FrameMeta.regular(i, 10.0) for i in range(3)])
    with pytest.raises(UserError, match="frame 1 holds 2 NaN/Inf"):
        read_all(p)
    _, got, _ = read_all(p, nonfinite="keep")
    assert np.isnan(got[1, 2, 3]) and np.isinf(got[1, 0, 0])
    _, got, _ = read_all(p, nonfinite="zero")
    assert got[1, 2, 3] == 0 and got[1, 0, 0] == 0 and np.isfinite(got).all()

    ms = [FrameMeta.regular(i, 10.0) for i in range(3)]
    ms[2] = ms[2].copy(t_start=ms[0].t_start)
    write_stream(p, h, np.nan_to_num(frames), ms)
    with pytest.raises(TimestampError, match="frame 2"):
        read_all(p)
    ms = [FrameMeta.regular(i, 10.0) for i in range(3)]
    ms[1] = ms[1].copy(t_end=ms[1].t_start - 1e-3)
    write_stream(p, h, np.nan_to_num(frames), ms)
    with pytest.raises(TimestampError, match="end before start"):
        read_all(p)
    # several cameras share time windows: increasing per camera id is enough
    ms = [FrameMeta(index=i, t_start=0.1 * (i // 2), t_end=0.1 * (i // 2) + 0.05, camera_id=i % 2) for i in range(4)]
    write_stream(p, h, np.nan_to_num(make_frames("float32", 1, n=4)), ms)
    assert len(read_all(p)[1]) == 4


def test_preallocated_buffer_and_mismatch(tmp_path):
    frames = make_frames("uint16", 1, n=3)
    h = StreamHeader.for_array(frames[0], fps=3.0)
    p = tmp_path / "b.tvf"
    write_stream(p, h, frames, [FrameMeta.regular(i, 3.0) for i in range(3)])
    buf = h.empty_frame()
    with open_reader(p) as r:
        for i in range(3):
            f = r.read(out=buf)
            assert f.data is buf and np.array_equal(buf, frames[i])
        assert r.read(out=buf) is None
    with open_writer(tmp_path / "c.tvf", h) as w, pytest.raises(UserError, match="does not match"):
        w.write(Frame(frames[0].astype(np.uint8), FrameMeta()))


def test_abort_leaves_frames_and_reports_truncation(tmp_path):
    frames = make_frames("uint8", 1, n=3)
    h = StreamHeader.for_array(frames[0], fps=3.0)
    p = tmp_path / "a.tvf"
    w = open_writer(p, h)
    for i in range(2):
        w.write(Frame(frames[i], FrameMeta.regular(i, 3.0)))
    w.abort()
    got = []
    with pytest.raises(TruncatedError, match="after 2 frames without its end record"):
        with open_reader(p) as r:
            for f in r:
                got.append(f.data.copy())
    assert len(got) == 2 and np.array_equal(got[1], frames[1])


# -- pipes: the reader's one system call a frame, the writer's one writev a record ----------------------------

def _pipe_reader(rfd: int, stage: bool = False):
    """A native reader of pipe ``rfd``; ``stage``: through a private pipe (``_PipeStage``), as stdin is read."""
    src = ByteSource(io.FileIO(rfd, "rb", closefd=True), "pipe", owns=True, pipe_stage=stage)
    assert (src._stage is not None) == stage, "splice is not available here"
    return Reader(Input(name="pipe", stream=src))


def _feed(wfd: int, chunks, pause: float = 0.0):
    """Write ``chunks`` into the pipe from a thread (pausing between them), then close it."""
    import threading
    import time

    def run():
        try:
            for c in chunks:
                view = memoryview(c)
                while view:
                    view = view[os.write(wfd, view):]
                if pause:
                    time.sleep(pause)
        except BrokenPipeError:
            pass
        finally:
            os.close(wfd)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _frame_ends(raw: bytes) -> list[int]:
    """The byte offset where each frame's samples end, by the documented layout."""
    (hlen,) = struct.unpack_from("<I", raw, 12)
    pos, ends = 16 + hlen, []
    while raw[pos:pos + 4] == b"FRAM":
        tlen, plen = struct.unpack_from("<IQ", raw, pos + 4)
        pos += 56 + tlen + plen
        ends.append(pos)
    return ends


def _untagged_stream(n=4, h=5, w=7):
    """A valid stream with no frame tags (a record's samples follow its 56 bytes at once), built record by
    record from the documented layout."""
    frames = make_frames("uint16", 1, n=n, h=h, w=w, seed=3)
    buf = io.BytesIO()
    hd = StreamHeader.for_array(frames[0], fps=10.0)
    from tvtools.frames.native import _END, _REC, encode_header

    buf.write(encode_header(hd))
    for i, f in enumerate(frames):
        buf.write(_REC.pack(b"FRAM", 0, f.nbytes, i, i / 10, i / 10 + 0.05, 1.0, 0, 0) + f.tobytes())
    buf.write(_END.pack(b"TEND", 0, n))
    return buf.getvalue()


@pytest.mark.parametrize("stage", [False, True], ids=["direct", "staged"])
@settings(max_examples=60, deadline=5000, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_a_pipe_cut_anywhere_into_any_pieces_gives_the_frames_or_a_clean_error(stage, data):
    """Through a real pipe, the reader's read-ahead (each frame's samples and the next record's header in one
    readv) must give exactly the frames of the documented layout, however the writer's bytes are split, and
    for a stream cut short every whole frame before the cut, then a clean error; read directly or through
    the private pipe stdin is read through (splice, then readv)."""
    raw = data.draw(st.sampled_from([_untagged_stream(), _valid_stream()[0]]))
    cut = data.draw(st.one_of(st.just(len(raw)), st.integers(0, len(raw))))
    body = raw[:cut]
    sizes = data.draw(st.lists(st.integers(1, 97), max_size=40))
    chunks, pos = [], 0
    for s in sizes:
        if pos >= len(body):
            break
        chunks.append(body[pos:pos + s])
        pos += s
    if pos < len(body):
        chunks.append(body[pos:])
    _, want, want_meta = independent_read(raw)
    r, w = os.pipe()
    feeder = _feed(w, chunks, pause=data.draw(st.sampled_from([0.0, 0.001])))  # with pauses reads come short
    got, err = [], None
    try:
        reader = _pipe_reader(r, stage)
        for f in reader:
            got.append((f.data.copy(), f.meta))
    except UserError as exc:
        err = exc
    finally:
        feeder.join(5)
    if cut == len(raw):
        assert err is None
    else:
        assert isinstance(err, FormatError), f"cut at {cut} of {len(raw)}: no error"
    # every frame whose samples are all in is delivered (then the error), and no other
    assert len(got) == sum(e <= cut for e in _frame_ends(raw)), (cut, len(got))
    for (a, m), b, mb in zip(got, want, want_meta, strict=False):
        assert np.array_equal(a, b) and m.to_dict() == {**mb}


@pytest.mark.parametrize("stage", [False, True], ids=["direct", "staged"])
def test_a_live_pipe_gives_each_frame_without_waiting_for_the_next(stage):
    """The read-ahead must not hold a frame back until the next record starts: a camera pipe that has sent
    one frame and then nothing gets that frame read at once (also through the private pipe, whose splice
    takes what the pipe holds and must not wait to fill our pipe)."""
    import threading

    raw = _untagged_stream(n=2)
    _, want, _ = independent_read(raw)
    hdr_end = len(raw) - 2 * (56 + want[0].nbytes) - 16
    first = hdr_end + 56 + want[0].nbytes
    r, w = os.pipe()
    os.write(w, raw[:first])  # the header and one frame; the writer then stays silent, the pipe open
    out = {}

    def read_two():
        reader = _pipe_reader(r, stage)
        out["a"] = reader.read().data.copy()
        out["b"] = reader.read().data.copy()
        out["end"] = reader.read()

    t = threading.Thread(target=read_two, daemon=True)
    t.start()
    deadline = 5.0
    import time

    t0 = time.monotonic()
    while "a" not in out and time.monotonic() - t0 < deadline:
        time.sleep(0.01)
    assert "a" in out and np.array_equal(out["a"], want[0]), "the first frame waited for the next record"
    assert "b" not in out
    os.write(w, raw[first:])
    os.close(w)
    t.join(5)
    assert np.array_equal(out["b"], want[1]) and out["end"] is None


def test_a_staged_non_blocking_pipe_waits_for_data_instead_of_ending():
    """A parent may hand us a non-blocking stdin: the stage's splice then refuses (EAGAIN) while the pipe is
    empty, which must mean wait, not end of stream. A writer that pauses between small pieces of a stream
    must still give every frame, byte for byte."""
    raw = _untagged_stream(n=5)
    _, want, _ = independent_read(raw)
    r, w = os.pipe()
    os.set_blocking(r, False)
    feeder = _feed(w, [raw[i:i + 37] for i in range(0, len(raw), 37)], pause=0.002)
    try:
        got = [f.data.copy() for f in _pipe_reader(r, stage=True)]
    finally:
        feeder.join(10)
    assert len(got) == len(want) and all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))


STDIN_STAGE = """
import sys
from tvtools.frames import open_reader
with open_reader("-") as r:
    n = sum(int(f.data.sum()) for f in r)
    print(n, r._src._stage is not None)
"""


@pytest.mark.parametrize("env, staged", [({}, True), ({"TVTOOLS_PIPE_STAGE": "0"}, False)])
def test_stdin_from_a_pipe_is_staged_unless_turned_off(tmp_path, env, staged):
    """``open_reader("-")`` on a pipe reads it through the private pipe (format detection's peek included),
    and ``TVTOOLS_PIPE_STAGE=0`` reads it directly; either way every sample arrives (their sum, against
    numpy's). From a file on stdin there is no stage."""
    import subprocess
    import sys

    raw = _untagged_stream(n=6, h=300, w=400)  # 1.4 MB: more than one pipe-full
    _, want, _ = independent_read(raw)
    total = sum(int(f.sum()) for f in want)
    e = {**os.environ, **env}
    p = subprocess.run([sys.executable, "-c", STDIN_STAGE], input=raw, capture_output=True, env=e, check=True)
    assert p.stdout.decode().split() == [str(total), str(staged)]
    f = tmp_path / "s.tvf"
    f.write_bytes(raw)
    with open(f, "rb") as fh:
        p = subprocess.run([sys.executable, "-c", STDIN_STAGE], stdin=fh, capture_output=True, env=e, check=True)
    assert p.stdout.decode().split() == [str(total), "False"]


WRITE_BIG = """
import numpy as np
from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer
frames = np.random.default_rng(5).integers(0, 65535, size=(3, 600, 500), endpoint=True).astype(np.uint16)
with open_writer("-", StreamHeader.for_array(frames[0], fps=5.0)) as w:
    for i, f in enumerate(frames):
        w.write(Frame(f, FrameMeta(index=i, t_start=i / 5, t_end=i / 5 + 0.1, tags={"n": "x" * (i * 1000 + 3)})))
"""


def test_records_larger_than_the_pipe_go_through_writev_whole():
    """Into a non-blocking pipe (a parent's choice the writer inherits on stdout) writev stops short, mid
    header or mid samples, or refuses (EAGAIN) while the pipe is full: the writer must go on from where it
    stopped, for every record (1.8 MB through a 1 MiB pipe read slowly, read back by the documented layout)."""
    import subprocess
    import sys
    import time

    r, w = os.pipe()
    os.set_blocking(w, False)
    p = subprocess.Popen([sys.executable, "-c", WRITE_BIG], stdout=w)
    os.close(w)
    got = bytearray()
    t0 = time.monotonic()
    try:
        while chunk := os.read(r, 4093):  # small, odd, slow reads: the writer's pipe fills and drains
            got.extend(chunk)
            if len(got) % 7 == 0:
                time.sleep(0.001)
            assert len(got) < 4 << 20 and time.monotonic() - t0 < 60, "the writer repeats itself"
    finally:
        os.close(r)
        if p.poll() is None:
            p.kill()
    assert p.wait(30) == 0
    frames = np.random.default_rng(5).integers(0, 65535, size=(3, 600, 500), endpoint=True).astype(np.uint16)
    _, back, back_meta = independent_read(bytes(got))
    assert all(np.array_equal(a, b) for a, b in zip(back, frames, strict=True))
    assert [m["tags"]["n"] for m in back_meta] == ["x" * (i * 1000 + 3) for i in range(3)]
