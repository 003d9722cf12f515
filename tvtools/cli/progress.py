"""Progress on stderr for long work, only when stderr is a terminal."""

from __future__ import annotations

import sys
import time


class Progress:
    """``frames done, frames/s, ETA`` on one self-overwriting stderr line.

    Silent when stderr is not a terminal or ``quiet`` is set, so pipelines
    and logs stay clean. Updates at most every 0.2 s.
    """

    def __init__(self, total: int | None = None, label: str = "frames", quiet: bool = False, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = not quiet and hasattr(self.stream, "isatty") and self.stream.isatty()
        self.total = total
        self.label = label
        self.done = 0
        self._t0 = time.monotonic()
        self._last = 0.0

    def update(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.2:
            return
        self._last = now
        self._draw(now)

    def _draw(self, now: float) -> None:
        dt = max(now - self._t0, 1e-9)
        rate = self.done / dt
        text = f"{self.done}"
        if self.total:
            text += f"/{self.total} {self.label} ({100.0 * self.done / self.total:.0f}%)"
            if rate > 0:
                text += f", ETA {max(self.total - self.done, 0) / rate:.0f} s"
        else:
            text += f" {self.label}"
        text += f", {rate:.1f}/s"
        self.stream.write("\r" + text + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.done:
            self._draw(time.monotonic())
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
