"""Run a study into a results folder: record once, replay every cell, tabulate, plot; resume skips finished cells.

The folder holds ``study.json`` (the resolved spec and every cell's config),
``cells/<cell>.json`` (one finished cell: its config and metrics, written
atomically, so a killed study loses no finished cell and never reads half a
file), ``results.csv`` / ``results.jsonl`` (one row per cell and seed),
``summary.csv`` / ``summary.json`` (mean, sd and 95% t-interval per cell)
and the figures (``nmae_vs_<knob>.png``, ``heatmap_<a>_<b>.png``).
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from mirror_imitation import fileio
from mirror_imitation.apps.runfolder import check_new_out, locked
from mirror_imitation.apps.study.backends import Backend
from mirror_imitation.apps.study.cells import NeedsFrames, run_cells
from mirror_imitation.apps.study.plots import plot_against, plot_heatmap
from mirror_imitation.apps.study.recording import record_stream, record_twin
from mirror_imitation.apps.study.spec import Cell, StudySpec
from mirror_imitation.apps.study.table import row, summarize, write_rows
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.keycache import (
    cache_report,
    load_twin,
    spec_hash,
    stream_spec,
    twin_spec,
)

log = logging.getLogger(__name__)

STUDY_FILE = "study.json"
CELLS_DIR = "cells"
MIN_FRAMES = 64


def record_task(kind: str, config: dict[str, Any], frames: int) -> str:
    """A worker task: make one recording (``stream`` of ``frames`` frames, or ``twin``); returns its kind."""
    cfg = ExperimentConfig.from_dict(config)
    if kind == "stream":
        record_stream(cfg, frames)
    else:
        record_twin(cfg)
    return kind


@dataclass(frozen=True)
class StudyOutcome:
    """A finished study: its folder, its cells, their metrics by cell id, the summary rows, and timings
    (worker seconds spent recording and replaying cells; wall-clock seconds of the whole study)."""

    out: Path
    cells: list[Cell]
    results: dict[str, dict[str, Any]]
    summary: list[dict[str, Any]]
    seconds_recording: float
    seconds_cells: float
    seconds_wall: float

    def best(self, metric: str = "nmae_percent") -> dict[str, Any]:
        """The summary row with the lowest mean ``metric``."""
        rows = [s for s in self.summary if math.isfinite(s.get(f"{metric}.mean", math.nan))]
        return min(rows, key=lambda s: s[f"{metric}.mean"])


def new_study_dir(name: str, root: str | Path = "studies/results") -> Path:
    """A fresh timestamped folder for a study (not created)."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path(root) / f"{stamp}-{name}"


def _bar(enabled: bool, total: int, desc: str, unit: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=not enabled, leave=True)


def _finished(out: Path) -> dict[str, dict[str, Any]]:
    done = {}
    for path in sorted((out / CELLS_DIR).glob("*.json")):
        try:
            data = fileio.read_json(path)
            done[path.stem] = data
        except ValueError as err:
            log.warning("ignoring a damaged cell file %s (%s); the cell runs again", path, err)
    return done


def prepare(spec: StudySpec, out: Path, resume: bool) -> list[Cell]:
    """Validate every cell and the files they read, then make (or check) the folder; nothing is written before."""
    cells = spec.cells()
    checked: set[str] = set()
    for cell in cells:
        key = json.dumps(
            {k: v for k, v in cell.config.to_dict().items() if k in ("perception", "phase2", "posture")}
            | {"scene": cell.config.phase1.scene},
            sort_keys=True,
        )
        if key not in checked:
            cell.config.check_files()
            checked.add(key)
    if resume:
        saved = fileio.read_json(out / STUDY_FILE) if (out / STUDY_FILE).is_file() else None
        if saved is None:
            raise FileNotFoundError(f"{out} holds no {STUDY_FILE} to resume")
        if saved["spec"] != json.loads(json.dumps(spec.to_dict())):
            raise ValueError(
                f"{out} holds another study ({saved['spec']['name']}); resume it with its own spec or choose another --out"
            )
    else:
        check_new_out(out, "study")
        out.mkdir(parents=True, exist_ok=True)
        fileio.write_json(
            out / STUDY_FILE, {"spec": spec.to_dict(), "cells": {c.id: c.config.to_dict() for c in cells}}
        )
    (out / CELLS_DIR).mkdir(exist_ok=True)
    return cells


def _warm_cache(cells: list[Cell]) -> None:
    """Make what every worker would otherwise make at once: the babbling datasets and the encoders' model files."""
    from mirror_imitation.experiment.pipeline import build_encoder
    from mirror_imitation.posture.babbling import load_or_build

    for dataset in {c.config.dataset_config() for c in cells if c.config.phase2.postures_file is None}:
        load_or_build(dataset)
    for config in {(c.config.perception.encoder, c.config.perception.pooling): c.config for c in cells}.values():
        build_encoder(config)


def _record(backend: Backend, jobs: list[tuple[str, dict[str, Any], int]], progress: bool) -> None:
    if not jobs:
        return
    with _bar(progress, len(jobs), "recordings", "rec") as bar:
        for _ in backend.run(record_task, jobs):
            bar.update(1)


