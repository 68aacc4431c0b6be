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
from mirror_imitation.apps.run.folder import STUDY_FILE, check_new_out, locked
from mirror_imitation.apps.study.backends import Backend
from mirror_imitation.apps.study.cells import NeedsFrames, run_cells
from mirror_imitation.apps.study.plots import plot_against, plot_heatmap
from mirror_imitation.apps.study.replays import record_stream, record_twin
from mirror_imitation.apps.study.spec import Cell, StudySpec
from mirror_imitation.apps.study.table import SUMMARY_METRICS, row, summarize, write_rows
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import encoder_key, stream_key, twin_key
from mirror_imitation.experiment.keycache import cache_report, load_twin

log = logging.getLogger(__name__)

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


def _json_kind(data: object) -> str:
    """How a message names parsed JSON: ``an empty object``, ``an object``, ``an array``, ``a string``, ..."""
    if isinstance(data, dict):
        return "an object" if data else "an empty object"
    kinds = {list: "an array", str: "a string", bool: "a boolean", int: "a number", float: "a number"}
    return kinds.get(type(data), "null")


def _cell_problem(data: object) -> str | None:
    """What is wrong with a cell file's content, or ``None`` if it holds a finished cell's metrics."""
    if not isinstance(data, dict):
        return f"it holds {_json_kind(data)}, not a cell's record"
    metrics = data.get("metrics")
    if not isinstance(metrics, dict):
        return "it has no metrics"
    for name in ("nmae_percent", "key_dim"):
        if name not in metrics:
            return f"its metrics lack {name!r}"
    for name in (*SUMMARY_METRICS, "key_dim"):
        value = metrics.get(name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            return f"its metric {name!r} is {value!r}, not a number"
        if isinstance(value, float) and not math.isfinite(value):
            return f"its metric {name!r} is {value!r}, not a finite number"
    if not isinstance(metrics["key_dim"], int):
        return f"its key_dim is {metrics['key_dim']!r}, not a whole number"
    seconds = data.get("replay_seconds", 0.0)
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)):
        return f"its replay_seconds is {seconds!r}, not a number"
    return None


def _finished(out: Path) -> dict[str, dict[str, Any]]:
    """The finished cells in ``out/cells`` by id; a damaged or truncated file is reported and its cell runs again."""
    done = {}
    for path in sorted((out / CELLS_DIR).glob("*.json")):
        try:
            data = fileio.read_json(path)
        except ValueError as err:
            log.warning("ignoring a damaged cell file %s (%s); the cell runs again", path, err)
            continue
        problem = _cell_problem(data)
        if problem is not None:
            log.warning("ignoring a damaged cell file %s (%s); the cell runs again", path, problem)
            continue
        done[path.stem] = data
    return done


def load_saved(out: str | Path) -> tuple[StudySpec, dict[str, Any]]:
    """The spec and the cell configs (by id) that a study folder's ``study.json`` holds.

    Raises:
        FileNotFoundError: ``out`` holds no ``study.json``.
        ValueError: ``study.json`` is damaged or replaced (the message says what it holds instead), or its
            spec was edited: it no longer makes the cells the study started with (a study resumes only
            with its own spec, so the cells it announces are the cells it ends with).
    """
    path = Path(out) / STUDY_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{out} holds no {STUDY_FILE}: not a study folder to resume")
    data = fileio.read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("spec"), dict) or not isinstance(data.get("cells"), dict):
        got = _json_kind(data) + (f" with keys {sorted(data)}" if isinstance(data, dict) and data else "")
        raise ValueError(
            f"{path} is not a study's record (it should be an object with 'spec' and 'cells'; it is {got}); "
            "restore it, or run the study's spec again into a new folder (the cells/ files stay as they are)"
        )
    try:
        spec = StudySpec.from_mapping(data["spec"])
        ids = {c.id for c in spec.cells()}
    except ValueError as err:
        raise ValueError(f"{path} holds a spec that is no longer valid: {err}") from err
    started = set(data["cells"])
    if ids != started:
        raise ValueError(
            f"the spec in {path} is not the one the study started with: it makes {len(ids)} cells, the study "
            f"started with {len(started)} ({len(ids & started)} in common; was the spec edited, or the package "
            "updated?); a study resumes only with its own spec: restore it, or run the changed spec into a new folder"
        )
    return spec, data["cells"]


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
        saved, _ = load_saved(out)
        if json.loads(json.dumps(saved.to_dict())) != json.loads(json.dumps(spec.to_dict())):
            raise ValueError(
                f"{out} holds another study ({saved.name}); resume it with its own spec or choose another folder"
            )
    else:
        check_new_out(out, "study")
        with fileio.new_folder(out):  # removed again if the study file cannot be written
            fileio.write_json(
                out / STUDY_FILE, {"spec": spec.to_dict(), "cells": {c.id: c.config.to_dict() for c in cells}}
            )
    (out / CELLS_DIR).mkdir(exist_ok=True)
    return cells


