"""The cameras' recent frames and perception batching them: which frames are encoded, in what order, at what cost."""

import numpy as np
import pytest

from mirror_imitation.apps.live.agents import AssociationAgent
from mirror_imitation.apps.live.blackboard import Blackboard
from mirror_imitation.apps.live.clock import BatchCost, SimClock, SimClockRunner
from mirror_imitation.apps.live.messages import BodyState, CameraFrame, Percept, Picture
from mirror_imitation.apps.live.topics import (
    ANSWER,
    LEARNER,
    MIRROR_FRAME,
    PERCEPT,
    PHASE,
    PHASE1_EVENT,
    PHASE1_SEEN,
    TWIN_FRAME,
)
from mirror_imitation.apps.live.vision import FP32_BATCH_MARGINAL, CameraAgent, PerceptionAgent, batch_cost
from mirror_imitation.core.joints import REST_POSTURE
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.phase1 import Phase1Recorder, Phase1Step
from mirror_imitation.perception import make_encoder
from mirror_imitation.posture.codec import IdentityCodec


class Mean:
    name, dim = "mean", 1

    def encode(self, images):
        return images.reshape(len(images), -1).mean(axis=1, keepdims=True).astype(np.float32)


def _render(posture: np.ndarray) -> np.ndarray:
    """A 64x64 picture that differs with the posture (a stripe whose place and shade follow joint 1)."""
    image = np.zeros((64, 64, 3), np.uint8)
    k = int(posture[1]) % 60
    image[:, k : k + 4] = 40 + 3 * k
    image[k // 2 :, :, 1] = 255 - 2 * k
    return image


def _camera(window: int) -> CameraAgent:
    """The mirror camera of phase 1, every 0.05 s, keeping its last ``window`` frames."""
    return CameraAgent(
        "mirror-camera",
        _render,
        LEARNER.posture,
        MIRROR_FRAME,
        period=0.05,
        cost=0.05,
        phases=frozenset({1}),
        eager=False,
        window=window,
    )


def _stream(batch: int, frames: int, every: int) -> tuple[list, PerceptionAgent]:
    """A camera writing ``frames`` frames (posture joint 1 = 0, 1, 2, ...) and perception free every ``every`` frames."""
    board = Blackboard(SimClock())
    camera = _camera(batch)
    perception = PerceptionAgent(make_encoder("pixels:32"), {1: MIRROR_FRAME}, cost=0.1, batch=batch)
    percepts = []
    for i in range(frames):
        posture = REST_POSTURE.copy()
        posture[1] = float(i)
        board.write(LEARNER.posture, BodyState(posture, 1, True))
        entry = board.write(MIRROR_FRAME, camera.step(board, 0.05 * i, None)[MIRROR_FRAME])
        if i % every == 0:
            percepts.append(perception.step(board, 0.05 * i, entry)[PERCEPT])
    return percepts, perception


def test_perception_encodes_the_newest_frame_and_counts_the_dropped_ones() -> None:
    board = Blackboard(SimClock())
    perception = PerceptionAgent(Mean(), {1: "mirror.frame"}, cost=0.1)
    for index in (0, 1, 4):
        image = np.full((4, 4, 3), index, np.uint8)
        entry = board.write("mirror.frame", CameraFrame.of_image("mirror.frame", index, 0.0, image))
        out = perception.step(board, 0.0, entry)
    assert out["percept"].dropped == 2 and perception.dropped == 2
    assert out["percept"].key[0] == pytest.approx(4.0)


def test_one_frame_a_step_is_the_newest_only_and_drops_the_rest() -> None:
    percepts, perception = _stream(batch=1, frames=10, every=3)
    assert [p.frame.index for p in percepts] == [0, 3, 6, 9]
    assert [p.dropped for p in percepts] == [0, 2, 2, 2] and perception.dropped == 6
    assert all(p.earlier == () and p.frame.earlier == () and p.batch() == (p,) for p in percepts)
    assert perception.encoded == 4 and perception.step_cost() == 0.1


def test_a_batch_covers_the_frames_one_frame_a_step_drops_in_order_with_the_same_keys() -> None:
    percepts, perception = _stream(batch=4, frames=10, every=3)
    batches = [[p.frame.index for p in percept.batch()] for percept in percepts]
    assert batches == [[0], [1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert perception.dropped == 0 and perception.encoded == 10
    alone = make_encoder("pixels:32")
    for percept in percepts:
        assert all(p.earlier == () for p in percept.earlier)
        for p in percept.batch():
            np.testing.assert_array_equal(p.key, alone.encode(_render(p.frame.posture)[None])[0])
    assert percepts[-1].frame.earlier[0].earlier == (), "a frame's history holds no history: memory stays bounded"


def test_a_batch_takes_at_most_n_frames_and_drops_the_older_ones() -> None:
    percepts, perception = _stream(batch=4, frames=11, every=5)
    assert [[p.frame.index for p in percept.batch()] for percept in percepts] == [[0], [2, 3, 4, 5], [7, 8, 9, 10]]
    assert [p.dropped for p in percepts[1].batch()] == [1, 0, 0, 0]
    assert perception.dropped == 2 and perception.dropped == sum(p.dropped for q in percepts for p in q.batch())


def test_a_batch_costs_the_encoders_batch_cost() -> None:
    cost = BatchCost(0.1, FP32_BATCH_MARGINAL)
    assert cost(1) == 0.1 and cost(4) == pytest.approx(0.1 * (1 + 3 * 0.71))
    assert cost(8) / 8 == pytest.approx(0.0671 / 0.0904 * 0.1, rel=0.01), "the bench's 67.1 ms against 90.4 ms"
    assert batch_cost(make_encoder("pixels:8"), 0.005) == BatchCost(0.005, 1.0)
    one_per_call = type("Int8", (), {"name": "dinov2-vits14-int8[cls]", "batch_size": 1})()
    assert batch_cost(one_per_call, 0.1)(4) == pytest.approx(0.4)


def test_the_simulated_clock_charges_each_batch_its_cost() -> None:
    clock = SimClock()
    board = Blackboard(clock)
    camera = _camera(4)
    perception = PerceptionAgent(make_encoder("pixels:8"), {1: MIRROR_FRAME}, cost=BatchCost(0.1, 0.5), batch=4)
    seen: list = []
    board.listen(lambda e: seen.append(e) if e.name == PERCEPT else None)
    steps: list[tuple[int, float]] = []
    charged = perception.step_cost
    perception.step_cost = lambda: steps.append((perception.batched, charged())) or steps[-1][1]
    runner = SimClockRunner(board, [camera, perception], lambda: False, clock, 2.0, frozenset({LEARNER.posture}))
    runner.run()
    sizes = [len(e.value.batch()) for e in seen]
    assert max(sizes) > 1 and perception.dropped > 0
    assert sizes == [n for n, _ in steps][: len(sizes)], "a step still running at the end is not published"
    assert all(cost == pytest.approx(0.1 * (1 + 0.5 * (n - 1))) for n, cost in steps)
    assert runner.stats["perception"].busy_s == pytest.approx(sum(cost for _, cost in steps))
    assert all(
        b.time - a.time >= steps[i + 1][1] - 1e-9 for i, (a, b) in enumerate(zip(seen[:-1], seen[1:], strict=True))
    )


def test_phase_1_offers_every_frame_of_a_batch_in_order() -> None:
    percepts, _ = _stream(batch=4, frames=10, every=3)
    memory = AssociativeMemory(percepts[0].key.shape[0], IdentityCodec().latent_dim, capacity=100)
    recorder = Phase1Recorder()
    association = AssociationAgent(Phase1Step(memory, [recorder]), IdentityCodec(), max_frames=1000, cost=0.002)
    board = Blackboard(SimClock())
    events = []
    for percept in percepts:
        out = association.step(board, 0.0, board.write(PERCEPT, percept))
        assert association.step_cost() == pytest.approx(0.002 * len(percept.batch()))
        events.extend([*out[PHASE1_EVENT].get("earlier", []), out[PHASE1_EVENT]])
    assert [p[1] for p in recorder.postures] == list(range(10)) and association.frames == 10
    assert len(events) == 10 and events[-1]["pairs"] == len(memory)


def test_phase_1_offers_only_frames_a_step_apart() -> None:
    percepts, _ = _stream(batch=4, frames=10, every=3)
    memory = AssociativeMemory(percepts[0].key.shape[0], IdentityCodec().latent_dim, capacity=100)
    recorder = Phase1Recorder()
    codec = IdentityCodec()
    association = AssociationAgent(Phase1Step(memory, [recorder]), codec, 1000, 0.002, frame_step_deg=3.0)
    board = Blackboard(SimClock())
    for percept in percepts:
        out = association.step(board, 0.0, board.write(PERCEPT, percept))
        assert out is None or association.step_cost() == pytest.approx(0.002 * association.offered)
    assert [p[1] for p in recorder.postures] == [0, 3, 6, 9] and association.frames == 4
    assert association.skipped == 6 and sum(association.frames_per_goal.values()) == 10
    with pytest.raises(ValueError, match=">= 0 degrees"):
        AssociationAgent(Phase1Step(memory, []), codec, 1000, 0.002, frame_step_deg=-1.0)


def test_phase_1_offers_the_arm_still_at_a_goal_once_and_says_it_saw_it() -> None:
    codec = IdentityCodec()
    memory = AssociativeMemory(2, codec.latent_dim, capacity=100)
    recorder = Phase1Recorder()
    association = AssociationAgent(Phase1Step(memory, [recorder]), codec, 1000, 0.002, frame_step_deg=3.0)
    board = Blackboard(SimClock())
    seen = []
    for i, (joint, seq, still) in enumerate([(0, 0, True), (2, 1, False), (4, 1, False), (5, 1, True), (5, 1, True)]):
        posture = REST_POSTURE.copy()
        posture[1] = joint
        frame = CameraFrame(MIRROR_FRAME, i, 0.1 * i, posture, seq, Picture(_render, posture), still=still)
        out = association.step(board, 0.1 * i, board.write(PERCEPT, Percept(np.array([joint, 1.0]), frame, 0)))
        seen.append(None if out is None else out.get(PHASE1_SEEN))
    assert [p[1] for p in recorder.postures] == [0, 4, 5] and association.skipped == 2
    assert seen == [0, None, None, 1, 1], "every still frame perceived says so, offered or not"


def test_the_camera_marks_the_frames_of_a_body_at_rest() -> None:
    board = Blackboard(SimClock())
    camera = _camera(1)
    board.write(LEARNER.posture, BodyState(REST_POSTURE.copy(), 3, False))
    assert camera.step(board, 0.0, None)[MIRROR_FRAME].still
    board.write(LEARNER.posture, BodyState(REST_POSTURE.copy(), 4, True))
    assert not camera.step(board, 0.05, None)[MIRROR_FRAME].still


def test_phase_1_ends_in_the_middle_of_a_batch_when_the_memory_is_full() -> None:
    percepts, _ = _stream(batch=4, frames=10, every=3)
    memory = AssociativeMemory(percepts[0].key.shape[0], IdentityCodec().latent_dim, capacity=100)
    association = AssociationAgent(Phase1Step(memory, []), IdentityCodec(), max_frames=2, cost=0.002)
    board = Blackboard(SimClock())
    association.step(board, 0.0, board.write(PERCEPT, percepts[0]))
    out = association.step(board, 0.0, board.write(PERCEPT, percepts[1]))
    assert out[PHASE] == 2 and association.frames == 2 and "earlier" not in out[PHASE1_EVENT]


def test_phase_2_answers_a_key_that_is_not_finite_with_the_mean_stored_posture() -> None:
    rng = np.random.default_rng(5)
    codec = IdentityCodec()
    memory = AssociativeMemory(4, codec.latent_dim, rule="cosine", d=0.1, capacity=6)
    for _ in range(6):
        memory.add(rng.normal(size=4), codec.encode(rng.uniform(-20, 20, 10)))
    association = AssociationAgent(Phase1Step(memory, []), codec, max_frames=10, cost=0.002)
    board = Blackboard(SimClock())
    board.write(PHASE, 2)
    frame = CameraFrame(TWIN_FRAME, 0, 0.0, REST_POSTURE.copy(), 0, Picture(None, REST_POSTURE))
    percept = Percept(np.array([0.1, np.nan, 0.3, 0.4], np.float32), frame, 0)
    out = association.step(board, 0.0, board.write(PERCEPT, percept))
    np.testing.assert_array_equal(out[ANSWER], memory.values.mean(axis=0))
    assert np.isfinite(out[LEARNER.goal].posture).all() and len(memory) == 6
