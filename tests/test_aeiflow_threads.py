"""tv-aeiflow's threads: the OpenMP spin setting, the per-level choice
between all threads and one, and results that do not depend on the thread
count (issue 7: 2 threads used to be 3-6x slower than 1 on a busy machine)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from tvtools.aeiflow import aei_flow, api, solver, tvl1_flow


def texture(h, w, seed):
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    return gaussian_filter(rng.random((h, w)), 2.0).astype(np.float32)


def test_quiet_spin_sets_a_short_spin_unless_the_user_chose(monkeypatch):
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    assert api.quiet_spin() is True
    assert os.environ["GOMP_SPINCOUNT"] == api.GOMP_SPIN == "1000"
    monkeypatch.setenv("GOMP_SPINCOUNT", "123")
    assert api.quiet_spin() is False and os.environ["GOMP_SPINCOUNT"] == "123"
    monkeypatch.delenv("GOMP_SPINCOUNT")
    monkeypatch.setenv("OMP_WAIT_POLICY", "active")
    assert api.quiet_spin() is False and "GOMP_SPINCOUNT" not in os.environ


def test_the_spin_is_set_before_numba_starts_its_threads():
    # a fresh process: after the first solve the variable is in the environment that libgomp read
    code = textwrap.dedent("""
        import os, numpy as np
        os.environ.pop("GOMP_SPINCOUNT", None); os.environ.pop("OMP_WAIT_POLICY", None)
        from tvtools.aeiflow import tvl1_flow
        a = np.random.default_rng(0).random((24, 24)).astype(np.float32)
        tvl1_flow(a, np.roll(a, 1, axis=1))
        import numba
        print(os.environ.get("GOMP_SPINCOUNT"), numba.threading_layer())
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300,
                         check=True).stdout.split()
    assert out[0] == "1000", out


class _FakeNumba:
    def __init__(self, n):
        self.n = n
        self.calls = []

    def get_num_threads(self):
        return self.n

    def set_num_threads(self, n):
        self.calls.append(n)


@pytest.mark.parametrize("t2, t1, want", [(3.0, 1.0, 1), (1.0, 3.0, 2)])
def test_thread_tuner_keeps_the_faster_per_tile_iteration(t2, t1, want):
    tuner = solver.ThreadTuner("numpy")
    tuner.numba, tuner.n = _FakeNumba(2), 2
    tuner.level(5)
    assert tuner.threads(0) == 2
    tuner.record(2, t2, 10)
    assert tuner.threads(1) == 1
    tuner.record(1, t1, 10)
    assert [tuner.threads(w) for w in range(2, 5)] == [want] * 3
    assert tuner.chosen == want
    tuner.level(1)                       # one warp: nothing to compare, all threads
    assert tuner.threads(0) == 2
    tuner.restore()
    assert tuner.numba.calls[-1] == 2


def test_thread_tuner_normalises_by_the_work_done():
    # 2 threads took longer in seconds but visited 4x the tiles: faster per tile-iteration
    tuner = solver.ThreadTuner("numpy")
    tuner.numba, tuner.n = _FakeNumba(2), 2
    tuner.level(4)
    tuner.threads(0)
    tuner.record(2, 2.0, 40)
    tuner.threads(1)
    tuner.record(1, 1.0, 10)
    assert tuner.threads(2) == 2


def test_tuning_off_always_uses_the_threads_asked_for(monkeypatch):
    monkeypatch.setattr(solver, "TUNE_THREADS", False)
    tuner = solver.ThreadTuner("numpy")
    tuner.numba, tuner.n = _FakeNumba(2), 2
    tuner.level(5)
    assert [tuner.threads(w) for w in range(5)] == [2] * 5


def test_results_do_not_depend_on_the_thread_count():
    i1 = texture(64, 80, 3)
    i2 = np.roll(i1, (1, 2), axis=(0, 1))
    b = 0.5 * (i1 + i2)
    one = aei_flow(i1, b, i2, preset="fast", threads=1)
    two = aei_flow(i1, b, i2, preset="fast", threads=2)
    assert all(lv.threads == 1 for lv in one.info.levels)
    for a, c in ((one.w1, two.w1), (one.w2, two.w2), (one.s, two.s), (one.forward, two.forward)):
        np.testing.assert_array_equal(a, c)
    f1 = tvl1_flow(i1, i2, preset="fast", threads=1)
    f2 = tvl1_flow(i1, i2, preset="fast", threads=2)
    np.testing.assert_array_equal(f1, f2)
    # and the answer is the translation (independent check that both are right, not just equal)
    assert abs(np.median(f2[8:-8, 8:-8, 0]) - 2) < 0.1 and abs(np.median(f2[8:-8, 8:-8, 1]) - 1) < 0.1


