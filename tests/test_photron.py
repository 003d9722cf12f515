"""Photron .cih/.cihx + .mraw input against the real SA-Z recording (numbers
from ../shared/data/highspeed_video/SOURCE.md) and synthetic recordings
packed here bit by bit, independently of tvtools.frames.photron."""

from __future__ import annotations

import numpy as np
import pytest

from tvtools.frames import FormatError, TruncatedError, UserError, open_reader, read_all

REC = "highspeed_video/photron_mraw/data_showcase"


def pack12_reference(values) -> bytes:
    """12-bit samples, most significant bit first, as one bit string."""
    bits = "".join(format(int(v), "012b") for v in np.ravel(values))
    assert len(bits) % 8 == 0
    return bytes(int(bits[k : k + 8], 2) for k in range(0, len(bits), 8))


def pack16_reference(values) -> bytes:
    return b"".join(int(v).to_bytes(2, "little") for v in np.ravel(values))


def write_cih(path, **fields):
    d = {
        "Record Rate(fps)": 1000, "Shutter Speed(s)": "1/2000", "Total Frame": 3, "Start Frame": 0, "Save Step": 1,
        "Image Width": 10, "Image Height": 6, "Color Type": "Mono", "Color Bit": 8, "File Format": "MRaw",
        "EffectiveBit Depth": 8, "EffectiveBit Side": "Lower",
    }
    d.update(fields)
    text = "#Camera Information Header\n" + "".join(f"{k} : {v}\n" for k, v in d.items()) + "\nEND\n"
    path.write_text(text)
    return path


CIHX = """<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>
<cih>
<fileInfo><date>2024/01/02</date><time>03:04:05</time></fileInfo>
<deviceInfo><deviceName>FASTCAM Test</deviceName></deviceInfo>
<recordInfo><recordRate>{rate}</recordRate><shutterSpeed>{shutter}</shutterSpeed></recordInfo>
<frameInfo><totalFrame>{n}</totalFrame><recordedFrame>1000</recordedFrame><startFrame>{start}</startFrame>
<skipFrame>{step}</skipFrame></frameInfo>
<imageDataInfo><resolution><width>{w}</width><height>{h}</height></resolution>
<colorInfo><type>{ctype}</type><bit>{bit}</bit></colorInfo>
<effectiveBit><depth>{depth}</depth><side>{side}</side></effectiveBit></imageDataInfo>
<imageFileInfo><fileFormat>MRaw</fileFormat></imageFileInfo>
</cih>
"""


# -- the real recording -------------------------------------------------------------------------


@pytest.mark.shared_data
@pytest.mark.parametrize("ext", [".cih", ".mraw"])
def test_real_recording(shared_data, ext):
    path = shared_data(REC + ext)
    mraw = shared_data(REC + ".mraw")
    header, frames, metas = read_all(str(path))
    assert (header.width, header.height, header.dtype, header.layout) == (640, 40, "uint8", "mono")
    assert header.fps == pytest.approx(150.0)  # 15000 fps, every 100th frame saved
    assert header.white_level == 255
    assert header.metadata["record_rate"] == 15000 and header.metadata["save_step"] == 100
    assert header.metadata["camera"] == "FASTCAM SA-Z type 2100K-M-64GB"
    ref = np.fromfile(mraw, np.uint8).reshape(75, 40, 640)
    np.testing.assert_array_equal(frames, ref)
    t0 = np.array([m.t_start for m in metas])
    np.testing.assert_allclose(t0, np.arange(75) * 100 / 15000, rtol=0, atol=1e-12)
    np.testing.assert_allclose([m.exposure for m in metas], 1 / 15371, rtol=1e-9)
    assert [m.tags["frame"] for m in metas[:3]] == [0, 100, 200]
    means = frames.reshape(75, -1).mean(axis=1)
    assert 101 <= means.min() and means.max() <= 104  # SOURCE.md: about 101-103


