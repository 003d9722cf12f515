"""Temporal kernels: pre-filters m(u) and display reconstruction kernels r(u).

Conventions (000, Sec. 3): time is measured in **output frame periods** T,
relative to the output frame's sample time tau, ``u = (t - tau) / T``. An
output sample is

    c(tau) = integral of s(t) m((t - tau) / T) dt / T          (000 Eq. 3.2)

and a display shows ``s~(t) = sum_k c_k r((t - tau_k) / T)`` (Eq. 3.3).
Every pre-filter is normalised to ``integral m(u) du = 1`` (a static scene
keeps its brightness); display kernels are used as defined (B-splines and the
transient kernel integrate to 1 and form a partition of unity).

A :class:`Kernel` knows its support ``[lo, hi]`` and its *knots* (points where
it or a derivative jumps). Between knots it is smooth, and its integral over
any interval -- the exposure-aware weight of an input frame -- is computed
piece by piece with Gauss-Legendre quadrature (``NODES`` nodes per piece:
exact for the piecewise polynomials box, triangle, B-splines, Mitchell and
piecewise-linear custom kernels; for the smooth kernels the pieces are cut
short enough, relative to the kernel's own length scale, that the error is
below 1e-13).

Least-squares optimal pre-filters (``optimal``) are the duals of a display
kernel in Unser's sense, computed from the Gram system of the shifted basis
(:func:`dual_kernel`; method in ``docs/PREFILTER.md``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from tvtools.frames.errors import UserError

#: Gauss-Legendre nodes per smooth piece (exact for polynomials of degree <= 15).
NODES = 8
_GL_X, _GL_W = np.polynomial.legendre.leggauss(NODES)
_GL_T = 0.5 * (_GL_X + 1.0)  # nodes on [0, 1]
_GL_W2 = 0.5 * _GL_W  # weights on [0, 1]


class KernelError(UserError):
    """A kernel or display specification the user got wrong."""


@dataclass
class Kernel:
    """A temporal kernel on ``[lo, hi]`` (output periods), zero outside.

    Parameters
    ----------
    name : str
        Kernel family (``"mitchell"``...).
    func : callable
        Vectorised ``m(u)`` for u inside the support (values outside are
        ignored: the kernel is zero there).
    lo, hi : float
        Support, in output periods relative to the output's sample time.
    knots : sequence of float
        Points inside ``[lo, hi]`` where m or a derivative is discontinuous.
    params : dict
        The parameters it was built from (for metadata and ``describe``).
    delta : bool
        The point kernel: a unit impulse at u = 0 (``func`` unused).
    scale : float
        Length scale of the smooth parts: pieces are cut to at most
        ``scale / 2`` (and at most 0.25) so quadrature converges.
    """

    name: str
    func: Callable[[np.ndarray], np.ndarray] | None
    lo: float
    hi: float
    knots: tuple[float, ...] = ()
    params: dict[str, Any] = field(default_factory=dict)
    delta: bool = False
    scale: float = 1.0
    polynomial: bool = False
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.lo, self.hi = float(self.lo), float(self.hi)
        if not (math.isfinite(self.lo) and math.isfinite(self.hi)) or self.hi < self.lo:
            raise KernelError(f"kernel {self.name}: bad support [{self.lo}, {self.hi}]")
        if self.delta:
            self._knots = np.array([0.0, 0.0])
            self._cum = np.array([0.0, 1.0])
            return
        if self.hi == self.lo:
            raise KernelError(f"kernel {self.name}: empty support")
        ks = [self.lo, self.hi] + [float(k) for k in self.knots if self.lo < k < self.hi]
        ks = np.unique(np.array(ks, float))
        if not self.polynomial:  # subdivide smooth pieces
            step = min(0.25, self.scale / 2.0)
            fine = []
            for a, b in zip(ks[:-1], ks[1:], strict=True):
                n = max(1, int(math.ceil((b - a) / step - 1e-9)))
                fine.append(np.linspace(a, b, n + 1)[:-1])
            fine.append(ks[-1:])
            ks = np.concatenate(fine)
        self._knots = ks
        a, b = ks[:-1], ks[1:]
        h = b - a
        x = a[:, None] + h[:, None] * _GL_T[None, :]
        piece = (self._eval(x) @ _GL_W2) * h
        self._cum = np.concatenate([[0.0], np.cumsum(piece)])

    # -- evaluation -----------------------------------------------------
    def _eval(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(self.func(u), dtype=np.float64)

    def __call__(self, u) -> np.ndarray:
        """m(u), zero outside the support (the point kernel returns 0 everywhere: it is a distribution)."""
        u = np.asarray(u, dtype=np.float64)
        if self.delta:
            return np.zeros_like(u)
        inside = (u >= self.lo) & (u <= self.hi)
        out = np.zeros_like(u)
        if inside.any():
            out[inside] = self._eval(u[inside])
        return out

    def primitive(self, u) -> np.ndarray:
        """M(u) = integral of m from lo to u (vectorised). For the point
        kernel M is the unit step ``u > 0``, so a half-open exposure window
        ``[a, b)`` gets weight 1 exactly when it contains the sample time."""
        u = np.asarray(u, dtype=np.float64)
        if self.delta:
            return (u > 0).astype(np.float64)
        uc = np.clip(u, self.lo, self.hi)
        ks = self._knots
        j = np.clip(np.searchsorted(ks, uc, side="right") - 1, 0, len(ks) - 2)
        k0 = ks[j]
        h = uc - k0
        flat = h.reshape(-1)
        base = k0.reshape(-1)
        x = base[:, None] + flat[:, None] * _GL_T[None, :]
        part = (self._eval(x) @ _GL_W2) * flat
        return (self._cum[j].reshape(-1) + part).reshape(u.shape)

    def integrate(self, a, b) -> np.ndarray:
        """Integral of m over [a, b] (arrays, output periods)."""
        return self.primitive(b) - self.primitive(a)

    @property
    def total(self) -> float:
        """Integral over the whole support."""
        return float(self._cum[-1])

    @property
    def support(self) -> tuple[float, float]:
        return self.lo, self.hi

    def l1(self) -> float:
        """Integral of |m| (1 for non-negative normalised kernels; more where
        there are negative lobes). Dense midpoint rule on each piece."""
        if self.delta:
            return 1.0
        total = 0.0
        for a, b in zip(self._knots[:-1], self._knots[1:], strict=True):
            n = 64
            x = a + (b - a) * (np.arange(n) + 0.5) / n
            total += float(np.abs(self._eval(x)).sum() * (b - a) / n)
        return total

    def has_negative_lobes(self) -> bool:
        if self.delta:
            return False
        u = np.linspace(self.lo, self.hi, 4001)[1:-1]
        return bool((self(u) < -1e-12 * np.abs(self(u)).max()).any())

    def normalised(self) -> Kernel:
        """The same shape scaled to integral 1."""
        if self.delta:
            return self
        tot = self.total
        if not abs(tot) > 1e-12:
            raise KernelError(f"kernel {self.name} integrates to {tot:g}; it cannot be normalised")
        f = self.func
        k = Kernel(self.name, lambda u: f(u) / tot, self.lo, self.hi, tuple(self._knots[1:-1]), dict(self.params),
                   scale=self.scale, polynomial=True, info=dict(self.info))
        k._knots = self._knots.copy()
        k._cum = self._cum / tot
        return k

    def describe(self) -> dict[str, Any]:
        d = {"name": self.name, "params": {k: (v if isinstance(v, (int, float, str)) else str(v))
                                           for k, v in self.params.items()},
             "support": [self.lo, self.hi]}
        d.update(self.info)
        return d

    def spec(self) -> str:
        if not self.params:
            return self.name
        return self.name + ":" + ",".join(f"{k}={v:.10g}" if isinstance(v, float) else f"{k}={v}"
                                          for k, v in self.params.items())

    def samples(self, n: int = 401) -> tuple[np.ndarray, np.ndarray]:
        """(u, m(u)) on a regular grid over the support (for plots and --print-kernel)."""
        if self.delta:
            return np.array([0.0]), np.array([np.inf])
        u = np.linspace(self.lo, self.hi, n)
        return u, self(u)


# -- spec parsing -----------------------------------------------------------

def _number(key: str, text: str, where: str) -> float:
    try:
        v = float(Fraction(text.strip())) if "/" in text else float(text)
    except (ValueError, ZeroDivisionError):
        raise KernelError(f"{where}: {key}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise KernelError(f"{where}: {key}={text!r} is not finite")
    return v


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    """``"name:k=v,k2=v2"`` -> (name, {k: v}). A bare value after the colon
    (``"gaussian:0.3"``) is the family's main parameter."""
    name, _, rest = spec.strip().partition(":")
    name = name.strip().lower()
    params: dict[str, str] = {}
    if rest.strip():
        for part in rest.split(","):
            if not part.strip():
                continue
            k, eq, v = part.partition("=")
            if not eq:
                params["_"] = k.strip()
            else:
                params[k.strip()] = v.strip()
    return name, params


