"""Entry points of the commands whose own issues have not landed yet.

Each says so on stderr and exits with status 2; ``--help`` says the same.
"""

from __future__ import annotations

import sys

_TOOLS = {
    "prefilter": "temporal pre-filtering of high-speed video with overlapping kernels",
    "fourier": "per-pixel sliding temporal DFT: band power, dominant frequency, editing",
    "codedsr": "optimal coded sampling for temporal super-resolution",
    "aeiflow": "motion fields and occlusion timing from alternate exposure images",
    "smear": "image-based motion blur for stop-motion footage",
}


def _not_yet(name: str) -> None:
    sys.stderr.write(f"tv-{name}: not implemented yet ({_TOOLS[name]})\n")
    sys.exit(2)


def prefilter() -> None:
    _not_yet("prefilter")


def fourier() -> None:
    _not_yet("fourier")


def codedsr() -> None:
    _not_yet("codedsr")


def aeiflow() -> None:
    _not_yet("aeiflow")


def smear() -> None:
    _not_yet("smear")
