"""The process-wide OpenMP spin setting (tvtools/openmp.py): every module of
parallel kernels sets it at import, before Numba starts its threads, and a
user's own setting wins."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

MODULES = ["tvtools.aeiflow._kernels", "tvtools.fourier._kernels", "tvtools.prefilter.numba_kernels",
           "tvtools.codedsr._kernels", "tvtools.scenes._kernels", "tvtools.smear._kernels"]


def _spin_after_import(module: str, **env) -> str:
    base = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    code = f"import os, {module}; print(os.environ.get('GOMP_SPINCOUNT'))"
    r = subprocess.run([sys.executable, "-c", code], env={**base, **env}, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


@pytest.mark.parametrize("module", MODULES)
def test_kernel_modules_set_a_short_spin_unless_the_user_chose(module):
    assert _spin_after_import(module) == "1000"
    assert _spin_after_import(module, GOMP_SPINCOUNT="77") == "77"
    assert _spin_after_import(module, OMP_WAIT_POLICY="active") == "None"


def test_commands_set_it_before_running():
    base = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}
    code = ("import os, click\nfrom tvtools.cli.common import run\n"
            "@click.command()\ndef c():\n    print(os.environ.get('GOMP_SPINCOUNT'))\n"
            "raise SystemExit(run(c, 'tv-test', []))")
    r = subprocess.run([sys.executable, "-c", code], env=base, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "1000", r.stderr
