"""Rendering in worker processes while the main process encodes (mirror_imitation.experiment.overlap)."""

from __future__ import annotations

import importlib.util
import multiprocessing
import os
import signal

import numpy as np
import pytest

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.goals import BabblingPolicy, GoalChooser
from mirror_imitation.experiment.overlap import RenderWorkerError, RenderWorkers, rendered_chunks
from mirror_imitation.experiment.phase1 import Phase1Event, Phase1Recorder, run_phase1
from mirror_imitation.experiment.phase2 import twin_keys, twin_sets_kept
from mirror_imitation.perception import make_encoder
from mirror_imitation.posture.codec import PostureCodec
from mirror_imitation.sim import make_body
from mirror_imitation.sim.appearance import Appearance
from mirror_imitation.sim.camera import Camera
from mirror_imitation.sim.scene import look, parse_scene


def _policy(codec: PostureCodec, seed: int, step_deg: float) -> BabblingPolicy:
    return BabblingPolicy(GoalChooser(codec, np.random.default_rng(seed)), step_deg)


def _run(codec: PostureCodec, workers: int, capacity: int, encoder_spec: str = "pixels:24") -> dict[str, np.ndarray]:
    """Phase 1 of a few frames; everything it produced, and where the body ended."""
    encoder = make_encoder(encoder_spec)
    body = make_body(camera=Camera(mirror=True))
    memory = AssociativeMemory(encoder.dim, codec.latent_dim, rule="cosine", d=0.05, eps=0.05, capacity=capacity)
    keys = Phase1Recorder(keep_keys=True)
    try:
        record = run_phase1(
            body,
            encoder,
            codec,
            memory,
            policy=_policy(codec, 4, 12.0),
            max_frames=21,
            sinks=[keys],
            render_workers=workers,
        )
        end = body.posture
    finally:
        body.close()
    return {
        "postures": record.postures,
        "values": record.values,
        "kept": record.kept,
        "keys": np.stack(keys.keys),
        "memory_keys": memory.keys,
        "memory_values": memory.values,
        "end": end,
    }


@pytest.mark.parametrize(
    "capacity, workers", [(6, 1), (50, 2)], ids=["memory-fills-early-1-worker", "frame-limit-2-workers"]
)
@pytest.mark.e2e
def test_overlapped_phase1_is_bit_for_bit_the_sequential_one(codec: PostureCodec, capacity: int, workers: int) -> None:
    sequential = _run(codec, 0, capacity)
    overlapped = _run(codec, workers, capacity)
    for name, array in sequential.items():
        assert array.tobytes() == overlapped[name].tobytes(), f"{name} differs with {workers} render workers"
    frames = len(sequential["kept"])
    assert frames == 21 if capacity == 50 else (frames < 21 and len(sequential["memory_keys"]) == capacity)


@pytest.mark.e2e
def test_overlap_keeps_vit_keys_bit_for_bit(codec: PostureCodec) -> None:
    sequential = _run(codec, 0, 4, "dinov2-vits14")
    overlapped = _run(codec, 1, 4, "dinov2-vits14")
    assert sequential["keys"].tobytes() == overlapped["keys"].tobytes()


@pytest.mark.parametrize("scene", [None, "room:background=brick,noise=0.05,shift=0.02,occlusion=0.05"])
def test_workers_render_what_the_main_body_renders(scene: str | None) -> None:
    camera = Camera(mirror=True, size=96)
    postures = [np.array([-50.0, 80, 10, 60, 0, -20, 40, 0, 30, 0]), np.zeros(10)]
    body = make_body(
        appearance=Appearance(color=(0.1, 0.2, 0.7)), camera=camera, scene=parse_scene(scene) if scene else None
    )
    with RenderWorkers(1, "pybullet-icub", body.appearance, body.camera, getattr(body, "scene", None)) as pool:
        pool.submit(postures)
        images = pool.collect()
    expected = []
    for p in postures:
        body.set_posture(p)
        expected.append(body.render())
    body.close()
    assert images.shape == (2, 96, 96, 3) and np.array_equal(images, np.stack(expected))


@pytest.mark.e2e
def test_a_worker_that_dies_stops_phase1_with_a_clear_error(codec: PostureCodec) -> None:
    encoder = make_encoder("pixels:16")
    body = make_body(camera=Camera(mirror=True))
    memory = AssociativeMemory(encoder.dim, codec.latent_dim, rule="cosine", d=0.05, eps=0.0, capacity=500)
    killed: list[int] = []

    def kill_the_worker(event: Phase1Event) -> None:
        if event.frame.index == 2:
            workers = [p for p in multiprocessing.active_children() if p.name.startswith("mirror-imitation-render")]
            assert len(workers) == 1
            os.kill(int(workers[0].pid), signal.SIGKILL)
            killed.append(int(workers[0].pid))

    try:
        with pytest.raises(RenderWorkerError, match=r"render worker 0 \(pid \d+.*died.*nothing was saved"):
            run_phase1(
                body,
                encoder,
                codec,
                memory,
                policy=_policy(codec, 0, 3.0),
                max_frames=400,
                sinks=[kill_the_worker],
                render_workers=1,
            )
    finally:
        body.close()
    assert killed and not [p for p in multiprocessing.active_children() if p.pid in killed]


