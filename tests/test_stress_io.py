"""Long-stream stress runs of the frame formats (``make stress``)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

WRITER = """
import sys, numpy as np
from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer
n, fmt = int(sys.argv[1]), sys.argv[2]
frame = np.zeros((48, 64), np.uint16)
with open_writer("-", StreamHeader.for_array(frame, fps=10000.0), format=fmt) as w:
    for i in range(n):
        frame[0, :4] = (i & 0xFFFF, (i >> 16) & 0xFFFF, 7, 9)
        w.write(Frame(frame, FrameMeta.regular(i, 10000.0, 5e-5)))
"""

READER = """
import sys
from tvtools.frames import open_reader
n = 0
with open_reader("-") as r:
    buf = r.header.empty_frame()
    while (f := r.read(out=buf)) is not None:
        i = int(buf[0, 0]) | (int(buf[0, 1]) << 16)
        assert i == n and buf[0, 2] == 7 and buf[0, 3] == 9, (i, n)
        # the exposure window is exact for every frame, however long the stream
        end = n / 10000.0 + 5e-5 if sys.argv[1] == "tvf" else (n + 1) / 10000.0  # plain y4m: whole period
        assert f.meta.t_start == n / 10000.0 and f.meta.t_end == end
        n += 1
# VmHWM, not ru_maxrss (which carries the parent's peak across fork + exec)
print(n, [int(ln.split()[1]) for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0])
"""


@pytest.mark.stress
@pytest.mark.parametrize("fmt", ["tvf", "y4m"])
def test_million_frames_through_a_pipe(fmt):
    n = int(os.environ.get("TVTOOLS_STRESS_FRAMES", 1_000_000))
    w = subprocess.Popen([sys.executable, "-c", WRITER, str(n), fmt], stdout=subprocess.PIPE)
    r = subprocess.run([sys.executable, "-c", READER, fmt], stdin=w.stdout, capture_output=True, text=True, timeout=3600)
    w.stdout.close()
    assert w.wait() == 0 and r.returncode == 0, r.stderr
    count, rss = map(int, r.stdout.split())
    assert count == n and rss < 150 * 1024
