"""The self-model: a tiny training end to end to ONNX run by onnxruntime, determinism, divergence, its cache."""

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.perception import check_encoder, make_encoder, selftrain
from mirror_imitation.perception import selfmodel as sm
from mirror_imitation.perception import selfmodel_cache as smc
from mirror_imitation.perception.selfnet import NetSettings, scaled_joints

pytest.importorskip("torch")

TINY = NetSettings(width=4, depth=2, embed=8, epochs=2, batch_size=2, holdout=0.25)


@dataclass
class Data:
    """Self-images as a self-model reads them: 4 frames of 16 x 16, two movements."""

    right: np.ndarray
    left: np.ndarray
    masks: np.ndarray
    postures: np.ndarray
    movement: np.ndarray
    checksum: str = "tiny"

    @property
    def resolution(self) -> int:
        return int(self.right.shape[1])

    def __len__(self) -> int:
        return len(self.postures)

    def arm(self, side: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (self.right, self.left)[side], self.masks, self.postures[:, 5 * side : 5 * side + 5]


def _data(n: int = 4, size: int = 16) -> Data:
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, size=(2, n, size, size, 3), dtype=np.uint8)
    masks = rng.random((n, size, size)) < 0.3
    postures = np.tile([-30.0, 30.0, 0.0, 45.0, 0.0], (n, 2)) + rng.uniform(-10, 10, size=(n, 10))
    postures[:, [4, 9]] = 0.0
    return Data(images[0], images[1], masks, postures, np.repeat(np.arange(2), n // 2))


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("MIRROR_IMITATION_CACHE", str(tmp_path))
    return tmp_path


def test_a_tiny_training_runs_end_to_end_to_onnx_models_that_onnxruntime_runs(cache: Path) -> None:
    data = _data()
    model = smc.load_or_train(data, TINY)
    assert model.info["frames"] == 4 and len(model.info["train_loss"][0]) == 2
    assert np.isfinite(model.info["train_nmae_percent"]) and np.isfinite(model.info["heldout_nmae_percent"])
    embedding, joints = model.run(0, data.right)
    assert embedding.shape == (4, 8) and joints.shape == (4, 5) and embedding.dtype == np.float32
    encoder = sm.SelfModelEncoder("embed", 8, model=model)
    check_encoder(encoder)
    keys = encoder.encode(np.full((2, 32, 32, 3), 255, np.uint8))
    assert keys.shape == (2, 16)
    joint_keys = sm.SelfModelEncoder("joints", 8, model=model)
    # the direct answer read from the embedding keys is the network's own joints
    direct = encoder.postures_of_keys(encoder.encode(np.full((1, 32, 32, 3), 200, np.uint8)))
    assert np.allclose(
        direct, joint_keys.postures_of_keys(joint_keys.encode(np.full((1, 32, 32, 3), 200, np.uint8))), atol=1e-3
    )
    # cached: read back without training (the graphs bytes for bytes)
    again = smc.load_or_train(data, TINY)
    assert again.graphs == model.graphs and again.info["train_seconds"] == model.info["train_seconds"]


def test_two_trainings_give_the_same_model_bytes(cache: Path) -> None:
    one = smc.load_or_train(_data(), TINY, cache=False)
    two = smc.load_or_train(_data(), TINY, cache=False)
    assert [hashlib.sha256(g).hexdigest() for g in one.graphs] == [hashlib.sha256(g).hexdigest() for g in two.graphs]
    assert one.info["train_loss"] == two.info["train_loss"]


def test_a_loss_that_is_not_finite_stops_with_the_epoch_and_the_learning_rate(
    cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = selftrain._loss
    calls = {"n": 0}

    def diverging(torch, kind, predicted, target):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        loss = real(torch, kind, predicted, target)
        return loss * float("nan") if calls["n"] > 2 else loss

    monkeypatch.setattr(selftrain, "_loss", diverging)
    with pytest.raises(ValueError, match=r"diverged at epoch 2 of 2 .*--self-lr, now 0.003"):
        smc.load_or_train(_data(), TINY)
    assert not (cache / "selfmodel").exists() or not any((cache / "selfmodel").iterdir())


def test_a_tampered_model_is_trained_again_with_one_warning(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    data = _data()
    model = smc.load_or_train(data, TINY)
    folder = smc.model_dir(data.checksum, TINY, data.resolution)
    (folder / "right.onnx").write_bytes(b"not a graph")
    with caplog.at_level(logging.WARNING):
        again = smc.load_or_train(data, TINY)
    assert again.graphs == model.graphs
    assert sum("damaged" in r.message for r in caplog.records) == 1


def test_held_out_frames_are_whole_movements() -> None:
    movement = np.array([0, 0, 0, 1, 1, 2, 2, 2, 3, 4])
    train, val = selftrain.split_movements(movement, 0.4)
    assert set(movement[val]) == {3, 4} and set(movement[train]) == {0, 1, 2}


def test_the_registry_s_self_model_is_an_untrained_control_that_conforms() -> None:
    encoder = make_encoder("selfmodel:joints")
    assert encoder.name == "selfmodel:joints(untrained)" and encoder.dim == 8
    check_encoder(encoder)
    with pytest.raises(ValueError, match="selfmodel:KIND takes a kind of embed, joints"):
        make_encoder("selfmodel:pose")


def test_training_without_torch_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(ModuleNotFoundError, match=r'pip install -e "\.\[train\]"'):
        selftrain.require_torch()


def test_scaled_joints_span_minus_one_to_one() -> None:
    from mirror_imitation.core.joints import PAPER_RANGES_DEG

    assert np.allclose(scaled_joints(PAPER_RANGES_DEG[:5, 0][None]), -1) and np.allclose(
        scaled_joints(PAPER_RANGES_DEG[:5, 1][None]), 1
    )


def test_the_model_runs_fast_with_onnxruntime() -> None:
    model = sm.untrained(NetSettings(), 64)
    assert smc.ms_per_frame(model, frames=16, repeats=1) < 50  # loose: the measured figure is in docs/selfmodel.md


def test_no_held_out_movements_leaves_the_held_out_error_empty(cache: Path) -> None:
    from dataclasses import replace

    model = smc.load_or_train(_data(), replace(TINY, holdout=0.0), cache=False)
    assert model.info["heldout_nmae_percent"] is None and model.info["heldout_loss"][0] == [None, None]
    assert model.info["train_nmae_percent"] is not None
