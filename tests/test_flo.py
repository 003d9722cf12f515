"""Middlebury .flo fields: the real ground truth in ../shared/data/middlebury_flow/
(numbers from its SOURCE.md), an independent byte-level decoder, and
hypothesis runs over truncated and corrupted files."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tvtools.frames import FormatError, TruncatedError, UserError, open_reader
from tvtools.frames.flo import read_flo, unknown_mask, write_flo

# seq: W, H, unknown px, u range, v range, max |flow| (SOURCE.md, 2 decimals)
TABLE = {
    "Grove2": (640, 480, 0, (-3.31, -2.00), (-2.26, 4.01), 5.03),
    "Hydrangea": (584, 388, 14880, (-7.02, 11.01), (-3.20, 2.35), 11.12),
    "RubberWhale": (584, 388, 3622, (-4.58, 2.58), (-2.58, 2.92), 4.62),
    "Venus": (420, 380, 0, (-9.38, 7.00), (0.0, 0.0), 9.38),
}
# mean |frame10 - frame11| before and after warping frame11 by flow10 (SOURCE.md)
DIRECTION = {"Grove2": (18.06, 4.34), "Hydrangea": (10.11, 2.15), "RubberWhale": (5.58, 1.28), "Venus": (12.34, 3.11)}


def flo_bytes(field: np.ndarray) -> bytes:
    """Independent encoder: magic, int32 W, int32 H, interleaved float32."""
    h, w = field.shape[:2]
    return b"PIEH" + struct.pack("<ii", w, h) + np.asarray(field, "<f4").tobytes()


def decode_reference(data: bytes) -> np.ndarray:
    w, h = struct.unpack("<ii", data[4:12])
    return np.frombuffer(data[12:], "<f4").reshape(h, w, 2)


# -- real ground truth --------------------------------------------------------------------------


@pytest.mark.shared_data
@pytest.mark.parametrize("seq", sorted(TABLE))
def test_real_flow_fields(shared_data, seq):
    w, h, n_unknown, u_range, v_range, max_flow = TABLE[seq]
    path = shared_data(f"middlebury_flow/{seq}/flow10.flo")
    flow = read_flo(path)
    assert flow.shape == (h, w, 2) and flow.dtype == np.float32
    raw = path.read_bytes()
    assert len(raw) == 12 + 8 * w * h and raw[:4] == b"PIEH"
    assert struct.unpack("<f", raw[:4])[0] == 202021.25
    np.testing.assert_array_equal(flow, decode_reference(raw))
    unknown = unknown_mask(flow)
    assert unknown.shape == (h, w) and int(unknown.sum()) == n_unknown
    if n_unknown:
        np.testing.assert_allclose(flow[unknown], 1.666e9, rtol=1e-3)  # stored as is
    known = flow[~unknown]
    u, v = known[:, 0], known[:, 1]
    assert (u.min(), u.max()) == pytest.approx(u_range, abs=0.006)
    assert (v.min(), v.max()) == pytest.approx(v_range, abs=0.006)
    assert np.hypot(u, v).max() == pytest.approx(max_flow, abs=0.006)


@pytest.mark.shared_data
@pytest.mark.parametrize("seq", sorted(DIRECTION))
def test_flow_direction_warps_frame11_onto_frame10(shared_data, seq):
    """(u, v) = (dx, dy): frame11 sampled at (x + u, y + v) matches frame10."""
    imageio = pytest.importorskip("imageio.v3")
    from scipy.ndimage import map_coordinates

    flow = read_flo(shared_data(f"middlebury_flow/{seq}/flow10.flo"))
    f10 = imageio.imread(shared_data(f"middlebury_flow/{seq}/frame10.png")).astype(np.float64).mean(axis=2)
    f11 = imageio.imread(shared_data(f"middlebury_flow/{seq}/frame11.png")).astype(np.float64).mean(axis=2)
    h, w = f10.shape
    assert flow.shape[:2] == (h, w)
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    ok = ~unknown_mask(flow)
    u, v = np.where(ok, flow[..., 0], 0), np.where(ok, flow[..., 1], 0)
    warped = map_coordinates(f11, [yy + v, xx + u], order=1, mode="nearest")
    backwards = map_coordinates(f11, [yy - v, xx - u], order=1, mode="nearest")
    before = np.abs(f10 - f11)[ok].mean()
    after = np.abs(f10 - warped)[ok].mean()
    wrong_way = np.abs(f10 - backwards)[ok].mean()
    ref_before, ref_after = DIRECTION[seq]
    assert before == pytest.approx(ref_before, rel=0.1)
    assert after == pytest.approx(ref_after, rel=0.1)
    assert after < 0.4 * before and after < 0.5 * wrong_way


# -- round trip, limits, damage -----------------------------------------------------------------


def test_round_trip_bytes(tmp_path):
    rng = np.random.default_rng(3)
    field = rng.normal(0, 5, (7, 11, 2)).astype(np.float32)
    field[2, 3] = (1.666e9, 1.666e9)
    field[4, 5, 1] = np.nan
    p = tmp_path / "f.flo"
    write_flo(p, field)
    assert p.read_bytes() == flo_bytes(field)
    back = read_flo(p)
    assert back.tobytes() == field.tobytes()
    mask = unknown_mask(back)
    assert mask[2, 3] and mask[4, 5] and mask.sum() == 2


def test_write_converts_and_validates(tmp_path):
    p = tmp_path / "g.flo"
    field = np.arange(24, dtype=np.float64).reshape(3, 4, 2) / 4
    write_flo(p, field)
    np.testing.assert_array_equal(read_flo(p), field.astype(np.float32))
    for bad in (np.zeros((3, 4)), np.zeros((3, 4, 3)), np.zeros((0, 4, 2))):
        with pytest.raises(UserError):
            write_flo(p, bad)


@pytest.mark.parametrize(
    "head,match",
    [
        (b"PIEH" + struct.pack("<ii", 65536, 65536), "GiB"),
        (b"PIEH" + struct.pack("<ii", 70000, 10), "outside"),
        (b"PIEH" + struct.pack("<ii", -5, 10), "outside"),
        (b"PIEH" + struct.pack("<ii", 10, 0), "outside"),
        (b"HEIP" + struct.pack("<ii", 1, 1), "bad magic"),
        (struct.pack("<f", 202021.0) + struct.pack("<ii", 1, 1), "bad magic"),
    ],
)
def test_absurd_or_foreign_headers(tmp_path, head, match):
    p = tmp_path / "x.flo"
    p.write_bytes(head + bytes(8))
    with pytest.raises(FormatError, match=match):
        read_flo(p)


def test_frame_limit_is_honoured(tmp_path, monkeypatch):
    p = tmp_path / "x.flo"
    write_flo(p, np.zeros((10, 10, 2)))
    monkeypatch.setenv("TVTOOLS_MAX_FRAME_BYTES", "799")
    with pytest.raises(FormatError, match="limit"):
        read_flo(p)
    monkeypatch.setenv("TVTOOLS_MAX_FRAME_BYTES", "800")
    assert read_flo(p).shape == (10, 10, 2)


def test_truncated_and_extra_bytes(tmp_path):
    good = flo_bytes(np.ones((3, 4, 2), np.float32))
    p = tmp_path / "t.flo"
    for cut in (0, 3, 11, 12, len(good) - 1):
        p.write_bytes(good[:cut])
        with pytest.raises(TruncatedError):
            read_flo(p)
    p.write_bytes(good + b"\0")
    with pytest.raises(FormatError, match="after"):
        read_flo(p)


def test_flo_is_not_a_frame_stream(tmp_path):
    p = tmp_path / "s.flo"
    write_flo(p, np.zeros((2, 2, 2)))
    with pytest.raises(FormatError, match="flow field"):
        open_reader(str(p))


fields = hnp.arrays(
    np.float32,
    st.tuples(st.integers(1, 5), st.integers(1, 5), st.just(2)),
    elements=st.floats(-1e10, 1e10, width=32, allow_nan=False),
)


@settings(max_examples=150, deadline=None)
@given(field=fields, data=st.data())
def test_damaged_files_give_format_error_or_the_exact_field(tmp_path_factory, field, data):
    good = flo_bytes(field)
    if data.draw(st.booleans(), label="truncate"):
        cut = data.draw(st.integers(0, len(good) - 1), label="cut")
        damaged = good[:cut]
    else:
        pos = data.draw(st.integers(0, len(good) - 1), label="pos")
        byte = data.draw(st.integers(0, 255), label="byte")
        damaged = good[:pos] + bytes([byte]) + good[pos + 1 :]
    p = tmp_path_factory.mktemp("h") / "d.flo"
    p.write_bytes(damaged)
    try:
        got = read_flo(p)
    except FormatError:
        # only a damaged header or a short file may be refused
        assert len(damaged) < len(good) or damaged[:12] != good[:12]
        return
    assert len(damaged) == len(good) and damaged[:12] == good[:12]
    assert got.tobytes() == decode_reference(damaged).tobytes()
