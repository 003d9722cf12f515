"""Machine-vision cameras through harvesters and a GenTL producer (extra:
``pip install 'tvtools[genicam]'``).

    with open_camera("genicam", cti="vendor.cti", serial="21234567",
                     width=640, height=480, fps=100, exposure=2e-3) as cam:
        for frame in cam.frames():
            ...

Options
-------
cti : str or list of str
    GenTL producer file(s). Default: the ``.cti`` files in the folders of
    ``GENICAM_GENTL64_PATH`` (``GENICAM_GENTL32_PATH`` on 32-bit Python),
    else ``viky.cti``, the software producer the ``genicam`` package ships.
serial : str
    Open the camera with this serial number ...
index : int
    ... or the index-th camera the producers list (default 0).
timeout : float
    Seconds to wait for each frame (default: 2 s + 3 frame periods; 10 s
    with an external trigger).
trigger_source : str
    TriggerSource of ``trigger="external"`` (default ``Line0``).

Settings -> GenApi nodes (SFNC names)
-------------------------------------
width, height, roi
    Width, Height, OffsetX, OffsetY. On a GenICam camera the ROI *is* the
    frame: ``roi=(x, y, w, h)`` sets Width=w, Height=h, OffsetX=x, OffsetY=y
    (width/height, if also given, must equal w, h); width/height alone set
    the offsets to 0 where the camera has them.
layout, dtype
    PixelFormat: Mono8 / Mono16 (then Mono12, Mono10) / RGB8 (then BGR8, and
    RGBa8, BGRa8 with the alpha dropped) / RGB16 ... / BayerRG8, BayerGB8,
    BayerGR8, BayerBG8 and their 16/12/10-bit forms. 10- and 12-bit formats
    are delivered as uint16 with ``white_level`` 1023 or 4095; float32 is the
    deepest format offered scaled to 0..1. What was not given is relaxed
    where the camera lacks it: without a dtype, the layout at any depth
    (a camera with only Mono8 gives uint8); without a layout, the camera's
    current format, then any.
fps
    AcquisitionFrameRate (Hz), after AcquisitionFrameRateEnable=True where
    the camera has that node.
exposure
    ExposureTime, which SFNC gives in microseconds (the node's unit is
    honoured: us, ms, s), after ExposureAuto=Off. ``None`` leaves the
    camera's exposure as it is.
gain
    Gain, after GainAuto=Off, only when gain is given: our gain is a factor,
    SFNC's Gain node is in dB (unit ``dB`` or none): dB = 20 log10(gain); a
    node in ``x``/``times`` takes the factor itself.
trigger
    ``free``: TriggerMode=Off; ``software``: TriggerSelector=FrameStart,
    TriggerMode=On, TriggerSource=Software, and one TriggerSoftware command
    per frame, just before it is fetched; ``external``: TriggerSource=Line0.

A node the camera lacks, or a value outside its range, is a UserError that
names the node (and gives the range). Settings are written when given
(``configure``), so errors come early; acquisition must be stopped to change
them.

Frames: each buffer is fetched with a timeout and always re-queued (the
``with buffer:`` form), its payload copied into the frame's own array.
``t_start`` is the buffer's timestamp (GenTL's ns timestamp, else device
ticks / the timestamp frequency or GevTimestampTickFrequency, else ticks
taken as ns), relative to the first frame. A producer without timestamps
(viky) gets the host's monotonic clock when the buffer arrives (after
readout: a latency of up to a frame), and each such frame is tagged
``tags["clock"] = "host"``. ``t_end = t_start + `` the exposure the camera
*reports*: ChunkExposureTime where chunk data carries it, else ExposureTime
read back after writing; with no exposure node at all the whole frame period
(``metadata["exposure_assumed"]``). The gain is likewise read back (Gain, as
a factor). Frame-id gaps count lost frames in ``camera.dropped`` and the next
frame's ``tags["dropped"]``.
"""

from __future__ import annotations

import glob
import importlib.util
import math
import os
import sys
import time
import weakref
from collections.abc import Iterator
from typing import Any

import numpy as np

