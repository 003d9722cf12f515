"""The .npz format: the three-line numpy input, exact round trips read
back by numpy itself, streaming reads, and clean errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from tvtools.frames import Frame, FrameMeta, StreamHeader, UserError, open_reader, open_writer, read_all


def test_three_line_numpy_input(tmp_path):
    f = np.random.default_rng(1).integers(0, 255, (5, 4, 6), endpoint=True).astype(np.uint8)
    a = np.arange(5) / 500.0
    b = a + 1.9e-3
    np.savez(tmp_path / "in.npz", frames=f, t_start=a, t_end=b)
    h, got, ms = read_all(tmp_path / "in.npz")
    assert (h.width, h.height, h.channels, h.dtype, h.layout) == (6, 4, 1, "uint8", "mono")
    assert h.fps == pytest.approx(500.0)
    assert np.array_equal(got, f)
    assert [m.t_start for m in ms] == list(a) and [m.t_end for m in ms] == list(b)
    assert [m.index for m in ms] == list(range(5))


def test_frames_only_and_compressed(tmp_path):
    f = np.random.default_rng(2).normal(size=(3, 4, 5, 3))  # float64 is accepted as float32
    np.savez_compressed(tmp_path / "c.npz", frames=f)
    h, got, ms = read_all(tmp_path / "c.npz")
    assert h.dtype == "float32" and h.layout == "rgb"
    assert np.array_equal(got, f.astype(np.float32))
    assert [m.t_start for m in ms] == [0.0, 1.0, 2.0] and h.metadata["exposure_assumed"]


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "float32"])
@pytest.mark.parametrize("shape,layout", [((4, 6), "mono"), ((4, 6), "bayer_grbg"), ((4, 6, 3), "rgb")])
def test_round_trip_read_by_numpy(tmp_path, dtype, shape, layout):
    rng = np.random.default_rng(3)
    frames = (rng.random((3,) + shape) * 200).astype(dtype)
    ms = [FrameMeta(index=10 + i, t_start=i * 0.01, t_end=i * 0.01 + 0.002, gain=2.0, camera_id=3,
                    tags={"exposure": "short" if i % 2 == 0 else "long"}) for i in range(3)]
    h = StreamHeader.for_array(frames[0], layout=layout, fps=100.0, white_level=200.0, metadata={"k": [1, "a"]})
    p = tmp_path / "o.npz"
    with open_writer(p, h) as w:
        for fr, m in zip(frames, ms, strict=True):
            w.write(Frame(fr, m))
    z = np.load(p)  # numpy itself as the reference reader
    assert np.array_equal(z["frames"], frames) and z["frames"].dtype == dtype
    assert list(z["t_start"]) == [m.t_start for m in ms] and list(z["t_end"]) == [m.t_end for m in ms]
    assert list(z["index"]) == [10, 11, 12] and list(z["camera_id"]) == [3, 3, 3]
    assert [json.loads(t) for t in z["tags"]] == [m.tags for m in ms]
    assert StreamHeader.from_dict(json.loads(str(z["header"]))) == h
    h2, got, ms2 = read_all(p)
    assert h2 == h and np.array_equal(got, frames) and ms2 == ms


def test_stdin_and_stdout(tmp_path, tv):
    import subprocess

    f = np.arange(2 * 3 * 4, dtype=np.uint16).reshape(2, 3, 4)
    np.savez(tmp_path / "in.npz", frames=f)
    with open(tmp_path / "in.npz", "rb") as fin:
        r = subprocess.run([tv("tv-convert"), "--format", "npz"], stdin=fin, capture_output=True, check=True)
    (tmp_path / "out.npz").write_bytes(r.stdout)
    assert np.array_equal(np.load(tmp_path / "out.npz")["frames"], f)


def test_bad_archives(tmp_path):
    p = tmp_path / "x.npz"
    np.savez(p, nothing=np.zeros(3))
    with pytest.raises(UserError, match="no 'frames'"):
        read_all(p)
    np.savez(p, frames=np.zeros((2, 3, 4), np.int32))
    with pytest.raises(UserError, match="not supported"):
        read_all(p)
    np.savez(p, frames=np.zeros((2, 3, 4), np.uint8), t_start=np.zeros(3))
    with pytest.raises(UserError, match="shape"):
        read_all(p)
    np.savez(p, frames=np.zeros((2, 3, 4), np.uint8))
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(UserError):
        read_all(p)
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("frames.npy", b"\x93NUMPY garbage")
    with pytest.raises(UserError):
        read_all(p)


def test_streaming_reads_one_frame_at_a_time(tmp_path):
    f = np.random.default_rng(4).integers(0, 255, (50, 64, 64), endpoint=True).astype(np.uint8)
    np.savez(tmp_path / "s.npz", frames=f)
    with open_reader(tmp_path / "s.npz") as r:
        assert r.n_frames == 50
        buf = r.header.empty_frame()
        for i in range(50):
            assert np.array_equal(r.read(out=buf).data, f[i])
        assert r.read() is None