@pytest.mark.parametrize("bands", [2, 3, 5])
def test_banded_inner_steps_do_not_depend_on_the_band_count(bands):
    """The w and s inner iterations cut the rows into one band per thread and
    recompute each band's halo row: 1 band and several give the same bits,
    with tiles switching off on the way (and the same tiles). The band count
    is given to the compiled cores directly (the public wrappers pass the
    thread count), so more bands than this machine has threads are tested."""
    from tvtools.aeiflow import _kernels as K

    h, w = 45, 84
    rng = np.random.default_rng(3)
    coef = rng.normal(0, 0.05, (h, w, 12)).astype(np.float32)
    fx, fy, ox, oy = (rng.normal(0, 1, (h, w)).astype(np.float32) for _ in range(4))
    s = rng.uniform(0.05, 0.95, (h, w)).astype(np.float32)
    table = rng.uniform(0, 0.1, (h, w, 9)).astype(np.float32)
    # a quiet left part (2 tile columns): no residual at w = 0, a flat s table at s = 0.5; its tiles freeze
    coef[:, :40] = 0
    for a in (fx, fy, ox, oy):
        a[:, :40] = 0
    s[:, :40] = 0.5
    table[:, :40] = 0.05
    g = rng.uniform(0.2, 1, (h, w)).astype(np.float32)
    outs = []
    for n in (1, bands):
        ux, uy, vx, vy = fx.copy(), fy.copy(), fx.copy(), fy.copy()
        d = [np.zeros((h, w), np.float32) for _ in range(4)]
        act = np.ones((3, 6), np.uint8)
        r1 = K._aei_inner_w(coef, 2, ux, uy, vx, vy, ox, oy, s, *d, 0.2, 0.03, 0.3, 0.125, 0.001, 1, 10, 0.0,
                            0.01, act, g, n)
        us, vs = s.copy(), s.copy()
        ds = [np.zeros((h, w), np.float32) for _ in range(2)]
        a2 = np.ones((3, 6), np.uint8)
        r2 = K._aei_inner_s_search(table, us, vs, *ds, 0.3, 0.3, 0.125, 10, 0.0, 0.003, a2, g, n)
        outs.append((r1, r2, act, a2, ux, uy, vx, vy, *d, us, vs, *ds))
    assert outs[0][0][1] < outs[0][0][0] * 18 and outs[0][1][1] < outs[0][1][0] * 18   # some tiles switched off
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.stress
def test_two_threads_are_not_slower_than_one():
    """225x320 AEI field, balanced, best of 3, interleaved, in a fresh process
    (so that libgomp starts with tv-aeiflow's spin setting)."""
    code = textwrap.dedent("""
        import time, numpy as np
        from scipy.ndimage import gaussian_filter
        from tvtools.aeiflow import aei_flow
        rng = np.random.default_rng(0)
        i1 = gaussian_filter(rng.random((225, 320)), 2.0).astype(np.float32)
        i2 = np.roll(i1, (2, 3), axis=(0, 1))
        b = np.mean([np.roll(i1, (k, k), axis=(0, 1)) for k in range(3)], axis=0)
        best = {1: 1e9, 2: 1e9}
        aei_flow(i1, b, i2, threads=2)
        for _ in range(3):
            for n in (1, 2):
                t = time.perf_counter(); aei_flow(i1, b, i2, threads=n); best[n] = min(best[n], time.perf_counter() - t)
        print(best[1], best[2])
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    t1, t2 = map(float, subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                                       timeout=600, check=True).stdout.split())
    assert t2 <= 1.25 * t1, (t1, t2)


def test_a_level_after_a_clear_win_of_all_threads_skips_the_probe():
    tuner = solver.ThreadTuner("numpy")
    tuner.numba, tuner.n = _FakeNumba(2), 2

    def run_level(t2, t1):
        tuner.level(5)
        used = []
        for w in range(5):
            n = tuner.threads(w)
            used.append(n)
            tuner.record(n, t2 if n == 2 else t1, 1)
        tuner.end_level()
        return used

    assert run_level(0.5, 1.0) == [2, 1, 2, 2, 2]       # probed: 2 threads clearly faster
    assert run_level(0.5, 1.0) == [2] * 5               # so the next level does not probe
    assert run_level(0.9, 1.0) == [2, 1, 2, 2, 2]       # ... and the one after does again
    assert run_level(0.9, 1.0) == [2, 1, 2, 2, 2]       # 0.9 is not a clear win: keep probing
    assert run_level(2.0, 1.0) == [2, 1, 1, 1, 1]       # one thread faster
    assert run_level(2.0, 1.0) == [2, 1, 1, 1, 1]