def _take(params: dict[str, str], defaults: dict[str, Any], where: str, main: str | None = None) -> dict[str, Any]:
    p = dict(params)
    if "_" in p:
        if main is None:
            raise KernelError(f"{where}: give parameters as key=value")
        p[main] = p.pop("_")
    unknown = set(p) - set(defaults)
    if unknown:
        known = ", ".join(defaults) or "none"
        raise KernelError(f"{where}: unknown parameter(s) {', '.join(sorted(unknown))} (known: {known})")
    out = dict(defaults)
    for k, v in p.items():
        out[k] = v if isinstance(defaults[k], str) else _number(k, v, where)
    return out


def _positive(where: str, **vals: float) -> None:
    for k, v in vals.items():
        if not v > 0:
            raise KernelError(f"{where}: {k} must be positive, got {v:g}")


# -- kernel families --------------------------------------------------------

def point() -> Kernel:
    """Point sampling: the input frame whose exposure holds the sample time."""
    return Kernel("point", None, 0.0, 0.0, delta=True)


def box(width: float = 1.0, name: str = "box") -> Kernel:
    """rect(u / w) / w: a shutter open for w output periods, centred on the sample time."""
    _positive(name, width=width)
    h = width / 2.0
    params = {} if name in ("halfbox", "fullbox") else {"width": width}
    return Kernel(name, lambda u: np.full(np.shape(u), 1.0 / width), -h, h, params=params, polynomial=True)


