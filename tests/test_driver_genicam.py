"""The genicam driver against a real GenTL stack: harvesters loading
``viky.cti``, the software GenTL producer the PyPI ``genicam`` package ships.
Viky is a producer like any camera vendor's (GenTL C API, a GenApi XML node
map, buffers announced, queued and filled), not a mock: it lists three
cameras (serials 0, 1, 2) of 400x400 RGBa8/Mono8, with settable Width,
Height (100..800), PixelFormat and AcquisitionFrameRate (1..200 Hz), and no
offset, exposure, gain or trigger nodes, nor buffer timestamps."""

from __future__ import annotations

import sys
import threading

import numpy as np
import pytest

from tvtools.drivers import Continuous, open_camera
from tvtools.frames import MissingDependencyError, UserError


@pytest.fixture(scope="module")
def viky():
    pytest.importorskip("harvesters")
    from tvtools.drivers.genicam import viky_producer

    path = viky_producer()
    # harvesters is installed (the genicam extra): the producer must be there
    assert path is not None, "harvesters is installed but the genicam package ships no viky.cti"
    return path


def capture(cti, n=5, **settings):
    with open_camera("genicam", cti=cti, frames=n, **settings) as cam:
        header = cam.start()
        frames = list(cam.frames())
    return cam, header, frames


def test_capture_mono(viky):
    threads = threading.active_count()
    cam, h, frames = capture(viky, 6, serial="1", layout="mono", dtype="uint8", fps=100)
    assert (h.width, h.height, h.channels, h.dtype, h.layout, h.fps) == (400, 400, 1, "uint8", "mono", 100.0)
    assert h.metadata["pixel_format"] == "Mono8" and h.metadata["camera"]["serial_number"] == "1"
    assert len(frames) == 6 and [f.index for f in frames] == list(range(6))
    for f in frames:
        assert f.data.shape == (400, 400) and f.data.dtype == np.uint8
        assert f.data.min() == 0 and f.data.max() == 255  # viky's dark ball on white
    t = np.array([f.meta.t_start for f in frames])
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    # viky has no buffer timestamps: host arrival times, said on every frame
    assert all(f.meta.tags["clock"] == "host" for f in frames)
    # no ExposureTime node: the whole frame period, flagged as assumed
    assert h.metadata["exposure_assumed"] and all(f.meta.exposure == pytest.approx(0.01) for f in frames)
    assert cam.dropped == 0 and all(f.meta.gain == 1.0 for f in frames)
    assert threading.active_count() == threads  # stop released everything


def test_rgba_alpha_dropped_and_float(viky):
    _, h, frames = capture(viky, 2, index=0, layout="rgb", dtype="uint8", fps=200)
    assert h.metadata["pixel_format"] == "RGBa8" and (h.channels, h.layout) == (3, "rgb")
    assert frames[0].data.shape == (400, 400, 3) and frames[0].data.flags.c_contiguous
    _, h, frames = capture(viky, 2, index=0, layout="rgb", dtype="float32", fps=200)
    assert h.dtype == "float32" and h.white_level == 1.0
    assert frames[0].data.dtype == np.float32 and 0.0 <= frames[0].data.min() <= frames[0].data.max() <= 1.0


def test_size_changes_the_frames_and_restart(viky):
    with open_camera("genicam", cti=viky, serial="2", width=320, height=240, layout="mono", dtype="uint8",
                     fps=200, frames=3) as cam:
        assert [f.data.shape for f in cam.frames()] == [(240, 320)] * 3
        cam.stop()
        cam.configure(width=160, height=200)
        frames = list(cam.frames())
        assert [f.data.shape for f in frames] == [(200, 160)] * 3 and cam.header.width == 160
        assert frames[0].meta.t_start == 0.0  # a new stream
        cam.stop()
        cam.configure(width=800, height=800)
        assert cam.start().shape == (800, 800)


def test_default_format_is_what_the_camera_has(viky):
    # no dtype given: mono at the depth the camera offers (viky: no Mono16)
    _, h, frames = capture(viky, 1, fps=200)
    assert (h.layout, h.dtype) == ("mono", "uint8") and frames[0].data.dtype == np.uint8


