"""What a replayed study cell costs against a fresh ``run`` of the same config, side by side.

    python benchmarks/bench_study.py [--presets paper,best-vit] [--seed 0] [--out benchmarks/results/study.json]

For each preset (t = 100): a fresh ``mirror-imitation run`` (dataset and model
files cached), then the cell replayed from its recordings (recorded first,
not timed), then the replay again; the ratio replay / run is the cost of one
more cell in a study. Writes JSON with the machine's load beside each number.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from mirror_imitation import fileio
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.apps.study.cells import CellContext, replay_cell
from mirror_imitation.apps.study.replays import record_stream, record_twin
from mirror_imitation.experiment.config import ExperimentConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="paper,best-vit")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "study.json"))
    args = parser.parse_args()
    rows = []
    for preset in args.presets.split(","):
        config = ExperimentConfig.from_preset(preset, seed=args.seed)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            ran = run_experiment(config, Path(tmp) / "run", progress=False)
            run_s = time.perf_counter() - t0
        frames = ran.frames
        stream, twin = record_stream(config, frames), record_twin(config)
        replays = []
        for _ in range(3):
            t1 = time.perf_counter()
            replayed = replay_cell(config, stream, twin, CellContext())
            replays.append(time.perf_counter() - t1)
        assert replayed is not None
        same = {k: v for k, v in replayed.metrics().items() if not k.startswith("seconds")} == {
            k: v for k, v in ran.metrics().items() if not k.startswith("seconds")
        }
        row = {
            "preset": preset,
            "frames": frames,
            "run_seconds": round(run_s, 2),
            "replay_seconds_cold": round(replays[0], 4),
            "replay_seconds_warm": round(min(replays[1:]), 4),
            "ratio_cold": round(replays[0] / run_s, 5),
            "ratio_warm": round(min(replays[1:]) / run_s, 5),
            "metrics_identical": same,
            "load_1min": os.getloadavg()[0],
        }
        print(json.dumps(row))
        rows.append(row)
    fileio.write_json(args.out, {"cpu_count": os.cpu_count(), "rows": rows})


if __name__ == "__main__":
    main()
