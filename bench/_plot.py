"""Plots for the benchmarks: runtime against error, ours beside the peers (``--plot FILE.png``).

The small API every ``bench/*.py`` uses (matplotlib is imported only when a plot is written; it is
the ``plot`` extra: ``pip install 'tvtools[plot]'``; without it, :func:`check` ends the benchmark
with one clear line before any work is done)::

    from _plot import Point, add_plot_option, check, plot_runtime_vs_error, plot_bars, plot_panels

    add_plot_option(parser)                     # --plot FILE.png
    args = parser.parse_args(); check(args.plot)    # fail early if matplotlib is missing
    rows = [Point("ours, balanced", 0.21, 0.35, ours=True), Point("OpenCV DualTVL1", 0.80, 0.41)]
    plot_runtime_vs_error(rows, "seconds per field", "mean endpoint error (px)", args.plot,
                          title="tv-aeiflow on square")

* :class:`Point` ``(label, x, y, ours=False, group=None)``: one method. ``x`` is usually a runtime
  (seconds; or a rate, with ``xlabel`` saying so), ``y`` an error. Tuples
  ``(label, x, y[, ours[, group]])`` are accepted too.
* :func:`plot_runtime_vs_error`: a scatter on log-log axes (``logx``/``logy`` to change),
  ours as filled stars, peers as hollow circles, each point labelled; ``group`` (a scene, a
  size...) picks the colour, with a legend.
* :func:`plot_bars`: horizontal bars for figures without an error axis (throughput, start-up
  time): rows ``(label, value, ours=False, group=None)``, ours filled, peers hatched.
* :func:`plot_panels`: several of the above side by side in one PNG
  (``[scatter_panel(...), bars_panel(...)]``).

Points with a non-finite or (on a log axis) non-positive coordinate are left out and counted in
the panel's corner, never silently dropped. The PNG is written at 120 dpi; the folder is created.
"""

from __future__ import annotations

import math
import pathlib
import sys
import textwrap
from dataclasses import dataclass
from typing import Any, NamedTuple

MISSING = ("--plot needs matplotlib, the 'plot' extra: pip install 'tvtools[plot]' "
           "(or pip install matplotlib)")


class Point(NamedTuple):
    """One method in a scatter (``x``: runtime or rate; ``y``: error) or one bar (``x`` only)."""

    label: str
    x: float
    y: float = math.nan
    ours: bool = False
    group: str | None = None


@dataclass
class Panel:
    kind: str  # "scatter" or "bars"
    rows: list[Point]
    xlabel: str
    ylabel: str = ""
    title: str = ""
    logx: bool = True
    logy: bool = True
    goal: float | None = None  # bars: a vertical line at this value


def add_plot_option(parser) -> None:
    """Add ``--plot FILE.png`` to an argparse parser."""
    parser.add_argument("--plot", metavar="FILE.png", default=None,
                        help="also write the runtime-vs-error plot as PNG (needs matplotlib: the plot extra)")


def check(path) -> None:
    """With a plot asked for, end the program now (exit 2, one line) if matplotlib is missing."""
    if path is None:
        return
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print(f"{pathlib.Path(sys.argv[0]).name}: {MISSING}", file=sys.stderr)
        raise SystemExit(2) from None


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise SystemExit(MISSING) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _points(rows) -> list[Point]:
    out = []
    for r in rows:
        if isinstance(r, Point):
            out.append(r)
        elif isinstance(r, dict):
            out.append(Point(**r))
        else:
            out.append(Point(*r))
    return out


def _bars_points(rows) -> list[Point]:
    """Bar rows are (label, value[, ours[, group]]): value goes to x."""
    out = []
    for r in rows:
        if isinstance(r, Point):
            out.append(r)
        elif isinstance(r, dict):
            out.append(Point(**r))
        else:
            label, value, *rest = r
            out.append(Point(label, value, math.nan, *rest))
    return out


def scatter_panel(rows, xlabel: str, ylabel: str, title: str = "", *, logx: bool = True,
                  logy: bool = True) -> Panel:
    return Panel("scatter", _points(rows), xlabel, ylabel, title, logx, logy)


def bars_panel(rows, xlabel: str, title: str = "", *, log: bool = False, goal: float | None = None) -> Panel:
    return Panel("bars", _bars_points(rows), xlabel, "", title, log, False, goal)


def _log_axis(axis, set_scale, values) -> None:
    """Log scale; over more than a decade, labels on the decades only (no crowded minor labels)."""
    from matplotlib.ticker import LogLocator, NullFormatter

    set_scale("log")
    values = [v for v in values if v > 0]
    if values and max(values) / min(values) >= 10:
        axis.set_major_locator(LogLocator(base=10, numticks=12))
        axis.set_minor_formatter(NullFormatter())


def _wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(text, width)) if text else ""


def _ok(v: float, log: bool) -> bool:
    return v is not None and math.isfinite(v) and (v > 0 or not log)


def _colours(groups: list[str | None]) -> dict[str | None, Any]:
    names = list(dict.fromkeys(groups))
    palette = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
               "tab:gray", "tab:olive", "tab:cyan"]
    return {g: palette[i % len(palette)] for i, g in enumerate(names)}