def triangle(width: float = 2.0) -> Kernel:
    """tri: (1 - |u| / h) / h on [-h, h], h = width / 2 (default width 2 T)."""
    _positive("triangle", width=width)
    h = width / 2.0
    return Kernel("triangle", lambda u: (1.0 - np.abs(u) / h) / h, -h, h, (0.0,), {"width": width}, polynomial=True)


def bspline_values(n: int, u: np.ndarray) -> np.ndarray:
    """Centred cardinal B-spline of degree n (support [-(n+1)/2, (n+1)/2]):
    beta^n(u) = 1/n! sum_k (-1)^k C(n+1, k) (u + (n+1)/2 - k)_+^n."""
    u = np.asarray(u, float)
    out = np.zeros_like(u)
    if n == 0:
        return np.where(np.abs(u) <= 0.5, 1.0, 0.0)
    half = (n + 1) / 2.0
    for k in range(n + 2):
        out += (-1) ** k * math.comb(n + 1, k) * np.clip(u + half - k, 0.0, None) ** n
    out /= math.factorial(n)
    return np.where(np.abs(u) <= half, np.clip(out, 0.0, None), 0.0)


def bspline(n: float = 3) -> Kernel:
    """B-spline of degree n (0: box, 1: linear/triangle of width 2, 3: cubic)."""
    if n != int(n) or not 0 <= n <= 9:
        raise KernelError(f"bspline: n must be an integer 0..9, got {n:g}")
    n = int(n)
    half = (n + 1) / 2.0
    knots = tuple(-half + k for k in range(1, n + 1))
    name = {0: "box", 1: "linear"}.get(n, "bspline")
    return Kernel(name, lambda u: bspline_values(n, u), -half, half, knots, {"n": n} if name == "bspline" else {},
                  polynomial=True)


