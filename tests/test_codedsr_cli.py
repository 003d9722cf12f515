"""tv-codedsr as real processes: code search output, one-line errors on bad
code files, the simulate -> reconstruct pipeline through files and pipes,
the man page (every option of every subcommand), the example script."""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tvtools.frames import read_all

ROOT = pathlib.Path(__file__).resolve().parents[1]


def run(args, **kw):
    return subprocess.run(args, capture_output=True, timeout=120, **kw)


def ok(r):
    assert r.returncode == 0, r.stderr.decode()
    return r


def one_line_error(r, *words):
    assert r.returncode == 2, r
    err = r.stderr.decode()
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def F_numpy(codes):
    c = np.array([[int(ch) for ch in w] for w in codes], float)
    return np.trace(np.linalg.inv(c.T @ c)) / len(codes)


def test_codes_prints_and_writes_the_code_file(tv, tmp_path):
    out = tmp_path / "c4.json"
    r = ok(run([tv("tv-codedsr"), "codes", "--n", "4", "-o", str(out)]))
    text = r.stdout.decode()
    assert "-1.5836 dB" in text and "optimal" in text
    doc = json.loads(out.read_text())
    assert len(doc["codes"]) == 4 and F_numpy(doc["codes"]) == pytest.approx(25 / 36)
    assert all(c.count("1") >= 2 for c in doc["codes"])
    r = ok(run([tv("tv-codedsr"), "codes", "--n", "15", "--json"]))
    doc = json.loads(r.stdout)
    assert doc["method"] == "smatrix" and F_numpy(doc["codes"]) == pytest.approx(60 / 256)
    r = ok(run([tv("tv-codedsr"), "codes", "--n", "4", "--continuous"]))
    assert "+3.5218 dB" in r.stdout.decode()
    one_line_error(run([tv("tv-codedsr"), "codes", "--n", "6", "--method", "smatrix"]), "no S-matrix for N = 6")
    one_line_error(run([tv("tv-codedsr"), "codes", "--n", "0"]), "--n must be at least 1")


def test_analyze_table(tv, tmp_path):
    r = ok(run([tv("tv-codedsr"), "analyze", "--n-max", "7", "--k-max", "8", "--json", str(tmp_path / "a.json")]))
    text = r.stdout.decode()
    line4 = next(ln for ln in text.splitlines() if ln.split()[:1] == ["4"])
    vals = line4.split()
    assert vals[1] == "0.00" and float(vals[3].rstrip("es*g")) == pytest.approx(-1.58, abs=0.005)
    assert float(vals[4]) == pytest.approx(2.43, abs=0.005) and float(vals[5].rstrip("esg")) == pytest.approx(3.52,
                                                                                                              abs=0.005)
    doc = json.loads((tmp_path / "a.json").read_text())
    box = [r["box"] for r in doc["vs_k"]]
    assert box == sorted(box) and len(set(round(r["coded"], 9) for r in doc["vs_k"])) == 1


def test_analyze_plot(tv, tmp_path):
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        one_line_error(run([tv("tv-codedsr"), "analyze", "--n-max", "4", "--plot", str(tmp_path / "p.png")]),
                       "matplotlib")
        return
    ok(run([tv("tv-codedsr"), "analyze", "--n-max", "5", "--k-max", "4", "--plot", str(tmp_path / "p.png")]))
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("content,words", [
    ('{"codes": ["0011", "0011", "1001", "1110"]}', "singular"),
    ('{"codes": ["0011", "0101", "1001"]}', "3 codes of 4 slots"),
    ('{"codes": ["0021", "0101", "1001", "1110"]}', "other than 0 and 1"),
    ('{"codes": ["0011", "0101", "1001", "1110"], "n": 3}', "n = 3"),
])
def test_bad_code_files_are_one_line_errors(tv, tmp_path, content, words):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    hs = tmp_path / "hs.tvf"
    _highspeed(tv, hs, 8)
    one_line_error(run([tv("tv-codedsr"), "simulate", "-i", str(hs), "--codes", str(bad), "-o",
                        str(tmp_path / "o.tvf")]), words)
    one_line_error(run([tv("tv-codedsr"), "reconstruct", "-i", str(hs), "--codes", str(bad), "-o",
                        str(tmp_path / "o.tvf")]), words)


def _highspeed(tv, path, frames, size="24x8", fps="1000"):
    ok(run([tv("tv-capture"), "--scene", "grating", "--size", size, "--fps", fps, "--dtype", "float32",
            "--frames", str(frames), "-q", "-o", str(path)]))


