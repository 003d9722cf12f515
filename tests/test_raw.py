"""Camera RAW input (tvtools.frames.raw) against rawpy itself, LibRaw's own
demosaicking pipeline, and small DNG files written here by an independent
TIFF writer (pattern origin per the DNG spec: the ActiveArea's corner)."""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np
import pytest

from tvtools.frames import FormatError, StreamMismatchError, UserError, open_reader
from tvtools.frames import raw as rawmod

rawpy = pytest.importorskip("rawpy")

# file, visible (H, W), pattern, black, white: ../shared/data/camera_raw/SOURCE.md
REAL = [
    ("Blackmagic_PocketCinema4K.dng", (2176, 4128), "RGGB", 512, 65535),
    ("colorchart_CanonEOSKissX4_MagicLantern.dng", (1156, 1734), "RGGB", 2056, 15000),
    ("RAW_KODAK_DC50.KDC", (512, 768), "GRBG", 0, 16383),
]
CFA_CODES = {"RGGB": (0, 1, 1, 2), "BGGR": (2, 1, 1, 0), "GRBG": (1, 0, 2, 1), "GBRG": (1, 2, 0, 1)}
SITE_VALUE = {0: 1000, 1: 2000, 2: 3000}  # DNG CFA codes 0=R 1=G 2=B -> base code value


# -- an independent minimal DNG writer ----------------------------------------------------------


def _entry(tag, typ, values):
    if typ == 2:
        b = values.encode() + b"\0"
        return tag, typ, len(b), b
    if typ == 5:
        return tag, typ, len(values), b"".join(struct.pack("<II", *v) for v in values)
    fmt = {1: "B", 3: "H", 4: "I"}[typ]
    return tag, typ, len(values), struct.pack(f"<{len(values)}{fmt}", *values)


def _ifd(entries, at, tail_at, patch=None):
    """Bytes of an IFD placed at offset ``at`` whose out-of-line values go
    at ``tail_at``; ``patch`` maps tag -> 4-byte value to substitute."""
    entries = sorted(entries)
    tail = b""
    recs = b""
    for tag, typ, count, b in entries:
        if patch and tag in patch:
            val = patch[tag]
        elif len(b) <= 4:
            val = b.ljust(4, b"\0")
        else:
            val = struct.pack("<I", tail_at + len(tail))
            tail += b + b"\0" * (len(b) % 2)
        recs += struct.pack("<HHI", tag, typ, count) + val
    body = struct.pack("<H", len(entries)) + recs + b"\0\0\0\0"
    assert len(body) == 2 + 12 * len(entries) + 4 and at >= 0
    return body, tail


def write_dng(path, data, cfa="RGGB", active=None, black=0, white=4095, make="ACME", model="Test Cam",
              datetime=None, subsec=None, exposure=None, linear=False):
    data = np.ascontiguousarray(data, dtype="<u2")
    h, w = data.shape[:2]
    spp = 1 if data.ndim == 2 else data.shape[2]
    ifd0 = [
        _entry(254, 4, [0]), _entry(256, 4, [w]), _entry(257, 4, [h]), _entry(258, 3, [16] * spp),
        _entry(259, 3, [1]), _entry(262, 3, [34892 if linear else 32803]), _entry(271, 2, make),
        _entry(272, 2, model), _entry(273, 4, [0]), _entry(277, 3, [spp]), _entry(278, 4, [h]),
        _entry(279, 4, [data.nbytes]), _entry(284, 3, [1]), _entry(50706, 1, [1, 4, 0, 0]),
        _entry(50708, 2, model), _entry(50714, 4, [black]), _entry(50717, 4, [white]),
    ]
    if not linear:
        ifd0 += [_entry(33421, 3, [2, 2]), _entry(33422, 1, list(CFA_CODES[cfa]))]
    if active:
        ifd0.append(_entry(50829, 4, list(active)))
    exif = []
    if datetime:
        exif.append(_entry(0x9003, 2, datetime))
    if subsec:
        exif.append(_entry(0x9291, 2, subsec))
    if exposure:
        exif.append(_entry(0x829A, 5, [exposure]))
    if exif:
        ifd0.append(_entry(0x8769, 4, [0]))
    n0 = len(ifd0)
    size0 = 2 + 12 * n0 + 4
    _, tail0 = _ifd(ifd0, 8, 8 + size0)
    exif_at = 8 + size0 + len(tail0)
    body_e, tail_e = _ifd(exif, exif_at, exif_at + 2 + 12 * len(exif) + 4) if exif else (b"", b"")
    data_at = exif_at + len(body_e) + len(tail_e)
    body0, tail0 = _ifd(ifd0, 8, 8 + size0, {273: struct.pack("<I", data_at), 0x8769: struct.pack("<I", exif_at)})
    with open(path, "wb") as f:
        f.write(b"II*\0" + struct.pack("<I", 8) + body0 + tail0 + body_e + tail_e + data.tobytes())


