"""A saved memory for live phase 2 (``live --memory FILE``), checked before anything is written."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment.pipeline import Pipeline


def load_memory(path: str | Path, pipe: Pipeline) -> AssociativeMemory:
    """A saved memory for phase 2, checked against the encoder (key dimension and name) and the posture model
    (its values' dimension, and values it decodes to finite postures)."""
    memory = AssociativeMemory.load(path, expected_key_dim=pipe.encoder.dim, expected_encoder=pipe.encoder.name)
    if len(memory) == 0:
        raise ValueError(f"{path} holds no pairs; phase 2 needs a memory that phase 1 filled")
    if memory.value_dim != pipe.codec.latent_dim:
        raise ValueError(
            f"{path} holds values of dimension {memory.value_dim}, but this run's posture model gives "
            f"{pipe.codec.latent_dim}; give the posture settings the memory was made with, or run phase 1 again"
        )
    with np.errstate(all="ignore"):
        postures = np.asarray(pipe.codec.decode(memory.values), dtype=np.float64)
    if not np.isfinite(postures).all():
        raise ValueError(
            f"{path} holds values the posture model cannot turn into postures (the largest |value| is "
            f"{float(np.abs(memory.values).max()):.3g}; they decode to numbers that are not finite); run phase 1 again"
        )
    return memory