def _warm_cache(cells: list[Cell]) -> dict[tuple[str, str, bool], int]:
    """Make what every worker would otherwise make at once: the babbling datasets and the encoders' model files.

    Returns the width of the keys each encoder makes, by :func:`~mirror_imitation.experiment.config.identity.encoder_key` (a recording of another
    width is made again).
    """
    from mirror_imitation.experiment.parts import build_encoder
    from mirror_imitation.posture.babbling import load_or_build

    for dataset in {c.config.dataset_config() for c in cells if c.config.phase2.postures_file is None}:
        load_or_build(dataset)
    return {key: build_encoder(config).dim for key, config in {encoder_key(c.config): c.config for c in cells}.items()}


def _twin_jobs(cells: list[Cell], key_dims: dict[tuple[str, str, bool], int]) -> list[tuple[str, dict[str, Any], int]]:
    """A recording task for every twin the cells need that the cache does not hold (or holds unusable)."""
    from mirror_imitation.experiment.parts import load_codec, load_test_sets

    twins = {twin_key(c.config): c.config for c in cells}
    jobs = []
    for config in twins.values():
        shown = {key: len(ts.shown) for key, ts in load_test_sets(config, load_codec(config)).items()}
        if load_twin(config, shown, key_dims[encoder_key(config)]) is None:
            jobs.append(("twin", config.to_dict(), 0))
    return jobs


def _record(backend: Backend, jobs: list[tuple[str, dict[str, Any], int]], progress: bool) -> None:
    if not jobs:
        return
    with _bar(progress, len(jobs), "recordings", "rec") as bar:
        for _ in backend.run(record_task, jobs):
            bar.update(1)


def stream_task(cells: list[tuple[str, dict[str, Any]]], frames: int, key_dim: int) -> tuple[float, list[Any]]:
    """A worker task: record (or extend) one babbling stream of keys ``key_dim`` wide, then replay every cell
    that shares it.

    Returns the seconds spent recording and, per cell, ``(id, metrics, seconds)`` or a :class:`NeedsFrames`.
    """
    t0 = time.perf_counter()
    record_stream(ExperimentConfig.from_dict(cells[0][1]), frames, key_dim=key_dim)
    return time.perf_counter() - t0, run_cells(cells, frames, key_dim)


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
        ids = {c.id for c in cells}
        results = {cid: data["metrics"] for cid, data in _finished(out).items() if cid in ids}
        todo = [c for c in cells if c.id not in results]
        by_id = {c.id: c for c in todo}
        pending: dict[str, list[Cell]] = {}
        for cell in todo:
            pending.setdefault(stream_key(cell.config), []).append(cell)
        want = {
            h: min(max(c.config.phase1.max_frames for c in cs), max(MIN_FRAMES, 2 * max(c.config.memory.t for c in cs)))
            for h, cs in pending.items()
        }
        key_dims = _warm_cache(todo) if todo else {}
        jobs = _twin_jobs(todo, key_dims)
        t0 = time.perf_counter()
        _record(backend, jobs, progress)
        seconds_recording, seconds_cells = time.perf_counter() - t0, 0.0
        with _bar(progress, len(todo), "cells", "cell") as cell_bar:
            while pending:
                tasks = [
                    ([(c.id, c.config.to_dict()) for c in cs], want[h], key_dims[encoder_key(cs[0].config)])
                    for h, cs in pending.items()
                ]
                more: dict[str, list[Cell]] = {}
                with _bar(progress, len(tasks), "streams", "stream") as stream_bar:
                    for recorded, answers in backend.run(stream_task, tasks):
                        seconds_recording += recorded
                        stream_bar.update(1)
                        for item in answers:
                            if isinstance(item, NeedsFrames):
                                h = stream_key(by_id[item.cell].config)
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
