"""How far the imitator follows the twin's right elbow dragged on the dashboard (issue 29: 20 -> 100 degrees).

Usage: ``python benchmarks/bench_elbow.py RUN_DIR [RUN_DIR ...] [--values 20,40,60,80,100] [--each 4]
[--joint-speed 45]``. Each ``RUN_DIR`` is a finished batch run (``mirror-imitation run ... --out RUN_DIR``):
the live session is built from its ``config.json``, starts phase 2 from its ``memory.npz`` and, for a
self-model key, reads the self-model the run kept (``--self-model RUN_DIR``). On the simulated clock the
page's own command sets the twin at rest, then at rest with its right elbow at each value for ``--each``
clock seconds (:mod:`mirror_imitation.apps.live.drag`); the imitator's left elbow (the mirror's match)
is sampled at the end of each. Prints one JSON line per run: the values, the slope and r of the
imitator's elbow against the twin's, and the real seconds taken.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from mirror_imitation import fileio
from mirror_imitation.apps.live.app import fit_selfmodel
from mirror_imitation.apps.live.drag import drag
from mirror_imitation.apps.live.session import LiveConfig, LiveSession, load_memory
from mirror_imitation.apps.run.folder import CONFIG_FILE, MEMORY_FILE
from mirror_imitation.apps.run.selfmodel import find_selfmodel
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

JOINT = "r_elbow"


def measure(run: Path, values: list[float], each_s: float, joint_speed: float) -> dict[str, Any]:
    """Drag the twin's right elbow through ``values`` in a live session on ``run``'s memory (and self-model)."""
    config = ExperimentConfig.from_dict(fileio.read_json(run / CONFIG_FILE))
    pipe = build(config)
    if config.uses_selfmodel:
        fit_selfmodel(pipe, find_selfmodel(config, run))
    memory = run / MEMORY_FILE
    need = each_s * (len(values) + 1) + 0.5
    live = LiveConfig(
        clock="sim", joint_speed=joint_speed, showcase=False, memory=str(memory), duration=need, hold_s=1.0
    )
    t0 = time.perf_counter()
    session = LiveSession(pipe, live, load_memory(memory, pipe), display=True)
    try:
        followed = drag(session, JOINT, values, each_s)
    finally:
        session.close()
    return {
        "run": str(run),
        "preset": config.preset,
        "encoder": config.perception.encoder,
        "answer": config.selfmodel.answer if config.uses_selfmodel else "memory",
        "t": config.memory.t,
        "seed": config.phase1.seed,
        "joint_speed": joint_speed,
        "each_s": each_s,
        **followed.to_dict(),
        "seconds": round(time.perf_counter() - t0, 1),
    }


def main() -> None:
    """Measure each run given."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished batch runs")
    parser.add_argument("--values", default="20,40,60,80,100", help="the twin's right elbow, degrees, in order")
    parser.add_argument("--each", type=float, default=4.0, help="clock seconds the twin holds each value")
    parser.add_argument("--joint-speed", type=float, default=45.0, help="deg/s of both bodies (live's default)")
    args = parser.parse_args()
    values = [float(v) for v in args.values.split(",")]
    for run in args.runs:
        print(json.dumps(measure(run, values, args.each, args.joint_speed)), flush=True)


if __name__ == "__main__":
    main()