from tvtools.frames.errors import MissingDependencyError, UserError
from tvtools.frames.model import Frame, FrameMeta, StreamHeader

from .base import Camera

OPTIONS = ("cti", "serial", "index", "timeout", "trigger_source")
EXTRA_HINT = "pip install 'tvtools[genicam]'"

# PixelFormat -> (layout, container dtype, significant bits, channel order)
_FORMATS: dict[str, tuple[str, str, int, str]] = {}
for _bits, _dt in ((8, "uint8"), (10, "uint16"), (12, "uint16"), (16, "uint16")):
    _FORMATS[f"Mono{_bits}"] = ("mono", _dt, _bits, "")
    for _order in ("RGB", "BGR", "RGBa", "BGRa"):
        _FORMATS[f"{_order}{_bits}"] = ("rgb", _dt, _bits, _order.lower())
    for _sfnc, _ours in (("RG", "rggb"), ("GB", "gbrg"), ("GR", "grbg"), ("BG", "bggr")):
        _FORMATS[f"Bayer{_sfnc}{_bits}"] = ("bayer_" + _ours, _dt, _bits, "")
#: preference among formats that serve one (layout, dtype): deepest first for
#: 16-bit and float output, no alpha channel before alpha, RGB before BGR
_ORDER = {"": 0, "rgb": 0, "bgr": 1, "rgba": 2, "bgra": 3}
_DEPTHS = {"uint8": (8,), "uint16": (16, 12, 10), "float32": (16, 12, 10, 8)}

_EXPOSURE_UNITS = {"us": 1e-6, "µs": 1e-6, "\u03bcs": 1e-6, "": 1e-6, "ms": 1e-3, "s": 1.0, "ns": 1e-9}
_FACTOR_UNITS = ("x", "times", "\u00d7", "multiplier")


def _harvesters():
    """harvesters' Harvester class, and the exception types to catch."""
    try:
        from genicam import genapi, gentl
        from harvesters.core import Harvester
    except ImportError as exc:
        raise MissingDependencyError(
            f"the genicam driver needs harvesters and genicam ({EXTRA_HINT}): {exc}") from None
    return Harvester, (genapi.GenericException, gentl.GenericException), gentl.TimeoutException


def default_producers() -> list[str]:
    """The ``.cti`` files in ``GENICAM_GENTL64_PATH`` (32 on 32-bit Python),
    else the ``viky.cti`` software producer of the genicam package."""
    var = "GENICAM_GENTL64_PATH" if sys.maxsize > 2**32 else "GENICAM_GENTL32_PATH"
    found = []
    for folder in os.environ.get(var, "").split(os.pathsep):
        if folder:
            found += sorted(glob.glob(os.path.join(folder, "*.cti")))
    if found:
        return found
    viky = viky_producer()
    return [viky] if viky else []


def viky_producer() -> str | None:
    """Path of the genicam package's ``viky.cti``, or None."""
    spec = importlib.util.find_spec("genicam")
    if spec is None or spec.origin is None:
        return None
    path = os.path.join(os.path.dirname(spec.origin), "viky.cti")
    return path if os.path.isfile(path) else None


def choose_format(offered: tuple[str, ...] | list[str], layout: str, dtype: str, *, layout_given: bool = True,
                  dtype_given: bool = True, current: str | None = None) -> str:
    """The PixelFormat (one of ``offered``) that delivers ``layout`` frames
    of ``dtype``; mono before colour, deepest first for uint16/float32."""

    def candidates(lay: str | None, dt: str | None) -> list[str]:
        out = []
        for name in offered:
            f = _FORMATS.get(name)
            if f is None or (lay is not None and f[0] != lay):
                continue
            depths = _DEPTHS[dt] if dt is not None else (16, 12, 10, 8)
            if f[2] in depths:
                out.append((depths.index(f[2]), _ORDER[f[3]], name))
        return [n for *_, n in sorted(out)]

    # relax only what the user did not give: the depth first (keeping the
    # layout), then the layout (the camera's current format first)
    attempts: list = [(layout, dtype)]
    if not dtype_given:
        attempts.append((layout, None))
    if not layout_given:
        attempts += ["current", (None, dtype if dtype_given else None)]
    for attempt in attempts:
        if attempt == "current":
            if current in offered and current in _FORMATS and (not dtype_given or _FORMATS[current][2] in _DEPTHS[dtype]):
                return current
            continue
        found = candidates(*attempt)
        found.sort(key=lambda n: _FORMATS[n][0] != "mono")  # stable: mono before colour
        if found:
            return found[0]
    raise UserError(f"no {layout} {dtype} pixel format: the camera offers {', '.join(offered) or 'none'}")


