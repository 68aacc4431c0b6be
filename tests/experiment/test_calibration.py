"""Tests of self-calibration (mirror_imitation.experiment.calibration)."""

from __future__ import annotations

import numpy as np
import pytest

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.calibration import calibrate, candidates
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.posture.codec import IdentityCodec


def _setup(n: int = 300, t: int = 40) -> tuple[AssociativeMemory, Phase1Record, IdentityCodec]:
    """Frames whose keys are a smooth function of the posture; the first ``t`` are stored."""
    codec = IdentityCodec()
    rng = np.random.default_rng(0)
    z = rng.uniform(-1, 1, (n, 8))
    postures = codec.decode(z)
    keys = np.hstack([np.cos(np.pi * z), np.sin(np.pi * z)]).astype(np.float32)
    memory = AssociativeMemory(16, 8, rule="cosine", d=0.05, eps=0.0, capacity=t)
    for k, v in zip(keys[:t], z[:t], strict=True):
        memory.add(k, v)
    kept = np.arange(n) < t
    return memory, Phase1Record(postures, z, kept, False, 0.0, keys), codec


@pytest.mark.parametrize("method", ["frames", "loo"])
def test_calibration_picks_the_candidate_with_the_smallest_own_error(method: str) -> None:
    memory, record, codec = _setup()
    chosen = calibrate(memory, record, codec, method)
    assert set(chosen.errors) == set(candidates(memory))
    assert chosen.errors[chosen.d] == min(chosen.errors.values())
    assert len(set(np.round(list(chosen.errors.values()), 6))) > 1


def test_frames_calibration_needs_the_keys() -> None:
    memory, record, codec = _setup()
    record = Phase1Record(record.postures, record.values, record.kept, False, 0.0)
    with pytest.raises(ValueError, match="keep_keys"):
        calibrate(memory, record, codec, "frames")
    with pytest.raises(ValueError, match="frames' or 'loo"):
        calibrate(memory, record, codec, "oracle")
