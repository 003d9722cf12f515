"""Start-up time of the commands: ``CMD --help``, median of 10 runs.

Goal: under 0.3 s for tv-info and tv-convert (numba, scipy, imageio and
imageio-ffmpeg are imported only when used). The ``python -c pass`` row is
the interpreter's own floor, measured in the same run.

    python bench/startup.py [--plot startup.png]
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import subprocess
import sys
import time

from _plot import add_plot_option, check, plot_bars

BIN = pathlib.Path(sys.executable).parent


def timed(cmd: list[str], n: int = 10) -> float:
    runs = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_plot_option(ap)
    a, _ = ap.parse_known_args()
    check(a.plot)
    print("# bench/startup.py: median wall time of 10 runs")
    print(f"{'command':28} {'seconds':>8}  goal")
    rows = []
    for label, cmd in (("python -c pass", [sys.executable, "-c", "pass"]),
                       ("python -c import numpy", [sys.executable, "-c", "import numpy"])):
        t = timed(cmd)
        rows.append((label, t, False))
        print(f"{label:28} {t:8.3f}")
    for name in ("tv-info", "tv-convert"):
        t = timed([str(BIN / name), "--help"])
        rows.append((name + " --help", t, True))
        print(f"{name + ' --help':28} {t:8.3f}  < 0.3 s {'ok' if t < 0.3 else 'MISSED'}")
    if a.plot:
        plot_bars(rows, "seconds, median of 10 runs (goal < 0.3 s)", a.plot,
                  "Start-up time: our commands beside the interpreter's floor", goal=0.3)


if __name__ == "__main__":
    main()
