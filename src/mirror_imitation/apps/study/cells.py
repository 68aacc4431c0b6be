"""A study cell: one run config, replayed from recordings through the same steps as ``run``.

The cell goes through the run's own loop (:func:`~mirror_imitation.experiment.loop.run_loop`):
phase 1 feeds the recorded frames through :func:`~mirror_imitation.experiment.phase1.replay`
(the one per-frame step), and phase 2 answers the recorded twin keys. So a replayed cell
gives, bit for bit, the metrics of ``mirror-imitation run --config`` of the
same config (the timings aside). A cell whose memory is not full when the
recording runs out (and whose frame cap lies beyond it) asks for a longer
recording instead of a result.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mirror_imitation.apps.study.replays import record_stream, record_twin
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.config.identity import codec_key, testsets_key, twin_key
from mirror_imitation.experiment.keycache import StreamRecording, TwinRecording, load_stream, load_twin
from mirror_imitation.experiment.loop import run_loop
from mirror_imitation.experiment.parts import load_codec, load_test_sets, make_memory
from mirror_imitation.experiment.phase1 import Phase1Record, Phase1Recorder, Sink, replay
from mirror_imitation.experiment.results import RunResult
from mirror_imitation.experiment.testsets import TestSets
from mirror_imitation.perception.focused import focused_name
from mirror_imitation.posture.codec import PostureCodec


@dataclass(frozen=True)
class NeedsFrames:
    """A cell that ran out of recorded frames: it needs a recording of at least ``frames``."""

    cell: str
    frames: int


@dataclass
class CellContext:
    """What a worker reuses across the cells it replays: codecs and test sets, by the settings that make them."""

    codecs: dict[str, PostureCodec] = field(default_factory=dict)
    test_sets: dict[str, TestSets] = field(default_factory=dict)
    twins: dict[str, TwinRecording] = field(default_factory=dict)
    selfmodels: dict[str, Any] = field(default_factory=dict)

    def selfmodel(self, config: ExperimentConfig) -> Any:
        """The config's self-model encoder fitted from the caches (``None`` if not cached; read once per model)."""
        from mirror_imitation.experiment.config.identity import selfmodel_spec, spec_hash
        from mirror_imitation.experiment.selfimages import cached_selfmodel

        key = f"{config.perception.encoder}@{spec_hash(selfmodel_spec(config))}"
        if key not in self.selfmodels:
            self.selfmodels[key] = cached_selfmodel(config)
        return self.selfmodels[key]

    def twin(self, config: ExperimentConfig, key_dim: int) -> TwinRecording:
        """The config's recorded twin keys, ``key_dim`` wide (read once per twin spec; recorded here if the
        cached file is missing or cannot serve the config's test sets)."""
        key = twin_key(config)
        if key not in self.twins:
            shown = {name: len(ts.shown) for name, ts in self.sets(config).items()}
            found = load_twin(config, shown, key_dim)
            self.twins[key] = found if found is not None else record_twin(config)
        return self.twins[key]

    def codec(self, config: ExperimentConfig) -> PostureCodec:
        """The config's posture codec (loaded once per posture model)."""
        key = codec_key(config)
        if key not in self.codecs:
            self.codecs[key] = load_codec(config)
        return self.codecs[key]

    def sets(self, config: ExperimentConfig) -> TestSets:
        """The config's test sets (built once per posture and phase-2 settings)."""
        key = testsets_key(config)
        if key not in self.test_sets:
            self.test_sets[key] = load_test_sets(config, self.codec(config))
        return self.test_sets[key]


def _key_name(recorded: str, config: ExperimentConfig) -> str:
    """The keys' name as a run gives it: with the focus (recordings of early versions named the encoder alone)."""
    if config.perception.focus == "none" or "|focus=" in recorded:
        return recorded
    return focused_name(recorded, config.perception.focus)


def replay_cell(
    config: ExperimentConfig, stream: StreamRecording, twin: TwinRecording, context: CellContext
) -> RunResult | None:
    """Replay one cell through the run's loop (:func:`~mirror_imitation.experiment.loop.run_loop`), from the
    recorded frames and twin keys; ``None`` if the recording ended before the memory filled (and before the cap)."""
    codec = context.codec(config)
    cap = config.phase1.max_frames

    def phase1(sinks: Sequence[Sink]) -> tuple[AssociativeMemory, Phase1Record, bool] | None:
        memory = make_memory(config, stream.keys.shape[1], codec, _key_name(stream.encoder, config))
        recorder = Phase1Recorder(keep_keys=config.memory.calibrate == "frames")
        t0 = time.perf_counter()
        replay(stream.frames()[:cap], memory, [recorder, *sinks])
        if not memory.full and len(stream) < cap:
            return None
        return memory, recorder.record(not memory.full, time.perf_counter() - t0), True

    direct, report = _selfmodel_parts(config, context)
    return run_loop(
        config,
        codec,
        context.sets(config),
        phase1,
        lambda progress: twin,
        direct=lambda: direct,
        selfmodel=lambda: report,
    )


def _selfmodel_parts(
    config: ExperimentConfig, context: CellContext
) -> tuple[Callable[[np.ndarray], np.ndarray] | None, dict[str, Any] | None]:
    """With a self-model: what answers directly (``--answer direct``) and what ``metrics.json`` says of it (its
    train and held-out errors), from the caches. A direct answer without the model in the cache is an error."""
    if not config.uses_selfmodel:
        return None, None
    from mirror_imitation.perception.selfmodel_cache import model_report

    encoder = context.selfmodel(config)
    if encoder is None:
        if config.selfmodel.answer == "direct":
            raise RuntimeError(
                "a cell that answers with its self-model's joints (--answer direct) needs the self-model in the "
                "cache, and its recordings were made without one: remove them and run the study again"
            )
        return None, None
    direct = encoder.postures_of_keys if config.selfmodel.answer == "direct" else None
    return direct, model_report(encoder.model)


def run_cells(cells: list[tuple[str, dict[str, Any]]], stream_frames: int, key_dim: int | None = None) -> list[Any]:
    """Replay cells that share one babbling stream (a worker task).

    Args:
        cells: (cell id, config as :meth:`ExperimentConfig.to_dict`) pairs.
        stream_frames: the length of their recorded stream.
        key_dim: the width of their encoder's keys, if known (a recording of another width is not used).

    Returns:
        For each cell, ``(cell id, metrics, seconds)`` or a :class:`NeedsFrames`.
    """
    context = CellContext()
    out: list[Any] = []
    configs = [(cid, ExperimentConfig.from_dict(data)) for cid, data in cells]
    stream = load_stream(configs[0][1], stream_frames, key_dim)
    if stream is None:
        stream = record_stream(configs[0][1], stream_frames, key_dim=key_dim)
    for cid, config in configs:
        t0 = time.perf_counter()
        result = replay_cell(config, stream, context.twin(config, stream.keys.shape[1]), context)
        if result is None:
            out.append(NeedsFrames(cid, min(config.phase1.max_frames, 2 * len(stream))))
        else:
            out.append((cid, result.metrics(), time.perf_counter() - t0))
    return out
