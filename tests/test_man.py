"""Man pages agree with the commands' options (and the check can fail)."""

from __future__ import annotations

import pathlib

from tvtools.cli import manpages

MAN = pathlib.Path(__file__).resolve().parents[1] / "man"


def test_pages_document_every_option():
    assert manpages.check(MAN) == []
    assert (MAN / "tvtools.7").exists()


def test_check_catches_a_missing_and_an_extra_option(tmp_path):
    for name in manpages.COMMANDS:
        text = (MAN / f"{name}.1").read_text()
        (tmp_path / f"{name}.1").write_text(text)
    page = tmp_path / "tv-convert.1"
    text = page.read_text().replace(r".BR \-\-demosaic", r".BR \-\-demosaik").replace(".B \\-\\-demosaic", ".B \\-\\-demosaik")
    page.write_text(text)
    problems = manpages.check(tmp_path)
    assert any("--demosaic is not documented" in p for p in problems)
    assert any("--demosaik" in p for p in problems)
