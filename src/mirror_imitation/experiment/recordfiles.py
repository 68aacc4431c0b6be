"""The key cache's files: each recording written with the digest of its content, and read only when whole.

A recording is set aside (named in one warning, then recorded again) when it
cannot be read, when a member's header declares more than its bytes hold (a
crafted shape is damage, not a memory error), when its stored spec is not
the one its name stands for, or when its content no longer matches its
digest (an array replaced inside a well-formed file). A file the cache cannot
keep (a full disk, a folder in its place) is one warning, and the run goes on.
"""

from __future__ import annotations

import hashlib
import logging
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.npzread import read_npz

log = logging.getLogger(__name__)

_WARNED: set[tuple[str, str, int, int]] = set()


def rejected(path: Path, why: str) -> None:
    """Warn that recording ``path`` is set aside, once for a file as it is (a run may look at it twice)."""
    try:
        stat = path.stat()
        seen = (str(path), why, stat.st_mtime_ns, stat.st_size)
    except OSError:
        seen = (str(path), why, 0, 0)
    if seen not in _WARNED:
        _WARNED.add(seen)
        log.warning("the recording %s %s; recording it again", path, why)


def _digest(arrays: Mapping[str, np.ndarray]) -> str:
    """A SHA-256 of every array's name, type, shape and bytes: a recording's content, not just its zip CRCs."""
    sha = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        sha.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        sha.update(a.tobytes())
    return sha.hexdigest()


def content_digest(arrays: Mapping[str, np.ndarray]) -> str:
    """The SHA-256 a recording of ``arrays`` is written with (see :func:`write_recording`)."""
    return _digest(arrays)


def write_recording(path: Path, **arrays: np.ndarray) -> bool:
    """Write a recording with the digest of its content; a cache that cannot take it is one warning."""
    return fileio.write_cache_npz(path, digest=np.array(_digest(arrays)), **arrays)


def read_recording(path: Path, spec_text: str) -> dict[str, np.ndarray] | None:
    """The arrays of recording ``path`` if it is readable, whole and made for ``spec_text`` (its stored spec) (else a warning and ``None``)."""
    if path.is_dir():
        rejected(path, "is a folder, not a file (remove it to let the cache keep the recording)")
        return None
    if not path.is_file():
        return None
    try:
        data = read_npz(path)
    except (OSError, ValueError, EOFError, MemoryError, zipfile.BadZipFile) as err:
        rejected(path, f"is damaged ({err})")
        return None
    if "spec" not in data or str(data["spec"]) != spec_text:
        rejected(path, "is not the one its name stands for (its stored spec differs: a foreign file)")
        return None
    digest = str(data.pop("digest", ""))
    if digest != _digest(data):
        rejected(path, "is damaged (its content does not match its checksum: edited or made by an older version)")
        return None
    return data


def finite(*arrays: np.ndarray) -> bool:
    """Whether every array holds floating-point numbers, all finite."""
    return all(a.dtype.kind == "f" and bool(np.isfinite(a).all()) for a in arrays)