def stream_task(cells: list[tuple[str, dict[str, Any]]], frames: int) -> tuple[float, list[Any]]:
    """A worker task: record (or extend) one babbling stream, then replay every cell that shares it.

    Returns the seconds spent recording and, per cell, ``(id, metrics, seconds)`` or a :class:`NeedsFrames`.
    """
    t0 = time.perf_counter()
    record_stream(ExperimentConfig.from_dict(cells[0][1]), frames)
    return time.perf_counter() - t0, run_cells(cells, frames)


def run_study(
    spec: StudySpec, out: str | Path, backend: Backend, *, progress: bool = True, resume: bool = False
) -> StudyOutcome:
    """Run every cell of ``spec`` into folder ``out`` (see the module docstring).

    The twins are recorded first; then each babbling stream is one task that
    records it and replays its cells at once, so finished cells reach the
    folder while other streams are still being recorded. A cell that needs a
    longer stream goes round again with the stream doubled (up to its cap).
    """
    out = Path(out)
    cells = prepare(spec, out, resume)
    t_start = time.perf_counter()
    with locked(out):
        results = {cid: data["metrics"] for cid, data in _finished(out).items()}
        todo = [c for c in cells if c.id not in results]
        by_id = {c.id: c for c in todo}
        pending: dict[str, list[Cell]] = {}
        for cell in todo:
            pending.setdefault(spec_hash(stream_spec(cell.config)), []).append(cell)
        want = {
            h: min(max(c.config.phase1.max_frames for c in cs), max(MIN_FRAMES, 2 * max(c.config.memory.t for c in cs)))
            for h, cs in pending.items()
        }
        twins = {spec_hash(twin_spec(c.config)): c.config for c in todo}
        jobs = [("twin", cfg.to_dict(), 0) for cfg in twins.values() if load_twin(cfg) is None]
        if todo:
            _warm_cache(todo)
        t0 = time.perf_counter()
        _record(backend, jobs, progress)
        seconds_recording, seconds_cells = time.perf_counter() - t0, 0.0
        with _bar(progress, len(todo), "cells", "cell") as cell_bar:
            while pending:
                tasks = [([(c.id, c.config.to_dict()) for c in cs], want[h]) for h, cs in pending.items()]
                more: dict[str, list[Cell]] = {}
                with _bar(progress, len(tasks), "streams", "stream") as stream_bar:
                    for recorded, answers in backend.run(stream_task, tasks):
                        seconds_recording += recorded
                        stream_bar.update(1)
                        for item in answers:
                            if isinstance(item, NeedsFrames):
                                h = spec_hash(stream_spec(by_id[item.cell].config))
                                more.setdefault(h, []).append(by_id[item.cell])
                                want[h] = max(want[h], item.frames)
                                continue
                            cid, metrics, seconds = item
                            record = {
                                "config": by_id[cid].config.to_dict(),
                                "metrics": metrics,
                                "replay_seconds": seconds,
                            }
                            fileio.write_json(out / CELLS_DIR / f"{cid}.json", record)
                            results[cid] = metrics
                            seconds_cells += seconds
                            cell_bar.update(1)
                pending = more
        summary = summarize(cells, results)
        _write_tables(out, cells, results, summary)
        _write_figures(out, spec, cells, summary, results)
    log.info("recording cache: %s", cache_report())
    return StudyOutcome(out, cells, results, summary, seconds_recording, seconds_cells, time.perf_counter() - t_start)


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _write_tables(
    out: Path, cells: list[Cell], results: dict[str, dict[str, Any]], summary: list[dict[str, Any]]
) -> None:
    finished = _finished(out)
    rows = [
        row(c, results[c.id], finished.get(c.id, {}).get("replay_seconds", math.nan)) for c in cells if c.id in results
    ]
    write_rows(out, rows, "results")
    write_rows(out, [{k: _clean(v) for k, v in s.items()} for s in summary], "summary")
    fileio.write_json(out / "summary.json", [{k: _clean(v) for k, v in s.items()} for s in summary])


def _write_figures(
    out: Path, spec: StudySpec, cells: list[Cell], summary: list[dict[str, Any]], results: dict[str, dict[str, Any]]
) -> None:
    """One line plot per varied knob (t and d on log axes), and a heat map when two knobs vary."""
    key_dims = {c.preset: int(results[c.id]["key_dim"]) for c in cells if c.id in results}
    varied = [k for k, v in spec.grid.items() if len(v) > 1]
    for knob in varied:
        try:
            plot_against(summary, knob, out / f"nmae_vs_{knob}.png", key_dims=key_dims)
        except (TypeError, ValueError) as err:  # a knob with non-numeric values (e.g. an encoder name)
            log.info("no line plot against %s (%s)", knob, err)
    if len(varied) == 2:
        plot_heatmap(summary, (varied[0], varied[1]), out / f"heatmap_{varied[0]}_{varied[1]}.png")


def final_line(outcome: StudyOutcome) -> str:
    """The last line ``study`` prints: the folder and the best cell."""
    best = outcome.best()
    knobs = ", ".join(f"{k}={v}" for k, v in best.items() if k not in ("preset", "condition", "seeds") and "." not in k)
    where = (
        f"{best['preset']}"
        + (f", {best['condition']}" if best["condition"] != "default" else "")
        + (f", {knobs}" if knobs else "")
    )
    return (
        f"study {outcome.out}: {len(outcome.results)} cells; best {where}: NMAE {best['nmae_percent.mean']:.2f}% "
        f"[{best['nmae_percent.ci_low']:.2f}, {best['nmae_percent.ci_high']:.2f}] over {best['nmae_percent.n']} seeds"
    )
