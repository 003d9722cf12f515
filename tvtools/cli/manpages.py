"""Check that each command's man page documents exactly its options.

``python -m tvtools.cli.manpages --check man`` exits 1 listing every option
a command has and its page lacks, or a page documents and the command
lacks. Used by ``make man``, ``make lint`` and the tests.
"""

from __future__ import annotations

import importlib
import pathlib
import re
import sys

#: command -> module holding its click command ``cli`` (implemented tools only)
COMMANDS = {
    "tv-info": "tvtools.info",
    "tv-convert": "tvtools.convert",
    "tv-capture": "tvtools.capture.cli",
    "tv-codedsr": "tvtools.codedsr.cli",
    "tv-prefilter": "tvtools.prefilter.cli",
    "tv-fourier": "tvtools.fourier.cli",
    "tv-aeiflow": "tvtools.aeiflow.cli",
    "tv-smear": "tvtools.smear.cli",
}

_OPT = re.compile(r"(?<![\w-])--([a-z0-9][a-z0-9-]*)")


def _long_options(cmd) -> set[str]:
    names = {"help"}
    for p in cmd.params:
        for o in getattr(p, "opts", []) + getattr(p, "secondary_opts", []):
            if o.startswith("--"):
                names.add(o[2:])
    return names


def command_options(module: str) -> set[str]:
    """Long options of a command (for a group: the group's own)."""
    return _long_options(importlib.import_module(module).cli)


def _options_section(path: pathlib.Path) -> str:
    text = path.read_text().replace("\\-", "-")
    m = re.search(r"^\.SH OPTIONS\s*$(.*?)(?=^\.SH )", text, re.M | re.S)
    return m.group(1) if m else ""


def page_options(path: pathlib.Path) -> set[str]:
    """Long options named in the page's OPTIONS section."""
    return set(_OPT.findall(_options_section(path)))


def _check_group(name: str, cmd, page: pathlib.Path) -> list[str]:
    """A command group: the group's options before the first ``.SS``, each
    subcommand's in its own ``.SS "tv-x SUB"`` subsection."""
    parts = re.split(r'^\.SS "?' + re.escape(name) + r' (\w+)"?\s*$', _options_section(page), flags=re.M)
    common = set(_OPT.findall(parts[0]))
    sections = {parts[i]: set(_OPT.findall(parts[i + 1])) for i in range(1, len(parts), 2)}
    problems = [f"{page.name}: group option --{o} is not documented" for o in sorted(_long_options(cmd) - common)]
    problems += [f"{page.name}: no section for subcommand {s}" for s in sorted(set(cmd.commands) - set(sections))]
    problems += [f"{page.name}: section for {s}, which {name} does not have" for s in sorted(set(sections) - set(cmd.commands))]
    for sub, subcmd in cmd.commands.items():
        have, documented = _long_options(subcmd), sections.get(sub, set())
        problems += [f"{page.name}: {sub}: option --{o} is not documented" for o in sorted(have - documented - common)]
        problems += [f"{page.name}: {sub}: documents --{o}, which {name} {sub} does not have"
                     for o in sorted(documented - have)]
    return problems


def check(man_dir: pathlib.Path) -> list[str]:
    import click

    problems = []
    for name, module in COMMANDS.items():
        page = man_dir / f"{name}.1"
        if not page.exists():
            problems.append(f"{page}: missing")
            continue
        cmd = importlib.import_module(module).cli
        if isinstance(cmd, click.Group):
            problems += _check_group(name, cmd, page)
            continue
        have, documented = _long_options(cmd), page_options(page)
        for o in sorted(have - documented):
            problems.append(f"{page.name}: option --{o} is not documented")
        for o in sorted(documented - have):
            problems.append(f"{page.name}: documents --{o}, which {name} does not have")
    return problems


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    man_dir = pathlib.Path(argv[-1] if argv else "man")
    problems = check(man_dir)
    for p in problems:
        print(p, file=sys.stderr)
    if not problems:
        print(f"man pages in {man_dir}/ agree with {len(COMMANDS)} commands' options")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
