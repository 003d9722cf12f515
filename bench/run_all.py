"""Run every benchmark in bench/ (``make bench``), each printing its table.

Plots: ``python bench/run_all.py --plots DIR`` also passes ``--plot DIR/<name>.png`` to each
benchmark (``bench/io.py`` -> ``DIR/io.png``), which then writes its runtime-vs-error figure
(ours as filled stars or bars, the peers hollow or hatched; see bench/_plot.py). Plots need
matplotlib, the ``plot`` extra (``pip install 'tvtools[plot]'``); without it the run stops at
once with one line saying so. A benchmark without a ``--plot`` option runs without it (said so in
the output). Every other argument is passed to every benchmark unchanged.

    python bench/run_all.py [--plots bench-out/plots] [ARGS...]
"""

from __future__ import annotations

import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent


def split_plots(argv: list[str]) -> tuple[pathlib.Path | None, list[str]]:
    """(--plots DIR or None, the other arguments)."""
    rest, plots = [], None
    it = iter(argv)
    for arg in it:
        if arg == "--plots":
            try:
                plots = pathlib.Path(next(it))
            except StopIteration:
                raise SystemExit("run_all.py: --plots needs a folder") from None
        elif arg.startswith("--plots="):
            plots = pathlib.Path(arg.split("=", 1)[1])
        else:
            rest.append(arg)
    return plots, rest


def main() -> int:
    plots, rest = split_plots(sys.argv[1:])
    if plots is not None:
        sys.path.insert(0, str(HERE))
        from _plot import check

        check(plots)
        plots.mkdir(parents=True, exist_ok=True)
    failed = 0
    for script in sorted(HERE.glob("*.py")):
        if script.name.startswith("_") or script.name == "run_all.py":
            continue
        print(f"== {script.name}", flush=True)
        extra = []
        if plots is not None:
            if "--plot" in script.read_text() or "add_plot_option" in script.read_text():
                extra = ["--plot", str(plots / f"{script.stem}.png")]
            else:
                print(f"# {script.name} has no --plot option yet: no plot", flush=True)
        failed |= subprocess.call([sys.executable, str(script)] + rest + extra) != 0
    return failed


if __name__ == "__main__":
    sys.exit(main())