def test_a_body_the_worker_cannot_build_is_reported() -> None:
    with pytest.raises(RenderWorkerError, match="could not build body 'no-such-body'"):
        RenderWorkers(1, "no-such-body", Appearance(), Camera())
    with pytest.raises(ValueError, match="positive integer"):
        RenderWorkers(0, "pybullet-icub", Appearance(), Camera())


@pytest.mark.parametrize("scene", ["clean", "room"])
def test_the_twin_rendered_by_workers_gives_the_keys_of_the_twin_rendered_here(scene: str) -> None:
    encoder = make_encoder("pixels:24")
    postures = np.stack([np.linspace(-30, 30, 10) + 7 * i for i in range(11)])  # one chunk and a part
    appearance, look_scene = look(parse_scene(scene))
    twin = make_body(appearance=appearance, camera=Camera(offset=(0.0, 0.02, 0.0)), scene=look_scene)
    seen: list[int] = []
    try:
        here = twin_keys(twin, postures, encoder)
        there = twin_keys(twin, postures, encoder, render_workers=2, progress=seen.append)
    finally:
        twin.close()
    assert here.shape == (11, encoder.dim) and sum(seen) == 11
    np.testing.assert_array_equal(here, there)


@pytest.mark.e2e
def test_one_pool_serves_phase1_stopped_early_and_then_the_twin(codec: PostureCodec) -> None:
    """A pool shared by the phases: phase 1 stops with chunks in flight (the memory fills), which are dropped, and
    the same pool then renders the twin's view; every key is the one of rendering in this process."""
    encoder = make_encoder("pixels:24")
    postures = np.stack([np.linspace(-30, 30, 10) + 7 * i for i in range(11)])
    twin = make_body(appearance=Appearance(color="blue"), camera=Camera())
    try:
        here = twin_keys(twin, postures, encoder)
        with RenderWorkers(2, "pybullet-icub") as pool:
            assert len(pool) == 2
            learner = make_body(camera=Camera(mirror=True))
            memory = AssociativeMemory(encoder.dim, codec.latent_dim, rule="cosine", d=0.05, eps=0.05, capacity=6)
            try:
                record = run_phase1(
                    learner, encoder, codec, memory, policy=_policy(codec, 4, 12.0), max_frames=40, render_workers=pool
                )
            finally:
                learner.close()
            there = twin_keys(twin, postures, encoder, render_workers=pool)
            again = twin_keys(twin, postures, encoder, render_workers=pool)
            assert pool.view_of(twin) == 1  # the mirror view was 0, the twin's is built once
    finally:
        twin.close()
    alone = _run(codec, 0, 6)
    np.testing.assert_array_equal(record.postures, alone["postures"][: len(record.postures)])
    np.testing.assert_array_equal(memory.keys, alone["memory_keys"])
    np.testing.assert_array_equal(here, there)
    np.testing.assert_array_equal(here, again)


def test_closing_a_pool_with_a_chunk_in_flight_stops_the_worker_at_once() -> None:
    """Images nobody will read are not waited for: the busy worker is terminated, an idle one asked to stop."""
    pool = RenderWorkers(2, "pybullet-icub", Appearance(), Camera())
    procs = list(pool._procs)
    pool.submit([np.zeros(10)] * 8)  # worker 0 renders; worker 1 is idle
    pool.close()
    assert procs[0].exitcode == -signal.SIGTERM
    assert procs[1].exitcode == 0
    pool.close()  # idempotent


def test_a_pool_started_without_a_view_needs_one_and_renders_each_views_backend() -> None:
    """A pool of one backend renders its own body, and a twin of another backend in a view of its own."""
    with RenderWorkers(1, "pybullet-icub") as pool:
        with pytest.raises(ValueError, match=r"pool.view"):
            pool.submit([np.zeros(10)])
        body = make_body(camera=Camera())
        try:
            images = next(iter(rendered_chunks(body, "pybullet-icub", np.zeros((3, 10)), chunk=8, workers=pool)))
            body.set_posture(np.zeros(10))
            np.testing.assert_array_equal(images[0], body.render())
            own = images[0]
        finally:
            body.close()
        if importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("dm_control") is None:
            return  # the other backend needs the extra humanoid
        other = make_body("mujoco-humanoid", camera=Camera())
        try:
            images = next(iter(rendered_chunks(other, "mujoco-humanoid", np.zeros((2, 10)), chunk=8, workers=pool)))
            other.set_posture(np.zeros(10))
            np.testing.assert_array_equal(images[1], other.render())
            assert not np.array_equal(images[1], own)
        finally:
            other.close()


def test_the_twin_sets_rendered_as_one_stream_give_each_set_its_own_keys() -> None:
    """Phase 2's sets go through the workers as one stream; each set's keys (and chunks) are its own."""
    encoder = make_encoder("pixels:24")
    first = np.stack([np.linspace(-30, 30, 10) + 7 * i for i in range(11)])
    second = np.stack([np.linspace(20, -20, 10) - 5 * i for i in range(3)])
    twin = make_body(camera=Camera())
    seen: list[int] = []
    try:
        alone = [twin_keys(twin, postures, encoder) for postures in (first, second)]
        both = twin_sets_kept(twin, [first, second], encoder, render_workers=1, progress=seen.append)
    finally:
        twin.close()
    assert seen == [8, 3, 3]  # each set cut into its own chunks
    for (keys, keep), expected in zip(both, alone, strict=True):
        assert keep is None
        np.testing.assert_array_equal(keys, expected)
