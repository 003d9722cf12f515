"""Image sequences: bit-exact PNG/TIFF round trips, the sidecar, and
decoding checked against ffmpeg (an independent decoder)."""

from __future__ import annotations

import json
import subprocess
import warnings

import numpy as np
import pytest

from tvtools.frames import (
    Frame,
    FrameMeta,
    StreamHeader,
    StreamMismatchError,
    UserError,
    images,
    open_reader,
    open_writer,
    read_all,
)

GUITAR_FRAMES = "highspeed_video/mit_vidmag/guitar_frames_000-063"


def make_frames(dtype: str, layout: str, n: int = 3, h: int = 6, w: int = 8, seed: int = 0) -> np.ndarray:
    """Random frames that include the type's extremes."""
    rng = np.random.default_rng(seed)
    shape = (n, h, w, 3) if layout == "rgb" else (n, h, w)
    if dtype == "float32":
        a = rng.normal(0.5, 2.0, shape).astype(np.float32)
        a.flat[:3] = [0.0, -1e-30, 3.4e38]
        return a
    top = np.iinfo(dtype).max
    a = rng.integers(0, top + 1, shape, dtype=dtype)
    a.flat[0], a.flat[1] = 0, top
    return a


def make_metas(n: int) -> list[FrameMeta]:
    """Irregular exposure windows, gains and tags: only a sidecar keeps them."""
    metas = []
    for i in range(n):
        t0 = 0.1 * i + 0.003 * i * i
        metas.append(FrameMeta(index=10 + i, t_start=t0, t_end=t0 + 0.0017 * (i + 1), gain=1.0 + i, camera_id=0,
                               tags={"code": [1, 0, i], "exposure": "short" if i % 2 else "long"}))
    return metas


def write(dest, header, frames, metas=None, **options):
    metas = metas or [FrameMeta.regular(i, header.fps) for i in range(len(frames))]
    with open_writer(dest, header, **options) as w:
        for f, m in zip(frames, metas, strict=True):
            w.write(Frame(f, m))


def header_for(frames, layout, **kw):
    return StreamHeader(
        width=frames.shape[2], height=frames.shape[1], channels=3 if layout == "rgb" else 1,
        dtype=str(frames.dtype), layout=layout, **kw,
    )