def _note_left_out(ax, n: int) -> None:
    if n:
        ax.text(0.99, 0.01, f"{n} point{'s' if n > 1 else ''} not drawable (non-finite or <= 0 on a log axis)",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=7, color="0.4")


def _draw_scatter(ax, p: Panel) -> None:
    keep = [r for r in p.rows if _ok(r.x, p.logx) and _ok(r.y, p.logy)]
    colours = _colours([r.group for r in keep])
    many = len(keep) > 40
    for r in keep:
        c = colours[r.group]
        if r.ours:
            ax.scatter(r.x, r.y, marker="*", s=140, color=c, edgecolor="black", linewidth=0.6, zorder=3)
        else:
            ax.scatter(r.x, r.y, marker="o", s=45, facecolor="none", edgecolor=c, linewidth=1.4, zorder=2)
        if not many:
            ax.annotate(r.label, (r.x, r.y), xytext=(4, 3), textcoords="offset points", fontsize=7,
                        fontweight="bold" if r.ours else "normal")
    if p.logx:
        _log_axis(ax.xaxis, ax.set_xscale, [r.x for r in keep])
    if p.logy:
        _log_axis(ax.yaxis, ax.set_yscale, [r.y for r in keep])
    ax.set_xlabel(_wrap(p.xlabel, 70))
    ax.set_ylabel(_wrap(p.ylabel, 45))
    ax.grid(True, which="both", alpha=0.3)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker="*", linestyle="", markersize=11, color="0.3", markeredgecolor="black",
                      label="ours"),
               Line2D([], [], marker="o", linestyle="", markersize=7, markerfacecolor="none",
                      markeredgecolor="0.3", label="peer")]
    handles += [Line2D([], [], marker="s", linestyle="", color=c, label=str(g)) for g, c in colours.items()
                if g is not None]
    ax.legend(handles=handles, fontsize=7, loc="best")
    _note_left_out(ax, len(p.rows) - len(keep))


def _draw_bars(ax, p: Panel) -> None:
    keep = [r for r in p.rows if _ok(r.x, p.logx)]
    colours = _colours([r.group for r in keep])
    ys = list(range(len(keep)))[::-1]
    for y, r in zip(ys, keep, strict=True):
        c = colours[r.group]
        ax.barh(y, r.x, color=c if r.ours else "none", edgecolor=c, hatch=None if r.ours else "///",
                linewidth=1.2)
    ax.set_yticks(ys)
    ax.set_yticklabels([("★ " if r.ours else "") + r.label for r in keep], fontsize=7)
    if p.logx:
        _log_axis(ax.xaxis, ax.set_xscale, [r.x for r in keep])
        if keep:
            ax.set_xlim(left=min(r.x for r in keep) / 2)
    ax.set_xlabel(_wrap(p.xlabel, 70))
    if p.goal is not None:
        ax.axvline(p.goal, color="black", linestyle="--", linewidth=1)
        ax.text(p.goal, 1.0, " goal", transform=ax.get_xaxis_transform(), fontsize=7, va="bottom")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    if any(r.group is not None for r in keep):
        from matplotlib.patches import Patch

        ax.legend(handles=[Patch(color=c, label=str(g)) for g, c in colours.items() if g is not None],
                  fontsize=7, loc="best")
    _note_left_out(ax, len(p.rows) - len(keep))


def plot_panels(panels: list[Panel], path, title: str = "", *, columns: int | None = None) -> pathlib.Path:
    """Draw the panels side by side (up to ``columns`` per row) into the PNG at ``path``."""
    plt = _pyplot()
    n = len(panels)
    cols = columns or min(n, 2)
    rows = -(-n // cols)
    heights = [max(3.6, 0.22 * len(p.rows) + 1.2) if p.kind == "bars" else 4.2 for p in panels]
    width = 8.0 if cols == 1 else 6.4
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, max(heights) * rows), squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= n:
            ax.axis("off")
            continue
        p = panels[i]
        (_draw_scatter if p.kind == "scatter" else _draw_bars)(ax, p)
        ax.set_title(_wrap(p.title, 60 * cols if n == 1 else 60), fontsize=9)
    if title:
        fig.suptitle(_wrap(title, int(85 * width * cols / 8)), fontsize=11)
    fig.tight_layout()
    out = pathlib.Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    print(f"# plot written to {out}", file=sys.stderr)
    return out


def plot_runtime_vs_error(rows, xlabel: str, ylabel: str, path, title: str = "", *, logx: bool = True,
                          logy: bool = True) -> pathlib.Path:
    """One scatter of runtime (x) against error (y), ours as stars, peers as circles."""
    return plot_panels([scatter_panel(rows, xlabel, ylabel, "", logx=logx, logy=logy)], path, title)


def plot_bars(rows, xlabel: str, path, title: str = "", *, log: bool = False,
              goal: float | None = None) -> pathlib.Path:
    """Horizontal bars (rows ``(label, value, ours=False, group=None)``), ours filled, peers hatched;
    ``goal`` draws a dashed line at that value."""
    return plot_panels([bars_panel(rows, xlabel, "", log=log, goal=goal)], path, title)
