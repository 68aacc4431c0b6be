"""The live mode with a self-model a batch run trained: found by its run folder or model folder, checked, refused.

Tiny untrained networks (no torch) stand in for a trained model: what is checked is where the model is read from
and what is refused, each in one line; ``tests/apps/live/test_live_selfmodel_run.py`` runs a real one.
"""

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation import fileio
from mirror_imitation.apps.live.agents import AssociationAgent
from mirror_imitation.apps.live.blackboard import Blackboard
from mirror_imitation.apps.live.clock import SimClock
from mirror_imitation.apps.live.messages import CameraFrame, Percept, Picture
from mirror_imitation.apps.live.topics import ANSWER, LEARNER, PERCEPT, PHASE, TWIN_FRAME
from mirror_imitation.apps.live.why import DIRECT_LABEL, answered_directly
from mirror_imitation.apps.run.folder import CONFIG_FILE
from mirror_imitation.apps.run.selfmodel import RUN_MODEL_DIR, find_selfmodel, keep_in_run, run_encoder
from mirror_imitation.cli import main
from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.phase1 import Phase1Step
from mirror_imitation.perception.selfmodel import SelfModel, untrained
from mirror_imitation.posture.codec import IdentityCodec

TINY = dict(
    encoder="selfmodel:embed", t=5, self_frames=12, self_res=16, self_width=4, self_depth=2, self_embed=8, n_test=2
)


def _config(**extra: object) -> ExperimentConfig:
    return ExperimentConfig.from_preset("imitate", **{**TINY, **extra})


def _model(config: ExperimentConfig) -> SelfModel:
    """An untrained model of ``config``'s settings, described as a trained one is."""
    raw = untrained(config.selfmodel, config.selfmodel.resolution, seed=3)
    return SelfModel(raw.graphs, raw.resolution, raw.embed, {"settings": config.selfmodel.net_dict()})


def _run_folder(path: Path, config: ExperimentConfig, keep: bool = True) -> Path:
    """A batch run's folder as far as a self-model is concerned: its config.json and (``keep``) its model copy."""
    path.mkdir()
    fileio.write_json(path / CONFIG_FILE, config.to_dict())
    if keep:
        keep_in_run(path, _model(config), config)
    return path


def _one_line(err: pytest.ExceptionInfo[ValueError], pattern: str) -> None:
    text = str(err.value)
    assert "\n" not in text and re.search(pattern, text), text


def test_a_run_folder_and_a_model_folder_name_the_same_self_model(tmp_path: Path) -> None:
    config = _config()
    run = _run_folder(tmp_path / "run", config)
    by_run = find_selfmodel(config, run)
    by_folder = find_selfmodel(config, run / RUN_MODEL_DIR)
    assert by_run.model.identity == by_folder.model.identity == _model(config).identity
    assert by_run.source == str(run / RUN_MODEL_DIR)
    encoder = run_encoder(run, config)  # export reads the run's own copy
    assert encoder is not None and encoder.model is not None and encoder.model.identity == by_run.model.identity


def test_a_truncated_or_tampered_model_is_refused_in_one_line_that_says_how_to_get_it_back(tmp_path: Path) -> None:
    config = _config()
    run = _run_folder(tmp_path / "run", config)
    graph = run / RUN_MODEL_DIR / "left.onnx"
    graph.write_bytes(graph.read_bytes()[:100])
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, run)
    _one_line(err, r"left\.onnx does not match its SHA-256.*truncated or edited.*run --config .*config\.json")
    # a graph replaced by garbage whose checksum was updated too: it does not run
    meta_path = run / RUN_MODEL_DIR / "model.json"
    meta = json.loads(meta_path.read_text())
    graph.write_bytes(b"not an onnx graph")
    meta["sha256"][1] = hashlib.sha256(b"not an onnx graph").hexdigest()
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, run / RUN_MODEL_DIR)
    _one_line(err, r"left\.onnx does not run as a self-model's graph.*copy it again")
    meta_path.write_text("{")
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, run)
    _one_line(err, r"model\.json is not a self-model's description")


def test_a_model_of_another_configuration_is_refused_naming_what_differs(tmp_path: Path) -> None:
    run = _run_folder(tmp_path / "run", _config(self_width=8))
    with pytest.raises(ValueError) as err:
        find_selfmodel(_config(), run)
    _one_line(err, r"trained with other settings: --self-width 8 \(this run: 4\).*--config RUN/config\.json")
    other_seed = _run_folder(tmp_path / "seed1", _config(seed=1))
    with pytest.raises(ValueError) as err:
        find_selfmodel(_config(), other_seed)
    _one_line(err, r"another configuration: its self-images come from other options: --seed 1 \(this run: 0\); give")
    with pytest.raises(ValueError) as err:  # the model folder alone still carries its spec
        find_selfmodel(_config(), other_seed / RUN_MODEL_DIR)
    _one_line(err, r"another configuration: its self-images were babbled otherwise")


