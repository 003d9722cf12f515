"""The robustness sweep: every command against one catalogue of bad inputs.

Each command (and the frame-reading subcommands of the groups) is run as a
real process on the same catalogue: empty input, garbage, a stream cut inside
a frame and one cut before its end record, a frame whose size disagrees with
its header, NaN samples, zero frames, one frame, a 100000x100000 header and
one over the memory limit, two inputs of different sizes or rates, a stdout
closed by its reader, Ctrl-C while reading a slow pipe. The documented
behaviour (``man/tvtools.7``, ``tvtools/cli/common.py``) is asserted for every
cell: one clear line on stderr naming the problem and exit status 2, no
traceback, no hang (every process runs under a timeout), and the frames
produced before a stream error kept intact (the same frames a clean stream of
the good prefix gives); a closed stdout ends quietly (141), Ctrl-C with 130
and a finished, readable output.

The broken inputs are made here byte by byte from ``docs/FORMAT.md``, and the
outputs are parsed the same way, independently of ``tvtools.frames``.

``python tests/test_robustness.py --table`` runs the whole sweep and rewrites
the catalogue x command table in ``docs/ROBUSTNESS.md`` from the same cells.
A command whose ``--help`` fails (not written yet: ``tv-smear``) is skipped,
and joins the sweep once it exists.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import pathlib
import re
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

try:
    import pytest
except ImportError:  # pragma: no cover - the --table mode runs without pytest too
    pytest = None

ROOT = pathlib.Path(__file__).resolve().parents[1]
TIMEOUT = 90  # seconds: a command that runs this long on a catalogue input hangs

# -- the native stream, from docs/FORMAT.md -----------------------------------
MAGIC = b"\x89TVF\r\n\x1a\n"
PRE = struct.Struct("<8sHHI")  # magic, major, minor, header JSON length
REC = struct.Struct("<4sIQqdddiI")  # FRAM, tags length, payload length, index, t0, t1, gain, camera, flags
END = struct.Struct("<4sIQ")  # TEND, 0, frame count


@dataclasses.dataclass
class Stream:
    """A .tvf stream split into its byte-level parts (docs/FORMAT.md)."""

    header: dict
    records: list[bytes]  # each a whole FRAM record: 56-byte head, tags, samples
    ended: bool  # the TEND record was there
    tail: bytes = b""  # bytes after the last whole record (a cut record)

    @classmethod
    def parse(cls, data: bytes) -> Stream:
        if len(data) < PRE.size or data[:8] != MAGIC:
            raise ValueError("not a tvf stream")
        _, _, _, hlen = PRE.unpack_from(data)
        header = json.loads(data[PRE.size:PRE.size + hlen])
        pos, records, ended = PRE.size + hlen, [], False
        while pos + 4 <= len(data):
            tag = data[pos:pos + 4]
            if tag == b"TEND":
                _, _, count = END.unpack_from(data, pos)
                assert count == len(records) and pos + END.size == len(data), "bad end record"
                ended, pos = True, pos + END.size
                break
            assert tag == b"FRAM", f"bad record tag {tag!r}"
            if pos + REC.size > len(data):
                break
            _, tlen, plen = REC.unpack_from(data, pos)[:3]
            n = REC.size + tlen + plen
            if pos + n > len(data):
                break
            records.append(data[pos:pos + n])
            pos += n
        return cls(header, records, ended, data[pos:])

    @staticmethod
    def header_bytes(header: dict) -> bytes:
        body = json.dumps(header).encode()
        return PRE.pack(MAGIC, 1, 0, len(body)) + body

    def bytes(self, records=None, end=True) -> bytes:
        records = self.records if records is None else records
        return (self.header_bytes(self.header) + b"".join(records)
                + (END.pack(b"TEND", 0, len(records)) if end else b""))

    def meta(self, i: int) -> tuple:
        return REC.unpack_from(self.records[i])[3:8]  # index, t_start, t_end, gain, camera_id

    def payload(self, i: int) -> np.ndarray:
        h, rec = self.header, self.records[i]
        tlen = REC.unpack_from(rec)[1]
        shape = (h["height"], h["width"]) + ((h["channels"],) if h["channels"] > 1 else ())
        return np.frombuffer(rec[REC.size + tlen:], dtype=np.dtype(h["dtype"]).newbyteorder("<")).reshape(shape)

    @staticmethod
    def with_payload(rec: bytes, samples: np.ndarray) -> bytes:
        head = list(REC.unpack_from(rec))
        tlen = head[1]
        raw = np.ascontiguousarray(samples).astype(samples.dtype.newbyteorder("<")).tobytes()
        head[2] = len(raw)
        return REC.pack(*head) + rec[REC.size:REC.size + tlen] + raw


def frames_of(path: pathlib.Path) -> Stream | None:
    """The output stream at ``path`` (None: no file or not a stream)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    try:
        return Stream.parse(data)
    except (ValueError, AssertionError):
        return None


# -- the bases: one small, good input per command ------------------------------

def tool(name: str) -> str:
    p = pathlib.Path(sys.executable).with_name(name)
    return str(p) if p.exists() else (shutil.which(name) or name)


def run(args, timeout=TIMEOUT, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, timeout=timeout, **kw)


def _capture(path, *args):
    r = run([tool("tv-capture"), "-q", *args, "-o", str(path)])
    assert r.returncode == 0, r.stderr.decode()


