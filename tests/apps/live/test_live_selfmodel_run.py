"""The smallest real self-model run, then the live mode on the model its folder keeps (simulated clock), and the\ndashboard's why-panel of its direct answer."""

import importlib.util
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from conftest import TINY_SELF_MODEL  # type: ignore[import-not-found]
from mirror_imitation.apps.live.app import fit_selfmodel
from mirror_imitation.apps.live.drag import drag
from mirror_imitation.apps.live.session import LiveConfig, LiveSession, load_memory
from mirror_imitation.apps.live.why import DIRECT_LABEL
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.apps.run.selfmodel import RUN_MODEL_DIR, find_selfmodel
from mirror_imitation.cli import main
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytest.importorskip("torch")
if importlib.util.find_spec("mujoco") is None:  # not importorskip: MuJoCo must be imported after MUJOCO_GL is set
    pytest.skip("the self-model's e2e run uses the MuJoCo body (extra mujoco)", allow_module_level=True)

SMALL = {**TINY_SELF_MODEL, "answer": "direct", "n_test": 2}


@pytest.mark.e2e
def test_live_answers_with_the_self_model_a_batch_run_kept_in_its_folder(
    linked_cache: Callable[..., Path], tmp_path: Path
) -> None:
    cache = linked_cache("cache", without=("recordings", "selfmodel"))
    run_experiment(ExperimentConfig.from_preset("imitate", **SMALL), tmp_path / "run", progress=False)
    copy = tmp_path / "run" / RUN_MODEL_DIR
    trained = json.loads((copy / "model.json").read_text())
    assert sorted(p.name for p in copy.iterdir()) == ["left.onnx", "model.json", "right.onnx"]
    shutil.rmtree(cache / "selfmodel")  # the run folder alone carries the model
    out = tmp_path / "live"
    live = [
        "live",
        "--config",
        str(tmp_path / "run" / "config.json"),
        "--clock",
        "sim",
        "--no-showcase",
        "--hold",
        "0.5",
    ]
    assert main([*live, "--duration", "30", "--self-model", str(tmp_path / "run"), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["selfmodel"]["source"] == str(copy) and metrics["pairs"] == 5
    assert metrics["selfmodel"]["train_nmae_percent"] == trained["train_nmae_percent"]
    assert metrics["n_postures"] == 2 and np.isfinite(metrics["nmae_raw_percent"])
    assert json.loads((out / "live.json").read_text())["self_model"] == str(tmp_path / "run")
    # the dashboard's why-panel of a direct answer says the network answered (a drag on the page, 2 values)
    config = ExperimentConfig.from_dict(json.loads((tmp_path / "run" / "config.json").read_text()))
    pipe = build(config)
    fit_selfmodel(pipe, find_selfmodel(config, tmp_path / "run"))
    memory = tmp_path / "run" / "memory.npz"
    settings = LiveConfig(clock="sim", showcase=False, memory=str(memory), duration=3.5, joint_speed=90.0)
    session = LiveSession(pipe, settings, load_memory(memory, pipe), display=True)
    try:
        followed = drag(session, "r_elbow", [30.0, 90.0], 1.0)
    finally:
        session.close()
    assert followed.twin == [30.0, 90.0] and followed.why == DIRECT_LABEL
