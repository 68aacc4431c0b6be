"""Where phase 1's time goes, before and after the speed work, side by side in one run.

Runs ``mirror-imitation bench`` (see :mod:`mirror_imitation.apps.bench`) over
every renderer and encoder option and writes ``results/speed.json``. The
"before" numbers are the rows of the path that existed before issue 11
(``dinov2-vits14`` fp32, ``render_workers`` 0); the "after" rows are the int8
encoder and the render workers, measured in the same run under the same
load (reported in ``machine.load_before`` / ``load_after``).

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/bench_speed.py [--out PATH] [bench options, e.g. --repeats 5]
"""

from __future__ import annotations

import sys
from pathlib import Path

from mirror_imitation.cli import main as cli_main

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "speed.json"


def main(argv: list[str]) -> int:
    """``mirror-imitation bench`` with this file's default output and every option installed."""
    args = list(argv)
    if "--out" not in args:
        args += ["--out", str(DEFAULT_OUT)]
    if "--workers" not in args:
        args += ["--workers", "0,1,2"]
    return cli_main(["bench", *args])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