def gaussian(sigma: float = 0.5, truncate: float = 4.0) -> Kernel:
    """exp(-u^2 / (2 sigma^2)) truncated at +-truncate * sigma (then normalised)."""
    _positive("gaussian", sigma=sigma, truncate=truncate)
    h = truncate * sigma
    k = Kernel("gaussian", lambda u: np.exp(-0.5 * (u / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi)), -h, h,
               params={"sigma": sigma, "truncate": truncate}, scale=sigma)
    return k


def mitchell_values(B: float, C: float, u: np.ndarray) -> np.ndarray:
    x = np.abs(np.asarray(u, float))
    x2, x3 = x * x, x * x * x
    inner = ((12 - 9 * B - 6 * C) * x3 + (-18 + 12 * B + 6 * C) * x2 + (6 - 2 * B)) / 6.0
    outer = ((-B - 6 * C) * x3 + (6 * B + 30 * C) * x2 + (-12 * B - 48 * C) * x + (8 * B + 24 * C)) / 6.0
    return np.where(x < 1, inner, np.where(x < 2, outer, 0.0))


def mitchell(B: float = 1 / 3, C: float = 1 / 3) -> Kernel:
    """Mitchell-Netravali cubic on [-2, 2] (4 output periods wide), defaults B = C = 1/3.
    Negative lobes for C > 0; integral 1 for every (B, C)."""
    return Kernel("mitchell", lambda u: mitchell_values(B, C, u), -2.0, 2.0, (-1.0, 0.0, 1.0),
                  {"B": B, "C": C}, polynomial=True)


def windowed_sinc(width: float = 6.0, window: str = "lanczos", name: str = "sinc") -> Kernel:
    """sinc(u) * window(u), |u| <= width / 2; window lanczos (sinc(2u / width)), hann or box."""
    _positive(name, width=width)
    h = width / 2.0
    if window == "lanczos":
        def win(u):
            return np.sinc(u / h)
    elif window == "hann":
        def win(u):
            return 0.5 * (1.0 + np.cos(np.pi * u / h))
    elif window == "box":
        def win(u):
            return np.ones_like(u)
    else:
        raise KernelError(f"{name}: window must be lanczos, hann or box, got {window!r}")
    return Kernel(name, lambda u: np.sinc(u) * win(u), -h, h, params={"width": width, "window": window}, scale=0.5)


def strobe(pulses: float = 4, width: float = 0.05, span: float = 1.0) -> Kernel:
    """``pulses`` short boxes of ``width`` each, evenly spread over ``span``
    output periods (centres at -span/2 + span (j + 1/2) / pulses): a
    stroboscope's multi-exposure, without touching the scene's light."""
    if pulses != int(pulses) or pulses < 1:
        raise KernelError(f"strobe: pulses must be a positive integer, got {pulses:g}")
    _positive("strobe", width=width, span=span)
    p = int(pulses)
    if width > span / p + 1e-12:
        raise KernelError(f"strobe: pulses of width {width:g} overlap (at most span/pulses = {span / p:g})")
    centres = -span / 2 + span * (np.arange(p) + 0.5) / p
    knots = tuple(np.concatenate([centres - width / 2, centres + width / 2]))

    def f(u):
        u = np.asarray(u, float)
        on = np.zeros(u.shape, bool)
        for c in centres:
            on |= np.abs(u - c) <= width / 2
        return np.where(on, 1.0 / (p * width), 0.0)

    lo, hi = centres[0] - width / 2, centres[-1] + width / 2
    return Kernel("strobe", f, lo, hi, knots, {"pulses": p, "width": width, "span": span}, polynomial=True)


