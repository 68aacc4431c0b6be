"""Resuming a study: damaged cell files run again; a damaged or edited study.json is refused before any work."""

import json
import logging
from pathlib import Path

import pytest

from mirror_imitation.apps.study.backends import LocalBackend
from mirror_imitation.apps.study.runner import STUDY_FILE, load_saved, run_study
from mirror_imitation.apps.study.spec import StudySpec

pytestmark = pytest.mark.e2e

TIMING = ("seconds_phase1", "seconds_phase2")
SPEC = {
    "name": "damaged",
    "presets": ["best"],
    "seeds": "0-2",
    "grid": {"t": [3, 6]},
    "fixed": {"n_test": 3, "dataset_n": 240, "max_frames": 300, "step_deg": 6.0, "encoder": "pixels:8"},
}


def _strip(results: dict) -> dict:
    return {cid: {k: v for k, v in m.items() if k not in TIMING} for cid, m in results.items()}


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("study") / "s"
    outcome = run_study(StudySpec.from_mapping(SPEC), out, LocalBackend(1), progress=False)
    return out, _strip(outcome.results)


DAMAGES = {
    "an empty object": lambda d: {},
    "an array": lambda d: [],
    "null metrics": lambda d: {**d, "metrics": None},
    "a string metric": lambda d: {**d, "metrics": {**d["metrics"], "nmae_percent": "7.1"}},
    "no key_dim": lambda d: {**d, "metrics": {k: v for k, v in d["metrics"].items() if k != "key_dim"}},
}


def test_damaged_cell_files_run_again(
    finished: tuple[Path, dict], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    source, results = finished
    out = tmp_path / "copy"
    out.mkdir()
    (out / STUDY_FILE).write_bytes((source / STUDY_FILE).read_bytes())
    (out / "cells").mkdir()
    files = sorted((source / "cells").glob("*.json"))
    damaged = []
    assert len(files) > len(DAMAGES)
    for path, damage in zip(files, DAMAGES.values(), strict=False):
        (out / "cells" / path.name).write_text(json.dumps(damage(json.loads(path.read_text()))))
        damaged.append(path.name)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        again = run_study(StudySpec.from_mapping(SPEC), out, LocalBackend(1), progress=False, resume=True)
    assert _strip(again.results) == results
    for name in damaged:
        assert f"{out / 'cells' / name}" in caplog.text
    assert "the cell runs again" in caplog.text


def test_a_cell_whose_metric_is_nan_runs_again(
    finished: tuple[Path, dict], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    source, results = finished
    out = tmp_path / "copy"
    out.mkdir()
    (out / STUDY_FILE).write_bytes((source / STUDY_FILE).read_bytes())
    (out / "cells").mkdir()
    files = sorted((source / "cells").glob("*.json"))
    for path in files:
        (out / "cells" / path.name).write_bytes(path.read_bytes())
    edited = json.loads(files[0].read_text())
    edited["metrics"]["nmae_percent"] = float("nan")
    (out / "cells" / files[0].name).write_text(json.dumps(edited))  # json writes NaN, and reads it back
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        again = run_study(StudySpec.from_mapping(SPEC), out, LocalBackend(1), progress=False, resume=True)
    assert _strip(again.results) == results
    assert f"{out / 'cells' / files[0].name}" in caplog.text and "not a finite number" in caplog.text


@pytest.mark.parametrize("content", ["{}", "[]", '{"spec": [], "cells": {}}', '"study"'])
def test_a_damaged_study_file_is_a_clear_error(finished: tuple[Path, dict], tmp_path: Path, content: str) -> None:
    (tmp_path / STUDY_FILE).write_text(content)
    with pytest.raises(ValueError, match=rf"{STUDY_FILE} is not a study's record .*'spec' and 'cells'"):
        load_saved(tmp_path)
    with pytest.raises(FileNotFoundError, match="holds no study.json"):
        load_saved(tmp_path / "nowhere")


def test_an_edited_spec_is_refused_so_the_cells_announced_are_the_cells_finished(
    finished: tuple[Path, dict], tmp_path: Path
) -> None:
    source, results = finished
    saved = json.loads((source / STUDY_FILE).read_text())
    spec, cells = load_saved(source)
    assert spec.n_cells == len(cells) == len(results) == 6
    saved["spec"]["grid"]["t"] = [3, 6, 9]
    (tmp_path / STUDY_FILE).write_text(json.dumps(saved))
    with pytest.raises(
        ValueError, match=r"not the one the study started with: it makes 9 cells, .* with 6 \(6 in common"
    ):
        load_saved(tmp_path)
    with pytest.raises(ValueError, match="not the one the study started with"):
        run_study(StudySpec.from_mapping(saved["spec"]), tmp_path, LocalBackend(1), progress=False, resume=True)
    assert not (tmp_path / "cells").exists()
