"""Exposure programs: windows, gains, camera ids and codes are what the
program says (numbers from 001 and 002, computed by hand here)."""

from __future__ import annotations

import numpy as np
import pytest

from tvtools.drivers.programs import Alternate, Box, Coded, Continuous, Point, parse_codes
from tvtools.frames.errors import UserError


def test_continuous():
    p = Continuous(500.0, 1.9e-3)
    e = p.exposures(7)
    assert len(e) == 1 and e[0].t_start == pytest.approx(7 / 500) and e[0].t_end == pytest.approx(7 / 500 + 1.9e-3)
    assert Continuous(60.0).exposures(0)[0].open_time == pytest.approx(1 / 60)
    with pytest.raises(UserError, match="longer than the frame period"):
        Continuous(500.0, 2.5e-3)


def test_alternate_uses_001_timing_and_compensates_gain():
    p = Alternate()  # 6.02 ms short, 27.31 ms gap, 39.65 ms long, 0.48 ms gap
    cycle = 6.02e-3 + 27.31e-3 + 39.65e-3 + 0.48e-3
    assert p.cycle == pytest.approx(cycle) and p.nominal_fps() == pytest.approx(2 / cycle)
    s, lo = p.exposures(3)
    assert s.tags == {"exposure": "short"} and lo.tags == {"exposure": "long"}
    assert s.t_start == pytest.approx(3 * cycle) and s.t_end - s.t_start == pytest.approx(6.02e-3)
    assert lo.t_start - s.t_end == pytest.approx(27.31e-3) and lo.t_end - lo.t_start == pytest.approx(39.65e-3)
    assert p.exposures(4)[0].t_start - lo.t_end == pytest.approx(0.48e-3)
    assert s.gain == pytest.approx(39.65 / 6.02) and lo.gain == 1.0
    assert Alternate(compensate_gain=False).exposures(0)[0].gain == 1.0


def test_coded_slots_follow_the_code():
    codes = parse_codes("0011,0101,1001,1110")
    p = Coded(codes, 16e-3)
    ex = p.exposures(2)
    assert [e.camera_id for e in ex] == [0, 1, 2, 3] and [e.tags["code"] for e in ex] == codes
    t0, s = 2 * 16e-3, 4e-3
    np.testing.assert_allclose(ex[0].slots, ((t0 + 2 * s, t0 + 4 * s),))
    np.testing.assert_allclose(ex[1].slots, ((t0 + s, t0 + 2 * s), (t0 + 3 * s, t0 + 4 * s)))
    np.testing.assert_allclose(ex[2].slots, ((t0, t0 + s), (t0 + 3 * s, t0 + 4 * s)))
    np.testing.assert_allclose(ex[3].slots, ((t0, t0 + 3 * s),))
    assert [e.open_time / s for e in ex] == pytest.approx([2, 2, 2, 3])
    assert ex[2].t_start == pytest.approx(t0) and ex[2].t_end == pytest.approx(t0 + 4 * s)


def test_point_and_box():
    p = Point(3, 3e-3)
    assert [e.tags["code"] for e in p.exposures(0)] == ["100", "010", "001"]
    np.testing.assert_allclose([e.slots for e in p.exposures(1)], [((3e-3, 4e-3),), ((4e-3, 5e-3),), ((5e-3, 6e-3),)])
    b = Box(4, 8e-3)
    ex = b.exposures(1)
    assert [e.t_start for e in ex] == pytest.approx([8e-3, 10e-3, 12e-3, 14e-3])
    assert all(e.open_time == pytest.approx(8e-3) for e in ex)


@pytest.mark.parametrize("bad", ["", "0012", "01,011", "000,111"])
def test_bad_codes(bad):
    with pytest.raises(UserError):
        parse_codes(bad)