def cfa_mosaic(h, w, cfa, origin, seed=0):
    """A raw frame whose values say their colour: per the DNG spec the CFA
    pattern starts at the ActiveArea's corner ``origin`` (row, column)."""
    codes = np.array(CFA_CODES[cfa]).reshape(2, 2)
    yy, xx = np.mgrid[:h, :w]
    colour = codes[(yy - origin[0]) % 2, (xx - origin[1]) % 2]
    noise = np.random.default_rng(seed).integers(0, 8, (h, w))
    return (np.vectorize(SITE_VALUE.get)(colour) + noise).astype(np.uint16)


def colour_of_values(frame):
    """0/1/2 (R/G/B) for each pixel of a :func:`cfa_mosaic` frame."""
    return (frame.astype(np.int64) // 1000) - 1


def pattern_codes(pattern):
    return np.array(["RGB".index(c) for c in pattern]).reshape(2, 2)


# -- the real files -----------------------------------------------------------------------------


@pytest.mark.shared_data
@pytest.mark.parametrize("name,shape,pattern,black,white", REAL)
def test_real_raw_header_and_pixels(shared_data, name, shape, pattern, black, white):
    path = shared_data(f"camera_raw/{name}")
    with open_reader(str(path)) as r:
        h = r.header
        assert (h.height, h.width) == shape
        assert h.dtype == "uint16" and h.channels == 1
        assert h.layout == "bayer_" + pattern.lower()
        assert h.black_level == black and h.white_level == white
        assert h.metadata["black_level_per_channel"] == [black] * 4
        assert r.n_frames == 1
        f = r.read()
        assert r.read() is None
    assert f.data.shape == shape and f.data.dtype == np.uint16
    assert f.meta.tags["file"] == name
    with rawpy.imread(str(path)) as ref:
        s = ref.sizes
        # the visible area cut out of the full raw by hand, not raw_image_visible
        full = ref.raw_image.copy()
    np.testing.assert_array_equal(f.data, full[s.top_margin : s.top_margin + shape[0], s.left_margin : s.left_margin + shape[1]])


@pytest.mark.shared_data
@pytest.mark.parametrize("name,shape,pattern,black,white", REAL)
def test_real_raw_pattern_matches_libraw_pipeline(shared_data, name, shape, pattern, black, white):
    """LibRaw's own half-size 'demosaic' puts each 2x2 cell's R sample in
    the red channel and B in blue: the site whose samples track the red
    channel exactly must be the one our pattern calls R (and B likewise)."""
    path = shared_data(f"camera_raw/{name}")
    with open_reader(str(path)) as r:
        frame = r.read().data.astype(np.float64)
        pat = r.header.bayer_pattern
    with rawpy.imread(str(path)) as ref:
        half = ref.postprocess(
            half_size=True, use_camera_wb=False, use_auto_wb=False, user_wb=[1, 1, 1, 1], output_bps=16,
            output_color=rawpy.ColorSpace.raw, gamma=(1, 1), no_auto_bright=True, user_flip=0,
        ).astype(np.float64)
    hh, ww = half.shape[:2]
    sites = [(0, 0), (0, 1), (1, 0), (1, 1)]
    for channel, letter in ((0, "R"), (2, "B")):
        corr = [np.corrcoef(frame[y::2, x::2][:hh, :ww].ravel(), half[..., channel].ravel())[0, 1] for y, x in sites]
        best = int(np.argmax(corr))
        assert corr[best] > 0.999, corr
        assert pat[best] == letter, (pat, letter, corr)


@pytest.mark.shared_data
def test_real_raw_metadata(shared_data):
    with open_reader(str(shared_data("camera_raw/RAW_KODAK_DC50.KDC"))) as r:
        m = r.header.metadata
        f = r.read()
    assert m["camera"] == {"make": "Eastman Kodak Company", "model": "Kodak Digital Science DC50 Zoom Camera"}
    assert m["time_source"] == "exif" and m["time_origin"] == "1997-04-23T08:00:47"
    assert f.meta.t_start == 0.0 and f.meta.exposure == pytest.approx(0.00435)
    with open_reader(str(shared_data("camera_raw/colorchart_CanonEOSKissX4_MagicLantern.dng"))) as r:
        m = r.header.metadata
        f = r.read()
    assert m["visible_area"]["top"] == 26 and m["visible_area"]["left"] == 152
    assert m["camera"]["model"] == "Canon EOS Kiss X4"
    assert np.array(m["color_matrix"]).shape == (3, 4)
    assert m["camera_whitebalance"][0] == 1.0
    # Magic Lantern writes ExposureTime 0 (unknown): not LibRaw's APEX-derived 1 s
    assert f.meta.exposure == 0.0 and f.meta.tags["exposure_unknown"]


@pytest.mark.shared_data
def test_real_folder_of_different_cameras_is_a_mismatch(shared_data):
    folder = shared_data("camera_raw")
    with pytest.raises(StreamMismatchError, match="RAW_KODAK_DC50.KDC"):
        open_reader(str(folder))


# -- synthetic DNGs -----------------------------------------------------------------------------


@pytest.mark.parametrize("cfa", sorted(CFA_CODES))
@pytest.mark.parametrize("origin", [(0, 0), (1, 0), (0, 1), (1, 3), (2, 2)])
def test_pattern_follows_active_area_origin(tmp_path, cfa, origin):
    h, w = 64, 96
    data = cfa_mosaic(h, w, cfa, origin)
    p = tmp_path / "a.dng"
    write_dng(p, data, cfa=cfa, active=[origin[0], origin[1], h, w] if origin != (0, 0) else None)
    with open_reader(str(p)) as r:
        hdr = r.header
        frame = r.read().data
    colours = colour_of_values(frame)
    tiled = np.tile(pattern_codes(hdr.bayer_pattern), (hdr.height // 2, hdr.width // 2))
    np.testing.assert_array_equal(colours, tiled)
    # and the samples are where the file put them
    top, left = hdr.metadata["visible_area"]["top"], hdr.metadata["visible_area"]["left"]
    np.testing.assert_array_equal(frame, data[top : top + hdr.height, left : left + hdr.width])


class _FakeRaw:
    """Stands in for rawpy.RawPy with odd margins (LibRaw rounds a DNG's to
    even). Follows rawpy's documented geometry: raw_color and raw_pattern
    take full-raw coordinates; raw_image_visible starts at the margins."""

    def __init__(self, full, pattern_full, top, left, h, w):
        self.full, self.pat = full, np.array(pattern_full, dtype=np.uint8)
        self.raw_type = rawpy.RawType.Flat
        self.raw_pattern = self.pat
        self.color_desc = b"RGBG"
        self.sizes = SimpleNamespace(top_margin=top, left_margin=left, height=h, width=w, raw_height=full.shape[0],
                                     raw_width=full.shape[1], flip=0, pixel_aspect=1.0)
        self.black_level_per_channel = [10, 20, 30, 20]
        self.white_level = 4095
        self.camera_whitebalance = self.daylight_whitebalance = [1.0, 1.0, 1.0, 0.0]
        self.color_matrix = np.zeros((3, 4))
        self.rgb_xyz_matrix = np.zeros((4, 3))
        self.other = SimpleNamespace(shutter_speed=0.01, iso_speed=100.0)

    def raw_color(self, row, col):
        return int(self.pat[row % 2, col % 2])

    @property
    def raw_image_visible(self):
        s = self.sizes
        return self.full[s.top_margin : s.top_margin + s.height, s.left_margin : s.left_margin + s.width]

    def unpack(self):
        pass

    def close(self):
        pass


@pytest.mark.parametrize("top,left", [(1, 0), (0, 1), (1, 1), (3, 5)])
def test_odd_margins_shift_the_pattern(tmp_path, monkeypatch, top, left):
    full_pattern = [[0, 1], [3, 2]]  # RGGB from the full raw's origin
    H, W = 40, 60
    yy, xx = np.mgrid[:H, :W]
    full = (np.array(full_pattern)[yy % 2, xx % 2] * 1000 + 100).astype(np.uint16)
    fake = _FakeRaw(full, full_pattern, top, left, 30, 44)
    monkeypatch.setattr(rawmod.rawpy, "imread", lambda path: fake)
    p = tmp_path / "x.dng"
    p.write_bytes(b"not parsed: imread is faked")
    with open_reader(str(p)) as r:
        pat = r.header.bayer_pattern
        frame = r.read().data
        bl = r.header.metadata["black_level_cfa"]
    full_colours = np.array(full_pattern)[yy % 2, xx % 2]
    vis = full_colours[top : top + 30, left : left + 44]
    assert pat == "".join("RGBG"[c] for c in vis[:2, :2].ravel())
    np.testing.assert_array_equal(frame, full[top : top + 30, left : left + 44])
    assert bl == [[[10, 20, 30, 20][c] for c in row] for row in vis[:2, :2]]
    assert r.header.black_level == 20.0  # mean of the per-channel levels


def test_odd_visible_size_is_cropped_to_even(tmp_path):
    data = cfa_mosaic(64, 96, "GBRG", (0, 0))
    p = tmp_path / "odd.dng"
    write_dng(p, data, cfa="GBRG", active=[0, 0, 63, 95])
    with rawpy.imread(str(p)) as ref:
        assert ref.raw_image_visible.shape == (63, 95)  # the premise
    with open_reader(str(p)) as r:
        assert r.header.shape == (62, 94)
        assert r.header.metadata["cropped_to_even"] == {"rows": 1, "columns": 1}
        assert r.header.layout == "bayer_gbrg"
        np.testing.assert_array_equal(r.read().data, data[:62, :94])


def test_sequence_times_levels_and_out(tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"img_{i}.dng"
        write_dng(p, cfa_mosaic(32, 48, "BGGR", (0, 0), seed=i), cfa="BGGR", black=64 + i, white=4000, make="Maker",
                  model="Model X", datetime="2020:01:02 03:04:05", subsec=str(25 * i).zfill(2),
                  exposure=(1, 500))
        paths.append(str(p))
    with open_reader(paths) as r:
        h = r.header
        assert h.metadata["camera"] == {"make": "Maker", "model": "Model X"}
        assert h.metadata["time_source"] == "exif"
        assert h.black_level == 64 and h.white_level == 4000
        out = np.zeros(h.shape, np.uint16)
        frames = []
        for _ in range(3):
            f = r.read(out=out)
            assert f.data is out
            frames.append((f.data.copy(), f.meta))
        assert r.read() is None
    for i, (data, meta) in enumerate(frames):
        with rawpy.imread(paths[i]) as ref:
            np.testing.assert_array_equal(data, ref.raw_image_visible)
        assert meta.t_start == pytest.approx(0.25 * i)
        assert meta.exposure == pytest.approx(1 / 500)
        assert meta.tags["file"] == f"img_{i}.dng"
        assert meta.tags.get("black_level", 64) == 64 + i


def test_sequence_without_increasing_times_uses_the_index(tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"{i}.dng"
        write_dng(p, cfa_mosaic(32, 48, "RGGB", (0, 0), seed=i), datetime="2020:01:02 03:04:05")
        paths.append(str(p))
    with open_reader(paths) as r:
        assert r.header.metadata["time_source"] == "index"
        assert [f.meta.t_start for f in r] == [0.0, 1.0, 2.0]


def test_folder_skips_sidecars(tmp_path):
    for i in range(2):
        write_dng(tmp_path / f"shot{i}.dng", cfa_mosaic(32, 48, "RGGB", (0, 0), seed=i))
    (tmp_path / "shot0.xmp").write_text("<x/>")
    with open_reader(str(tmp_path)) as r:
        assert r.n_frames == 2
        assert r.header.metadata["skipped_files"] == ["shot0.xmp"]
        assert [f.meta.tags["file"] for f in r] == ["shot0.dng", "shot1.dng"]


def test_size_mismatch_names_the_file(tmp_path):
    write_dng(tmp_path / "a.dng", cfa_mosaic(32, 48, "RGGB", (0, 0)))
    write_dng(tmp_path / "b.dng", cfa_mosaic(32, 64, "RGGB", (0, 0)))
    with pytest.raises(StreamMismatchError, match=r"b\.dng"):
        open_reader(str(tmp_path))


def test_pattern_mismatch_names_the_file(tmp_path):
    write_dng(tmp_path / "a.dng", cfa_mosaic(32, 48, "RGGB", (0, 0)), cfa="RGGB")
    write_dng(tmp_path / "b.dng", cfa_mosaic(32, 48, "GRBG", (0, 0)), cfa="GRBG")
    with open_reader(str(tmp_path)) as r:
        r.read()
        with pytest.raises(StreamMismatchError, match=r"b\.dng.*GRBG"):
            r.read()


def test_linear_dng_is_refused(tmp_path):
    p = tmp_path / "lin.dng"
    write_dng(p, np.full((32, 48, 3), 100, np.uint16), linear=True)
    with pytest.raises(UserError, match="not a colour-filter-array raw"):
        open_reader(str(p))


def test_garbage_with_raw_extension_is_a_format_error(tmp_path):
    p = tmp_path / "junk.nef"
    p.write_bytes(b"\x00" * 5000)
    with pytest.raises(FormatError, match="junk.nef"):
        open_reader(str(p))


def test_read_only():
    assert not hasattr(rawmod, "Writer")
    with pytest.raises(UserError, match="read-only"):
        from tvtools.frames.registry import output_format

        output_format("x.dng", None)
