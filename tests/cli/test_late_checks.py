"""Checks that came late and messages that misled: a bad ``--out`` or body fails before the work, and an
error names the file asked for (never a temporary file beside it), with the cache named only when it matters."""

import errno
import re
from pathlib import Path

import pytest

from mirror_imitation import fileio
from mirror_imitation.apps.bench import runner
from mirror_imitation.cli import _os_error_message, main


def _no_bench(*args: object, **kwargs: object) -> None:
    raise AssertionError("the bench ran before its options were checked")


def _one_error(capsys: pytest.CaptureFixture[str]) -> str:
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, errors
    return errors[0]


def test_an_unknown_bench_body_fails_before_the_compute_limit_is_measured(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(runner, "measure_limits", _no_bench)
    assert main(["bench", "--bodies", "nope", "--out", str(tmp_path / "b.json")]) == 2
    assert "unknown body backend 'nope'" in _one_error(capsys)


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc, a folder nobody can write files in")
def test_an_unwritable_bench_out_fails_before_the_bench(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(runner, "run_bench", _no_bench)
    assert main(["bench", "--bodies", "pybullet-icub", "--out", "/proc/x.json"]) == 2
    line = _one_error(capsys)
    assert "/proc/x.json" in line and ".tmp." not in line and fileio.CACHE_ENV not in line


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc, a folder nobody can write files in")
def test_an_unwritable_render_out_names_that_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", "--posture", "0,0,0,0,0,0,0,0,0,0", "--out", "/proc/r.png"]) == 2
    line = _one_error(capsys)
    assert "/proc/r.png" in line and ".tmp." not in line and fileio.CACHE_ENV not in line


def test_a_folder_in_the_place_of_a_file_is_named_not_the_temporary_file(tmp_path: Path) -> None:
    cell = tmp_path / "cells" / "c1.json"
    cell.mkdir(parents=True)
    with pytest.raises(IsADirectoryError) as caught:
        fileio.write_json(cell, {"metrics": {}})
    assert caught.value.filename == str(cell)
    message = _os_error_message(caught.value)
    assert str(cell) in message and ".tmp." not in message and fileio.CACHE_ENV not in message
    assert list((tmp_path / "cells").iterdir()) == [cell]


def test_the_cache_is_suggested_only_for_a_file_in_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(fileio.CACHE_ENV, str(tmp_path / "cache"))
    inside = OSError(errno.EACCES, "Permission denied", str(tmp_path / "cache" / "babbling.npz"))
    outside = OSError(errno.EACCES, "Permission denied", str(tmp_path / "results" / "metrics.json"))
    assert fileio.CACHE_ENV in _os_error_message(inside)
    assert fileio.CACHE_ENV not in _os_error_message(outside)


@pytest.mark.parametrize("command", ["bench", "render"])
def test_an_existing_out_file_is_not_overwritten_without_force(
    command: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(runner, "run_bench", _no_bench)
    out = tmp_path / ("b.json" if command == "bench" else "r.png")
    out.write_text("a result of yesterday")
    argv = (
        ["bench", "--bodies", "mujoco-icub"] if command == "bench" else ["render", "--posture", "0,0,0,0,0,0,0,0,0,0"]
    )
    assert main([*argv, "--out", str(out)]) == 2
    assert f"{out} exists; choose another --out or add --force to replace it" in _one_error(capsys)
    assert out.read_text() == "a result of yesterday"
    if command == "render":
        assert main([*argv, "--body", "mujoco-icub", "--out", str(out), "--force"]) == 0
        assert out.read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--images", str(10**12)], r"bench\.images \(--images\) must be <= 1000"),
        (["--frames", str(10**12)], r"bench\.frames \(--frames\) must be <= 5000"),
        (["--rules", "dot,nope"], "unknown association rule 'nope'; known: cosine, dot"),
        (["--pooling", "nope"], "unknown pooling 'nope'"),
        (["--encoders", "pixels:16,nope"], "unknown encoder 'nope'"),
    ],
)
def test_every_bench_name_and_size_is_checked_before_any_stage(
    extra: list[str], says: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(runner, "measure_limits", _no_bench)
    assert main(["bench", "--bodies", "mujoco-icub", *extra, "--out", str(tmp_path / "b.json")]) == 2
    assert re.search(says, _one_error(capsys))
