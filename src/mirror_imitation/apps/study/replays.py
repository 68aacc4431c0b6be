"""Recordings: what a study computes once and replays in many cells, from the key cache ``run`` shares.

The recordings themselves (their specs, names, files and checks) live in
:mod:`mirror_imitation.experiment.keycache`; this module makes them for a
study's worker tasks: the first N frames of a babbling stream (a shorter
recording is extended, not made again) and the twin's keys for every test
set, through the same pipeline steps as ``run``. A cached file that cannot
serve its cells (damaged, without an array it needs, arrays of the wrong
shape, keys of another width than the encoder makes, a test set missing, or
a stream whose postures no longer match the babbling) is named in a warning
and recorded again.
"""

from __future__ import annotations

from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.keycache import StreamFrames, StreamRecording, TwinRecording, load_stream
from mirror_imitation.experiment.pipeline import Pipeline, build


def record_stream(
    config: ExperimentConfig, n_frames: int, pipe: Pipeline | None = None, key_dim: int | None = None
) -> StreamRecording:
    """Record (or read from the cache) the first ``n_frames`` frames of a config's babbling stream.

    A shorter cached recording is extended, not made again: the postures it
    holds are walked through without rendering or encoding (and checked
    against it), and only the new frames are rendered and encoded. A
    flipped stream is recorded in whole pairs. A cached recording whose keys
    are not ``key_dim`` wide (the pipeline's encoder's, when given) is made again.
    """
    cached = load_stream(config, n_frames, pipe.encoder.dim if pipe is not None else key_dim)
    if cached is not None:
        return cached.head(n_frames)
    pipe = pipe or build(config)
    frames = StreamFrames(config, pipe.encoder.dim, pipe.key_name)
    want = n_frames + (config.phase1.flip and n_frames % 2)
    body = pipe.learner()
    try:
        for _ in pipe.stream_frames(body, frames, want):
            pass
    finally:
        body.close()
    recording = frames.save() or frames.recorded
    if recording is None:
        raise RuntimeError(f"the babbling stream gave no frame for {config.preset}")
    return recording


def record_twin(config: ExperimentConfig, pipe: Pipeline | None = None) -> TwinRecording:
    """Record (or read from the cache) the twin's keys for every test set of a config."""
    return (pipe or build(config)).twin_recording(cache=True)
