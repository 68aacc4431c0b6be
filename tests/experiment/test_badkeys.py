"""Keys that carry no pose (mirror_imitation.experiment.badkeys): the check, and a run whose encoder gives them."""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.badkeys import (
    KeyTally,
    bad_key_metrics,
    bad_keys,
    counts_from_json,
    counts_json,
    finite_answers,
    key_fault,
)
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.phase1 import Frame, Phase1Recorder, Phase1Step, replay
from mirror_imitation.perception import ENCODERS
from mirror_imitation.perception.focus import fit_focus
from mirror_imitation.perception.focused import FocusedEncoder
from mirror_imitation.perception.halves import HalvesEncoder
from mirror_imitation.perception.pixels import PixelEncoder
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.pybullet_icub import PyBulletICub

CLEAN = {"frames": 0, "non_finite": 0, "constant": 0, "all_identical": 0}


def test_the_check_finds_non_finite_and_constant_rows_and_an_all_identical_stream() -> None:
    rng = np.random.default_rng(0)
    keys = rng.uniform(0, 1, (6, 8)).astype(np.float32)
    keys[1, 3] = np.nan
    keys[2, 0] = -np.inf
    keys[3] = 0.7  # every feature the same number
    keys[4] = 0.0  # a zero key is constant too
    keys[5, :4] = 0.25  # constant in its first half only: constant per arm, not as one key
    found = bad_keys(keys)
    assert found.non_finite.tolist() == [False, True, True, False, False, False]
    assert found.constant.tolist() == [False, False, False, True, True, False]
    assert not found.all_identical
    assert found.counts() == {"frames": 6, "non_finite": 2, "constant": 2, "all_identical": 0}
    per_arm = bad_keys(keys, parts=2)
    assert per_arm.constant.tolist() == [False, False, False, True, True, True]
    pair = bad_keys([keys[:, :4], keys[:, 4:]])  # the per-arm arrays themselves
    assert pair.counts() == per_arm.counts()
    with pytest.raises(ValueError, match="equal parts"):
        bad_keys(keys, parts=3)


def test_constant_means_one_number_to_float32_precision_and_never_a_legitimate_key() -> None:
    near = np.full((1, 48), 0.5, dtype=np.float32)
    near[0, 7] = np.nextafter(np.float32(0.5), np.float32(1.0))  # one float32 step: the same number
    assert bad_keys(near).constant[0]
    one_level = np.full((1, 48), 1.0, dtype=np.float32)
    one_level[0, 0] = 254 / 255  # a single pixel one grey level darker carries something
    assert not bad_keys(one_level).constant[0]
    assert not bad_keys(np.array([[0.3]], dtype=np.float32)).constant[0]  # one feature is no "every feature"


def test_every_same_finite_key_is_an_all_identical_stream() -> None:
    blank = np.tile(np.linspace(0, 1, 12, dtype=np.float32), (5, 1))
    assert bad_keys(blank).all_identical and not bad_keys(blank).constant.any()
    blank[2] = np.nan  # a non-finite row does not break it, nor count as a frame like the others
    assert bad_keys(blank).counts() == {"frames": 5, "non_finite": 1, "constant": 0, "all_identical": 1}
    assert not bad_keys(blank[:1]).all_identical  # one key is no stream to tell apart


def test_the_pixels_of_real_focused_images_are_good_keys_and_an_emptied_frame_is_constant() -> None:
    rng = np.random.default_rng(1)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        images, masks = [], []
        for _ in range(4):
            body.set_posture(rng.uniform(-30, 30, 10))
            image, mask = body.render_with_mask()
            images.append(image)
            masks.append(mask)
    images_, masks_ = np.stack(images), np.stack(masks)
    focus = fit_focus("oracle")
    for encoder in (PixelEncoder(8), HalvesEncoder(PixelEncoder(8)), PixelEncoder(1)):
        focused = FocusedEncoder(encoder, focus)
        parts = 2 if isinstance(encoder, HalvesEncoder) else 1
        for keys in (encoder.encode(images_), focused.encode_kept(images_, masks_)[0]):
            assert bad_keys(keys, parts).counts() == {**CLEAN, "frames": 4}, encoder
    emptied = FocusedEncoder(PixelEncoder(8), focus).encode_kept(images_, np.zeros_like(masks_))[0]
    assert bad_keys(emptied).counts() == {"frames": 4, "non_finite": 0, "constant": 4, "all_identical": 1}


