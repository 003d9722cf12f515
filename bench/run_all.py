"""Run every benchmark in bench/ (``make bench``), each printing its table."""

from __future__ import annotations

import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent


def main() -> int:
    failed = 0
    for script in sorted(HERE.glob("*.py")):
        if script.name.startswith("_") or script.name == "run_all.py":
            continue
        print(f"== {script.name}", flush=True)
        failed |= subprocess.call([sys.executable, str(script)] + sys.argv[1:]) != 0
    return failed


if __name__ == "__main__":
    sys.exit(main())