def make_bases(d: pathlib.Path) -> dict[str, pathlib.Path]:
    """The good inputs of the sweep (fixed seeds: deterministic)."""
    from concurrent.futures import ThreadPoolExecutor

    d.mkdir(parents=True, exist_ok=True)
    b = {k: d / f"{k}.tvf" for k in ("hs", "cams", "aei", "views", "big", "long", "stop")}
    jobs = {
        # a 480 Hz float32 grating: 48 frames, 6 outputs at 60 Hz, 12 coded frame times
        "hs": ("--scene", "grating", "--size", "16x8", "--fps", "480", "--dtype", "float32", "--frames", "48"),
        # short, long, short, ... : 4 triples sharing their short exposures
        "aei": ("--scene", "square", "--size", "48x32", "--program", "alternate", "--dtype", "float32",
                "--frames", "9"),
        # stop-motion: a figure holding still for each shot and jumping between them
        "stop": ("--scene", "stopmotion", "--param", "fps=24", "--size", "64x48", "--fps", "24",
                 "--exposure", "0.1ms", "--dtype", "float32", "--frames", "12"),
        # larger streams, for a stdout closed by its reader: outputs of many pipe buffers
        "big": ("--scene", "grating", "--size", "128x64", "--fps", "480", "--dtype", "float32", "--frames", "96"),
        "long": ("--scene", "grating", "--size", "4x4", "--fps", "480", "--dtype", "float32", "--frames", "3000"),
    }
    with ThreadPoolExecutor(4) as pool:
        for f in [pool.submit(_capture, b[k], *args) for k, args in jobs.items()]:
            f.result()
        sims = [pool.submit(run, [tool("tv-codedsr"), "-q", "simulate", "-i", str(b["hs"]), "--codes",
                                  "0011,0101,1001,1110", *extra])
                for extra in (["-o", str(b["cams"])], ["--split", "-o", str(d / "cam%d.tvf")])]
        for f in sims:
            assert f.result().returncode == 0, f.result().stderr.decode()
    # two views of a smooth pattern (camera 1 shifted and twice as bright) for tv-codedsr align
    ys, xs = np.mgrid[0:32, 0:40].astype(float)

    def view(x, y):
        return 0.5 + 0.2 * np.sin(x / 5.0) * np.cos(y / 7.0) + 0.1 * np.sin((x + 2 * y) / 11.0)

    hdr = {"width": 40, "height": 32, "channels": 1, "dtype": "float32", "layout": "mono", "fps": 10.0,
           "black_level": 0.0, "white_level": 1.0, "metadata": {}}
    recs = []
    for c, v in enumerate([view(xs, ys), 2 * view(xs + 1.5, ys - 0.75)]):
        head = REC.pack(b"FRAM", 0, 0, c, 0.0, 0.05, 1.0, c, 0)
        recs.append(Stream.with_payload(head, v.astype(np.float32)))
    b["views"].write_bytes(Stream(hdr, recs, True).bytes())
    return b


# -- the commands ---------------------------------------------------------------

@dataclasses.dataclass
class Target:
    """One column: a command line taking ``inputs`` and writing ``out``."""

    name: str  # as shown in the table
    base: str  # its good input (a key of make_bases)
    cut: int  # the frame at which a stream goes bad (frames before it are good)
    argv: Callable[[list[str], str, pathlib.Path], list[str]]  # (inputs, frame output, folder) -> command line
    frames_out: bool = True  # writes frames to ``out`` (else text or JSON)
    two: Callable[[list[str], str, pathlib.Path], list[str]] | None = None  # the same with two inputs of a kind
    two_kind: str = ""  # what the two inputs are, for the table
    stdin: bool = True  # reads a stream from - (else: files only)
    clean_end_extra: int = 0  # frames only a clean end of the input adds (after an error they are not written)

    @property
    def exe(self) -> str:
        return self.name.split()[0]


def _fourier(mode):
    extra = ["--gain", "0=0"] if mode == "edit" else []
    return lambda i, o, w: [tool("tv-fourier"), mode, "-i", i[0], "--window", "8", "--hop", "4", *extra, "-o", o]


def _codedsr_two(ins, out, work):
    return [tool("tv-codedsr"), "reconstruct"] + sum((["-i", i] for i in ins), []) + ["-o", out]


TARGETS = [
    Target("tv-info", "hs", 40, lambda i, o, w: [tool("tv-info"), i[0]], frames_out=False),
    Target("tv-convert", "hs", 40, lambda i, o, w: [tool("tv-convert"), "-i", i[0], "-o", o]),
    Target("tv-capture", "hs", 40, lambda i, o, w: [tool("tv-capture"), "--driver", "replay", "--source", i[0],
                                                 "--fps", "120", "-o", o]),
    Target("tv-prefilter", "hs", 40, lambda i, o, w: [tool("tv-prefilter"), "-i", i[0], "--rate", "60",
                                                   "--kernel", "fullbox", "-o", o],
           two=lambda i, o, w: [tool("tv-prefilter"), "-i", i[0], "--rate", "60", "--kernel", "fullbox",
                             "--black-frame", i[1], "-o", o], two_kind="--black-frame"),
    *[Target(f"tv-fourier {m}", "hs", 40, _fourier(m)) for m in ("power", "maxfreq", "edit")],
    Target("tv-fourier spectrum", "hs", 40,
           lambda i, o, w: [tool("tv-fourier"), "spectrum", "-i", i[0], "--window", "8", "--hop", "4",
                         "-o", str(w / "spectrum.npz") if o != "-" else "-"], frames_out=False),
    Target("tv-codedsr simulate", "hs", 40,
           lambda i, o, w: [tool("tv-codedsr"), "simulate", "-i", i[0], "--codes", "0011,0101,1001,1110", "-o", o]),
    Target("tv-codedsr reconstruct", "cams", 40, lambda i, o, w: _codedsr_two(i[:1], o, w), two=_codedsr_two,
           two_kind="-i per camera"),
    Target("tv-codedsr align", "views", 1,
           lambda i, o, w: [tool("tv-codedsr"), "align", "-i", i[0], "--codes", "10,11", "-o",
                         str(w / "calib.json")], frames_out=False,
           two=lambda i, o, w: [tool("tv-codedsr"), "align", "-i", i[0], "-i", i[1], "--codes", "10,11", "-o",
                             str(w / "calib.json")], two_kind="-i per camera"),
    Target("tv-aeiflow", "aei", 5,
           lambda i, o, w: [tool("tv-aeiflow"), *i, "--preset", "fast", "-o",
                         str(w / "flow%02d.npz"), "--interpolate", "2",
                         "--frames-output", o],
           two=lambda i, o, w: [tool("tv-aeiflow"), *i, "--preset", "fast", "-o",
                             str(w / "flow.npz"), "--interpolate", "2",
                             "--frames-output", o], two_kind="three files",
           clean_end_extra=1),  # the closing frame of the last triple (its I2), written at a clean end only
    # written by someone else right now: joins the sweep once `tv-smear --help` works
    Target("tv-smear", "stop", 8, lambda i, o, w: [tool("tv-smear"), "-i", i[0], "--refine", "none", "-o", o]),
]


