"""The key cache's files: each recording written with a keyed digest of its content, and read only when whole.

A recording is set aside (named in one warning, then recorded again) when it
cannot be read, when a member's header declares more than its bytes hold (a
crafted shape is damage, not a memory error), when its stored spec is not
the one its name stands for, or when its content no longer matches its
digest (an array replaced inside a well-formed file). A file the cache cannot
keep (a full disk, a folder in its place) is one warning, and the run goes on.

The digest is keyed: beside the SHA-256 of the content a recording carries
its HMAC-SHA256 under a secret of the recordings' folder (:data:`KEY_FILE`,
32 random bytes made once, atomically, readable by its owner only). So a file
whose values were changed and whose SHA-256 was recomputed is still caught by
whoever cannot read that secret (another user of a shared cache, a recording
copied from another cache); whoever can read it (the cache's owner) can sign
anything. A recording of an older version (no keyed digest) is recorded
again, with one warning; it is never trusted.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import secrets
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mirror_imitation import fileio
from mirror_imitation.npzread import read_npz

log = logging.getLogger(__name__)

_WARNED: set[tuple[str, str, int, int]] = set()
KEY_FILE = ".recordings.key"
"""The secret of a recordings folder that keys every recording's digest (see the module docstring)."""
KEY_BYTES = 32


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


def _read_key(folder: Path) -> bytes | None:
    """The secret of recordings folder ``folder``, or ``None`` if it has none (or not a whole one)."""
    try:
        key = (folder / KEY_FILE).read_bytes()
    except OSError:
        return None
    return key if len(key) == KEY_BYTES else None


def _make_key(folder: Path) -> bytes:
    """The secret of ``folder``, made if missing: written whole to a private temporary file (mode 0600) and
    linked into place, so no reader sees half a key and two writers agree on one."""
    key = _read_key(folder)
    if key is not None:
        return key
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{KEY_FILE}.tmp.{os.getpid()}.{secrets.token_hex(4)}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(secrets.token_bytes(KEY_BYTES))
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, folder / KEY_FILE)
        except FileExistsError:
            pass  # another writer made it first (or left a damaged one: replaced below)
        if _read_key(folder) is None:
            os.replace(tmp, folder / KEY_FILE)
    finally:
        tmp.unlink(missing_ok=True)
    key = _read_key(folder)
    if key is None:
        raise OSError(f"cannot make the recordings' key {folder / KEY_FILE}")
    return key


def _keyed(key: bytes, digest: str) -> str:
    return hmac.new(key, digest.encode(), hashlib.sha256).hexdigest()


def write_recording(path: Path, **arrays: np.ndarray) -> bool:
    """Write a recording with the digest of its content, keyed by its folder's secret; a cache that cannot
    take it (or its secret) is one warning."""
    digest = _digest(arrays)
    try:
        key = _make_key(path.parent)
    except OSError as err:
        log.warning("the cache cannot keep %s (%s); the run goes on without it", path, err.strerror or err)
        return False
    return fileio.write_cache_npz(path, digest=np.array(digest), keyed=np.array(_keyed(key, digest)), **arrays)


def read_recording(path: Path, spec_text: str) -> dict[str, np.ndarray] | None:
    """The arrays of recording ``path`` if it is readable, whole, signed with its folder's secret and made for
    ``spec_text`` (its stored spec) (else a warning and ``None``)."""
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
    keyed = str(data.pop("keyed", ""))
    if digest != _digest(data):
        rejected(path, "is damaged (its content does not match its checksum: edited or made by an older version)")
        return None
    if not keyed:
        rejected(path, "carries no keyed checksum (an older version made it)")
        return None
    key = _read_key(path.parent)
    if key is None or not hmac.compare_digest(keyed, _keyed(key, digest)):
        rejected(
            path,
            f"is not signed with this cache's key {path.parent / KEY_FILE} "
            "(its checksum was recomputed after an edit, or it was copied from another cache)",
        )
        return None
    return data


def finite(*arrays: np.ndarray) -> bool:
    """Whether every array holds floating-point numbers, all finite."""
    return all(a.dtype.kind == "f" and bool(np.isfinite(a).all()) for a in arrays)
