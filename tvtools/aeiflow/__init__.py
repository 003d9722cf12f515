"""tv-aeiflow's algorithms: motion fields and occlusion timing from
alternate exposure images (Sellent et al.), and two-frame TV-L1 optical
flow (Zach et al.) with the same solver.

>>> from tvtools.aeiflow import aei_flow, tvl1_flow        # doctest: +SKIP
>>> res = aei_flow(short1, long, short2, tau1=0.05, tau2=0.01)
>>> res.forward.shape, res.s.shape                          # (H, W, 2), (H, W)
>>> mid = res.interpolate(short1, short2, 0.5)              # Eq. 9
>>> flow = tvl1_flow(frame0, frame1)                        # (H, W, 2) (dx, dy) px

The names below are imported on first use, so ``import tvtools.aeiflow``
stays cheap (the command's ``--help`` does not load numpy's solvers or
numba).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "tvl1_flow": "api",
    "aei_flow": "api",
    "AEIFlow": "api",
    "InputError": "api",
    "gaps_from_meta": "api",
    "long_gain_from_meta": "api",
    "normalise": "api",
    "Params": "params",
    "AEI_PRESETS": "params",
    "TVL1_PRESETS": "params",
    "PRESET_NAMES": "params",
    "flow_to_colour": "colour",
    "flow_image": "colour",
    "colour_wheel": "colour",
    "interpolate": "morph",
    "morph_fields": "morph",
    "endpoint_error": "metrics",
    "angular_error": "metrics",
    "SolveInfo": "solver",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        mod = importlib.import_module(f".{_EXPORTS[name]}", __name__)
        value = getattr(mod, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return __all__
