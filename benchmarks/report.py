"""Run the README's results table: both presets, several conditions, several seeds.

    python benchmarks/report.py --out benchmarks/results/report.json --runs runs/report

Each cell is one ``mirror-imitation run`` (the command is recorded beside its
numbers); a run folder that already holds metrics is read, not run again.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.apps.run import METRICS_FILE, run_experiment
from mirror_imitation.experiment.config import ExperimentConfig

CONDITIONS: dict[str, dict[str, object]] = {
    "red twin": {},
    "blue twin": {"color": "blue"},
    "present test": {"present_test": True},
    "camera offset": {"camera_offset": (0.0, 0.05, 0.05)},
}
FLAGS = {"color": "--color blue", "present_test": "--present-test", "camera_offset": "--camera-offset 0,0.05,0.05"}


def command(preset: str, seed: int, changes: dict[str, object]) -> str:
    """The CLI command of one cell."""
    return " ".join(["mirror-imitation run", f"--preset {preset}", f"--seed {seed}", *(FLAGS[k] for k in changes)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/report.json")
    parser.add_argument("--runs", default="runs/report")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--presets", default="paper,best")
    args = parser.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    cells = []
    for preset in args.presets.split(","):
        for label, changes in CONDITIONS.items():
            per_seed = []
            for seed in seeds:
                folder = Path(args.runs) / f"{preset}-{label.replace(' ', '-')}-seed{seed}"
                if (folder / METRICS_FILE).is_file():
                    metrics = json.loads((folder / METRICS_FILE).read_text())
                else:
                    if folder.exists():
                        raise FileExistsError(
                            f"{folder} holds an unfinished run; resume it (mirror-imitation run --resume {folder}) or delete it"
                        )
                    config = ExperimentConfig.from_preset(preset, seed=seed, **changes)
                    metrics = run_experiment(config, folder, progress=False).metrics()
                per_seed.append(
                    {
                        "seed": seed,
                        "command": command(preset, seed, changes),
                        "folder": str(folder),
                        **{
                            k: metrics[k]
                            for k in (
                                "nmae_percent",
                                "nmae_moving_percent",
                                "nmae_showcase_percent",
                                "nmae_raw_percent",
                                "pairs",
                                "frames",
                                "seconds_phase1",
                                "seconds_phase2",
                            )
                        },
                    }
                )
                print(
                    f"{preset:5s} {label:13s} seed {seed}: NMAE {metrics['nmae_percent']:.2f}% showcase {metrics['nmae_showcase_percent']:.2f}%",
                    file=sys.stderr,
                    flush=True,
                )
            cells.append(
                {
                    "preset": preset,
                    "condition": label,
                    "nmae_percent_mean": float(np.mean([r["nmae_percent"] for r in per_seed])),
                    "nmae_percent_std": float(np.std([r["nmae_percent"] for r in per_seed])),
                    "nmae_showcase_percent_mean": float(np.mean([r["nmae_showcase_percent"] for r in per_seed])),
                    "runs": per_seed,
                }
            )
    fileio.write_json(Path(args.out), {"seeds": seeds, "cells": cells})
    print("| preset | condition | held-out NMAE (mean ± sd over seeds) | showcase NMAE | seed-0 command |")
    print("|---|---|---|---|---|")
    for c in cells:
        print(
            f"| {c['preset']} | {c['condition']} | {c['nmae_percent_mean']:.2f} ± {c['nmae_percent_std']:.2f}% | {c['nmae_showcase_percent_mean']:.2f}% | `{c['runs'][0]['command']}` |"
        )


if __name__ == "__main__":
    main()