def test_the_tally_counts_a_stream_frame_by_frame_as_the_check_counts_it_at_once() -> None:
    rng = np.random.default_rng(2)
    keys = rng.normal(size=(9, 6)).astype(np.float32)
    keys[2, 1], keys[5] = np.inf, 3.0
    for stream in (keys, np.tile(keys[0], (4, 1)), keys[:1]):
        tally = KeyTally()
        for key in stream:
            tally.add(key, key_fault(key, 2))
        assert tally.counts() == bad_keys(stream, 2).counts()
    assert key_fault(keys[2]) == "non_finite" and key_fault(keys[5]) == "constant" and key_fault(keys[0]) is None
    assert counts_from_json(counts_json(tally.counts())) == tally.counts()
    with pytest.raises(ValueError, match="whole numbers"):
        counts_from_json('{"frames": 1.5}')


def test_a_key_that_is_not_finite_is_answered_with_the_mean_stored_value_and_the_others_as_before() -> None:
    rng = np.random.default_rng(3)
    memory = AssociativeMemory(6, 2, rule="cosine", d=0.1, capacity=8)
    for _ in range(8):
        memory.add(rng.normal(size=6), rng.uniform(-1, 1, 2))
    queries = rng.normal(size=(5, 6))
    plain, _ = memory.query(queries)
    answers, flagged = finite_answers(memory, queries)
    np.testing.assert_array_equal(answers, plain)
    assert not flagged.any()
    queries[1, 0], queries[3, 5] = np.nan, np.inf
    answers, flagged = finite_answers(memory, queries)
    assert flagged.tolist() == [False, True, False, True, False] and np.isfinite(answers).all()
    np.testing.assert_array_equal(answers[flagged], np.tile(memory.values.mean(axis=0), (2, 1)))
    np.testing.assert_array_equal(answers[~flagged], plain[~flagged])  # bit for bit: each row scored alone
    one, bad_one = finite_answers(memory, queries[1])
    assert bad_one.shape == () and bool(bad_one) and np.array_equal(one, memory.values.mean(axis=0))


def test_phase_1_never_offers_a_key_that_is_not_finite() -> None:
    rng = np.random.default_rng(4)
    memory = AssociativeMemory(6, 2, rule="cosine", d=0.1, eps=0.0, capacity=10)
    frames = [Frame(i, np.zeros(10), rng.uniform(-1, 1, 2), rng.normal(size=6).astype(np.float32)) for i in range(8)]
    frames[0] = Frame(0, np.zeros(10), np.zeros(2), np.full(6, np.nan, np.float32))  # an empty memory would take it
    frames[4] = Frame(4, np.zeros(10), np.zeros(2), np.full(6, 2.0, np.float32))
    recorder = Phase1Recorder()
    events: list = []
    replay(frames, memory, [recorder, events.append])
    assert [e.fault for e in events][:5] == ["non_finite", None, None, None, "constant"]
    assert not events[0].kept and len(memory) == 7 and np.isfinite(memory.keys).all()
    assert recorder.record(True, 0.0).bad_keys == {"frames": 8, "non_finite": 1, "constant": 1, "all_identical": 0}
    assert Phase1Step(memory).parts == 1


def test_each_stream_with_a_bad_key_is_named_in_one_warning(caplog: pytest.LogCaptureFixture) -> None:
    memory = AssociativeMemory(4, 2, encoder="pixels:8|focus=motion")
    memory.add(np.arange(4.0), [0.0, 0.0])
    twin = [np.ones((3, 4)), np.full((2, 4), np.nan)]
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        found = bad_key_metrics({**CLEAN, "frames": 7}, twin, memory)
    assert found == {
        "phase1": {**CLEAN, "frames": 7},
        "phase2": {"frames": 5, "non_finite": 2, "constant": 3, "all_identical": 1},
    }
    assert len(caplog.records) == 1 and "phase 1 at the mirror" not in caplog.text
    assert caplog.records[0].getMessage() == (
        "the twin's stream: of the 5 keys of pixels:8|focus=motion, 2 not finite (NaN or infinite: each was "
        "answered with the mean stored posture); 3 constant (every feature the same number: no pose in them); "
        "every finite key the same (the memory cannot tell the frames apart); try another focus (--focus) or "
        "encoder (--encoder) (counted in metrics.json: bad_keys.phase2)"
    )
    assert bad_key_metrics(None, None, memory) is None


