"""The noise analysis of 002 Fig. 3: 10 log10 F against N and against K.

Left panel: for N = 2 .. n_max cameras, the increase in noise of the
reconstruction (dB) for point sampling (0 dB), box sampling of K frame
times (002 Eq. 5, K = 30 in the paper), the best coded sampling found
(S-matrix, exhaustive or greedy search: the method is listed), triangular
codes and the best continuous codes (002 Sec. 3.2), beside the Harwit–Sloane
bound 4N/(N+1)^2. Right panel: for one N, F against the number of frame
times K: box sampling grows with K, coded and point sampling (block
diagonal, frame independent) do not — computed from the full NK x NK
matrices, not assumed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tvtools.frames.errors import UserError

from .matrices import block_matrix, box_matrix, db, noise_factor, point_matrix, smatrix_bound, triangular_matrix
from .search import find_codes


@dataclass
class Row:
    n: int
    point: float
    box: float
    coded: float
    coded_method: str
    coded_optimal: bool
    coded_codes: list[str]
    triangular: float
    continuous: float
    continuous_method: str
    bound: float


def noise_vs_n(n_values, k: int = 30, min_light: float = 0.5, seed: int = 0, time_limit: float = 20.0,
               log=None) -> list[Row]:
    """Fig. 3 (left): one :class:`Row` of F values per N."""
    rows = []
    for n in n_values:
        if n < 2:
            raise UserError("N must be at least 2 for the analysis")
        coded = find_codes(n, min_light, False, "auto", seed=seed, time_limit=time_limit, restarts=64)
        cont = find_codes(n, min_light, True, "auto", seed=seed, time_limit=time_limit, restarts=32)
        rows.append(Row(n=n, point=noise_factor(point_matrix(n)), box=noise_factor(box_matrix(n, k)),
                        coded=coded.F, coded_method=coded.method, coded_optimal=coded.optimal,
                        coded_codes=coded.codes, triangular=noise_factor(triangular_matrix(n)),
                        continuous=cont.F, continuous_method=cont.method, bound=smatrix_bound(n)))
        if log:
            log(f"N = {n}: coded {db(coded.F):+.2f} dB ({coded.method}), continuous {db(cont.F):+.2f} dB")
    return rows


def noise_vs_k(n: int, k_values, codes: list[str]) -> list[dict]:
    """Fig. 3 (right): F of point, box and coded sampling of K frame times."""
    from .matrices import codes_to_matrix

    c = codes_to_matrix(codes)
    out = []
    for k in k_values:
        if k < 1:
            raise UserError("K must be at least 1")
        out.append({"K": k, "point": noise_factor(block_matrix(point_matrix(n), k)),
                    "box": noise_factor(box_matrix(n, k)), "coded": noise_factor(block_matrix(c, k))})
    return out


def format_tables(rows: list[Row], krows: list[dict], k: int, n_right: int) -> str:
    lines = [f"# 10 log10 F (dB) against N (box: K = {k} frame times); coded method: s = S-matrix, "
             "e = exhaustive, g = greedy (* = proven optimal)",
             f"{'N':>3} {'point':>7} {'box':>7} {'coded':>8} {'triang':>7} {'contin':>8} {'bound':>7}  best codes"]
    tag = {"smatrix": "s", "exhaustive": "e", "greedy": "g"}
    for r in rows:
        mark = tag.get(r.coded_method, "?") + ("*" if r.coded_optimal else " ")
        cmark = tag.get(r.continuous_method, "?")
        codes = ",".join(r.coded_codes) if r.n <= 8 else f"({r.n} codes)"
        lines.append(f"{r.n:>3} {db(r.point):>7.2f} {db(r.box):>7.2f} {db(r.coded):>6.2f}{mark} {db(r.triangular):>7.2f}"
                     f" {db(r.continuous):>6.2f}{cmark:1} {db(r.bound):>7.2f}  {codes}")
    lines.append("")
    lines.append(f"# 10 log10 F (dB) against K frame times, N = {n_right}")
    lines.append(f"{'K':>4} {'point':>7} {'box':>7} {'coded':>7}")
    for r in krows:
        lines.append(f"{r['K']:>4} {db(r['point']):>7.2f} {db(r['box']):>7.2f} {db(r['coded']):>7.2f}")
    return "\n".join(lines) + "\n"


def to_json(rows: list[Row], krows: list[dict], k: int, n_right: int) -> dict:
    return {"k": k, "n_right": n_right,
            "vs_n": [dict(vars(r), **{f"{key}_db": db(getattr(r, key)) for key in
                                      ("point", "box", "coded", "triangular", "continuous", "bound")})
                     for r in rows],
            "vs_k": [dict(r, **{f"{key}_db": db(r[key]) for key in ("point", "box", "coded")}) for r in krows]}


def plot(rows: list[Row], krows: list[dict], k: int, n_right: int, path: str) -> None:
    """Both panels of Fig. 3 as a PNG (matplotlib, the ``plot`` extra)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UserError("--plot needs matplotlib: pip install 'tvtools[plot]'") from None
    ns = [r.n for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(ns, [db(r.point) for r in rows], "k-", label="point")
    a.plot(ns, [db(r.box) for r in rows], "r-o", ms=3, label=f"box (K = {k})")
    a.plot(ns, [db(r.coded) for r in rows], "b-o", ms=3, label="coded (best found)")
    a.plot(ns, [db(r.triangular) for r in rows], "g--", label="triangular")
    a.plot(ns, [db(r.continuous) for r in rows], "m-.", label="continuous (best found)")
    a.plot(ns, [db(r.bound) for r in rows], "b:", label="S-matrix bound 4N/(N+1)^2")
    a.set_xlabel("N (cameras)")
    a.set_ylabel("10 log10 F (dB)")
    a.set_title("Reconstruction noise vs N")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8)
    ks = [r["K"] for r in krows]
    b.plot(ks, [db(r["box"]) for r in krows], "r-o", ms=3, label="box")
    b.plot(ks, [db(r["coded"]) for r in krows], "b-o", ms=3, label="coded")
    b.plot(ks, [db(r["point"]) for r in krows], "k-", label="point")
    b.set_xlabel("K (frame times processed)")
    b.set_ylabel("10 log10 F (dB)")
    b.set_title(f"Reconstruction noise vs K (N = {n_right})")
    b.grid(True, alpha=0.3)
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def default_k_values(k_max: int = 30) -> list[int]:
    return sorted({int(v) for v in np.unique(np.round(np.geomspace(1, k_max, 10)))})
