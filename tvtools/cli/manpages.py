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
}

_OPT = re.compile(r"(?<![\w-])--([a-z0-9][a-z0-9-]*)")


def command_options(module: str) -> set[str]:
    cmd = importlib.import_module(module).cli
    names = set()
    for p in cmd.params:
        for o in getattr(p, "opts", []) + getattr(p, "secondary_opts", []):
            if o.startswith("--"):
                names.add(o[2:])
    names.add("help")
    return names


def page_options(path: pathlib.Path) -> set[str]:
    """Long options named in the page's OPTIONS section."""
    text = path.read_text().replace("\\-", "-")
    m = re.search(r"^\.SH OPTIONS\s*$(.*?)(?=^\.SH )", text, re.M | re.S)
    return set(_OPT.findall(m.group(1) if m else ""))


def check(man_dir: pathlib.Path) -> list[str]:
    problems = []
    for name, module in COMMANDS.items():
        page = man_dir / f"{name}.1"
        if not page.exists():
            problems.append(f"{page}: missing")
            continue
        have, documented = command_options(module), page_options(page)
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