@pytest.mark.parametrize("layout", ["mono", "rgb", "bayer_rggb"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
@pytest.mark.parametrize("ext", ["png", "tif"])
def test_round_trip_is_bit_exact_with_metadata(tmp_path, ext, dtype, layout):
    frames = make_frames(dtype, layout)
    metas = make_metas(len(frames))
    header = header_for(frames, layout, fps=600.0, black_level=64, white_level=4095 if dtype == "uint16" else 250,
                        metadata={"camera": "test", "history": [{"tool": "x", "params": {}}]})
    write(tmp_path / "seq" / f"f_%03d.{ext}", header, frames, metas)
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == [
        "f_.tvmeta.json", f"f_000.{ext}", f"f_001.{ext}", f"f_002.{ext}"]
    for source in (tmp_path / "seq", str(tmp_path / "seq" / f"f_%03d.{ext}")):
        h, got, got_metas = read_all(source)
        assert got.dtype == frames.dtype and np.array_equal(got, frames)
        assert h.to_dict() == header.to_dict()  # layout (Bayer), levels, rate, metadata
        assert got_metas == metas


def test_tiff_float32_round_trip(tmp_path):
    for layout in ("mono", "rgb"):
        frames = make_frames("float32", layout, seed=3)
        metas = make_metas(len(frames))
        header = header_for(frames, layout, fps=1000.0, white_level=2.5, metadata={"transfer": "linear"})
        dest = tmp_path / layout
        write(str(dest) + "/", header, frames, metas)  # a folder: float32 defaults to TIFF
        assert (dest / "frame_000000.tif").exists() and (dest / "frame_.tvmeta.json").exists()
        h, got, got_metas = read_all(dest)
        assert got.dtype == np.float32
        assert np.array_equal(got.view(np.uint32), frames.view(np.uint32))  # every bit, -0 and subnormals too
        assert h.to_dict() == header.to_dict() and got_metas == metas


@pytest.mark.parametrize("layout", ["mono", "rgb", "bayer_rggb"])
@pytest.mark.parametrize("dtype", ["uint8", "uint16"])
@pytest.mark.parametrize("ext", ["png", "tif"])
def test_written_files_decode_with_ffmpeg(tmp_path, ffmpeg_exe, ext, dtype, layout):
    frames = make_frames(dtype, layout, n=2, h=6, w=10, seed=1)
    write(tmp_path / f"x_%02d.{ext}", header_for(frames, layout, fps=25.0), frames)
    pix_fmt = {("uint8", 1): "gray", ("uint8", 3): "rgb24", ("uint16", 1): "gray16be", ("uint16", 3): "rgb48be"}[
        (dtype, 3 if layout == "rgb" else 1)]
    for i, f in enumerate(frames):
        raw = subprocess.run(
            [ffmpeg_exe, "-v", "error", "-i", str(tmp_path / f"x_{i:02d}.{ext}"), "-f", "rawvideo", "-pix_fmt", pix_fmt,
             "-"], capture_output=True, check=True).stdout
        ref = np.frombuffer(raw, np.dtype(dtype).newbyteorder(">")).reshape(f.shape)
        assert np.array_equal(ref, f)


def test_real_png_frames_folder_and_pattern(shared_data, ffmpeg_exe):
    folder = shared_data(GUITAR_FRAMES)
    raw = subprocess.run(
        [ffmpeg_exe, "-v", "error", "-start_number", "0", "-i", str(folder / "frame_%03d.png"), "-f", "rawvideo",
         "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    ref = np.frombuffer(raw, np.uint8).reshape(64, 192, 432, 3)
    for source in (folder, str(folder / "frame_%03d.png")):
        with open_reader(source) as r:
            assert r.format_name == "images" and r.n_frames == 64
            h = r.header
            assert (h.width, h.height, h.channels, h.dtype, h.layout) == (432, 192, 3, "uint8", "rgb")
            assert h.fps is None and h.metadata["timing"] == "index"
            frames = list(r)
        assert len(frames) == 64
        assert np.array_equal(np.stack([f.data for f in frames]), ref)
        assert [f.meta.t_start for f in frames] == list(range(64))  # no rate: t = index (s)
        assert all(f.meta.t_end == f.meta.t_start + 1 for f in frames)


def test_no_sidecar_timing_and_fps_option(tmp_path):
    frames = make_frames("uint16", "mono", n=4)
    write(tmp_path / "a_%d.png", header_for(frames, "mono", fps=50.0), frames, sidecar=False)
    assert not list(tmp_path.glob("*.json"))
    h, got, metas = read_all(str(tmp_path / "a_%d.png"))
    assert np.array_equal(got, frames)
    assert h.fps is None and "transfer" not in h.metadata and h.metadata["exposure_assumed"] is True
    assert [(m.index, m.t_start, m.t_end) for m in metas] == [(i, i, i + 1) for i in range(4)]
    h, _, metas = read_all(str(tmp_path / "a_%d.png"), fps=100.0, exposure=0.002)
    assert h.fps == 100.0 and h.metadata["timing"] == "regular" and h.metadata["exposure_assumed"] is False
    assert np.allclose([m.t_start for m in metas], np.arange(4) / 100)
    assert np.allclose([m.exposure for m in metas], 0.002)


def test_fps_option_retimes_a_sidecar_sequence(tmp_path):
    frames = make_frames("uint8", "rgb")
    write(tmp_path / "s_%03d.png", header_for(frames, "rgb", fps=25.0, black_level=16), frames, make_metas(3))
    h, _, metas = read_all(tmp_path, fps=600.0)
    assert h.fps == 600.0 and h.black_level == 16  # the rest of the sidecar header still holds
    assert np.allclose([m.t_start for m in metas], np.arange(3) / 600)


def test_sidecar_schema(tmp_path):
    frames = make_frames("uint8", "mono", n=2)
    header = header_for(frames, "bayer_rggb", fps=30.0)
    write(tmp_path / "img%04d_left.png", header, frames, make_metas(2), start_number=5)
    doc = json.loads((tmp_path / "img_left.tvmeta.json").read_text())
    assert doc["format"] == "tvtools-images" and doc["version"] == 1
    assert doc["pattern"] == "img%04d_left.png" and doc["header"] == header.to_dict()
    assert [r["file"] for r in doc["frames"]] == ["img0005_left.png", "img0006_left.png"]
    assert doc["frames"][1] == {"file": "img0006_left.png", **make_metas(2)[1].to_dict()}
    assert doc["frame_count"] == 2 and doc["complete"] is True


def test_abort_keeps_images_and_marks_sidecar_incomplete(tmp_path):
    frames = make_frames("uint8", "mono", n=3)
    w = open_writer(tmp_path / "f_%02d.png", header_for(frames, "mono", fps=10.0))
    w.write(Frame(frames[0], FrameMeta.regular(0, 10.0)))
    w.abort()
    doc = json.loads((tmp_path / "f_.tvmeta.json").read_text())
    assert doc["complete"] is False and doc["frame_count"] == 1
    _, got, _ = read_all(tmp_path)
    assert np.array_equal(got, frames[:1])


def test_size_and_type_mismatch_names_the_file(tmp_path):
    from PIL import Image

    Image.fromarray(np.zeros((4, 6), np.uint8)).save(tmp_path / "m_0.png")
    Image.fromarray(np.zeros((4, 6), np.uint8)).save(tmp_path / "m_1.png")
    Image.fromarray(np.zeros((4, 8), np.uint8)).save(tmp_path / "m_2.png")
    with pytest.raises(StreamMismatchError, match="m_2.png: 8x4 mono uint8"):
        read_all(tmp_path)
    Image.fromarray(np.zeros((4, 6), np.uint16)).save(tmp_path / "m_2.png")
    with pytest.raises(StreamMismatchError, match="m_2.png: 6x4 mono uint16"):
        read_all(str(tmp_path / "m_%d.png"))


def test_files_from_other_encoders(tmp_path, ffmpeg_exe):
    """16-bit colour PNG/PPM (which Pillow truncates) and LZW/PackBits TIFF
    (which tifffile needs imagecodecs for), written by ffmpeg, read exactly."""
    rng = np.random.default_rng(7)
    rgb16 = rng.integers(0, 65536, (5, 7, 3), dtype=np.uint16)
    gray16 = rng.integers(0, 65536, (5, 7), dtype=np.uint16)
    rgb8 = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    cases = [
        ("a.png", rgb16, "rgb48le", []),
        ("b.ppm", rgb16, "rgb48le", []),
        ("c.pgm", gray16, "gray16le", []),
        ("d.tif", rgb16, "rgb48le", ["-compression_algo", "lzw"]),
        ("e.tif", gray16, "gray16le", ["-compression_algo", "packbits"]),
        ("f.tif", rgb8, "rgb24", ["-compression_algo", "lzw"]),
        ("g.bmp", rgb8, "rgb24", []),
    ]
    for name, a, pix_fmt, extra in cases:
        subprocess.run(
            [ffmpeg_exe, "-v", "error", "-y", "-f", "rawvideo", "-pix_fmt", pix_fmt, "-s", "7x5", "-i", "-", *extra,
             "-update", "1", str(tmp_path / name)], input=a.tobytes(), check=True)
        got, notes = images.read_image(str(tmp_path / name))
        assert got.dtype == a.dtype and np.array_equal(got, a), name
        h, seq, _ = read_all(tmp_path / name)  # one file is a one-frame sequence
        assert np.array_equal(seq[0], a) and h.dtype == str(a.dtype)


def test_alpha_dropped_and_palette_expanded(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(2)
    rgba = rng.integers(0, 256, (4, 5, 4), dtype=np.uint8)
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    with pytest.warns(UserWarning, match="alpha channel dropped"):
        h, got, _ = read_all(tmp_path / "rgba.png")
    assert np.array_equal(got[0], rgba[..., :3]) and h.metadata["alpha_note"]
    idx = rng.integers(0, 4, (4, 5), dtype=np.uint8)
    palette = np.array([[0, 0, 0], [255, 0, 0], [10, 200, 30], [1, 2, 3]], np.uint8)
    im = Image.fromarray(idx, mode="P")
    im.putpalette(palette.ravel().tolist())
    im.save(tmp_path / "pal.png")
    with pytest.warns(UserWarning, match="palette"):
        _, got, _ = read_all(tmp_path / "pal.png")
    assert np.array_equal(got[0], palette[idx])


def test_single_image_file(tmp_path):
    frames = make_frames("uint16", "rgb", n=2)
    header = header_for(frames, "rgb", fps=24.0)
    w = open_writer(tmp_path / "still.png", header)
    w.write(Frame(frames[0], FrameMeta(index=0, t_start=1.5, t_end=1.6)))
    with pytest.raises(UserError, match="one image file holds one frame"):
        w.write(Frame(frames[1], FrameMeta(index=1, t_start=2.0, t_end=2.1)))
    w.close()
    h, got, metas = read_all(tmp_path / "still.png")
    assert np.array_equal(got, frames[:1]) and h.fps == 24.0 and metas[0].t_start == 1.5


def test_jpeg_and_explicit_format(tmp_path):
    y, x = np.mgrid[0:32, 0:48]
    frame = np.stack([x * 5, y * 7, x + y], -1).astype(np.uint8)
    write(tmp_path / "j_%d.jpg", StreamHeader.for_array(frame), frame[None])
    _, got, _ = read_all(str(tmp_path / "j_%d.jpg"))
    mse = np.mean((got[0].astype(float) - frame) ** 2)
    assert 10 * np.log10(255**2 / mse) > 35
    # a folder with an explicit image type (the registry's format picks the plugin)
    w = images.Writer(str(tmp_path / "t") + "/", StreamHeader.for_array(frame), format="tiff")
    w.write(Frame(frame, FrameMeta.regular(0, None)))
    w.close()
    assert (tmp_path / "t" / "frame_000000.tif").exists()


def test_refusals(tmp_path):
    f32 = StreamHeader(width=4, height=4, dtype="float32")
    u16 = StreamHeader(width=4, height=4, dtype="uint16")
    with pytest.raises(UserError, match="PNG holds integers"):
        open_writer(tmp_path / "a_%d.png", f32)
    with pytest.raises(UserError, match="JPEG holds 8 bits"):
        open_writer(tmp_path / "a_%d.jpg", u16)
    with pytest.raises(UserError, match="stdout"):
        open_writer("-", u16, format="images")
    with pytest.raises(UserError, match="exactly one number field"):
        open_writer(tmp_path / "a_%d_%d.png", u16)
    with pytest.raises(UserError, match="PGM holds mono"):
        open_writer(tmp_path / "a_%d.pgm", StreamHeader(width=4, height=4, channels=3, layout="rgb"))


def test_stale_sidecar_is_ignored(tmp_path):
    frames = make_frames("uint8", "mono", n=2)
    write(tmp_path / "f_%d.png", header_for(frames, "mono", fps=30.0), frames)
    from PIL import Image

    Image.fromarray(np.zeros((6, 8), np.uint16)).save(tmp_path / "f_0.png")  # replaced by a 16-bit file
    Image.fromarray(np.zeros((6, 8), np.uint16)).save(tmp_path / "f_1.png")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        h, _, _ = read_all(tmp_path)
    assert h.dtype == "uint16" and h.fps is None
    assert any("sidecar ignored" in str(w.message) for w in caught)


def test_read_into_caller_buffer(tmp_path):
    frames = make_frames("uint16", "rgb")
    write(tmp_path / "b_%d.tif", header_for(frames, "rgb", fps=10.0), frames)
    with open_reader(tmp_path) as r:
        buf = r.header.empty_frame()
        for k in range(3):
            f = r.read(out=buf)
            assert f.data is buf and np.array_equal(buf, frames[k])
        assert r.read() is None


def test_single_image_to_a_named_pipe_is_written_in_place(tmp_path, fifo_reader):
    """A FIFO (or /dev/null) as the image file: the PNG goes into it and it stays a FIFO."""
    import io
    import os
    import stat

    import imageio.v3 as iio

    frames = make_frames("uint8", "rgb", n=1)
    fifo = tmp_path / "still.png"
    os.mkfifo(fifo)
    th, got = fifo_reader(fifo)
    write(fifo, header_for(frames, "rgb", fps=24.0), frames)
    th.join(30)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    np.testing.assert_array_equal(iio.imread(io.BytesIO(bytes(got)), extension=".png"), frames[0])
