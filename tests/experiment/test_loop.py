"""The one loop of a run (mirror_imitation.experiment.loop): the order of its steps and what its sinks are told."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment import testsets
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.frames import Frame
from mirror_imitation.experiment.keycache import TwinRecording
from mirror_imitation.experiment.loop import RunSink, imitate, run_loop
from mirror_imitation.experiment.phase1 import Phase1Record, Phase1Recorder, Sink, replay
from mirror_imitation.posture.codec import PostureCodec

CONFIG = ExperimentConfig.from_preset("paper", t=4, eps=0.0)


class Journal(RunSink):
    """A sink that writes down every hook it is told, in order."""

    def __init__(self) -> None:
        self.seen: list[str] = []

    def phase1_started(self, pairs: int) -> None:
        self.seen.append(f"phase1 {pairs}")

    def phase1_event(self, event) -> None:  # type: ignore[no-untyped-def]
        self.seen.append("frame" + (" kept" if event.kept else ""))

    def phase1_done(self, memory: AssociativeMemory, record: Phase1Record, fresh: bool) -> None:
        self.seen.append(f"phase1 done {len(memory)} {'fresh' if fresh else 'saved'}")

    def phase2_started(self, images: int) -> None:
        self.seen.append(f"phase2 {images}")

    def phase2_progress(self, images: int) -> None:
        self.seen.append(f"+{images}")

    def done(self, result, memory, record, imitations) -> None:  # type: ignore[no-untyped-def]
        self.seen.append(f"done {result.pairs}")
        self.imitations = imitations

    def close(self) -> None:
        self.seen.append("close")


def _sets(codec: PostureCodec) -> testsets.TestSets:
    rng = np.random.default_rng(3)
    held = codec.decode(rng.uniform(-1, 1, (3, codec.latent_dim)))
    show = codec.decode(rng.uniform(-1, 1, (2, codec.latent_dim)))
    return testsets.TestSets(
        {"heldout": testsets.TestSet("held-out", held, held), "showcase": testsets.TestSet("showcase", show, show)},
        main="heldout",
    )


def _frames(codec: PostureCodec, n: int) -> list[Frame]:
    rng = np.random.default_rng(0)
    values = rng.uniform(-1, 1, (n, codec.latent_dim))
    return [Frame(i, np.zeros(10), values[i], rng.normal(size=6)) for i in range(n)]


def _phase1(codec: PostureCodec, n: int):  # type: ignore[no-untyped-def]
    def phase1(sinks: Sequence[Sink]) -> tuple[AssociativeMemory, Phase1Record, bool] | None:
        memory = AssociativeMemory(6, codec.latent_dim, rule="cosine", d=0.05, eps=0.0, capacity=CONFIG.memory.t)
        recorder = Phase1Recorder()
        replay(_frames(codec, n), memory, [recorder, *sinks])
        if not memory.full:
            return None
        return memory, recorder.record(False, 0.0), True

    return phase1


def _twin(sets: testsets.TestSets) -> TwinRecording:
    rng = np.random.default_rng(1)
    return TwinRecording({key: rng.normal(size=(len(ts.shown), 6)) for key, ts in sets.items()}, None, None)


def test_the_loop_tells_each_sink_every_step_in_order_and_gives_the_result(codec: PostureCodec) -> None:
    sets = _sets(codec)
    recording = _twin(sets)
    journal = Journal()

    def twin(progress):  # type: ignore[no-untyped-def]
        progress(sets.n_shown)
        return recording

    result = run_loop(CONFIG, codec, sets, _phase1(codec, 4), twin, [journal])
    assert result is not None and result.pairs == 4 and result.frames == 4
    assert journal.seen == [
        "phase1 4",
        *["frame kept"] * 4,
        "phase1 done 4 fresh",
        "phase2 5",
        "+5",
        "done 4",
        "close",
    ]
    memory = AssociativeMemory(6, codec.latent_dim, rule="cosine", d=0.05, eps=0.0, capacity=4)
    for frame in _frames(codec, 4):
        memory.add(frame.key, frame.value)
    by_hand = imitate(recording, memory, codec, sets)  # no calibration: phase 2 reads phase 1's memory
    for key in sets:
        np.testing.assert_array_equal(journal.imitations[key].taken, by_hand[key].taken)


def test_a_phase1_that_cannot_finish_gives_no_result_and_the_sinks_are_closed(codec: PostureCodec) -> None:
    journal = Journal()

    def twin(progress):  # type: ignore[no-untyped-def]
        raise AssertionError("the twin is not shown without a whole phase 1")

    assert run_loop(CONFIG, codec, _sets(codec), _phase1(codec, 3), twin, [journal]) is None
    assert journal.seen[0] == "phase1 4" and journal.seen[-1] == "close" and "phase2 5" not in journal.seen


def test_the_sinks_are_closed_when_a_step_fails(codec: PostureCodec) -> None:
    journal = Journal()

    def twin(progress):  # type: ignore[no-untyped-def]
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_loop(CONFIG, codec, _sets(codec), _phase1(codec, 4), twin, [journal])
    assert journal.seen[-2:] == ["phase2 5", "close"]
