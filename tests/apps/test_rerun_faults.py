"""``--rerun FILE``: an existing file is never overwritten; a disk that fills up costs the recording, not the run."""

from pathlib import Path

import pytest

from mirror_imitation.apps.run import rerun_log
from mirror_imitation.cli import main

SMALL = ["--encoder", "pixels:16", "--t", "5", "--n-test", "2", "--max-frames", "30", "--no-progress"]


def test_an_existing_recording_is_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")
    old = tmp_path / "old.rrd"
    old.write_bytes(b"an earlier recording")
    assert main(["run", *SMALL, "--out", str(tmp_path / "out"), "--rerun", str(old)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert [line for line in err if line.startswith("error:")] == [err[-1]] and "Traceback" not in err
    assert err[-1] == (
        f"error: the Rerun recording {old} already exists; remove it or choose another file (nothing is overwritten)"
    )
    assert old.read_bytes() == b"an earlier recording" and not (tmp_path / "out").exists()


@pytest.mark.e2e
def test_a_recording_the_disk_cannot_take_leaves_the_run_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")

    def full(self: object) -> None:
        raise RuntimeError("File-writer thread shut down prematurely")  # what rerun says on a full disk

    monkeypatch.setattr(rerun_log._Log, "close", full)
    rrd = tmp_path / "run.rrd"
    assert main(["run", *SMALL, "--out", str(tmp_path / "out"), "--rerun", str(rrd)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip().splitlines()[-1].startswith("NMAE ")
    assert f"the Rerun recording {rrd} could not be written" in captured.err and "Traceback" not in captured.err
    assert (tmp_path / "out" / "metrics.json").is_file() and not rrd.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temporary file left


@pytest.mark.e2e
def test_a_live_recording_the_disk_cannot_take_is_not_announced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before, live said 'Rerun recording: FILE (open it with: rerun FILE)' for a file it had not written."""
    pytest.importorskip("rerun", reason="the viz extra is missing: pip install -e '.[viz]'")

    def full(self: object) -> None:
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(rerun_log._Log, "close", full)
    rrd = tmp_path / "live.rrd"
    live = ["live", "--clock", "sim", *SMALL[:6], "--no-showcase", "--joint-speed", "180", "--hold", "0.5"]
    assert main([*live, "--out", str(tmp_path / "out"), "--rerun", str(rrd)]) == 0
    err = capsys.readouterr().err
    assert f"the Rerun recording {rrd} could not be written" in err and "Rerun recording: " not in err, err
    assert not rrd.exists()
