"""tv-codedsr codes and analysis against paper 002's numbers, closed forms
and brute force numpy (every matrix), never against the code's own output."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from tvtools.codedsr import analysis, matrices, search
from tvtools.frames.errors import UserError


def F_numpy(rows):
    """F = trace((C^T C)^-1)/N with plain numpy (independent of the package)."""
    c = np.array([[int(ch) for ch in r] for r in rows], dtype=float)
    return np.trace(np.linalg.inv(c.T @ c)) / len(rows)


def test_the_papers_F_values():
    # 002 Fig. 7 codes: F = 25/36 = 0.6944 (-1.58 dB)
    f = matrices.noise_factor(["0011", "0101", "1001", "1110"])
    assert f == pytest.approx(25 / 36, rel=1e-12)
    assert matrices.db(f) == pytest.approx(-1.58, abs=0.005)
    # 002 Eq. 9 continuous codes: +3.52 dB (F = 9/4)
    assert matrices.db(matrices.noise_factor(["1100", "1110", "0110", "0111"])) == pytest.approx(3.52, abs=0.005)
    # triangular codes: +2.43 dB, closed form (2N - 1)/N
    for n in range(2, 12):
        assert matrices.noise_factor(matrices.triangular_matrix(n)) == pytest.approx((2 * n - 1) / n, rel=1e-10)
    assert matrices.db(matrices.noise_factor(matrices.triangular_matrix(4))) == pytest.approx(2.43, abs=0.005)
    # point sampling: 0 dB
    assert matrices.noise_factor(np.eye(7)) == pytest.approx(1.0)


def test_15x15_smatrix_reaches_4N_over_N_plus_1_squared():
    s = search.smatrix(15)
    assert s.shape == (15, 15) and set(np.unique(s)) == {0.0, 1.0}
    assert (s.sum(axis=1) == 8).all()  # (N + 1)/2 ones: 8/15 of the light per camera
    f = F_numpy(matrices.matrix_to_codes(s))
    assert f == pytest.approx(4 * 15 / 16**2, rel=1e-10)
    assert matrices.db(f) == pytest.approx(-6.30, abs=0.005)
    # S^T S = (N+1)/4 (I + J), the defining property
    np.testing.assert_allclose(s.T @ s, 4 * (np.eye(15) + np.ones((15, 15))))


@pytest.mark.parametrize("n", [3, 7, 11, 15, 19, 23, 27, 31, 35, 39, 43, 47, 63])
def test_smatrices_of_every_constructible_order(n):
    s = search.smatrix(n)
    assert s is not None, n
    np.testing.assert_allclose(s.T @ s, (n + 1) / 4 * (np.eye(n) + np.ones((n, n))))


@pytest.mark.parametrize("order", [2, 4, 8, 12, 20, 24, 28, 36, 40, 48, 56, 64])
def test_hadamard_matrices(order):
    h = search.hadamard(order)
    assert h is not None and set(np.unique(h)) <= {-1, 1}
    np.testing.assert_array_equal(h @ h.T, order * np.eye(order, dtype=np.int64))


def test_no_smatrix_where_N_plus_1_is_not_a_multiple_of_4():
    assert search.smatrix(4) is None and search.smatrix(6) is None
    with pytest.raises(UserError, match="not a multiple of 4"):
        search.find_codes(6, method="smatrix")


def test_exhaustive_N4_matches_brute_force_over_all_2_16_matrices():
    # brute force here, independent of the package: every 4x4 0/1 matrix
    best, count = math.inf, 0
    rows = [r for r in itertools.product((0, 1), repeat=4)]
    allowed = [np.array(r, float) for r in rows if sum(r) >= 2]
    mats = np.array(list(itertools.product(allowed, repeat=4)))  # 11^4 = 14641 of the 2^16 have >= 2 ones per row
    assert len(mats) == 14641
    g = np.einsum("kij,kil->kjl", mats, mats)
    ok = np.abs(np.linalg.det(g)) > 1e-9
    f = np.trace(np.linalg.inv(g[ok]), axis1=1, axis2=2) / 4
    best = f.min()
    count = int(np.sum(f <= best + 1e-12))
    assert best == pytest.approx(25 / 36, rel=1e-12) and count > 0
    # the paper's matrix is one of the optimal ones
    assert F_numpy(["0011", "0101", "1001", "1110"]) == pytest.approx(best)
    res = search.exhaustive(4)
    assert res.optimal and res.F == pytest.approx(best, rel=1e-12)
    assert F_numpy(res.codes) == pytest.approx(best, rel=1e-12)
    assert all(c.count("1") >= 2 for c in res.codes)
    # the pruned search visits far fewer matrices; the unpruned one visits all 14641
    assert res.visited < 200
    full = search.exhaustive(4, symmetry=False)
    assert full.visited == 14641 and full.F == pytest.approx(best, rel=1e-12)
    # the package's own numpy reference agrees (count of optimal matrices included)
    ref_best, ref_count = search.exhaustive_numpy(4, 2)
    assert ref_best == pytest.approx(best) and ref_count == count


@pytest.mark.parametrize("n,k", [(3, 1), (3, 2), (4, 1), (4, 3), (5, 3)])
def test_exhaustive_pruning_loses_nothing(n, k):
    """Permutation pruning against a plain enumeration of every row set."""
    rows = [r for r in itertools.product((0, 1), repeat=n) if sum(r) >= k]
    best = math.inf
    for combo in itertools.combinations(rows, n):
        c = np.array(combo, float)
        g = c.T @ c
        if abs(np.linalg.det(g)) > 1e-9:
            best = min(best, np.trace(np.linalg.inv(g)) / n)
    res = search.exhaustive(n, min_light=k / n)
    assert res.min_ones == k
    assert res.F == pytest.approx(best, rel=1e-10)


def test_exhaustive_continuous_N4_gives_3_52_dB():
    res = search.exhaustive(4, continuous=True)
    assert matrices.db(res.F) == pytest.approx(3.52, abs=0.005) and res.optimal
    for c in res.codes:  # each row one run of >= 2 ones
        assert c.count("1") >= 2 and "1" * c.count("1") in c
    # brute force over all sets of 4 distinct contiguous codes
    runs = [c for c in ("".join("1" if s <= j < s + L else "0" for j in range(4)) for L in range(2, 5)
                        for s in range(5 - L))]
    best = min(F_numpy(combo) for combo in itertools.combinations(runs, 4)
               if abs(np.linalg.det(np.array([[int(ch) for ch in r] for r in combo], float))) > 1e-9)
    assert res.F == pytest.approx(best, rel=1e-10) == 2.25


def test_exhaustive_reaches_the_bound_at_N7_and_proves_N6():
    r7 = search.exhaustive(7)
    assert r7.F == pytest.approx(4 * 7 / 64, rel=1e-10) and r7.optimal
    r6 = search.exhaustive(6)
    assert r6.optimal and r6.F >= matrices.smatrix_bound(6) - 1e-12
    # greedy cannot beat a proven optimum, and finds it for small N
    g6 = search.greedy(6, restarts=8)
    assert g6.F >= r6.F - 1e-12
    for n in (4, 5, 7):
        assert search.greedy(n, restarts=16).F == pytest.approx(search.exhaustive(n).F, rel=1e-9)


def test_exhaustive_time_limit_returns_best_so_far():
    res = search.exhaustive(8, time_limit=0.2)
    assert not res.optimal and "time limit" in res.notes[0]
    assert res.F == pytest.approx(F_numpy(res.codes)) and res.F >= matrices.smatrix_bound(8)


@pytest.mark.parametrize("n", [8, 12, 16, 20])
def test_greedy_is_valid_and_near_the_bound(n):
    res = search.greedy(n, restarts=12, seed=1)
    c = res.matrix
    assert (c.sum(axis=1) >= math.ceil(n / 2)).all()
    assert res.F == pytest.approx(F_numpy(res.codes), rel=1e-9)
    bound = matrices.smatrix_bound(n)
    assert bound <= res.F < 1.25 * bound  # well inside the multiplex gain (F < 1)


def test_greedy_moves_are_scored_exactly():
    """The Sherman-Morrison scores of flips and swaps against direct inverses."""
    rng = np.random.default_rng(1)
    c = search._random_start(7, 3, rng, False, None, run=2)
    before = np.sum(np.linalg.inv(c) ** 2)
    c2, tr = search._local_search(c.copy(), 3, rng, False, None, 1)  # one move
    assert tr == pytest.approx(np.sum(np.linalg.inv(c2) ** 2), rel=1e-9) and tr < before
    assert np.abs(c2 - c).sum() in (1, 2) and (c2.sum(axis=1) >= 3).all()


def test_continuous_staircase_codes():
    for n in range(4, 13):
        st = search.staircase_codes(n, math.ceil(n / 2))
        assert F_numpy(matrices.matrix_to_codes(st)) == pytest.approx(2 + 1 / n, rel=1e-9)
    for n in (5, 7, 9):  # and they are what the exhaustive search finds best
        assert search.exhaustive(n, continuous=True).F == pytest.approx(2 + 1 / n, rel=1e-9)


def test_greedy_continuous_matches_exhaustive():
    for n in (5, 6, 8):
        e = search.exhaustive(n, continuous=True)
        g = search.greedy(n, continuous=True, restarts=16)
        assert g.F == pytest.approx(e.F, rel=1e-9)
        assert all("1" * c.count("1") in c for c in g.codes)


def test_min_light_constraint():
    res = search.find_codes(5, min_light=0.8)
    assert all(c.count("1") >= 4 for c in res.codes)
    with pytest.raises(UserError, match="min-light"):
        search.find_codes(4, min_light=1.5)


def test_box_matrix_F_grows_with_K_and_matches_its_closed_form():
    prev = 0
    for k in (1, 2, 5, 10, 30):
        a = matrices.box_matrix(4, k)
        # numpy directly, no package helper
        f = np.trace(np.linalg.inv(a.T @ a)) / a.shape[0]
        assert f == pytest.approx(matrices.box_noise_factor_closed_form(4, k), rel=1e-9)
        assert f > prev
        prev = f
    # box with K = 1 is the triangular code
    assert matrices.box_noise_factor_closed_form(4, 1) == pytest.approx(7 / 4)


def test_analysis_tables():
    rows = analysis.noise_vs_n(range(2, 9), k=30)
    by_n = {r.n: r for r in rows}
    assert by_n[4].coded == pytest.approx(25 / 36) and by_n[7].coded == pytest.approx(28 / 64)
    assert by_n[4].continuous == pytest.approx(9 / 4) and by_n[4].triangular == pytest.approx(7 / 4)
    for r in rows:
        assert r.point == pytest.approx(1.0)
        assert r.bound <= r.coded + 1e-12
        assert matrices.db(r.box) > 14  # ~K = 30: box does not improve with N
    kr = analysis.noise_vs_k(4, [1, 2, 4, 8, 16], ["0011", "0101", "1001", "1110"])
    assert all(r["coded"] == pytest.approx(25 / 36) for r in kr)  # frame independent: constant in K
    assert all(r["point"] == pytest.approx(1.0) for r in kr)
    box = [r["box"] for r in kr]
    assert all(b2 > b1 for b1, b2 in zip(box, box[1:], strict=False))
    text = analysis.format_tables(rows, kr, 30, 4)
    assert "-1.58" in text and "3.52" in text and "2.43" in text


@pytest.mark.parametrize("content,words", [
    ('{"codes": ["0011", "0101", "1001", "1111", "0110"]}', "5 codes of 4 slots"),
    ('{"codes": ["0011", "0101", "1001"]}', "3 codes of 4 slots"),
    ('{"codes": ["0012", "0101", "1001", "1110"]}', "other than 0 and 1"),
    ('{"codes": ["0011", "0011", "1001", "1110"]}', "singular"),
    ('{"codes": ["1100", "0011", "1111", "1001"]}', "singular"),
    ('{"codes": ["0011", "0101", "1001", "1110"], "n": 5}', "n = 5"),
    ('{"codes": ["0011", "0101", "100", "1110"]}', "slots"),
    ('{"code": ["0011"]}', "'codes' list"),
    ('{"codes": [0.5, 1, 0, 1]}', "0 and 1"),
    ("{not json", "not valid JSON"),
    ("0011\n0101\n1001\n0000\n", "never opens"),
])
def test_bad_code_files_get_clear_errors(tmp_path, content, words):
    p = tmp_path / "codes.json"
    p.write_text(content)
    with pytest.raises(UserError, match=words):
        matrices.read_code_file(str(p))


def test_code_file_round_trip_and_wrong_N(tmp_path):
    p = tmp_path / "c.json"
    matrices.write_code_file(str(p), ["0011", "0101", "1001", "1110"], method="exhaustive")
    doc = json.loads(p.read_text())
    assert doc["codes"] == ["0011", "0101", "1001", "1110"] and doc["F"] == pytest.approx(25 / 36)
    codes, _ = matrices.read_code_file(str(p))
    assert codes == doc["codes"]
    with pytest.raises(UserError, match="4 codes for 15 cameras"):
        matrices.read_code_file(str(p), n=15)
    txt = tmp_path / "c.txt"
    txt.write_text("# four cameras\n0011 cam0\n0101\n1001\n1110\n")
    assert matrices.read_code_file(str(txt))[0] == doc["codes"]
    with pytest.raises(UserError, match="no such code file"):
        matrices.read_code_file(str(tmp_path / "missing.json"))


def test_capture_reads_our_code_files(tmp_path):
    """tv-capture --codes FILE takes what tv-codedsr codes writes."""
    from tvtools.capture.cli import read_codes

    p = tmp_path / "c.json"
    matrices.write_code_file(str(p), matrices.matrix_to_codes(search.smatrix(7)))
    assert read_codes(str(p)) == json.loads(p.read_text())["codes"]
