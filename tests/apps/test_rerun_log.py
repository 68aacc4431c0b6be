"""Rerun recordings of a run: bad paths fail before anything is written; a small run's file reads back."""

import json
from collections import Counter
from pathlib import Path

import pytest

from mirror_imitation.apps.run import rerun_log
from mirror_imitation.apps.run.rerun_log import check_rerun_log
from mirror_imitation.core.joints import JOINT_NAMES


def test_a_bad_recording_path_is_one_line_before_anything_is_written(tmp_path) -> None:
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")
    with pytest.raises(ValueError, match="does not exist; create it"):
        check_rerun_log(tmp_path / "missing" / "run.rrd")
    with pytest.raises(ValueError, match="is a folder; name a file"):
        check_rerun_log(tmp_path)
    with pytest.raises(ValueError, match=r"is a \.rrd file"):
        check_rerun_log(tmp_path / "run.txt")
    assert check_rerun_log(tmp_path / "run.rrd") == tmp_path / "run.rrd"
    assert list(tmp_path.iterdir()) == []


def test_without_rerun_sdk_the_error_says_how_to_install_it(tmp_path, monkeypatch) -> None:
    real = rerun_log.importlib.util.find_spec
    monkeypatch.setattr(rerun_log.importlib.util, "find_spec", lambda name: None if name == "rerun" else real(name))
    with pytest.raises(ModuleNotFoundError, match=r"pip install -e '\.\[viz\]'"):
        check_rerun_log(tmp_path / "run.rrd")


def _rows(path: Path, static: bool = False) -> Counter:
    from rerun.chunk import RrdReader

    rows: Counter = Counter()
    for chunk in RrdReader(path).stream():
        if chunk.is_static == static:
            rows[chunk.entity_path] += chunk.num_rows
    return rows


@pytest.mark.e2e
def test_a_small_run_writes_a_recording_the_rerun_sdk_reads_back(tmp_path) -> None:
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")
    from mirror_imitation.apps.run.batch import run_experiment
    from mirror_imitation.experiment.config import ExperimentConfig

    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", t=5, n_test=2, dataset_n=240)
    rrd = tmp_path / "run.rrd"
    run_experiment(config, tmp_path / "out", progress=False, rerun=rrd)
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    rows = _rows(rrd)
    frames, shown = metrics["frames"], 8 + 2
    assert rows["/mirror/image"] == frames and rows["/memory/pairs"] == frames
    assert all(rows[f"/learner/joints/{j}"] == frames for j in JOINT_NAMES)
    for entity in (
        "/twin/image",
        "/imitator/image",
        "/imitation/nmae",
        "/imitator/answer/0",
        "/imitator/answer/1",
        "/imitator/why/weights",
    ):
        assert rows[entity] == shown, entity
    assert all(rows[f"/{robot}/joints/{j}"] == shown for robot in ("twin", "imitator") for j in JOINT_NAMES)
    # the three 3-D bodies: the URDF logged once each, a transform of every named joint per step
    static = _rows(rrd, static=True)
    for robot, steps in (("learner", frames), ("twin", shown), ("imitator", shown)):
        assert static[f"/{robot}/place"] == 1 and static[f"/{robot}/iCub"] >= 1, robot
        assert static[f"/{robot}/iCub/visual_geometries/r_forearm/visual_0"] >= 1, robot
        assert all(rows[f"/{robot}/body/{j}"] == steps for j in JOINT_NAMES), robot
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
