"""Sampling matrices of 002 and their noise factor.

Conventions (used by the whole package):

* A *code* is a string of 0/1 of length N: camera i's shutter is open
  during the sub-intervals (slots) of its frame time where the code has a 1.
* The *code matrix* ``C`` (N x N, float64) has row i = camera i's code:
  ``C[i, j] = 1`` when camera i is open in slot j. For one frame time (a
  *block*) the paper's model is ``u = C s + n`` (002 Eq. 3): ``s`` the N
  high-speed sub-frames (units of white), ``u`` the N camera frames, each
  the *sum* of the sub-frames its code lets in, ``n`` IID noise of standard
  deviation sigma. K frame times stack block-diagonally: ``kron(I_K, C)``.
* The *noise factor* ``F = trace((A^T A)^-1) / n`` (n the length of u) is
  the factor by which the least-squares estimate's mean square error
  exceeds sigma^2 (002 Eq. 7 and after): ``MSE = sigma^2 F``. 10 log10 F is
  what 002 Fig. 3 plots (0 dB: point sampling).

Closed forms used by the tests: an S-matrix of order N has
``F = 4N / (N + 1)^2``, the lower bound over all N x N 0/1 matrices
(Harwit & Sloane); the triangular code (row i: i + 1 leading ones) has
``F = (2N - 1) / N``.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from tvtools.frames.errors import UserError

#: condition number above which a code matrix counts as singular
SINGULAR_COND = 1e12


# -- codes <-> matrices ------------------------------------------------------

def parse_code_list(text: str) -> list[str]:
    """``"0011,0101,1001,1110"`` -> ``["0011", ...]`` (commas, semicolons or
    spaces between codes). Only checks that each word is made of 0 and 1;
    :func:`check_codes` checks the rest."""
    words = [w for w in text.replace(";", ",").replace(" ", ",").split(",") if w.strip()]
    if not words:
        raise UserError("no codes given")
    for w in words:
        w = w.strip()
        if set(w) - {"0", "1"}:
            raise UserError(f"code {w!r} has entries other than 0 and 1")
    return [w.strip() for w in words]


def codes_to_matrix(codes) -> np.ndarray:
    """Code strings (or a 0/1 array) -> the code matrix ``C`` (float64).

    Raises :class:`UserError` for entries other than 0/1 or unequal lengths."""
    if isinstance(codes, np.ndarray):
        a = np.asarray(codes, dtype=np.float64)
        if a.ndim != 2:
            raise UserError(f"a code matrix must be 2-D, got shape {a.shape}")
        if not np.all((a == 0) | (a == 1)):
            raise UserError("a code matrix must hold only 0 and 1")
        return a
    codes = list(codes)
    if not codes:
        raise UserError("no codes given")
    n = len(codes[0])
    rows = []
    for c in codes:
        c = str(c)
        if set(c) - {"0", "1"}:
            raise UserError(f"code {c!r} has entries other than 0 and 1")
        if len(c) != n:
            raise UserError(f"codes must all have {n} slots, {c!r} has {len(c)}")
        rows.append([1.0 if ch == "1" else 0.0 for ch in c])
    return np.array(rows, dtype=np.float64)


def matrix_to_codes(c: np.ndarray) -> list[str]:
    """0/1 matrix -> code strings, one per row."""
    return ["".join("1" if v else "0" for v in row) for row in np.asarray(c) != 0]


def check_codes(codes, n: int | None = None, where: str = "codes") -> np.ndarray:
    """Validate codes for coded sampling and return their matrix.

    N codes of N slots each (one per camera and output sub-frame), only 0
    and 1, every camera open at least once, and an invertible matrix
    (condition number below 1e12). ``n``: the number of cameras expected.
    Every failure is a :class:`UserError` naming ``where``."""
    try:
        c = codes_to_matrix(codes)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    rows, cols = c.shape
    if n is not None and rows != n:
        raise UserError(f"{where}: {rows} codes for {n} cameras")
    if rows != cols:
        raise UserError(f"{where}: {rows} codes of {cols} slots: N cameras need N codes of N slots "
                        "(one output sub-frame per slot)")
    closed = [i for i in range(rows) if not c[i].any()]
    if closed:
        raise UserError(f"{where}: camera {closed[0]}'s code never opens the shutter")
    cond = np.linalg.cond(c)
    if not np.isfinite(cond) or cond > SINGULAR_COND:
        rank = int(np.linalg.matrix_rank(c))
        raise UserError(f"{where}: the code matrix is singular (rank {rank} of {rows}): these cameras cannot "
                        "be told apart; no reconstruction exists")
    return c


# -- noise factor -------------------------------------------------------------

def noise_factor(a) -> float:
    """``F = trace((A^T A)^-1) / n`` for an n x m sampling matrix (n rows =
    measurements); ``inf`` when ``A^T A`` is singular. Accepts code strings."""
    a = codes_to_matrix(a) if not isinstance(a, np.ndarray) else np.asarray(a, dtype=np.float64)
    g = a.T @ a
    try:
        cho = np.linalg.cholesky(g)
    except np.linalg.LinAlgError:
        return math.inf
    if np.min(np.abs(np.diag(cho))) < 1e-9 * max(1.0, float(np.max(np.abs(np.diag(cho))))):
        return math.inf
    linv = np.linalg.solve(cho, np.eye(g.shape[0]))
    return float(np.sum(linv * linv)) / a.shape[0]


def db(f: float) -> float:
    """10 log10 F (dB); +inf for a singular system."""
    return 10.0 * math.log10(f) if f > 0 and math.isfinite(f) else math.inf


def smatrix_bound(n: int) -> float:
    """Harwit–Sloane lower bound on F over all n x n 0/1 matrices,
    ``4n / (n + 1)^2``, reached exactly by S-matrices."""
    return 4.0 * n / (n + 1) ** 2


# -- the sampling schemes of 002 ---------------------------------------------

def point_matrix(n: int) -> np.ndarray:
    """Point sampling (002 Eq. 4): the identity; F = 1 (0 dB)."""
    return np.eye(n)


def triangular_matrix(n: int) -> np.ndarray:
    """Triangular continuous codes (002 Sec. 3.2): camera i open for the
    first i + 1 slots; F = (2N - 1) / N."""
    return np.tril(np.ones((n, n)))


def box_matrix(n: int, k: int) -> np.ndarray:
    """Box sampling of K frame times by N staggered cameras (002 Eq. 5): an
    NK x NK matrix whose row m has ones at columns m .. m + N - 1 (camera
    m mod N's frame starting in slot m), cut at column NK - 1, i.e. the
    sub-frames after the K frame times are taken as known (zero), as in
    002's square NK x NK system. Not block diagonal: F grows with K."""
    size = n * k
    a = np.zeros((size, size))
    for m in range(size):
        a[m, m:m + n] = 1.0
    return a


def box_noise_factor_closed_form(n: int, k: int) -> float:
    """F of :func:`box_matrix` without any matrix algebra: its inverse has
    +1 where ``(col - row) mod N == 0`` and -1 where ``== 1`` (col >= row), so
    ``trace((A^T A)^-1) = ||A^-1||_F^2`` counts those entries."""
    size = n * k
    total = 0
    for r in range(size):  # r = distance of the row from the last column
        total += r // n + 1
        if n > 1 and r >= 1:
            total += (r - 1) // n + 1
    return total / size


def block_matrix(c: np.ndarray, k: int) -> np.ndarray:
    """Coded sampling of K frame times: ``kron(I_K, C)`` (frame independent)."""
    return np.kron(np.eye(k), c)


# -- code files ---------------------------------------------------------------

def read_code_file(path: str, n: int | None = None) -> tuple[list[str], dict]:
    """A code file -> (codes, the whole document).

    JSON with a ``"codes"`` list of 0/1 strings (what ``tv-codedsr codes``
    writes; an ``"n"`` entry, when present, must agree), or plain text with
    one code per line (the first word of each line; ``#`` starts a comment).
    The codes are validated by :func:`check_codes`."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        raise UserError(f"{path}: no such code file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: unreadable code file ({exc})") from None
    doc: dict = {}
    stripped = text.lstrip()
    if stripped.startswith("{") or stripped.startswith("["):
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise UserError(f"{path}: not valid JSON ({exc})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("codes"), list):
            raise UserError(f"{path}: a JSON code file needs a 'codes' list of 0/1 strings")
        codes = []
        for c in doc["codes"]:
            if isinstance(c, list):
                c = "".join(str(v) for v in c)
            if not isinstance(c, str):
                raise UserError(f"{path}: code {c!r} is not a string of 0 and 1")
            codes.append(c.strip())
        if "n" in doc:
            try:
                doc_n = int(doc["n"])
            except (TypeError, ValueError):
                raise UserError(f"{path}: 'n' must be an integer, got {doc['n']!r}") from None
            if doc_n != len(codes):
                raise UserError(f"{path}: says n = {doc_n} but holds {len(codes)} codes")
    else:
        codes = []
        for line in text.splitlines():
            words = line.split("#")[0].split()
            if words:
                codes.append(words[0])
    if not codes:
        raise UserError(f"{path}: no codes")
    check_codes(codes, n=n, where=path)
    return codes, doc


def resolve_codes(spec: str, n: int | None = None) -> list[str]:
    """``--codes`` value: a code file, or codes inline (``0011,0101,...``)."""
    if os.path.isfile(spec):
        return read_code_file(spec, n)[0]
    if set(spec) - set("01,; "):
        raise UserError(f"--codes {spec!r} is neither a file nor a list like 0011,0101,1001,1110")
    codes = parse_code_list(spec)
    check_codes(codes, n=n, where="--codes")
    return codes


def code_document(codes: list[str], **extra) -> dict:
    """The JSON document of a code file: codes, n, F, 10 log10 F, per-camera
    light (fraction of the frame time open), and ``extra`` entries."""
    c = codes_to_matrix(codes)
    f = noise_factor(c)
    doc = {
        "format": "tv-codedsr codes 1",
        "n": len(codes),
        "codes": list(codes),
        "F": f,
        "F_db": db(f),
        "light": [float(v) for v in c.mean(axis=1)],
        "smatrix_bound": smatrix_bound(len(codes)),
    }
    doc.update(extra)
    return doc


def write_code_file(path: str, codes: list[str], **extra) -> dict:
    doc = code_document(codes, **extra)
    text = json.dumps(doc, indent=2) + "\n"
    if path == "-":
        import sys

        sys.stdout.write(text)
        return doc
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)
    return doc