def test_no_model_anywhere_says_how_to_make_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(fileio.CACHE_ENV, str(tmp_path / "empty-cache"))
    config = _config()
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, None)
    _one_line(err, r"does not train a self-model.*mirror-imitation run --preset imitate-self.*--self-model")
    old = _run_folder(tmp_path / "old", config, keep=False)  # a run folder of before the copy, the cache cleared
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, old)
    _one_line(err, r"keeps no copy of its self-model.*cache holds it no more.*run --config .*old/config\.json")
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, tmp_path)
    _one_line(err, r"--self-model takes a batch run's folder .* is neither")
    frozen = _run_folder(tmp_path / "frozen", ExperimentConfig.from_preset("imitate"), keep=False)
    with pytest.raises(ValueError) as err:
        find_selfmodel(config, frozen)
    _one_line(err, r"has no self-model \(its key is pixels:48\)")


def test_live_refuses_a_self_model_for_a_frozen_key_and_a_missing_one_before_any_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(fileio.CACHE_ENV, str(tmp_path / "empty-cache"))
    out = tmp_path / "out"
    base = ["live", "--clock", "sim", "--no-progress", "--out", str(out)]
    assert main([*base, "--preset", "imitate", "--self-model", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "--self-model names the self-model of a learned key" in err, err
    assert main([*base, "--preset", "imitate", *(f"--{k.replace('_', '-')}={v}" for k, v in TINY.items())]) == 2
    err = capsys.readouterr().err
    assert err.count("error:") == 1 and "does not train a self-model" in err and "Traceback" not in err, err
    assert not out.exists()


def _direct_agent() -> tuple[AssociationAgent, AssociativeMemory]:
    rng = np.random.default_rng(2)
    codec = IdentityCodec()
    memory = AssociativeMemory(4, codec.latent_dim, rule="cosine", d=0.1, capacity=6)
    for _ in range(6):
        memory.add(rng.normal(size=4), codec.encode(rng.uniform(-20, 20, 10)))
    wanted = np.array([-30.0, 40.0, 10.0, 60.0, 0.0, -20.0, 30.0, 5.0, 50.0, 0.0])

    def direct(keys: np.ndarray) -> np.ndarray:
        return np.repeat(wanted[None], len(keys), axis=0)

    return AssociationAgent(Phase1Step(memory, []), codec, max_frames=10, cost=0.002, direct=direct), memory


def test_a_direct_answer_sets_the_imitator_s_goal_and_a_key_that_is_not_finite_keeps_the_memory_s() -> None:
    association, memory = _direct_agent()
    board = Blackboard(SimClock())
    board.write(PHASE, 2)
    frame = CameraFrame(TWIN_FRAME, 0, 0.0, REST_POSTURE.copy(), 0, Picture(None, REST_POSTURE))
    out = association.step(board, 0.0, board.write(PERCEPT, Percept(np.array([0.1, 0.2, 0.3, 0.4]), frame, 0)))
    assert association.direct is not None
    wanted = association.direct(np.zeros((1, 4)))[0]
    np.testing.assert_allclose(out[LEARNER.goal].posture, wanted)
    np.testing.assert_allclose(out[ANSWER], IdentityCodec().encode(wanted))
    bad = Percept(np.array([0.1, np.nan, 0.3, 0.4]), frame, 0)
    out = association.step(board, 0.1, board.write(PERCEPT, bad))
    np.testing.assert_array_equal(out[ANSWER], memory.values.mean(axis=0))


def test_the_why_of_a_direct_answer_says_the_network_answered_with_its_joints() -> None:
    association, _ = _direct_agent()
    assert association.direct is not None
    block = answered_directly(association.direct, np.array([0.1, 0.2, 0.3, 0.4]))
    assert block["label"] == DIRECT_LABEL and block["direct"] is True and block["pairs"] == []
    assert block["degrees"] == {"r_shoulder_pitch": -30.0, "r_shoulder_roll": 40.0, "r_shoulder_yaw": 10.0,
                                "r_elbow": 60.0, "l_shoulder_pitch": -20.0, "l_shoulder_roll": 30.0,
                                "l_shoulder_yaw": 5.0, "l_elbow": 50.0}  # fmt: skip
    bad = answered_directly(association.direct, np.array([np.nan, 0.0, 0.0, 0.0]))
    assert bad["direct"] is False and "memory" in str(bad["label"])
