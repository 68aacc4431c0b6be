"""One run of the experiment into a results folder: config, memory, metrics, figures.

The folder holds ``config.json`` (written first: the resolved config, seed and
package version), ``phase1.npz`` and ``memory.npz`` (after phase 1),
``metrics.json`` (after phase 2) and the figures. Every file is written
atomically; an existing non-empty folder is never overwritten. A run that
was interrupted is finished with :func:`resume` (phase 1 is skipped if its
memory was saved); a finished run is repeated bit for bit from its
``config.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, fileio
from .config import ExperimentConfig, config_from_args
from .experiment import (
    Phase1Record,
    TestSet,
    build_encoder,
    imitate,
    load_codec,
    mirror_robot,
    run_phase1,
    summarize,
    test_sets,
    twin_robot,
)
from .memory import AssociativeMemory
from .posture import PostureCodec

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.json"
MEMORY_FILE = "memory.npz"
PHASE1_FILE = "phase1.npz"


def new_run_dir(root: str | Path = "runs", preset: str = "paper") -> Path:
    """A fresh timestamped folder name under ``root`` (not created)."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    path = Path(root) / f"{stamp}-{preset}"
    n = 1
    while path.exists():
        n += 1
        path = Path(root) / f"{stamp}-{preset}-{n}"
    return path


def _prepare_dir(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out} exists and is not empty; results are never overwritten: choose another --out (or --resume {out})")
    out.mkdir(parents=True, exist_ok=True)


class _Bars:
    """tqdm progress bars on stderr (or nothing)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled

    def bar(self, total: int, desc: str, unit: str) -> Any:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not self.enabled, leave=True)


def run_experiment(config: ExperimentConfig, out: str | Path, *, progress: bool = True, resume: bool = False) -> dict[str, Any]:
    """Run both phases into folder ``out`` and return the metrics (also in ``metrics.json``).

    Args:
        config: the resolved configuration.
        out: results folder; must be new or empty unless ``resume``.
        progress: show progress bars on stderr.
        resume: ``out`` holds this config from an interrupted run; reuse its phase 1 if saved.
    """
    out = Path(out)
    if not resume:
        _prepare_dir(out)
        fileio.write_json(out / CONFIG_FILE, config.to_dict())
    bars = _Bars(progress)
    encoder = build_encoder(config)
    codec = load_codec(config)
    sets = test_sets(config, codec)
    learner = mirror_robot(config)
    if resume and (out / MEMORY_FILE).is_file() and (out / PHASE1_FILE).is_file():
        memory = AssociativeMemory.load(out / MEMORY_FILE, expected_key_dim=encoder.dim, expected_encoder=encoder.name)
        record = _load_phase1(out / PHASE1_FILE)
    else:
        memory = AssociativeMemory(encoder.dim, 2, rule=config.rule, d=config.d, eps=config.eps, capacity=config.t, encoder=encoder.name)
        first = sets["showcase"].latents if config.present_test else None
        with bars.bar(config.t, "phase 1: mirror", "pair") as bar:
            record = run_phase1(learner, encoder, codec, memory, config, first, bar.update)
        memory.save(out / MEMORY_FILE)
        fileio.write_npz(out / PHASE1_FILE, postures=record.postures, values=record.values, kept=record.kept, info=np.array([record.cap_hit, record.seconds]))
    if record.cap_hit:
        print(f"warning: phase 1 stopped at the safety cap of {config.max_frames} frames with {len(memory)} of {config.t} pairs", file=sys.stderr)
    t2 = time.perf_counter()
    twin = twin_robot(config)
    outcomes = {}
    total = sum(len(s.shown) for s in sets.values())
    with bars.bar(total, "phase 2: twin", "posture") as bar:
        for key, ts in sets.items():
            outcomes[key] = imitate(twin, learner, encoder, codec, memory, ts.shown, bar.update)
    seconds2 = time.perf_counter() - t2
    metrics: dict[str, Any] = {
        **summarize(sets, outcomes, memory, codec),
        "pairs": len(memory),
        "frames": int(len(record.kept)),
        "frame_cap_hit": bool(record.cap_hit),
        "seconds_phase1": round(record.seconds, 2),
        "seconds_phase2": round(seconds2, 2),
        "encoder": encoder.name,
        "key_dim": encoder.dim,
        "package_version": __version__,
    }
    _figures(out, config, codec, memory, record, sets, outcomes)
    fileio.write_json(out / METRICS_FILE, metrics)
    twin.close()
    learner.close()
    return metrics


def _load_phase1(path: Path) -> Phase1Record:
    with np.load(path, allow_pickle=False) as z:
        cap_hit, seconds = z["info"]
        return Phase1Record(z["postures"], z["values"], z["kept"], bool(cap_hit), float(seconds))


def _figures(
    out: Path,
    config: ExperimentConfig,
    codec: PostureCodec,
    memory: AssociativeMemory,
    record: Phase1Record,
    sets: dict[str, TestSet],
    outcomes: dict[str, dict[str, np.ndarray]],
) -> None:
    from .figures import plot_imitations, plot_pairs, plot_phase2_latents

    plot_pairs(record.values, record.kept, out / "fig1_pairs.png")
    show = sets["showcase"]
    plot_imitations(show.shown, outcomes["showcase"]["taken"], show.target, out / "fig2_showcase.png", twin_color=config.color, mirror=config.mirror)
    main = "postures" if "postures" in sets else "heldout"
    target_latents = codec.encode(sets[main].target)
    plot_phase2_latents(memory.values, target_latents, outcomes[main]["answers"], out / "phase2_latents.png")


def summary_line(metrics: dict[str, Any], config: ExperimentConfig) -> str:
    """The last line ``run`` prints."""
    return (
        f"NMAE {metrics['nmae_percent']:.2f}% over {metrics['n_postures']} postures "
        f"(t={config.t}, d={config.d}, eps={config.eps}, rule={config.rule}, encoder={metrics['encoder']})"
    )


def run_from_args(args: argparse.Namespace) -> None:
    """``mirror-imitation run``: resolve the config, run, print the summary."""
    if args.resume:
        out = Path(args.resume)
        if not (out / CONFIG_FILE).is_file():
            raise FileNotFoundError(f"{out} has no {CONFIG_FILE} to resume from")
        if (out / METRICS_FILE).is_file():
            raise FileExistsError(f"{out} is a finished run ({METRICS_FILE} exists); repeat it with --config {out / CONFIG_FILE} --out NEW")
        config = ExperimentConfig.from_dict(fileio.read_json(out / CONFIG_FILE))
    else:
        config = config_from_args(args)
        out = Path(args.out) if args.out else new_run_dir("runs", config.preset)
        _prepare_dir(out)
    print(f"results: {out}", file=sys.stderr)
    metrics = run_experiment(config, out, progress=not args.no_progress, resume=bool(args.resume))
    extra = [f"showcase {metrics['nmae_showcase_percent']:.2f}%", f"8 moving DoF {metrics['nmae_moving_percent']:.2f}%"]
    if "nmae_raw_percent" in metrics:
        extra.append(f"vs raw postures {metrics['nmae_raw_percent']:.2f}%")
    print(f"pairs {metrics['pairs']} from {metrics['frames']} frames; " + ", ".join(extra) + f"; results in {out}")
    print(summary_line(metrics, config))
