"""The key cache's files under a hostile or broken disk: full, a folder in the way, crafted headers, edited
content, temp files left by a killed writer."""

from __future__ import annotations

import errno
import io
import logging
import os
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from mirror_imitation import fileio
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment import keycache, recordfiles
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.npzread import read_npz


def _config(**extra: object) -> ExperimentConfig:
    small = dict(encoder="pixels:8", n_test=3, dataset_n=240, max_frames=300, step_deg=6.0, t=5)
    return ExperimentConfig.from_preset("best", **{**small, **extra})


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv(fileio.CACHE_ENV, str(tmp_path / "cache"))
    return fileio.cache_dir()


def _recording(n: int = 4) -> keycache.StreamRecording:
    rng = np.random.default_rng(0)
    return keycache.StreamRecording(rng.uniform(size=(n, 10)), rng.uniform(size=(n, 4)), rng.uniform(size=(n, 6)), "e")


def _crafted_npz(path: Path, name: str, shape: tuple[int, ...]) -> None:
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False, "shape": shape})
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr(f"{name}.npy", header.getvalue() + b"\0" * 64)


def test_a_full_disk_leaves_the_recording_out_with_a_warning(
    cache: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def full(path: object, **arrays: np.ndarray) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fileio, "write_npz", full)
    config = _config()
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        keycache.write_stream(config, _recording())
    assert str(keycache.stream_path(config)) in caplog.text and "disk is full" in caplog.text
    assert "goes on without it" in caplog.text
    assert keycache.load_stream(config) is None


@pytest.mark.e2e
def test_a_run_on_a_full_cache_disk_finishes(
    linked_cache: Callable[..., Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    cache = linked_cache("full")
    write = fileio.write_npz

    def full_cache(path: str | os.PathLike[str], **arrays: np.ndarray) -> None:
        if Path(path).is_relative_to(cache):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        write(path, **arrays)

    monkeypatch.setattr(fileio, "write_npz", full_cache)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        result = run_experiment(_config(), tmp_path / "run", progress=False, cache=True)
    assert (tmp_path / "run" / "metrics.json").is_file() and result.metrics()["pairs"] == 5
    assert caplog.text.count("disk is full") == 2  # the stream and the twin, each named once


def test_a_folder_at_a_recordings_path_is_named_not_a_temp_file(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    config = _config()
    path = keycache.stream_path(config)
    path.mkdir(parents=True)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        keycache.write_stream(config, _recording())
        assert keycache.load_stream(config) is None
    assert f"{path} (a folder is in its place" in caplog.text and ".tmp." not in caplog.text
    assert "is a folder, not a file" in caplog.text


def test_a_crafted_header_is_damage_that_is_recorded_again(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    config = _config()
    path = keycache.stream_path(config)
    path.parent.mkdir(parents=True)
    _crafted_npz(path, "keys", (10**7, 10**7))
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_stream(config) is None
    assert str(path) in caplog.text and "declares shape (10000000, 10000000)" in caplog.text
    keycache.write_stream(config, _recording())
    assert len(keycache.load_stream(config)) == 4


def test_a_crafted_memory_file_is_not_a_valid_memory(tmp_path: Path) -> None:
    path = tmp_path / "memory.npz"
    _crafted_npz(path, "keys", (10**7, 10**7))
    with pytest.raises(ValueError, match=f"{path} is not a valid memory file .*declares shape"):
        AssociativeMemory.load(path)


def test_values_replaced_in_a_well_formed_recording_are_caught(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    config = _config()
    keycache.write_stream(config, _recording())
    path = keycache.stream_path(config)
    arrays = read_npz(path)
    arrays["values"] = np.zeros_like(arrays["values"])
    np.savez_compressed(path, **arrays)  # valid zip CRCs, the same spec
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_stream(config) is None
    assert "does not match its checksum" in caplog.text


def test_values_changed_with_their_sha256_recomputed_are_caught_by_the_keyed_digest(
    cache: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = _config()
    keycache.write_stream(config, _recording())
    path = keycache.stream_path(config)
    key = path.parent / recordfiles.KEY_FILE
    assert key.stat().st_mode & 0o777 == 0o600 and len(key.read_bytes()) == recordfiles.KEY_BYTES
    arrays = fileio.read_npz(path)
    arrays["values"] = arrays["values"] * 1.1  # a plausible edit: NMAE 12.03 against 10.87 in the issue
    content = {k: v for k, v in arrays.items() if k not in ("digest", "keyed")}
    arrays["digest"] = np.array(recordfiles.content_digest(content))  # what anyone can recompute
    np.savez_compressed(path, **arrays)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_stream(config) is None
    assert "is not signed with this cache's key" in caplog.text
    keycache.write_stream(config, _recording())
    copied = cache / "other" / path.name  # the same file in another cache: another key
    copied.parent.mkdir()
    copied.write_bytes(path.read_bytes())
    recordfiles._make_key(copied.parent)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert recordfiles.read_recording(copied, str(fileio.read_npz(path)["spec"])) is None
    assert f"{copied} is not signed" in caplog.text


def test_a_recording_of_an_older_version_is_recorded_again_with_one_warning(
    cache: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = _config()
    keycache.write_stream(config, _recording())
    path = keycache.stream_path(config)
    old = {k: v for k, v in fileio.read_npz(path).items() if k != "keyed"}  # an unkeyed digest, as before
    np.savez_compressed(path, **old)
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_stream(config) is None and keycache.load_stream(config) is None
    assert caplog.text.count("carries no keyed checksum (an older version made it)") == 1
    keycache.write_stream(config, _recording())
    assert len(keycache.load_stream(config)) == 4


def test_a_damaged_twin_recording_is_warned_about_once(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    config = _config()
    keycache.write_twin(config, keycache.TwinRecording({"showcase": np.ones((3, 6))}))
    path = keycache.twin_path(config)
    path.write_bytes(path.read_bytes()[:100])
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_twin(config) is None and keycache.load_twin(config) is None
    assert caplog.text.count(str(path)) == 1
    path.write_bytes(b"damaged again, differently")
    with caplog.at_level(logging.WARNING, logger="mirror_imitation"):
        assert keycache.load_twin(config) is None
    assert caplog.text.count(str(path)) == 2


def test_temp_files_a_killed_writer_left_are_removed(cache: Path) -> None:
    folder = keycache.recordings_dir()
    folder.mkdir(parents=True)
    stale, fresh = folder / ".stream-ab.npz.tmp.x1.npz", folder / ".stream-cd.npz.tmp.x2.npz"
    for tmp in (stale, fresh):
        tmp.write_bytes(b"half a recording")
    old = time.time() - 2 * fileio.STALE_TEMP_S
    os.utime(stale, (old, old))
    assert keycache.cache_usable()
    assert not stale.exists() and fresh.exists()