@pytest.mark.parametrize("settings,words", [
    ({"exposure": 1e-3, "fps": 100}, "has no ExposureTime node; cannot set the exposure"),
    ({"gain": 2.0}, "has no Gain node; cannot set the gain"),
    ({"roi": (10, 10, 200, 200)}, "has no OffsetX node; cannot set the roi"),
    ({"trigger": "software"}, "has no TriggerMode node; cannot set the trigger"),
    ({"program": Continuous(50, exposure=5e-3)}, "has no ExposureTime node"),
    ({"width": 1000, "height": 400}, r"width 1000 is outside .*Width range 100\.\.800"),
    ({"fps": 500}, r"AcquisitionFrameRate range 1\.\.200 Hz"),
    ({"dtype": "uint16"}, "no mono uint16 pixel format: the camera offers RGBa8, Mono8"),
    ({"layout": "bayer_rggb", "dtype": "uint8"}, "no bayer_rggb uint8 pixel format"),
    ({"serial": "9"}, r"no camera with serial 9 .*serials: 0, 1, 2"),
])
def test_unsupported_settings_name_the_node(viky, settings, words):
    with pytest.raises(UserError, match=words):
        open_camera("genicam", cti=viky, **settings)
    # the refusal released the camera: it opens again
    capture(viky, 1, fps=200)


def test_roi_at_the_origin_needs_no_offsets(viky):
    _, h, frames = capture(viky, 2, roi=(0, 0, 200, 120), fps=200, dtype="uint8")
    assert (h.width, h.height) == (200, 120) and frames[1].data.shape == (120, 200)


def test_missing_producer(viky):
    with pytest.raises(UserError, match="does not exist"):
        open_camera("genicam", cti="no-such-producer.cti")


def test_missing_harvesters_names_the_extra(monkeypatch):
    from tvtools.drivers.genicam import GenicamCamera

    monkeypatch.setitem(sys.modules, "harvesters", None)
    monkeypatch.setitem(sys.modules, "harvesters.core", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'tvtools\[genicam\]'"):
        GenicamCamera()


def test_pixel_format_choice():
    from tvtools.drivers.genicam import choose_format

    offered = ("Mono8", "Mono12", "BayerRG8", "BayerRG12", "BGRa8", "RGB8")
    assert choose_format(offered, "mono", "uint16") == "Mono12"
    assert choose_format(offered, "mono", "float32") == "Mono12"
    assert choose_format(offered, "bayer_rggb", "uint8") == "BayerRG8"
    assert choose_format(offered, "rgb", "uint8") == "RGB8"  # no alpha before alpha
    assert choose_format(("BGRa8", "Mono8"), "rgb", "uint8") == "BGRa8"
    # nothing given: mono at any depth, then the current format
    assert choose_format(("Mono8", "RGB8"), "mono", "uint16", layout_given=False, dtype_given=False) == "Mono8"
    assert choose_format(("BayerGB8",), "mono", "uint16", layout_given=False, dtype_given=False,
                         current="BayerGB8") == "BayerGB8"
    with pytest.raises(UserError, match="no rgb uint16 pixel format: the camera offers Mono8"):
        choose_format(("Mono8",), "rgb", "uint16")


def test_buffer_samples_to_frames():
    from tvtools.drivers.genicam import to_frame

    bgra = np.arange(2 * 3 * 4, dtype=np.uint8)  # a 3x2 BGRa8 buffer, as harvesters gives it (1-D)
    f = to_frame(bgra, 3, 2, "BGRa8", "uint8")
    assert f.shape == (2, 3, 3) and f.flags.c_contiguous
    assert list(f[0, 0]) == [2, 1, 0] and list(f[1, 2]) == [22, 21, 20]
    mono12 = np.array([0, 4095, 2048, 1], dtype=np.uint16)
    assert to_frame(mono12, 2, 2, "Mono12", "float32")[0, 1] == np.float32(1.0)
    g = to_frame(mono12, 2, 2, "Mono12", "uint16")
    assert g.dtype == np.uint16 and not np.shares_memory(g, mono12)
    with pytest.raises(ValueError, match="samples do not make"):
        to_frame(mono12, 3, 2, "Mono12", "uint16")
