"""Benchmark the live mode: agent rates on the wall clock (threads vs render processes), frames per
movement, phase-2 lag, and the NMAE of sim-clock live runs next to the batch ``run`` with the same knobs.

    python benchmarks/bench_live.py --out benchmarks/results/live.json

Every number comes from a ``mirror-imitation`` command that the JSON records
beside it. The machine is shared (2 cores, other jobs running): compare the
numbers within one file; the load average is recorded at the start and end.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mirror_imitation import fileio

SEEDS = (0, 1, 2)


def _cli(args: list[str]) -> tuple[str, float]:
    command = ["mirror-imitation", *args]
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "mirror_imitation.cli", *args], check=True, stdout=subprocess.DEVNULL)
    return shlex.join(command), time.perf_counter() - t0


def _live_numbers(metrics: dict[str, Any]) -> dict[str, Any]:
    live = metrics["live"]
    keep = (
        "status",
        "clock_seconds",
        "real_seconds",
        "phase1_clock_seconds",
        "frames_per_movement_mean",
        "frames_per_movement_median",
        "movements",
        "dropped_frames",
        "lag_s",
        "frame_to_goal_latency_ms",
        "error_over_time_mean_percent",
    )
    out = {k: live[k] for k in keep}
    out["agents"] = {a["agent"]: {k: a[k] for k in ("rate_hz", "latency_ms", "busy_percent")} for a in live["agents"]}
    out.update({k: metrics.get(k) for k in ("nmae_percent", "nmae_raw_percent", "pairs", "frames")})
    return out


def wall(root: Path, knobs: list[str], extra: list[str], label: str) -> dict[str, Any]:
    """One wall-clock live run."""
    out = root / f"wall-{label}"
    command, seconds = _cli(["live", "--clock", "wall", *knobs, *extra, "--out", str(out), "--no-progress"])
    return {"command": command, "seconds": round(seconds, 1), **_live_numbers(fileio.read_json(out / "metrics.json"))}


def compare(root: Path, preset: str, knobs: list[str]) -> dict[str, Any]:
    """Sim-clock live runs and batch runs for every seed, with the same knobs.

    The live twin shows only the held-out postures (``--no-showcase``); the
    headline NMAE of both is over the same held-out postures.
    """
    rows = []
    for seed in SEEDS:
        live_out, batch_out = root / f"sim-{preset}-{seed}", root / f"batch-{preset}-{seed}"
        common = ["--preset", preset, "--seed", str(seed), *knobs]
        live_args = ["live", "--clock", "sim", *common, "--no-showcase", "--out", str(live_out), "--no-progress"]
        live_cmd, live_s = _cli(live_args)
        batch_cmd, batch_s = _cli(["run", *common, "--out", str(batch_out), "--no-progress"])
        live, batch = fileio.read_json(live_out / "metrics.json"), fileio.read_json(batch_out / "metrics.json")
        rows.append(
            {
                "seed": seed,
                "live_command": live_cmd,
                "live_real_seconds": round(live_s, 1),
                "batch_command": batch_cmd,
                "batch_real_seconds": round(batch_s, 1),
                "live": _live_numbers(live),
                "batch": {k: batch.get(k) for k in ("nmae_percent", "nmae_raw_percent", "pairs", "frames")},
            }
        )
    mean = {
        side: {k: round(sum(r[side][k] for r in rows) / len(rows), 3) for k in ("nmae_percent", "nmae_raw_percent")}
        for side in ("live", "batch")
    }
    return {"preset": preset, "runs": rows, "mean": mean}


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results/live.json")
    parser.add_argument("--n-test", type=int, default=8)
    parser.add_argument("--presets", default="best,paper", help="presets compared with the batch run, in order")
    parser.add_argument("--skip-wall", action="store_true")
    args = parser.parse_args()
    knobs = ["--n-test", str(args.n_test)]
    result: dict[str, Any] = {
        "machine": "2 cores, shared with other jobs while this ran",
        "load_at_start": os.getloadavg()[0],
        "defaults": {"joint_speed_deg_s": 45.0, "hold_s": 2.0, "clock_costs_s": "camera 0.055, ViT 0.1, pixels 0.005"},
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if not args.skip_wall:
            result["wall_paper_render_processes"] = wall(root, ["--preset", "paper", *knobs], [], "proc")
            result["wall_paper_threads_only"] = wall(root, ["--preset", "paper", *knobs], ["--render-in-thread"], "thr")
        result["sim_vs_batch"] = []
        for preset in args.presets.split(","):
            result["sim_vs_batch"].append(compare(root, preset, knobs))
            fileio.write_json(args.out, result)
    result["load_at_end"] = os.getloadavg()[0]
    fileio.write_json(args.out, result)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