def to_frame(raw: np.ndarray, width: int, height: int, pixel_format: str, dtype: str) -> np.ndarray:
    """A buffer's samples (1-D, as harvesters gives them) as a new C-ordered
    frame array of ``dtype``: (height, width) or (height, width, 3) in RGB
    order, alpha dropped; float32 scaled to 0..1 by the format's bit depth."""
    _, _, bits, order = _FORMATS[pixel_format]
    n = width * height
    ncomp = raw.size // n if n else 0
    if ncomp * n != raw.size or ncomp != (4 if order.endswith("a") else 3 if order else 1):
        raise ValueError(f"{raw.size} samples do not make a {width}x{height} {pixel_format} frame")
    raw = raw.reshape((height, width, ncomp) if ncomp > 1 else (height, width))
    if order == "rgba":
        raw = raw[..., :3]
    elif order == "bgr":
        raw = raw[..., ::-1]
    elif order == "bgra":
        raw = raw[..., 2::-1]
    if dtype == "float32":
        out = raw.astype(np.float32)  # a copy
        out *= np.float32(1.0 / (2**bits - 1))
        return out
    return np.array(raw, dtype=dtype, order="C", copy=True)


def _dtype_of(pixel_format: str, dtype: str) -> str:
    return "float32" if dtype == "float32" else _FORMATS[pixel_format][1]


