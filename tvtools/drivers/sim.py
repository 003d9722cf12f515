"""The ``sim`` driver: renders a synthetic scene through any program.

Each frame is the scene's exposure over exactly the open intervals of its
:class:`~tvtools.drivers.programs.Exposure` (closed form where the scene has
one, else adaptive supersampling to half a 16-bit LSB; see
``docs/SCENES.md``), then the :class:`~tvtools.drivers.sensor.Sensor` model
(photometry, colour sampling, noise, saturation, quantisation).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from tvtools.frames.errors import UserError
from tvtools.frames.model import Frame, FrameMeta

from .base import Camera
from .sensor import Sensor


@contextlib.contextmanager
def scene_errors():
    """Scene errors (ValueError subclasses, the scenes layer knows nothing of
    ours) become user errors."""
    from tvtools.scenes import SceneError

    try:
        yield
    except SceneError as exc:
        raise UserError(str(exc)) from None


def exposure_tags(e) -> dict[str, Any]:
    tags = dict(e.tags)
    if len(e.slots) > 1:  # the shutter closed inside the window: say when it was open
        tags["slots"] = [[a, b] for a, b in e.slots]
    return tags


class SimCamera(Camera):
    """Options: ``scene`` (name or a :class:`~tvtools.scenes.Scene`),
    ``params`` (scene parameters, strings accepted), ``read_noise``,
    ``full_well``, ``noise_seed``, ``black_level``, ``white_level``,
    ``reference_exposure`` (seconds; default the program's longest open
    time), ``tol`` (exposure error bound, default half a 16-bit LSB)."""

    name = "sim"
    programs = ("continuous", "alternate", "coded", "point", "box")

    def __init__(self, scene="grating", params: dict | None = None, read_noise: float = 0.0,
                 full_well: float | None = None, noise_seed: int = 0, black_level: float = 0.0,
                 white_level: float | None = None, reference_exposure: float | None = None,
                 tol: float | None = None, saturate: bool = True):
        super().__init__()
        self.scene_spec = scene
        self.scene_params = dict(params or {})
        self.sensor_opts = dict(read_noise=read_noise, full_well=full_well, seed=noise_seed,
                                black_level=black_level, white_level=white_level, saturate=saturate)
        self.reference_exposure = reference_exposure
        self.tol = tol

    def _make_scene(self):
        from tvtools.scenes import Scene, get_scene

        if isinstance(self.scene_spec, Scene):
            return self.scene_spec
        p = dict(self.scene_params)
        s = self.settings
        if s.width is not None:
            p["width"] = s.width
        if s.height is not None:
            p["height"] = s.height
        if s.roi is not None and (s.width is None or s.height is None):
            raise UserError("with an roi, give the sensor size (width and height) too")
        with scene_errors():
            return get_scene(str(self.scene_spec), **p)

    def _start(self):
        s = self.settings
        self.program = s.resolved_program()
        self.scene = self._make_scene()
        if s.roi is not None:
            x, y, w, h = s.roi
            if x < 0 or y < 0 or x + w > self.scene.width or y + h > self.scene.height:
                raise UserError(f"roi {w}x{h}+{x}+{y} lies outside the {self.scene.width}x{self.scene.height} sensor")
            self.size = (w, h)
        else:
            self.size = self.scene.size
        self.sensor = Sensor(layout=s.layout, dtype=s.dtype, **self.sensor_opts)
        with scene_errors():
            self.sensor.header(self.size[0], self.size[1], None, {})  # validates size vs layout
        self.t_ref = self.reference_exposure or self.program.longest_open_time()
        if not self.t_ref > 0:
            raise UserError("the reference exposure must be positive (a program with zero exposure "
                            "needs reference_exposure)")
        meta = {
            "source": {"driver": "sim", **self.scene.describe()},
            "program": self.program.describe(),
            "photometry": {"reference_exposure": self.t_ref,
                           "model": "gain * integral of L over the open shutter / reference_exposure"},
            "sensor": self.sensor.describe(),
        }
        if s.roi is not None:
            meta["roi"] = list(s.roi)
        return self.sensor.header(self.size[0], self.size[1], self.program.nominal_fps(), meta)

    def _frames(self) -> Iterator[Frame]:
        n = 0
        k = 0
        roi = self.settings.roi
        kw = {} if self.tol is None else {"tol": self.tol}
        while True:
            for e in self.program.exposures(k):
                with scene_errors():
                    img = self.scene.exposure_windows(e.slots, integral=True, roi=roi, **kw)
                signal = self.sensor.sample_colour(img) * (e.gain / self.t_ref)
                data = self.sensor.capture(signal, e.gain)
                yield Frame(data, FrameMeta(index=n, t_start=e.t_start, t_end=e.t_end, gain=e.gain,
                                            camera_id=e.camera_id, tags=exposure_tags(e)))
                n += 1
            k += 1
