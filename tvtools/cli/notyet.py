"""Entry points of the commands whose own issues have not landed yet.

Each says so on stderr and exits with status 2.
"""

from __future__ import annotations

import sys

_TOOLS = {
    "smear": "image-based motion blur for stop-motion footage",
}


def _not_yet(name: str) -> None:
    sys.stderr.write(f"tv-{name}: not implemented yet ({_TOOLS[name]})\n")
    sys.exit(2)


def smear() -> None:
    _not_yet("smear")
