"""Values with no upper bound ran forever or gave a plausible number with the twin out of view: each is one
``error:`` line naming its limit, before any folder is written."""

import json
from pathlib import Path

import pytest

from mirror_imitation.cli import main
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.posture.babbling import MAX_POSTURES, BabblingConfig
from mirror_imitation.sim.camera import MAX_OFFSET_M

SMALL = ["--encoder", "pixels:8", "--t", "5", "--n-test", "2", "--no-progress"]


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, errors
    return errors[0]


def test_a_dataset_too_large_to_build_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match=f"at most {MAX_POSTURES:,} postures"):
        BabblingConfig(n=1_000_000_000_000)
    assert main(["dataset", "--n", "1000000000000", "--out", str(tmp_path / "d.npz")]) == 2
    assert "at most" in _one_error(capsys) and not (tmp_path / "d.npz").exists()
    config = ExperimentConfig.from_preset("best", encoder="pixels:8", t=5).to_dict()
    config["posture"]["dataset_n"] = 10**12
    (tmp_path / "c.json").write_text(json.dumps(config))
    assert main(["run", "--config", str(tmp_path / "c.json"), "--out", str(tmp_path / "run")]) == 2
    assert "at most" in _one_error(capsys) and not (tmp_path / "run").exists()


def test_a_camera_that_would_not_see_the_robot_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="out of view"):
        ExperimentConfig.from_preset("best", camera_offset=(0.0, MAX_OFFSET_M + 0.1, 0.0))
    ExperimentConfig.from_preset("best", camera_offset=(0.0, MAX_OFFSET_M, 0.0))
    assert main(["run", *SMALL, "--camera-offset", "1e300,0,0", "--out", str(tmp_path / "run")]) == 2
    line = _one_error(capsys)
    assert "--camera-offset" in line and "out of view" in line and not (tmp_path / "run").exists()


def test_a_perception_batch_without_end_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["live", "--clock", "sim", *SMALL[:-1], "--perception-batch", "1000000000", "--out", str(tmp_path / "l")]
    assert main(argv) == 2
    assert "(--perception-batch) must be <= " in _one_error(capsys)
    assert not (tmp_path / "l").exists()
