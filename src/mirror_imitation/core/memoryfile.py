"""A memory's file: its keys, values and metadata in one ``.npz`` (the metadata a JSON string, no pickle).

:meth:`AssociativeMemory.save <mirror_imitation.core.memory.AssociativeMemory.save>`
and ``load`` go through :func:`write_memory` and :func:`read_memory`. Reading
checks the file against itself before a pair is stored: the format name, the
metadata an empty memory is built from, the expected key dimension and encoder,
the arrays' declared shapes (their headers, before they are read) against the
stored length and the capacity; then each pair is added, so a non-finite one is refused as the memory refuses it. Every
failure is one ValueError that names the file.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from os import PathLike
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from mirror_imitation.fileio import write_npz
from mirror_imitation.npzread import check_rows, read_npz

FORMAT = "mirror_imitation.AssociativeMemory"
FORMAT_VERSION = 1
MAX_META_NUMBERS = 1 << 14
"""The most 8-byte units the metadata member (one JSON string of a few hundred bytes) may declare."""


class _Memory(Protocol):
    """What reading a file needs of the memory it fills."""

    key_dim: int
    value_dim: int
    capacity: int
    encoder: str

    def add(self, key: npt.ArrayLike, value: npt.ArrayLike) -> None: ...


M = TypeVar("M", bound=_Memory)


def write_memory(path: str | PathLike[str], metadata: dict[str, Any], keys: np.ndarray, values: np.ndarray) -> None:
    """Write ``keys``, ``values`` and ``metadata`` (as JSON) to a ``.npz`` file atomically."""
    meta = np.array([json.dumps(metadata)])
    write_npz(path, keys=np.ascontiguousarray(keys), values=np.ascontiguousarray(values), meta=meta)


def read_memory(
    path: str | PathLike[str],
    empty: Callable[[dict[str, Any]], M],
    *,
    expected_key_dim: int | None = None,
    expected_encoder: str | None = None,
) -> M:
    """The memory :func:`write_memory` wrote: ``empty(metadata)`` filled with the file's pairs, each checked."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"memory file not found: {p}")
    try:  # the metadata first (itself bounded); each member's header is checked against its size
        shapes = check_rows(p, 1, "a memory file's metadata is", {"meta": MAX_META_NUMBERS})
        meta = json.loads(str(read_npz(p, ["meta"])["meta"][0]))
        keys_shape, values_shape = shapes["keys"][0], shapes["values"][0]
        if not isinstance(meta, dict):
            raise ValueError(f"its metadata is a JSON {type(meta).__name__}, not an object")
        if meta.get("format") != FORMAT:
            raise ValueError(f"format is {meta.get('format')!r}, not {FORMAT!r}")
        memory = empty(meta)
    except (
        OSError,
        ValueError,
        KeyError,
        IndexError,
        TypeError,
        RecursionError,
        MemoryError,
        zipfile.BadZipFile,
    ) as err:
        raise ValueError(f"{p} is not a valid memory file ({err}); re-create it with AssociativeMemory.save") from err
    if expected_key_dim is not None and memory.key_dim != expected_key_dim:
        raise ValueError(
            f"{p} holds keys of dimension {memory.key_dim} (encoder {memory.encoder!r}), but the "
            f"current encoder gives dimension {expected_key_dim}; use the memory's encoder or re-run phase 1"
        )
    if expected_encoder is not None and memory.encoder != expected_encoder:
        raise ValueError(
            f"{p} was made with encoder {memory.encoder!r}, not {expected_encoder!r}; "
            "use the memory's encoder or re-run phase 1"
        )
    n = meta.get("len")
    if keys_shape != (n, memory.key_dim) or values_shape != (n, memory.value_dim) or n > memory.capacity:
        raise ValueError(
            f"{p} is not a valid memory file (keys {keys_shape}, values {values_shape}, len {n}, "
            f"capacity {memory.capacity} disagree)"
        )  # from the headers: the arrays are read only once they agree with the metadata
    try:
        data = read_npz(p, ["keys", "values"])
        keys, values = data["keys"], data["values"]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
        raise ValueError(f"{p} is not a valid memory file ({err}); re-create it with AssociativeMemory.save") from err
    for i, (key, value) in enumerate(zip(keys, values, strict=True)):
        try:
            memory.add(key, value)
        except ValueError as err:
            raise ValueError(
                f"{p} is not a valid memory file (pair {i}: {err}); re-create it with AssociativeMemory.save"
            ) from err
    return memory
