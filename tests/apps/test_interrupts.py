"""Ctrl-C from a terminal, which sends SIGINT to the whole process group: children ignore it, the run stops cleanly.

Each test starts the command in its own process group, waits until it is
under way (its children have set SIGINT aside, read from ``/proc``, or it has
logged its progress), then sends SIGINT to the group as a terminal does.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import mirror_imitation

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads child processes from /proc"),
]

SRC = str(Path(mirror_imitation.__file__).parents[1])
WAIT_S = 60.0


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _spawned_ignoring_sigint(pid: int) -> tuple[int, int]:
    """How many of ``pid``'s multiprocessing children there are, and how many of them ignore SIGINT."""
    spawned = ignoring = 0
    for child in _children(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            status = Path(f"/proc/{child}/status").read_text()
        except OSError:
            continue
        if b"spawn_main" not in cmdline:
            continue
        spawned += 1
        mask = int(next(line for line in status.splitlines() if line.startswith("SigIgn:")).split()[1], 16)
        ignoring += bool(mask & (1 << (signal.SIGINT - 1)))
    return spawned, ignoring


def _sigint_as_from_a_terminal() -> None:
    """In the child: Ctrl-C at its default, as a terminal leaves it (a suite started in the background of a
    non-interactive shell has SIGINT ignored, and a child inherits that, so no Ctrl-C would reach the run)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _ctrl_c(
    argv: list[str], ready: Callable[[int, str], bool], send: Callable[[int], None] | None = None
) -> subprocess.CompletedProcess[str]:
    """Run the CLI with ``argv``; once ``ready(pid, stderr so far)`` (or after a minute), Ctrl-C its process group
    (or ``send(pid)``)."""
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mirror_imitation.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
        preexec_fn=_sigint_as_from_a_terminal,
    )
    err: list[str] = []
    reader = threading.Thread(target=lambda: err.extend(iter(proc.stderr.readline, "")), daemon=True)
    reader.start()
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline and proc.poll() is None and not ready(proc.pid, "".join(err)):
        time.sleep(0.2)
    assert proc.poll() is None, "the command ended before it could be interrupted: " + "".join(err)
    children = _children(proc.pid)
    (send or (lambda pid: os.killpg(pid, signal.SIGINT)))(proc.pid)
    try:
        out = proc.stdout.read()
        proc.wait(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    reader.join(timeout=5)
    done = subprocess.CompletedProcess(proc.args, proc.returncode, out, "".join(err))
    done.children = children  # type: ignore[attr-defined]
    return done


def _workers_ignore_sigint(pid: int, stderr: str) -> bool:
    spawned, ignoring = _spawned_ignoring_sigint(pid)
    return spawned >= 1 and ignoring == spawned


def _run_under_way(out: Path) -> Callable[[int, str], bool]:
    """Ready once the run has written its config (so it is past building its parts) and its workers ignore
    Ctrl-C (a child does from its start: it inherits SIGINT ignored, so that alone says little of the run)."""
    return lambda pid, stderr: (out / "config.json").is_file() and _workers_ignore_sigint(pid, stderr)


def test_ctrl_c_during_a_run_with_render_workers_says_how_to_resume(tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["run", "--encoder", "pixels:8", "--t", "500", "--n-test", "2", "--render-workers", "1", "--no-progress"]
    argv.append("--no-cache")  # a recording left by an earlier run would replay phase 1 before the Ctrl-C arrives
    done = _ctrl_c([*argv, "--out", str(out)], _run_under_way(out))
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr, done.stderr
    assert f"mirror-imitation run --resume {out}" in done.stderr


def test_sigterm_of_a_run_stops_its_workers_and_says_how_to_resume(tmp_path: Path) -> None:
    """``kill PID`` reaches the main process alone: before, it died at once (exit 143, no resume line) and
    left its render workers behind, each printing a BrokenPipeError traceback."""
    out = tmp_path / "run"
    argv = ["run", "--encoder", "pixels:8", "--t", "500", "--n-test", "2", "--render-workers", "2", "--no-progress"]
    done = _ctrl_c([*argv, "--out", str(out)], _run_under_way(out), lambda pid: os.kill(pid, signal.SIGTERM))
    assert done.returncode == 143, done.stderr
    assert "Traceback" not in done.stderr and "BrokenPipeError" not in done.stderr, done.stderr
    assert f"mirror-imitation run --resume {out}" in done.stderr
    assert len(done.children) >= 2
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and any(Path(f"/proc/{c}").exists() for c in done.children):
        time.sleep(0.1)
    assert not [c for c in done.children if Path(f"/proc/{c}").exists()], "a render worker outlived its run"


def test_ctrl_c_during_a_live_wall_clock_run_is_an_interruption_with_results(tmp_path: Path) -> None:
    """Sent once the run logs its first progress line (after 10 s of phase 1), while the render children work."""
    out = tmp_path / "live"
    argv = ["live", "--clock", "wall", "--encoder", "pixels:16", "--t", "300", "--n-test", "2"]
    done = _ctrl_c([*argv, "--out", str(out)], lambda pid, stderr: "phase 1 (t = " in stderr)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "failed" not in done.stderr, done.stderr
    assert "status interrupted" in done.stdout
    assert json.loads((out / "metrics.json").read_text())["live"]["status"] == "interrupted"