class _Poisoned:
    """pixels:8 whose keys come out bad by their place in each encoded batch: the first NaN, the second constant."""

    def __init__(self) -> None:
        self.inner = PixelEncoder(8)
        self.name, self.dim = "test-poisoned", self.inner.dim

    def encode(self, images: np.ndarray) -> np.ndarray:
        keys = self.inner.encode(images)
        keys[0, 5] = np.nan
        if len(keys) > 1:
            keys[1] = 0.5
        return keys


@pytest.fixture
def poisoned() -> Iterator[str]:
    ENCODERS.register("test-poisoned", lambda arg, **kw: _Poisoned())
    try:
        yield "test-poisoned"
    finally:
        ENCODERS.unregister("test-poisoned")


SMALL = {"t": 5, "n_test": 3, "dataset_n": 240, "max_frames": 300, "step_deg": 6.0, "calibrate": "frames"}


@pytest.mark.e2e
def test_a_run_whose_encoder_gives_bad_keys_warns_counts_them_and_keeps_nan_out_of_the_memory(
    poisoned: str, tmp_path: Path, linked_cache, caplog: pytest.LogCaptureFixture
) -> None:
    linked_cache("cache")
    config = ExperimentConfig.from_preset("best", encoder=poisoned, **SMALL)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        result = run_experiment(config, tmp_path / "run", progress=False, cache=True)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    bad = metrics["bad_keys"]
    frames = metrics["frames"]
    chunks = -(-frames // 8)  # phase 1 encodes 8 frames at a time: the first of each is NaN, the second constant
    assert bad["phase1"] == {"frames": frames, "non_finite": chunks, "constant": chunks - (frames % 8 == 1),
                             "all_identical": 0}  # fmt: skip
    assert bad["phase2"] == {"frames": 11, "non_finite": 2, "constant": 2, "all_identical": 0}  # 3 + 8 images, 2 chunks
    assert result.bad_keys == bad and metrics["pairs"] == 5
    memory = AssociativeMemory.load(tmp_path / "run" / "memory.npz")
    assert np.isfinite(memory.keys).all() and np.isfinite(memory.values).all()
    assert all(np.isfinite(v) for k, v in metrics.items() if k.startswith("nmae_"))
    assert np.isfinite(metrics["d_calibrated"])
    warnings = [r.getMessage() for r in caplog.records if "counted in metrics.json: bad_keys" in r.getMessage()]
    assert warnings == [
        f"phase 1 at the mirror: of the {frames} keys of test-poisoned, {chunks} not finite (NaN or infinite: their "
        f"pairs were not stored); {bad['phase1']['constant']} constant (every feature the same number: no pose in "
        "them); try another focus (--focus) or encoder (--encoder) (counted in metrics.json: bad_keys.phase1)",
        "the twin's stream: of the 11 keys of test-poisoned, 2 not finite (NaN or infinite: each was answered with "
        "the mean stored posture); 2 constant (every feature the same number: no pose in them); try another focus "
        "(--focus) or encoder (--encoder) (counted in metrics.json: bad_keys.phase2)",
    ]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        replayed = run_experiment(config, tmp_path / "replayed", progress=False, cache=True).metrics()
    assert "recording it again" not in caplog.text, "a recording that holds the encoder's NaN keys is sound"
    times = ("seconds_phase1", "seconds_phase2")
    assert {k: v for k, v in replayed.items() if k not in times} == {
        k: v for k, v in result.metrics().items() if k not in times
    }
    assert caplog.text.count("counted in metrics.json: bad_keys") == 2
