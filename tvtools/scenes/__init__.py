"""Synthetic scenes with exact ground truth.

>>> from tvtools.scenes import get_scene, list_scenes
>>> scene = get_scene("square", fg_speed="12")          # strings as from --param work too
>>> frame = scene.exposure(0.0, 1 / 60)                 # (225, 320) time average, error <= 0.5/65535
>>> flow = scene.flow(0.0, 1 / 30)                      # (225, 320, 2) (dx, dy) px
>>> occ = scene.occlusion(0.0, 1 / 30)                  # .mask, .outside, .time

Every scene is a :class:`Scene`; see ``docs/SCENES.md`` for the
conventions (time in seconds, (row, column) arrays, linear intensity in
[0, 1], exposures as time averages), the exposure methods and their error
bounds. numpy and scipy are imported; the Numba kernels of the fast exposure
paths (:mod:`tvtools.scenes.rigid`, the droplets) only by the first exposure
that needs them.
"""

from __future__ import annotations

from . import analytic, droplets, moving, rotating, stopmotion  # noqa: F401  (registers the scenes)
from .base import HALF_LSB16, ExposureInfo, Occlusion, Scene, code_windows
from .params import REGISTRY, Param, SceneError, SceneInfo, parse_assignments, parse_duration


def list_scenes() -> list[SceneInfo]:
    """Every registered scene (name, one-line summary, typed parameters with defaults), by name."""
    return [REGISTRY[name].info() for name in sorted(REGISTRY)]


def scene_info(name: str) -> SceneInfo:
    """The :class:`SceneInfo` of one scene; :class:`SceneError` naming the known ones if unknown."""
    try:
        return REGISTRY[name].info()
    except KeyError:
        raise SceneError(f"unknown scene {name!r} (known: {', '.join(sorted(REGISTRY))})") from None


def get_scene(name: str, **params) -> Scene:
    """A scene by name.

    Parameters
    ----------
    name : str
        One of :func:`list_scenes`.
    **params
        Scene parameters, typed or as strings (``get_scene("fan", rps="12")``);
        ``size="256x240"`` is accepted for width and height.

    Raises
    ------
    SceneError
        Unknown scene or parameter, or a value that does not parse or is out of range.
    """
    scene_info(name)
    if "size" in params:
        size = params.pop("size")
        w, sep, h = str(size).lower().partition("x")
        if not sep or "width" in params or "height" in params:
            raise SceneError(f"size {size!r} is not WIDTHxHEIGHT (or clashes with width/height)")
        params["width"], params["height"] = w, h
    try:
        return REGISTRY[name](**params)
    except SceneError:
        raise
    except ValueError as exc:
        raise SceneError(f"scene {name}: {exc}") from None


__all__ = [
    "HALF_LSB16",
    "ExposureInfo",
    "Occlusion",
    "Param",
    "Scene",
    "SceneError",
    "SceneInfo",
    "code_windows",
    "get_scene",
    "list_scenes",
    "parse_assignments",
    "parse_duration",
    "scene_info",
]
