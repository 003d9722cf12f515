"""Rewrite the stored references of the golden pipeline tests.

Run it only when a change of a pipeline's output is intended (a fixed bug, a
better algorithm, a new pipeline), from the repository root:

    .venv/bin/python tests/golden/regen.py

then review ``git diff tests/golden`` and say in the commit why the outputs
changed. It runs every pipeline of ``tests/test_golden.py`` against the
installed commands and writes ``tests/golden/checksums.json`` (exact
checksums) and ``tests/golden/<pipeline>.npz`` (reference arrays). The
independent checks of ``tests/test_golden.py`` still have to pass: run
``pytest tests/test_golden.py`` afterwards.
"""

from __future__ import annotations

import json
import pathlib
import sys
import tempfile

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import test_golden as G  # noqa: E402


def main() -> None:
    sums = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in G.PIPELINES:
            folder = pathlib.Path(tmp) / name
            G.run_pipeline(name, folder)
            s, arrays = G.outputs_of(name, folder)
            sums[name] = s
            npz = HERE / f"{name}.npz"
            if arrays:
                np.savez_compressed(npz, **{k.replace(".", "__"): v for k, v in arrays.items()})
            elif npz.exists():
                npz.unlink()
            print(f"{name}: {len(s)} checksums, {len(arrays)} arrays", file=sys.stderr)
    G.CHECKSUMS.write_text(json.dumps(sums, indent=2, sort_keys=True) + "\n")
    size = sum(p.stat().st_size for p in HERE.iterdir() if p.is_file())
    print(f"wrote tests/golden/ ({size / 1024:.0f} KiB)", file=sys.stderr)


if __name__ == "__main__":
    main()
