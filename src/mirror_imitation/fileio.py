"""Atomic file writing and the project's cache folder.

Every result file is written to a temporary file in the destination folder and
then renamed over the destination, so a crash never leaves half a file behind.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import re
import sys
import tempfile
import time
from collections.abc import Callable, Collection, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

CACHE_ENV = "MIRROR_IMITATION_CACHE"
STALE_TEMP_S = 600.0
"""A temporary file of :func:`atomic_path` untouched this long was left by a killed writer."""

log = logging.getLogger(__name__)

MAX_IMAGE_PIXELS = 50_000_000
"""The most pixels (width x height) an image file given by the user may have: 50 megapixels."""


def cache_dir() -> Path:
    """The cache folder: ``$MIRROR_IMITATION_CACHE`` or ``~/.cache/mirror-imitation``.

    The folder is created if it does not exist.
    """
    root = os.environ.get(CACHE_ENV)
    path = Path(root).expanduser() if root else Path.home() / ".cache" / "mirror-imitation"
    path.mkdir(parents=True, exist_ok=True)
    return path


def writable(path: str | os.PathLike[str]) -> bool:
    """Whether a file can be created in folder ``path`` (or, if it does not exist yet, its nearest existing parent)."""
    probe = Path(path)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return os.access(probe, os.W_OK)


def check_cache_writable(path: str | os.PathLike[str], what: str) -> None:
    """Refuse, before any work, to make ``what`` for ``path`` in the cache if its folder cannot be written.

    Raises:
        PermissionError: one line naming the folder and :data:`CACHE_ENV`.
    """
    folder = Path(path).parent
    if not writable(folder):
        raise PermissionError(
            f"cannot write {what} into the cache folder {folder} (read-only or not yours); "
            f"set {CACHE_ENV} to a writable folder"
        )


def check_cache_file(path: str | os.PathLike[str], what: str) -> None:
    """:func:`check_cache_writable`, and refuse a folder (or anything but a file) where the file ``what`` of the
    cache belongs: found before the work that makes it, not when it is written.

    Raises:
        PermissionError: as :func:`check_cache_writable`.
        ValueError: one line naming the path and what to remove.
    """
    p = Path(path)
    if p.exists() and not p.is_file():
        raise ValueError(
            f"the cache holds a {'folder' if p.is_dir() else 'special file'} at {p}, where {what} belongs; "
            f"remove it, or set {CACHE_ENV} to another folder"
        )
    check_cache_writable(p, what)


def missing_folders(folder: str | os.PathLike[str]) -> list[Path]:
    """``folder`` and those of its parents that do not exist yet, deepest first (what ``mkdir -p`` would make)."""
    missing, p = [], Path(folder)
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    return missing


def remove_empty(folders: Iterable[Path], ignore: Collection[str] = ()) -> None:
    """Remove each of ``folders`` (deepest first) that holds nothing but the names in ``ignore``; stop at the
    first that holds more."""
    for folder in folders:
        try:
            entries = list(folder.iterdir())
            if any(e.name not in ignore for e in entries):
                return
            for entry in entries:
                entry.unlink()
            folder.rmdir()
        except OSError:
            return


@contextmanager
def new_folder(folder: str | os.PathLike[str], ignore: Collection[str] = ()) -> Iterator[Path]:
    """Create ``folder`` (and its missing parents); if the block fails, remove those it made that it left empty
    (but for the names in ``ignore``, such as a lock file): a command that fails leaves no empty folder."""
    made = missing_folders(folder)
    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
        yield path
    except BaseException:
        remove_empty(made, ignore)
        raise


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    An OSError of the writer about the temporary file (or about no file: a full disk) is raised again
    naming ``path``, the file the user knows; the folders made for ``path`` are removed again if the
    writing fails and leaves them empty.

    Args:
        path: the final destination.
        suffix: suffix of the temporary file (some writers, e.g. ``np.savez``,
            append an extension unless the name already ends with it).
    """
    dest = Path(path)
    if dest.is_dir():
        raise IsADirectoryError(errno.EISDIR, "a folder is in the place of this file", str(dest))
    made = missing_folders(dest.parent)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.tmp.", suffix=suffix)
    except OSError as err:  # named by the file asked for, not by the temporary file beside it
        remove_empty(made)
        raise type(err)(err.errno, err.strerror, str(dest)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        try:
            yield tmp_path
        except OSError as err:  # a full disk, say: named by the file asked for, not the temporary one (or none)
            if err.errno is None or (err.filename and Path(err.filename) != tmp_path):
                raise
            raise type(err)(err.errno, err.strerror, str(dest)) from None
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes files private; results are ordinary files
        try:
            os.replace(tmp_path, dest)
        except OSError as err:
            raise type(err)(err.errno, err.strerror, str(dest)) from None
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        remove_empty(made)
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def check_out_file(path: str | os.PathLike[str], option: str) -> Path:
    """Refuse, before any work, an output file that is a folder or whose folder cannot be written (nothing is
    left behind); the path.

    Raises:
        ValueError: one line naming ``option`` and the path.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise ValueError(f"{option} {p} is a folder; name a file in it, such as {p / 'out.json'}")
    try:
        probe_writable(p)
    except OSError as err:
        raise ValueError(
            f"cannot write {option} {p} ({err.strerror or err}); choose a file in a writable folder"
        ) from None
    return p


def probe_writable(path: Path) -> None:
    """Create and remove a hidden temporary file beside ``path``; raises the OSError if its folder refuses it."""
    folder = path.parent if str(path.parent) else Path(".")
    fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.probe.")
    os.close(fd)
    os.unlink(probe)


def in_cache(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` lies in the cache folder (without creating the folder)."""
    root = os.environ.get(CACHE_ENV)
    cache = Path(root).expanduser() if root else Path.home() / ".cache" / "mirror-imitation"
    try:
        return Path(path).resolve().is_relative_to(cache.resolve())
    except (OSError, RuntimeError):
        return False


def write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    text = json.dumps(obj, indent=2, sort_keys=False, default=json_default) + "\n"
    write_bytes(path, text.encode("utf-8"))


def read_json(
    path: str | os.PathLike[str], *, fix: str = "fix or delete the file", max_bytes: int | None = None
) -> Any:
    """Read a JSON file; every way it can be unreadable is one ValueError naming the file, ending in ``fix``.

    A file larger than ``max_bytes`` is refused before it is read; one that
    is not UTF-8 (a Latin-1 file), not JSON, nested too deeply to parse or
    holding an integer of more digits than Python converts (4300) says so.
    """
    p = Path(path)
    if max_bytes is not None and (size := p.stat().st_size) > max_bytes:
        raise ValueError(f"{p} is {size / 1e6:,.1f} MB, larger than such a file may be ({max_bytes / 1e6:g} MB); {fix}")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        byte = err.object[err.start : err.start + 1].hex()
        raise ValueError(
            f"{p} is not UTF-8 text (byte 0x{byte} at offset {err.start}: a Latin-1 file?); save it as UTF-8"
        ) from err
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{p} is not valid JSON ({err}); {fix}") from err
    except RecursionError as err:
        raise ValueError(f"{p} is not valid JSON (nested too deeply to read); {fix}") from err
    except ValueError as err:  # an integer of more than sys.get_int_max_str_digits() digits
        found = re.search(r"has (\d+) digits", str(err))
        digits = f"of {found[1]} digits" if found else "too long"
        raise ValueError(
            f"{p} holds an integer {digits}, more than can be read ({sys.get_int_max_str_digits()}); {fix}"
        ) from err


class ImageTooLarge(ValueError):
    """An image file has more pixels than :data:`MAX_IMAGE_PIXELS`."""


@contextmanager
def open_image(path: str | os.PathLike[str]) -> Iterator[Any]:
    """Open image file ``path`` with PIL (lazily: only its header is read), refusing one above :data:`MAX_IMAGE_PIXELS`.

    PIL's own decompression-bomb warning and error never reach the caller: an
    image too large is one :class:`ImageTooLarge` naming the file, its size and the limit.
    A file PIL cannot identify raises PIL's ``UnidentifiedImageError``.
    """
    import warnings

    from PIL import Image

    p = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            image = Image.open(p)
        except Image.DecompressionBombError as err:
            over = 2 * (Image.MAX_IMAGE_PIXELS or 0) / 1e6
            raise ImageTooLarge(
                f"{p} is too large an image (over {over:.0f} megapixels); give one of at most {_megapixels()}"
            ) from err
        with image:
            width, height = image.size
            if width * height > MAX_IMAGE_PIXELS:
                raise ImageTooLarge(
                    f"{p} is too large an image ({width}x{height}, {width * height / 1e6:.0f} megapixels); "
                    f"give one of at most {_megapixels()}"
                )
            yield image


def _megapixels() -> str:
    return f"{MAX_IMAGE_PIXELS / 1e6:g} megapixels"


def write_npz(path: str | os.PathLike[str], **arrays: np.ndarray) -> None:
    """Write arrays to a compressed ``.npz`` file atomically."""
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def write_cache_npz(path: str | os.PathLike[str], **arrays: np.ndarray) -> bool:
    """Write a cache entry as :func:`write_npz`; if the cache cannot take it, one warning and False.

    A full disk, a folder in the entry's place or a file system that refuses
    the write leaves the run as a read-only cache would: without that entry.
    """
    dest = Path(path)
    try:
        write_npz(dest, **arrays)
    except OSError as err:
        if dest.is_dir():
            why = "a folder is in its place; remove that folder to let the cache keep it"
        elif err.errno in (errno.ENOSPC, errno.EDQUOT):
            why = f"{err.strerror or err}: the cache's disk is full; free some space or set {CACHE_ENV}"
        else:
            why = f"{err.strerror or err}; set {CACHE_ENV} to a writable folder"
        log.warning("the cache cannot keep %s (%s); the run goes on without it", dest, why)
        return False
    return True


def remove_stale_temps(folder: str | os.PathLike[str], max_age_s: float = STALE_TEMP_S) -> int:
    """Remove the temporary files of :func:`atomic_path` in ``folder`` that a killed writer left; how many.

    A file still being written is touched as it grows, so only one untouched
    for ``max_age_s`` is removed.
    """
    removed, now = 0, time.time()
    for tmp in Path(folder).glob(".*.tmp.*"):
        try:
            if tmp.is_file() and now - tmp.stat().st_mtime > max_age_s:
                tmp.unlink()
                removed += 1
        except OSError:
            continue
    return removed


def save_figure(path: str | os.PathLike[str], save: Callable[[Path], None]) -> None:
    """Call ``save(tmp_path)`` (e.g. ``fig.savefig``) and rename the result onto ``path``."""
    with atomic_path(path, suffix=Path(path).suffix) as tmp:
        save(tmp)


def json_default(obj: Any) -> Any:
    """JSON for numpy scalars and arrays and paths (the ``default`` of ``json.dumps``)."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


from mirror_imitation.npzread import read_npz  # noqa: E402, F401  (moved to npzread; kept here for its old callers)
