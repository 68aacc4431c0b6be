""".npz files read safely: every member's header is read and checked before an array is allocated.

A member of an ``.npz`` declares its shape and type in a small header; a
crafted header can declare petabytes, and a small file (a zip of zeros) can
hold headers that agree with sizes of gigabytes. :func:`npz_shapes` reads
the headers alone and checks each against the member's size;
:func:`check_rows` also bounds the members a reader will load by what the
file can hold (rows and their width); :func:`read_npz` loads only after
those checks. Every problem is a ValueError naming the file.
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def _npy_header(member: Any, version: tuple[int, int]) -> tuple[tuple[int, ...], np.dtype[Any]]:
    fmt = np.lib.format
    if version == (1, 0):
        shape, _, dtype = fmt.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, _, dtype = fmt.read_array_header_2_0(member)
    else:
        shape, _, dtype = fmt._read_array_header(member, version)  # 3.0: the only other version numpy writes
    return shape, dtype


def npz_shapes(path: str | os.PathLike[str]) -> dict[str, tuple[tuple[int, ...], np.dtype[Any]]]:
    """Each array of an ``.npz`` file by name: the shape and type its header declares, read without loading it.

    Raises:
        ValueError: naming the file, if a member is truncated, is no array, or declares a shape its bytes do
            not hold (a crafted header asking for terabytes).
        OSError, zipfile.BadZipFile: the file cannot be read, or is no zip (truncated, not an ``.npz``).
    """
    p = Path(path)
    found: dict[str, tuple[tuple[int, ...], np.dtype[Any]]] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                with zf.open(info) as member:
                    try:
                        shape, dtype = _npy_header(member, np.lib.format.read_magic(member))
                    except (ValueError, TypeError, SyntaxError, EOFError, zlib.error) as err:
                        raise ValueError(f"{p} is damaged ({info.filename} is no array: {err})") from err
                    need = member.tell() + math.prod(shape) * dtype.itemsize
                if dtype.hasobject or need != info.file_size:
                    raise ValueError(
                        f"{p} is damaged ({info.filename} declares shape {shape} of {dtype}, "
                        f"{need} bytes, but holds {info.file_size})"
                    )
                found[info.filename.removesuffix(".npy")] = (shape, dtype)
    except (EOFError, zlib.error) as err:
        raise ValueError(f"{p} is damaged ({err}: truncated)") from err
    return found


def check_rows(
    path: str | os.PathLike[str], most: int, what: str, widths: Mapping[str, int]
) -> dict[str, tuple[tuple[int, ...], np.dtype[Any]]]:
    """:func:`npz_shapes` of ``path``, refused before anything is read if a member named in ``widths`` declares
    more than ``most`` rows (``what`` says why that is the most) or rows of more than ``widths[name]`` numbers
    (of at most 8 bytes): a small file (a zip of zeros) may declare gigabytes whose headers agree.

    Raises:
        ValueError: naming the file and the member.
    """
    shapes = npz_shapes(path)
    for name, width in widths.items():
        if name not in shapes:
            continue
        shape, dtype = shapes[name]
        rows, row = (shape[0], math.prod(shape[1:])) if shape else (1, 1)
        if rows > most or row * dtype.itemsize > width * 8:
            raise ValueError(
                f"{path} is damaged ({name} declares shape {shape} of {dtype}; {what} at most {most:,} rows "
                f"of {width} numbers)"
            )
    return shapes


def read_npz(path: str | os.PathLike[str], names: Collection[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file (only ``names`` if given, those it holds), after :func:`npz_shapes` checked
    every member's header against its size, so nothing is allocated for a crafted one.

    Check the declared shapes (:func:`npz_shapes`) against what the file should hold before reading a large
    member: a file whose headers are consistent may still declare gigabytes (a zip of zeros is small).

    Raises:
        ValueError: naming the file, if it is damaged (see :func:`npz_shapes`).
        OSError, zipfile.BadZipFile: the file cannot be read, or is no zip.
    """
    p = Path(path)
    members = npz_shapes(p)
    wanted = [k for k in members if names is None or k in names]
    try:
        with np.load(p, allow_pickle=False) as data:
            return {k: np.array(data[k]) for k in wanted}
    except (EOFError, zlib.error) as err:
        raise ValueError(f"{p} is damaged ({err}: truncated)") from err