@pytest.mark.shared_data
def test_real_recording_out_buffer(shared_data):
    mraw = shared_data(REC + ".mraw")
    ref = np.fromfile(mraw, np.uint8, count=2 * 40 * 640).reshape(2, 40, 640)
    with open_reader(str(shared_data(REC + ".cih"))) as r:
        assert r.n_frames == 75
        buf = np.zeros((40, 640), np.uint8)
        for k in range(2):
            f = r.read(out=buf)
            assert f.data is buf
            np.testing.assert_array_equal(buf, ref[k])


@pytest.mark.shared_data
def test_real_recording_truncated_copy(shared_data, tmp_path):
    cih = shared_data(REC + ".cih")
    data = shared_data(REC + ".mraw").read_bytes()
    (tmp_path / "rec.cih").write_bytes(cih.read_bytes())
    (tmp_path / "rec.mraw").write_bytes(data[: len(data) - 1000])
    with pytest.raises(TruncatedError, match=r"rec\.mraw.*74 complete frames"):
        open_reader(str(tmp_path / "rec.cih"))


# -- synthetic packings -------------------------------------------------------------------------


def test_12bit_packed(tmp_path):
    rng = np.random.default_rng(1)
    values = rng.integers(0, 4096, (3, 6, 10), dtype=np.uint16)
    values[0, 0, :4] = [0xABC, 0x123, 0xFFF, 0x000]  # known bytes AB C1 23 FF F0 00
    packed = pack12_reference(values)
    assert packed[:6] == bytes.fromhex("ABC123FFF000")
    (tmp_path / "r.mraw").write_bytes(packed)
    write_cih(tmp_path / "r.cih", **{"Color Bit": 12, "EffectiveBit Depth": 12})
    header, frames, metas = read_all(str(tmp_path / "r.cih"))
    assert header.dtype == "uint16" and header.white_level == 4095
    np.testing.assert_array_equal(frames, values)
    assert [m.t_start for m in metas] == pytest.approx([0, 0.001, 0.002])
    assert metas[0].exposure == pytest.approx(0.0005)


@pytest.mark.parametrize("side,white", [("Lower", 4095), ("Higher", 0xFFF0)])
def test_16bit_little_endian(tmp_path, side, white):
    rng = np.random.default_rng(2)
    values = rng.integers(0, 4096, (4, 6, 10)).astype(np.uint16)
    if side == "Higher":
        values <<= 4
    values[0, 0, 0] = 0x0102  # stored as 02 01
    raw = pack16_reference(values)
    assert raw[:2] == b"\x02\x01"
    (tmp_path / "r.mraw").write_bytes(raw)
    write_cih(tmp_path / "r.cih", **{"Color Bit": 16, "EffectiveBit Depth": 12, "EffectiveBit Side": side,
                                     "Total Frame": 4, "Save Step": 5, "Start Frame": -10})
    header, frames, metas = read_all(str(tmp_path / "r.mraw"))
    assert header.white_level == white
    assert header.fps == pytest.approx(200.0)
    np.testing.assert_array_equal(frames, values)
    assert [m.t_start for m in metas] == pytest.approx([-0.010, -0.005, 0.0, 0.005])


def test_cihx_header_with_binary_preamble(tmp_path):
    values = np.arange(2 * 4 * 8, dtype=np.uint16).reshape(2, 4, 8) * 37 % 4096
    (tmp_path / "x.mraw").write_bytes(pack12_reference(values))
    xml = CIHX.format(rate=50000, shutter="1/100000", n=2, start=3, step=10, w=8, h=4, ctype="Color", bit=12,
                      depth=12, side="Lower")
    xml = xml.replace("</colorInfo>", "<bayerPattern>GBRG</bayerPattern></colorInfo>")
    (tmp_path / "x.cihx").write_bytes(b"\x00\x01\xff binary preamble\x00" + xml.encode())
    header, frames, metas = read_all(str(tmp_path / "x.cihx"))
    assert header.layout == "bayer_gbrg"
    assert header.fps == pytest.approx(5000.0)
    assert header.metadata["camera"] == "FASTCAM Test"
    np.testing.assert_array_equal(frames, values)
    assert [m.t_start for m in metas] == pytest.approx([3 / 50000, 13 / 50000])
    assert metas[0].exposure == pytest.approx(1e-5)


