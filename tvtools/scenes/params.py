"""Typed scene parameters and the scene registry.

Every scene declares its parameters as :class:`Param` records (name, kind,
default, help) so that a command line can list them and set them from
``--param key=value`` strings: :meth:`Param.parse` turns a string (or an
already typed value) into the declared type and checks its range.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

KINDS = ("int", "float", "bool", "str", "choice", "duration")

_TRUE = {"1", "true", "yes", "on", "y", "t"}
_FALSE = {"0", "false", "no", "off", "n", "f"}
_DURATION = re.compile(r"^\s*([-+0-9.eE/]+)\s*(s|ms|us|µs|ns)?\s*$")
_UNIT = {None: 1.0, "s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}


class SceneError(ValueError):
    """A bad scene name or parameter (one line, fit for a CLI error)."""


def parse_duration(value: Any) -> float:
    """Seconds from ``0.0333``, ``"33.3ms"``, ``"1/30"``, ``"1/30 s"``, ``"250us"``.

    A plain number is seconds. Raises :class:`SceneError` when unparsable.
    """
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    m = _DURATION.match(str(value))
    if not m:
        raise SceneError(f"{value!r} is not a duration (e.g. 0.02, 20ms, 1/30, 500us)")
    num, unit = m.groups()
    try:
        seconds = float(Fraction(num)) if "/" in num else float(num)
    except (ValueError, ZeroDivisionError):
        raise SceneError(f"{value!r} is not a duration (e.g. 0.02, 20ms, 1/30, 500us)") from None
    return seconds * _UNIT[unit]


@dataclass(frozen=True)
class Param:
    """One scene parameter.

    Parameters
    ----------
    name : str
        Keyword used by :func:`tvtools.scenes.get_scene` and ``--param``.
    kind : str
        ``"int"``, ``"float"``, ``"bool"``, ``"str"``, ``"choice"`` or
        ``"duration"`` (seconds; strings may carry ``s``/``ms``/``us``
        suffixes or be fractions such as ``1/30``).
    default : object
        Value used when the parameter is not given (already typed).
    help : str
        One line, with the unit.
    choices : tuple of str, optional
        Allowed values of a ``"choice"`` parameter.
    minimum, maximum : float, optional
        Inclusive bounds of numeric kinds.
    """

    name: str
    kind: str
    default: Any
    help: str
    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown parameter kind {self.kind!r}")

    def parse(self, value: Any) -> Any:
        """The typed, range-checked value of ``value`` (a string or a value)."""
        where = f"parameter {self.name}"
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            s = str(value).strip().lower()
            if s in _TRUE:
                return True
            if s in _FALSE:
                return False
            raise SceneError(f"{where}: {value!r} is not a boolean (true/false, 1/0, yes/no)")
        if self.kind in ("str", "choice"):
            s = str(value).strip()
            if self.kind == "choice" and s not in (self.choices or ()):
                raise SceneError(f"{where}: {s!r} is not one of {', '.join(self.choices or ())}")
            return s
        if self.kind == "duration":
            try:
                v = parse_duration(value)
            except SceneError as exc:
                raise SceneError(f"{where}: {exc}") from None
        elif self.kind == "int":
            try:
                f = float(value) if isinstance(value, str) else value
                v = int(f)
                if v != f:
                    raise ValueError
            except (TypeError, ValueError):
                raise SceneError(f"{where}: {value!r} is not an integer") from None
        else:
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise SceneError(f"{where}: {value!r} is not a number") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise SceneError(f"{where}: {value!r} is not finite")
        if self.minimum is not None and v < self.minimum:
            raise SceneError(f"{where}: {v} is below the minimum {self.minimum}")
        if self.maximum is not None and v > self.maximum:
            raise SceneError(f"{where}: {v} is above the maximum {self.maximum}")
        return v

    def describe(self) -> str:
        """``name=default (kind): help`` for listings."""
        extra = f" [{'|'.join(self.choices)}]" if self.choices else ""
        return f"{self.name}={self.default} ({self.kind}{extra}): {self.help}"


def parse_assignments(items) -> dict[str, str]:
    """``["speed=200", "seed=3"]`` -> ``{"speed": "200", "seed": "3"}`` (values stay strings).

    Also accepts one comma-separated string (``"speed=200,seed=3"``); values
    containing commas are not supported in that form.
    """
    if isinstance(items, str):
        items = [s for s in items.split(",") if s.strip()]
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise SceneError(f"{item!r} is not key=value")
        out[key.strip()] = value.strip()
    return out


@dataclass(frozen=True)
class SceneInfo:
    """What :func:`list_scenes` says about one scene."""

    name: str
    summary: str
    params: tuple[Param, ...]

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)


#: name -> Scene subclass, filled by :func:`register`.
REGISTRY: dict[str, type] = {}


def register(cls):
    """Class decorator: add a Scene subclass to the registry under ``cls.name``."""
    if not cls.name or cls.name in REGISTRY:
        raise ValueError(f"scene name {cls.name!r} is empty or taken")
    REGISTRY[cls.name] = cls
    return cls