class GenicamCamera(Camera):
    """A GenICam camera through harvesters; see the module docstring."""

    name = "genicam"

    def __init__(self, **options: Any):
        unknown = set(options) - set(OPTIONS)
        if unknown:
            raise UserError(f"driver genicam has no option {sorted(unknown)[0]!r} (options: {', '.join(OPTIONS)})")
        super().__init__(**options)
        self._Harvester, self._errors, self._timeout_error = _harvesters()
        cti = options.get("cti")
        self.producers = [cti] if isinstance(cti, str) else list(cti) if cti else default_producers()
        if not self.producers:
            raise UserError("no GenTL producer: give cti=FILE.cti or set GENICAM_GENTL64_PATH")
        for p in self.producers:
            if not os.path.isfile(p):
                raise UserError(f"GenTL producer {p} does not exist")
        self.serial = None if options.get("serial") is None else str(options["serial"])
        self.index = int(options.get("index", 0))
        self.timeout = options.get("timeout")
        self.trigger_source = str(options.get("trigger_source", "Line0"))
        self.label = "?"
        self._given: set[str] = set()
        self._h = None
        self._ia = None
        self._finalizer = None
        self._applied = False

    # -- device ------------------------------------------------------------
    def _open(self) -> None:
        if self._ia is not None:
            return
        h = self._Harvester()
        try:
            for p in self.producers:
                h.add_file(p)
            h.update()
            infos = list(h.device_info_list)
            names = ", ".join(os.path.basename(p) for p in self.producers)
            if not infos:
                raise UserError(f"no GenICam camera found through {names}")
            serials = [self._info(i, "serial_number") for i in infos]
            if self.serial is not None:
                if self.serial not in serials:
                    raise UserError(f"no camera with serial {self.serial} through {names} "
                                    f"(serials: {', '.join(str(s) for s in serials)})")
                k = serials.index(self.serial)
            else:
                if not 0 <= self.index < len(infos):
                    raise UserError(f"no camera {self.index}: {names} list {len(infos)} camera(s)")
                k = self.index
            self.label = f"{self._info(infos[k], 'model') or 'camera'} (serial {serials[k]})"
            self.device_info = {key: self._info(infos[k], key) for key in ("vendor", "model", "serial_number")}
            self.device_info["producer"] = os.path.basename(self.producers[0]) if len(self.producers) == 1 else names
            try:
                self._ia = h.create(k)
            except self._errors as exc:
                raise UserError(f"cannot open camera {self.label}: {_first_line(exc)}") from None
        except BaseException:
            h.reset()
            raise
        self._h = h
        self._finalizer = weakref.finalize(self, _release, self._ia, h)
        self._nm = self._ia.remote_device.node_map
        self._applied = False
        self._chunk_ok = True

    def _info(self, info, key: str):
        try:
            return getattr(info, key)
        except self._errors:
            return None

    def _close(self) -> None:
        ia, h = self._ia, self._h
        self._ia = self._h = None
        if self._finalizer is not None:
            self._finalizer.detach()
            self._finalizer = None
        _release(ia, h)

    # -- nodes ---------------------------------------------------------------
    def _node(self, name: str):
        """The node ``name``, or None where the camera has no such feature."""
        from genicam import genapi

        try:
            node = self._nm.get_node(name)
        except self._errors:
            return None
        return node if genapi.is_implemented(node) else None

    def _first_node(self, names: tuple[str, ...], what: str, required: bool = True):
        for n in names:
            node = self._node(n)
            if node is not None:
                return node
        if required:
            raise UserError(f"camera {self.label} has no {names[0]} node; cannot set the {what}")
        return None

    def _read(self, name: str):
        from genicam import genapi

        node = self._node(name)
        if node is None or not genapi.is_readable(node):
            return None
        try:
            return node.value
        except self._errors:
            return None

    def _write(self, node, value, what: str) -> None:
        """Write ``value`` to ``node``, or a UserError naming node and range."""
        from genicam import genapi

        name = node.node.name
        if not genapi.is_writable(node):
            raise UserError(f"camera {self.label}'s {name} node is not writable now; cannot set the {what}")
        kind = type(node).__name__
        if kind == "IEnumeration":
            if value not in node.symbolics:
                raise UserError(f"camera {self.label}'s {name} has no entry {value} "
                                f"(it offers {', '.join(node.symbolics)}); cannot set the {what}")
        elif kind in ("IInteger", "IFloat"):
            lo, hi = node.min, node.max
            unit = f" {node.unit}" if node.unit else ""
            if kind == "IFloat":
                tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
                if not lo - tol <= value <= hi + tol:
                    raise UserError(f"{what} {value:g}{unit} is outside camera {self.label}'s {name} range "
                                    f"{lo:g}..{hi:g}{unit}")
                value = min(max(float(value), lo), hi)
            else:
                inc = node.inc if node.inc else 1
                if value != int(value) or not lo <= value <= hi or (int(value) - lo) % inc:
                    step = f" in steps of {inc}" if inc != 1 else ""
                    raise UserError(f"{what} {value} is outside camera {self.label}'s {name} range "
                                    f"{lo}..{hi}{step}")
                value = int(value)
        try:
            node.value = value
        except self._errors as exc:
            raise UserError(f"camera {self.label} refused {name} = {value}: {_first_line(exc)}") from None

    def _write_if_present(self, name: str, value, what: str) -> None:
        from genicam import genapi

        node = self._node(name)
        if node is not None and genapi.is_writable(node):
            self._write(node, value, what)

    # -- settings ------------------------------------------------------------
    def configure(self, **settings: Any) -> None:
        if self._running:
            raise UserError(f"camera {self.label} is acquiring: stop it before changing settings")
        super().configure(**settings)
        self._given.update(settings)
        s = self.settings
        if s.roi is not None:
            roi = tuple(s.roi)
            if len(roi) != 4 or not all(isinstance(v, (int, np.integer)) and v >= 0 for v in roi) or not roi[2] \
                    or not roi[3]:
                raise UserError(f"roi must be (x, y, w, h) in pixels, x, y >= 0 and w, h > 0; got {s.roi!r}")
            for name, v, r in (("width", s.width, roi[2]), ("height", s.height, roi[3])):
                if v is not None and v != r:
                    raise UserError(f"on a GenICam camera the roi is the frame: {name} {v} differs from the "
                                    f"roi's {r} (give the roi alone)")
        self._open()
        try:
            self._apply()
        except BaseException:
            self._close()  # a refused setting must not leave the camera held
            raise

    def _targets(self) -> tuple[float | None, float | None, float | None]:
        """Requested (fps, exposure seconds, gain factor); None: leave it."""
        s = self.settings
        prog = s.program
        if prog is not None:
            # Continuous(fps) without an exposure has exposure == its period: not a request
            exposure = None if abs(prog.exposure - prog.cycle) <= 1e-12 * prog.cycle else prog.exposure
            return prog.fps, exposure, prog.gain if prog.gain != 1 or "gain" in self._given else None
        return s.fps, s.exposure, s.gain if "gain" in self._given else None

    def _apply(self) -> None:
        """Write every setting to the camera's nodes and read back what it took."""
        s = self.settings
        self._write_if_present("AcquisitionMode", "Continuous", "acquisition mode")
        # pixel format
        pf = self._first_node(("PixelFormat",), "pixel format")
        try:
            self.pixel_format = choose_format(tuple(pf.symbolics), s.layout, s.dtype,
                                              layout_given="layout" in self._given,
                                              dtype_given="dtype" in self._given, current=self._read("PixelFormat"))
        except UserError as exc:
            raise UserError(f"camera {self.label}: {exc}") from None
        if pf.value != self.pixel_format:
            self._write(pf, self.pixel_format, "pixel format")
        # size and region of interest: offsets to 0 first, so that Width/Height may grow
        if s.roi is not None or s.width is not None or s.height is not None:
            x, y, w, h = s.roi if s.roi is not None else (0, 0, s.width, s.height)
            for name, v in (("OffsetX", x), ("OffsetY", y)):
                if self._node(name) is None and v:
                    raise UserError(f"camera {self.label} has no {name} node; cannot set the roi")
                self._write_if_present(name, 0, "roi")
            if w is not None:
                self._write(self._first_node(("Width",), "width"), w, "width")
            if h is not None:
                self._write(self._first_node(("Height",), "height"), h, "height")
            for name, v in (("OffsetX", x), ("OffsetY", y)):
                if v:
                    self._write(self._node(name), v, "roi")
        self._apply_trigger()
        fps, exposure, gain = self._targets()
        # a shorter exposure first frees a faster frame rate; a longer one may need the slower rate first
        if exposure is not None and (self._exposure_now() or 0.0) < exposure:
            self._set_fps(fps)
            self._set_exposure(exposure)
        else:
            self._set_exposure(exposure)
            self._set_fps(fps)
        if gain is not None:
            self._set_gain(gain)
        self._applied = True

    def _apply_trigger(self) -> None:
        trigger = self.settings.trigger
        if trigger == "free":
            self._write_if_present("TriggerMode", "Off", "trigger")
            return
        mode = self._first_node(("TriggerMode",), "trigger")
        sel = self._node("TriggerSelector")
        if sel is not None and "FrameStart" in sel.symbolics:
            self._write(sel, "FrameStart", "trigger")
        source = "Software" if trigger == "software" else self.trigger_source
        self._write(self._first_node(("TriggerSource",), "trigger"), source, "trigger")
        self._write(mode, "On", "trigger")
        if trigger == "software":
            self._first_node(("TriggerSoftware",), "software trigger")

    def _set_fps(self, fps: float | None) -> None:
        if fps is None:
            return
        node = self._first_node(("AcquisitionFrameRate", "AcquisitionFrameRateAbs"), "frame rate")
        for enable in ("AcquisitionFrameRateEnable", "AcquisitionFrameRateEnabled"):
            self._write_if_present(enable, True, "frame rate")
        self._write(node, float(fps), "frame rate")

    def _exposure_node(self, required: bool):
        return self._first_node(("ExposureTime", "ExposureTimeAbs"), "exposure", required)

    def _exposure_scale(self, node) -> float:
        unit = node.unit.strip()
        if unit not in _EXPOSURE_UNITS:
            raise UserError(f"camera {self.label}'s {node.node.name} is in {unit!r}, not a unit of time")
        return _EXPOSURE_UNITS[unit]

    def _exposure_now(self) -> float | None:
        """The exposure the camera reports now, seconds (None: no node)."""
        node = self._exposure_node(required=False)
        if node is None:
            return None
        try:
            return float(node.value) * self._exposure_scale(node)
        except self._errors:
            return None

    def _set_exposure(self, exposure: float | None) -> None:
        if exposure is None:
            return
        node = self._exposure_node(required=True)
        self._write_if_present("ExposureAuto", "Off", "exposure")
        self._write(node, exposure / self._exposure_scale(node), "exposure")

    def _gain_now(self) -> float | None:
        """The camera's gain as a factor (None: no Gain node, or not in dB/x)."""
        node = self._node("Gain")
        if node is None:
            return None
        unit = node.unit.strip()
        try:
            v = float(node.value)
        except self._errors:
            return None
        if unit in ("dB", ""):
            return 10.0 ** (v / 20.0)
        return v if unit in _FACTOR_UNITS else None

    def _set_gain(self, gain: float) -> None:
        if gain == 1 and self._node("Gain") is None:
            return  # a camera without gain control is at unity gain
        node = self._first_node(("Gain",), "gain")
        self._write_if_present("GainAuto", "Off", "gain")
        unit = node.unit.strip()
        if unit in ("dB", ""):
            self._write(node, 20.0 * math.log10(gain), "gain (dB)")
        elif unit in _FACTOR_UNITS:
            self._write(node, float(gain), "gain")
        else:
            raise UserError(f"camera {self.label}'s Gain is in {unit!r}, neither dB nor a factor; cannot set the gain")

    # -- life cycle ------------------------------------------------------------
    def _start(self) -> StreamHeader:
        self._open()
        if not self._applied:
            self._apply()
        fmt = self.pixel_format
        layout, _, bits, _ = _FORMATS[fmt]
        dtype = _dtype_of(fmt, self.settings.dtype)
        self._fps_rb = self._read("AcquisitionFrameRate") or self._read("AcquisitionFrameRateAbs")
        self._fps_rb = float(self._fps_rb) if self._fps_rb else self._targets()[0]
        self._exposure_rb = self._exposure_now()
        self._gain_rb = self._gain_now()
        period = 1.0 / self._fps_rb if self._fps_rb else None
        meta: dict[str, Any] = {
            "driver": "genicam",
            "camera": dict(self.device_info),
            "pixel_format": fmt,
            "timestamps": "the buffers' device timestamps relative to the first frame "
                          "(frames tagged clock=host: host arrival time)",
            "genicam": {"ExposureTime_s": self._exposure_rb, "gain": self._gain_rb,
                        "AcquisitionFrameRate": self._fps_rb, "trigger": self.settings.trigger,
                        "ExposureAuto": self._read("ExposureAuto"), "GainAuto": self._read("GainAuto")},
        }
        if self._exposure_rb is None:
            meta["exposure_assumed"] = True
        header = StreamHeader(
            width=int(self._read("Width")), height=int(self._read("Height")),
            channels=3 if layout == "rgb" else 1, dtype=dtype, layout=layout, fps=self._fps_rb,
            white_level=1.0 if dtype == "float32" else float(2**bits - 1), metadata=meta)
        self._period = period
        if self.timeout is not None:
            self._fetch_timeout = float(self.timeout)
        elif self.settings.trigger == "external":
            self._fetch_timeout = 10.0
        else:
            self._fetch_timeout = 2.0 + 3.0 * ((period or 0.0) + (self._exposure_rb or 0.0))
        self.dropped = 0
        try:
            self._ia.start()
        except self._errors as exc:
            self._close()
            raise UserError(f"camera {self.label} cannot start acquiring: {_first_line(exc)}") from None
        return header

    def _frames(self) -> Iterator[Frame]:
        header = self.header
        software = self.settings.trigger == "software"
        index = 0
        t0 = None
        clock = None
        t_prev = None
        fid_prev = None
        while self._ia is not None:
            if software:
                try:
                    self._nm.get_node("TriggerSoftware").execute()
                except self._errors as exc:
                    raise UserError(f"camera {self.label} refused TriggerSoftware: {_first_line(exc)}") from None
            try:
                buffer = self._ia.fetch(timeout=self._fetch_timeout)
            except self._timeout_error:
                raise UserError(f"camera {self.label} delivered no frame within {self._fetch_timeout:g} s "
                                "(option timeout=)") from None
            arrival = time.monotonic_ns()
            if buffer is None:  # harvesters re-queued an unusable buffer itself
                continue
            with buffer:  # re-queues the buffer however we leave
                data = self._copy(buffer.payload.components[0], header)
                stamp = self._device_time(buffer)
                fid = self._get(lambda b=buffer: int(b.module.frame_id))
                exposure = self._chunk_exposure()
            tags: dict[str, Any] = {}
            if clock is None:
                clock = "device" if stamp is not None else "host"
            if clock == "host":
                stamp = (arrival, 1_000_000_000)
                tags["clock"] = "host"
            if stamp is None:
                t = None
            else:
                ticks, freq = stamp
                if t0 is None:
                    t0 = ticks
                t = (ticks - t0) / freq
            if t_prev is not None and (t is None or not t > t_prev):
                t = t_prev + (self._period or 0.0)
                tags["timestamp_estimated"] = True
            elif t is None:
                t = 0.0
            t_prev = t
            if fid is not None and fid_prev is not None and fid > fid_prev + 1:
                tags["dropped"] = fid - fid_prev - 1
                self.dropped += tags["dropped"]
            fid_prev = fid
            if exposure is None:
                exposure = self._exposure_rb if self._exposure_rb is not None else (self._period or 0.0)
            gain = self._gain_rb if self._gain_rb is not None else 1.0
            yield Frame(data, FrameMeta(index=index, t_start=t, t_end=t + exposure, gain=gain, tags=tags))
            index += 1

    def _get(self, f):
        try:
            return f()
        except self._errors:
            return None

    def _device_time(self, buffer) -> tuple[int, int] | None:
        """(ticks, ticks per second) of a buffer, or None without timestamps."""
        m = buffer.module
        ns = self._get(lambda: m.timestamp_ns)
        if ns:
            return int(ns), 1_000_000_000
        ticks = self._get(lambda: m.timestamp)
        if not ticks:
            return None
        freq = self._get(lambda: m.parent.parent.timestamp_frequency) or self._read("GevTimestampTickFrequency")
        return int(ticks), int(freq) if freq else 1_000_000_000

    def _chunk_exposure(self) -> float | None:
        """The exposure chunk data reports for the current buffer, seconds."""
        if not self._chunk_ok:
            return None
        v = self._read("ChunkExposureTime")
        if v is None:
            self._chunk_ok = False  # no chunk exposure on this camera: stop asking
            return None
        return float(v) * 1e-6

    def _copy(self, comp, header: StreamHeader) -> np.ndarray:
        """The component's pixels as a frame of ``header`` (a copy: the
        buffer goes back to the producer)."""
        w, h = int(comp.width), int(comp.height)
        if (w, h) != (header.width, header.height):
            raise UserError(f"camera {self.label} sent a {w}x{h} frame in a {header.width}x{header.height} stream")
        try:
            return to_frame(np.asarray(comp.data), w, h, self.pixel_format, header.dtype)
        except ValueError as exc:
            raise UserError(f"camera {self.label}: {exc}") from None

    def _stop(self) -> None:
        self._close()

    def stop(self) -> None:
        """Stop acquiring and release the camera and the producers (also
        when never started: ``configure`` opens the camera)."""
        super().stop()
        self._close()


def _release(ia, h) -> None:
    """Stop acquiring, release the camera and the producers (and their buffers)."""
    try:
        if ia is not None:
            try:
                if ia.is_acquiring():
                    ia.stop()
            finally:
                ia.destroy()
    finally:
        if h is not None:
            h.reset()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