def npr(width: float = 4.0, decay: float = 2.0, blur: float = 0.1) -> Kernel:
    """000's NPR afterglow: exp(u / decay) on [-width, 0] (the present
    weighted most, a trail of falling weight behind it), slightly blurred by a
    Gaussian of std ``blur`` (closed form with the normal CDF), normalised."""
    _positive("npr", width=width, decay=decay)
    if blur < 0:
        raise KernelError("npr: blur must be >= 0")
    params = {"width": width, "decay": decay, "blur": blur}
    if blur == 0:
        return Kernel("npr", lambda u: np.exp(u / decay), -width, 0.0, params=params, scale=decay)
    from scipy.special import ndtr

    s, d = blur, decay

    def f(u):
        mu = u + s * s / d
        return np.exp(u / d + s * s / (2 * d * d)) * (ndtr(-mu / s) - ndtr((-width - mu) / s))

    return Kernel("npr", f, -width - 6 * s, 6 * s, (-width, 0.0), params, scale=min(s, decay))


def transient(alpha: float = 5.0) -> Kernel:
    """000 Eq. 3.6, a display with a first-order (capacitor-like) response:
    1 - exp(-alpha (u + 1)) on [-1, 0) (charging towards the sample) and
    exp(-alpha u) on [0, 1) (decaying while the next one charges). Asymmetric;
    integral 1 and a partition of unity for every alpha."""
    _positive("transient", alpha=alpha)

    def f(u):
        u = np.asarray(u, float)
        return np.where(u < 0, 1.0 - np.exp(-alpha * (u + 1.0)), np.exp(-alpha * u))

    return Kernel("transient", f, -1.0, 1.0, (0.0,), {"alpha": alpha}, scale=min(1.0, 2.0 / alpha))


def custom(file: str | None = None, width: float | None = None, interp: str = "linear",
           offset: float = 0.0) -> Kernel:
    """Kernel samples from a file.

    * text/CSV with one column: values in time order (earliest first),
      spread over ``[offset - width/2, offset + width/2]`` (``width``
      required): ``interp=linear`` puts them at equally spaced points from
      end to end and interpolates linearly; ``interp=step`` makes them equal
      bins (what ffmpeg ``tmix`` weights are, one bin per input frame).
    * two columns ``u m`` (u in output periods, increasing): piecewise linear.
    * ``.npz`` with arrays ``u`` (or ``t``) and ``m`` (or ``values``); a lone
      ``m`` behaves like one column.
    """
    if not file:
        raise KernelError("custom: give file=PATH")
    if interp not in ("linear", "step"):
        raise KernelError(f"custom: interp must be linear or step, got {interp!r}")
    if not os.path.isfile(file):
        raise KernelError(f"custom: {file}: no such file")
    u = None
    try:
        if file.endswith(".npz"):
            with np.load(file) as z:
                keys = set(z.files)
                m = np.asarray(z["m"] if "m" in keys else z["values"], float).ravel()
                uk = "u" if "u" in keys else ("t" if "t" in keys else None)
                if uk:
                    u = np.asarray(z[uk], float).ravel()
        else:
            rows = []
            with open(file, encoding="utf-8") as fh:
                for line in fh:
                    line = line.split("#")[0].replace(",", " ").replace(";", " ").strip()
                    if line:
                        rows.append([float(x) for x in line.split()])
            if not rows or len({len(r) for r in rows}) != 1 or len(rows[0]) not in (1, 2):
                raise ValueError("need one or two columns, the same on every line")
            arr = np.array(rows, float)
            if arr.shape[1] == 2:
                u, m = arr[:, 0], arr[:, 1]
            else:
                m = arr[:, 0]
    except (ValueError, KeyError, OSError) as exc:
        raise KernelError(f"custom: cannot read kernel samples from {file}: {exc}") from None
    if m.size < 1 or not np.isfinite(m).all() or (u is not None and not np.isfinite(u).all()):
        raise KernelError(f"custom: {file} holds no usable (finite) samples")
    params = {"file": os.path.basename(file), "interp": interp}
    if u is not None:
        if u.shape != m.shape or u.size < 2 or not (np.diff(u) > 0).all():
            raise KernelError(f"custom: {file}: positions u must increase, one per value (at least two)")
        knots = tuple(u[1:-1])
        k = Kernel("custom", lambda x: np.interp(x, u, m), u[0], u[-1], knots, params, polynomial=True)
    else:
        if width is None:
            raise KernelError("custom: one column of values needs width=W (output periods)")
        _positive("custom", width=width)
        params.update(width=width, offset=offset)
        lo, hi = offset - width / 2, offset + width / 2
        n = m.size
        if interp == "step":
            edges = np.linspace(lo, hi, n + 1)

            def f(x):
                j = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, n - 1)
                return m[j]

            k = Kernel("custom", f, lo, hi, tuple(edges[1:-1]), params, polynomial=True)
        else:
            if n < 2:
                raise KernelError("custom: linear interpolation needs at least two values")
            pos = np.linspace(lo, hi, n)
            k = Kernel("custom", lambda x: np.interp(x, pos, m), lo, hi, tuple(pos[1:-1]), params, polynomial=True)
    if not abs(k.total) > 1e-12:
        raise KernelError(f"custom: the samples in {file} integrate to zero")
    return k


