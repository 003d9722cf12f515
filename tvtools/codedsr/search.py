"""Finding the code matrix of least noise factor (002 Sec. 3.1, 3.2).

Three methods, all minimising ``F = trace((C^T C)^-1) / N`` over N x N 0/1
matrices whose rows have at least ``ceil(min_light * N)`` ones (each camera
gathers at least that fraction of the frame time's light), optionally with
each row's ones contiguous (``continuous``: one trigger and one exposure per
camera and frame, 002 Sec. 3.2):

* :func:`smatrix` — where N + 1 is a multiple of 4 and a Hadamard matrix of
  order N + 1 is constructible (Sylvester, Paley I/II and their Kronecker
  products; a cyclic quadratic-residue S-matrix for prime N): the S-matrix
  reaches the Harwit–Sloane bound ``4N / (N + 1)^2``, so it is optimal.
* :func:`exhaustive` — depth-first enumeration in a Numba kernel with exact
  pruning: F is invariant under row and column permutations, so only
  *doubly lexically ordered* matrices are visited (rows strictly decreasing
  and columns strictly decreasing as binary numbers; every matrix can be
  permuted into that form, so nothing better is skipped), partial matrices
  whose column order is already violated are cut, and the search stops as
  soon as it reaches the Harwit–Sloane bound. For continuous codes only the
  row order is used (permuting columns breaks contiguity). N = 4: 68
  matrices visited stand for all 2^16 (14641 of which meet the default
  light constraint); N = 6: 176 390 matrices, 0.1 s; N = 7: 8.8 million
  until the bound is reached (a few seconds); N = 8 does not finish in a
  minute (no S-matrix stops it early), so ``auto`` stops at N = 6.
* :func:`greedy` — randomised local search for large N: random starts, then
  the best single-bit flip or swap of a 0 and a 1 within a code
  (continuous: the best replacement of one row by another contiguous row)
  while F improves, each move scored in O(1) from
  Sherman–Morrison updates of C^-1 (``trace((C^T C)^-1) = ||C^-1||_F^2``),
  random kicks when stuck, the best over all restarts kept. Starts: a
  smaller S-matrix bordered by random rows and columns, N rows and columns of
  a larger S-matrix, and random matrices in turn; continuous codes start from
  the "staircase" (:func:`staircase_codes`, the exhaustive optimum for N <= 12)
  and then from random invertible sets of runs (random spanning trees: a set
  of runs is invertible exactly when its endpoint pairs form a tree).

:func:`find_codes` picks one (``method="auto"``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from tvtools.frames.errors import UserError

from .matrices import db, matrix_to_codes, noise_factor, smatrix_bound

#: the default light constraint of 002: at least half the frame time open
MIN_LIGHT = 0.5


@dataclass
class SearchResult:
    """What a search found. ``optimal``: proven least F under the
    constraints (an exhaustive search that finished, or the S-matrix bound
    reached). ``visited``: matrices evaluated (leaves); ``represents``: how
    many matrices of the full space they stand for, where known."""

    codes: list[str]
    F: float
    method: str
    optimal: bool
    n: int
    min_ones: int
    continuous: bool
    seconds: float = 0.0
    visited: int = 0
    represents: int | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def F_db(self) -> float:
        return db(self.F)

    @property
    def matrix(self) -> np.ndarray:
        from .matrices import codes_to_matrix

        return codes_to_matrix(self.codes)

    def document(self) -> dict:
        return {"method": self.method, "optimal": self.optimal, "min_ones": self.min_ones,
                "continuous": self.continuous, "search_seconds": self.seconds, "visited": self.visited,
                "represents": self.represents, "notes": list(self.notes)}


def min_ones_for(n: int, min_light: float) -> int:
    """Ones a row needs: ``ceil(min_light * n)`` (at least 1)."""
    if not (0.0 <= min_light <= 1.0):
        raise UserError(f"--min-light must be within 0..1, got {min_light!r}")
    return max(1, math.ceil(min_light * n - 1e-9))


def candidate_rows(n: int, min_ones: int, continuous: bool) -> np.ndarray:
    """Allowed rows as integers (slot 0 = most significant bit), descending."""
    if continuous:
        rows = set()
        for length in range(min_ones, n + 1):
            for start in range(0, n - length + 1):
                rows.add(((1 << length) - 1) << (n - start - length))
        out = sorted(rows, reverse=True)
    else:
        if n > 24:
            raise UserError(f"exhaustive search over all rows is not possible for N = {n}")
        out = [r for r in range((1 << n) - 1, 0, -1) if bin(r).count("1") >= min_ones]
    return np.array(out, dtype=np.int64)


def rows_to_matrix(rows, n: int) -> np.ndarray:
    rows = np.asarray(rows, dtype=np.int64)
    shifts = np.arange(n - 1, -1, -1, dtype=np.int64)
    return ((rows[:, None] >> shifts[None, :]) & 1).astype(np.float64)


# -- Hadamard and S-matrices ----------------------------------------------------

def _is_prime(q: int) -> bool:
    if q < 2:
        return False
    return all(q % p for p in range(2, int(q**0.5) + 1))


def _legendre(q: int) -> np.ndarray:
    """chi(x) for x in 0..q-1 (q an odd prime): 0, +1 (residue), -1."""
    chi = -np.ones(q, dtype=np.int64)
    chi[0] = 0
    chi[[(x * x) % q for x in range(1, q)]] = 1
    return chi


def _paley1(q: int) -> np.ndarray:
    """Order q + 1, q prime = 3 mod 4."""
    chi = _legendre(q)
    qm = chi[(np.arange(q)[None, :] - np.arange(q)[:, None]) % q]  # Jacobsthal matrix
    h = np.ones((q + 1, q + 1), dtype=np.int64)
    h[1:, 0] = -1
    h[1:, 1:] = qm + np.eye(q, dtype=np.int64)
    return h


def _paley2(q: int) -> np.ndarray:
    """Order 2(q + 1), q prime = 1 mod 4."""
    chi = _legendre(q)
    qm = chi[(np.arange(q)[None, :] - np.arange(q)[:, None]) % q]
    s = np.zeros((q + 1, q + 1), dtype=np.int64)
    s[0, 1:] = 1
    s[1:, 0] = 1
    s[1:, 1:] = qm
    a = np.array([[1, -1], [-1, -1]])
    b = np.array([[1, 1], [1, -1]])
    h = np.kron(s, a) + np.kron(np.eye(q + 1, dtype=np.int64), b)
    return h


def hadamard(order: int, _depth: int = 0) -> np.ndarray | None:
    """A Hadamard matrix of ``order`` (entries +-1, ``H H^T = order I``) by
    Sylvester, Paley I (q + 1, q prime = 3 mod 4), Paley II (2(q + 1), q
    prime = 1 mod 4) or a Kronecker product of those; None if none applies."""
    if order == 1:
        return np.ones((1, 1), dtype=np.int64)
    if order == 2:
        return np.array([[1, 1], [1, -1]], dtype=np.int64)
    if order % 4:
        return None
    q = order - 1
    if _is_prime(q) and q % 4 == 3:
        return _paley1(q)
    if order % 2 == 0:
        q = order // 2 - 1
        if _is_prime(q) and q % 4 == 1:
            return _paley2(q)
    if order & (order - 1) == 0:  # Sylvester
        h = np.array([[1]], dtype=np.int64)
        while h.shape[0] < order:
            h = np.block([[h, h], [h, -h]])
        return h
    if _depth < 4:
        for a in range(2, int(order**0.5) + 1):
            if order % a == 0:
                ha = hadamard(a, _depth + 1)
                hb = hadamard(order // a, _depth + 1) if ha is not None else None
                if ha is not None and hb is not None:
                    return np.kron(ha, hb)
    return None


def smatrix(n: int) -> np.ndarray | None:
    """An N x N S-matrix (0/1, rows of (N + 1)/2 ones, ``F = 4N/(N+1)^2``),
    or None when N + 1 is not a multiple of 4 or no Hadamard construction
    applies. Prime N gives the cyclic quadratic-residue S-matrix (every
    camera the same code, shifted); otherwise S = (1 - H') / 2 with H' the
    normalised Hadamard matrix of order N + 1 without its first row and
    column."""
    if n < 3 or (n + 1) % 4:
        return None
    if _is_prime(n):
        chi = _legendre(n)
        row = (chi == -1).astype(np.float64)  # non-residues; row weight (n + 1)/2
        row[0] = 1.0
        return np.array([np.roll(row, i) for i in range(n)])
    h = hadamard(n + 1)
    if h is None:
        return None
    h = h * h[0][None, :]  # first row all +1
    h = h * h[:, 0][:, None]  # first column all +1
    return ((1 - h[1:, 1:]) // 2).astype(np.float64)


# -- exhaustive search (Numba kernel + numpy reference) --------------------------

def _kernel():
    from ._kernels import dfs

    return dfs


def exhaustive(n: int, min_light: float = MIN_LIGHT, continuous: bool = False, symmetry: bool = True,
               time_limit: float | None = 60.0, chunk: int = 1 << 20) -> SearchResult:
    """Exhaustive search (see the module docstring). ``symmetry=False``
    visits every matrix of allowed rows (for checking; 11^4 = 14641 for
    N = 4), ``time_limit`` (seconds) stops a long search with the best so
    far, marked not optimal (checked every ``chunk`` matrices)."""
    if n < 1:
        raise UserError("N must be at least 1")
    k = min_ones_for(n, min_light)
    cands = candidate_rows(n, k, continuous)
    m = len(cands)
    if m < n:
        raise UserError(f"only {m} distinct codes of N = {n} slots have >= {k} ones"
                        + (" in one run" if continuous else "") + ": no invertible code matrix exists")
    bits = rows_to_matrix(cands, n)
    dfs = _kernel()
    rows_sorted = bool(symmetry)
    col_sorted = bool(symmetry and not continuous)
    bound = smatrix_bound(n) * n
    stop = bound * (1 + 1e-12)
    t0 = time.perf_counter()
    best, best_idx, visited = math.inf, None, 0
    idx = np.full(n, -1, dtype=np.int64)
    depth, finished = 0, True
    while True:
        b, bi, leaves, state = dfs(bits, cands, n, idx, depth, rows_sorted, col_sorted, stop, best, chunk)
        visited += int(leaves)
        if bi[0] >= 0 and b < best:
            best, best_idx = float(b), bi.copy()
        if state < 0:
            break
        depth = int(state)
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            finished = False
            break
    secs = time.perf_counter() - t0
    if not finished and not continuous:  # give the user at least what a short greedy search finds
        g = greedy(n, min_light, continuous, restarts=8, time_limit=5.0)
        if best_idx is None or g.F * n < best - 1e-12:
            g.method, g.optimal, g.seconds = "exhaustive", False, time.perf_counter() - t0
            g.visited = visited
            g.represents = m ** n
            g.notes = [f"stopped at the {time_limit:g} s time limit after {visited} matrices; the best is from a "
                       "short greedy search, not proven optimal"]
            return g
    if best_idx is None:
        raise UserError(f"no invertible N = {n} code matrix has rows of >= {k} ones"
                        + (" in one run" if continuous else ""))
    c = rows_to_matrix(cands[best_idx], n)
    order = np.lexsort(c.T[::-1])[::-1]  # present rows in decreasing binary order
    c = c[order]
    res = SearchResult(codes=matrix_to_codes(c), F=noise_factor(c), method="exhaustive",
                       optimal=finished, n=n, min_ones=k, continuous=continuous, seconds=secs, visited=visited)
    res.represents = m ** n
    if best <= stop:
        res.notes.append("reached the Harwit-Sloane bound 4N/(N+1)^2: optimal over all 0/1 matrices")
    if not finished:
        res.notes.append(f"stopped at the {time_limit:g} s time limit: best found, not proven optimal")
    return res


def exhaustive_numpy(n: int, min_ones: int) -> tuple[float, int]:
    """Plain numpy reference: F of *every* n x n 0/1 matrix (2^(n^2); n <= 4
    in practice) whose rows have >= ``min_ones`` ones. Returns (least F,
    number of matrices attaining it)."""
    total = 1 << (n * n)
    ids = np.arange(total, dtype=np.int64)
    mats = ((ids[:, None] >> np.arange(n * n)[None, :]) & 1).astype(np.float64).reshape(total, n, n)
    ok = (mats.sum(axis=2) >= min_ones).all(axis=1)
    mats = mats[ok]
    g = np.einsum("kij,kil->kjl", mats, mats)
    det = np.linalg.det(g)
    mats, g = mats[det > 1e-9], g[det > 1e-9]
    f = np.trace(np.linalg.inv(g), axis1=1, axis2=2) / n
    best = float(f.min())
    return best, int(np.count_nonzero(f <= best * (1 + 1e-9)))


# -- randomised greedy -------------------------------------------------------------

def _bordered_smatrix(n, k, rng):
    """An S-matrix of order n - 1, n - 2 or n - 3 in the top-left corner,
    random rows and columns around it (a good start for N with no S-matrix)."""
    for n2 in range(n - 1, max(2, n - 4), -1):
        s = smatrix(n2)
        if s is None:
            continue
        c = (rng.random((n, n)) < 0.5).astype(np.float64)
        c[:n2, :n2] = s
        for i in range(n):
            w = int(c[i].sum())
            if w < k:
                zeros = np.flatnonzero(c[i] == 0)
                c[i, rng.choice(zeros, size=k - w, replace=False)] = 1.0
        if np.linalg.cond(c) < 1e8:
            return c
    return None


def _random_interval_tree(n, k, rng):
    """n distinct contiguous codes forming an invertible matrix: code [a, b]
    is the difference of prefix indicators at a and b + 1, so a set of codes
    is invertible exactly when the edges (a, b + 1) form a spanning tree on
    the nodes 0..n. Random Kruskal over the allowed edges (b + 1 - a >= k)."""
    edges = [(a, e) for a in range(n + 1) for e in range(a + k, n + 1)]
    order = rng.permutation(len(edges))
    parent = list(range(n + 1))

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    c = np.zeros((n, n))
    rows = 0
    for i in order:
        a, e = edges[i]
        ra, re_ = root(a), root(e)
        if ra != re_:
            parent[ra] = re_
            c[rows, a:e] = 1.0
            rows += 1
            if rows == n:
                return c
    return None  # the allowed edges do not connect all nodes


def staircase_codes(n: int, k: int) -> np.ndarray | None:
    """Contiguous codes: every run that starts at slot 0 with >= k ones, and
    runs ending at the last slot (N - 1, N - 2, ... ones) until there are N
    codes. What the exhaustive search finds optimal for N = 4 .. 12 at
    min-light 1/2 (F = 2 + 1/N); the greedy search's first start beyond."""
    rows = [[1.0] * e + [0.0] * (n - e) for e in range(n, k - 1, -1)]
    a = 1
    while len(rows) < n and n - a >= k:
        rows.append([0.0] * a + [1.0] * (n - a))
        a += 1
    if len(rows) != n:
        return None
    return np.array(rows)


def _sub_smatrix(n, k, rng):
    """n rows and columns of a larger S-matrix (order n + 1 .. n + 4)."""
    for n2 in range(n + 1, n + 5):
        s = smatrix(n2)
        if s is None:
            continue
        for _ in range(20):
            r = np.sort(rng.choice(n2, size=n, replace=False))
            c_ = np.sort(rng.choice(n2, size=n, replace=False))
            c = s[np.ix_(r, c_)]
            if (c.sum(axis=1) >= k).all() and np.linalg.cond(c) < 1e8:
                return c
    return None


def _random_start(n, k, rng, continuous, cands_bits, first=False, run=0):
    if continuous:
        if run == 0:
            c = staircase_codes(n, k)
            if c is not None:
                return c
        c = _random_interval_tree(n, k, rng)
        if c is None:
            raise UserError(f"no invertible set of contiguous codes of N = {n} slots has >= {k} ones each")
        return c
    if run % 3 == 0:
        c = _bordered_smatrix(n, k, rng)
        if c is not None:
            return c
    if run % 3 == 1:
        c = _sub_smatrix(n, k, rng)
        if c is not None:
            return c
    for _ in range(1000):
        p = max(0.5, (k + 0.5) / n)
        c = (rng.random((n, n)) < p).astype(np.float64)
        for i in range(n):
            w = int(c[i].sum())
            if w < k:
                zeros = np.flatnonzero(c[i] == 0)
                c[i, rng.choice(zeros, size=k - w, replace=False)] = 1.0
        if np.linalg.cond(c) < 1e8:
            return c
    raise UserError(f"could not draw an invertible start matrix for N = {n}")


def _local_search(c, k, rng, continuous, cand_bits, max_moves):
    x = np.linalg.inv(c)
    tr = float(np.sum(x * x))
    for move in range(max_moves):
        p = x.T @ x
        pd = np.diag(p)
        if continuous:
            b = x.T @ cand_bits.T  # (n, M): column m = X^T d_m
            den = b  # den[i, m] = (X^T d_m)_i
            g1 = p @ b
            bn = np.sum(b * b, axis=0)[None, :] - 2 * b + 1.0
            axb = g1 - pd[:, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                new = tr - 2 * axb / den + pd[:, None] * bn / den**2
            new[np.abs(den) < 1e-7] = np.inf
        else:
            q = x @ x.T
            r = p @ x.T
            delta = 1.0 - 2.0 * c
            den = 1.0 + delta * x.T
            with np.errstate(divide="ignore", invalid="ignore"):
                new = tr - 2 * delta * r / den + pd[:, None] * np.diag(q)[None, :] / den**2
            new[np.abs(den) < 1e-7] = np.inf
            w = c.sum(axis=1)
            new[(delta < 0) & (w[:, None] - 1 < k)] = np.inf  # keep every row at >= k ones
            # swaps: in row i, slot j 1 -> 0 and slot l 0 -> 1 (the row keeps its weight)
            xp = x @ p  # xp[l, i] = X[l] . P[:, i]
            qd = np.diag(q)
            den_s = 1.0 + x.T[:, None, :] - x.T[:, :, None]  # [i, j, l] = 1 + X[l, i] - X[j, i]
            axb = xp.T[:, None, :] - xp.T[:, :, None]  # [i, j, l] = xp[l, i] - xp[j, i]
            bn = qd[None, :, None] + qd[None, None, :] - 2 * q[None, :, :]
            with np.errstate(divide="ignore", invalid="ignore"):
                new_s = tr - 2 * axb / den_s + pd[:, None, None] * bn / den_s**2
            valid = (c[:, :, None] == 1) & (c[:, None, :] == 0) & (np.abs(den_s) >= 1e-7)
            new_s[~valid] = np.inf
        flat = np.argmin(new)
        i, j = divmod(int(flat), new.shape[1])
        best_new = new[i, j]
        swap = None
        if not continuous:
            fs = int(np.argmin(new_s))
            if new_s.flat[fs] < best_new:
                swap = np.unravel_index(fs, new_s.shape)
                best_new = new_s.flat[fs]
        if not best_new < tr * (1 - 1e-10):
            break
        if continuous:
            d = cand_bits[j] - c[i]
            a = x[:, i].copy()
            bt = d @ x
            x -= np.outer(a, bt) / den[i, j]
            c[i] = cand_bits[j]
        elif swap is not None:
            i, j, l_ = (int(v) for v in swap)
            bt = x[l_, :] - x[j, :]
            x -= np.outer(x[:, i], bt) / den_s[i, j, l_]
            c[i, j], c[i, l_] = 0.0, 1.0
        else:
            dl = delta[i, j]
            x -= dl * np.outer(x[:, i], x[j, :]) / den[i, j]
            c[i, j] = 1.0 - c[i, j]
        tr = float(np.sum(x * x)) if move % 16 == 15 else float(best_new)
    x = np.linalg.inv(c)  # drop accumulated rounding
    return c, float(np.sum(x * x))


def greedy(n: int, min_light: float = MIN_LIGHT, continuous: bool = False, seed: int = 0, restarts: int = 64,
           time_limit: float | None = 10.0) -> SearchResult:
    """Randomised greedy search (see the module docstring): ``restarts``
    random starts (fewer if ``time_limit`` seconds run out first), each
    descended to a local minimum, then kicked (a few random moves) and
    descended again, three times; the best matrix over all restarts wins."""
    if n < 1:
        raise UserError("N must be at least 1")
    if restarts < 1:
        raise UserError("--restarts must be at least 1")
    k = min_ones_for(n, min_light)
    rng = np.random.default_rng(seed)
    cand_bits = rows_to_matrix(candidate_rows(n, k, True), n) if continuous else None
    if continuous and len(cand_bits) < n:
        raise UserError(f"only {len(cand_bits)} contiguous codes of N = {n} slots have >= {k} ones")
    t0 = time.perf_counter()
    best_c, best_tr = None, math.inf
    bound = smatrix_bound(n) * n
    runs = 0
    max_moves = 4 * n * n + 50
    while runs < restarts:
        c = _random_start(n, k, rng, continuous, cand_bits, run=runs)
        c, tr = _local_search(c, k, rng, continuous, cand_bits, max_moves)
        for _ in range(3):  # kicks
            c2 = c.copy()
            for _ in range(max(1, n // 4)):
                i = rng.integers(0, n)
                if continuous:
                    c2[i] = cand_bits[rng.integers(0, len(cand_bits))]
                else:
                    j = rng.integers(0, n)
                    if c2[i, j] == 0 or c2[i].sum() > k:
                        c2[i, j] = 1 - c2[i, j]
            if np.linalg.cond(c2) > 1e8:
                continue
            c2, tr2 = _local_search(c2, k, rng, continuous, cand_bits, max_moves)
            if tr2 < tr - 1e-12:
                c, tr = c2, tr2
        runs += 1
        if tr < best_tr - 1e-12:
            best_c, best_tr = c.copy(), tr
        if best_tr <= bound * (1 + 1e-9):
            break
        if time_limit is not None and time.perf_counter() - t0 > time_limit:
            break
    order = np.lexsort(best_c.T[::-1])[::-1]
    best_c = best_c[order]
    res = SearchResult(codes=matrix_to_codes(best_c), F=noise_factor(best_c), method="greedy",
                       optimal=best_tr <= bound * (1 + 1e-9), n=n, min_ones=k, continuous=continuous,
                       seconds=time.perf_counter() - t0, visited=runs)
    res.notes.append(f"{runs} random restarts (seed {seed})")
    if res.optimal:
        res.notes.append("reached the Harwit-Sloane bound 4N/(N+1)^2: optimal over all 0/1 matrices")
    return res


# -- dispatcher ------------------------------------------------------------------------

#: largest N searched exhaustively by ``method="auto"`` (a minute or less)
AUTO_EXHAUSTIVE_MAX = 6
#: largest N of continuous codes searched exhaustively by ``auto``
AUTO_EXHAUSTIVE_CONTINUOUS_MAX = 10


def find_codes(n: int, min_light: float = MIN_LIGHT, continuous: bool = False, method: str = "auto",
               seed: int = 0, time_limit: float | None = 60.0, restarts: int = 64) -> SearchResult:
    """The code matrix of least F for N cameras under the constraints.

    ``method``: ``auto`` (S-matrix where one exists and meets the light
    constraint, else exhaustive for N <= 6 (continuous: N <= 10), else
    greedy), ``smatrix``, ``exhaustive``, ``greedy``."""
    if n < 1 or n > 256:
        raise UserError(f"N must be within 1..256, got {n}")
    k = min_ones_for(n, min_light)
    if method not in ("auto", "smatrix", "exhaustive", "greedy"):
        raise UserError(f"unknown search method {method!r} (auto, smatrix, exhaustive, greedy)")
    if method in ("auto", "smatrix") and not continuous:
        s = smatrix(n)
        if s is not None and (n + 1) // 2 >= k:
            t0 = time.perf_counter()
            res = SearchResult(codes=matrix_to_codes(s), F=noise_factor(s), method="smatrix", optimal=True, n=n,
                               min_ones=k, continuous=False, seconds=time.perf_counter() - t0, visited=1)
            res.notes.append("S-matrix: reaches the Harwit-Sloane bound 4N/(N+1)^2, optimal over all 0/1 matrices")
            return res
        if method == "smatrix":
            why = ("N + 1 is not a multiple of 4" if (n + 1) % 4 else
                   f"its rows have {(n + 1) // 2} ones, fewer than the {k} --min-light asks" if s is not None
                   else f"no Hadamard construction of order {n + 1} is built in")
            raise UserError(f"no S-matrix for N = {n}: {why}")
    if method == "smatrix":
        raise UserError("S-matrices are not continuous codes; use --method exhaustive or greedy")
    if method == "exhaustive" or (method == "auto" and n <= (AUTO_EXHAUSTIVE_CONTINUOUS_MAX if continuous
                                                            else AUTO_EXHAUSTIVE_MAX)):
        return exhaustive(n, min_light, continuous, time_limit=time_limit)
    return greedy(n, min_light, continuous, seed=seed, restarts=restarts, time_limit=time_limit)