def available(t: Target) -> bool:
    try:
        return run([tool(t.exe), *t.name.split()[1:], "--help"], timeout=30).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


# -- the catalogue ----------------------------------------------------------------

@dataclasses.dataclass
class Cell:
    """What one command did with one catalogue input."""

    rc: int
    stderr: str
    out: Stream | None  # the frame output, parsed
    expect: Stream | None = None  # what the good frames alone give (stream errors, Ctrl-C)
    note: str = ""  # n/a, or what went wrong in the harness
    stdout: bytes = b""


CASES: dict[str, str] = {  # name -> what it is, for the table
    "empty": "empty stdin",
    "garbage": "4 KiB of random bytes in `garbage.tvf`",
    "cut-mid-frame": "a stream cut inside a frame (after 40 good frames; aeiflow 5, align 1)",
    "cut-before-end": "every frame, no end record",
    "wrong-size": "a frame one row shorter than the header says (after the good frames)",
    "nan": "one NaN sample in a float32 frame (after the good frames)",
    "zero-frames": "a valid header and end record, no frames",
    "one-frame": "a stream of one frame",
    "huge-header": "a header claiming 100000x100000",
    "over-limit": "a 40000x40000 float32 header (6 GiB frames, over the 2 GiB limit)",
    "two-sizes": "two inputs of different sizes",
    "two-rates": "two inputs of different rates (one played 1.5x faster: rate and frame times)",
    "closed-stdout": "stdout closed by its reader after 100 bytes (`\\| head -c 100`)",
    "ctrl-c": "SIGINT while reading a slow pipe (half the stream arrived)",
}
QUIET = {"empty", "garbage", "cut-mid-frame", "cut-before-end", "wrong-size", "nan", "huge-header", "over-limit",
         "two-sizes", "two-rates"}  # run with --quiet: an error is then the only line on stderr


@dataclasses.dataclass(frozen=True)
class Spec:
    """The documented outcome of a cell."""

    kind: str  # error | ok | pipe | interrupt | n/a
    words: tuple[str, ...] = ()  # error: in the message; ok: in a warning line
    frames: int | None = None  # ok: frames written (with the end record)
    stdout: tuple[str, ...] = ()  # ok: in the text on stdout


ERROR_WORDS = {
    "empty": ("stdin", "empty"),
    "garbage": ("garbage.tvf", "not a tvtools stream"),
    "cut-mid-frame": ("cut.tvf", "inside frame"),
    "cut-before-end": ("noend.tvf", "without its end record"),
    "wrong-size": ("size.tvf", "bytes", "the header promises"),
    "nan": ("nan.tvf", "NaN"),
    "huge-header": ("100000",),
    "over-limit": ("40000x40000", "GiB"),
}

# One 480 Hz frame (or none) completes nothing that spans several: a 60 Hz fullbox output needs 8 input frames, a
# 120 Hz replay frame 4 sub-frames, a DFT window 8 frames, a coded frame time 4 sub-frames and 4 cameras.
_NOTHING = "no"
SPECIAL: dict[tuple[str, str], Spec] = {
    ("tv-info", "nan"): Spec("ok", stdout=("1 NaN/Inf samples in 1 frame(s)",)),  # --nonfinite keep: reported
    ("tv-info", "zero-frames"): Spec("ok", stdout=("frames:    0",)),
    ("tv-info", "one-frame"): Spec("ok", stdout=("frames:    1",)),
    ("tv-convert", "zero-frames"): Spec("ok", frames=0),
    ("tv-convert", "one-frame"): Spec("ok", frames=1),
    ("tv-capture", "zero-frames"): Spec("ok", ("no frames",), frames=0),
    ("tv-capture", "one-frame"): Spec("ok", ("no frames",), frames=0),
    ("tv-prefilter", "zero-frames"): Spec("ok", ("no complete output frame",), frames=0),
    ("tv-prefilter", "one-frame"): Spec("ok", ("no complete output frame",), frames=0),
    ("tv-codedsr simulate", "zero-frames"): Spec("ok", ("shorter than one frame time",), frames=0),
    ("tv-codedsr simulate", "one-frame"): Spec("ok", ("shorter than one frame time",), frames=0),
    ("tv-codedsr reconstruct", "zero-frames"): Spec("ok", ("holds no frames",), frames=0),
    ("tv-codedsr reconstruct", "one-frame"): Spec("ok", ("incomplete frame time",), frames=0),
    ("tv-codedsr align", "zero-frames"): Spec("error", ("one view per camera",)),
    ("tv-codedsr align", "one-frame"): Spec("error", ("camera(s) 1", "one view per camera")),
    ("tv-codedsr align", "cut-before-end"): Spec("ok"),  # it reads the frame time it aligns (--block 0), no more
    ("tv-aeiflow", "zero-frames"): Spec("error", ("zero.tvf", "no short-long-short triple")),
    ("tv-aeiflow", "one-frame"): Spec("error", ("one.tvf", "no short-long-short triple")),
    ("tv-prefilter", "two-sizes"): Spec("error", ("--black-frame", "(6, 16)", "(8, 16)")),
    ("tv-codedsr reconstruct", "two-sizes"): Spec("error", ("cam1.tvf", "16x6")),
    ("tv-codedsr align", "two-sizes"): Spec("error", ("differ in size",)),
    ("tv-aeiflow", "two-sizes"): Spec("error", ("differ in size", "48x30")),
    # a dark frame is the mean of its frames, and alignment uses one still per camera: their timing is not used
    ("tv-prefilter", "two-rates"): Spec("ok", frames=6),
    ("tv-codedsr align", "two-rates"): Spec("ok"),
    ("tv-codedsr reconstruct", "two-rates"): Spec("error", ("camera 1",)),
    ("tv-aeiflow", "two-rates"): Spec("error", ("short exposures must end before and start after the long one",)),
}
SPECIAL[("tv-smear", "zero-frames")] = Spec("ok", ("no input frames",), frames=0)
SPECIAL[("tv-smear", "one-frame")] = Spec("ok", frames=1)  # one output frame per input frame
for _m in ("power", "maxfreq", "edit", "spectrum"):
    for _c in ("zero-frames", "one-frame"):
        SPECIAL[(f"tv-fourier {_m}", _c)] = Spec("ok", ("fewer than the 8-frame window",),
                                                 frames=None if _m == "spectrum" else 0)

