"""Start-up time of the commands: ``CMD --help``, median of 10 runs.

Goal: under 0.3 s for tv-info and tv-convert (numba, scipy, imageio and
imageio-ffmpeg are imported only when used). The ``python -c pass`` row is
the interpreter's own floor, measured in the same run.

    python bench/startup.py
"""

from __future__ import annotations

import pathlib
import statistics
import subprocess
import sys
import time

BIN = pathlib.Path(sys.executable).parent


def timed(cmd: list[str], n: int = 10) -> float:
    runs = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    print("# bench/startup.py: median wall time of 10 runs")
    print(f"{'command':28} {'seconds':>8}  goal")
    print(f"{'python -c pass':28} {timed([sys.executable, '-c', 'pass']):8.3f}")
    print(f"{'python -c import numpy':28} {timed([sys.executable, '-c', 'import numpy']):8.3f}")
    for name in ("tv-info", "tv-convert"):
        t = timed([str(BIN / name), "--help"])
        print(f"{name + ' --help':28} {t:8.3f}  < 0.3 s {'ok' if t < 0.3 else 'MISSED'}")


if __name__ == "__main__":
    main()
