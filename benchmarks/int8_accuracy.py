"""What the int8 encoder costs in NMAE: the same runs with fp32 and int8 keys.

For each preset (``paper``, ``best-vit``) and babbling seed (0, 1, 2) it runs
``mirror-imitation run --preset P --seed S`` once with ``dinov2-vits14`` and
once with ``dinov2-vits14-int8`` (a finished run folder under ``--runs`` is
reused), then writes each pair's NMAE (10 DoF, 8 moving DoF, against the raw
postures) and the mean int8 - fp32 difference per preset to
``results/int8_accuracy.json``. The issue's rule: int8 may become a preset's
default only if the mean cost is at most 0.3 points.

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/int8_accuracy.py [--runs DIR] [--out PATH]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from mirror_imitation.fileio import read_json, write_json

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "int8_accuracy.json"
PRESETS = ("paper", "best-vit")
SEEDS = (0, 1, 2)
ENCODERS = {"fp32": "dinov2-vits14", "int8": "dinov2-vits14-int8"}
METRICS = ("nmae_percent", "nmae_moving_percent", "nmae_raw_percent", "seconds_phase1", "frames")
MAX_COST_POINTS = 0.3


def run_once(runs: Path, preset: str, seed: int, kind: str) -> dict[str, Any]:
    """The metrics of one run, made now unless its folder already holds them."""
    out = runs / f"{preset}-{kind}-s{seed}"
    made: dict[str, Any] = {}
    if not (out / "metrics.json").is_file():
        cmd = [sys.executable, "-m", "mirror_imitation.cli", "run", "--preset", preset, "--seed", str(seed)]
        cmd += ["--encoder", ENCODERS[kind], "--no-progress", "--out", str(out)]
        subprocess.run(cmd, check=True)
        made["load_1min_after"] = os.getloadavg()[0]
    metrics = read_json(out / "metrics.json")
    return {k: metrics[k] for k in METRICS} | made


def main(argv: list[str] | None = None) -> None:
    """Run (or reuse) the twelve runs and write the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="runs/int8-accuracy", help="folder of the run folders (reused)")
    parser.add_argument("--out", default=str(DEFAULT_OUT))
    args = parser.parse_args(argv)
    runs = Path(args.runs)
    rows = []
    for preset in PRESETS:
        for seed in SEEDS:
            pair = {kind: run_once(runs, preset, seed, kind) for kind in ENCODERS}
            rows.append({"preset": preset, "seed": seed, **pair})
    summary = {}
    for preset in PRESETS:
        mine = [r for r in rows if r["preset"] == preset]
        cost = {m: statistics.mean(r["int8"][m] - r["fp32"][m] for r in mine) for m in METRICS[:3]}
        speed = statistics.mean(r["fp32"]["seconds_phase1"] / r["int8"]["seconds_phase1"] for r in mine)
        summary[preset] = {
            "mean_cost_points": cost,
            "phase1_speedup": speed,
            "int8_may_be_default": cost["nmae_percent"] <= MAX_COST_POINTS,
        }
    write_json(
        args.out, {"command": "PYTHONPATH=src python benchmarks/int8_accuracy.py", "rows": rows, "summary": summary}
    )
    for preset, s in summary.items():
        c = s["mean_cost_points"]
        print(
            f"{preset:9s} int8 - fp32: {c['nmae_percent']:+.2f} points (8 DoF {c['nmae_moving_percent']:+.2f}, "
            f"raw {c['nmae_raw_percent']:+.2f}); phase 1 {s['phase1_speedup']:.2f}x faster; default allowed: "
            f"{s['int8_may_be_default']}"
        )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