@pytest.mark.parametrize("shutter,seconds", [("0.0001", 1e-4), ("20000", 5e-5)])
def test_cihx_bare_shutter_numbers(tmp_path, shutter, seconds):
    (tmp_path / "x.mraw").write_bytes(bytes(4 * 8))
    xml = CIHX.format(rate=1000, shutter=shutter, n=1, start=0, step=1, w=8, h=4, ctype="Mono", bit=8, depth=8,
                      side="Lower")
    (tmp_path / "x.cihx").write_text(xml)
    _, _, metas = read_all(str(tmp_path / "x.mraw"))
    assert metas[0].exposure == pytest.approx(seconds)


def test_colour_without_pattern_needs_the_option(tmp_path):
    (tmp_path / "c.mraw").write_bytes(bytes(3 * 6 * 10))
    write_cih(tmp_path / "c.cih", **{"Color Type": "Color"})
    with pytest.raises(UserError, match="bayer_pattern"):
        open_reader(str(tmp_path / "c.cih"))
    with open_reader(str(tmp_path / "c.cih"), bayer_pattern="rggb") as r:
        assert r.header.layout == "bayer_rggb"


def test_truncated_mraw(tmp_path):
    (tmp_path / "t.mraw").write_bytes(bytes(3 * 60 - 1))
    write_cih(tmp_path / "t.cih")
    with pytest.raises(TruncatedError, match=r"t\.mraw.*truncated"):
        open_reader(str(tmp_path / "t.cih"))


def test_mraw_longer_than_header(tmp_path):
    (tmp_path / "t.mraw").write_bytes(bytes(3 * 60 + 60))
    write_cih(tmp_path / "t.cih")
    with pytest.raises(FormatError, match=r"t\.mraw.*disagree"):
        open_reader(str(tmp_path / "t.cih"))


def test_missing_siblings(tmp_path):
    write_cih(tmp_path / "a.cih")
    with pytest.raises(FormatError, match=r"a\.mraw is missing"):
        open_reader(str(tmp_path / "a.cih"))
    (tmp_path / "b.mraw").write_bytes(bytes(60))
    with pytest.raises(FormatError, match=r"b\.cih \(or \.cihx\) is missing"):
        open_reader(str(tmp_path / "b.mraw"))


@pytest.mark.parametrize("bits", [10, 24])
def test_unknown_packing(tmp_path, bits):
    (tmp_path / "p.mraw").write_bytes(bytes(3 * 60 * 3))
    write_cih(tmp_path / "p.cih", **{"Color Bit": bits})
    with pytest.raises(FormatError, match=r"p\.cih: unknown packing: Color Bit " + str(bits)):
        open_reader(str(tmp_path / "p.cih"))


def test_bad_headers(tmp_path):
    (tmp_path / "h.mraw").write_bytes(bytes(60))
    (tmp_path / "h.cih").write_text("Record Rate(fps) : 1000\n")
    with pytest.raises(FormatError, match="not a Photron .cih"):
        open_reader(str(tmp_path / "h.cih"))
    write_cih(tmp_path / "h.cih", **{"Record Rate(fps)": "fast"})
    with pytest.raises(FormatError, match="Record Rate"):
        open_reader(str(tmp_path / "h.cih"))
    write_cih(tmp_path / "h.cih", **{"Image Width": 100000, "Total Frame": 0})
    with pytest.raises(FormatError, match="width"):
        open_reader(str(tmp_path / "h.cih"))
    (tmp_path / "h.cihx").write_bytes(b"<cih><recordInfo>")
    (tmp_path / "h.cih").unlink()
    with pytest.raises(FormatError, match="cihx"):
        open_reader(str(tmp_path / "h.cihx"))