# -- displays and their duals ----------------------------------------------

DISPLAYS = ("box", "linear", "bspline", "transient", "sinc")


def parse_display(spec: str) -> Kernel:
    """A display's reconstruction kernel r(u): ``box`` (zero-order hold),
    ``linear`` (linear interpolation, the triangle of width 2), ``bspline:n=N``
    (degree N), ``transient:alpha=A`` (Eq. 3.6), ``sinc[:width=W]``."""
    name, params = parse_spec(spec)
    where = f"display {spec!r}"
    if name == "box":
        _take(params, {}, where)
        return bspline(0)
    if name == "linear":
        _take(params, {}, where)
        return bspline(1)
    if name == "bspline":
        return bspline(**_take(params, {"n": 3}, where, "n"))
    if name == "transient":
        return transient(**_take(params, {"alpha": 5.0}, where, "alpha"))
    if name == "sinc":
        p = _take(params, {"width": 24.0, "window": "lanczos"}, where, "width")
        return windowed_sinc(p["width"], p["window"])
    raise KernelError(f"unknown display {name!r} (known: box, linear, bspline:n=N, transient:alpha=A, sinc:width=W)")


def gram_sequence(r: Kernel) -> np.ndarray:
    """a[k] = integral r(u) r(u - k) du for k = 0 .. K (K = the last shift
    with overlapping supports), by Gauss-Legendre on the merged knots of the
    two factors (exact for piecewise-polynomial r)."""
    K = int(math.ceil(r.hi - r.lo - 1e-12))
    out = np.zeros(K + 1)
    for k in range(K + 1):
        lo, hi = max(r.lo, r.lo + k), min(r.hi, r.hi + k)
        if hi <= lo:
            continue
        ks = np.unique(np.concatenate([r._knots, r._knots + k]))
        ks = ks[(ks >= lo) & (ks <= hi)]
        ks = np.unique(np.concatenate([[lo, hi], ks]))
        step = 0.25 if r.polynomial else min(0.25, r.scale / 2)
        fine = []
        for a, b in zip(ks[:-1], ks[1:], strict=True):
            n = max(1, int(math.ceil((b - a) / step - 1e-9)))
            fine.append(np.linspace(a, b, n + 1)[:-1])
        fine.append(ks[-1:])
        ks = np.concatenate(fine)
        a, b = ks[:-1], ks[1:]
        x = a[:, None] + (b - a)[:, None] * _GL_T[None, :]
        out[k] = float(((r(x) * r(x - k)) @ _GL_W2 * (b - a)).sum())
    return out


