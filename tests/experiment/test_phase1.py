"""Phase 1 as one per-frame step: the step, its sinks, replay, chunked observation, babbling."""

import numpy as np
import pytest

from mirror_imitation.core.joints import mirror_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser, babble
from mirror_imitation.experiment.phase1 import (
    Frame,
    Phase1Recorder,
    Phase1Step,
    observe,
    replay,
    run_phase1,
)
from mirror_imitation.perception.pixels import PixelEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.pybullet_icub import PyBulletICub


def _policy(codec: PostureCodec, seed: int, step_deg: float) -> BabblingPolicy:
    return BabblingPolicy(GoalChooser(codec, np.random.default_rng(seed)), step_deg)


def _frames(n: int, seed: int = 0) -> list[Frame]:
    rng = np.random.default_rng(seed)
    return [Frame(i, np.zeros(10), rng.uniform(-1, 1, 2), rng.normal(size=6).astype(np.float32)) for i in range(n)]


def test_step_offers_records_and_tells_every_sink() -> None:
    memory = AssociativeMemory(6, 2, rule="cosine", d=0.1, eps=0.3, capacity=4)
    seen: list[bool] = []
    recorder = Phase1Recorder(keep_keys=True)
    step = Phase1Step(memory, [recorder, lambda e: seen.append(e.kept)])
    first = step(_frames(1)[0])
    assert first.kept and first.pairs == 1 and not first.full
    used = replay(_frames(40, seed=1), memory, [recorder])
    assert memory.full and used <= 40
    assert seen == [True] and sum(recorder.kept) == 4 and len(recorder.keys) == len(recorder.kept)
    with pytest.raises(RuntimeError, match="phase 1 is done"):
        step(_frames(1)[0])


def test_replayed_frames_give_the_run_bit_for_bit(codec: PostureCodec) -> None:
    encoder = PixelEncoder(8)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        live = AssociativeMemory(encoder.dim, 2, rule="cosine", d=0.05, eps=0.1, capacity=6)
        record = run_phase1(body, encoder, codec, live, policy=_policy(codec, 2, 8.0), max_frames=200)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        stream = babble(body, _policy(codec, 2, 8.0))
        frames = list(observe(body, encoder, codec, stream, limit=len(record.kept), chunk=1))
    again = AssociativeMemory(encoder.dim, 2, rule="cosine", d=0.05, eps=0.1, capacity=6)
    recorder = Phase1Recorder()
    assert replay(frames, again, [recorder]) == len(record.kept)
    np.testing.assert_array_equal(again.keys, live.keys)
    np.testing.assert_array_equal(again.values, live.values)
    np.testing.assert_array_equal(np.array(recorder.kept), record.kept)
    np.testing.assert_array_equal(np.stack(recorder.postures), record.postures)


def test_observe_stops_at_its_limit(codec: PostureCodec) -> None:
    with PyBulletICub() as body:
        stream = babble(body, _policy(codec, 0, 5.0))
        frames = list(observe(body, PixelEncoder(4), codec, stream, limit=11, chunk=4))
    assert [f.index for f in frames] == list(range(11))


def test_flip_follows_each_frame_by_its_mirror_twin(codec: PostureCodec) -> None:
    encoder = PixelEncoder(4)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        stream = babble(body, _policy(codec, 0, 5.0))
        frames = list(observe(body, encoder, codec, stream, limit=7, chunk=3, flip=True))
        assert [f.index for f in frames] == list(range(7))
        for real, twin in zip(frames[0::2], frames[1::2], strict=False):
            np.testing.assert_array_equal(twin.posture, mirror_posture(real.posture))
            np.testing.assert_array_equal(twin.value, codec.encode(mirror_posture(real.posture)))
            body.set_posture(real.posture)
            np.testing.assert_array_equal(twin.key, encoder.encode(body.render()[:, ::-1].copy())[0])
