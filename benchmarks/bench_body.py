"""Benchmark the body side: ``mirror-imitation bench`` for every body (render, phases 1 and 2), then IK.

    PYTHONPATH=src python benchmarks/bench_body.py --out benchmarks/results/body.json [--targets N]

The rendering and the phases are timed by ``mirror-imitation bench`` (see
:mod:`mirror_imitation.apps.bench`) with a cheap encoder, so the bodies are
what differs; the inverse kinematics, which the bench does not time, is
measured here and added to its JSON. Compare numbers within one run (the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.cli import main as cli_main
from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.core.kinematics import ArmKinematics


def bench_ik(n: int) -> dict[str, float]:
    """IK on targets made by FK of random in-range postures (reachable by construction),
    and on the babbling box (most targets unreachable)."""
    kin = ArmKinematics("r")
    rng = np.random.default_rng(0)
    q = rng.uniform(PAPER_RANGES_DEG[:5, 0], PAPER_RANGES_DEG[:5, 1], (n, 5))
    q[:, 4] = 0
    targets = kin.forward(q)
    t0 = time.perf_counter()
    _, err = kin.inverse(targets)
    reachable_ms = (time.perf_counter() - t0) * 1000 / n
    box = rng.uniform([-0.3, -0.06, -0.11], [0.2, 0.4, 0.47], (n, 3))
    t0 = time.perf_counter()
    _, err_box = kin.inverse(box)
    box_ms = (time.perf_counter() - t0) * 1000 / n
    return {
        "ik_reachable_success_5mm": float(np.mean(err <= 0.005)),
        "ik_reachable_success_1cm": float(np.mean(err <= 0.01)),
        "ik_reachable_median_error_mm": round(float(np.median(err) * 1000), 4),
        "ik_reachable_ms_per_target": round(reachable_ms, 4),
        "ik_box_reach_rate_5mm": float(np.mean(err_box <= 0.005)),
        "ik_box_ms_per_target": round(box_ms, 4),
    }


def main() -> None:
    """Run the bench for the bodies, then time the IK and add it to the bench's JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/body.json")
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--targets", type=int, default=5000)
    args = parser.parse_args()
    bench = [
        "bench",
        "--out",
        args.out,
        "--encoders",
        "pixels:16",
        "--frames",
        str(args.frames),
        "--run-preset",
        "none",
    ]
    if cli_main(bench) != 0:
        raise SystemExit(1)
    ik = bench_ik(args.targets)
    fileio.write_json(Path(args.out), {**fileio.read_json(args.out), "ik": ik, "load_at_end": os.getloadavg()[0]})
    for k, v in ik.items():
        print(f"{k:34s} {v}")


if __name__ == "__main__":
    main()