def test_pipeline_through_files_pipes_and_split(tv, tmp_path):
    hs = tmp_path / "hs.tvf"
    _highspeed(tv, hs, 32)
    _, truth, tmeta = read_all(hs)
    cams = tmp_path / "cams.tvf"
    ok(run([tv("tv-codedsr"), "simulate", "-i", str(hs), "--codes", "0011,0101,1001,1110", "-o", str(cams)]))
    h, cam_frames, metas = read_all(cams)
    assert [m.camera_id for m in metas[:4]] == [0, 1, 2, 3] and h.metadata["codedsr"]["u_scale"] == 3
    sr = tmp_path / "sr.tvf"
    ok(run([tv("tv-codedsr"), "reconstruct", "-i", str(cams), "-o", str(sr)]))
    oh, out, ometa = read_all(sr)
    assert out.shape == truth.shape
    assert np.abs(out - truth).max() / np.abs(truth).max() <= 1e-5
    for a, b in zip(ometa, tmeta, strict=True):
        assert a.t_start == pytest.approx(b.t_start, abs=1e-12) and a.t_end == pytest.approx(b.t_end, abs=1e-12)
    assert oh.fps == pytest.approx(1000) and oh.metadata["codedsr"]["F"] == pytest.approx(25 / 36)
    # split into one file per camera, then N inputs
    ok(run([tv("tv-codedsr"), "simulate", "-i", str(hs), "--codes", "0011,0101,1001,1110", "--split", "-o",
            str(tmp_path / "cam%d.tvf")]))
    r = ok(run([tv("tv-codedsr"), "reconstruct"] + sum((["-i", str(tmp_path / f"cam{c}.tvf")] for c in range(4)), [])
               + ["-o", str(tmp_path / "sr2.tvf")]))
    _, out2, _ = read_all(tmp_path / "sr2.tvf")
    np.testing.assert_allclose(out2, out, atol=1e-6)
    # a pipe: simulate | reconstruct, box with a warning-free regularised window
    p1 = subprocess.Popen([tv("tv-codedsr"), "simulate", "-i", str(hs), "--program", "box", "--cameras", "4"],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    r = subprocess.run([tv("tv-codedsr"), "reconstruct", "-o", str(tmp_path / "box.tvf"), "--window", "4"],
                       stdin=p1.stdout, capture_output=True, timeout=120)
    p1.stdout.close()
    assert p1.wait() == 0 and r.returncode == 0, r.stderr
    assert b"condition number" in r.stderr and b"warning" not in r.stderr
    _, box, _ = read_all(tmp_path / "box.tvf")
    assert box.shape == truth.shape


def test_reconstruct_align_file_and_errors(tv, tmp_path):
    hs = tmp_path / "hs.tvf"
    _highspeed(tv, hs, 16, size="24x16")
    cams = tmp_path / "cams.tvf"
    ok(run([tv("tv-codedsr"), "simulate", "-i", str(hs), "--codes", "0011,0101,1001,1110", "-o", str(cams)]))
    cal = tmp_path / "cal.json"
    shift = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    cal.write_text(json.dumps({"homographies": [shift] * 4}))
    r = ok(run([tv("tv-codedsr"), "reconstruct", "-i", str(cams), "--align", str(cal), "--crop", "20x12+2+2", "-o",
                str(tmp_path / "a.tvf")]))
    _, out, _ = read_all(tmp_path / "a.tvf")
    _, truth, _ = read_all(hs)
    np.testing.assert_allclose(out, truth[:, 2:14, 2:22], atol=1e-5)
    assert b"seen by every camera" in r.stderr
    cal.write_text(json.dumps({"homographies": [shift] * 3}))
    one_line_error(run([tv("tv-codedsr"), "reconstruct", "-i", str(cams), "--align", str(cal), "-o",
                        str(tmp_path / "b.tvf")]), "3 homographies for 4 cameras")
    one_line_error(run([tv("tv-codedsr"), "reconstruct", "-i", str(hs), "-o", str(tmp_path / "c.tvf")]),
                   "cannot tell how the cameras sampled")
    one_line_error(run([tv("tv-codedsr"), "simulate", "-i", str(hs), "-o", str(tmp_path / "d.tvf")]),
                   "give --codes")
    # a 4-camera stream read with 3 codes
    one_line_error(run([tv("tv-codedsr"), "reconstruct", "-i", str(cams), "--codes", "001,010,100", "-o",
                        str(tmp_path / "e.tvf")]), "taken by 4 cameras", "--codes gives 3")


def test_align_command_on_shifted_views(tv, tmp_path):
    from tvtools.frames import Frame, FrameMeta, StreamHeader, open_writer

    ys, xs = np.mgrid[0:64, 0:80].astype(float)

    def scene(x, y):
        return 0.5 + 0.2 * np.sin(x / 5.0) * np.cos(y / 7.0) + 0.1 * np.sin((x + 2 * y) / 11.0)

    views = [scene(xs, ys), 2 * scene(xs + 1.5, ys - 0.75)]  # camera 1 sees ref point (x + 1.5, y - 0.75)
    path = tmp_path / "views.tvf"
    h = StreamHeader.for_array(views[0].astype(np.float32), fps=10.0)
    with open_writer(path, h) as w:
        for c, v in enumerate(views):
            w.write(Frame(v.astype(np.float32), FrameMeta(index=c, t_start=0.0, t_end=0.05, camera_id=c)))
    out = tmp_path / "cal.json"
    ok(run([tv("tv-codedsr"), "align", "-i", str(path), "--codes", "10,11", "-o", str(out)]))
    doc = json.loads(out.read_text())
    np.testing.assert_allclose(np.array(doc["homographies"][1]), [[1, 0, 1.5], [0, 1, -0.75], [0, 0, 1]], atol=0.02)


def test_help_version_and_a_closed_pipe(tv, tmp_path):
    for sub in ([], ["codes"], ["analyze"], ["simulate"], ["reconstruct"], ["align"]):
        r = ok(run([tv("tv-codedsr")] + sub + ["--help"]))
        assert b"Examples:" in r.stdout and r.stderr == b""
    assert ok(run([tv("tv-codedsr"), "--version"])).stdout.startswith(b"tvtools ")
    code = "import sys; import tvtools.codedsr.cli; print(sorted(m for m in ('numba', 'scipy', 'imageio') " \
           "if m in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "[]"
    hs = tmp_path / "hs.tvf"
    _highspeed(tv, hs, 400, size="64x64")
    p = subprocess.Popen([tv("tv-codedsr"), "simulate", "-i", str(hs), "--codes", "0011,0101,1001,1110"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.read(1000)
    p.stdout.close()
    assert p.wait(timeout=60) == 141 and b"Traceback" not in p.stderr.read()


def man_problems(path):
    """Every option of every subcommand documented in its own .SS section
    (the common ones once, before the sections), and nothing more: the
    project's man-page check, on a copy of the pages holding ``path``."""
    import shutil
    import tempfile

    from tvtools.cli import manpages

    with tempfile.TemporaryDirectory() as d:
        for f in (ROOT / "man").glob("*.1"):
            shutil.copy(f, d)
        shutil.copy(path, pathlib.Path(d) / "tv-codedsr.1")
        return [p.removeprefix("tv-codedsr.1: ") for p in manpages.check(pathlib.Path(d)) if p.startswith("tv-codedsr")]


def test_man_page_documents_every_option_of_every_subcommand(tmp_path):
    page = ROOT / "man" / "tv-codedsr.1"
    assert man_problems(page) == []
    # the check can fail: an option dropped from one section, another misspelt
    text = page.read_text()
    bad = tmp_path / "tv-codedsr.1"
    bad.write_text(text.replace(".BI \\-\\-photons", ".BI \\-\\-fotons").replace(
        ".BI \\-\\-window", ".BI \\-\\-windows"))
    problems = man_problems(bad)
    assert "simulate: option --photons is not documented" in problems
    assert any(p.startswith("simulate: documents --fotons") for p in problems)
    assert "reconstruct: option --window is not documented" in problems


def test_example_script_runs(tmp_path):
    env = dict(os.environ, SIZE="32x24", FRAMES="32", SIGMA="0.05",
               PATH=str(pathlib.Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    r = subprocess.run(["bash", str(ROOT / "examples" / "codedsr.sh"), str(tmp_path / "out")], capture_output=True,
                       timeout=300, env=env)
    assert r.returncode == 0, r.stderr.decode()[-2000:]
    mse = {ln.split()[0]: float(ln.split()[2]) for ln in (tmp_path / "out" / "mse.txt").read_text().splitlines()}
    assert mse["coded"] == pytest.approx(0.05**2 * 25 / 36, rel=0.15)  # 32 frames of 32x24: a 5 % standard error
    assert mse["point"] == pytest.approx(0.05**2, rel=0.15) and mse["box0"] > mse["coded"]
    assert len(list((tmp_path / "out" / "coded_png").glob("*.png"))) == 4