# Cells that break the documented behaviour in files this sweep may not change: (target, case) -> why.
# They run as strict xfails, so the sweep notices when they are fixed.
KNOWN: dict[tuple[str, str], str] = {}

# Commands that rightly hold their frames until more input arrives than the ctrl-c cell's half stream gives:
# the cell signals them once their output has begun (the stream header) instead of waiting for a frame.
HOLDS_FRAMES: dict[str, str] = {
    "tv-smear": "from a pipe it smears only once its plate is final (--median-frames frames, 50 by default)",
    **{f"tv-fourier {m}": "from a pipe it transforms a chunk at a time: nothing comes out before the chunk (as many "
       "frames as fit 8 MiB, 16 to 256: 256 here) fills or the input ends" for m in ("power", "maxfreq", "edit")},
}


def spec(t: Target, case: str) -> Spec:
    """The documented outcome of ``case`` for ``t``."""
    if (t.name, case) in SPECIAL:
        return SPECIAL[(t.name, case)]
    if case in ("two-sizes", "two-rates"):
        return Spec("n/a") if t.two is None else Spec("error")
    if case == "closed-stdout":
        return Spec("n/a") if t.name == "tv-codedsr align" else Spec("pipe")
    if case == "ctrl-c":
        return Spec("interrupt") if t.stdin else Spec("n/a")
    return Spec("error", ERROR_WORDS.get(case, ()))


def _write(d: pathlib.Path, name: str, data: bytes) -> str:
    p = d / name
    p.write_bytes(data)
    return str(p)


