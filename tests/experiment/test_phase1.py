"""Phase 1 as one per-frame step: the step, its sinks, replay, chunked observation, babbling."""

import numpy as np
import pytest

from mirror_imitation.core.joints import REST_POSTURE, as_postures, mirror_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.phase1 import (
    Frame,
    Phase1Recorder,
    Phase1Step,
    babbling_postures,
    latent_path,
    observe,
    replay,
    run_phase1,
)
from mirror_imitation.perception.pixels import PixelEncoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim.pybullet_icub import PyBulletICub
from mirror_imitation.sim.scene import Camera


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
    args = dict(seed=2, step_deg=8.0, max_frames=200)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        live = AssociativeMemory(encoder.dim, 2, rule="cosine", d=0.05, eps=0.1, capacity=6)
        record = run_phase1(body, encoder, codec, live, **args)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        stream = babbling_postures(body, codec, np.random.default_rng(2), 8.0)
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
        stream = babbling_postures(body, codec, np.random.default_rng(0), 5.0)
        frames = list(observe(body, PixelEncoder(4), codec, stream, limit=11, chunk=4))
    assert [f.index for f in frames] == list(range(11))


def test_latent_path_moves_along_the_manifold_in_small_steps(codec: PostureCodec) -> None:
    start, goal = np.array([-0.9, -0.9]), np.array([0.9, 0.8])
    path = latent_path(codec, start, goal, step_deg=3.0)
    np.testing.assert_array_equal(path[-1], as_postures(codec.decode(goal))[0])
    steps = np.abs(np.diff(np.vstack([as_postures(codec.decode(start)), path]), axis=0)).max(axis=1)
    assert steps[:-1].min() >= 3.0 and steps.max() < 6.0
    on_manifold = codec.project(path)
    assert np.abs(on_manifold - path).mean() < 2.0  # measured 0.97 degrees: G(H(G(z))) ~ G(z)


def test_babbling_goals_stay_in_the_latent_range(codec: PostureCodec) -> None:
    with PyBulletICub() as robot:
        stream = babbling_postures(robot, codec, np.random.default_rng(0), 5.0, path="latent", latent_range=0.3)
        postures = np.stack([next(stream) for _ in range(80)])
    latents = codec.encode(postures[40:])
    assert np.abs(latents).max() < 0.6, "goals drawn in [-0.3, 0.3]^2 keep the path near the centre"


def test_babbling_never_stalls_when_goals_go_nowhere(codec: PostureCodec) -> None:
    with PyBulletICub() as robot:
        stream = babbling_postures(robot, codec, np.random.default_rng(0), 5.0, latent_range=1e-300)
        postures = np.stack([next(stream) for _ in range(200)])
    assert len(postures) == 200 and np.abs(np.diff(postures[-50:], axis=0)).max() == 0.0


def test_flip_follows_each_frame_by_its_mirror_twin(codec: PostureCodec) -> None:
    encoder = PixelEncoder(4)
    with PyBulletICub(camera=Camera(mirror=True)) as body:
        stream = babbling_postures(body, codec, np.random.default_rng(0), 5.0)
        frames = list(observe(body, encoder, codec, stream, limit=7, chunk=3, flip=True))
        assert [f.index for f in frames] == list(range(7))
        for real, twin in zip(frames[0::2], frames[1::2], strict=False):
            np.testing.assert_array_equal(twin.posture, mirror_posture(real.posture))
            np.testing.assert_array_equal(twin.value, codec.encode(mirror_posture(real.posture)))
            body.set_posture(real.posture)
            np.testing.assert_array_equal(twin.key, encoder.encode(body.render()[:, ::-1].copy())[0])


def test_babbling_towards_given_goal_postures_reaches_them(codec: PostureCodec) -> None:
    goals = np.array([[-60.0, 90.0, 0.0, 50.0, 0.0, -30.0, 30.0, 0.0, 45.0, 0.0]])
    with PyBulletICub() as body:
        stream = babbling_postures(body, codec, np.random.default_rng(0), 10.0, goals=goals)
        postures = [next(stream) for _ in range(30)]
    assert any(np.array_equal(p, goals[0]) for p in postures)


def test_cover_babbling_spreads_its_goals_and_depends_only_on_the_seed(codec: PostureCodec) -> None:
    rng = np.random.default_rng(4)
    goals = np.tile(REST_POSTURE, (200, 1))
    goals[:, :4] += rng.uniform(0, 20, (200, 4))  # many postures near rest ...
    goals[:5, :4] = [[-90.0, 150.0, 70.0, 100.0]] * 5  # ... and a few far away

    def visited(cover: int, seed: int = 0) -> list[np.ndarray]:
        with PyBulletICub() as body:
            stream = babbling_postures(body, codec, np.random.default_rng(seed), 40.0, goals=goals, cover=cover)
            return [next(stream) for _ in range(40)]

    far = [p for p in visited(cover=32) if np.array_equal(p, as_postures(goals[0])[0])]
    assert far, "the farthest candidate (an arm stretched out) is visited early"
    assert all(np.array_equal(a, b) for a, b in zip(visited(32), visited(32), strict=True))
