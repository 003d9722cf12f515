"""Shared test fixtures.

Tests that read the real files in ``../shared/data/`` take them through
``shared_data``: where the folder is absent (a user's clone) they skip with
the reason, and under ``TVTOOLS_REQUIRE_SHARED_DATA=1`` (set by ``.ci/run``)
they fail instead, so CI always runs them.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def _require() -> bool:
    return os.environ.get("TVTOOLS_REQUIRE_SHARED_DATA", "") not in ("", "0")


@pytest.fixture
def shared_data():
    """``shared_data("camera_raw/RAW_KODAK_DC50.KDC")`` -> pathlib.Path."""

    def get(rel: str) -> pathlib.Path:
        p = SHARED_DATA / rel
        if not p.exists():
            msg = f"../shared/data/{rel} is absent (only the project's shared data folder has it)"
            if _require():
                pytest.fail(msg + " and TVTOOLS_REQUIRE_SHARED_DATA is set")
            pytest.skip(msg)
        return p

    return get


@pytest.fixture(scope="session")
def ffmpeg_exe() -> str:
    """The real ffmpeg that imageio-ffmpeg ships."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def tool(name: str) -> str:
    """Path of an installed console script (``tv-info``...), next to the
    running interpreter so the venv's scripts are found."""
    p = pathlib.Path(sys.executable).with_name(name)
    if p.exists():
        return str(p)
    found = shutil.which(name)
    if not found:
        pytest.fail(f"console script {name} is not installed (pip install -e .)")
    return found


@pytest.fixture
def tv():
    return tool


@pytest.fixture
def fifo_reader():
    """``read(path) -> (thread, bytearray)``: a thread that opens the named pipe ``path`` for reading and
    collects everything written into it (join the thread, then look at the bytes)."""
    import threading

    def read(path):
        got = bytearray()

        def consume():
            with open(path, "rb") as f:
                got.extend(f.read())

        th = threading.Thread(target=consume, daemon=True)
        th.start()
        return th, got

    return read