def dual_kernel(r: Kernel, tol: float = 1e-5, size: int | None = None) -> Kernel:
    """The least-squares optimal pre-filter for display kernel r: the dual
    m(u) = sum_l b_l r(u - l), where b is the convolution inverse of the Gram
    sequence a[k] = <r, r(. - k)>, so that <m, r(. - k)> = delta_k and
    sum_k c_k r(t - k) with c_k = <s, m(. - k)> is the orthogonal (L2)
    projection of s onto span{r(. - k)} (Unser; 000 Eq. 3.5).

    b is the central column of the inverse of the (2L+1) x (2L+1) Toeplitz
    Gram matrix G_jk = a[|j - k|] (a finite section of the infinite system;
    L is doubled until b's ends fall below tol * 1e-3 relative). Terms with
    |b_l| < tol * |b_0| are dropped, the result normalised to integral 1.
    ``info`` records the Gram condition number and the symbol's range
    A(w) = a0 + 2 sum a_k cos(k w); a non-positive symbol means the shifts of
    r are not a Riesz basis and no stable dual exists (error)."""
    from scipy.linalg import solve_toeplitz

    _positive("optimal", tol=tol)
    a = gram_sequence(r)
    w = np.linspace(0, np.pi, 2049)
    symbol = a[0] + 2 * (a[1:, None] * np.cos(np.arange(1, a.size)[:, None] * w[None, :])).sum(axis=0)
    smin, smax = float(symbol.min()), float(symbol.max())
    if not smin > 1e-10 * smax:
        raise KernelError(f"display {r.spec()}: its shifts are not a stable basis (Gram symbol min {smin:.3g}, "
                          f"max {smax:.3g}); no least-squares dual exists")
    L = size or 32
    while True:
        col = np.zeros(2 * L + 1)
        col[: a.size] = a[: 2 * L + 1]
        e = np.zeros(2 * L + 1)
        e[L] = 1.0
        b = solve_toeplitz(col, e)
        if size or abs(b[0]) < tol * 1e-3 * abs(b[L]) or L >= 4096:
            break
        L *= 2
    cond = smax / smin
    keep = np.nonzero(np.abs(b) >= tol * abs(b[L]))[0]
    l0, l1 = int(keep.min()) - L, int(keep.max()) - L
    coef = b[l0 + L: l1 + L + 1]
    shifts = np.arange(l0, l1 + 1)
    dropped = float(np.abs(b).sum() - np.abs(coef).sum())

    def f(u):
        u = np.asarray(u, float)
        out = np.zeros_like(u)
        for s, c in zip(shifts, coef, strict=True):
            out += c * r(u - s)
        return out

    knots = tuple(np.unique((r._knots[None, :] + shifts[:, None]).ravel()))
    k = Kernel("optimal", f, r.lo + l0, r.hi + l1, knots, {"display": r.spec(), "tol": tol},
               scale=r.scale, polynomial=r.polynomial,
               info={"gram": a.tolist(), "coefficients": coef.tolist(), "shifts": [l0, l1],
                     "condition": cond, "symbol_range": [smin, smax], "coefficients_dropped_l1": dropped})
    return k.normalised()


# -- the registry -----------------------------------------------------------

