"""Stopping a live run (mirror_imitation.apps.live.app.interrupts): the first Ctrl-C or SIGTERM stops it, one
more while it writes what it had loses nothing; ``track`` stopped in its live sweep is an interruption.

The signals are sent to this process from inside the run (its sim clock runs in the main thread), so each
arrives exactly where it is meant to: the first once the run is over, the second while the results are written.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

from mirror_imitation.apps import track
from mirror_imitation.apps.live import app
from mirror_imitation.apps.live.clock import SimClockRunner
from mirror_imitation.children import Terminated
from mirror_imitation.cli import main

SMALL = ["--clock", "sim", "--encoder", "pixels:16", "--t", "5", "--n-test", "2", "--no-showcase", "-q"]
FAST = ["--joint-speed", "180", "--hold", "0.5"]


@pytest.mark.e2e
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_second_signal_while_live_writes_its_results_loses_none_of_them(
    signum: int, code: int, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    run, write = SimClockRunner.run, app.write_results

    def run_then_signal(self: SimClockRunner) -> None:
        run(self)
        os.kill(os.getpid(), signum)  # the first: both phases are done, the run stops as interrupted

    def signal_again_then_write(*args: object) -> object:
        os.kill(os.getpid(), signum)  # the second, while the run writes what it had
        return write(*args)

    monkeypatch.setattr(SimClockRunner, "run", run_then_signal)
    monkeypatch.setattr(app, "write_results", signal_again_then_write)
    out = tmp_path / "live"
    with pytest.raises(SystemExit) as stopped:
        main(["live", *SMALL, *FAST, "--out", str(out)])
    assert stopped.value.code == code
    captured = capsys.readouterr()
    assert "status interrupted" in captured.out  # the result line
    assert "Traceback" not in captured.err
    for name in ("metrics.json", "memory.npz", "fig1_pairs.png", "phase2_error.png"):
        assert (out / name).is_file(), name
    assert json.loads((out / "metrics.json").read_text())["live"]["status"] == "interrupted"


@pytest.mark.parametrize(
    ("interrupt", "code", "said"), [(KeyboardInterrupt(), 130, "interrupted"), (Terminated(), 143, "terminated")]
)
def test_track_stopped_in_its_live_sweep_is_an_interruption_not_a_failure(
    interrupt: KeyboardInterrupt,
    code: int,
    said: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Before, ``RuntimeError: the live session stopped (interrupted) ...`` and exit 1."""
    monkeypatch.setattr(track, "_batch", lambda *args: {"joints": {}})
    outcome = SimpleNamespace(status="interrupted", complete=False, imitations={})
    report = SimpleNamespace(outcome=outcome, interrupt=interrupt)
    monkeypatch.setattr(app, "run_live", lambda *args, **kwargs: report)
    argv = ["track", "--encoder", "pixels:16", "--t", "5", "--steps", "2", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "t")]) == code
    err = capsys.readouterr().err
    assert said in err and "RuntimeError" not in err and "error:" not in err
