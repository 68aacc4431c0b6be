"""A twin of another body (``--twin-body``): the config, the names it gives, and a run end to end."""

from __future__ import annotations

import hashlib
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.apps.live.commands import parse_command
from mirror_imitation.apps.study.spec import StudySpec
from mirror_imitation.cli import main
from mirror_imitation.experiment.config import LATER_DEFAULTS, ExperimentConfig, without_later_defaults
from mirror_imitation.experiment.config.identity import spec_hash, stream_spec, twin_spec

needs_humanoid = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("dm_control") is None,
    reason='the optional extra humanoid is not installed (pip install -e ".[humanoid]"; .ci/run installs it)',
)
TINY = ["--encoder", "pixels:16", "--t", "5", "--n-test", "3", "--max-frames", "60", "--no-progress"]


def test_a_twin_of_the_learners_own_body_keeps_every_name_and_hash() -> None:
    base = ExperimentConfig.from_preset("imitate")
    same = base.override({"twin_body": "pybullet-icub"})
    assert same == base and same.body.twin is None and same.body.twin_backend == "pybullet-icub"
    assert same.config_hash() == base.config_hash()
    data = base.to_dict()
    del data["body"]["twin"], data["package_version"]  # the config as written before --twin-body existed
    data = without_later_defaults(data, LATER_DEFAULTS)
    assert base.config_hash() == hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]
    assert "twin" not in json.dumps(base.phase1_dict()) and twin_spec(same) == twin_spec(base)
    mujoco = ExperimentConfig.from_preset("paper", body="mujoco-icub")
    assert mujoco.override({"twin_body": "mujoco-icub"}).config_hash() == mujoco.config_hash()


def test_another_twin_body_names_the_twins_recording_and_the_hash_but_not_phase_1() -> None:
    base = ExperimentConfig.from_preset("imitate")
    other = base.override({"twin_body": "mujoco-humanoid"})
    assert other.body.backend == "pybullet-icub" and other.body.twin_backend == "mujoco-humanoid"
    assert other.config_hash() != base.config_hash()
    assert spec_hash(twin_spec(other)) != spec_hash(twin_spec(base)) and twin_spec(other)["body"] == "mujoco-humanoid"
    assert stream_spec(other) == stream_spec(base) and other.phase1_dict() == base.phase1_dict()
    assert ExperimentConfig.from_dict(other.to_dict()) == other


def test_an_unknown_twin_body_is_refused_naming_the_backends() -> None:
    with pytest.raises(ValueError, match=r"unknown twin_body backend 'human'; backends: .*mujoco-humanoid"):
        ExperimentConfig.from_preset("imitate", twin_body="human")


def test_the_twin_body_is_a_study_grid_axis() -> None:
    spec = StudySpec.from_mapping({"presets": ["imitate"], "grid": {"twin_body": ["pybullet-icub", "mujoco-humanoid"]}})
    cells = spec.cells()
    assert [c.config.body.twin_backend for c in cells] == ["pybullet-icub", "mujoco-humanoid"]
    assert cells[0].id == ExperimentConfig.from_preset("imitate").config_hash()
    assert StudySpec.from_file(Path(__file__).parents[2] / "studies" / "humanoid-twin.toml").n_cells > 0


def test_the_dashboard_may_choose_the_twins_body() -> None:
    rng = np.random.default_rng(0)
    command = parse_command(
        b'{"cmd": "scene", "body": "mujoco-humanoid"}', base=np.zeros(10), showcase=np.zeros((1, 10)), rng=rng
    )
    assert command.scene == {"body.twin": "mujoco-humanoid"}
    assert ExperimentConfig().override(command.scene).body.twin_backend == "mujoco-humanoid"


@needs_humanoid
@pytest.mark.e2e
def test_a_run_with_a_humanoid_twin_reports_its_fit(tmp_path: Path, capsys) -> None:
    out, own = tmp_path / "humanoid", tmp_path / "icub"
    assert main(["run", "--twin-body", "mujoco-humanoid", "--out", str(out), *TINY]) == 0
    assert main(["run", "--out", str(own), *TINY]) == 0
    metrics, mine = (json.loads((p / "metrics.json").read_text()) for p in (out, own))
    fit = metrics["twin_fit"]
    assert fit["body"] == "mujoco-humanoid" and fit["over_bound"] == 0 and fit["max_deg"] < fit["bound_deg"]
    assert fit["postures"] == 8 + metrics["n_postures"]  # the showcase and the held-out postures
    assert "twin_fit" not in mine and metrics["config_hash"] != mine["config_hash"]
    assert metrics["pairs"] == mine["pairs"] and metrics["frames"] == mine["frames"]  # the same learner
    assert metrics["errors_heldout_percent"] != mine["errors_heldout_percent"]  # another twin's images
    config = json.loads((out / "config.json").read_text())
    assert config["body"] == {"backend": "pybullet-icub", "twin": "mujoco-humanoid", "eye": 0.0}


@needs_humanoid
def test_the_dashboards_twin_takes_another_body_and_a_missing_extra_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.metadata

    from mirror_imitation.apps.live.commands import CommandError
    from mirror_imitation.apps.live.user import TwinLook
    from mirror_imitation.experiment.pipeline import build
    from mirror_imitation.sim.mujoco_humanoid import MujocoHumanoid

    pipe = build(ExperimentConfig.from_preset("paper", encoder="pixels:8", n_test=2, dataset_n=240))
    look = TwinLook(pipe, process=False)
    try:
        assert not isinstance(look.body, MujocoHumanoid)
        with pytest.raises(CommandError, match="unknown twin_body backend 'nobody'"):
            look.check({"body.twin": "nobody"})
        look.check({"body.twin": "mujoco-humanoid"})
        look.change({"body.twin": "mujoco-humanoid"})
        assert isinstance(look.body, MujocoHumanoid) and look.render(np.zeros(10)).shape == (224, 224, 3)
        look.change({"body.twin": "pybullet-icub"})
        real = importlib.metadata.distribution

        def distribution(name: str) -> importlib.metadata.Distribution:
            if name == "dm-control":
                raise importlib.metadata.PackageNotFoundError(name)
            return real(name)

        monkeypatch.setattr(importlib.metadata, "distribution", distribution)
        with pytest.raises(CommandError, match=r"\.\[humanoid\]"):
            look.check({"body.twin": "mujoco-humanoid"})
    finally:
        look.close()


def test_a_run_whose_twin_body_lacks_its_extra_is_one_error_line_naming_it(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys
) -> None:
    import importlib.metadata

    real = importlib.metadata.distribution

    def distribution(name: str) -> importlib.metadata.Distribution:
        if name == "dm-control":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)  # as if dm-control were not installed
    assert main(["run", "--twin-body", "mujoco-humanoid", "--out", str(tmp_path / "r"), *TINY]) == 2
    lines = capsys.readouterr().err.strip().splitlines()  # "results: FOLDER" first, as every run says
    errors = [line for line in lines if line.startswith("error:")]
    assert errors == [lines[-1]] and errors[0].startswith("error: the mujoco-humanoid body needs")
    assert ".[humanoid]" in errors[0] and not any("Traceback" in line for line in lines)
