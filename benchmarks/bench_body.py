"""Benchmark the body side: render ms per frame, IK success rate and ms per target.

    python benchmarks/bench_body.py --out benchmarks/results/body.json

Timings are medians of repeats; compare them within one run (the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.core.joints import PAPER_RANGES_DEG
from mirror_imitation.core.kinematics import ArmKinematics
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.pybullet_icub import PyBulletICub as Robot


def bench_render(frames: int) -> dict[str, float]:
    """ms per rendered 224x224 frame (front view and mirror view) at random decoded postures."""
    codec = PostureCodec.default()
    postures = codec.decode(np.random.default_rng(0).uniform(-1, 1, (frames, 2)))
    result = {}
    for label, camera in (("front", Camera()), ("mirror", Camera(mirror=True))):
        with Robot(camera=camera) as robot:
            times = []
            for p in postures:
                robot.set_posture(p)
                t0 = time.perf_counter()
                robot.render()
                times.append((time.perf_counter() - t0) * 1000)
        result[f"render_{label}_ms_median"] = round(statistics.median(times), 2)
    return result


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
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/body.json")
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--targets", type=int, default=5000)
    args = parser.parse_args()
    result = {
        "load_at_start": os.getloadavg()[0],
        **bench_render(args.frames),
        **bench_ik(args.targets),
        "load_at_end": os.getloadavg()[0],
    }
    fileio.write_json(Path(args.out), result)
    for k, v in result.items():
        print(f"{k:34s} {v}")


if __name__ == "__main__":
    main()