def catalogue_input(case: str, base: Stream, cut: int, d: pathlib.Path) -> tuple[str, bytes | None, Stream | None]:
    """(the input argument, stdin bytes or None, the clean stream of the good frames or None)."""
    recs = base.records
    if case == "empty":
        return "-", b"", None
    if case == "garbage":
        rng = np.random.default_rng(9)
        return _write(d, "garbage.tvf", rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()), None, None
    if case == "cut-mid-frame":
        data = base.bytes(recs[:cut], end=False) + recs[cut][: len(recs[cut]) // 2]
        return _write(d, "cut.tvf", data), None, Stream(base.header, recs[:cut], True)
    if case == "cut-before-end":
        return _write(d, "noend.tvf", base.bytes(end=False)), None, base
    if case == "wrong-size":
        bad = Stream.with_payload(recs[cut], base.payload(cut)[:-1])  # one row short
        return (_write(d, "size.tvf", base.bytes(recs[:cut] + [bad] + recs[cut + 1:])), None,
                Stream(base.header, recs[:cut], True))
    if case == "nan":
        frame = base.payload(cut).copy()
        frame[frame.shape[0] // 2, 1] = np.nan
        nan = Stream.with_payload(recs[cut], frame)
        return (_write(d, "nan.tvf", base.bytes(recs[:cut] + [nan] + recs[cut + 1:])), None,
                Stream(base.header, recs[:cut], True))
    if case == "zero-frames":
        return _write(d, "zero.tvf", base.bytes([])), None, None
    if case == "one-frame":
        return _write(d, "one.tvf", base.bytes(recs[:1])), None, Stream(base.header, recs[:1], True)
    if case in ("huge-header", "over-limit"):
        n = 100000 if case == "huge-header" else 40000
        h = dict(base.header, width=n, height=n)
        return _write(d, f"{case}.tvf", Stream(h, [], True).bytes()), None, None
    raise KeyError(case)


def _other_size(base: Stream) -> Stream:
    """The base stream cropped by two rows (same rate, same times)."""
    h = dict(base.header, height=base.header["height"] - 2)
    return Stream(h, [Stream.with_payload(r, base.payload(i)[:-2]) for i, r in enumerate(base.records)], True)


def _other_rate(base: Stream, factor: float = 1.5) -> Stream:
    """The base stream played ``factor`` times faster: rate and every exposure window scaled."""
    h = dict(base.header, fps=(base.header["fps"] or 1.0) * factor)
    recs = []
    for r in base.records:
        head = list(REC.unpack_from(r))
        head[4], head[5] = head[4] / factor, head[5] / factor
        recs.append(REC.pack(*head) + r[REC.size:])
    return Stream(h, recs, True)


def two_inputs(case: str, t: Target, base: Stream, d: pathlib.Path, bases) -> list[str]:
    """The inputs of a two-input case: the base and its differently sized or timed twin."""
    change = _other_size if case == "two-sizes" else _other_rate
    if t.name == "tv-codedsr reconstruct":  # one file per camera, camera 1 altered
        cams = [Stream.parse((bases["hs"].parent / f"cam{c}.tvf").read_bytes()) for c in range(4)]
        cams[1] = change(cams[1])
        return [_write(d, f"cam{c}.tvf", s.bytes()) for c, s in enumerate(cams)]
    if t.name == "tv-aeiflow":  # short, long, short as three one-frame files, the last altered
        files = [Stream(base.header, [base.records[k]], True) for k in range(3)]
        files[2] = change(files[2])
        return [_write(d, f"aei{k}.tvf", s.bytes()) for k, s in enumerate(files)]
    if t.name == "tv-codedsr align":  # one view per file
        views = [Stream(base.header, [r], True) for r in base.records]
        views[1] = change(views[1])
        return [_write(d, f"view{k}.tvf", s.bytes()) for k, s in enumerate(views)]
    return [str(bases[t.base]), _write(d, "other.tvf", change(base).bytes())]


def _quiet(t: Target, argv: list[str]) -> list[str]:
    k = len(t.name.split())  # after the command and its subcommand or mode
    return argv[:k] + ["-q"] + argv[k:]


_REFS: dict[tuple[str, bytes], Stream | None] = {}
_REF_LOCKS: dict[tuple[str, bytes], threading.Lock] = {}
_LOCK = threading.Lock()


def _reference(t: Target, clean: Stream, d: pathlib.Path) -> Stream | None:
    """What the command writes for a clean stream of the good frames alone (one run per distinct stream: the
    cases cut at the same frame share it). tv-convert with no options copies frames as they are: its reference
    is that stream itself, not a run of the command."""
    if not t.frames_out:
        return None
    if t.name == "tv-convert":
        return clean
    data = clean.bytes()
    key = (t.name, hashlib.sha256(data).digest())
    with _LOCK:
        lock = _REF_LOCKS.setdefault(key, threading.Lock())
    with lock:
        if key not in _REFS:
            d.mkdir(parents=True, exist_ok=True)
            src = _write(d, "clean.tvf", data)
            out = d / "clean_out.tvf"
            r = run(_quiet(t, t.argv([src], str(out), d)))
            assert r.returncode == 0, (t.name, r.stderr.decode())
            _REFS[key] = frames_of(out)
    return _REFS[key]


def run_cell(t: Target, case: str, bases: dict[str, pathlib.Path], d: pathlib.Path) -> Cell:
    """Run one command on one catalogue input; no assertion (see check_cell)."""
    d.mkdir(parents=True, exist_ok=True)
    base = Stream.parse(bases[t.base].read_bytes())
    out = d / "out.tvf"
    if spec(t, case).kind == "n/a":
        why = {"closed-stdout": "writes a JSON file (-o required)", "ctrl-c": "reads files only"}
        return Cell(-1, "", None, note="n/a: " + why.get(case, "one input"))
    if case == "closed-stdout":
        return _closed_stdout(t, bases, d)
    if case == "ctrl-c":
        return _ctrl_c(t, base, d)
    if case in ("two-sizes", "two-rates"):
        argv, stdin, clean = t.two(two_inputs(case, t, base, d, bases), str(out), d), b"", None
    else:
        src, stdin, clean = catalogue_input(case, base, t.cut, d)
        argv = t.argv([src], str(out), d)
        if case == "one-frame" and t.name != "tv-convert":
            clean = None  # the frame itself is tv-convert's reference; the others' outputs are specified
    r = run(_quiet(t, argv) if case in QUIET else argv, input=stdin)
    cell = Cell(r.returncode, r.stderr.decode(errors="replace"), frames_of(out), stdout=r.stdout)
    if clean is not None and (r.returncode != 0 or t.name == "tv-convert"):
        cell.expect = _reference(t, clean, d / "ref")
    return cell


def _closed_stdout(t: Target, bases, d: pathlib.Path) -> Cell:
    """The command writes to a pipe whose reader takes 100 bytes and closes it. Its output is several pipe
    buffers long, so it must meet the closed pipe (it cannot finish first)."""
    src = bases["long" if t.name == "tv-info" else "big"]
    if t.name == "tv-codedsr reconstruct":
        src = d / "bigcams.tvf"
        r = run([tool("tv-codedsr"), "-q", "simulate", "-i", str(bases["big"]), "--codes", "0011,0101,1001,1110",
                 "-o", str(src)])
        assert r.returncode == 0, r.stderr
    if t.name == "tv-aeiflow":
        src = d / "bigaei.tvf"
        _capture(src, "--scene", "square", "--size", "64x48", "--program", "alternate", "--dtype", "float32",
                 "--frames", "3")
    argv = t.argv([str(src)], "-", d)
    if t.name == "tv-info":
        argv.insert(1, "--frames")  # 3000 lines of text
    if t.name == "tv-aeiflow":
        # 121 interpolated 64x48 float32 frames, 1.4 MiB: more than the 1 MiB pipe buffer the writer asks for
        # (with 11 frames, 135 KiB, the whole output could land in the buffer before head closed it: exit 0)
        argv[argv.index("--interpolate") + 1] = "120"
    cmd = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    head = subprocess.Popen(["head", "-c", "100"], stdin=cmd.stdout, stdout=subprocess.PIPE)
    cmd.stdout.close()
    try:
        got = head.communicate(timeout=TIMEOUT)[0]
        err = cmd.communicate(timeout=TIMEOUT)[1]
    finally:
        for p in (cmd, head):
            if p.poll() is None:
                p.kill()
                p.wait()
    return Cell(cmd.returncode, err.decode(errors="replace"), None, stdout=got)


SLOW_PRODUCER = """
import sys, time
data = open(sys.argv[1], "rb").read()
out = sys.stdout.buffer
out.write(data)
out.flush()
time.sleep(float(sys.argv[2]))  # the pipe stays open, with no more frames: the reader waits
"""


def _ctrl_c(t: Target, base: Stream, d: pathlib.Path) -> Cell:
    """The first half of the stream arrives at once, then the pipe stays open and silent. The output goes to
    stdout (a file appears only when it is finished: writers write files atomically); SIGINT once a whole
    output frame came out (text outputs: after 3 s), or after 60 s (8 s where it is known to write nothing)."""
    half = Stream(base.header, base.records[: max(len(base.records) // 2, 1)], True)
    part = _write(d, "half.tvf", half.bytes(end=False))
    prod = subprocess.Popen([sys.executable, "-c", SLOW_PRODUCER, part, str(TIMEOUT)], stdout=subprocess.PIPE)
    # SIGINT at its default in the child, whatever pytest inherited (a background job ignores it)
    cmd = subprocess.Popen(t.argv(["-"], "-" if t.frames_out else str(d / "out.tvf"), d), stdin=prod.stdout,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    prod.stdout.close()
    got, err = bytearray(), bytearray()

    def drain(f, buf):
        while chunk := f.read1(65536):
            buf += chunk

    readers = [threading.Thread(target=drain, args=fb, daemon=True) for fb in ((cmd.stdout, got), (cmd.stderr, err))]
    for th in readers:
        th.start()
    try:
        t0 = time.monotonic()
        patience = 8 if (t.name, "ctrl-c") in KNOWN else 60  # a loaded machine starts numba slowly
        while time.monotonic() < t0 + patience and cmd.poll() is None:
            if t.name in HOLDS_FRAMES and got:
                time.sleep(1.0)  # its header is out: it is reading; give it a moment to take the frames
                break
            if t.frames_out:
                with contextlib.suppress(ValueError, AssertionError, json.JSONDecodeError):
                    if Stream.parse(bytes(got)).records:
                        break
            elif time.monotonic() > t0 + 3:
                break
            time.sleep(0.1)
        signalled = cmd.poll() is None
        if signalled:
            cmd.send_signal(signal.SIGINT)
        cmd.wait(timeout=TIMEOUT)
        for th in readers:
            th.join(timeout=TIMEOUT)
    finally:
        for p in (cmd, prod):
            if p.poll() is None:
                p.kill()
                p.wait()
    out = None
    if t.frames_out:
        with contextlib.suppress(ValueError, AssertionError, json.JSONDecodeError):
            out = Stream.parse(bytes(got))
    cell = Cell(cmd.returncode, err.decode(errors="replace"), out, stdout=bytes(got),
                note="" if signalled else "it ended before the signal")
    cell.expect = _reference(t, half, d / "ref")
    return cell


# -- what each cell must do ---------------------------------------------------------

def check_cell(t: Target, case: str, c: Cell) -> None:
    """Assert the documented outcome (``spec``) of one cell."""
    s = spec(t, case)
    err, where = c.stderr, f"{t.name} / {case}"
    assert "Traceback" not in err, f"{where}: traceback\n{err}"
    if s.kind == "n/a":
        assert c.rc == -1, where
        return
    assert c.note == "", f"{where}: {c.note}"
    if s.kind == "pipe":  # quiet, like SIGPIPE: no error line
        assert c.rc == 141, f"{where}: exit {c.rc}, stderr {err!r}"
        assert len(c.stdout) == 100 and not [ln for ln in err.splitlines() if "error" in ln.lower()], err
        return
    if s.kind == "interrupt":
        assert c.rc == 130, f"{where}: exit {c.rc}, stderr {err!r}"
        if t.frames_out:
            _check_kept(where, c, ended=True, interrupted=True)
        return
    if s.kind == "ok":
        assert c.rc == 0, f"{where}: exit {c.rc}, stderr {err!r}"
        for w in s.words:
            assert any(": warning: " in ln and w in ln for ln in err.splitlines()), f"{where}: no warning {w!r}"
        for w in s.stdout:
            assert w in c.stdout.decode(), f"{where}: {w!r} not on stdout"
        if s.frames is not None:
            assert c.out is not None and c.out.ended and not c.out.tail, f"{where}: no complete output"
            assert len(c.out.records) == s.frames, f"{where}: {len(c.out.records)} frames, not {s.frames}"
        if c.expect is not None:  # tv-convert: the frames themselves
            _check_kept(where, c, ended=True)
        return
    # an error: exit 2 and one line (the command runs with --quiet), naming the problem
    assert c.rc == 2, f"{where}: exit {c.rc}, stderr {err!r}"
    assert err.endswith("\n") and err.count("\n") == 1 and err.startswith(t.exe + ": "), f"{where}: {err!r}"
    for w in s.words:
        assert w.lower() in err.lower(), f"{where}: {w!r} not in {err!r}"
    if c.expect is not None:
        _check_kept(where, c, ended=False, extra=t.clean_end_extra)
    elif t.frames_out and c.out is not None:  # an error before any frame: nothing, or a header and no frame
        assert not c.out.records and not c.out.ended, f"{where}: {len(c.out.records)} frames before the error"


def _check_kept(where: str, c: Cell, ended: bool, interrupted: bool = False, extra: int = 0) -> None:
    """The frames produced before the error (or the signal): each one whole and the same, metadata and
    samples, as the good frames alone give (less the ``extra`` frames only a clean end adds). After an error
    the output lacks its end record (the truncation travels downstream); after Ctrl-C it is finished with one."""
    got, ref = c.out, c.expect
    assert ref is not None and ref.records, f"{where}: the good frames alone give no output"
    assert got is not None, f"{where}: no output stream"
    assert got.tail == b"" and got.ended == ended, f"{where}: end record {got.ended}, {len(got.tail)} stray bytes"
    n = len(got.records)
    if interrupted:  # the signal may come before the last of them was written, never before the first
        assert 1 <= n <= len(ref.records), f"{where}: {n} frames kept, the good frames give {len(ref.records)}"
    else:
        want = len(ref.records) - extra
        assert n == want, f"{where}: {n} frames kept, the good frames give {want} (before a clean end)"
    for i in range(n):
        assert got.meta(i) == ref.meta(i), f"{where}: frame {i}: {got.meta(i)} != {ref.meta(i)}"
        np.testing.assert_array_equal(got.payload(i), ref.payload(i), err_msg=f"{where}: frame {i}")


def describe(t: Target, case: str, c: Cell) -> str:
    """The table's cell text."""
    if c.rc == -1:
        return c.note or "n/a"
    if "Traceback" in c.stderr:
        return f"**exit {c.rc}, traceback**"
    lines = c.stderr.strip().splitlines()
    msg = lines[-1] if lines else ""
    msg = msg.split(": ", 1)[1] if ": " in msg else msg
    msg = re.sub(r"\S*/(?=[^/\s]+\.(tvf|npz|json)\b)", "", msg)  # file names, not this machine's folders
    msg = msg.replace("|", "\\|")
    if len(msg) > 120:
        msg = msg[:117] + "..."
    kept = ""
    if c.out is not None and t.frames_out:
        kept = f"{len(c.out.records)} frame{'s' if len(c.out.records) != 1 else ''}"
        kept += ", end record" if c.out.ended else ", no end record"
    if case == "closed-stdout":
        return f"exit {c.rc}, quiet" if not lines else f"exit {c.rc}: {msg}"
    if case == "ctrl-c":
        return f"exit {c.rc}" + (f"; {kept}" if kept else "")
    if c.rc == 0:
        warning = next((ln.split(": warning: ", 1)[1] for ln in lines if ": warning: " in ln), "")
        text = "ok" + (f": {kept}" if kept else "")
        if spec(t, case).stdout:
            text += f"; reports “{spec(t, case).stdout[0]}”"
        return text + (f"; warning: {warning}" if warning else "")
    if c.rc == 2:
        return f"exit 2: {msg}" + (f" ({kept.replace(',', ' kept,', 1)})" if kept and c.out.records else "")
    return f"**exit {c.rc}**: {msg}"


# -- pytest -------------------------------------------------------------------------

WORKERS = 4  # cells run this many at a time: most of a cell is process start-up and waiting on pipes


class Sweep:
    """The selected cells, run WORKERS at a time in the order the tests ask for them."""

    def __init__(self, bases, root: pathlib.Path, wanted: list[tuple[Target, str]]):
        from concurrent.futures import ThreadPoolExecutor

        self.bases, self.root = bases, root
        self.pool = ThreadPoolExecutor(WORKERS)
        self.avail: dict[str, object] = {}
        self.cells: dict[tuple[str, str], object] = {}
        for t, case in wanted:
            self._submit(t, case)

    def _submit(self, t: Target, case: str):
        key = (t.name, case)
        if t.name not in self.avail:
            self.avail[t.name] = self.pool.submit(available, t)
        if key not in self.cells:
            def job(t=t, case=case):
                if not self.avail[t.name].result():
                    return None
                return run_cell(t, case, self.bases, self.root / f"{t.name.replace(' ', '-')}-{case}")
            self.cells[key] = self.pool.submit(job)
        return self.cells[key]

    def get(self, t: Target, case: str) -> Cell | None:
        return self._submit(t, case).result()


if pytest is not None:
    @pytest.fixture(scope="module")
    def sweep(request, tmp_path_factory):
        root = tmp_path_factory.mktemp("sweep")
        bases = make_bases(root / "bases")
        by_name = {t.name: t for t in TARGETS}
        wanted = [(by_name[item.callspec.params["target"].name], item.callspec.params["case"])
                  for item in request.session.items
                  if getattr(item, "originalname", None) == "test_cell" and item.module.__name__ == __name__]
        s = Sweep(bases, root, wanted)
        yield s
        s.pool.shutdown(wait=True, cancel_futures=True)

    @pytest.mark.parametrize("case", list(CASES))
    @pytest.mark.parametrize("target", TARGETS, ids=[t.name.replace(" ", "-") for t in TARGETS])
    def test_cell(target, case, sweep):
        """One command on one catalogue input: its documented outcome (``spec``)."""
        cell = sweep.get(target, case)
        if cell is None:
            pytest.skip(f"{target.name} --help fails (not written yet)")
        why = KNOWN.get((target.name, case))
        if why is None:
            check_cell(target, case, cell)
            return
        try:
            check_cell(target, case, cell)
        except AssertionError as exc:
            pytest.xfail(f"{why}: {str(exc).splitlines()[0]}")
        pytest.fail(f"{target.name} / {case} is listed in KNOWN but now behaves as documented: remove it")

    def test_catalogue_inputs_are_what_they_claim(tmp_path):
        """The broken inputs, read by tvtools' own reader: each fails the way the catalogue says, after the
        good frames (so a cell's error is the one its row names)."""
        from tvtools.frames import open_reader
        from tvtools.frames.errors import UserError

        src = tmp_path / "g.tvf"
        hdr = {"width": 4, "height": 8, "channels": 1, "dtype": "float32", "layout": "mono", "fps": 10.0,
               "black_level": 0.0, "white_level": 1.0, "metadata": {}}
        frames = np.arange(6 * 32, dtype=np.float32).reshape(6, 8, 4) / 100
        recs = [Stream.with_payload(REC.pack(b"FRAM", 0, 0, i, i / 10, i / 10 + 0.05, 1.0, 0, 0), f)
                for i, f in enumerate(frames)]
        base = Stream(hdr, recs, True)
        src.write_bytes(base.bytes())
        assert Stream.parse(src.read_bytes()) == base
        expect = {"cut-mid-frame": "inside frame 4", "cut-before-end": "without its end record",
                  "wrong-size": "frame 4 has 112 bytes", "nan": "frame 4 holds 1 NaN", "huge-header": "100000",
                  "over-limit": "6.0 GiB"}
        for case, words in expect.items():
            path, _, clean = catalogue_input(case, base, 4, tmp_path)
            got = []
            with pytest.raises(UserError, match=re.escape(words)):
                with open_reader(path) as r:
                    got.extend(f.data.copy() for f in r)
            good = 6 if case == "cut-before-end" else 4 if clean is not None else 0
            assert len(got) == good and all(np.array_equal(g, f) for g, f in zip(got, frames[:len(got)], strict=True))
        assert _other_rate(base).meta(2)[1] == pytest.approx(0.2 / 1.5)
        assert _other_size(base).payload(0).shape == (6, 4)


# -- the table in docs/ROBUSTNESS.md --------------------------------------------------

def table(work: pathlib.Path) -> str:
    """Run the whole sweep; the Markdown of docs/ROBUSTNESS.md's table."""
    bases = make_bases(work / "bases")
    sw = Sweep(bases, work, [(t, c) for c in CASES for t in TARGETS])
    skipped = [t.name for t in TARGETS if sw.get(t, "empty") is None]
    targets = [t for t in TARGETS if t.name not in skipped]
    rows, failures = [], []
    for case, what in CASES.items():
        for t in targets:
            c = sw.get(t, case)
            mark = ""
            try:
                check_cell(t, case, c)
            except AssertionError as exc:
                known = KNOWN.get((t.name, case))
                mark = " ✗ (known)" if known else " ✗"
                failures.append(f"`{t.name}` / {case}: {str(exc).splitlines()[0]}" + (f" ({known})" if known else ""))
            rows.append((case, what, t, c, describe(t, case, c) + mark, mark))
            print(f"{case:15s} {t.name:24s} {rows[-1][4]}", file=sys.stderr)
    sw.pool.shutdown()
    return _markdown(rows, targets, skipped, failures)


def _short(t: Target, case: str, c: Cell, mark: str) -> str:
    """A matrix cell: the exit status, and what came out."""
    if c.rc == -1:
        return "–"
    text = "ok" if c.rc == 0 else str(c.rc)
    if t.frames_out and c.out is not None and case != "closed-stdout":
        if c.out.ended:
            text += f" ({len(c.out.records)})"
        elif c.out.records:
            text += f" +{len(c.out.records)}"
    return text + ("✗" if mark else "")


def _markdown(rows, targets, skipped, failures) -> str:
    cols = [t.name.replace("tv-", "").replace(" ", " ") for t in targets]
    out = ["| input | " + " | ".join(f"`{c}`" for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    by_case: dict[str, list] = {}
    for r in rows:
        by_case.setdefault(r[0], []).append(r)
    for case, rs in by_case.items():
        out.append(f"| {case} | " + " | ".join(_short(t, case, c, m) for _, _, t, c, _, m in rs) + " |")
    out += ["", "Statuses: 2 user error (one line), 130 interrupted, 141 closed pipe, ok 0; `+N`: N frames kept "
            "before the error (no end record); `(N)`: N frames, with the end record; – not applicable; "
            "✗ breaks the documented behaviour.", ""]
    out += ["### Every cell", "", "| input | command | outcome |", "| --- | --- | --- |"]
    last = None
    for case, what, t, _, text, _ in rows:
        first = f"**{case}**: {what}" if case != last else ""
        last = case
        out.append(f"| {first} | `{t.name}` | {text} |")
    notes = []
    if skipped:
        notes.append("Not in the sweep yet (their `--help` fails): " + ", ".join(f"`{s}`" for s in skipped) + ".")
    if failures:
        notes.append("Cells marked ✗ break the documented behaviour:\n\n" + "\n".join(f"- {f}" for f in failures))
    return "\n".join(out) + "\n" + ("\n" + "\n\n".join(notes) + "\n" if notes else "")


BEGIN, END_MARK = "<!-- BEGIN TABLE (python tests/test_robustness.py --table) -->", "<!-- END TABLE -->"


def write_table(doc: pathlib.Path, text: str) -> None:
    old = doc.read_text()
    a, b = old.index(BEGIN) + len(BEGIN), old.index(END_MARK)
    doc.write_text(old[:a] + "\n" + text + old[b:])


if __name__ == "__main__":
    import tempfile

    if sys.argv[1:] != ["--table"]:
        sys.exit("usage: python tests/test_robustness.py --table   (rewrites the table in docs/ROBUSTNESS.md)")
    with tempfile.TemporaryDirectory() as tmp:
        text = table(pathlib.Path(tmp))
    write_table(ROOT / "docs" / "ROBUSTNESS.md", text)
    print("wrote the table in docs/ROBUSTNESS.md", file=sys.stderr)