KERNELS = {
    "point": "point sampling (the frame holding the sample time)",
    "halfbox": "box of width T/2 (a camera with a 180-degree shutter)",
    "fullbox": "box of width T (a camera with a 360-degree shutter)",
    "box": "box:width=W (W output periods)",
    "triangle": "triangle:width=W (default 2)",
    "gaussian": "gaussian:sigma=S,truncate=4 (default sigma 0.5)",
    "mitchell": "mitchell:B=1/3,C=1/3 (4 output periods wide)",
    "sinc": "sinc:width=6,window=lanczos|hann|box (windowed sinc)",
    "strobe": "strobe:pulses=4,width=0.05,span=1",
    "npr": "npr:width=4,decay=2,blur=0.1 (exponential afterglow)",
    "bspline": "bspline:n=3 (B-spline of degree n)",
    "transient": "transient:alpha=5 (000 Eq. 3.6)",
    "custom": "custom:file=F[,width=W,interp=linear|step,offset=O]",
    "optimal": "optimal[:tol=1e-5]: least-squares dual of --display",
}


def parse_kernel(spec: str, display: str | Kernel | None = None) -> Kernel:
    """Build a pre-filter from ``NAME[:k=v,...]`` (times in output periods),
    normalised to integral 1. ``optimal`` needs ``display``."""
    name, params = parse_spec(spec)
    where = f"kernel {spec!r}"
    if name == "point":
        _take(params, {}, where)
        return point()
    if name in ("halfbox", "fullbox"):
        _take(params, {}, where)
        return box(0.5 if name == "halfbox" else 1.0, name=name)
    if name == "box":
        k = box(**_take(params, {"width": 1.0}, where, "width"))
    elif name == "triangle":
        k = triangle(**_take(params, {"width": 2.0}, where, "width"))
    elif name == "gaussian":
        k = gaussian(**_take(params, {"sigma": 0.5, "truncate": 4.0}, where, "sigma"))
    elif name == "mitchell":
        k = mitchell(**_take(params, {"B": 1 / 3, "C": 1 / 3}, where))
    elif name == "sinc":
        k = windowed_sinc(**_take(params, {"width": 6.0, "window": "lanczos"}, where, "width"))
    elif name == "strobe":
        k = strobe(**_take(params, {"pulses": 4, "width": 0.05, "span": 1.0}, where, "pulses"))
    elif name == "npr":
        k = npr(**_take(params, {"width": 4.0, "decay": 2.0, "blur": 0.1}, where))
    elif name == "bspline":
        k = bspline(**_take(params, {"n": 3}, where, "n"))
    elif name == "transient":
        k = transient(**_take(params, {"alpha": 5.0}, where, "alpha"))
    elif name == "linear":
        _take(params, {}, where)
        k = bspline(1)
    elif name == "custom":
        p = _take(params, {"file": "", "width": None, "interp": "linear", "offset": 0.0}, where, "file")
        k = custom(p["file"], p["width"], p["interp"], p["offset"])
    elif name == "optimal":
        p = _take(params, {"tol": 1e-5}, where, "tol")
        if display is None:
            raise KernelError("--kernel optimal needs --display (the display's reconstruction kernel)")
        r = parse_display(display) if isinstance(display, str) else display
        return dual_kernel(r, p["tol"])
    else:
        raise KernelError(f"unknown kernel {name!r} (known: {', '.join(KERNELS)})")
    return k.normalised()


def reconstruct(samples: np.ndarray, taus: np.ndarray, r: Kernel, t: np.ndarray, period: float) -> np.ndarray:
    """What a display with kernel r shows at times ``t`` (seconds):
    s~(t) = sum_k c_k r((t - tau_k) / T) (000 Eq. 3.3). ``samples`` has shape
    (K, ...) (one value or image per output frame), ``taus`` (K,) their
    sample times; returns (len(t), ...)."""
    samples = np.asarray(samples, float)
    t = np.asarray(t, float)
    out = np.zeros((t.size,) + samples.shape[1:])
    flat = samples.reshape(samples.shape[0], -1)
    o = out.reshape(t.size, -1)
    for k in range(samples.shape[0]):
        u = (t - taus[k]) / period
        wk = r(u)
        nz = np.nonzero(wk)[0]
        if nz.size:
            o[nz] += wk[nz, None] * flat[k][None, :]
    return out
