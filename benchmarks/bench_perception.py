"""The perception side of ``mirror-imitation bench``: the encoders against the compute limit, onnxruntime settings.

A thin wrapper: ``mirror-imitation bench`` (see :mod:`mirror_imitation.apps.bench`)
on one body, without render workers or a whole run, so its encode, sessions
and query rows are what it adds; every bench option still applies.

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/bench_perception.py [--out PATH] [bench options, e.g. --repeats 5]
"""

from __future__ import annotations

import sys
from pathlib import Path

from mirror_imitation.cli import main as cli_main

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "perception.json"
DEFAULTS = {"--out": str(DEFAULT_OUT), "--bodies": "pybullet-icub", "--workers": "0", "--run-preset": "none"}


def main(argv: list[str]) -> int:
    """``mirror-imitation bench`` with this file's defaults (any option given wins)."""
    args = list(argv)
    for flag, value in DEFAULTS.items():
        if flag not in args:
            args += [flag, value]
    return cli_main(["bench", *args])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
